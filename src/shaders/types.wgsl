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
/// cap). 128 bytes.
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
    _pad: u32,
}

/// The view's environment: what escaping rays see, with the sizes of its two textures (see
/// `trace::environment`). `total` is the luminance sum that normalises texel probabilities; 0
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
/// `compensation.rgb`, and the number of rejected non-finite samples in `compensation.a`.
/// 32 bytes.
struct AccumulatedPixel {
    sum: vec4<f32>,
    compensation: vec4<f32>,
}

/// A ray for the batch ray-cast entry point. 32 bytes.
struct CastRay {
    origin: vec3<f32>,
    t_max: f32,
    direction: vec3<f32>,
    _pad: u32,
}

/// The closest hit of a `CastRay`: `instance == NO_HIT` for a miss. `triangle` is the leaf-order
/// index within the instance's mesh; `barycentrics` are the weights of vertices b and c. 24 bytes.
struct CastHit {
    t: f32,
    instance: u32,
    triangle: u32,
    _pad: u32,
    barycentrics: vec2<f32>,
}

const NO_HIT: u32 = 0xffffffffu;
