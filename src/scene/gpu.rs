//! Packs the extracted scene into GPU buffers and the scene bind group (group 0 of every pass
//! that traces rays). Buffers are rebuilt only when what they hold changed.

use super::bvh::{
    BLAS_STACK_SIZE, Blas, TLAS_STACK_SIZE, blas_build_params, build_blas, build_tlas,
};
use super::energy::specular_albedo_table;
use super::extract::{ExtractedScene, MeshState};
use super::lights::{ExtractedLights, alias_table, emissive_triangles};
use super::merge::{InstanceMerging, MergeCandidate};
use super::mesh::{MeshGeometry, MeshSource};
use super::textures::{TextureAtlas, build_atlas};
use crate::gpu_types::bindings::{read_only_storage, uniform};
use crate::gpu_types::{
    GpuBvhNode, GpuCwbvhNode, GpuInstance, GpuLightTriangle, GpuMaterial, GpuPunctualLights,
    GpuSceneInfo, GpuTriangle, GpuVertex, INSTANCE_ALPHA, INSTANCE_CULL, INSTANCE_MERGED,
    INSTANCE_MIRRORED, MATERIAL_ALPHA_BLEND, MATERIAL_ALPHA_MASK, MATERIAL_CULL_BACK,
    MATERIAL_CULL_FRONT, SPECULAR_ALBEDO_SIZE, TEXTURE_PRESENT,
};
use crate::settings::PathTracerSceneOptions;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    render_resource::{
        BindGroup, BindGroupEntries, BindGroupLayoutDescriptor, BindGroupLayoutEntries, Buffer,
        BufferInitDescriptor, BufferUsages, Extent3d, PipelineCache, ShaderStages,
        TextureDataOrder, TextureDescriptor, TextureDimension, TextureFormat, TextureSampleType,
        TextureUsages, TextureView, TextureViewDescriptor,
        binding_types::{texture_2d, texture_2d_array},
    },
    renderer::{RenderDevice, RenderQueue},
};
use bevy::shader::ShaderDefVal;
use bevy::tasks::{AsyncComputeTaskPool, Task, block_on};
use bytemuck::Pod;
use std::sync::Arc;
use std::time::Duration;

/// The layout of the scene bind group, shared by every pipeline that traces rays.
#[derive(Resource, Clone)]
pub struct SceneBindGroupLayout(pub BindGroupLayoutDescriptor);

