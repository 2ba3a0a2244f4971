//! The `Core3d` system that draws a path-traced view: this frame's samples (the megakernel's
//! one dispatch, or the wavefront schedule's kernels wave by wave), a readback copy where one
//! was asked for, the denoiser in the real-time mode (`denoise`), then the resolve over the
//! raster image (`trace::resolve`).

use super::frame::TraceFrame;
use super::pipelines::{ResolveSource, WaveKernels};
use super::raster::TracePlanner;
use super::resolve::{ResolveInput, ResolveTargets, record_resolve};
use super::schedule::{WaveKernel, WaveLayout, wave_kernels};
use super::timing::ViewTimer;
use crate::denoise::{DenoisePipelines, DenoiseView, record_denoise};
use crate::view::accumulation::{ACCUMULATION_HEADER_BYTES, ViewAccumulation};
use crate::view::readback::{ReadbackRequest, RenderReadbacks};
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    diagnostic::{DiagnosticsRecorder, RecordDiagnostics},
    render_resource::{CommandEncoder, ComputePass, ComputePassDescriptor, ComputePipeline},
    renderer::{RenderContext, ViewQuery},
    sync_world::MainEntity,
    view::ViewTarget,
};

/// The path-trace pass: adds this frame's samples, then writes the running mean (times
/// exposure) over the view's raster colour, before tonemapping. Until the first samples exist
/// the raster image stays, so a view never flashes black while shaders compile. In the frames it
/// draws, Bevy's main pass does not run for the view (`trace::raster`), and the resolve applies
/// the camera's clear colour to the target instead.
pub(crate) fn path_trace(
    view: ViewQuery<(
        &ViewAccumulation,
        &TraceFrame,
        &ViewTarget,
        &ExtractedCamera,
        &MainEntity,
        Has<ReadbackRequest>,
        Option<&ViewTimer>,
        Option<&DenoiseView>,
    )>,
    readbacks: Res<RenderReadbacks>,
    planner: TracePlanner,
    denoise_pipelines: Res<DenoisePipelines>,
    mut targets: Local<ResolveTargets>,
    mut ctx: RenderContext,
) {
    let (accumulation, frame, target, camera, main_entity, read, timer, denoiser) =
        view.into_inner();
    if !planner.traces(accumulation, frame) {
        return;
    }
    // A denoised view shows nothing until its denoiser has run once (its state is made the
    // frame the view starts).
    let display = match frame.resolve {
        ResolveSource::Accumulation => Some(&accumulation.resolve_bind_group),
        ResolveSource::Display => denoiser.map(|d| d.resolve_bind_group()),
    };
    let Some(display) = display else {
        return;
    };
    let recorder = ctx.diagnostic_recorder();
    let diagnostics = recorder.as_deref();
    if frame.dispatch_samples > 0 {
        let trace = Trace {
            planner: &planner,
            accumulation,
            frame,
            timer,
            diagnostics,
        };
        trace.record(ctx.command_encoder());
    }
    if read {
        let device = ctx.render_device().clone();
        readbacks.record(
            &device,
            ctx.command_encoder(),
            main_entity.id(),
            accumulation,
        );
    }
    if let (true, Some(denoiser)) = (frame.denoise, denoiser) {
        let cache = &planner.pipeline_cache;
        let encoder = ctx.command_encoder();
        if !record_denoise(encoder, &denoise_pipelines, cache, denoiser, diagnostics) {
            return;
        }
    }
    let resolve = (accumulation, target, camera, main_entity.id());
    let input = ResolveInput {
        source: frame.resolve,
        bind_group: display,
    };
    record_resolve(
        &mut ctx,
        &planner,
        resolve,
        input,
        &mut targets,
        diagnostics,
    );
}

/// One view's trace dispatches for this frame.
struct Trace<'a> {
    planner: &'a TracePlanner<'a>,
    accumulation: &'a ViewAccumulation,
    frame: &'a TraceFrame,
    timer: Option<&'a ViewTimer>,
    diagnostics: Option<&'a DiagnosticsRecorder>,
}

