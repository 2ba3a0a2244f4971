#define_import_path bevy_path_tracer::denoise

// What the denoiser's passes share (`denoise`): their constants, the per-instance motion, and
// how guides are read. Each pass's own file binds what it reads and writes.

#import bevy_path_tracer::maths::decode_octahedral
#import bevy_path_tracer::camera::clip_ray

/// One denoiser pass's constants: the frame's and the previous frame's cameras, the history's
/// state and, for an à-trous iteration, its step (`denoise::params`). 256 bytes.
struct DenoiseParams {
    world_from_clip: mat4x4<f32>,
    previous_world_from_clip: mat4x4<f32>,
    previous_clip_from_world: mat4x4<f32>,
    size: vec2<u32>,
    /// Tiles of `TILE_SIZE`² pixels over the view, for the temporal gradient.
    tiles: vec2<u32>,
    /// A pixel's footprint at distance t from the camera is `footprint.x + t · footprint.y`
    /// (world units; the first term is an orthographic camera's, the second a perspective one's).
    footprint: vec2<f32>,
    /// Samples per pixel in this frame's accumulation.
    samples: u32,
    /// 0 where the history holds nothing: the view's first frame, or after a reset.
    history_valid: u32,
    max_history: f32,
    /// Standard errors of the tile means' difference that count as noise (0: no gradient test).
    gradient_tolerance: f32,
    /// Pixels between the taps of this à-trous iteration.
    step: u32,
    /// `ITERATION_FIRST` and `ITERATION_LAST` bits.
    iteration_flags: u32,
    _pad: vec4<u32>,
}

/// Where each GPU instance's points were in the previous frame: the previous world-from-object
/// transform times this frame's object-from-world (affine, rows), and the object's identity
/// across frames (its entity), which GPU instance indices are not. 64 bytes.
struct InstanceMotion {
    previous_from_current: array<vec4<f32>, 3>,
    object: u32,
    _pad_a: u32,
    _pad_b: u32,
    _pad_c: u32,
}

const TILE_SIZE: u32 = 8u;
const ITERATION_FIRST: u32 = 1u;
const ITERATION_LAST: u32 = 2u;
/// The object of a pixel whose camera ray escaped.
const SKY: u32 = 0xffffffffu;

/// A pixel's guide as the denoiser keeps it (`rgba32uint`): distance along the camera ray,
/// shading normal, object and perceptual roughness (unorm16).
struct Guide {
    t: f32,
    normal: vec3<f32>,
    object: u32,
    roughness: f32,
}

fn unpack_guide(g: vec4<u32>) -> Guide {
    var guide: Guide;
    guide.t = bitcast<f32>(g.x);
    guide.normal = decode_octahedral(g.y);
    guide.object = g.z;
    guide.roughness = f32(g.w & 0xffffu) / 65535.0;
    return guide;
}

/// Inverse of `guides::pack_albedo`.
fn unpack_albedo(bits: u32) -> vec3<f32> {
    return vec3<f32>(
        f32(bits & 2047u) / 2047.0,
        f32((bits >> 11u) & 2047u) / 2047.0,
        f32(bits >> 22u) / 1023.0,
    );
}

/// The point `t` along the camera ray through the centre of `pixel`.
fn pixel_point(world_from_clip: mat4x4<f32>, size: vec2<u32>, pixel: vec2<u32>, t: f32) -> vec3<f32> {
    let ray = clip_ray(world_from_clip, size, vec2<f32>(pixel) + 0.5);
    return ray[0] + ray[1] * t;
}

/// A pixel's footprint at distance `t`, in world units.
fn footprint(params: DenoiseParams, t: f32) -> f32 {
    return params.footprint.x + t * params.footprint.y;
}

fn transform_affine(m: array<vec4<f32>, 3>, p: vec3<f32>) -> vec3<f32> {
    let h = vec4(p, 1.0);
    return vec3(dot(m[0], h), dot(m[1], h), dot(m[2], h));
}

fn rotate_affine(m: array<vec4<f32>, 3>, v: vec3<f32>) -> vec3<f32> {
    let h = vec4(v, 0.0);
    return vec3(dot(m[0], h), dot(m[1], h), dot(m[2], h));
}

/// WGSL gives no guarantee that `x != x` survives optimisation, so test the exponent bits.
fn all_finite(v: vec4<f32>) -> bool {
    let bits = bitcast<vec4<u32>>(v) & vec4(0x7fffffffu);
    return all(bits < vec4(0x7f800000u));
}
