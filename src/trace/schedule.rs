//! How a trace dispatch spreads its paths over GPU threads.
//!
//! A small image has too few pixels to fill a large GPU: a 64² image is 4096 threads, where an
//! H100 keeps about 270 000 resident. So there several threads ("lanes") share a pixel's samples
//! of the frame and the workgroup sums them; large images keep one thread per pixel.
//!
//! Sample i of a pixel draws the same random numbers whatever the layout, so the image does not
//! depend on it beyond the order of floating-point sums.
//!
//! Within a thread, the next sample starts as soon as a path ends (path regeneration; Novák,
//! Havran and Dachsbacher, "Path Regeneration for Interactive Path Tracing", Eurographics 2010
//! short papers), so a warp waits for the longest *sum* of its lanes' path lengths rather than
//! for the longest path of every sample. Measured on an H100 at 1080p, 16 samples per frame:
//! 19 % less time per sample; at 1 sample per frame, where nothing is regenerated, the loop
//! costs 6 % (docs/notes/optimisation.md, "The path tracer"). Regenerating across several pixels per thread
//! was measured as well and not kept.
//!
//! That is the megakernel schedule. The wavefront schedule (`TraceSchedule::Wavefront`)
//! instead keeps a wave of paths in GPU memory and runs each bounce as separate kernels: trace
//! every live path's ray, together with the previous bounce's shadow rays, then shade the hits
//! (queueing shadow rays and the surviving paths). Traversal then runs without the shading state
//! live beside it, and queue compaction keeps every warp busy with live paths. [`WaveLayout`] sizes the waves.

use bevy::prelude::*;

/// Threads per trace workgroup (`@workgroup_size(64)` in `path_trace.wgsl`).
pub(crate) const TRACE_WORKGROUP_SIZE: u32 = 64;

/// Storage buffers the wavefront kernels bind in one stage: seven for the scene, one for
/// accumulation, four for paths in flight and one for indirect dispatch arguments.
pub(crate) const WAVEFRONT_STORAGE_BUFFERS: u32 = 13;

/// Bytes of the wavefront schedule's control header before its queues (`WaveControl`).
pub(crate) const WAVE_CONTROL_HEADER_BYTES: u64 = 32;
/// Bytes of the wavefront schedule's indirect dispatch arguments (`WaveArgs`).
pub(crate) const WAVE_ARGS_BYTES: u64 = 32;
/// Bytes of one path in flight (`PathState`).
pub(crate) const WAVE_PATH_BYTES: u64 = 80;
/// Bytes of one closest hit (`RayHit`).
pub(crate) const WAVE_HIT_BYTES: u64 = 24;
/// Bytes of one path's queue entries: one in each of the two path queues and one in the shadow
/// queue (`WaveControl::entries`).
pub(crate) const WAVE_QUEUE_BYTES: u64 = 12;
/// Bytes of one queued shadow ray (`ShadowRay`).
pub(crate) const WAVE_SHADOW_RAY_BYTES: u64 = 48;
/// The most paths one wave holds: its shade dispatch must stay within 65 535 workgroups (the
/// trace dispatch, with up to twice as many threads, spreads over y).
pub(crate) const MAX_WAVE_PATHS: u32 = 65_535 * TRACE_WORKGROUP_SIZE;

/// How one frame of the wavefront schedule splits its paths into waves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WaveLayout {
    /// Paths per wave; the last wave may hold fewer.
    pub wave_paths: u32,
    pub waves: u32,
    /// Shadow rays each path vertex can queue.
    pub shadow_slots: u32,
}

impl WaveLayout {
    /// The layout for `paths` paths whose vertices queue up to `shadow_slots` shadow rays,
    /// within `memory` bytes and within `max_binding` bytes for any one buffer.
    pub(crate) fn new(paths: u64, shadow_slots: u32, memory: u64, max_binding: u64) -> Self {
        let shadow_slots = shadow_slots.max(1);
        let per_path = Self::bytes_per_path(shadow_slots);
        let shadow_bytes = WAVE_SHADOW_RAY_BYTES * shadow_slots as u64;
        let fit = (memory / per_path)
            .min(max_binding / WAVE_PATH_BYTES)
            .min(max_binding / shadow_bytes)
            .min(max_binding.saturating_sub(WAVE_CONTROL_HEADER_BYTES) / WAVE_QUEUE_BYTES)
            .clamp(1, MAX_WAVE_PATHS as u64);
        let wave_paths = paths.clamp(1, fit) as u32;
        Self {
            wave_paths,
            waves: paths.div_ceil(wave_paths as u64) as u32,
            shadow_slots,
        }
    }

