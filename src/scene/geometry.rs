//! The BLAS buffers: every traced mesh's nodes, triangles and vertices packed one after another
//! (the merged BLAS of static instances last), repacked only when the set of BLASes changes.
//! Scenes of up to [`AXIS_ORDER_COPIES_MAX_TRIANGLES`] triangles keep their triangles in all
//! three cyclic axis orders (`PathTracerSceneOptions::axis_order_copies`).

use super::blas::BlasLibrary;
use super::bvh::Blas;
use super::storage::storage_buffer;
use crate::gpu_types::GpuTriangle;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{render_resource::Buffer, renderer::RenderDevice};
use std::sync::Arc;

/// Where one mesh's data starts in the packed BLAS buffers.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct MeshOffsets {
    pub node: u32,
    pub triangle: u32,
    pub vertex: u32,
}

/// The packed BLAS buffers (bindings 1–3 of the scene bind group) and where each mesh sits.
#[derive(Default)]
pub(crate) struct GeometryBuffers {
    pub nodes: Option<Buffer>,
    pub triangles: Option<Buffer>,
    pub vertices: Option<Buffer>,
    offsets: HashMap<AssetId<Mesh>, MeshOffsets>,
    /// Where the merged BLAS sits, after every mesh, and which one it is. Held, not named by
    /// address: a freed BLAS's address can come back as the next one's, which would then pass
    /// for the BLAS still in the buffers.
    merged: Option<(MeshOffsets, Arc<Blas>)>,
    /// The BLAS of each mesh in the buffers, to tell a real change from a repack that would
    /// upload the same thing. Held for the same reason as the merged one.
    packed: HashMap<AssetId<Mesh>, Arc<Blas>>,
    /// Triangles in the buffers as last packed, before any axis-order copies.
    packed_triangles: usize,
    /// Triangles per axis-order copy in the triangle buffer, 0 without copies.
    pub copy_stride: u32,
}

/// What [`GeometryBuffers::update`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Repack {
    /// The buffers were replaced: the bind group and the instances' offsets must follow.
    pub repacked: bool,
    /// A mesh's BLAS changed, which changes the image; swapping the merged BLAS, which holds
    /// what its instances hold, does not.
    pub image_changed: bool,
}

impl GeometryBuffers {
    /// Repacks the buffers where the traced BLASes, or the merged one, differ from those packed,
    /// or where `axis_copies` changes what the triangle buffer should hold.
    pub(crate) fn update(
        &mut self,
        device: &RenderDevice,
        library: &BlasLibrary,
        merged: Option<&Arc<Blas>>,
        axis_copies: bool,
    ) -> Repack {
        let traced = library.all_traced();
        let meshes_changed = traced.len() != self.packed.len()
            || traced
                .iter()
                .any(|(id, blas)| !self.packed.get(id).is_some_and(|p| Arc::ptr_eq(p, blas)));
        let merged_changed = match (merged, &self.merged) {
            (Some(a), Some((_, b))) => !Arc::ptr_eq(a, b),
            (a, b) => a.is_some() != b.is_some(),
        };
        let copies_changed =
            copies_repack_needed(axis_copies, self.packed_triangles, self.copy_stride);
        if !meshes_changed && !merged_changed && !copies_changed && self.nodes.is_some() {
            return Repack::default();
        }
        self.pack(device, &traced, merged, axis_copies);
        Repack {
            repacked: true,
            image_changed: meshes_changed,
        }
    }

    fn pack(
        &mut self,
        device: &RenderDevice,
        traced: &[(AssetId<Mesh>, Arc<Blas>)],
        merged: Option<&Arc<Blas>>,
        axis_copies: bool,
    ) {
        let (mut nodes, mut triangles, mut vertices) = (Vec::new(), Vec::new(), Vec::new());
        let here = |nodes: &Vec<_>, triangles: &Vec<_>, vertices: &Vec<_>| MeshOffsets {
            node: nodes.len() as u32,
            triangle: triangles.len() as u32,
            vertex: vertices.len() as u32,
        };
        self.offsets.clear();
        for (id, blas) in traced {
            self.offsets
                .insert(*id, here(&nodes, &triangles, &vertices));
            nodes.extend_from_slice(&blas.nodes);
            triangles.extend_from_slice(&blas.triangles);
            vertices.extend_from_slice(&blas.vertices);
        }
        // Last, so that swapping it in or out moves no mesh's offsets.
        self.merged = merged.map(|blas| {
            let offsets = here(&nodes, &triangles, &vertices);
            nodes.extend_from_slice(&blas.nodes);
            triangles.extend_from_slice(&blas.triangles);
            (offsets, blas.clone())
        });
        self.nodes = Some(storage_buffer(device, "path_tracer_blas_nodes", &nodes));
        self.packed_triangles = triangles.len();
        self.copy_stride = if wants_axis_copies(axis_copies, triangles.len()) {
            let stride = triangles.len() as u32;
            append_axis_order_copies(&mut triangles);
            stride
        } else {
            0
        };
        self.triangles = Some(storage_buffer(device, "path_tracer_triangles", &triangles));
        self.vertices = Some(storage_buffer(device, "path_tracer_vertices", &vertices));
        self.packed = traced.iter().cloned().collect();
    }

