//! obvhs's BVH2 → CWBVH conversion spread over threads, for large meshes.

use bevy::platform::collections::HashMap;
use obvhs::{
    BvhBuildParams,
    bvh2::{Bvh2, node::Bvh2Node, reinsertion::ReinsertionOptimizer},
    cwbvh::{CwBvh, builder::build_cwbvh_from_tris, bvh2_to_cwbvh::bvh2_to_cwbvh, node::CwBvhNode},
    ploc::PlocBuilder,
    triangle::Triangle,
};
use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::time::Duration;

/// Meshes with at least this many triangles convert their BVH2 into a CWBVH in parallel.
pub(super) const PARALLEL_CONVERSION_TRIANGLES: usize = 1 << 16;
/// How many subtrees a parallel conversion cuts the BVH2 into: enough for every core of a large
/// machine, few enough that the tree above the cut stays a small serial step.
const CONVERSION_SUBTREES: usize = 256;

/// obvhs's CWBVH build (`build_cwbvh_from_tris`: PLOC, reinsertion, then the SAH-optimal
/// BVH2 → CWBVH conversion of Ylitie et al. 2017, section 4.1), with the conversion, which obvhs
/// runs on one thread, spread over subtrees for meshes of `min_parallel` triangles or more (see
/// [`convert_in_subtrees`]). Spatial splits keep obvhs's own path.
pub(super) fn build_cwbvh(tris: &[Triangle], params: BvhBuildParams, min_parallel: usize) -> CwBvh {
    if params.pre_split || tris.len() < min_parallel {
        return build_cwbvh_from_tris(tris, params, &mut Duration::default());
    }
    let mut bvh2 = PlocBuilder::with_capacity(tris.len()).build(
        params.ploc_search_distance,
        tris,
        (0..tris.len() as u32).collect(),
        params.sort_precision,
        params.search_depth_threshold,
    );
    ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None);
    convert_in_subtrees(
        &bvh2,
        params.max_prims_per_leaf.clamp(1, 3),
        CONVERSION_SUBTREES,
    )
}

/// Leaves under each BVH2 node. The top levels split over threads (a serial pass took 0.44 s
/// of an 8.4 M-triangle build on 16 cores); below them, each subtree counts with an explicit
/// stack, so no tree is too deep for it.
pub(super) fn leaf_counts(nodes: &[Bvh2Node]) -> Vec<u32> {
    use std::sync::atomic::{AtomicU32, Ordering::Relaxed};
    const PARALLEL_LEVELS: u32 = 10;
    fn serial(nodes: &[Bvh2Node], root: u32, out: &[AtomicU32]) -> u32 {
        let mut stack = vec![(root, false)];
        while let Some((i, children_done)) = stack.pop() {
            let n = &nodes[i as usize];
            let count = if n.is_leaf() {
                1
            } else if children_done {
                out[n.first_index as usize].load(Relaxed)
                    + out[n.first_index as usize + 1].load(Relaxed)
            } else {
                stack.extend([
                    (i, true),
                    (n.first_index, false),
                    (n.first_index + 1, false),
                ]);
                continue;
            };
            out[i as usize].store(count, Relaxed);
        }
        out[root as usize].load(Relaxed)
    }
    fn split(nodes: &[Bvh2Node], i: u32, level: u32, out: &[AtomicU32]) -> u32 {
        let n = &nodes[i as usize];
        if n.is_leaf() || level >= PARALLEL_LEVELS {
            return serial(nodes, i, out);
        }
        let (a, b) = rayon::join(
            || split(nodes, n.first_index, level + 1, out),
            || split(nodes, n.first_index + 1, level + 1, out),
        );
        out[i as usize].store(a + b, Relaxed);
        a + b
    }
    let out: Vec<AtomicU32> = (0..nodes.len()).map(|_| AtomicU32::new(0)).collect();
    if !nodes.is_empty() {
        split(nodes, 0, 0, &out);
    }
    out.into_iter().map(AtomicU32::into_inner).collect()
}

