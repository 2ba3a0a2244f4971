//! Rust twins of the diagnostics' WGSL structs (`diagnostics/shaders/types.wgsl`), and of the
//! product's `ShadingMaterial`, which only the BSDF probe fills from the CPU.

use bytemuck::{Pod, Zeroable};

/// See `CastRay` in `types.wgsl`. 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCastRay {
    pub origin: [f32; 3],
    pub t_max: f32,
    pub direction: [f32; 3],
    pub _pad: u32,
}

/// See `CastHit` in `types.wgsl`. 24 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCastHit {
    pub t: f32,
    pub instance: u32,
    pub triangle: u32,
    pub _pad: u32,
    pub barycentrics: [f32; 2],
}

/// See `ThroughputView` in `types.wgsl`. 64 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuThroughputView {
    pub eye: [f32; 3],
    pub seed: u32,
    pub forward: [f32; 3],
    pub width: u32,
    pub right: [f32; 3],
    pub height: u32,
    pub up: [f32; 3],
    pub _pad: u32,
}

/// See `ThroughputHit` in `types.wgsl`. 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuThroughputHit {
    pub origin: [f32; 3],
    pub normal: u32,
}

/// See `KernelTimeParams` in `types.wgsl`. 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuKernelTimeParams {
    pub timed: u32,
    pub tail: u32,
    pub period_ms: f32,
    pub _pad: u32,
}

/// See `ShadingMaterial` in `types.wgsl`. 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuShadingMaterial {
    pub base_color: [f32; 3],
    pub alpha: f32,
    pub diffuse: [f32; 3],
    pub perceptual_roughness: f32,
    pub normal_reflectance: [f32; 3],
    pub transmission: f32,
    pub diffuse_transmission: [f32; 3],
    pub eta: f32,
    pub thin: u32,
    pub _pad: [u32; 3],
}

/// See `ProbeQuery` in `types.wgsl`. 128 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuProbeQuery {
    pub material: GpuShadingMaterial,
    pub wo: [f32; 3],
    pub lobe: u32,
    pub wi: [f32; 3],
    pub _pad: u32,
    pub u: [f32; 3],
    pub _pad_u: u32,
}

/// See `ProbeResult` in `types.wgsl`. 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuProbeResult {
    pub sampled_wi: [f32; 3],
    pub sampled_pdf: f32,
    pub sampled_f: [f32; 3],
    pub sampled_flags: u32,
    pub resampled_f: [f32; 3],
    pub resampled_pdf: f32,
    pub eval_f: [f32; 3],
    pub eval_pdf: f32,
    pub _pad: [f32; 4],
}

/// `ProbeQuery::lobe`: Lambert reflection with albedo `material.diffuse`.
pub const PROBE_LOBE_LAMBERT: u32 = 0;
/// `ProbeQuery::lobe`: GGX reflection (bounded VNDF), F0 `material.normal_reflectance`.
pub const PROBE_LOBE_GGX: u32 = 1;
/// `ProbeQuery::lobe`: rough dielectric with `material.eta`.
pub const PROBE_LOBE_DIELECTRIC: u32 = 2;
/// `ProbeQuery::lobe`: thin-walled dielectric of index `material.eta`.
pub const PROBE_LOBE_THIN_DIELECTRIC: u32 = 3;
/// `ProbeQuery::lobe`: the whole StandardMaterial BSDF.
pub const PROBE_LOBE_MATERIAL: u32 = 4;
/// `ProbeQuery::lobe`: GGX samples reported with the unbounded sampler's pdf (a negative
/// control: statistics must reject it).
pub const PROBE_LOBE_WRONG_PDF: u32 = 5;
/// `BsdfSample::flags`: reflection.
pub const BSDF_FLAG_REFLECTION: u32 = 1;
/// `BsdfSample::flags`: transmission.
pub const BSDF_FLAG_TRANSMISSION: u32 = 2;
/// `BsdfSample::flags`: a delta lobe.
pub const BSDF_FLAG_DELTA: u32 = 4;

const _: () = assert!(size_of::<GpuShadingMaterial>() == 80);
const _: () = assert!(size_of::<GpuProbeQuery>() == 128);
const _: () = assert!(size_of::<GpuProbeResult>() == 80);
const _: () = assert!(size_of::<GpuCastRay>() == 32);
const _: () = assert!(size_of::<GpuCastHit>() == 24);
const _: () = assert!(size_of::<GpuThroughputView>() == 64);
const _: () = assert!(size_of::<GpuThroughputHit>() == 16);
const _: () = assert!(size_of::<GpuKernelTimeParams>() == 16);

/// Every diagnostics struct's WGSL name and Rust size, for the layout test.
pub const DIAGNOSTIC_LAYOUTS: &[(&str, usize)] = &[
    ("CastRay", size_of::<GpuCastRay>()),
    ("CastHit", size_of::<GpuCastHit>()),
    ("ThroughputView", size_of::<GpuThroughputView>()),
    ("ThroughputHit", size_of::<GpuThroughputHit>()),
    ("KernelTimeParams", size_of::<GpuKernelTimeParams>()),
    ("ShadingMaterial", size_of::<GpuShadingMaterial>()),
    ("ProbeQuery", size_of::<GpuProbeQuery>()),
    ("ProbeResult", size_of::<GpuProbeResult>()),
];