    /// Where mesh `id`'s BLAS sits in the buffers, if it is packed.
    pub(crate) fn offsets(&self, id: AssetId<Mesh>) -> Option<MeshOffsets> {
        self.offsets.get(&id).copied()
    }

    /// The merged BLAS in the buffers, and where it sits.
    pub(crate) fn merged(&self) -> Option<&(MeshOffsets, Arc<Blas>)> {
        self.merged.as_ref()
    }

    /// Whether no mesh is packed.
    pub(crate) fn is_empty(&self) -> bool {
        self.packed.is_empty()
    }
}

/// The largest scene, in triangles, whose triangle buffer holds axis-order copies (at 144
/// bytes a triangle, 36 MiB). Reading the vertices in the ray's axis order made the path
/// tracer 2.7 % faster per sample on the 1080p Cornell box on an H100 (its rays on tray_racing's
/// workload 0.3 %; 3 % on an H200) and the 8.4 M-triangle terrain's rays no faster
/// (docs/notes/optimisation.md), so larger scenes, where the memory would count, keep one copy.
pub(crate) const AXIS_ORDER_COPIES_MAX_TRIANGLES: usize = 1 << 18;

/// Whether a triangle buffer of `triangles` gets axis-order copies, with the option `enabled`.
pub(crate) fn wants_axis_copies(enabled: bool, triangles: usize) -> bool {
    enabled && triangles > 0 && triangles <= AXIS_ORDER_COPIES_MAX_TRIANGLES
}

/// Whether turning [`crate::PathTracerSceneOptions::axis_order_copies`] to `enabled` changes what the
/// buffers should hold: a scene above the cap has no copies either way, so toggling the option
/// there must not repack it.
fn copies_repack_needed(enabled: bool, packed_triangles: usize, copy_stride: u32) -> bool {
    wants_axis_copies(enabled, packed_triangles) != (copy_stride != 0)
}

/// Appends the two rotated copies of `triangles` that the watertight test reads for rays
/// whose largest direction component is x or y: copy 1 holds each vertex as (y, z, x), copy 2
/// as (z, x, y), so that the ray's dominant axis is always the third (copy 0, the triangles as
/// they are, serves rays along z). Rotating coordinates is exact, so every copy gives the same
/// hits.
pub(crate) fn append_axis_order_copies(triangles: &mut Vec<GpuTriangle>) {
    let n = triangles.len();
    triangles.reserve(2 * n);
    let rotations: [fn([f32; 3]) -> [f32; 3]; 2] = [|v| [v[1], v[2], v[0]], |v| [v[2], v[0], v[1]]];
    for rotate in rotations {
        for i in 0..n {
            let t = triangles[i];
            triangles.push(GpuTriangle {
                a: rotate(t.a),
                b: rotate(t.b),
                c: rotate(t.c),
                ..t
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_order_copies_rotate_every_vertex_below_the_cap_only() {
        let t = GpuTriangle {
            a: [1.0, 2.0, 3.0],
            index_a: 7,
            b: [4.0, 5.0, 6.0],
            index_b: 8,
            c: [7.0, 8.0, 9.0],
            index_c: 9,
        };
        let mut triangles = vec![
            t,
            GpuTriangle {
                a: [-1.0, 0.5, 2.5],
                ..t
            },
        ];
        append_axis_order_copies(&mut triangles);
        assert_eq!(triangles.len(), 6);
        assert_eq!(triangles[0], t);
        // Copy 1 for rays along x, copy 2 for rays along y: that axis comes third.
        assert_eq!(
            (triangles[2].a, triangles[2].c),
            ([2.0, 3.0, 1.0], [8.0, 9.0, 7.0])
        );
        assert_eq!(triangles[3].a, [0.5, 2.5, -1.0]);
        assert_eq!(
            (triangles[4].a, triangles[4].b),
            ([3.0, 1.0, 2.0], [6.0, 4.0, 5.0])
        );
        assert_eq!(triangles[5].a, [2.5, -1.0, 0.5]);
        assert!(
            triangles[2..]
                .iter()
                .all(|c| (c.index_a, c.index_b, c.index_c) == (7, 8, 9))
        );

        assert!(wants_axis_copies(true, 1));
        assert!(wants_axis_copies(true, AXIS_ORDER_COPIES_MAX_TRIANGLES));
        assert!(!wants_axis_copies(
            true,
            AXIS_ORDER_COPIES_MAX_TRIANGLES + 1
        ));
        assert!(!wants_axis_copies(true, 0));
        assert!(!wants_axis_copies(false, 10));
    }

    #[test]
    fn toggling_axis_order_copies_repacks_only_where_the_buffers_change() {
        let big = AXIS_ORDER_COPIES_MAX_TRIANGLES + 1;
        // Above the cap the buffers hold no copies, with the option on or off.
        assert!(!copies_repack_needed(true, big, 0));
        assert!(!copies_repack_needed(false, big, 0));
        // Below it, turning the option off drops the copies and turning it on adds them.
        assert!(copies_repack_needed(false, 10, 10));
        assert!(copies_repack_needed(true, 10, 0));
        assert!(!copies_repack_needed(true, 10, 10));
        assert!(!copies_repack_needed(false, 10, 0));
    }
}
