//! The GPU's CWBVH node layout on the CPU: the node test's constants, the tree depth the
//! traversal stack must hold, and for the tests each child slot's kind and box and the shader's
//! node test mirrored in f32, so that they can walk the uploaded trees against brute force.

use crate::gpu_types::GpuCwbvhNode;
use bevy::prelude::*;

/// How far the traversal widens each quantised CWBVH child box, in grid cells, on every side
/// (`CWBVH_PAD` in `bvh.wgsl`). The grid's cells are powers of two, so obvhs's quantisation can
/// err only in its f32 subtraction of the node's corner, by an ulp of the node's extent (2⁻¹⁶
/// of a cell; `blas_covers_every_triangle_under_every_preset` finds every box outward even with
/// no widening), and the shader's slabs q·(cell/d) + (p − o)/d round by a few ulps of t, which
/// the exit scale covers, plus a few of the node's extent. 2⁻¹⁰ of a cell is sixteen times
/// that; with none, rays leak between the faces of an axis-aligned box on the grid
/// (`axis_aligned_box_on_the_grid_never_leaks` in `tests/traversal.rs`). A wider margin costs:
/// secondary rays start a few hundred ulps off the surface they leave, and once a flat child
/// box (an axis-aligned wall) is widened past that offset, every ray leaving the wall enters it
/// again. At 1/16 of a cell that was 6 % more triangle tests on tray-cornell's rays
/// (docs/notes/optimisation.md, "Kept").
#[cfg(any(test, feature = "testing"))]
pub const CWBVH_PAD: f32 = 1.0 / 1024.0;

/// 1 + 2γ(3): the factor on a slab test's exit distance that keeps it conservative under
/// rounding (Ize, "Robust BVH Ray Traversal", JCGT 2013; `SLAB_EXIT_SCALE` in `bvh.wgsl`).
#[cfg(any(test, feature = "testing"))]
pub const SLAB_EXIT_SCALE: f32 = 1.0000004;

/// Levels of a CWBVH, the root counting one.
pub(super) fn cwbvh_depth(nodes: &[GpuCwbvhNode]) -> usize {
    let mut depth = 1;
    let mut stack = vec![(0u32, 1usize)];
    while let Some((i, level)) = stack.pop() {
        depth = depth.max(level);
        let n = &nodes[i as usize];
        for c in 0..(n.e_imask >> 24).count_ones() {
            stack.push((n.child_base + c, level + 1));
        }
    }
    depth
}

#[cfg(test)]
/// Byte `slot` of a pair of words holding one byte per child slot.
fn slot_byte(words: [u32; 2], slot: usize) -> u32 {
    (words[slot / 4] >> (8 * (slot % 4))) & 0xff
}

#[cfg(test)]
/// What child `slot` of a CWBVH node holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum CwbvhChild {
    Empty,
    /// Node index, mesh-local.
    Inner(u32),
    /// `count` triangles from leaf-order index `first`.
    Leaf {
        first: u32,
        count: u32,
    },
}

#[cfg(test)]
/// Decodes child `slot` of `n` (obvhs's `child_meta`; see `GpuCwbvhNode::child_meta`).
pub(crate) fn cwbvh_child(n: &GpuCwbvhNode, slot: usize) -> CwbvhChild {
    let meta = slot_byte(n.child_meta, slot);
    if meta == 0 {
        CwbvhChild::Empty
    } else if meta >> 5 == 1 && meta & 0x1f >= 24 {
        let imask = n.e_imask >> 24;
        // Inner children are stored in slot order.
        CwbvhChild::Inner(n.child_base + (imask & ((1 << slot) - 1)).count_ones())
    } else {
        CwbvhChild::Leaf {
            first: n.triangle_base + (meta & 0x1f),
            count: (meta >> 5).count_ones(),
        }
    }
}

#[cfg(test)]
/// Child `slot`'s quantised box in world units, widened by [`CWBVH_PAD`] cells.
pub(crate) fn cwbvh_child_box(n: &GpuCwbvhNode, slot: usize) -> ([f64; 3], [f64; 3]) {
    let words = [[n.min_x, n.max_x], [n.min_y, n.max_y], [n.min_z, n.max_z]];
    let mut lo = [0.0; 3];
    let mut hi = [0.0; 3];
    for a in 0..3 {
        let cell = f32::from_bits(((n.e_imask >> (8 * a)) & 0xff) << 23) as f64;
        let pad = CWBVH_PAD as f64;
        lo[a] = n.p[a] as f64 + (slot_byte(words[a][0], slot) as f64 - pad) * cell;
        hi[a] = n.p[a] as f64 + (slot_byte(words[a][1], slot) as f64 + pad) * cell;
    }
    (lo, hi)
}

#[cfg(test)]
/// The shader's CWBVH child test (`intersect_cwbvh_node` in `bvh.wgsl`): the same slabs in the
/// node's grid, padding and exit scale included, in f32 (the shader reads q/255 and scales by
/// 255, so the last bit may differ): whether the ray enters child `slot` within [0, t_max].
fn cwbvh_child_hit(n: &GpuCwbvhNode, slot: usize, o: Vec3, inv_d: Vec3, t_max: f32) -> bool {
    let words = [[n.min_x, n.max_x], [n.min_y, n.max_y], [n.min_z, n.max_z]];
    let mut near = 0.0f32;
    let mut far = f32::INFINITY;
    for a in 0..3 {
        let cell = f32::from_bits(((n.e_imask >> (8 * a)) & 0xff) << 23);
        let scale = cell * inv_d[a];
        let offset = (n.p[a] - o[a]) * inv_d[a];
        let pad = CWBVH_PAD * scale.abs();
        let (mut q_near, mut q_far) = (
            slot_byte(words[a][0], slot) as f32,
            slot_byte(words[a][1], slot) as f32,
        );
        if inv_d[a] < 0.0 {
            std::mem::swap(&mut q_near, &mut q_far);
        }
        near = near.max(q_near.mul_add(scale, offset - pad));
        far = far.min(q_far.mul_add(scale, offset + pad));
    }
    near <= (far * SLAB_EXIT_SCALE).min(t_max)
}

#[cfg(test)]
/// Visits every leaf a ray can enter, in the GPU layout: the CPU mirror of the WGSL node test,
/// used to test the built trees against brute force.
pub(crate) fn for_each_leaf_hit(
    nodes: &[GpuCwbvhNode],
    o: Vec3,
    d: Vec3,
    t_max: f32,
    mut leaf: impl FnMut(u32, u32),
) {
    let inv_d = d.map(|x| if x.abs() < 1e-30 { 1e30 } else { 1.0 / x });
    let mut stack = vec![0u32];
    while let Some(i) = stack.pop() {
        let n = &nodes[i as usize];
        for slot in 0..8 {
            let child = cwbvh_child(n, slot);
            if child == CwbvhChild::Empty || !cwbvh_child_hit(n, slot, o, inv_d, t_max) {
                continue;
            }
            match child {
                CwbvhChild::Inner(c) => stack.push(c),
                CwbvhChild::Leaf { first, count } => leaf(first, count),
                CwbvhChild::Empty => {}
            }
        }
    }
}
