//! Everything per camera: which cameras path trace and with what settings, the environment
//! their rays escape to, their accumulated image and its restarts, and copies of that image
//! for the CPU.

pub(crate) mod accumulation;
pub(crate) mod environment;
mod environment_map;
mod extract;
pub(crate) mod guides;
pub(crate) mod readback;

use crate::stages::PathTracerSystems;
use accumulation::{ViewLayouts, prepare_accumulation};
use bevy::prelude::*;
use bevy::render::{ExtractSchedule, Render, RenderApp, RenderSystems};
use extract::{extract_path_tracer_views, sync_main_world};

/// The view stage: camera extraction, environments, accumulation state and readbacks.
pub(crate) struct ViewPlugin;

impl Plugin for ViewPlugin {
    fn build(&self, app: &mut App) {
        crate::shaders::load_view_libraries(app);
        app.register_type::<crate::settings::PathTracedEnvironment>();
        let (render_readbacks, main_readbacks) = readback::channels();
        app.insert_resource(main_readbacks)
            .add_systems(First, readback::deliver_readbacks);
        if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
            render_app.insert_resource(render_readbacks).add_systems(
                Render,
                readback::map_readbacks.in_set(RenderSystems::Cleanup),
            );
        }
    }

    fn finish(&self, app: &mut App) {
        let Some(render_app) = crate::stages::supported_render_app(app) else {
            return;
        };
        render_app
            .init_resource::<ViewLayouts>()
            .add_systems(
                ExtractSchedule,
                (extract_path_tracer_views, sync_main_world)
                    .chain()
                    .in_set(PathTracerSystems::ExtractViews),
            )
            .add_systems(
                Render,
                prepare_accumulation.in_set(PathTracerSystems::PrepareViews),
            );
    }
}
