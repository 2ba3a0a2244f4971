//! `prepare_scene`: turns what extraction copied into the scene bind group (group 0 of every
//! pass that traces rays). Each part of the bind group is owned by the module that builds it
//! and rebuilt only when what it holds changed; this module only orders them and publishes the
//! result as [`GpuScene`].

use super::blas::BlasLibrary;
use super::bvh::Blas;
use super::energy::specular_albedo_texture;
use super::extract::ExtractedScene;
use super::features::SceneFeatures;
use super::geometry::GeometryBuffers;
use super::instances::InstanceBuffers;
use super::lights::punctual::{ExtractedLights, PunctualLightBuffer};
use super::merge::InstanceMerging;
use super::textures::SceneTextures;
use crate::gpu_types::bindings::{read_only_storage, uniform};
use crate::gpu_types::{
    GpuBvhNode, GpuCwbvhNode, GpuInstance, GpuLightTriangle, GpuMaterial, GpuPunctualLights,
    GpuSceneInfo, GpuTriangle, GpuVertex,
};
use crate::settings::PathTracerSceneOptions;
use bevy::prelude::*;
use bevy::render::{
    render_resource::{
        BindGroup, BindGroupEntries, BindGroupLayoutDescriptor, BindGroupLayoutEntries,
        BindingResource, Buffer, PipelineCache, ShaderStages, TextureSampleType, TextureView,
        binding_types::{texture_2d, texture_2d_array},
    },
    renderer::{RenderDevice, RenderQueue},
};
use std::sync::Arc;
use std::time::Duration;

/// The layout of the scene bind group, shared by every pipeline that traces rays.
#[derive(Resource, Clone)]
pub(crate) struct SceneBindGroupLayout(pub BindGroupLayoutDescriptor);

impl Default for SceneBindGroupLayout {
    fn default() -> Self {
        Self(BindGroupLayoutDescriptor::new(
            "path_tracer_scene_bind_group_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::COMPUTE,
                (
                    read_only_storage::<GpuBvhNode>(),
                    read_only_storage::<GpuCwbvhNode>(),
                    read_only_storage::<GpuTriangle>(),
                    read_only_storage::<GpuVertex>(),
                    read_only_storage::<GpuInstance>(),
                    read_only_storage::<GpuMaterial>(),
                    read_only_storage::<GpuLightTriangle>(),
                    uniform::<GpuSceneInfo>(),
                    uniform::<GpuPunctualLights>(),
                    texture_2d(TextureSampleType::Float { filterable: false }),
                    texture_2d_array(TextureSampleType::Float { filterable: false }),
                ),
            ),
        ))
    }
}

/// The state behind the scene bind group, one part per concern.
#[derive(Resource, Default)]
pub(crate) struct SceneState {
    blases: BlasLibrary,
    merging: InstanceMerging,
    textures: SceneTextures,
    specular_albedo: Option<TextureView>,
    geometry: GeometryBuffers,
    instances: InstanceBuffers,
    punctual: PunctualLightBuffer,
    merge_enabled: bool,
    axis_copies_enabled: bool,
}

/// The scene as the passes that trace it see it: the bind group, when it changed, and what it
/// holds.
#[derive(Resource, Default)]
pub struct GpuScene {
    pub bind_group: Option<BindGroup>,
    /// Grows whenever what the buffers hold changes, and only then: a mesh edit whose BLAS is
    /// still building changes nothing here until the BLAS swaps in.
    pub generation: u64,
    /// Grows whenever what a surface is changes (a mesh, material or texture), not when
    /// instances move, appear or go away, or lights change: the real-time denoiser keeps its
    /// history through those.
    pub surface_generation: u64,
    /// What the scene's materials need from the shader.
    pub features: SceneFeatures,
    /// For each GPU instance: its entity and its mesh's BLAS (`None`: the merged BLAS).
    pub(crate) instances: Vec<Option<(Entity, Arc<Blas>)>>,
    /// For each GPU instance: its world-from-object transform.
    pub(crate) instance_transforms: Vec<Mat4>,
    /// Grows whenever the instance level is laid out again (`instances` may be new).
    pub(crate) instance_generation: u64,
    /// Instances traced through the merged BLAS of static instances (`scene::merge`).
    pub merged_instances: u32,
    /// Triangles over all instances.
    pub triangle_count: u64,
    /// Time spent building BLASes the last time any were built.
    pub blas_build_time: Duration,
    /// Emissive triangles in the light list.
    pub light_count: u32,
    /// Bevy lights (point, spot, directional, rect) in the punctual light block.
    pub punctual_count: u32,
    /// Whether a BLAS (a mesh's or the merged one) is still building.
    pub building: bool,
    /// Whether nothing traced exists yet while the first BLASes build: views keep their raster
    /// image rather than trace an empty scene for a moment.
    pub waiting_for_first_build: bool,
}

impl GpuScene {
    /// Real instances in the traced scene (the merged BLAS not counted).
    pub(crate) fn instance_count(&self) -> u32 {
        self.instances.iter().flatten().count() as u32
    }
}

/// What changed in one frame's preparation.
#[derive(Clone, Copy, Default)]
struct Changes {
    /// Some buffer was replaced: the bind group must be made again.
    rebind: bool,
    /// What the buffers hold changed: views restart their accumulation.
    image: bool,
    /// The instance level was laid out again.
    instances: bool,
    /// What some surface is changed (`GpuScene::surface_generation`).
    surfaces: bool,
}

