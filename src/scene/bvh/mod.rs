//! BLAS and TLAS construction with obvhs. BLASes are compressed 8-wide BVHs (obvhs's CWBVH,
//! uploaded as built); the TLAS, over a handful of instances, is a BVH2 flattened into the
//! GPU's two-children-per-node layout (`tlas`). `convert` spreads obvhs's BVH2 → CWBVH
//! conversion over threads; `nodes` decodes the GPU layout on the CPU, for tests and depth.
//!
//! obvhs 0.4 uses glam 0.34 while Bevy 0.19 uses glam 0.32; positions cross that boundary as
//! plain arrays here, so no other module sees obvhs's types.

mod convert;
pub(crate) mod nodes;
#[cfg(test)]
mod tests;
mod tlas;

pub(crate) use tlas::build_tlas;

use super::mesh::MeshGeometry;
use crate::gpu_types::{GpuCwbvhNode, GpuTriangle, GpuVertex};
use crate::maths::{encode_octahedral, encode_tangent};
use bevy::prelude::*;
use convert::{PARALLEL_CONVERSION_TRIANGLES, build_cwbvh};
use nodes::cwbvh_depth;
use obvhs::{BvhBuildParams, cwbvh::CwBvh, triangle::Triangle};
use obvhs_glam::Vec3A;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The largest stacks of the WGSL traversal loops (`bvh.wgsl`; scenes get smaller ones sized to
/// their trees, `SceneFeatures::with_stacks`). Both traversals push at most one entry per level
/// (a BVH2 node, or a CWBVH node's remaining children) and the loop keeps one slot as an
/// overflow guard, so a tree shallower than this never overflows the stack.
pub(crate) const BLAS_STACK_SIZE: usize = 64;
/// See [`BLAS_STACK_SIZE`].
pub(crate) const TLAS_STACK_SIZE: usize = 32;

/// One mesh's bottom-level acceleration structure and the attributes its hits read.
#[derive(Clone, Debug, Default)]
pub(crate) struct Blas {
    /// Compressed 8-wide nodes, the root first; child and triangle indices are mesh-local.
    pub nodes: Vec<GpuCwbvhNode>,
    /// Triangles in leaf order, as the traversal visits them.
    pub triangles: Vec<GpuTriangle>,
    pub vertices: Vec<GpuVertex>,
    /// For each leaf-order triangle, its index in the source mesh: how a ray cast names the
    /// triangle it hit (`diagnostics::cast_rays`).
    #[cfg(any(test, feature = "diagnostics"))]
    pub source_triangles: Vec<u32>,
    pub bounds_min: Vec3,
    pub bounds_max: Vec3,
    pub depth: usize,
    pub build_time: Duration,
}

/// Why a mesh's BVH cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum BvhError {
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

pub(super) fn vec3a(v: Vec3) -> Vec3A {
    Vec3A::new(v.x, v.y, v.z)
}

/// The mesh's triangles as obvhs builds over them, in index order.
pub(super) fn obvhs_triangles(geometry: &MeshGeometry) -> Vec<Triangle> {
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
/// larger ones with obvhs's `medium_build`. It is also the merged BLAS's cap
/// (`merge::MAX_MERGED_TRIANGLES`), so that a merged BLAS always gets the better tree.
pub(crate) const THOROUGH_BUILD_MAX_TRIANGLES: usize = 1 << 20;

/// The obvhs build parameters for a BLAS of `triangles` triangles.
///
/// Up to [`THOROUGH_BUILD_MAX_TRIANGLES`], obvhs's `slow_build` without its pre-splitting: a
/// wider PLOC search and four times the reinsertion of `medium_build`. Over the 1080p camera
/// and bounce rays of tray_racing's Cornell box, a lockstep model of 32-lane warps counts 5 %
/// fewer warp steps through the traversal loop with it, and 1–16 % fewer when one small
/// triangle moved the scene's bounds (and so its Morton grid); it never counted more
/// (docs/notes/optimisation.md, "Kept"). On an 8.4 M-triangle height field the model saves
/// 1.5 %, for twice the build time, so large meshes keep `medium_build`, which builds at
/// 0.17–0.20 s per million triangles on 16 cores (docs/BENCHMARKS.md#bvh-build-time).
/// Pre-splitting is left off: it copies a triangle into every leaf it straddles, and a merged
/// BLAS would copy the copies again.
pub(crate) fn blas_build_params(triangles: usize) -> BvhBuildParams {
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
pub(crate) fn build_blas(
    geometry: &MeshGeometry,
    params: BvhBuildParams,
) -> Result<Blas, BvhError> {
    build_blas_converting(geometry, params, PARALLEL_CONVERSION_TRIANGLES)
}

/// [`build_blas`], converting to a CWBVH in parallel from `min_parallel` triangles.
pub(super) fn build_blas_converting(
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
    // passes over an 8.4 M-triangle mesh took 0.8 s of its 2.9 s build (docs/notes/optimisation.md, "BVH build").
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
        #[cfg(any(test, feature = "diagnostics"))]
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
pub(crate) fn build_merged_blas(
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
        #[cfg(any(test, feature = "diagnostics"))]
        source_triangles: bvh.primitive_indices.clone(),
        bounds_min: lo,
        bounds_max: hi,
        depth,
        build_time: start.elapsed(),
    })
}
