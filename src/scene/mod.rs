//! Everything that turns the main world's meshes, materials, instances and lights into the scene
//! bind group that the tracing passes consume.
//!
//! ```text
//! ExtractSchedule  extract_scene ─────────► ExtractedScene   (instances, materials, textures,
//!                  extract_punctual_lights ► ExtractedLights   mesh copies, what changed)
//! Render           prepare_scene: textures → BLAS library → geometry buffers → instances,
//!                  TLAS and light list → punctual lights → GpuScene (one bind group)
//! ```

mod blas;
pub(crate) mod bvh;
pub(crate) mod energy;
mod extract;
pub(crate) mod features;
mod geometry;
pub(crate) mod gltf_extras;
mod instances;
pub(crate) mod lights;
pub(crate) mod material;
mod merge;
pub(crate) mod mesh;
mod prepare;
mod storage;
pub(crate) mod textures;

pub use prepare::GpuScene;
pub(crate) use prepare::SceneBindGroupLayout;

use crate::stages::PathTracerSystems;
use bevy::prelude::*;
use bevy::render::{ExtractSchedule, Render, extract_resource::ExtractResourcePlugin};
use extract::{ExtractedScene, extract_scene};
use lights::punctual::{ExtractedLights, extract_punctual_lights};
use prepare::{SceneState, prepare_scene};

/// The scene stage: extraction of what changed, the BLAS library, and the scene bind group.
pub(crate) struct ScenePlugin;

impl Plugin for ScenePlugin {
    fn build(&self, app: &mut App) {
        crate::shaders::load_scene_libraries(app);
        app.register_type::<crate::settings::SunDisc>()
            .register_type::<crate::settings::PathTracerSceneOptions>()
            .init_resource::<crate::settings::PathTracerSceneOptions>()
            .add_plugins(ExtractResourcePlugin::<
                crate::settings::PathTracerSceneOptions,
            >::default())
            .add_systems(PostUpdate, gltf_extras::apply_gltf_light_extras);
    }

    fn finish(&self, app: &mut App) {
        let Some(render_app) = crate::stages::supported_render_app(app) else {
            return;
        };
        render_app
            .init_resource::<ExtractedScene>()
            .init_resource::<ExtractedLights>()
            .init_resource::<SceneState>()
            .init_resource::<GpuScene>()
            .init_resource::<SceneBindGroupLayout>()
            .add_systems(
                ExtractSchedule,
                (extract_scene, extract_punctual_lights).in_set(PathTracerSystems::ExtractScene),
            )
            .add_systems(
                Render,
                prepare_scene.in_set(PathTracerSystems::PrepareScene),
            );
    }
}
