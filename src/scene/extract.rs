//! Change-driven extraction: it reads the main world and nothing else. Meshes are copied when
//! first used and again when their asset changes, materials when they change, and the instance
//! list is rebuilt only when an instance, its transform or its visibility changed. A frame where
//! nothing changed costs one pass over the instances' change ticks.
//!
//! What it copies waits here until `prepare_scene` takes it: mesh copies go to the BLAS library
//! (`scene::blas`), the instance list and materials to the instance buffers, the decoded
//! textures to the atlas.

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

/// One traced mesh instance, as extracted.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ExtractedInstance {
    pub entity: Entity,
    pub mesh: AssetId<Mesh>,
    pub material: AssetId<StandardMaterial>,
    pub world_from_object: Affine3A,
}

/// A mesh copied out of the main world for its BLAS build, or why it cannot be traced.
pub(crate) struct MeshCopy {
    pub mesh: AssetId<Mesh>,
    pub source: Result<MeshSource, String>,
}

/// The scene as the main world last showed it, and what changed since `prepare_scene` last
/// took it.
#[derive(Resource, Default)]
pub(crate) struct ExtractedScene {
    /// Every visible instance whose mesh and material have loaded.
    pub instances: Vec<ExtractedInstance>,
    pub materials: HashMap<AssetId<StandardMaterial>, ExtractedMaterial>,
    /// Images that the scene's materials reference, decoded; an image that cannot be used maps
    /// to `None` (and was warned about).
    pub textures: HashMap<AssetId<Image>, Option<Arc<DecodedTexture>>>,
    /// Set when the instance list or a material changed.
    pub instances_changed: bool,
    /// Set when a texture was decoded, changed or dropped.
    pub textures_changed: bool,
    /// Meshes copied since the last take: new, or edited.
    pub mesh_copies: Vec<MeshCopy>,
    /// Meshes whose asset changed or went away since the last take.
    pub changed_meshes: Vec<AssetId<Mesh>>,
    /// Meshes copied and not changed since, so that a hidden instance shown again costs no copy.
    copied: HashSet<AssetId<Mesh>>,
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

/// The main world's assets the scene reads, and their events.
#[derive(SystemParam)]
pub(crate) struct SceneAssets<'w, 's> {
    meshes: Extract<'w, 's, Res<'static, Assets<Mesh>>>,
    materials: Extract<'w, 's, Res<'static, Assets<StandardMaterial>>>,
    images: Extract<'w, 's, Res<'static, Assets<Image>>>,
    mesh_events: Extract<'w, 's, MessageReader<'static, 'static, AssetEvent<Mesh>>>,
    material_events: Extract<'w, 's, MessageReader<'static, 'static, AssetEvent<StandardMaterial>>>,
    image_events: Extract<'w, 's, MessageReader<'static, 'static, AssetEvent<Image>>>,
    default_sampler: Option<Res<'w, DefaultImageSamplerDescriptor>>,
}

/// Copies what changed in the main world's meshes, materials and instances.
pub(crate) fn extract_scene(
    mut scene: ResMut<ExtractedScene>,
    instances: Extract<InstanceQuery>,
    mut assets: SceneAssets,
) {
    let scene = &mut *scene;
    let assets_changed = scene.follow_asset_events(&mut assets);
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
    let (list, used_images) = scene.walk_instances(&instances, &assets);
    let used_materials: HashSet<_> = list.iter().map(|i| i.material).collect();
    // Materials are cheap, and are dropped once unused.
    scene.materials.retain(|id, _| used_materials.contains(id));
    let default_sampler = assets
        .default_sampler
        .as_ref()
        .map_or_else(ImageSamplerDescriptor::linear, |d| d.0.clone());
    scene.update_textures(&used_images, &assets.images, &default_sampler);
    if list != scene.instances {
        scene.instances = list;
        scene.instances_changed = true;
    }
}

impl ExtractedScene {
    /// Asset events invalidate cached copies; the instance walk copies again whatever is still
    /// referenced. Returns whether any asset the scene uses (or waits for) changed.
    fn follow_asset_events(&mut self, assets: &mut SceneAssets) -> bool {
        let mut changed = false;
        for id in changed_assets(&mut assets.mesh_events) {
            changed = true;
            if self.copied.remove(&id) {
                self.changed_meshes.push(id);
            }
        }
        for id in changed_assets(&mut assets.material_events) {
            changed = true;
            if self.materials.remove(&id).is_some() {
                self.instances_changed = true;
            }
        }
        for id in changed_assets(&mut assets.image_events) {
            // A texture that finished loading, changed or went away: decode again what is
            // still used.
            if self.textures.remove(&id).is_some() {
                self.textures_changed = true;
                changed = true;
            } else if self.waiting_images.contains(&id) {
                changed = true;
            }
        }
        changed
    }

    /// The visible instances whose mesh and material have loaded, copying meshes and materials
    /// not copied yet; and the images their materials use.
    fn walk_instances(
        &mut self,
        instances: &InstanceQuery,
        assets: &SceneAssets,
    ) -> (Vec<ExtractedInstance>, HashSet<AssetId<Image>>) {
        let mut list = Vec::with_capacity(self.entities_seen);
        let mut used_images = HashSet::new();
        let mut listed = EntityHashSet::default();
        for (entity, mesh, material, transform, visibility) in instances {
            if !visibility.get() {
                continue;
            }
            let (mesh_id, material_id) = (mesh.id(), material.id());
            let world_from_object = transform.affine();
            if !world_from_object.is_finite() || world_from_object.matrix3.determinant() == 0.0 {
                self.warn_once(
                    entity,
                    "its GlobalTransform is singular or not finite".into(),
                );
                continue;
            }
            // Still loading: the Added events bring them in later.
            if !self.copy_mesh(mesh_id, &assets.meshes) {
                continue;
            }
            let Some(material) = assets.materials.get(material_id) else {
                continue;
            };
            self.copy_material(entity, material_id, material);
            used_images.extend(material_images(material));
            listed.insert(entity);
            list.push(ExtractedInstance {
                entity,
                mesh: mesh_id,
                material: material_id,
                world_from_object,
            });
        }
        // An entity that recovers is warned about again if it breaks again.
        self.warned.retain(|(entity, _)| !listed.contains(entity));
        (list, used_images)
    }

    /// Copies mesh `id` for its BLAS build unless it already was; false while it is loading.
    fn copy_mesh(&mut self, id: AssetId<Mesh>, meshes: &Assets<Mesh>) -> bool {
        if self.copied.contains(&id) {
            return true;
        }
        let Some(mesh) = meshes.get(id) else {
            return false;
        };
        let source = MeshSource::from_mesh(mesh).map_err(|e| e.to_string());
        self.mesh_copies.push(MeshCopy { mesh: id, source });
        self.copied.insert(id);
        true
    }

    fn copy_material(
        &mut self,
        entity: Entity,
        id: AssetId<StandardMaterial>,
        material: &StandardMaterial,
    ) {
        if self.materials.contains_key(&id) {
            return;
        }
        let ignored = ignored_fields(material);
        if !ignored.is_empty() && self.warned_materials.insert(id) {
            warn!(
                "path tracer: material {id} (on entity {entity}) has fields the path tracer \
                 ignores, or values it clamps or replaces: {}",
                ignored.join(", ")
            );
        }
        self.materials.insert(id, extract_material(material));
        self.instances_changed = true;
    }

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
            self.textures_changed = true;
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
            self.textures_changed = true;
        }
    }
}
