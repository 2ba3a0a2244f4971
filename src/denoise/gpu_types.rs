//! Rust twins of the structs in `denoise/shaders/denoise.wgsl`, as `crate::gpu_types` holds the
//! tracer's: same names without the `Gpu` prefix, same fields in the same order, explicit
//! padding, sizes asserted here and compared against the WGSL by the layout test.

use bytemuck::{Pod, Zeroable};

/// Side of the square tiles over which the temporal gradient is measured (`TILE_SIZE` in
/// `denoise.wgsl`, the tile pass's workgroup).
pub const TILE_SIZE: u32 = 8;
/// Tiles of [`TILE_SIZE`]² pixels covering a view of `size` pixels.
pub(crate) fn tile_grid(size: bevy::math::UVec2) -> bevy::math::UVec2 {
    (size + TILE_SIZE - 1) / TILE_SIZE
}

/// `DenoiseParams::iteration_flags`: the first à-trous iteration, whose output is the history.
pub(crate) const ITERATION_FIRST: u32 = 1;
/// `DenoiseParams::iteration_flags`: the last one, which writes the image shown.
pub(crate) const ITERATION_LAST: u32 = 2;

/// See `DenoiseParams` in `denoise.wgsl`. 256 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub(crate) struct GpuDenoiseParams {
    pub world_from_clip: [[f32; 4]; 4],
    pub previous_world_from_clip: [[f32; 4]; 4],
    pub previous_clip_from_world: [[f32; 4]; 4],
    pub size: [u32; 2],
    pub tiles: [u32; 2],
    pub footprint: [f32; 2],
    pub samples: u32,
    pub history_valid: u32,
    pub max_history: f32,
    pub gradient_tolerance: f32,
    pub step: u32,
    pub iteration_flags: u32,
    pub _pad: [u32; 4],
}

/// See `InstanceMotion` in `denoise.wgsl`. 64 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub(crate) struct GpuInstanceMotion {
    pub previous_from_current: [[f32; 4]; 3],
    pub object: u32,
    pub _pad: [u32; 3],
}

const _: () = assert!(size_of::<GpuDenoiseParams>() == 256);
const _: () = assert!(size_of::<GpuInstanceMotion>() == 64);

/// Every denoiser struct's WGSL name and Rust size, for the layout test.
#[cfg(feature = "testing")]
pub const DENOISE_LAYOUTS: &[(&str, usize)] = &[
    ("DenoiseParams", size_of::<GpuDenoiseParams>()),
    ("InstanceMotion", size_of::<GpuInstanceMotion>()),
];
