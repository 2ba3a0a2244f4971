//! Static instances traced as one merged BLAS in world space.
//!
//! A scene built from separate entities (a room's walls, floor and furniture; a glTF file whose
//! every node is its own mesh) gives the instance tree boxes that overlap everywhere, so a ray
//! enters most instances and walks each of their BLASes from the root. Merging them into one
//! BLAS lets its builder split the triangles where they are, not where the entities are. On
//! tray_racing's Cornell box as five entities that cost a quarter of the ray rate
//! (docs/notes/optimisation.md, "Kept").
//!
//! What merges: instances whose material is opaque (alpha tests read the source's vertices) and
//! whose transform has not changed for [`STATIC_FRAMES`] frames, smallest meshes first, up to
//! [`MAX_MERGED_TRIANGLES`] triangles in all. The merged BLAS copies each instance's triangles,
//! so the cap keeps large meshes, and the many copies of an instanced one, on their own BLAS,
//! which the instance tree shares between their instances. The merged BLAS builds off the render
//! thread like any other; until it lands, and from the frame any of its sources moves, changes
//! mesh or stops qualifying, the instances are traced one by one as before, so no frame ever
//! shows a stale position. A merge changes no image beyond rounding, so swapping one in or out
//! never restarts accumulation.

use super::bvh::{
    Blas, BvhError, THOROUGH_BUILD_MAX_TRIANGLES, blas_build_params, build_merged_blas,
};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, block_on};
use std::sync::Arc;

/// Frames an instance's transform must stay unchanged before it merges: long enough that an
/// object being moved or animated is not rebuilt into the merged BLAS every frame.
pub(crate) const STATIC_FRAMES: u64 = 30;
/// The most triangles merged: the merged BLAS copies its sources' triangles, so very large
/// meshes, which gain least from merging, keep their own BLAS.
pub(crate) const MAX_MERGED_TRIANGLES: usize = THOROUGH_BUILD_MAX_TRIANGLES;

/// An instance as the merge sees it.
#[derive(Clone, Debug)]
pub(crate) struct MergeCandidate {
    /// The instance's entity, which names it from one plan to the next.
    pub entity: Entity,
    /// The BLAS of its mesh as packed now; a different one (an edited mesh) is a change.
    pub blas: Arc<Blas>,
    /// Its transform as packed now; any change counts as a move.
    pub world_from_object: Mat4,
    /// Its material is opaque.
    pub mergeable: bool,
}

/// A source of a merged BLAS: an instance exactly as it was merged.
#[derive(Clone, Debug)]
struct Source {
    entity: Entity,
    blas: Arc<Blas>,
    world_from_object: Mat4,
}

impl PartialEq for Source {
    fn eq(&self, other: &Self) -> bool {
        self.entity == other.entity
            && Arc::ptr_eq(&self.blas, &other.blas)
            && self.world_from_object == other.world_from_object
    }
}

/// A merged BLAS and the instances it was built from, in its source order.
#[derive(Clone, Debug)]
pub(crate) struct MergedBlas {
    sources: Vec<Source>,
    /// The merged BLAS (`build_merged_blas`), its triangles in world space.
    pub blas: Arc<Blas>,
}

/// Which instances are static, and the merged BLAS of those that are.
#[derive(Default)]
pub(crate) struct InstanceMerging {
    frame: u64,
    /// Per entity: its transform when last planned and the frame it last changed.
    moved: HashMap<Entity, (Mat4, u64)>,
    /// The frame at which an instance not yet static becomes so.
    recheck_at: Option<u64>,
    ready: Option<MergedBlas>,
    build: Option<(Vec<Source>, Task<Result<Blas, BvhError>>)>,
    /// A source list whose build failed (warned once); not retried until the list changes.
    failed: Option<Vec<Source>>,
}

impl InstanceMerging {
    /// Counts a frame; returns whether an instance became static, so the plan must be redone.
    pub(crate) fn tick(&mut self) -> bool {
        self.frame += 1;
        self.recheck_at.is_some_and(|f| self.frame >= f)
    }