    /// GPU bytes one path in flight takes: its state, its hit, three queue entries and its
    /// shadow-ray slots.
    pub fn bytes_per_path(shadow_slots: u32) -> u64 {
        WAVE_PATH_BYTES
            + WAVE_HIT_BYTES
            + WAVE_QUEUE_BYTES
            + WAVE_SHADOW_RAY_BYTES * shadow_slots as u64
    }

    /// Workgroups of one thread per path of a wave.
    pub(crate) fn path_workgroups(&self) -> u32 {
        self.wave_paths.div_ceil(TRACE_WORKGROUP_SIZE)
    }

    /// The gather kernel's grid: one thread per block, in rows of at most 65 535 workgroups.
    pub(crate) fn gather_workgroups(blocks: u32) -> UVec2 {
        let groups = blocks.div_ceil(TRACE_WORKGROUP_SIZE).max(1);
        let rows = groups.div_ceil(65_535);
        UVec2::new(groups.div_ceil(rows), rows)
    }
}

/// The layout of one trace dispatch over `blocks` pixel blocks with `samples` samples each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct TraceLayout {
    /// Threads that split each block's samples: a power of two from 1 to 64, at most
    /// `samples`, so no lane is left without a sample.
    pub sample_lanes: u32,
    /// Blocks per row of the tile a workgroup covers; the `64 / sample_lanes` blocks are laid
    /// out as square as powers of two allow (8×8, 8×4, 4×4, … 1×1), which keeps a warp's rays
    /// coherent.
    pub tile_width: u32,
}

impl TraceLayout {
    /// The smallest number of lanes that reaches `target_threads`.
    pub(crate) fn new(blocks: u32, samples: u32, target_threads: u32) -> Self {
        let mut lanes = 1u32;
        while lanes < TRACE_WORKGROUP_SIZE
            && lanes * 2 <= samples
            && blocks.saturating_mul(lanes) < target_threads
        {
            lanes *= 2;
        }
        let tile_blocks = TRACE_WORKGROUP_SIZE / lanes;
        Self {
            sample_lanes: lanes,
            tile_width: 1 << tile_blocks.trailing_zeros().div_ceil(2),
        }
    }

    /// Rows of the tile a workgroup covers.
    pub(crate) fn tile_height(&self) -> u32 {
        TRACE_WORKGROUP_SIZE / self.sample_lanes / self.tile_width
    }

    /// Workgroups that cover a grid of `blocks` blocks.
    pub(crate) fn workgroups(&self, blocks: UVec2) -> UVec2 {
        UVec2::new(
            blocks.x.div_ceil(self.tile_width),
            blocks.y.div_ceil(self.tile_height()),
        )
    }
}

/// One dispatch of a wave of the wavefront schedule (`wavefront.wgsl`), in the order
/// [`wave_kernels`] lists them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum WaveKernel {
    /// Paths started at the camera (`wave_generate`).
    Generate,
    /// The camera rays' traversal (the first `wave_trace` of a wave).
    CameraRays,
    /// Every later `wave_trace`: a bounce's shadow rays and the next bounce's rays.
    Trace,
    /// Scattering at the hits, light sampling included (`wave_shade`).
    Shade,
    /// The single-thread queue swap between bounces (`wave_advance`).
    Advance,
    /// The wave's samples added to the image (`wave_gather`).
    Gather,
    /// The single-thread start of the next wave (`wave_next`).
    Next,
}

