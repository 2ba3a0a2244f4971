//! The lifecycle of each mesh's BLAS: built off the render thread when extraction copies a new
//! or edited mesh, ready once built, or failed with a reason. This module alone owns that state;
//! extraction only hands it the copies and the meshes whose assets changed.
//!
//! An edited mesh keeps being traced with its last BLAS until the new one lands, so an edit
//! never shows the mesh missing; a mesh whose build fails is skipped with a warning that names
//! the entities using it.

use super::bvh::{Blas, blas_build_params, build_blas};
use super::extract::{ExtractedInstance, MeshCopy};
use super::mesh::{MeshGeometry, MeshSource};
use bevy::platform::collections::{HashMap, HashSet};
use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, block_on};
use std::sync::Arc;
use std::time::Duration;

/// A mesh as the BLAS library holds it.
enum MeshState {
    /// Converting and building on the async compute pool. A mesh edited again while it builds
    /// drops this state, and with it the task, which cancels it.
    Building(Task<Result<Blas, String>>),
    /// Built and ready to pack.
    Ready(Arc<Blas>),
    /// Cannot be traced, for this reason.
    Failed(String),
}

/// What changed in the library this frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct BlasEvents {
    /// Meshes changed, went away, or finished building: the set of traced BLASes may differ.
    pub meshes: bool,
    /// A build failed: the instances that use its mesh must be skipped, and named.
    pub failed: bool,
}

/// Every mesh's BLAS, and the builds in flight.
#[derive(Default)]
pub(crate) struct BlasLibrary {
    meshes: HashMap<AssetId<Mesh>, MeshState>,
    /// The last BLAS of each mesh whose asset changed, traced in its place until the new one
    /// is built.
    previous: HashMap<AssetId<Mesh>, Arc<Blas>>,
    /// Build time summed over the BLASes that landed since [`BlasLibrary::take_build_time`].
    finished_build_time: Duration,
    /// (entity, reason) pairs already warned about, so that each is named once.
    warned: HashSet<(Entity, String)>,
}

impl BlasLibrary {
    /// Takes extraction's mesh changes, collects the builds that finished and starts builds for
    /// the new copies. BLASes build on the async compute pool (obvhs spreads each build over the
    /// cores), so no frame waits for one.
    pub(crate) fn update(
        &mut self,
        changed: Vec<AssetId<Mesh>>,
        copies: Vec<MeshCopy>,
    ) -> BlasEvents {
        let mut events = BlasEvents::default();
        for id in changed {
            match self.meshes.remove(&id) {
                Some(MeshState::Ready(blas)) => {
                    self.previous.insert(id, blas);
                    events.meshes = true;
                }
                // Dropping a build cancels it.
                Some(_) => events.meshes = true,
                None => {}
            }
        }
        self.collect_finished(&mut events);
        for copy in copies {
            let state = match copy.source {
                Ok(source) => {
                    let id = copy.mesh;
                    let task = AsyncComputeTaskPool::get()
                        .spawn(async move { convert_and_build(id, source) });
                    MeshState::Building(task)
                }
                Err(reason) => {
                    events.failed = true;
                    MeshState::Failed(reason)
                }
            };
            self.meshes.insert(copy.mesh, state);
            events.meshes = true;
        }
        events
    }

    /// Swaps finished builds in. Every build found here is current: an edit drops the build of
    /// the geometry it replaces.
    fn collect_finished(&mut self, events: &mut BlasEvents) {
        let finished: Vec<AssetId<Mesh>> = self
            .meshes
            .iter()
            .filter(|(_, s)| matches!(s, MeshState::Building(task) if task.is_finished()))
            .map(|(id, _)| *id)
            .collect();
        for id in finished {
            let Some(MeshState::Building(task)) = self.meshes.remove(&id) else {
                unreachable!("listed above");
            };
            let state = match block_on(task) {
                Ok(blas) => {
                    self.finished_build_time += blas.build_time;
                    MeshState::Ready(Arc::new(blas))
                }
                Err(reason) => {
                    events.failed = true;
                    MeshState::Failed(reason)
                }
            };
            self.meshes.insert(id, state);
            self.previous.remove(&id);
            events.meshes = true;
        }
    }

    /// The BLAS `id` is traced with: its own once built, else its last one while it rebuilds;
    /// none once it has failed.
    pub(crate) fn traced(&self, id: AssetId<Mesh>) -> Option<&Arc<Blas>> {
        match self.meshes.get(&id) {
            Some(MeshState::Ready(blas)) => Some(blas),
            Some(MeshState::Failed(_)) => None,
            _ => self.previous.get(&id),
        }
    }

    /// Every traced mesh and its BLAS.
    pub(crate) fn all_traced(&self) -> Vec<(AssetId<Mesh>, Arc<Blas>)> {
        self.meshes
            .keys()
            .chain(self.previous.keys())
            .collect::<HashSet<_>>()
            .into_iter()
            .filter_map(|id| Some((*id, self.traced(*id)?.clone())))
            .collect()
    }

    /// The instances that can be traced: each one whose mesh has a BLAS. An instance whose mesh
    /// failed is named in a warning, once for each reason.
    pub(crate) fn traceable<'a>(
        &mut self,
        instances: &'a [ExtractedInstance],
    ) -> Vec<(&'a ExtractedInstance, Arc<Blas>)> {
        let mut out = Vec::with_capacity(instances.len());
        let mut skipped = HashSet::new();
        for instance in instances {
            if let Some(blas) = self.traced(instance.mesh) {
                out.push((instance, blas.clone()));
            } else if let Some(MeshState::Failed(reason)) = self.meshes.get(&instance.mesh) {
                let reason = format!("its mesh {} cannot be traced: {reason}", instance.mesh);
                if self.warned.insert((instance.entity, reason.clone())) {
                    warn!("path tracer: skipping entity {}: {reason}", instance.entity);
                }
                skipped.insert((instance.entity, reason));
            }
        }
        // An entity that recovers is warned about again if it fails again.
        self.warned.retain(|w| skipped.contains(w));
        // Last BLASes are kept only for meshes still in use.
        let used: HashSet<AssetId<Mesh>> = instances.iter().map(|i| i.mesh).collect();
        self.previous.retain(|id, _| used.contains(id));
        out
    }

    /// Whether any BLAS is still building.
    pub(crate) fn building(&self) -> bool {
        self.meshes
            .values()
            .any(|s| matches!(s, MeshState::Building(_)))
    }

    /// The build time of the BLASes that landed since the last call, if any landed.
    pub(crate) fn take_build_time(&mut self) -> Option<Duration> {
        (!self.finished_build_time.is_zero()).then(|| std::mem::take(&mut self.finished_build_time))
    }
}

/// Converts a copied mesh and builds its BLAS, off the render thread: for a mesh of millions of
/// triangles, or one whose tangents MikkTSpace must generate, either takes a good part of a
/// second.
fn convert_and_build(id: AssetId<Mesh>, source: MeshSource) -> Result<Blas, String> {
    let start = std::time::Instant::now();
    let geometry = MeshGeometry::from_source(source).map_err(|e| e.to_string())?;
    if geometry.repaired_normals > 0 {
        warn!(
            "path tracer: mesh {id}: {} of its {} normals are zero or not finite; they are \
             traced as the faces' area-weighted normals",
            geometry.repaired_normals,
            geometry.normals.len()
        );
    }
    debug!(
        "path tracer: mesh {id} ({} triangles) converted in {:?}",
        geometry.triangles.len(),
        start.elapsed()
    );
    let params = blas_build_params(geometry.triangles.len());
    build_blas(&geometry, params).map_err(|e| e.to_string())
}
