//! The instance level: each traced instance placed with its mesh's offsets and its material,
//! static instances swapped for the merged BLAS where one is ready, the TLAS over the result,
//! and the light list over the instances' emissive triangles.

use super::blas::BlasLibrary;
use super::bvh::{Blas, build_tlas};
use super::extract::ExtractedScene;
use super::features::{InstanceLevel, SceneFeatures};
use super::geometry::GeometryBuffers;
use super::lights::emissive::{alias_table, emissive_triangles};
use super::merge::{InstanceMerging, MergeCandidate};
use super::storage::storage_buffer;
use super::textures::TextureAtlas;
use crate::gpu_types::{
    GpuInstance, GpuMaterial, GpuSceneInfo, INSTANCE_ALPHA, INSTANCE_CULL, INSTANCE_MATERIAL_MASK,
    INSTANCE_MERGED, INSTANCE_MIRRORED, MATERIAL_ALPHA_BLEND, MATERIAL_ALPHA_MASK,
    MATERIAL_CULL_BACK, MATERIAL_CULL_FRONT,
};
use crate::maths::affine_rows;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    render_resource::{Buffer, BufferInitDescriptor, BufferUsages},
    renderer::RenderDevice,
};
use std::sync::Arc;

/// The instance-level buffers (bindings 0 and 4–7 of the scene bind group) and what the CPU
/// needs to interpret hits.
#[derive(Default)]
pub(crate) struct InstanceBuffers {
    pub tlas_nodes: Option<Buffer>,
    pub instances: Option<Buffer>,
    pub materials: Option<Buffer>,
    pub lights: Option<Buffer>,
    pub scene_info: Option<Buffer>,
    /// For each GPU instance (TLAS leaf order, then the merged BLAS's sources): its entity and
    /// its mesh's BLAS; `None` for the merged BLAS itself, which no hit reports.
    pub hit_instances: Vec<Option<(Entity, Arc<Blas>)>>,
    /// For each GPU instance, its world-from-object transform (the identity for the merged
    /// BLAS), for the denoiser's motion vectors.
    pub hit_transforms: Vec<Mat4>,
    /// Instances traced through the merged BLAS of static instances.
    pub merged_instances: u32,
    /// Triangles over all instances.
    pub triangle_count: u64,
    /// Emissive triangles in the light list.
    pub light_count: u32,
    /// What the scene's materials need from the shader, and how rays reach the BLASes.
    pub features: SceneFeatures,
    /// What the instances are, not how they are laid out: merging changes no image.
    packed: (Vec<GpuInstance>, Vec<GpuMaterial>),
    /// What each entity's surface is: its BLAS (by address) and its material.
    surfaces: HashMap<Entity, (usize, GpuMaterial)>,
}

/// What an update of the instance level changed.
#[derive(Clone, Copy, Default)]
pub(crate) struct InstanceChanges {
    /// The instances or their materials changed, not only how they are laid out: the image
    /// changes.
    pub image: bool,
    /// An instance kept from before has another mesh or material: history of the old surface
    /// does not hold for it. Instances that moved, appeared or went away change only `image`.
    pub surfaces: bool,
}

/// An instance with its BLAS and where that sits, before the merge and the TLAS lay it out.
struct Placed {
    entity: Entity,
    blas: Arc<Blas>,
    gpu: GpuInstance,
    world_from_object: Mat4,
    bounds: (Vec3, Vec3),
}

/// The scene's instances with their materials, each material once.
struct Placement {
    placed: Vec<Placed>,
    materials: Vec<GpuMaterial>,
}

/// The TLAS's leaves and the instance buffer in their order.
struct Layout {
    /// The GPU instances: TLAS leaves, then the merged BLAS's sources.
    ordered: Vec<GpuInstance>,
    /// For each GPU instance, its index in the placement (`None`: the merged BLAS).
    sources: Vec<Option<usize>>,
    tlas_nodes: Vec<crate::gpu_types::GpuBvhNode>,
    tlas_depth: usize,
    instances: InstanceLevel,
    merged_blas: Option<Arc<Blas>>,
    merged_instances: u32,
    /// Triangles per axis-order copy in the triangle buffer, 0 without copies.
    axis_copy_stride: u32,
}