impl Changes {
    fn add(&mut self, rebind: bool, image: bool) {
        self.rebind |= rebind;
        self.image |= image;
    }
}

/// Builds pending BLASes, then repacks whatever changed and recreates the bind group.
// A system's parameters are the resources it touches; bundling them would only hide that.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_scene(
    mut scene: ResMut<ExtractedScene>,
    lights: Res<ExtractedLights>,
    mut state: ResMut<SceneState>,
    mut gpu: ResMut<GpuScene>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    layout: Res<SceneBindGroupLayout>,
    pipeline_cache: Res<PipelineCache>,
    options: Option<Res<PathTracerSceneOptions>>,
) {
    let (scene, s) = (&mut *scene, &mut *state);
    let merge = options.as_ref().is_none_or(|o| o.merge_static_instances);
    let axis_copies = options.as_ref().is_none_or(|o| o.axis_order_copies);
    let mut changes = Changes::default();
    if s.specular_albedo.is_none() {
        s.specular_albedo = Some(specular_albedo_texture(&device, &queue));
    }
    let atlas_rebuilt = s
        .textures
        .update(&device, &queue, &scene.textures, scene.textures_changed);
    scene.textures_changed = false;
    changes.add(atlas_rebuilt, atlas_rebuilt);
    changes.surfaces |= atlas_rebuilt;

    let meshes = std::mem::take(&mut scene.changed_meshes);
    let blas = s
        .blases
        .update(meshes, std::mem::take(&mut scene.mesh_copies));
    let recheck = s.merging.tick();
    let merge_landed = s.merging.poll();
    let mut repacked = false;
    let copies_toggled = axis_copies != std::mem::replace(&mut s.axis_copies_enabled, axis_copies);
    if blas.meshes || merge_landed || copies_toggled || s.geometry.nodes.is_none() {
        let merged = s.merging.ready().map(|m| m.blas.clone());
        let repack = s
            .geometry
            .update(&device, &s.blases, merged.as_ref(), axis_copies);
        changes.add(repack.repacked, repack.image_changed);
        repacked = repack.repacked;
    }

    let merge_toggled = merge != std::mem::replace(&mut s.merge_enabled, merge);
    let instances_stale = scene.instances_changed || atlas_rebuilt || repacked || blas.failed;
    if instances_stale
        || recheck
        || merge_landed
        || merge_toggled
        || s.instances.instances.is_none()
    {
        let atlas = s.textures.atlas.as_ref().expect("built above");
        let changed = s.instances.update(
            &device,
            scene,
            &mut s.blases,
            &s.geometry,
            atlas,
            &mut s.merging,
            merge,
        );
        scene.instances_changed = false;
        changes.add(true, changed.image);
        changes.surfaces |= changed.surfaces;
        changes.instances = true;
    }
    let lights_changed = s.punctual.update(&device, &lights);
    changes.add(lights_changed, lights_changed);

    publish(&mut gpu, s, changes, &device, &layout, &pipeline_cache);
}

/// Makes the bind group again where a buffer was replaced, and updates what [`GpuScene`] tells
/// the views.
fn publish(
    gpu: &mut GpuScene,
    s: &mut SceneState,
    changes: Changes,
    device: &RenderDevice,
    layout: &SceneBindGroupLayout,
    pipeline_cache: &PipelineCache,
) {
    if changes.rebind || gpu.bind_group.is_none() {
        gpu.bind_group = Some(bind_group(s, device, layout, pipeline_cache));
    }
    if changes.image {
        gpu.generation += 1;
    }
    if changes.surfaces {
        gpu.surface_generation += 1;
    }
    if let Some(time) = s.blases.take_build_time() {
        gpu.blas_build_time = time;
    }
    if changes.instances {
        let i = &s.instances;
        gpu.features = i.features;
        gpu.instances.clone_from(&i.hit_instances);
        gpu.instance_transforms.clone_from(&i.hit_transforms);
        gpu.instance_generation += 1;
        gpu.merged_instances = i.merged_instances;
        gpu.triangle_count = i.triangle_count;
        gpu.light_count = i.light_count;
    }
    gpu.punctual_count = s.punctual.count;
    gpu.building = s.blases.building() || s.merging.building();
    gpu.waiting_for_first_build = gpu.building && s.geometry.is_empty();
}

fn bind_group(
    s: &SceneState,
    device: &RenderDevice,
    layout: &SceneBindGroupLayout,
    pipeline_cache: &PipelineCache,
) -> BindGroup {
    let (g, i) = (&s.geometry, &s.instances);
    fn buffer(b: &Option<Buffer>) -> BindingResource<'_> {
        b.as_ref()
            .expect("built before binding")
            .as_entire_binding()
    }
    let entries = (
        buffer(&i.tlas_nodes),
        buffer(&g.nodes),
        buffer(&g.triangles),
        buffer(&g.vertices),
        buffer(&i.instances),
        buffer(&i.materials),
        buffer(&i.lights),
        buffer(&i.scene_info),
        buffer(&s.punctual.buffer),
        s.specular_albedo.as_ref().expect("built first"),
        &s.textures.atlas.as_ref().expect("built first").view,
    );
    device.create_bind_group(
        "path_tracer_scene_bind_group",
        &pipeline_cache.get_bind_group_layout(&layout.0),
        &BindGroupEntries::sequential(entries),
    )
}