/// Converts a BVH2 with one primitive per leaf into a CWBVH by cutting it into about `subtrees`
/// subtrees (repeatedly splitting the one with the most leaves), converting each on its own
/// thread, converting the tree above the cut with the subtrees as its primitives, and then
/// grafting each subtree's root into the slot its leaf had. The conversion's cost model decides
/// each node from its own subtree only, so the subtrees come out as the whole-tree conversion
/// would make them; only the nodes just above the cut may group differently.
fn convert_in_subtrees(bvh2: &Bvh2, max_prims: u32, subtrees: usize) -> CwBvh {
    let nodes = &bvh2.nodes;
    let whole = || bvh2_to_cwbvh(bvh2, max_prims, true, false);
    if nodes.is_empty() || nodes[0].is_leaf() {
        return whole();
    }
    let leaves = leaf_counts(nodes);
    let mut frontier = BinaryHeap::from([(leaves[0], 0u32)]);
    while frontier.len() < subtrees {
        let Some(&(count, i)) = frontier.peek() else {
            break;
        };
        if count <= 1 {
            break;
        }
        frontier.pop();
        let first = nodes[i as usize].first_index;
        frontier.push((leaves[first as usize], first));
        frontier.push((leaves[first as usize + 1], first + 1));
    }
    let roots: Vec<u32> = frontier.into_iter().map(|(_, i)| i).collect();
    if roots.len() < 2 {
        return whole();
    }
    let parts: Vec<CwBvh> = roots
        .par_iter()
        .map(|&root| bvh2_to_cwbvh(&subtree(bvh2, root, None), max_prims, true, false))
        .collect();
    let cut: HashMap<u32, u32> = roots
        .iter()
        .enumerate()
        .map(|(s, &r)| (r, s as u32))
        .collect();
    // One primitive per leaf above the cut, so that every leaf slot is one subtree.
    let top = bvh2_to_cwbvh(&subtree(bvh2, 0, Some(&cut)), 1, true, false);

    let mut primitive_base = Vec::with_capacity(parts.len());
    let mut primitive_indices = Vec::new();
    for part in &parts {
        primitive_base.push(primitive_indices.len() as u32);
        primitive_indices.extend_from_slice(&part.primitive_indices);
    }
    // Lay the top tree out again with each node's subtree slots turned into inner children,
    // stored, as every inner child, contiguously in slot order.
    let mut out = vec![CwBvhNode::default()];
    let mut grafts = Vec::new();
    let mut stack = vec![(0u32, 0u32)];
    while let Some((t, at)) = stack.pop() {
        let mut node = top.nodes[t as usize];
        let block = out.len() as u32;
        let mut inner = node.child_base_idx;
        let mut k = 0;
        for slot in 0..8 {
            let meta = node.child_meta[slot];
            if meta == 0 {
                continue;
            }
            if node.imask & (1 << slot) != 0 {
                stack.push((inner, block + k));
                inner += 1;
            } else {
                let leaf = node.primitive_base_idx + (meta & 0x1f) as u32;
                grafts.push((top.primitive_indices[leaf as usize], block + k));
            }
            out.push(CwBvhNode::default());
            node.child_meta[slot] = (24 + slot as u8) | 0b0010_0000;
            node.imask |= 1 << slot;
            k += 1;
        }
        node.child_base_idx = block;
        node.primitive_base_idx = 0;
        out[at as usize] = node;
    }
    for (s, at) in grafts {
        let part = &parts[s as usize];
        // The part's node i ≥ 1 lands at region + i − 1; its root at `at`.
        let region = out.len() as u32;
        let place = |mut n: CwBvhNode| {
            n.child_base_idx = region + n.child_base_idx.saturating_sub(1);
            n.primitive_base_idx += primitive_base[s as usize];
            n
        };
        out[at as usize] = place(part.nodes[0]);
        out.extend(part.nodes[1..].iter().map(|&n| place(n)));
    }
    CwBvh {
        nodes: out,
        primitive_indices,
        total_aabb: *nodes[0].aabb(),
        exact_node_aabbs: None,
        uses_spatial_splits: false,
    }
}

/// The subtree of `bvh2` under `root` as a BVH2 of its own. With `cut`, the nodes it names
/// become one-primitive leaves whose primitive is the value it maps them to.
fn subtree(bvh2: &Bvh2, root: u32, cut: Option<&HashMap<u32, u32>>) -> Bvh2 {
    let mut nodes = vec![bvh2.nodes[root as usize]];
    let mut primitive_indices = Vec::new();
    let mut stack = vec![(root, 0usize)];
    while let Some((source, at)) = stack.pop() {
        let n = &bvh2.nodes[source as usize];
        let aabb = *n.aabb();
        if let Some(&s) = cut.and_then(|c| c.get(&source)) {
            nodes[at] = Bvh2Node::new(aabb, 1, primitive_indices.len() as u32);
            primitive_indices.push(s);
        } else if n.is_leaf() {
            nodes[at] = Bvh2Node::new(aabb, n.prim_count, primitive_indices.len() as u32);
            let first = n.first_index as usize;
            primitive_indices
                .extend_from_slice(&bvh2.primitive_indices[first..first + n.prim_count as usize]);
        } else {
            let children = nodes.len();
            nodes.extend([Bvh2Node::default(); 2]);
            nodes[at] = Bvh2Node::new(aabb, 0, children as u32);
            stack.extend([(n.first_index, children), (n.first_index + 1, children + 1)]);
        }
    }
    Bvh2 {
        nodes,
        primitive_indices,
        ..Default::default()
    }
}