impl InstanceBuffers {
    /// Lays the instances out again and uploads them, and says what changed.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn update(
        &mut self,
        device: &RenderDevice,
        scene: &ExtractedScene,
        blases: &mut BlasLibrary,
        geometry: &GeometryBuffers,
        atlas: &TextureAtlas,
        merging: &mut InstanceMerging,
        merge: bool,
    ) -> InstanceChanges {
        let placement = place(scene, blases, geometry, atlas);
        let layout = lay_out(&placement, geometry, merging, merge);
        self.upload(device, &placement, &layout);
        let surfaces: HashMap<Entity, (usize, GpuMaterial)> = placement
            .placed
            .iter()
            .map(|p| {
                let material =
                    placement.materials[(p.gpu.material & INSTANCE_MATERIAL_MASK) as usize];
                (p.entity, (Arc::as_ptr(&p.blas) as usize, material))
            })
            .collect();
        let surfaces_changed = surfaces
            .iter()
            .any(|(e, s)| self.surfaces.get(e).is_some_and(|old| old != s));
        self.surfaces = surfaces;
        let packed = (
            placement.placed.iter().map(|p| p.gpu).collect::<Vec<_>>(),
            placement.materials,
        );
        let image = packed != self.packed;
        self.packed = packed;
        InstanceChanges {
            image,
            surfaces: surfaces_changed,
        }
    }

    fn upload(&mut self, device: &RenderDevice, placement: &Placement, layout: &Layout) {
        let placed = &placement.placed;
        self.merged_instances = layout.merged_instances;
        self.hit_instances = layout
            .sources
            .iter()
            .map(|s| s.map(|i| (placed[i].entity, placed[i].blas.clone())))
            .collect();
        self.hit_transforms = layout
            .sources
            .iter()
            .map(|s| s.map_or(Mat4::IDENTITY, |i| placed[i].world_from_object))
            .collect();
        self.triangle_count = placed.iter().map(|p| p.blas.triangles.len() as u64).sum();
        let blas_depth = placed
            .iter()
            .map(|p| p.blas.depth)
            .chain(layout.merged_blas.as_ref().map(|b| b.depth))
            .max()
            .unwrap_or(1);
        self.features = SceneFeatures {
            instances: layout.instances,
            axis_order_copies: layout.axis_copy_stride != 0,
            ..SceneFeatures::of(&placement.materials).with_stacks(blas_depth, layout.tlas_depth)
        };
        self.tlas_nodes = Some(storage_buffer(
            device,
            "path_tracer_tlas_nodes",
            &layout.tlas_nodes,
        ));
        self.instances = Some(storage_buffer(
            device,
            "path_tracer_instances",
            &layout.ordered,
        ));
        self.materials = Some(storage_buffer(
            device,
            "path_tracer_materials",
            &placement.materials,
        ));
        self.upload_lights(device, placement, layout);
    }

    /// The alias table over emissive triangles and the scene's constants.
    fn upload_lights(&mut self, device: &RenderDevice, placement: &Placement, layout: &Layout) {
        let placed = &placement.placed;
        // In the extracted order, so that the light list (and with it which light a random
        // number picks) does not depend on how the instances are laid out.
        let mut gpu_index = vec![0u32; placed.len()];
        for (index, source) in layout.sources.iter().enumerate() {
            if let Some(i) = source {
                gpu_index[*i] = index as u32;
            }
        }
        let (emitters, weights) = emissive_triangles(
            placed.iter().zip(&gpu_index).map(|(p, &index)| {
                (
                    index,
                    &layout.ordered[index as usize],
                    &p.blas.triangles[..],
                )
            }),
            &placement.materials,
        );
        let lights = alias_table(&emitters, &weights);
        let info = GpuSceneInfo {
            light_count: lights.len() as u32,
            total_light_power: weights.iter().sum::<f64>() as f32,
            axis_copy_stride: layout.axis_copy_stride,
            _pad: 0,
            single_instance: if layout.instances.is_single() {
                layout.ordered[0]
            } else {
                bytemuck::Zeroable::zeroed()
            },
        };
        self.light_count = info.light_count;
        self.lights = Some(storage_buffer(device, "path_tracer_lights", &lights));
        self.scene_info = Some(device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("path_tracer_scene_info"),
            contents: bytemuck::bytes_of(&info),
            usage: BufferUsages::UNIFORM,
        }));
    }
}

