//! The frame plan of each path-traced view: how many samples this frame adds, at what
//! resolution (full, or a motion preview's blocks) and bounce limit, how the dispatch spreads
//! them over threads or waves, whether the denoiser runs, and the `View` uniform the kernels
//! read.

use super::pipelines::{KernelFeatures, PathTracePipelines, ResolveSource};
use super::schedule::{TraceLayout, WAVEFRONT_STORAGE_BUFFERS, WaveLayout};
use super::timing::ViewTimer;
use super::wavefront::WaveBuffers;
use crate::gpu_types::{GpuView, LIGHT_SAMPLING_BSDF, LIGHT_SAMPLING_LIGHTS, LIGHT_SAMPLING_MIS};
use crate::scene::GpuScene;
use crate::settings::{
    LightSampling, PathTracer, PathTracerDispatch, PathTracerMode, TraceSchedule,
};
use crate::stages::DenoiserReady;
use crate::view::accumulation::ViewAccumulation;
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    render_resource::PipelineCache,
    renderer::{RenderDevice, RenderQueue},
};

/// How this frame traces a view.
#[derive(Component)]
pub(crate) struct TraceFrame {
    /// Samples this frame's dispatch adds; 0 when nothing is traced this frame.
    pub dispatch_samples: u32,
    /// The features of the kernels this frame runs (`PathTracePipelines::trace_features`).
    pub features: KernelFeatures,
    /// What the resolve shows: the accumulation, or the denoiser's image.
    pub resolve: ResolveSource,
    /// The denoiser runs on this frame's samples (a real-time view that traced this frame).
    pub denoise: bool,
    /// How the megakernel's threads share the frame's samples.
    pub layout: TraceLayout,
    /// The megakernel's workgroup grid this frame (`TraceLayout::workgroups`).
    pub workgroups: UVec2,
    /// Side of the pixel blocks traced as one: 1, or a motion preview's block size.
    pub pixel_size: u32,
    /// This frame's waves where the view traces with the wavefront schedule; `None` for the
    /// megakernel.
    pub wave_layout: Option<WaveLayout>,
    /// Pixel blocks this frame traces (pixels, or preview blocks).
    pub block_count: u32,
    /// The bounce limit of this frame's paths (lower while a motion preview is drawn).
    pub max_bounces: u32,
    /// The wavefront schedule's buffers, once a frame has used it.
    pub wave: Option<WaveBuffers>,
}

/// What the frame plans of every view share.
struct FrameContext<'a> {
    scene: &'a GpuScene,
    cache: &'a PipelineCache,
    device: &'a RenderDevice,
    queue: &'a RenderQueue,
    settings: PathTracerDispatch,
    wavefront: bool,
    /// The largest buffer binding the wave buffers may use.
    max_binding: u64,
}

/// Plans each path-traced view's frame, after the view stage has (re)started its image.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_trace_frames(
    mut commands: Commands,
    mut views: Query<(
        Entity,
        &PathTracer,
        &ExtractedCamera,
        &mut ViewAccumulation,
        Option<&mut TraceFrame>,
        Option<&mut ViewTimer>,
    )>,
    scene: Res<GpuScene>,
    mut pipelines: ResMut<PathTracePipelines>,
    denoiser: Option<Res<DenoiserReady>>,
    pipeline_cache: Res<PipelineCache>,
    dispatch: Option<Res<PathTracerDispatch>>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let limits = device.limits();
    let settings = dispatch.map_or(PathTracerDispatch::default(), |d| *d);
    let context = FrameContext {
        scene: &scene,
        cache: &pipeline_cache,
        device: &device,
        queue: &queue,
        settings,
        wavefront: settings.schedule == TraceSchedule::Wavefront && wavefront_fits(&device),
        max_binding: limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size),
    };
    for (entity, tracer, camera, mut accumulation, mut frame, mut timer) in &mut views {
        let real_time = tracer.mode == PathTracerMode::RealTime;
        let denoised = real_time && tracer.real_time.denoise;
        let resolve = if denoised {
            ResolveSource::Display
        } else {
            ResolveSource::Accumulation
        };
        pipelines.queue_resolve(&pipeline_cache, accumulation.target_format, resolve);
        let wanted = KernelFeatures {
            scene: scene.features,
            guides: denoised,
        };
        let features = pipelines.trace_features(&pipeline_cache, wanted, context.wavefront);
        let denoiser_ready = !denoised || denoiser.as_ref().is_some_and(|d| d.0);
        let ready = features.is_some()
            && denoiser_ready
            && !scene.waiting_for_first_build
            && pipelines
                .resolve_pipeline(&pipeline_cache, accumulation.target_format, resolve)
                .is_some()
            && timer.as_deref().is_none_or(|t| t.0.ready());
        let mut plan = plan_frame(&context, tracer, &accumulation, ready);
        plan.features = features.unwrap_or(wanted);
        plan.resolve = resolve;
        plan.denoise = denoised && plan.dispatch_samples > 0;
        if let Some(layout) = plan.wave_layout {
            plan.wave = frame.as_deref_mut().and_then(|f| f.wave.take());
            prepare_wave_buffers(&context, &pipelines, &mut plan, layout);
        }
        write_view_uniform(&context, tracer, camera, &accumulation, &plan);
        if let Some(timer) = &mut timer {
            let traced = plan.dispatch_samples > 0;
            let frame = traced.then_some((plan.wave_layout, plan.max_bounces));
            timer.0.plan(&queue, frame, accumulation.samples == 0);
        }
        count_frame(&mut accumulation, tracer, &plan);
        match frame {
            Some(mut frame) => *frame = plan,
            None => {
                commands.entity(entity).insert(plan);
            }
        }
    }
}