impl Trace<'_> {
    fn record(&self, encoder: &mut CommandEncoder) {
        let (accumulation, frame) = (self.accumulation, self.frame);
        // The first dispatch since a reset: the ray count (and any timer) start over.
        let restart = accumulation.samples == frame.dispatch_samples;
        if restart {
            encoder.clear_buffer(&accumulation.buffer, 0, Some(ACCUMULATION_HEADER_BYTES));
        }
        if let Some(timer) = self.timer {
            timer.0.begin(encoder, restart);
        }
        let scene = self
            .planner
            .scene
            .bind_group
            .as_ref()
            .expect("checked by `traces`");
        let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
            label: Some("path_tracer_trace"),
            timestamp_writes: None,
        });
        let span = self.diagnostics.pass_span(&mut pass, "path_tracer/trace");
        let mut stamps = Stamps {
            timer: self.timer,
            next: 0,
        };
        stamps.stamp(&mut pass);
        pass.set_bind_group(0, scene, &[]);
        pass.set_bind_group(1, &accumulation.bind_group, &[]);
        match frame.wave_layout {
            Some(layout) => self.dispatch_waves(&mut pass, layout, &mut stamps),
            None => {
                let cache = &self.planner.pipeline_cache;
                let megakernel = self
                    .planner
                    .pipelines
                    .megakernel_pipeline(cache, frame.features);
                pass.set_pipeline(megakernel.expect("checked by `traces`"));
                pass.dispatch_workgroups(frame.workgroups.x, frame.workgroups.y, 1);
                stamps.stamp(&mut pass);
            }
        }
        if let Some(timer) = self.timer {
            timer.0.finish(&mut pass);
        }
        span.end(&mut pass);
        drop(pass);
        if let Some(timer) = self.timer {
            timer.0.record(encoder, self.diagnostics);
        }
        // The running ray total, read back by Bevy's render diagnostics where they are on.
        for (word, name) in [(0, "path_tracer/rays_low"), (1, "path_tracer/rays_high")] {
            let offset = word * 4;
            self.diagnostics.record_u32(
                encoder,
                &accumulation.buffer.slice(offset..offset + 4),
                name,
            );
        }
    }

    /// The wavefront schedule's kernels, wave after wave, in [`wave_kernels`]' order.
    fn dispatch_waves(&self, pass: &mut ComputePass, layout: WaveLayout, stamps: &mut Stamps) {
        let frame = self.frame;
        let cache = &self.planner.pipeline_cache;
        let k = self.planner.pipelines.wave_pipelines(cache, frame.features);
        let k: WaveKernels<&ComputePipeline> = k.expect("checked by `traces`");
        let wave = frame
            .wave
            .as_ref()
            .expect("wave buffers exist wherever a wave layout does");
        pass.set_bind_group(2, &wave.bind_group, &[]);
        pass.set_bind_group(3, &wave.args_bind_group, &[]);
        let gather = WaveLayout::gather_workgroups(frame.block_count);
        for _ in 0..layout.waves {
            for kernel in wave_kernels(frame.max_bounces) {
                match kernel {
                    WaveKernel::Generate => {
                        pass.set_pipeline(k.generate);
                        pass.dispatch_workgroups(layout.path_workgroups(), 1, 1);
                    }
                    WaveKernel::CameraRays | WaveKernel::Trace => {
                        pass.set_pipeline(k.trace);
                        pass.dispatch_workgroups_indirect(&wave.args, 16);
                    }
                    WaveKernel::Shade => {
                        pass.set_pipeline(k.shade);
                        pass.dispatch_workgroups_indirect(&wave.args, 0);
                    }
                    WaveKernel::Advance => {
                        pass.set_pipeline(k.advance);
                        pass.dispatch_workgroups(1, 1, 1);
                    }
                    WaveKernel::Gather => {
                        pass.set_pipeline(k.gather);
                        pass.dispatch_workgroups(gather.x, gather.y, 1);
                    }
                    WaveKernel::Next => {
                        pass.set_pipeline(k.next);
                        pass.dispatch_workgroups(1, 1, 1);
                    }
                }
                stamps.stamp(pass);
            }
        }
    }
}

/// Counts the timer's stamps through a pass.
struct Stamps<'a> {
    timer: Option<&'a ViewTimer>,
    next: u32,
}

impl Stamps<'_> {
    fn stamp(&mut self, pass: &mut ComputePass) {
        if let Some(timer) = self.timer {
            timer.0.stamp(pass, self.next);
            self.next += 1;
        }
    }
}