/// The kernels of one wave at `max_bounces`, in the order the trace pass dispatches them:
/// generate and the camera rays; shade, advance and trace for each bounce but the last, which
/// has no trace (`shade_hit` ends every path there); gather and next.
pub(crate) fn wave_kernels(max_bounces: u32) -> impl Iterator<Item = WaveKernel> {
    use WaveKernel::*;
    [Generate, CameraRays]
        .into_iter()
        .chain((0..max_bounces).flat_map(|_| [Shade, Advance, Trace]))
        .chain([Shade, Advance, Gather, Next])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wave_dispatches_three_kernels_a_bounce_between_its_ends() {
        use WaveKernel::*;
        let k: Vec<WaveKernel> = wave_kernels(2).collect();
        assert_eq!(
            k,
            [
                Generate, CameraRays, Shade, Advance, Trace, Shade, Advance, Trace, Shade, Advance,
                Gather, Next
            ]
        );
        assert_eq!(wave_kernels(0).count(), 6);
        assert_eq!(wave_kernels(8).count(), 30);
    }

    #[test]
    fn waves_fit_their_memory_and_cover_every_path() {
        let hd = 1920 * 1080;
        let one = WaveLayout::new(hd, 1, 768 << 20, 2 << 30);
        assert_eq!((one.wave_paths, one.waves), (hd as u32, 1));
        let sixteen = WaveLayout::new(16 * hd, 3, 768 << 20, 2 << 30);
        let per_path = WaveLayout::bytes_per_path(3);
        assert!(sixteen.wave_paths as u64 * per_path <= 768 << 20);
        assert!(sixteen.waves as u64 * sixteen.wave_paths as u64 >= 16 * hd);
        assert!((sixteen.waves as u64 - 1) * (sixteen.wave_paths as u64) < 16 * hd);
        // A 128 MiB binding limit (lavapipe) caps the path buffer.
        let small = WaveLayout::new(hd, 1, 1 << 40, 128 << 20);
        assert!(small.wave_paths as u64 * WAVE_PATH_BYTES <= 128 << 20);
        assert!(WaveLayout::new(u64::MAX / 2, 1, 1 << 50, 1 << 50).wave_paths <= MAX_WAVE_PATHS);
        assert_eq!(WaveLayout::new(0, 0, 0, 0).wave_paths, 1);
        assert_eq!(WaveLayout::new(10, 0, 1 << 20, 1 << 20).shadow_slots, 1);
    }

    #[test]
    fn gather_grid_covers_every_block() {
        for blocks in [1u32, 63, 64, 65, 1920 * 1080, 3840 * 2160, 7680 * 4320] {
            let g = WaveLayout::gather_workgroups(blocks);
            assert!(g.x <= 65_535 && g.y <= 65_535, "{blocks} {g}");
            assert!(g.x * g.y * TRACE_WORKGROUP_SIZE >= blocks, "{blocks} {g}");
        }
    }

    const TARGET: u32 = 1 << 18;

    #[test]
    fn lanes_fill_the_target_without_idle_lanes() {
        let lanes = |blocks, samples| TraceLayout::new(blocks, samples, TARGET).sample_lanes;
        assert_eq!(lanes(1920 * 1080, 16), 1);
        // 64² blocks: 64 lanes reach 2¹⁸ threads, if there are 64 samples to share.
        assert_eq!(lanes(64 * 64, 256), 64);
        assert_eq!(lanes(64 * 64, 16), 16);
        assert_eq!(lanes(64 * 64, 5), 4);
        assert_eq!(lanes(64 * 64, 1), 1);
        assert_eq!(lanes(256 * 256, 64), 4);
        assert_eq!(lanes(512 * 512, 64), 1);
        assert_eq!(lanes(1, u32::MAX), TRACE_WORKGROUP_SIZE);
        assert_eq!(lanes(0, 0), 1);
        assert_eq!(TraceLayout::new(64 * 64, 64, 0).sample_lanes, 1);
    }

    #[test]
    fn tiles_cover_the_workgroup_and_the_image() {
        for blocks in [1, 100, 4096, 65536, 1 << 20] {
            for samples in [1, 3, 16, 64, 1000] {
                let l = TraceLayout::new(blocks, samples, TARGET);
                let (w, h) = (l.tile_width, l.tile_height());
                assert_eq!(w * h * l.sample_lanes, TRACE_WORKGROUP_SIZE, "{l:?}");
                assert!(w >= h && w <= 2 * h, "{l:?}");
                let side = blocks.isqrt().max(1);
                let grid = UVec2::new(side, blocks.div_ceil(side));
                let groups = l.workgroups(grid);
                assert!(
                    groups.x * w >= grid.x && groups.y * h >= grid.y,
                    "{l:?} {grid}"
                );
                // No more than one row and one column of workgroups beyond the image.
                assert!(
                    (groups.x - 1) * w < grid.x && (groups.y - 1) * h < grid.y,
                    "{l:?} {grid}"
                );
            }
        }
        assert_eq!(TraceLayout::new(1 << 20, 1, TARGET).tile_width, 8);
        assert_eq!(TraceLayout::new(1, 64, TARGET).tile_width, 1);
    }
}
