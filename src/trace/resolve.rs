//! The resolve: the running mean (or the denoised image) times exposure, written over the view's
//! raster colour before tonemapping, by a compute pass where the target allows storage writes
//! and by a fullscreen fragment pass otherwise (`resolve.wgsl`).

use super::pipelines::{ResolveSource, STORAGE_RESOLVE_FORMAT};
use super::raster::TracePlanner;
use crate::view::accumulation::ViewAccumulation;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    diagnostic::{DiagnosticsRecorder, RecordDiagnostics},
    render_resource::{
        BindGroup, BindGroupEntries, ComputePassDescriptor, LoadOp, RenderPassDescriptor,
        TextureUsages, TextureViewId,
    },
    renderer::RenderContext,
    view::ViewTarget,
};

/// Side of the compute resolve's square workgroups (`@workgroup_size(8, 8, 1)`).
const RESOLVE_WORKGROUP: u32 = 8;

/// Each camera's view target bound as a storage texture, made again when the target changes.
#[derive(Default)]
pub(crate) struct ResolveTargets(HashMap<Entity, (TextureViewId, BindGroup)>);

/// What a resolve reads: the accumulation's bind group, or the denoised image's.
pub(crate) struct ResolveInput<'a> {
    pub source: ResolveSource,
    pub bind_group: &'a BindGroup,
}

/// Records the resolve of `view` (its accumulation, target, camera and main-world entity) from
/// `input`.
pub(crate) fn record_resolve(
    ctx: &mut RenderContext,
    planner: &TracePlanner,
    (accumulation, target, camera, camera_entity): (
        &ViewAccumulation,
        &ViewTarget,
        &ExtractedCamera,
        Entity,
    ),
    input: ResolveInput,
    targets: &mut ResolveTargets,
    diagnostics: Option<&DiagnosticsRecorder>,
) {
    let texture = target.main_texture();
    let storage = planner
        .pipelines
        .resolve_storage_pipeline(&planner.pipeline_cache, input.source)
        .filter(|_| {
            texture.usage().contains(TextureUsages::STORAGE_BINDING)
                && texture.format() == STORAGE_RESOLVE_FORMAT
        });
    // The target's first pass this frame clears it to the camera's clear colour, as the main
    // pass would have. Bevy's upscaling copies only the viewport to the output, but effects that
    // read the main texture beyond it (bloom's mips, say) then see what they see under raster.
    let attachment = target.get_unsampled_color_attachment();
    let Some(storage) = storage else {
        let resolve = planner
            .pipelines
            .resolve_pipeline(
                &planner.pipeline_cache,
                accumulation.target_format,
                input.source,
            )
            .expect("checked by `traces`");
        let mut pass = ctx
            .command_encoder()
            .begin_render_pass(&RenderPassDescriptor {
                label: Some("path_tracer_resolve"),
                color_attachments: &[Some(attachment)],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
        if let Some(viewport) = &camera.viewport {
            let (p, s) = (viewport.physical_position, viewport.physical_size);
            pass.set_viewport(p.x as f32, p.y as f32, s.x as f32, s.y as f32, 0.0, 1.0);
        }
        let span = diagnostics.pass_span(&mut pass, "path_tracer/resolve");
        pass.set_pipeline(resolve);
        pass.set_bind_group(0, input.bind_group, &[]);
        pass.draw(0..3, 0..1);
        span.end(&mut pass);
        return;
    };
    let covers_target = camera.viewport.as_ref().is_none_or(|v| {
        v.physical_position == UVec2::ZERO
            && v.physical_size == UVec2::new(texture.width(), texture.height())
    });
    if matches!(attachment.ops.load, LoadOp::Clear(_)) && !covers_target {
        // A pass that only clears; the compute pass then writes the viewport.
        drop(
            ctx.command_encoder()
                .begin_render_pass(&RenderPassDescriptor {
                    label: Some("path_tracer_clear"),
                    color_attachments: &[Some(attachment)],
                    depth_stencil_attachment: None,
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                }),
        );
    }
    let bind_group = targets.bind_group(ctx, planner, target, camera_entity);
    let mut pass = ctx
        .command_encoder()
        .begin_compute_pass(&ComputePassDescriptor {
            label: Some("path_tracer_resolve"),
            timestamp_writes: None,
        });
    let span = diagnostics.pass_span(&mut pass, "path_tracer/resolve");
    pass.set_pipeline(storage);
    pass.set_bind_group(0, input.bind_group, &[]);
    pass.set_bind_group(1, &bind_group, &[]);
    let size = accumulation.size;
    pass.dispatch_workgroups(
        size.x.div_ceil(RESOLVE_WORKGROUP),
        size.y.div_ceil(RESOLVE_WORKGROUP),
        1,
    );
    span.end(&mut pass);
}

impl ResolveTargets {
    /// The storage binding of `camera`'s target, made again when the target's view changed.
    fn bind_group(
        &mut self,
        ctx: &RenderContext,
        planner: &TracePlanner,
        target: &ViewTarget,
        camera: Entity,
    ) -> BindGroup {
        let view_id = target.main_texture_view().id();
        if let Some((id, group)) = self.0.get(&camera)
            && *id == view_id
        {
            return group.clone();
        }
        let group = ctx.render_device().create_bind_group(
            "path_tracer_resolve_target_bind_group",
            &planner
                .pipeline_cache
                .get_bind_group_layout(&planner.pipelines.resolve_target_layout),
            &BindGroupEntries::single(target.main_texture_view()),
        );
        // Entries of despawned cameras would otherwise stay for good.
        if self.0.len() >= 64 {
            self.0.clear();
        }
        self.0.insert(camera, (view_id, group.clone()));
        group
    }
}
