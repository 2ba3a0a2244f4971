//! Change-driven extraction: meshes are converted when they change, materials when they change,
//! and the instance list is rebuilt only when an instance, its transform or its visibility
//! changed. A frame where nothing changed costs one pass over the instances' change ticks.

use super::material::{ExtractedMaterial, extract_material, ignored_fields, material_images};
use super::mesh::MeshSource;
use super::textures::{DecodedTexture, decode_texture};
use bevy::asset::AssetEvent;
use bevy::ecs::entity::EntityHashSet;
use bevy::ecs::system::SystemParam;
use bevy::image::ImageSamplerDescriptor;
use bevy::math::Affine3A;
use bevy::platform::collections::{HashMap, HashSet};
use bevy::prelude::*;
use bevy::render::Extract;
use bevy::render::render_resource::DefaultImageSamplerDescriptor;
use std::sync::Arc;

/// A mesh as the render world holds it.
#[derive(Clone, Debug)]
pub enum MeshState {
    /// Copied out of the main world, waiting for `prepare_scene` to start its conversion and
    /// BLAS build, which run off the render thread.
    Queued(MeshSource),
    /// Converting and building; the number names the build, so that a stale one is ignored.
    Building(u64),
    /// BLAS built and ready to pack.
    Ready(Arc<super::bvh::Blas>),
    /// Cannot be traced, for this reason; instances of it are skipped with a warning.
    Failed(String),
}

/// One traced mesh instance, as extracted.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtractedInstance {
    pub entity: Entity,
    pub mesh: AssetId<Mesh>,
    pub material: AssetId<StandardMaterial>,
    pub world_from_object: Affine3A,
}

/// The scene as the render world knows it, and what changed since the GPU last saw it.
#[derive(Resource, Default)]
pub struct ExtractedScene {
    pub meshes: HashMap<AssetId<Mesh>, MeshState>,
    /// The last BLAS of each mesh whose asset changed, traced in its place until the new one
    /// is built, so that an edit never shows the mesh missing.
    pub previous: HashMap<AssetId<Mesh>, Arc<super::bvh::Blas>>,
    pub materials: HashMap<AssetId<StandardMaterial>, ExtractedMaterial>,
    pub instances: Vec<ExtractedInstance>,
    /// Images that the scene's materials reference, decoded; an image that cannot be used maps
    /// to `None` (and was warned about).
    pub textures: HashMap<AssetId<Image>, Option<Arc<DecodedTexture>>>,
    /// Increments whenever anything that changes the traced image changes.
    pub generation: u64,
    /// Set when meshes were converted or dropped: the BLAS buffers must be repacked.
    pub geometry_dirty: bool,
    /// Set when the instance list or materials changed: TLAS and instance buffers must rebuild.
    pub instances_dirty: bool,
    /// Set when a texture was decoded, changed or dropped: the atlas must be rebuilt.
    pub textures_dirty: bool,
    /// Set when a mesh's conversion or build failed after extraction queued it: the next
    /// extraction walks the instances again, to skip (and name) the entities that use it.
    pub meshes_failed: bool,
    entities_seen: usize,
    /// Images materials use that have not loaded yet.
    waiting_images: HashSet<AssetId<Image>>,
    warned: HashSet<(Entity, String)>,
    warned_materials: HashSet<AssetId<StandardMaterial>>,
}

impl ExtractedScene {
    fn warn_once(&mut self, entity: Entity, reason: String) {
        if self.warned.insert((entity, reason.clone())) {
            warn!("path tracer: skipping entity {entity}: {reason}");
        }
    }
}

type InstanceQuery<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        Ref<'static, Mesh3d>,
        Ref<'static, MeshMaterial3d<StandardMaterial>>,
        Ref<'static, GlobalTransform>,
        Ref<'static, InheritedVisibility>,
    ),
>;

/// The assets an event says were added, changed or dropped.
fn changed_assets<A: Asset>(events: &mut MessageReader<AssetEvent<A>>) -> Vec<AssetId<A>> {
    events
        .read()
        .filter_map(|event| match *event {
            AssetEvent::Added { id }
            | AssetEvent::Modified { id }
            | AssetEvent::Removed { id }
            | AssetEvent::Unused { id } => Some(id),
            AssetEvent::LoadedWithDependencies { .. } => None,
        })
        .collect()
}

/// The main world's asset events the scene follows.
#[derive(SystemParam)]
pub struct SceneAssetEvents<'w, 's> {
    meshes: Extract<'w, 's, MessageReader<'static, 'static, AssetEvent<Mesh>>>,
    materials: Extract<'w, 's, MessageReader<'static, 'static, AssetEvent<StandardMaterial>>>,
    images: Extract<'w, 's, MessageReader<'static, 'static, AssetEvent<Image>>>,
}