impl SceneBindGroupLayout {
    pub fn new() -> Self {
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

impl Default for SceneBindGroupLayout {
    fn default() -> Self {
        Self::new()
    }
}

/// The optional parts of the shader a scene needs, compiled in only where some material uses
/// them, and the traversal stacks its BVHs need (`PathTracePipelines` keeps one pipeline per
/// combination).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SceneFeatures {
    /// Some material is alpha-masked or blended: traversal evaluates alpha at every candidate hit.
    pub alpha: bool,
    /// Some material culls faces: camera rays test facing at every candidate hit.
    pub culling: bool,
    /// Some material has a texture.
    pub textures: bool,
    /// Some material has a normal map.
    pub normal_maps: bool,
    /// Some material transmits: absorption inside solids is tracked along paths.
    pub transmission: bool,
    /// Entries of the BLAS traversal stack: the scene's deepest BLAS, rounded up to one of
    /// [`STACK_SIZES`]. WGSL zero-initialises a function's arrays on every call, so a stack
    /// sized for the deepest tree any scene might have costs every ray of every scene; sized to
    /// the scene it made the Cornell box's rays 2× faster on an H100 (docs/BENCHMARKS.md).
    pub blas_stack: u32,
    /// Entries of the TLAS traversal stack, likewise.
    pub tlas_stack: u32,
    /// How rays reach the BLASes.
    pub instances: InstanceLevel,
    /// The triangle buffer holds each triangle in all three cyclic axis orders
    /// ([`append_axis_order_copies`]), so the triangle test reads them in its ray's order.
    pub axis_order_copies: bool,
}

/// The largest scene, in triangles, whose triangle buffer holds axis-order copies (at 144
/// bytes a triangle, 36 MiB). Reading the vertices in the ray's axis order made tray_racing's
/// 4 k-triangle Cornell box 3 % faster on an H200 and its 8.4 M-triangle terrain no faster
/// (docs/BENCHMARKS.md), so larger scenes, where the memory would count, keep one copy.
pub const AXIS_ORDER_COPIES_MAX_TRIANGLES: usize = 1 << 18;

/// Whether a triangle buffer of `triangles` gets axis-order copies, with the option `enabled`.
pub fn wants_axis_copies(enabled: bool, triangles: usize) -> bool {
    enabled && triangles > 0 && triangles <= AXIS_ORDER_COPIES_MAX_TRIANGLES
}

/// Whether turning [`PathTracerSceneOptions::axis_order_copies`] to `enabled` changes what the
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
pub fn append_axis_order_copies(triangles: &mut Vec<GpuTriangle>) {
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

/// How rays reach a scene's BLASes: through the instance tree, or straight into its one leaf.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum InstanceLevel {
    /// Through the instance tree.
    #[default]
    Tree,
    /// The tree has exactly one leaf (one mesh, or every instance merged into one BLAS): rays
    /// walk that BLAS without the tree, whose state would otherwise stay live through the whole
    /// BLAS walk.
    Single,
    /// As `Single`, and that BLAS is in world space (a merged BLAS, or one mesh whose transform
    /// is the identity), so rays go in untransformed. Skipping the transform made the rays of
    /// tray_racing's two scenes 2 % faster on an H100 (docs/BENCHMARKS.md, "Per-ray work").
    SingleWorldSpace,
}

impl InstanceLevel {
    /// Rays skip the instance tree.
    pub fn is_single(self) -> bool {
        self != Self::Tree
    }
}

/// The stack sizes pipelines are compiled for, so that a scene whose BVH depth changes by a
/// level or two does not compile a new pipeline.
pub const STACK_SIZES: [u32; 6] = [8, 16, 24, 32, 48, 64];

/// The smallest of [`STACK_SIZES`] that holds a tree `depth` levels deep, capped at `max`.
/// Ordered traversal pushes at most one node per level, and the WGSL loop keeps its last slot
/// as an overflow guard, so `depth` levels need `depth + 1` entries.
pub fn stack_size(depth: usize, max: usize) -> u32 {
    let need = (depth + 1).min(max) as u32;
    STACK_SIZES
        .into_iter()
        .find(|&s| s >= need)
        .unwrap_or(max as u32)
        .min(max as u32)
}

impl Default for SceneFeatures {
    fn default() -> Self {
        Self {
            alpha: false,
            culling: false,
            textures: false,
            normal_maps: false,
            transmission: false,
            blas_stack: 16,
            tlas_stack: 8,
            instances: InstanceLevel::Tree,
            axis_order_copies: false,
        }
    }
}

impl SceneFeatures {
    /// Everything on: a pipeline that renders any scene.
    pub const ALL: Self = Self {
        alpha: true,
        culling: true,
        textures: true,
        normal_maps: true,
        transmission: true,
        blas_stack: BLAS_STACK_SIZE as u32,
        tlas_stack: TLAS_STACK_SIZE as u32,
        instances: InstanceLevel::Tree,
        // Without copies the triangle test reads the first copy, which is the triangles as they
        // are, so this form traces any scene's buffer.
        axis_order_copies: false,
    };

