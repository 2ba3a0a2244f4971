#define_import_path bevy_path_tracer::diagnostics_types

// The diagnostics' structs, each with a Rust twin in `diagnostics::gpu_types` of the same size
// (`tests/layout.rs` compares them).

#import bevy_path_tracer::types::ShadingMaterial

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

/// The camera of the ray-throughput benchmark (`diagnostics::throughput`): the ray through the centre of
/// pixel (x, y) of a `size` image has direction forward + (2(x + ½)/w − 1)·right +
/// (1 − 2(y + ½)/h)·up, unnormalised. `seed` varies the secondary rays. 64 bytes.
struct ThroughputView {
    eye: vec3<f32>,
    seed: u32,
    forward: vec3<f32>,
    width: u32,
    right: vec3<f32>,
    height: u32,
    up: vec3<f32>,
    _pad: u32,
}

/// A primary hit kept for the secondary-ray dispatch: the offset origin of its secondary ray and
/// the facing geometric normal, octahedral in two unorm16 (`normal == NO_HIT`: the primary ray
/// missed, a value the encoding never produces). 16 bytes.
struct ThroughputHit {
    origin: vec3<f32>,
    normal: u32,
}

/// What `kernel_times.wgsl` sums: a trace pass's timestamps, one after each dispatch
/// (`diagnostics::kernel_times`). 16 bytes.
struct KernelTimeParams {
    /// Dispatches timed one by one: interval i runs from stamp i to stamp i + 1.
    timed: u32,
    /// 1 if one more stamp closes the dispatches after the timed ones (too many to time apart).
    tail: u32,
    /// Milliseconds per timestamp tick.
    period_ms: f32,
    spare: u32,
}

/// One query of the BSDF probe (`bsdf_probe.wgsl`): `lobe` is one of the `PROBE_LOBE_*`
/// values; the probe samples the lobe with `u` and evaluates it at `wi`. 128 bytes.
struct ProbeQuery {
    material: ShadingMaterial,
    wo: vec3<f32>,
    lobe: u32,
    wi: vec3<f32>,
    _pad: u32,
    u: vec3<f32>,
    _pad_u: u32,
}

/// The probe's answer: the sample (`sampled_*`), the lobe's eval and pdf at the sampled
/// direction (`resampled_*`, for agreement checks), and at the query's `wi` (`eval_f`,
/// `eval_pdf`). 80 bytes.
struct ProbeResult {
    sampled_wi: vec3<f32>,
    sampled_pdf: f32,
    sampled_f: vec3<f32>,
    sampled_flags: u32,
    resampled_f: vec3<f32>,
    resampled_pdf: f32,
    eval_f: vec3<f32>,
    eval_pdf: f32,
    _pad: vec4<f32>,
}

const PROBE_LOBE_LAMBERT: u32 = 0u;
const PROBE_LOBE_GGX: u32 = 1u;
const PROBE_LOBE_DIELECTRIC: u32 = 2u;
const PROBE_LOBE_THIN_DIELECTRIC: u32 = 3u;
const PROBE_LOBE_MATERIAL: u32 = 4u;
/// A deliberately wrong pairing for the χ² test's negative control: bounded VNDF samples with
/// the unbounded sampler's density.
const PROBE_LOBE_WRONG_PDF: u32 = 5u;
