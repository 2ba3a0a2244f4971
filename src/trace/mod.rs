//! The passes that consume the scene and the views. Each frame, for each path-traced view:
//!
//! 1. `frame::prepare_trace_frames` (Render, after the view stage): how many samples this frame
//!    adds and how they spread over the GPU (`schedule`), the `View` uniform, and the wavefront
//!    schedule's buffers (`wavefront`);
//! 2. `raster`: Bevy's prepass and main pass skip the view, and its sun cascades go;
//! 3. `pass::path_trace` (Core3d, after the main pass, before tonemapping): the megakernel's
//!    one dispatch or the wavefront kernels wave by wave, then the resolve over the raster
//!    image (`resolve`).
//!
//! The pipelines for each scene's features and each target format live in `pipelines`;
//! `timing` is the hook through which the diagnostics feature times the dispatches.

pub(crate) mod frame;
mod pass;
pub(crate) mod pipelines;
mod raster;
mod resolve;
pub(crate) mod schedule;
pub(crate) mod timing;
mod wavefront;

use crate::stages::PathTracerSystems;
use bevy::core_pipeline::{Core3d, Core3dSystems, tonemapping::tonemapping};
use bevy::prelude::*;
use bevy::render::{Render, RenderApp, RenderStartup, RenderSystems};

/// The trace stage: pipelines, frame plans, the trace and resolve passes.
pub(crate) struct TracePlugin;

impl Plugin for TracePlugin {
    fn build(&self, app: &mut App) {
        let shaders = crate::shaders::load_trace_shaders(app);
        app.register_type::<crate::settings::PathTracerDispatch>()
            .init_resource::<crate::settings::PathTracerDispatch>()
            .add_plugins(bevy::render::extract_resource::ExtractResourcePlugin::<
                crate::settings::PathTracerDispatch,
            >::default());
        if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
            render_app.insert_resource(shaders);
        }
    }

    fn finish(&self, app: &mut App) {
        let Some(render_app) = crate::stages::supported_render_app(app) else {
            return;
        };
        render_app
            .add_systems(RenderStartup, pipelines::init_path_trace_pipelines)
            .add_systems(
                Render,
                (frame::drop_untraced_frames, frame::prepare_trace_frames)
                    .in_set(PathTracerSystems::PrepareFrames),
            )
            .add_systems(
                Render,
                raster::skip_shadow_cascades_of_traced_views
                    .in_set(RenderSystems::PrepareBindGroups),
            )
            .configure_sets(Core3d, Core3dSystems::Prepass.run_if(raster::runs_prepass))
            .configure_sets(
                Core3d,
                Core3dSystems::MainPass.run_if(raster::rasterizes_view),
            )
            .add_systems(
                Core3d,
                pass::path_trace
                    .after(Core3dSystems::MainPass)
                    .before(tonemapping),
            );
    }
}
