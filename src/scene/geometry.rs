//! The BLAS buffers: every traced mesh's nodes, triangles and vertices packed one after another
//! (the merged BLAS of static instances last), repacked only when the set of BLASes changes.

use super::blas::BlasLibrary;
use super::bvh::Blas;
use super::storage::storage_buffer;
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
    /// Repacks the buffers where the traced BLASes, or the merged one, differ from those packed.
    pub(crate) fn update(
        &mut self,
        device: &RenderDevice,
        library: &BlasLibrary,
        merged: Option<&Arc<Blas>>,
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
        if !meshes_changed && !merged_changed && self.nodes.is_some() {
            return Repack::default();
        }
        self.pack(device, &traced, merged);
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
