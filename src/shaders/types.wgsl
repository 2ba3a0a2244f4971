#define_import_path bevy_path_tracer::types

// Every struct here and in `scene_bindings.wgsl` has a twin in Rust (`Gpu` + the same name) with
// the same fields in the same order; `tests/layout.rs` parses both files with naga and compares
// the sizes.

/// Per-view constants for one frame. `world_from_clip` is the inverse of the raster projection
/// and view, so that camera rays match raster pixel for pixel. Escaping rays see the view's
/// environment (`environment.wgsl`); `ambient` (Bevy's ambient light) adds to it for rays after
/// the first bounce, since in raster it lights surfaces without being seen. `light_sampling` is
/// one of the `LIGHT_SAMPLING_*` constants; `russian_roulette_depth` is the bounce from which
/// paths may be ended at random (0: never). `firefly_clamp` caps each sample's luminance (0: no
/// cap). `pixel_size` is the side of the square pixel blocks traced as one: 1 at full quality,
/// more while a motion preview is drawn. 144 bytes.
struct View {
    world_from_clip: mat4x4<f32>,
    origin: vec2<u32>,
    size: vec2<u32>,
    ambient: vec3<f32>,
    exposure: f32,
    sample_base: u32,
    sample_count: u32,
    max_bounces: u32,
    seed: u32,
    light_sampling: u32,
    russian_roulette_depth: u32,
    firefly_clamp: f32,
    pixel_size: u32,
    /// Threads that split each block's samples (a power of two from 1 to 64).
    sample_lanes: u32,
    /// Blocks per row of a workgroup's tile; it has 64 / sample_lanes / tile_width rows.
    tile_width: u32,
    /// Paths in flight per wave of the wavefront schedule (`trace::schedule::WaveLayout`).
    wave_paths: u32,
    /// Shadow rays a path vertex can queue under the wavefront schedule: one per light slot the
    /// scene uses.
    shadow_slots: u32,
}

/// The view's environment: what escaping rays see, with the sizes of its two textures (see
/// `view::environment_map`). `total` is the luminance sum that normalises texel probabilities; 0
/// turns environment sampling off. 80 bytes.
struct Environment {
    env_from_world: mat4x4<f32>,
    size: vec2<u32>,
    total: f32,
    cdf_width: u32,
}

const LIGHT_SAMPLING_MIS: u32 = 0u;
const LIGHT_SAMPLING_LIGHTS: u32 = 1u;
const LIGHT_SAMPLING_BSDF: u32 = 2u;

/// One accumulated pixel: a compensated (Kahan) sum of radiance in `sum.rgb`, the plain sum of
/// squared luminance in `sum.a` (for error estimates), the running compensation in
/// `compensation.rgb`, and the number of rejected samples (non-finite, or beyond
/// `MAX_SAMPLE_RADIANCE` below) in `compensation.a`.
/// 32 bytes.
struct AccumulatedPixel {
    sum: vec4<f32>,
    compensation: vec4<f32>,
}

const NO_HIT: u32 = 0xffffffffu;

/// A sample brighter than this in any channel is rejected as a non-finite one is, where a
/// finite but huge emitter would overflow the running sums to infinity and the compensated sum
/// to NaN (∞ − ∞). At the cap the squared-luminance sum stays finite for 3·10⁶ samples of it.
/// It is 6·10⁶ times the Sun's surface (1.6·10⁹ nits), beyond any physical scene.
const MAX_SAMPLE_RADIANCE: f32 = 1e16;

/// A StandardMaterial resolved at one hit (textures applied), as the lobes of `bsdf.wgsl` need
/// it. Host-shareable so that the BSDF probe can take it from the CPU. 80 bytes.
struct ShadingMaterial {
    /// Tint of light refracted through the dielectric lobe.
    base_color: vec3<f32>,
    /// GGX α = perceptual_roughness².
    alpha: f32,
    /// Lambert reflection albedo: base_color · (1 − metallic) · (1 − specular_transmission) ·
    /// (1 − diffuse_transmission).
    diffuse: vec3<f32>,
    perceptual_roughness: f32,
    /// Schlick F0 of the reflection lobe: mix(0.16 · (reflectance · specular_tint)², base, metallic).
    normal_reflectance: vec3<f32>,
    /// Weight of the dielectric interface: specular_transmission · (1 − metallic).
    transmission: f32,
    /// Lambert transmission albedo: the diffuse albedo's share given to diffuse_transmission.
    diffuse_transmission: vec3<f32>,
    /// n_t / n_i across the interface for light leaving the wo side (the sheet's ior if thin).
    eta: f32,
    /// Thin-walled: the interface is a sheet, not the boundary of a solid.
    thin: u32,
}