/// Counts this frame's samples (and, in the real-time mode, frames) into the view's state.
fn count_frame(accumulation: &mut ViewAccumulation, tracer: &PathTracer, plan: &TraceFrame) {
    accumulation.samples += plan.dispatch_samples;
    if tracer.mode == PathTracerMode::RealTime {
        accumulation.converged = false;
        if plan.dispatch_samples > 0 {
            accumulation.frame = accumulation.frame.wrapping_add(1);
            accumulation.history_frames = if accumulation.history_reset {
                1
            } else {
                accumulation.history_frames.saturating_add(1)
            };
        }
        return;
    }
    accumulation.converged = tracer.max_samples != 0 && accumulation.samples >= tracer.max_samples;
}

/// Drops the frame plan (and with it the wave buffers) of every view that stopped path tracing:
/// the view stage removes its accumulation when the camera goes back to raster.
pub(crate) fn drop_untraced_frames(
    mut commands: Commands,
    views: Query<Entity, (With<TraceFrame>, Without<ViewAccumulation>)>,
) {
    for entity in &views {
        commands.entity(entity).remove::<TraceFrame>();
    }
}

/// Whether the adapter binds enough storage buffers for the wavefront kernels (warned once
/// where it does not: the megakernel traces instead).
fn wavefront_fits(device: &RenderDevice) -> bool {
    let have = device.limits().max_storage_buffers_per_shader_stage;
    if have < WAVEFRONT_STORAGE_BUFFERS {
        warn_once!(
            "path tracer: this GPU allows {have} storage buffers per shader stage and the \
             wavefront schedule needs {WAVEFRONT_STORAGE_BUFFERS}; tracing with the megakernel"
        );
    }
    have >= WAVEFRONT_STORAGE_BUFFERS
}