/// Each traceable instance with its mesh's offsets in the buffers and its material's slot.
fn place(
    scene: &ExtractedScene,
    blases: &mut BlasLibrary,
    geometry: &GeometryBuffers,
    atlas: &TextureAtlas,
) -> Placement {
    let mut slots: HashMap<AssetId<StandardMaterial>, u32> = HashMap::default();
    let mut materials = Vec::new();
    let mut placed = Vec::new();
    for (instance, blas) in blases.traceable(&scene.instances) {
        let (Some(offsets), Some(material)) = (
            geometry.offsets(instance.mesh),
            scene.materials.get(&instance.material),
        ) else {
            continue;
        };
        let slot = *slots.entry(instance.material).or_insert_with(|| {
            materials.push(material.resolve(|id| atlas.refs.get(&id).copied()));
            materials.len() as u32 - 1
        });
        let world_from_object = Mat4::from(instance.world_from_object);
        let mirrored = world_from_object.determinant() < 0.0;
        placed.push(Placed {
            entity: instance.entity,
            bounds: transformed_bounds(world_from_object, blas.bounds_min, blas.bounds_max),
            gpu: GpuInstance {
                world_from_object: affine_rows(world_from_object),
                object_from_world: affine_rows(world_from_object.inverse()),
                node_offset: offsets.node,
                triangle_offset: offsets.triangle,
                vertex_offset: offsets.vertex,
                material: slot | instance_flags(&materials[slot as usize], mirrored),
            },
            blas,
            world_from_object,
        });
    }
    Placement { placed, materials }
}

/// The merged BLAS's sources, as indices into `placed` in its source order, where the one in
/// the buffers covers them; updates which instances are static (and starts merges) as it goes.
fn merged_sources(
    placed: &[Placed],
    geometry: &GeometryBuffers,
    merging: &mut InstanceMerging,
    merge: bool,
) -> Option<Vec<usize>> {
    let candidates: Vec<MergeCandidate> = placed
        .iter()
        .map(|p| MergeCandidate {
            entity: p.entity,
            blas: p.blas.clone(),
            world_from_object: p.world_from_object,
            mergeable: p.gpu.material & INSTANCE_ALPHA == 0,
        })
        .collect();
    // Only the merged BLAS packed in the buffers can be used: the ready one, since a landing
    // build repacks the buffers in the same frame.
    let sources = merging.plan(&candidates, merge)?;
    let (_, packed) = geometry.merged()?;
    merging
        .ready()
        .is_some_and(|m| Arc::ptr_eq(&m.blas, packed))
        .then_some(sources)
}

