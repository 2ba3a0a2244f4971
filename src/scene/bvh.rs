//! BLAS and TLAS construction with obvhs. BLASes are compressed 8-wide BVHs (obvhs's CWBVH,
//! uploaded as built); the TLAS, over a handful of instances, is a BVH2 flattened into the
//! GPU's two-children-per-node layout.
//!
//! obvhs 0.4 uses glam 0.34 while Bevy 0.19 uses glam 0.32; positions cross that boundary as
//! plain arrays here, so no other module sees obvhs's types.

use super::mesh::{MeshGeometry, encode_octahedral, encode_tangent};
use crate::gpu_types::{GpuBvhNode, GpuCwbvhNode, GpuTriangle, GpuVertex};
use bevy::prelude::*;
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    bvh2::{Bvh2, builder::build_bvh2, node::Bvh2Node, reinsertion::ReinsertionOptimizer},
    cwbvh::{CwBvh, builder::build_cwbvh_from_tris, bvh2_to_cwbvh::bvh2_to_cwbvh, node::CwBvhNode},
    ploc::PlocBuilder,
    triangle::Triangle,
};
use obvhs_glam::Vec3A;
use rayon::prelude::*;
use std::collections::{BinaryHeap, HashMap};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The largest stacks of the WGSL traversal loops (`bvh.wgsl`; scenes get smaller ones sized to
/// their trees, `SceneFeatures::with_stacks`). Both traversals push at most one entry per level
/// (a BVH2 node, or a CWBVH node's remaining children) and the loop keeps one slot as an
/// overflow guard, so a tree shallower than this never overflows the stack.
pub const BLAS_STACK_SIZE: usize = 64;
/// See [`BLAS_STACK_SIZE`].
pub const TLAS_STACK_SIZE: usize = 32;

/// Where empty children are parked: a point box beyond `RAY_T_FAR` (1e30) from any origin the
/// tracer uses, so the slab test rejects it without a special case in the hot loop.
const EMPTY_CHILD_POSITION: f32 = 1e35;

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
/// (docs/BENCHMARKS.md, "The node test's margin").
pub const CWBVH_PAD: f32 = 1.0 / 1024.0;

/// 1 + 2γ(3): the factor on a slab test's exit distance that keeps it conservative under
/// rounding (Ize, "Robust BVH Ray Traversal", JCGT 2013; `SLAB_EXIT_SCALE` in `bvh.wgsl`).
pub const SLAB_EXIT_SCALE: f32 = 1.0000004;

/// One mesh's bottom-level acceleration structure and the attributes its hits read.
#[derive(Clone, Debug, Default)]
pub struct Blas {
    /// Compressed 8-wide nodes, the root first; child and triangle indices are mesh-local.
    pub nodes: Vec<GpuCwbvhNode>,
    /// Triangles in leaf order, as the traversal visits them.
    pub triangles: Vec<GpuTriangle>,
    pub vertices: Vec<GpuVertex>,
    /// For each leaf-order triangle, its index in the source mesh.
    pub source_triangles: Vec<u32>,
    pub bounds_min: Vec3,
    pub bounds_max: Vec3,
    pub depth: usize,
    pub build_time: Duration,
}

/// Why a mesh's BVH cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub enum BvhError {
    TooDeep { depth: usize, limit: usize },
    TooLarge { triangles: usize },
}

impl std::fmt::Display for BvhError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BvhError::TooDeep { depth, limit } => {
                write!(
                    f,
                    "its BVH is {depth} levels deep; the traversal holds at most {limit}"
                )
            }
            BvhError::TooLarge { triangles } => {
                write!(f, "{triangles} triangles exceed the 2^31 a mesh may have")
            }
        }
    }
}

fn vec3a(v: Vec3) -> Vec3A {
    Vec3A::new(v.x, v.y, v.z)
}

/// The mesh's triangles as obvhs builds over them, in index order.
fn obvhs_triangles(geometry: &MeshGeometry) -> Vec<Triangle> {
    geometry
        .triangles
        .par_iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vec3a(geometry.positions[i as usize]));
            Triangle {
                v0: a,
                v1: b,
                v2: c,
            }
        })
        .collect()
}