/// This frame's samples, resolution, bounce limit and dispatch layout for a view.
fn plan_frame(
    context: &FrameContext,
    tracer: &PathTracer,
    accumulation: &ViewAccumulation,
    ready: bool,
) -> TraceFrame {
    // A real-time view never converges: every frame brings new samples.
    let remaining = match (tracer.mode, tracer.max_samples) {
        (PathTracerMode::RealTime, _) | (_, 0) => u32::MAX,
        (_, max) => max.saturating_sub(accumulation.samples),
    };
    let previewing = accumulation.previewing;
    let dispatch = match (ready, tracer.paused, previewing) {
        (false, _, _) | (_, true, _) => 0,
        // The next frame restarts anyway (the camera moves, or it stops and full quality
        // begins), so one sample is all a preview frame is worth.
        (true, false, true) => remaining.min(1),
        (true, false, false) => tracer.samples_per_frame.max(1).min(remaining),
    };
    let (pixel_size, max_bounces) = if previewing {
        (
            tracer.preview.pixel_size.clamp(1, 64),
            tracer.preview.max_bounces.min(tracer.max_bounces),
        )
    } else {
        (1, tracer.max_bounces)
    };
    let size = accumulation.size;
    let blocks = (size + pixel_size - 1) / pixel_size;
    let block_count = blocks.x * blocks.y;
    // The wavefront kernels index a frame's paths with 32 bits.
    let dispatch = if context.wavefront {
        dispatch.min((1u32 << 31) / block_count.max(1))
    } else {
        dispatch
    };
    let layout = TraceLayout::new(block_count, dispatch, context.settings.target_threads);
    let wave_layout = (context.wavefront && dispatch > 0).then(|| {
        let shadow_slots = u32::from(context.scene.light_count > 0)
            + u32::from(accumulation.environment.sampled)
            + context.scene.punctual_count;
        WaveLayout::new(
            block_count as u64 * dispatch as u64,
            shadow_slots,
            context.settings.wave_memory,
            context.max_binding,
        )
    });
    TraceFrame {
        dispatch_samples: dispatch,
        features: KernelFeatures {
            scene: context.scene.features,
            guides: false,
        },
        resolve: ResolveSource::Accumulation,
        denoise: false,
        layout,
        workgroups: layout.workgroups(blocks),
        pixel_size,
        wave_layout,
        block_count,
        max_bounces,
        wave: None,
    }
}

/// Reuses the view's wave buffers where they fit `layout`, makes new ones where not, and
/// writes the frame's first-wave header.
fn prepare_wave_buffers(
    context: &FrameContext,
    pipelines: &PathTracePipelines,
    plan: &mut TraceFrame,
    layout: WaveLayout,
) {
    if !plan.wave.as_ref().is_some_and(|w| w.fits(&layout)) {
        plan.wave = Some(WaveBuffers::new(
            context.device,
            context.cache,
            pipelines,
            &layout,
        ));
    }
    let first_wave = layout
        .wave_paths
        .min(plan.block_count * plan.dispatch_samples);
    plan.wave
        .as_ref()
        .expect("made above")
        .start_frame(context.queue, first_wave);
}

/// Writes the `View` uniform the kernels and the resolve read this frame.
fn write_view_uniform(
    context: &FrameContext,
    tracer: &PathTracer,
    camera: &ExtractedCamera,
    accumulation: &ViewAccumulation,
    plan: &TraceFrame,
) {
    let key = &accumulation.key;
    let gpu_view = GpuView {
        world_from_clip: key.world_from_clip.to_cols_array_2d(),
        origin: key.origin.to_array(),
        size: key.size.to_array(),
        ambient: key.ambient.to_array(),
        exposure: camera.exposure,
        sample_base: accumulation.samples,
        sample_count: plan.dispatch_samples,
        max_bounces: plan.max_bounces,
        seed: match tracer.mode {
            PathTracerMode::Progressive => tracer.seed,
            // Each frame's samples are new ones: sample indices start at 0 every frame.
            PathTracerMode::RealTime => frame_seed(tracer.seed, accumulation.frame),
        },
        light_sampling: match tracer.light_sampling {
            LightSampling::Mis => LIGHT_SAMPLING_MIS,
            LightSampling::Lights => LIGHT_SAMPLING_LIGHTS,
            LightSampling::Bsdf => LIGHT_SAMPLING_BSDF,
        },
        russian_roulette_depth: tracer.russian_roulette_depth,
        firefly_clamp: key.firefly_clamp,
        pixel_size: plan.pixel_size,
        sample_lanes: plan.layout.sample_lanes,
        tile_width: plan.layout.tile_width,
        wave_paths: plan.wave_layout.map_or(0, |w| w.wave_paths),
        shadow_slots: plan.wave_layout.map_or(0, |w| w.shadow_slots),
    };
    context
        .queue
        .write_buffer(&accumulation.uniform, 0, bytemuck::bytes_of(&gpu_view));
}

/// The random sequence of a real-time view's `frame`-th frame, independent of every other
/// frame's and of other seeds' (a PCG hash of both; Jarzynski and Olano, "Hash Functions for
/// GPU Rendering", JCGT 2020).
pub(crate) fn frame_seed(seed: u32, frame: u32) -> u32 {
    let pcg = |v: u32| {
        let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
        let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
        (word >> 22) ^ word
    };
    pcg(seed ^ pcg(frame))
}
