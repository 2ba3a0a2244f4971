//! The real-time mode's denoiser (`PathTracerMode::RealTime`): each frame's samples, the
//! history reprojected from earlier frames, and the image shown. Per denoised frame, after the
//! trace and before the resolve (`trace::pass`):
//!
//! ```text
//! denoise_tiles     per 8×8 tile: this frame's demodulated samples against the reprojected
//!                   history (the temporal gradient)                        temporal.wgsl
//! denoise_temporal  per pixel: reproject (camera and instance motion), drop history where
//!                   hidden or where lighting changed, blend, moments        temporal.wgsl
//! denoise_fireflies clamps each pixel into its neighbours' range             variance.wgsl
//! denoise_variance  spatial moments where the history is short              variance.wgsl
//! denoise_atrous ×N edge-stopping wavelet filter; the first output is the next frame's
//!                   history, the last multiplies albedo back               atrous.wgsl
//! denoise_taa       temporal anti-aliasing of that: the image shown        taa.wgsl
//! ```
//!
//! The guides come from the tracer's own first hits (`view::guides`); the state each view keeps
//! is in `view` (here, `denoise::view`), the instances' motion in `motion`.

pub(crate) mod gpu_types;
mod motion;
mod pass;
mod pipelines;
mod view;

pub(crate) use pass::record_denoise;
pub(crate) use pipelines::DenoisePipelines;
pub(crate) use view::DenoiseView;

use crate::settings::{PathTracer, PathTracerMode};
use crate::stages::{DenoiserReady, PathTracerSystems};
use crate::trace::frame::TraceFrame;
use crate::view::accumulation::{ViewAccumulation, ViewLayouts};
use bevy::asset::{embedded_asset, load_embedded_asset};
use bevy::prelude::*;
use bevy::render::{
    Render, RenderApp,
    render_resource::PipelineCache,
    renderer::{RenderDevice, RenderQueue},
};
use bevy::shader::load_shader_library;
use motion::InstanceMotions;
use pipelines::DenoiseShaders;
use view::DenoiseGpu;

/// The denoise stage: its shaders, pipelines and per-view state.
pub(crate) struct DenoisePlugin;

impl Plugin for DenoisePlugin {
    fn build(&self, app: &mut App) {
        app.register_type::<crate::settings::RealTime>();
        load_shader_library!(app, "shaders/denoise.wgsl");
        embedded_asset!(app, "shaders/temporal.wgsl");
        embedded_asset!(app, "shaders/variance.wgsl");
        embedded_asset!(app, "shaders/atrous.wgsl");
        embedded_asset!(app, "shaders/taa.wgsl");
        let shaders = DenoiseShaders {
            temporal: load_embedded_asset!(app, "shaders/temporal.wgsl"),
            variance: load_embedded_asset!(app, "shaders/variance.wgsl"),
            atrous: load_embedded_asset!(app, "shaders/atrous.wgsl"),
            taa: load_embedded_asset!(app, "shaders/taa.wgsl"),
        };
        if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
            render_app.insert_resource(DenoisePipelines::new(shaders));
        }
    }

    fn finish(&self, app: &mut App) {
        let Some(render_app) = crate::stages::supported_render_app(app) else {
            return;
        };
        render_app
            .init_resource::<InstanceMotions>()
            .init_resource::<DenoiserReady>()
            .add_systems(
                Render,
                (
                    // Before the frames are planned, which wait for the pipelines.
                    queue_denoise_pipelines.in_set(PathTracerSystems::PrepareViews),
                    (drop_undenoised_views, prepare_denoise)
                        .in_set(PathTracerSystems::PrepareDenoise),
                ),
            );
    }
}

/// Creates, resizes and drops each view's denoiser state, and sets up the frames that denoise:
/// the instances' motion once, then each view's constants and bind groups.
#[allow(clippy::too_many_arguments)]
fn prepare_denoise(
    mut commands: Commands,
    mut views: Query<(
        Entity,
        &PathTracer,
        &ViewAccumulation,
        &TraceFrame,
        Option<&mut DenoiseView>,
    )>,
    scene: Res<crate::scene::GpuScene>,
    mut motion: ResMut<InstanceMotions>,
    pipelines: Res<DenoisePipelines>,
    view_layouts: Res<ViewLayouts>,
    cache: Res<PipelineCache>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let gpu = DenoiseGpu {
        device: &device,
        queue: &queue,
        cache: &cache,
        layouts: &pipelines.layouts,
        view_layouts: &view_layouts,
    };
    if views.iter().any(|(_, _, _, frame, _)| frame.denoise) {
        motion.update(&scene, &device, &queue);
    }
    for (entity, tracer, accumulation, frame, state) in &mut views {
        let denoised = tracer.mode == PathTracerMode::RealTime && tracer.real_time.denoise;
        if !denoised {
            if state.is_some() {
                commands.entity(entity).remove::<DenoiseView>();
            }
            continue;
        }
        let mut fresh = None;
        let state = match state {
            Some(state) if state.serves(accumulation) => state.into_inner(),
            _ => fresh.insert(DenoiseView::new(&gpu, accumulation)),
        };
        if accumulation.history_reset {
            state.drop_history();
        }
        if frame.denoise {
            state.begin_frame(&gpu, accumulation, &motion, &tracer.real_time);
        }
        if let Some(state) = fresh {
            commands.entity(entity).insert(state);
        }
    }
}

/// Compiles the denoiser's pipelines once a view wants them, and says when they are ready.
fn queue_denoise_pipelines(
    views: Query<&PathTracer>,
    mut pipelines: ResMut<DenoisePipelines>,
    cache: Res<PipelineCache>,
    mut ready: ResMut<DenoiserReady>,
) {
    let wanted = views
        .iter()
        .any(|t| t.mode == PathTracerMode::RealTime && t.real_time.denoise);
    if wanted {
        ready.0 = pipelines.queue(&cache);
    }
}

/// Drops the denoiser state of views that stopped path tracing.
fn drop_undenoised_views(
    mut commands: Commands,
    views: Query<Entity, (With<DenoiseView>, Without<ViewAccumulation>)>,
) {
    for entity in &views {
        commands.entity(entity).remove::<DenoiseView>();
    }
}
