//! The top-level structure: a BVH2 over the instances' world bounds, flattened depth first with
//! both children's boxes in the parent.

use super::{BvhError, TLAS_STACK_SIZE, vec3a};
use crate::gpu_types::GpuBvhNode;
use bevy::prelude::*;
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::{Bvh2, builder::build_bvh2},
};
use std::time::Duration;

/// Where empty children are parked: a point box beyond `RAY_T_FAR` (1e30) from any origin the
/// tracer uses, so the slab test rejects it without a special case in the hot loop.
pub(super) const EMPTY_CHILD_POSITION: f32 = 1e35;

/// The top-level structure over instance bounds.
#[derive(Clone, Debug, Default)]
pub(crate) struct Tlas {
    pub nodes: Vec<GpuBvhNode>,
    /// Leaf order: position `i` of the GPU instance array holds input instance `order[i]`.
    pub order: Vec<u32>,
    pub depth: usize,
}

/// Builds the TLAS over world-space instance bounds `(min, max)`. An empty list gives a tree that
/// no ray enters.
pub(crate) fn build_tlas(bounds: &[(Vec3, Vec3)]) -> Result<Tlas, BvhError> {
    if bounds.is_empty() {
        return Ok(Tlas {
            nodes: vec![empty_root()],
            order: Vec::new(),
            depth: 1,
        });
    }
    let aabbs: Vec<Aabb> = bounds
        .iter()
        .map(|(lo, hi)| Aabb::new(vec3a(*lo), vec3a(*hi)))
        .collect();
    let params = BvhBuildParams {
        max_prims_per_leaf: 1,
        ..BvhBuildParams::fast_build()
    };
    let bvh = build_bvh2(&aabbs, params, &mut Duration::default());
    let (nodes, depth) = flatten(&bvh);
    if depth >= TLAS_STACK_SIZE {
        return Err(BvhError::TooDeep {
            depth,
            limit: TLAS_STACK_SIZE - 1,
        });
    }
    Ok(Tlas {
        nodes,
        order: bvh.primitive_indices.clone(),
        depth,
    })
}

fn empty_child() -> ([f32; 3], [f32; 3], u32, u32) {
    ([EMPTY_CHILD_POSITION; 3], [EMPTY_CHILD_POSITION; 3], 0, 1)
}

fn empty_root() -> GpuBvhNode {
    let (lo, hi, index, count) = empty_child();
    GpuBvhNode {
        left_min: lo,
        left_index: index,
        left_max: hi,
        left_count: count,
        right_min: lo,
        right_index: index,
        right_max: hi,
        right_count: count,
    }
}

/// Re-lays an obvhs BVH2 out depth first with both children's boxes in the parent. Returns the
/// nodes and the tree's depth in GPU nodes. A root that is itself a leaf becomes one node with
/// the leaf on the left and an empty child on the right.
fn flatten(bvh: &Bvh2) -> (Vec<GpuBvhNode>, usize) {
    let Some(root) = bvh.nodes.first() else {
        return (vec![empty_root()], 1);
    };
    let child = |index: u32| {
        let n = &bvh.nodes[index as usize];
        (
            n.aabb.min.to_array(),
            n.aabb.max.to_array(),
            n.first_index,
            n.prim_count,
        )
    };
    if root.prim_count > 0 {
        let (lo, hi, first, count) = child(0);
        let mut node = empty_root();
        node.left_min = lo;
        node.left_max = hi;
        node.left_index = first;
        node.left_count = count;
        return (vec![node], 1);
    }
    let mut out = vec![GpuBvhNode::default()];
    // (obvhs node, GPU slot, depth)
    let mut stack = vec![(0u32, 0usize, 1usize)];
    let mut depth = 1;
    while let Some((source, slot, level)) = stack.pop() {
        depth = depth.max(level);
        let first = bvh.nodes[source as usize].first_index;
        let mut sides = [(0u32, 0u32, [0.0; 3], [0.0; 3]); 2];
        for (side, child_index) in [first, first + 1].into_iter().enumerate() {
            let (lo, hi, child_first, count) = child(child_index);
            let index = if count > 0 {
                child_first
            } else {
                out.push(GpuBvhNode::default());
                let gpu = out.len() - 1;
                stack.push((child_index, gpu, level + 1));
                gpu as u32
            };
            sides[side] = (index, count, lo, hi);
        }
        out[slot] = GpuBvhNode {
            left_min: sides[0].2,
            left_index: sides[0].0,
            left_max: sides[0].3,
            left_count: sides[0].1,
            right_min: sides[1].2,
            right_index: sides[1].0,
            right_max: sides[1].3,
            right_count: sides[1].1,
        };
    }
    (out, depth)
}