/// BLASes of up to this many triangles build with [`blas_build_params`]'s thorough preset,
/// larger ones with obvhs's `medium_build`: the merged BLAS's cap, so that a merged BLAS always
/// gets the better tree.
pub const THOROUGH_BUILD_MAX_TRIANGLES: usize = super::merge::MAX_MERGED_TRIANGLES;

/// The obvhs build parameters for a BLAS of `triangles` triangles.
///
/// Up to [`THOROUGH_BUILD_MAX_TRIANGLES`], obvhs's `slow_build` without its pre-splitting: a
/// wider PLOC search and four times the reinsertion of `medium_build`. Over the 1080p camera
/// and bounce rays of tray_racing's Cornell box, a lockstep model of 32-lane warps counts 5 %
/// fewer warp steps through the traversal loop with it, and 1–16 % fewer when one small
/// triangle moved the scene's bounds (and so its Morton grid); it never counted more
/// (docs/BENCHMARKS.md, "The BLAS build preset"). On an 8.4 M-triangle height field the model
/// saves 1.5 %, for twice the build time, so large meshes keep `medium_build`, which builds
/// at 0.23 s per million triangles on 16 cores. Pre-splitting is left off: it copies a
/// triangle into every leaf it straddles, and a merged BLAS would copy the copies again.
pub fn blas_build_params(triangles: usize) -> BvhBuildParams {
    if triangles <= THOROUGH_BUILD_MAX_TRIANGLES {
        BvhBuildParams {
            pre_split: false,
            ..BvhBuildParams::slow_build()
        }
    } else {
        BvhBuildParams::medium_build()
    }
}

/// Builds the BLAS of a converted mesh.
pub fn build_blas(geometry: &MeshGeometry, params: BvhBuildParams) -> Result<Blas, BvhError> {
    build_blas_converting(geometry, params, PARALLEL_CONVERSION_TRIANGLES)
}

/// [`build_blas`], converting to a CWBVH in parallel from `min_parallel` triangles.
fn build_blas_converting(
    geometry: &MeshGeometry,
    params: BvhBuildParams,
    min_parallel: usize,
) -> Result<Blas, BvhError> {
    if geometry.triangles.len() >= (1 << 31) {
        return Err(BvhError::TooLarge {
            triangles: geometry.triangles.len(),
        });
    }
    let start = Instant::now();
    // Every per-triangle and per-vertex pass runs in parallel: on a 16-core machine, serial
    // passes over an 8.4 M-triangle mesh took 0.8 s of its 2.9 s build (docs/BENCHMARKS.md).
    let tris = obvhs_triangles(geometry);
    let bvh = build_cwbvh(&tris, params, min_parallel);
    let (nodes, depth) = gpu_nodes(&bvh)?;
    // Spatial splits may reference a triangle from several leaves; each reference gets a copy.
    let source_triangles = bvh.primitive_indices.clone();
    let triangles = source_triangles
        .par_iter()
        .map(|&s| {
            let [i0, i1, i2] = geometry.triangles[s as usize];
            let p = |i: u32| geometry.positions[i as usize].to_array();
            GpuTriangle {
                a: p(i0),
                index_a: i0,
                b: p(i1),
                index_b: i1,
                c: p(i2),
                index_c: i2,
            }
        })
        .collect();
    let vertices = geometry
        .normals
        .par_iter()
        .zip(&geometry.uvs)
        .enumerate()
        .map(|(i, (n, uv))| {
            let normal = encode_octahedral(*n);
            GpuVertex {
                uv: uv.to_array(),
                normal,
                tangent: geometry
                    .tangents
                    .get(i)
                    .map_or(0, |t| encode_tangent(normal, *t)),
            }
        })
        .collect();
    let (bounds_min, bounds_max) = geometry.bounds();
    Ok(Blas {
        nodes,
        triangles,
        vertices,
        source_triangles,
        bounds_min,
        bounds_max,
        depth,
        build_time: start.elapsed(),
    })
}