    /// What `materials` use.
    pub fn of(materials: &[GpuMaterial]) -> Self {
        let any = |f: &dyn Fn(&GpuMaterial) -> bool| materials.iter().any(f);
        let textured = |m: &GpuMaterial| {
            [
                m.base_color_texture,
                m.emissive_texture,
                m.metallic_roughness_texture,
                m.normal_map_texture,
            ]
            .iter()
            .any(|t| t.flags & TEXTURE_PRESENT != 0)
        };
        Self {
            alpha: any(&|m| m.flags & (MATERIAL_ALPHA_MASK | MATERIAL_ALPHA_BLEND) != 0),
            culling: any(&|m| m.flags & (MATERIAL_CULL_BACK | MATERIAL_CULL_FRONT) != 0),
            textures: any(&textured),
            normal_maps: any(&|m| m.normal_map_texture.flags & TEXTURE_PRESENT != 0),
            transmission: any(&|m| m.specular_transmission > 0.0 || m.diffuse_transmission > 0.0),
            ..Self::default()
        }
    }

    /// These features with stacks deep enough for BLASes up to `blas_depth` levels and a TLAS of
    /// `tlas_depth`.
    pub fn with_stacks(self, blas_depth: usize, tlas_depth: usize) -> Self {
        Self {
            blas_stack: stack_size(blas_depth, BLAS_STACK_SIZE),
            tlas_stack: stack_size(tlas_depth, TLAS_STACK_SIZE),
            ..self
        }
    }

    /// The shader defs that compile these features in.
    pub fn shader_defs(&self) -> Vec<ShaderDefVal> {
        let mut defs = Vec::new();
        let mut add = |on: bool, name: &str| {
            if on {
                defs.push(name.into());
            }
        };
        add(self.alpha, "ALPHA");
        add(self.culling, "CULLING");
        add(self.alpha || self.culling, "HIT_FILTER");
        add(self.textures, "TEXTURES");
        add(self.normal_maps, "NORMAL_MAPS");
        add(self.transmission, "TRANSMISSION");
        add(self.instances.is_single(), "SINGLE_INSTANCE");
        add(
            self.instances == InstanceLevel::SingleWorldSpace,
            "WORLD_SPACE_INSTANCE",
        );
        add(self.axis_order_copies, "AXIS_ORDER_COPIES");
        defs.push(ShaderDefVal::UInt(
            "BLAS_STACK_SIZE".into(),
            self.blas_stack,
        ));
        defs.push(ShaderDefVal::UInt(
            "TLAS_STACK_SIZE".into(),
            self.tlas_stack,
        ));
        defs
    }
}

/// Where one mesh's data starts in the packed BLAS buffers.
#[derive(Clone, Copy, Debug, Default)]
struct MeshOffsets {
    node: u32,
    triangle: u32,
    vertex: u32,
}

/// The scene on the GPU, plus what the CPU needs to interpret hits.
#[derive(Resource, Default)]
pub struct GpuScene {
    pub bind_group: Option<BindGroup>,
    /// Grows whenever what the buffers hold changes, and only then: a mesh edit whose BLAS is
    /// still building changes nothing here until the BLAS swaps in.
    pub generation: u64,
    /// For each GPU instance (TLAS leaf order, then the merged BLAS's sources): its entity and
    /// its mesh's BLAS; `None` for the merged BLAS itself, which no hit reports.
    pub instances: Vec<Option<(Entity, Arc<Blas>)>>,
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
    /// What the scene's materials need from the shader.
    pub features: SceneFeatures,
    /// Every material texture, packed.
    pub atlas: Option<TextureAtlas>,
    specular_albedo: Option<TextureView>,
    blas_nodes: Option<Buffer>,
    triangles: Option<Buffer>,
    vertices: Option<Buffer>,
    tlas_nodes: Option<Buffer>,
    instance_buffer: Option<Buffer>,
    materials: Option<Buffer>,
    lights: Option<Buffer>,
    scene_info: Option<Buffer>,
    punctual_lights: Option<Buffer>,
    punctual_generation: Option<u64>,
    offsets: HashMap<AssetId<Mesh>, MeshOffsets>,
    /// Where the merged BLAS sits in the buffers, after every mesh, and which one it is. Held,
    /// not named by address: a freed BLAS's address can come back as the next one's, which would
    /// then pass for the BLAS still in the buffers.
    merged_offsets: Option<(MeshOffsets, Arc<Blas>)>,
    merging: InstanceMerging,
    merge_enabled: bool,
    /// Triangles in the buffers as last packed, before any axis-order copies.
    packed_triangles: usize,
    /// Triangles per axis-order copy in the triangle buffer, 0 without copies.
    axis_copy_stride: u32,
    /// Mesh conversions and BLAS builds in flight, with the number of each (`MeshState::Building`).
    builds: HashMap<AssetId<Mesh>, (u64, Task<Result<Blas, String>>)>,
    /// The number of the last build started.
    last_build: u64,
    /// The BLAS of each mesh in the buffers, to tell a real change from a repack that would
    /// upload the same thing. Held for the same reason as the merged one.
    packed: HashMap<AssetId<Mesh>, Arc<Blas>>,
    packed_instances: (Vec<GpuInstance>, Vec<GpuMaterial>),
    /// Build time summed over the BLASes that finished since the last repack.
    finished_build_time: Duration,
}

impl GpuScene {
    /// Whether any BLAS is still building.
    pub fn building(&self) -> bool {
        !self.builds.is_empty() || self.merging.building()
    }