    /// Takes a finished build; returns whether a merged BLAS landed.
    pub(crate) fn poll(&mut self) -> bool {
        if !self.build.as_ref().is_some_and(|(_, t)| t.is_finished()) {
            return false;
        }
        let (sources, task) = self.build.take().expect("checked above");
        match block_on(task) {
            Ok(blas) => {
                self.ready = Some(MergedBlas {
                    sources,
                    blas: Arc::new(blas),
                });
                true
            }
            Err(error) => {
                warn!(
                    "path tracer: {} static instances cannot be merged, and are traced one by \
                     one: {error}",
                    sources.len()
                );
                self.failed = Some(sources);
                false
            }
        }
    }

    /// Whether a merged BLAS is building.
    pub(crate) fn building(&self) -> bool {
        self.build.is_some()
    }

    /// The merged BLAS that [`InstanceMerging::plan`] may use, to pack into the BLAS buffers.
    pub(crate) fn ready(&self) -> Option<&MergedBlas> {
        self.ready.as_ref()
    }

    /// Updates which instances are static and returns the indices into `candidates` of the
    /// instances the ready merged BLAS covers, in its source order, or `None` where it cannot be
    /// used (none is ready, or one of its sources changed). Starts a build whenever the static
    /// set differs from what is ready or building.
    pub(crate) fn plan(
        &mut self,
        candidates: &[MergeCandidate],
        enabled: bool,
    ) -> Option<Vec<usize>> {
        let frame = self.frame;
        let mut moved = HashMap::with_capacity(candidates.len());
        for c in candidates {
            let since = match self.moved.get(&c.entity) {
                Some(&(m, since)) if m == c.world_from_object => since,
                Some(_) => frame,
                // A new instance counts as static from the start: a scene that loads and stays
                // put merges at once.
                // (Frames count in wrapping arithmetic, so this holds from frame 0.)
                None => frame.wrapping_sub(STATIC_FRAMES),
            };
            moved.insert(c.entity, (c.world_from_object, since));
        }
        self.moved = moved;
        self.recheck_at = None;
        let mut fixed: Vec<usize> = Vec::new();
        for (i, c) in candidates.iter().enumerate() {
            if !c.mergeable {
                continue;
            }
            let since = self.moved[&c.entity].1;
            if frame.wrapping_sub(since) >= STATIC_FRAMES {
                fixed.push(i);
            } else {
                let at = since + STATIC_FRAMES;
                self.recheck_at = Some(self.recheck_at.map_or(at, |r| r.min(at)));
            }
        }
        if !enabled {
            (self.ready, self.build, self.recheck_at) = (None, None, None);
            return None;
        }

        // Smallest meshes first, up to the cap; then in entity order, so that the same set
        // always makes the same source list.
        fixed.sort_by_key(|&i| (candidates[i].blas.triangles.len(), candidates[i].entity));
        let mut total = 0;
        fixed.retain(|&i| {
            total += candidates[i].blas.triangles.len();
            total <= MAX_MERGED_TRIANGLES
        });
        fixed.sort_by_key(|&i| candidates[i].entity);
        let wanted: Vec<Source> = if fixed.len() < 2 {
            Vec::new()
        } else {
            fixed
                .iter()
                .map(|&i| Source {
                    entity: candidates[i].entity,
                    blas: candidates[i].blas.clone(),
                    world_from_object: candidates[i].world_from_object,
                })
                .collect()
        };

        // Scenes may hold thousands of instances: look them up by entity, not by scanning.
        let fixed_by_entity: HashMap<Entity, usize> =
            fixed.iter().map(|&i| (candidates[i].entity, i)).collect();
        let usable = self.ready.as_ref().and_then(|ready| {
            ready
                .sources
                .iter()
                .map(|s| {
                    let i = *fixed_by_entity.get(&s.entity)?;
                    let c = &candidates[i];
                    (Arc::ptr_eq(&c.blas, &s.blas) && c.world_from_object == s.world_from_object)
                        .then_some(i)
                })
                .collect::<Option<Vec<usize>>>()
        });
        if usable.is_none() {
            self.ready = None;
        }
        let have = |sources: Option<&Vec<Source>>| sources.is_some_and(|s| *s == wanted);
        if wanted.is_empty() {
            self.build = None;
        } else if !have(self.ready.as_ref().map(|r| &r.sources))
            && !have(self.build.as_ref().map(|(s, _)| s))
            && !have(self.failed.as_ref())
        {
            let inputs: Vec<(Arc<Blas>, Mat4)> = wanted
                .iter()
                .map(|s| (s.blas.clone(), s.world_from_object))
                .collect();
            let triangles = inputs.iter().map(|(b, _)| b.triangles.len()).sum();
            let params = blas_build_params(triangles);
            let task = AsyncComputeTaskPool::get()
                .spawn(async move { build_merged_blas(&inputs, params) });
            // Replacing a build of an older set drops (cancels) it.
            self.build = Some((wanted, task));
        }
        usable
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu_types::GpuTriangle;

    fn blas(triangles: usize) -> Arc<Blas> {
        Arc::new(Blas {
            triangles: vec![
                GpuTriangle {
                    a: [0.0; 3],
                    b: [1.0, 0.0, 0.0],
                    c: [0.0, 1.0, 0.0],
                    ..default()
                };
                triangles
            ],
            ..default()
        })
    }

    fn candidate(index: u32, blas: &Arc<Blas>, x: f32) -> MergeCandidate {
        MergeCandidate {
            entity: Entity::from_raw_u32(index).unwrap(),
            blas: blas.clone(),
            world_from_object: Mat4::from_translation(Vec3::X * x),
            mergeable: true,
        }
    }

    /// The instances merged, in index order (the merge orders its sources by entity).
    fn sorted(v: Option<Vec<usize>>) -> Option<Vec<usize>> {
        v.map(|mut v| {
            v.sort();
            v
        })
    }

    /// Plans and waits for the build it started, as frames would.
    fn settle(m: &mut InstanceMerging, c: &[MergeCandidate]) -> Option<Vec<usize>> {
        m.plan(c, true);
        while m.building() {
            m.poll();
        }
        sorted(m.plan(c, true))
    }

    #[test]
    fn static_instances_merge_and_a_moved_one_leaves_at_once() {
        bevy::tasks::AsyncComputeTaskPool::get_or_init(bevy::tasks::TaskPool::new);
        let (a, b, c) = (blas(2), blas(3), blas(4));
        let mut m = InstanceMerging::default();
        let mut scene = vec![
            candidate(1, &a, 0.0),
            candidate(2, &b, 2.0),
            candidate(3, &c, 4.0),
        ];
        assert_eq!(settle(&mut m, &scene), Some(vec![0, 1, 2]));

        // Moving one drops the merge in the same plan and starts one without it, which only
        // lands once the mover has stood still long enough.
        scene[1].world_from_object = Mat4::from_translation(Vec3::Y);
        m.tick();
        assert_eq!(m.plan(&scene, true), None);
        while m.building() {
            m.poll();
        }
        assert_eq!(sorted(m.plan(&scene, true)), Some(vec![0, 2]));
        let mut rechecked = false;
        for _ in 0..STATIC_FRAMES {
            rechecked |= m.tick();
        }
        assert!(rechecked, "the mover never became static again");
        assert_eq!(
            sorted(m.plan(&scene, true)),
            Some(vec![0, 2]),
            "still the old merge"
        );
        assert_eq!(settle(&mut m, &scene), Some(vec![0, 1, 2]));

        // A changed BLAS (an edited mesh), an alpha-tested material, switching it off.
        scene[2].blas = blas(4);
        assert_eq!(m.plan(&scene, true), None);
        scene[0].mergeable = false;
        assert_eq!(settle(&mut m, &scene), Some(vec![1, 2]));
        assert_eq!(m.plan(&scene, false), None);
        assert!(m.ready().is_none() && !m.building());
        // One static instance alone is not merged.
        assert_eq!(settle(&mut m, &scene[1..2]), None);
    }

    #[test]
    fn the_cap_keeps_the_largest_meshes_out() {
        bevy::tasks::AsyncComputeTaskPool::get_or_init(bevy::tasks::TaskPool::new);
        let (small, large) = (blas(10), blas(MAX_MERGED_TRIANGLES - 15));
        let mut m = InstanceMerging::default();
        let scene = vec![
            candidate(1, &large, 0.0),
            candidate(2, &small, 1.0),
            candidate(3, &small, 2.0),
        ];
        assert_eq!(settle(&mut m, &scene), Some(vec![1, 2]));
    }
}
