//! What a traced view spares raster: the conditions under which Bevy's prepass and main pass
//! skip a view whose image the trace writes over this frame, and the sun shadow cascades only
//! that skipped main pass would have read.

use super::frame::TraceFrame;
use super::pipelines::PathTracePipelines;
use crate::scene::GpuScene;
use crate::view::accumulation::ViewAccumulation;
use bevy::core_pipeline::prepass::{
    DeferredPrepass, DepthPrepass, MotionVectorPrepass, NormalPrepass,
};
use bevy::ecs::system::SystemParam;
use bevy::pbr::{LightEntity, ViewLightEntities};
use bevy::prelude::*;
use bevy::render::{render_resource::PipelineCache, renderer::CurrentView};

/// What deciding whether a view is traced this frame reads besides the view: one parameter for
/// the pass and the run conditions that must agree with it.
#[derive(SystemParam)]
pub(crate) struct TracePlanner<'w> {
    pub pipelines: Res<'w, PathTracePipelines>,
    pub pipeline_cache: Res<'w, PipelineCache>,
    pub scene: Res<'w, GpuScene>,
}

impl TracePlanner<'_> {
    /// Whether the trace pass draws this view this frame: it has samples, the scene is bound
    /// and the pipelines it needs this frame have compiled. Otherwise the raster image is what
    /// the view shows.
    pub(crate) fn traces(&self, accumulation: &ViewAccumulation, frame: &TraceFrame) -> bool {
        let cache = &*self.pipeline_cache;
        let kernels_ready = frame.dispatch_samples == 0
            || match frame.wave_layout {
                Some(_) => self
                    .pipelines
                    .wave_pipelines(cache, frame.features)
                    .is_some(),
                None => self
                    .pipelines
                    .megakernel_pipeline(cache, frame.features)
                    .is_some(),
            };
        accumulation.samples > 0
            && self.scene.bind_group.is_some()
            && self
                .pipelines
                .resolve_pipeline(cache, accumulation.target_format, frame.resolve)
                .is_some()
            && kernels_ready
    }
}

/// Run condition of Bevy's prepass and main-pass sets in `Core3d`: false for a view whose image
/// the path tracer writes over this frame, so that no raster work is spent on it (draw calls,
/// clustering, and the GPU time of both). A view with a depth, normal, motion-vector or
/// deferred prepass keeps its prepass, since effects the user asked for may read it.
pub(crate) fn rasterizes_view(
    current: Res<CurrentView>,
    views: Query<(&ViewAccumulation, &TraceFrame)>,
    planner: TracePlanner,
) -> bool {
    views
        .get(current.0)
        .ok()
        .is_none_or(|(a, f)| !planner.traces(a, f))
}

/// Run condition of Bevy's prepass set: [`rasterizes_view`], or the view asked for a prepass.
pub(crate) fn runs_prepass(
    current: Res<CurrentView>,
    prepasses: Query<
        (),
        Or<(
            With<DepthPrepass>,
            With<NormalPrepass>,
            With<MotionVectorPrepass>,
            With<DeferredPrepass>,
        )>,
    >,
    views: Query<(&ViewAccumulation, &TraceFrame)>,
    planner: TracePlanner,
) -> bool {
    prepasses.contains(current.0) || rasterizes_view(current, views, planner)
}

/// Takes the directional lights' shadow cascades of every view the trace draws this frame out
/// of the view's light list, so that Bevy neither preprocesses nor renders shadow maps which only
/// the skipped main pass would read ([`rasterizes_view`]). A sun's cascades are per view: four
/// renders of the scene at the shadow-map size each frame. Point and spot lights' shadow maps
/// serve every view, and stay.
pub(crate) fn skip_shadow_cascades_of_traced_views(
    mut views: Query<(&ViewAccumulation, &TraceFrame, &mut ViewLightEntities)>,
    light_views: Query<&LightEntity>,
    planner: TracePlanner,
) {
    for (accumulation, frame, mut lights) in &mut views {
        if planner.traces(accumulation, frame) {
            lights
                .lights
                .retain(|&e| !matches!(light_views.get(e), Ok(LightEntity::Directional { .. })));
        }
    }
}
