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
//! costs 6 % (docs/BENCHMARKS.md, "Notes table"). Regenerating across several pixels per thread
//! was measured as well and not kept.

use bevy::prelude::*;
use bevy::render::extract_resource::ExtractResource;

/// Threads per trace workgroup (`@workgroup_size(64)` in `path_trace.wgsl`).
pub const TRACE_WORKGROUP_SIZE: u32 = 64;

/// How many threads a trace dispatch aims for: images with fewer pixels than this share each
/// pixel's samples between several threads. The default, 2¹⁸, is about what a large desktop GPU
/// keeps resident (an H100: 132 SMs × 2048). Set it lower for a small GPU; it does not change
/// the image beyond rounding.
#[derive(Resource, ExtractResource, Clone, Copy, Debug, PartialEq, Eq, Reflect)]
#[reflect(Resource, Default, Clone)]
pub struct PathTracerDispatch {
    pub target_threads: u32,
}

impl Default for PathTracerDispatch {
    fn default() -> Self {
        Self {
            target_threads: 1 << 18,
        }
    }
}

/// The layout of one trace dispatch over `blocks` pixel blocks with `samples` samples each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TraceLayout {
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
    pub fn new(blocks: u32, samples: u32, target_threads: u32) -> Self {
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
    pub fn tile_height(&self) -> u32 {
        TRACE_WORKGROUP_SIZE / self.sample_lanes / self.tile_width
    }

    /// Workgroups that cover a grid of `blocks` blocks.
    pub fn workgroups(&self, blocks: UVec2) -> UVec2 {
        UVec2::new(
            blocks.x.div_ceil(self.tile_width),
            blocks.y.div_ceil(self.tile_height()),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