/// A CWBVH's nodes as uploaded, and its depth, which the traversal stack must hold.
fn gpu_nodes(bvh: &CwBvh) -> Result<(Vec<GpuCwbvhNode>, usize), BvhError> {
    // An empty node (every slot's meta 0) stands for a mesh without triangles: no ray enters it.
    let nodes: Vec<GpuCwbvhNode> = if bvh.nodes.is_empty() {
        vec![GpuCwbvhNode::default()]
    } else {
        bytemuck::cast_slice(&bvh.nodes).to_vec()
    };
    let depth = cwbvh_depth(&nodes);
    if depth >= BLAS_STACK_SIZE {
        return Err(BvhError::TooDeep {
            depth,
            limit: BLAS_STACK_SIZE - 1,
        });
    }
    Ok((nodes, depth))
}

/// One BLAS over several placed meshes, in world space: what a ray finds in it is the same as
/// what it would find in the instances, without the instance tree's overlapping boxes (for a
/// room whose walls, floor and furniture are separate entities, every ray enters most of them).
///
/// Each triangle is a world-space copy of a source triangle. Its vertex-index fields name the
/// source instead, since hits are shaded from the source's own data: `index_a` is the source's
/// position in `sources`, `index_b` its leaf-order triangle in the source's BLAS, `index_c` 0.
/// `vertices` is empty and `source_triangles` maps leaf order to the input order (sources one
/// after another, each in its BLAS's leaf order).
pub fn build_merged_blas(
    sources: &[(Arc<Blas>, Mat4)],
    params: BvhBuildParams,
) -> Result<Blas, BvhError> {
    let total: usize = sources.iter().map(|(b, _)| b.triangles.len()).sum();
    if total >= (1 << 31) {
        return Err(BvhError::TooLarge { triangles: total });
    }
    let start = Instant::now();
    let mut tris = Vec::with_capacity(total);
    // (source, leaf-order triangle within it) of each input triangle.
    let mut origin = Vec::with_capacity(total);
    let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for (s, (blas, world_from_object)) in sources.iter().enumerate() {
        for (j, t) in blas.triangles.iter().enumerate() {
            let [a, b, c] =
                [t.a, t.b, t.c].map(|p| world_from_object.transform_point3(Vec3::from_array(p)));
            lo = lo.min(a.min(b).min(c));
            hi = hi.max(a.max(b).max(c));
            tris.push(Triangle {
                v0: vec3a(a),
                v1: vec3a(b),
                v2: vec3a(c),
            });
            origin.push((s as u32, j as u32));
        }
    }
    let bvh = build_cwbvh(&tris, params, PARALLEL_CONVERSION_TRIANGLES);
    let (nodes, depth) = gpu_nodes(&bvh)?;
    let triangles = bvh
        .primitive_indices
        .iter()
        .map(|&i| {
            let t = &tris[i as usize];
            let (source, local) = origin[i as usize];
            GpuTriangle {
                a: t.v0.to_array(),
                index_a: source,
                b: t.v1.to_array(),
                index_b: local,
                c: t.v2.to_array(),
                index_c: 0,
            }
        })
        .collect();
    if total == 0 {
        (lo, hi) = (Vec3::ZERO, Vec3::ZERO);
    }
    Ok(Blas {
        nodes,
        triangles,
        vertices: Vec::new(),
        source_triangles: bvh.primitive_indices.clone(),
        bounds_min: lo,
        bounds_max: hi,
        depth,
        build_time: start.elapsed(),
    })
}

/// Meshes with at least this many triangles convert their BVH2 into a CWBVH in parallel.
const PARALLEL_CONVERSION_TRIANGLES: usize = 1 << 16;
/// How many subtrees a parallel conversion cuts the BVH2 into: enough for every core of a large
/// machine, few enough that the tree above the cut stays a small serial step.
const CONVERSION_SUBTREES: usize = 256;