    /// Real instances in the traced scene (the merged BLAS not counted).
    pub fn instance_count(&self) -> u32 {
        self.instances.iter().flatten().count() as u32
    }

    /// Whether nothing traced exists yet while the first BLASes build: views keep their raster
    /// image rather than trace an empty scene for a moment.
    pub fn waiting_for_first_build(&self) -> bool {
        self.building() && self.packed.is_empty()
    }
}

/// Storage buffers may not be empty: an empty list uploads one zeroed element, which no valid
/// index reaches.
fn storage_buffer<T: Pod + Default>(device: &RenderDevice, label: &str, data: &[T]) -> Buffer {
    let fallback = [T::default()];
    let data = if data.is_empty() { &fallback[..] } else { data };
    device.create_buffer_with_data(&BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::cast_slice(data),
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC,
    })
}

fn rows(m: Mat4) -> [[f32; 4]; 3] {
    let t = m.transpose();
    [
        t.x_axis.to_array(),
        t.y_axis.to_array(),
        t.z_axis.to_array(),
    ]
}

/// Builds pending BLASes, then repacks whatever changed and recreates the bind group.
// A system's parameters are the resources it touches; bundling them would only hide that.
#[allow(clippy::too_many_arguments)]
pub fn prepare_scene(
    mut scene: ResMut<ExtractedScene>,
    punctual: Res<ExtractedLights>,
    mut gpu: ResMut<GpuScene>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    layout: Res<SceneBindGroupLayout>,
    pipeline_cache: Res<PipelineCache>,
    options: Option<Res<PathTracerSceneOptions>>,
) {
    let scene = &mut *scene;
    let merge = options.as_ref().is_none_or(|o| o.merge_static_instances);
    let axis_copies = options.as_ref().is_none_or(|o| o.axis_order_copies);
    let merge_toggled = merge != gpu.merge_enabled;
    gpu.merge_enabled = merge;
    // `rebuilt`: the bind group must be recreated; `changed`: what the buffers hold changed,
    // so views restart accumulation.
    let mut rebuilt = false;
    let mut changed = false;
    if gpu.specular_albedo.is_none() {
        let size = SPECULAR_ALBEDO_SIZE as u32;
        let texture = device.create_texture_with_data(
            &queue,
            &TextureDescriptor {
                label: Some("path_tracer_specular_albedo"),
                size: Extent3d {
                    width: size,
                    height: size,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: TextureDimension::D2,
                format: TextureFormat::R32Float,
                usage: TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            TextureDataOrder::LayerMajor,
            bytemuck::bytes_of(specular_albedo_table()),
        );
        gpu.specular_albedo = Some(texture.create_view(&TextureViewDescriptor::default()));
    }
    if scene.textures_dirty || gpu.atlas.is_none() {
        let mut textures: Vec<_> = scene
            .textures
            .iter()
            .filter_map(|(id, t)| Some((*id, t.as_deref()?)))
            .collect();
        // A stable order packs the same scene the same way every time.
        textures.sort_by_key(|(id, _)| format!("{id:?}"));
        gpu.atlas = Some(build_atlas(&device, &queue, &textures));
        scene.textures_dirty = false;
        scene.instances_dirty = true;
        changed = true;
    }
    // BLASes build on the async compute pool (obvhs spreads each build over the cores), so no
    // frame waits for one; until a build lands, its mesh is traced with its previous BLAS, or
    // not at all.
    let mut landed = false;
    let finished: Vec<AssetId<Mesh>> = gpu
        .builds
        .iter()
        .filter(|(_, (_, task))| task.is_finished())
        .map(|(id, _)| *id)
        .collect();
    for id in finished {
        let (build, task) = gpu.builds.remove(&id).expect("listed above");
        let result = block_on(task);
        // The mesh may have changed again, or gone, while it built: then this BLAS is stale.
        if !matches!(scene.meshes.get(&id), Some(MeshState::Building(b)) if *b == build) {
            continue;
        }
        let state = match result {
            Ok(blas) => {
                gpu.finished_build_time += blas.build_time;
                MeshState::Ready(Arc::new(blas))
            }
            Err(error) => {
                // Extraction names the entities that use it, and skips them.
                scene.meshes_failed = true;
                MeshState::Failed(error)
            }
        };
        scene.meshes.insert(id, state);
        scene.previous.remove(&id);
        landed = true;
    }
    for (id, state) in scene.meshes.iter_mut() {
        if !matches!(state, MeshState::Queued(_)) {
            continue;
        }
        gpu.last_build += 1;
        let build = gpu.last_build;
        let MeshState::Queued(source) = std::mem::replace(state, MeshState::Building(build)) else {
            unreachable!("matched above");
        };
        let id = *id;
        let task = AsyncComputeTaskPool::get().spawn(async move { convert_and_build(id, source) });
        // Replacing a build of older geometry drops (cancels) it.
        gpu.builds.insert(id, (build, task));
    }

    let recheck = gpu.merging.tick();
    let merge_landed = gpu.merging.poll();

    let copies_change =
        copies_repack_needed(axis_copies, gpu.packed_triangles, gpu.axis_copy_stride);
    if scene.geometry_dirty || landed || merge_landed || copies_change || gpu.blas_nodes.is_none() {
        let traced: Vec<(AssetId<Mesh>, &Arc<Blas>)> = scene
            .meshes
            .iter()
            .filter_map(|(id, state)| match state {
                MeshState::Ready(blas) => Some((*id, blas)),
                _ => scene.previous.get(id).map(|blas| (*id, blas)),
            })
            .collect();
        let packed: HashMap<AssetId<Mesh>, Arc<Blas>> = traced
            .iter()
            .map(|(id, blas)| (*id, Arc::clone(blas)))
            .collect();
        let merged = gpu.merging.ready().map(|m| m.blas.clone());
        let meshes_changed = packed.len() != gpu.packed.len()
            || packed
                .iter()
                .any(|(id, blas)| !gpu.packed.get(id).is_some_and(|p| Arc::ptr_eq(p, blas)));
        let merged_changed = match (&merged, &gpu.merged_offsets) {
            (Some(a), Some((_, b))) => !Arc::ptr_eq(a, b),
            (a, b) => a.is_some() != b.is_some(),
        };
        if meshes_changed || merged_changed || gpu.blas_nodes.is_none() || copies_change {
            let mut nodes = Vec::new();
            let mut triangles = Vec::new();
            let mut vertices = Vec::new();
            gpu.offsets.clear();
            for (id, blas) in &traced {
                gpu.offsets.insert(
                    *id,
                    MeshOffsets {
                        node: nodes.len() as u32,
                        triangle: triangles.len() as u32,
                        vertex: vertices.len() as u32,
                    },
                );
                nodes.extend_from_slice(&blas.nodes);
                triangles.extend_from_slice(&blas.triangles);
                vertices.extend_from_slice(&blas.vertices);
            }
            // Last, so that swapping it in or out moves no mesh's offsets.
            gpu.merged_offsets = merged.map(|blas| {
                let offsets = MeshOffsets {
                    node: nodes.len() as u32,
                    triangle: triangles.len() as u32,
                    vertex: vertices.len() as u32,
                };
                nodes.extend_from_slice(&blas.nodes);
                triangles.extend_from_slice(&blas.triangles);
                (offsets, blas)
            });
            gpu.blas_nodes = Some(storage_buffer(&device, "path_tracer_blas_nodes", &nodes));
            gpu.packed_triangles = triangles.len();
            gpu.axis_copy_stride = if wants_axis_copies(axis_copies, triangles.len()) {
                let stride = triangles.len();
                append_axis_order_copies(&mut triangles);
                stride as u32
            } else {
                0
            };
            gpu.triangles = Some(storage_buffer(&device, "path_tracer_triangles", &triangles));
            gpu.vertices = Some(storage_buffer(&device, "path_tracer_vertices", &vertices));
            if !gpu.finished_build_time.is_zero() {
                gpu.blas_build_time = std::mem::take(&mut gpu.finished_build_time);
            }
            gpu.packed = packed;
            scene.instances_dirty = true;
            // The merged BLAS holds what the instances hold: swapping it changes no image.
            changed |= meshes_changed;
            rebuilt = true;
        }
        scene.geometry_dirty = false;
    }

    if scene.instances_dirty
        || recheck
        || merge_landed
        || merge_toggled
        || gpu.instance_buffer.is_none()
    {
        let mut material_slots: HashMap<AssetId<StandardMaterial>, u32> = HashMap::default();
        let mut materials = Vec::new();
        let mut placed = Vec::new();
        let mut bounds = Vec::new();
        for instance in &scene.instances {
            let blas = match scene.meshes.get(&instance.mesh) {
                Some(MeshState::Ready(blas)) => Some(blas),
                _ => scene.previous.get(&instance.mesh),
            };
            let (Some(blas), Some(offsets), Some(material)) = (
                blas,
                gpu.offsets.get(&instance.mesh),
                scene.materials.get(&instance.material),
            ) else {
                continue;
            };
            let atlas = gpu.atlas.as_ref().expect("built above");
            let slot = *material_slots.entry(instance.material).or_insert_with(|| {
                materials.push(material.resolve(|id| atlas.refs.get(&id).copied()));
                materials.len() as u32 - 1
            });
            let world_from_object = Mat4::from(instance.world_from_object);
            let (lo, hi) = transformed_bounds(world_from_object, blas.bounds_min, blas.bounds_max);
            bounds.push((lo, hi));
            placed.push((
                instance.entity,
                blas.clone(),
                GpuInstance {
                    world_from_object: rows(world_from_object),
                    object_from_world: rows(world_from_object.inverse()),
                    node_offset: offsets.node,
                    triangle_offset: offsets.triangle,
                    vertex_offset: offsets.vertex,
                    material: slot
                        | instance_flags(
                            &materials[slot as usize],
                            world_from_object.determinant() < 0.0,
                        ),
                },
                world_from_object,
            ));
        }
        let candidates: Vec<MergeCandidate> = placed
            .iter()
            .map(|(entity, blas, inst, m)| MergeCandidate {
                entity: *entity,
                blas: blas.clone(),
                world_from_object: *m,
                mergeable: inst.material & INSTANCE_ALPHA == 0,
            })
            .collect();
        // Only the merged BLAS packed above can be used: the ready one, since a landing build
        // repacks the buffers in the same frame.
        let sources = gpu
            .merging
            .plan(&candidates, merge)
            .zip(gpu.merged_offsets.clone())
            .filter(|(_, (_, packed))| {
                gpu.merging
                    .ready()
                    .is_some_and(|m| Arc::ptr_eq(&m.blas, packed))
            });
        let mut in_merge = vec![false; placed.len()];
        for &i in sources.iter().flat_map(|(s, _)| s) {
            in_merge[i] = true;
        }
        // The TLAS's leaves: placed instances that are not merged, then the merged BLAS.
        let mut leaves: Vec<(Option<usize>, GpuInstance)> = Vec::new();
        let mut leaf_bounds = Vec::new();
        for (i, p) in placed.iter().enumerate().filter(|(i, _)| !in_merge[*i]) {
            leaves.push((Some(i), p.2));
            leaf_bounds.push(bounds[i]);
        }
        let mut merged_blas = None;
        if let Some((s, (offsets, _))) = &sources {
            let blas = gpu.merging.ready().expect("filtered above").blas.clone();
            let cull = s.iter().any(|&i| placed[i].2.material & INSTANCE_CULL != 0);
            leaves.push((
                None,
                GpuInstance {
                    world_from_object: rows(Mat4::IDENTITY),
                    object_from_world: rows(Mat4::IDENTITY),
                    node_offset: offsets.node,
                    triangle_offset: offsets.triangle,
                    // The sources follow the TLAS's leaves in the instance buffer.
                    vertex_offset: 0,
                    material: INSTANCE_MERGED | if cull { INSTANCE_CULL } else { 0 },
                },
            ));
            leaf_bounds.push((blas.bounds_min, blas.bounds_max));
            merged_blas = Some(blas);
        }
        let tlas = match build_tlas(&leaf_bounds) {
            Ok(tlas) => tlas,
            Err(error) => {
                warn!("path tracer: the scene's instance tree cannot be traced: {error}");
                build_tlas(&[]).expect("an empty TLAS always builds")
            }
        };
        let mut ordered: Vec<GpuInstance> = Vec::with_capacity(placed.len() + 1);
        let mut real: Vec<Option<usize>> = Vec::with_capacity(placed.len() + 1);
        for &l in &tlas.order {
            let (source, inst) = leaves[l as usize];
            ordered.push(inst);
            real.push(source);
        }
        if let Some((s, _)) = &sources {
            let first_source = ordered.len() as u32;
            for inst in ordered
                .iter_mut()
                .filter(|i| i.material & INSTANCE_MERGED != 0)
            {
                inst.vertex_offset = first_source;
            }
            for &i in s {
                ordered.push(placed[i].2);
                real.push(Some(i));
            }
        }
        gpu.merged_instances = sources.as_ref().map_or(0, |(s, _)| s.len() as u32);
        gpu.instances = real
            .iter()
            .map(|r| r.map(|i| (placed[i].0, placed[i].1.clone())))
            .collect();
        gpu.triangle_count = placed.iter().map(|p| p.1.triangles.len() as u64).sum();
        gpu.tlas_nodes = Some(storage_buffer(
            &device,
            "path_tracer_tlas_nodes",
            &tlas.nodes,
        ));
        gpu.instance_buffer = Some(storage_buffer(&device, "path_tracer_instances", &ordered));
        gpu.materials = Some(storage_buffer(&device, "path_tracer_materials", &materials));
        let blas_depth = placed
            .iter()
            .map(|p| p.1.depth)
            .chain(merged_blas.map(|b| b.depth))
            .max()
            .unwrap_or(1);
        // In world space when the transform the walk would apply to rays is the identity, as a
        // merged BLAS's always is.
        let instances = match leaves.as_slice() {
            [(_, only)] if only.object_from_world == rows(Mat4::IDENTITY) => {
                InstanceLevel::SingleWorldSpace
            }
            [_] => InstanceLevel::Single,
            _ => InstanceLevel::Tree,
        };
        gpu.features = SceneFeatures {
            instances,
            axis_order_copies: gpu.axis_copy_stride != 0,
            ..SceneFeatures::of(&materials).with_stacks(blas_depth, tlas.depth)
        };

        // In the extracted order, so that the light list (and with it which light a random
        // number picks) does not depend on how the instances are laid out.
        let mut gpu_index = vec![0u32; placed.len()];
        for (index, r) in real.iter().enumerate() {
            if let Some(i) = r {
                gpu_index[*i] = index as u32;
            }
        }
        let (emitters, weights) = emissive_triangles(
            placed
                .iter()
                .zip(&gpu_index)
                .map(|(p, &index)| (index, &ordered[index as usize], &p.1.triangles[..])),
            &materials,
        );
        let lights = alias_table(&emitters, &weights);
        let info = GpuSceneInfo {
            light_count: lights.len() as u32,
            total_light_power: weights.iter().sum::<f64>() as f32,
            axis_copy_stride: gpu.axis_copy_stride,
            _pad: 0,
            single_instance: if instances.is_single() {
                ordered[0]
            } else {
                bytemuck::Zeroable::zeroed()
            },
        };
        gpu.light_count = info.light_count;
        gpu.lights = Some(storage_buffer(&device, "path_tracer_lights", &lights));
        gpu.scene_info = Some(device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("path_tracer_scene_info"),
            contents: bytemuck::bytes_of(&info),
            usage: BufferUsages::UNIFORM,
        }));
        // What the instances are, not how they are laid out: merging changes no image.
        let packed_instances = (placed.iter().map(|p| p.2).collect::<Vec<_>>(), materials);
        if packed_instances != gpu.packed_instances {
            gpu.packed_instances = packed_instances;
            changed = true;
        }
        scene.instances_dirty = false;
        rebuilt = true;
    }

    if gpu.punctual_generation != Some(punctual.generation) {
        let mut block = GpuPunctualLights {
            count: punctual.lights.len() as u32,
            ..Default::default()
        };
        block.lights[..punctual.lights.len()].copy_from_slice(&punctual.lights);
        gpu.punctual_lights = Some(device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("path_tracer_punctual_lights"),
            contents: bytemuck::bytes_of(&block),
            usage: BufferUsages::UNIFORM,
        }));
        gpu.punctual_generation = Some(punctual.generation);
        gpu.punctual_count = block.count;
        rebuilt = true;
        changed = true;
    }

    if rebuilt || gpu.bind_group.is_none() {
        let buffers = (
            gpu.tlas_nodes.as_ref().unwrap().as_entire_binding(),
            gpu.blas_nodes.as_ref().unwrap().as_entire_binding(),
            gpu.triangles.as_ref().unwrap().as_entire_binding(),
            gpu.vertices.as_ref().unwrap().as_entire_binding(),
            gpu.instance_buffer.as_ref().unwrap().as_entire_binding(),
            gpu.materials.as_ref().unwrap().as_entire_binding(),
            gpu.lights.as_ref().unwrap().as_entire_binding(),
            gpu.scene_info.as_ref().unwrap().as_entire_binding(),
            gpu.punctual_lights.as_ref().unwrap().as_entire_binding(),
            gpu.specular_albedo.as_ref().unwrap(),
            &gpu.atlas.as_ref().unwrap().view,
        );
        gpu.bind_group = Some(device.create_bind_group(
            "path_tracer_scene_bind_group",
            &pipeline_cache.get_bind_group_layout(&layout.0),
            &BindGroupEntries::sequential(buffers),
        ));
    }
    if changed {
        gpu.generation += 1;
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
    fn stacks_hold_one_more_entry_than_the_tree_is_deep() {
        use super::{SceneFeatures, stack_size};
        let cases = [
            (1, 8),
            (7, 8),
            (8, 16),
            (15, 16),
            (16, 24),
            (47, 48),
            (48, 64),
            (63, 64),
            (64, 64),
            (200, 64),
        ];
        for (depth, size) in cases {
            assert_eq!(stack_size(depth, 64), size, "depth {depth}");
        }
        assert_eq!(stack_size(40, 32), 32);
        let f = SceneFeatures::default().with_stacks(20, 3);
        assert_eq!((f.blas_stack, f.tlas_stack), (24, 8));
    }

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