/// Copies what changed in the main world's meshes, materials and instances.
pub fn extract_scene(
    mut scene: ResMut<ExtractedScene>,
    instances: Extract<InstanceQuery>,
    meshes: Extract<Res<Assets<Mesh>>>,
    materials: Extract<Res<Assets<StandardMaterial>>>,
    images: Extract<Res<Assets<Image>>>,
    mut events: SceneAssetEvents,
    default_sampler: Option<Res<DefaultImageSamplerDescriptor>>,
) {
    let scene = &mut *scene;
    let (mesh_events, material_events, image_events) = (
        &mut events.meshes,
        &mut events.materials,
        &mut events.images,
    );
    // Asset events invalidate cached conversions; the instance pass below converts again
    // whatever is still referenced.
    let mut assets_changed = std::mem::take(&mut scene.meshes_failed);
    for id in changed_assets(mesh_events) {
        assets_changed = true;
        match scene.meshes.remove(&id) {
            Some(MeshState::Ready(blas)) => {
                scene.previous.insert(id, blas);
                scene.geometry_dirty = true;
            }
            Some(_) => scene.geometry_dirty = true,
            None => {}
        }
    }
    for id in changed_assets(material_events) {
        assets_changed = true;
        if scene.materials.remove(&id).is_some() {
            scene.instances_dirty = true;
        }
    }
    for id in changed_assets(image_events) {
        // A texture that finished loading, changed or went away: decode again what is still used.
        if scene.textures.remove(&id).is_some() {
            scene.textures_dirty = true;
            assets_changed = true;
        } else if scene.waiting_images.contains(&id) {
            assets_changed = true;
        }
    }

    let entities = instances.iter().len();
    let instances_changed = entities != scene.entities_seen
        || instances
            .iter()
            .any(|(_, mesh, material, transform, visibility)| {
                mesh.is_changed()
                    || material.is_changed()
                    || transform.is_changed()
                    || visibility.is_changed()
            });
    if !instances_changed && !assets_changed {
        return;
    }
    scene.entities_seen = entities;

    let mut list = Vec::with_capacity(entities);
    let mut used_materials = HashSet::new();
    let mut used_images = HashSet::new();
    let mut visible = EntityHashSet::default();
    for (entity, mesh, material, transform, visibility) in &instances {
        if !visibility.get() {
            continue;
        }
        let (mesh_id, material_id) = (mesh.id(), material.id());
        let world_from_object = transform.affine();
        if !world_from_object.is_finite() || world_from_object.matrix3.determinant() == 0.0 {
            scene.warn_once(
                entity,
                "its GlobalTransform is singular or not finite".into(),
            );
            continue;
        }

        if !scene.meshes.contains_key(&mesh_id) {
            match meshes.get(mesh_id) {
                // Still loading: the Added event brings it in later.
                None => continue,
                Some(mesh) => {
                    let state = match MeshSource::from_mesh(mesh) {
                        Ok(source) => MeshState::Queued(source),
                        Err(error) => MeshState::Failed(error.to_string()),
                    };
                    scene.meshes.insert(mesh_id, state);
                }
            }
            scene.geometry_dirty = true;
        }
        if let Some(MeshState::Failed(reason)) = scene.meshes.get(&mesh_id) {
            let reason = format!("its mesh {mesh_id} cannot be traced: {reason}");
            scene.warn_once(entity, reason);
            continue;
        }

        if !scene.materials.contains_key(&material_id) {
            let Some(material) = materials.get(material_id) else {
                continue;
            };
            let ignored = ignored_fields(material);
            if !ignored.is_empty() && scene.warned_materials.insert(material_id) {
                warn!(
                    "path tracer: material {material_id} (on entity {entity}) has fields the \
                     path tracer ignores, or values it clamps or replaces: {}",
                    ignored.join(", ")
                );
            }
            scene
                .materials
                .insert(material_id, extract_material(material));
            scene.instances_dirty = true;
        }
        if let Some(material) = materials.get(material_id) {
            for image in material_images(material) {
                used_images.insert(image);
            }
        }

        used_materials.insert(material_id);
        visible.insert(entity);
        list.push(ExtractedInstance {
            entity,
            mesh: mesh_id,
            material: material_id,
            world_from_object,
        });
    }

    // Meshes stay cached while their asset lives (a hidden instance shown again costs no BLAS
    // build); materials are cheap and are dropped once unused.
    scene.materials.retain(|id, _| used_materials.contains(id));
    let used_meshes: HashSet<AssetId<Mesh>> = list.iter().map(|i| i.mesh).collect();
    scene.previous.retain(|id, _| used_meshes.contains(id));
    let default_sampler =
        default_sampler.map_or_else(ImageSamplerDescriptor::linear, |d| d.0.clone());
    scene.update_textures(&used_images, &images, &default_sampler);
    scene.warned.retain(|(entity, _)| !visible.contains(entity));

    if list != scene.instances {
        scene.instances = list;
        scene.instances_dirty = true;
    }
    if scene.instances_dirty || scene.geometry_dirty || scene.textures_dirty {
        scene.generation += 1;
    }
}

impl ExtractedScene {
    /// Decodes the used images not decoded yet and drops the unused ones. Images still loading
    /// are remembered, so that their arrival brings the scene up to date.
    fn update_textures(
        &mut self,
        used: &HashSet<AssetId<Image>>,
        images: &Assets<Image>,
        default_sampler: &ImageSamplerDescriptor,
    ) {
        let before = self.textures.len();
        self.textures.retain(|id, _| used.contains(id));
        if self.textures.len() != before {
            self.textures_dirty = true;
        }
        self.waiting_images.clear();
        for &id in used {
            if self.textures.contains_key(&id) {
                continue;
            }
            let Some(image) = images.get(id) else {
                self.waiting_images.insert(id);
                continue;
            };
            let decoded = match decode_texture(image, default_sampler) {
                Ok(t) => Some(Arc::new(t)),
                Err(error) => {
                    warn!("path tracer: image {id} is traced as white: {error}");
                    None
                }
            };
            self.textures.insert(id, decoded);
            self.textures_dirty = true;
        }
    }
}