/// obvhs's CWBVH build (`build_cwbvh_from_tris`: PLOC, reinsertion, then the SAH-optimal
/// BVH2 → CWBVH conversion of Ylitie et al. 2017, section 4.1), with the conversion, which obvhs
/// runs on one thread, spread over subtrees for meshes of `min_parallel` triangles or more (see
/// [`convert_in_subtrees`]). Spatial splits keep obvhs's own path.
fn build_cwbvh(tris: &[Triangle], params: BvhBuildParams, min_parallel: usize) -> CwBvh {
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
fn leaf_counts(nodes: &[Bvh2Node]) -> Vec<u32> {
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

/// The top-level structure over instance bounds.
#[derive(Clone, Debug, Default)]
pub struct Tlas {
    pub nodes: Vec<GpuBvhNode>,
    /// Leaf order: position `i` of the GPU instance array holds input instance `order[i]`.
    pub order: Vec<u32>,
    pub depth: usize,
}

/// Builds the TLAS over world-space instance bounds `(min, max)`. An empty list gives a tree that
/// no ray enters.
pub fn build_tlas(bounds: &[(Vec3, Vec3)]) -> Result<Tlas, BvhError> {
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

/// Levels of a CWBVH, the root counting one.
fn cwbvh_depth(nodes: &[GpuCwbvhNode]) -> usize {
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

/// Byte `slot` of a pair of words holding one byte per child slot.
fn slot_byte(words: [u32; 2], slot: usize) -> u32 {
    (words[slot / 4] >> (8 * (slot % 4))) & 0xff
}

/// What child `slot` of a CWBVH node holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CwbvhChild {
    Empty,
    /// Node index, mesh-local.
    Inner(u32),
    /// `count` triangles from leaf-order index `first`.
    Leaf {
        first: u32,
        count: u32,
    },
}

/// Decodes child `slot` of `n` (obvhs's `child_meta`; see `GpuCwbvhNode::child_meta`).
pub fn cwbvh_child(n: &GpuCwbvhNode, slot: usize) -> CwbvhChild {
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

/// Child `slot`'s quantised box in world units, widened by [`CWBVH_PAD`] cells.
pub fn cwbvh_child_box(n: &GpuCwbvhNode, slot: usize) -> ([f64; 3], [f64; 3]) {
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

/// Visits every leaf a ray can enter, in the GPU layout: the CPU mirror of the WGSL node test,
/// used to test the built trees against brute force.
pub fn for_each_leaf_hit(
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

#[cfg(test)]
mod tests {
    use super::*;

    fn random_geometry(n: usize, seed: u64) -> MeshGeometry {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32) / (1u64 << 24) as f32
        };
        let mut g = MeshGeometry::default();
        for t in 0..n {
            let c = Vec3::new(next(), next(), next()) * 10.0;
            for _ in 0..3 {
                g.positions
                    .push(c + Vec3::new(next(), next(), next()) - 0.5);
                g.normals.push(Vec3::Z);
                g.uvs.push(Vec2::ZERO);
            }
            let b = 3 * t as u32;
            g.triangles.push([b, b + 1, b + 2]);
        }
        g
    }

    fn all_presets() -> [BvhBuildParams; 6] {
        [
            BvhBuildParams::fastest_build(),
            BvhBuildParams::very_fast_build(),
            BvhBuildParams::fast_build(),
            BvhBuildParams::medium_build(),
            BvhBuildParams::slow_build(),
            BvhBuildParams::very_slow_build(),
        ]
    }

    /// Every triangle is reachable exactly once through the CWBVH (or, with spatial splits, at
    /// least once), and every quantised leaf box, as the shader widens it, contains its
    /// triangles.
    #[test]
    fn blas_covers_every_triangle_under_every_preset() {
        for (p, params) in all_presets().into_iter().enumerate() {
            for (n, parallel) in [1, 2, 3, 17, 1000, 3000]
                .into_iter()
                .flat_map(|n| [(n, 0), (n, usize::MAX)])
            {
                let g = random_geometry(n, 7 + n as u64);
                let blas = build_blas_converting(&g, params, parallel).unwrap();
                let mut seen = vec![0u32; n];
                let mut stack = vec![0u32];
                while let Some(i) = stack.pop() {
                    let node = blas.nodes[i as usize];
                    for slot in 0..8 {
                        let (lo, hi) = cwbvh_child_box(&node, slot);
                        match cwbvh_child(&node, slot) {
                            CwbvhChild::Empty => {}
                            CwbvhChild::Inner(c) => stack.push(c),
                            CwbvhChild::Leaf { first, count } => {
                                for k in first..first + count {
                                    let t = blas.triangles[k as usize];
                                    for v in [t.a, t.b, t.c] {
                                        for a in 0..3 {
                                            // Spatial splits clip boxes to the part of a triangle inside.
                                            if !params.pre_split {
                                                let x = v[a] as f64;
                                                assert!(x >= lo[a] && x <= hi[a], "preset {p}");
                                            }
                                        }
                                    }
                                    seen[blas.source_triangles[k as usize] as usize] += 1;
                                }
                            }
                        }
                    }
                }
                assert!(
                    seen.iter().all(|&c| c >= 1),
                    "preset {p}, n {n}: unreachable triangle"
                );
                if !params.pre_split {
                    assert!(seen.iter().all(|&c| c == 1), "preset {p}, n {n}: duplicate");
                }
                assert!(blas.depth <= BLAS_STACK_SIZE);
            }
        }
    }

    /// Closest hits through the CWBVH, with the shader's node test, equal brute force over all
    /// triangles.
    #[test]
    fn blas_traversal_matches_brute_force() {
        let g = random_geometry(2000, 3);
        for (params, parallel) in all_presets()
            .into_iter()
            .flat_map(|p| [(p, 0), (p, usize::MAX)])
        {
            let blas = build_blas_converting(&g, params, parallel).unwrap();
            let mut state = 99u64;
            let mut next = move || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 40) as f32) / (1u64 << 24) as f32 * 2.0 - 1.0
            };
            for _ in 0..500 {
                let o = Vec3::new(next(), next(), next()) * 8.0 + 5.0;
                let d = Vec3::new(next(), next(), next()).normalize_or(Vec3::X);
                let tri_t = |t: &[u32; 3]| {
                    let [a, b, c] = t.map(|i| g.positions[i as usize]);
                    moller_trumbore(o, d, a, b, c)
                };
                let brute = g
                    .triangles
                    .iter()
                    .filter_map(tri_t)
                    .fold(f32::INFINITY, f32::min);
                let mut best = f32::INFINITY;
                for_each_leaf_hit(&blas.nodes, o, d, f32::INFINITY, |first, count| {
                    for k in first..first + count {
                        let s = blas.source_triangles[k as usize] as usize;
                        if let Some(t) = tri_t(&g.triangles[s]) {
                            best = best.min(t);
                        }
                    }
                });
                assert_eq!(best, brute);
            }
        }
    }

    /// The surface-area cost of a CWBVH (child box areas weighted by what a ray entering them
    /// pays: one node test, or one test per triangle), relative to its root's box.
    fn sah_cost(nodes: &[GpuCwbvhNode]) -> f64 {
        let area = |(lo, hi): ([f64; 3], [f64; 3])| {
            let e = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
            e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
        };
        let mut cost = 0.0;
        let mut root = ([f64::MAX; 3], [f64::MIN; 3]);
        for (i, n) in nodes.iter().enumerate() {
            for slot in 0..8 {
                let b = cwbvh_child_box(n, slot);
                match cwbvh_child(n, slot) {
                    CwbvhChild::Empty => continue,
                    CwbvhChild::Inner(_) => cost += area(b),
                    CwbvhChild::Leaf { count, .. } => cost += area(b) * count as f64,
                }
                if i == 0 {
                    for a in 0..3 {
                        root.0[a] = root.0[a].min(b.0[a]);
                        root.1[a] = root.1[a].max(b.1[a]);
                    }
                }
            }
        }
        cost / area(root)
    }

    /// Converting in subtrees in parallel gives a tree as good as the whole-tree conversion.
    #[test]
    fn parallel_conversion_matches_the_serial_one() {
        let g = random_geometry(20_000, 11);
        let params = BvhBuildParams::medium_build();
        let serial = build_blas_converting(&g, params, usize::MAX).unwrap();
        let parallel = build_blas_converting(&g, params, 0).unwrap();
        let (a, b) = (sah_cost(&serial.nodes), sah_cost(&parallel.nodes));
        assert!(
            b <= a * 1.02,
            "SAH cost {b} against the serial conversion's {a}"
        );
        assert!(parallel.depth <= serial.depth + 1);
        let mut order = parallel.source_triangles.clone();
        order.sort();
        assert_eq!(order, (0..20_000).collect::<Vec<_>>());
    }

    /// The parallel leaf count agrees with a plain recursion on every node of a tree deeper
    /// than its parallel levels.
    #[test]
    fn leaf_counts_match_a_recursive_count() {
        let g = random_geometry(20_000, 5);
        let tris = obvhs_triangles(&g);
        let bvh2 = PlocBuilder::with_capacity(tris.len()).build(
            obvhs::ploc::PlocSearchDistance::Medium,
            &tris,
            (0..tris.len() as u32).collect(),
            obvhs::ploc::SortPrecision::U64,
            3,
        );
        fn count(nodes: &[Bvh2Node], i: u32) -> u32 {
            let n = &nodes[i as usize];
            if n.is_leaf() {
                1
            } else {
                count(nodes, n.first_index) + count(nodes, n.first_index + 1)
            }
        }
        let counts = leaf_counts(&bvh2.nodes);
        assert_eq!(counts[0] as usize, tris.len());
        for (i, &c) in counts.iter().enumerate() {
            assert_eq!(c, count(&bvh2.nodes, i as u32), "node {i}");
        }
    }

    /// Every source triangle lands in the merged BLAS once, in world space, naming its source
    /// and its leaf-order index there, inside the merged bounds and reachable from the root.
    #[test]
    fn merged_blas_holds_each_source_triangle_once_in_world_space() {
        let a =
            Arc::new(build_blas(&random_geometry(300, 3), BvhBuildParams::medium_build()).unwrap());
        let b =
            Arc::new(build_blas(&random_geometry(40, 4), BvhBuildParams::medium_build()).unwrap());
        let sources = [
            (
                a.clone(),
                Mat4::from_scale_rotation_translation(
                    Vec3::new(1.0, -2.0, 0.5),
                    Quat::from_rotation_y(0.7),
                    Vec3::new(5.0, 0.0, 0.0),
                ),
            ),
            (b.clone(), Mat4::from_translation(Vec3::new(0.0, 3.0, -1.0))),
        ];
        let merged = build_merged_blas(&sources, BvhBuildParams::medium_build()).unwrap();
        assert_eq!(
            merged.triangles.len(),
            a.triangles.len() + b.triangles.len()
        );
        let mut seen = [vec![0u32; a.triangles.len()], vec![0u32; b.triangles.len()]];
        for t in &merged.triangles {
            let (blas, m) = &sources[t.index_a as usize];
            let s = blas.triangles[t.index_b as usize];
            seen[t.index_a as usize][t.index_b as usize] += 1;
            for (got, want) in [(t.a, s.a), (t.b, s.b), (t.c, s.c)] {
                let want = m.transform_point3(Vec3::from_array(want));
                assert!(
                    Vec3::from_array(got).distance(want) < 1e-5,
                    "{got:?} vs {want}"
                );
                assert!(want.cmpge(merged.bounds_min).all() && want.cmple(merged.bounds_max).all());
            }
        }
        assert!(seen.iter().flatten().all(|&n| n == 1));
        let mut reached = 0;
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let n = &merged.nodes[i as usize];
            for slot in 0..8 {
                match cwbvh_child(n, slot) {
                    CwbvhChild::Inner(c) => stack.push(c),
                    CwbvhChild::Leaf { count, .. } => reached += count,
                    CwbvhChild::Empty => {}
                }
            }
        }
        assert_eq!(reached as usize, merged.triangles.len());
    }

    #[test]
    fn tlas_orders_every_instance_once() {
        assert_eq!(build_tlas(&[]).unwrap().order.len(), 0);
        let bounds: Vec<_> = (0..100)
            .map(|i| {
                let c = Vec3::new(i as f32, (i * 7 % 13) as f32, 0.0);
                (c - 0.5, c + 0.5)
            })
            .collect();
        let tlas = build_tlas(&bounds).unwrap();
        let mut order = tlas.order.clone();
        order.sort();
        assert_eq!(order, (0..100).collect::<Vec<_>>());
        let one = build_tlas(&bounds[..1]).unwrap();
        assert_eq!(one.nodes.len(), 1);
        assert_eq!(one.nodes[0].left_count, 1);
        assert_eq!(one.nodes[0].right_min, [EMPTY_CHILD_POSITION; 3]);
    }

    fn moller_trumbore(o: Vec3, d: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Option<f32> {
        let e1 = b - a;
        let e2 = c - a;
        let p = d.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-12 {
            return None;
        }
        let s = o - a;
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = d.dot(q) / det;
        let t = e2.dot(q) / det;
        (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some(t)
    }
}