/// The TLAS over the instances not merged and the merged BLAS, and the instance buffer in its
/// leaf order followed by the merged BLAS's sources (which shading reads through the merged
/// BLAS's triangles).
fn lay_out(
    placement: &Placement,
    geometry: &GeometryBuffers,
    merging: &mut InstanceMerging,
    merge: bool,
) -> Layout {
    let placed = &placement.placed;
    let sources = merged_sources(placed, geometry, merging, merge);
    let mut in_merge = vec![false; placed.len()];
    for &i in sources.iter().flatten() {
        in_merge[i] = true;
    }
    let mut leaves: Vec<(Option<usize>, GpuInstance)> = Vec::new();
    let mut bounds = Vec::new();
    for (i, p) in placed.iter().enumerate().filter(|(i, _)| !in_merge[*i]) {
        leaves.push((Some(i), p.gpu));
        bounds.push(p.bounds);
    }
    let merged = sources.as_ref().and(geometry.merged());
    if let (Some(s), Some((offsets, blas))) = (&sources, merged) {
        let cull = s
            .iter()
            .any(|&i| placed[i].gpu.material & INSTANCE_CULL != 0);
        leaves.push((
            None,
            GpuInstance {
                world_from_object: affine_rows(Mat4::IDENTITY),
                object_from_world: affine_rows(Mat4::IDENTITY),
                node_offset: offsets.node,
                triangle_offset: offsets.triangle,
                // Set below: the sources follow the TLAS's leaves in the instance buffer.
                vertex_offset: 0,
                material: INSTANCE_MERGED | if cull { INSTANCE_CULL } else { 0 },
            },
        ));
        bounds.push((blas.bounds_min, blas.bounds_max));
    }
    let tlas = build_tlas(&bounds).unwrap_or_else(|error| {
        warn!("path tracer: the scene's instance tree cannot be traced: {error}");
        build_tlas(&[]).expect("an empty TLAS always builds")
    });
    let (mut ordered, mut order): (Vec<GpuInstance>, Vec<Option<usize>>) = tlas
        .order
        .iter()
        .map(|&l| (leaves[l as usize].1, leaves[l as usize].0))
        .unzip();
    if let Some(s) = &sources {
        let first_source = ordered.len() as u32;
        for inst in ordered
            .iter_mut()
            .filter(|i| i.material & INSTANCE_MERGED != 0)
        {
            inst.vertex_offset = first_source;
        }
        ordered.extend(s.iter().map(|&i| placed[i].gpu));
        order.extend(s.iter().map(|&i| Some(i)));
    }
    Layout {
        instances: instance_level(&leaves),
        ordered,
        sources: order,
        tlas_nodes: tlas.nodes,
        tlas_depth: tlas.depth,
        merged_blas: merged.map(|(_, b)| b.clone()),
        merged_instances: sources.map_or(0, |s| s.len() as u32),
        axis_copy_stride: geometry.copy_stride,
    }
}

/// How rays reach the BLASes of a TLAS over `leaves`: straight into the only one where there is
/// one, in world space when its transform is the identity, as a merged BLAS's always is.
fn instance_level(leaves: &[(Option<usize>, GpuInstance)]) -> InstanceLevel {
    match leaves {
        [(_, only)] if only.object_from_world == affine_rows(Mat4::IDENTITY) => {
            InstanceLevel::SingleWorldSpace
        }
        [_] => InstanceLevel::Single,
        _ => InstanceLevel::Tree,
    }
}

/// The `INSTANCE_*` flags traversal needs from an instance's material and transform.
fn instance_flags(m: &GpuMaterial, mirrored: bool) -> u32 {
    let mut flags = 0;
    if m.flags & (MATERIAL_ALPHA_MASK | MATERIAL_ALPHA_BLEND) != 0 {
        flags |= INSTANCE_ALPHA;
    }
    if m.flags & (MATERIAL_CULL_BACK | MATERIAL_CULL_FRONT) != 0 {
        flags |= INSTANCE_CULL;
        if mirrored {
            flags |= INSTANCE_MIRRORED;
        }
    }
    flags
}

/// World bounds of an object-space box under an affine transform (Arvo's method).
fn transformed_bounds(m: Mat4, lo: Vec3, hi: Vec3) -> (Vec3, Vec3) {
    let translation = m.w_axis.truncate();
    let mut out_lo = translation;
    let mut out_hi = translation;
    for (axis, column) in [m.x_axis, m.y_axis, m.z_axis].into_iter().enumerate() {
        let a = column.truncate() * lo[axis];
        let b = column.truncate() * hi[axis];
        out_lo += a.min(b);
        out_hi += a.max(b);
    }
    (out_lo, out_hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transformed_bounds_contain_every_corner() {
        let m = Mat4::from_scale_rotation_translation(
            Vec3::new(2.0, 0.5, 3.0),
            Quat::from_euler(EulerRot::XYZ, 0.3, -1.1, 2.0),
            Vec3::new(5.0, -2.0, 1.0),
        );
        let (lo, hi) = (Vec3::new(-1.0, 0.0, -2.0), Vec3::new(1.0, 3.0, 0.5));
        let (wlo, whi) = transformed_bounds(m, lo, hi);
        for i in 0..8 {
            let c = Vec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let p = m.transform_point3(c);
            assert!(p.cmpge(wlo - 1e-5).all() && p.cmple(whi + 1e-5).all());
        }
    }
}
