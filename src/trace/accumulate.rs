//! The per-view accumulation state machine: a buffer sized to the viewport, the samples so far,
//! and the key of everything that, when it changes, makes those samples wrong.

use super::dispatch::{
    PathTracerDispatch, TraceLayout, TraceSchedule, WAVE_ARGS_BYTES, WAVE_CONTROL_HEADER_BYTES,
    WAVE_HIT_BYTES, WAVE_PATH_BYTES, WAVE_QUEUE_BYTES, WAVE_SHADOW_RAY_BYTES,
    WAVEFRONT_STORAGE_BUFFERS, WaveLayout,
};
use super::environment::EnvironmentMap;
use super::kernel_times::{self, KernelTimer};
use super::pass::PathTracePipelines;
use crate::gpu_types::{
    GpuAccumulatedPixel, GpuView, LIGHT_SAMPLING_BSDF, LIGHT_SAMPLING_LIGHTS, LIGHT_SAMPLING_MIS,
};
use crate::scene::gpu::{GpuScene, SceneFeatures};
use crate::settings::{LightSampling, PathTracer};
use bevy::camera::{ClearColor, ClearColorConfig};
use bevy::light::{AmbientLight, GlobalAmbientLight};
use bevy::prelude::*;
use bevy::render::render_resource::TextureDataOrder;
use bevy::render::{
    camera::ExtractedCamera,
    render_resource::{
        BindGroup, BindGroupEntries, Buffer, BufferDescriptor, BufferInitDescriptor, BufferUsages,
        Extent3d, PipelineCache, TextureDescriptor, TextureDimension, TextureFormat, TextureUsages,
        TextureView, TextureViewDescriptor,
    },
    renderer::{RenderDevice, RenderQueue},
    view::{ExtractedView, ViewTarget},
};
use std::sync::Arc;

/// Everything the converged image depends on besides the scene. Exposure is absent on purpose:
/// it is applied after accumulation.
#[derive(Clone, Copy, Debug, PartialEq)]
struct AccumulationKey {
    world_from_clip: Mat4,
    origin: UVec2,
    size: UVec2,
    environment: EnvironmentKey,
    ambient: Vec3,
    max_bounces: u32,
    firefly_clamp: f32,
}

/// The environment image of a path-traced camera, decoded in the main world (see
/// `PathTracedEnvironment`). `version` changes whenever the map does.
#[derive(Component, Clone)]
pub struct ExtractedEnvironment {
    pub map: Arc<EnvironmentMap>,
    pub rotation: Quat,
    pub version: u64,
}

/// Which environment a view's GPU objects hold.
#[derive(Clone, Copy, Debug, PartialEq)]
enum EnvironmentKey {
    Image {
        version: u64,
        rotation: Quat,
    },
    /// The clear colour, as uniform radiance.
    Uniform(Vec3),
}

/// A view's environment on the GPU: the uniform block and the radiance and CDF textures.
struct EnvironmentGpu {
    key: EnvironmentKey,
    /// Whether the environment is light-sampled (it has radiance), so path vertices queue a
    /// shadow ray towards it.
    sampled: bool,
    uniform: Buffer,
    radiance: TextureView,
    cdf: TextureView,
}

fn float_texture(
    device: &RenderDevice,
    queue: &RenderQueue,
    label: &'static str,
    size: UVec2,
    format: TextureFormat,
    data: &[u8],
) -> TextureView {
    device
        .create_texture_with_data(
            queue,
            &TextureDescriptor {
                label: Some(label),
                size: Extent3d {
                    width: size.x,
                    height: size.y,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: TextureDimension::D2,
                format,
                usage: TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            TextureDataOrder::LayerMajor,
            data,
        )
        .create_view(&TextureViewDescriptor::default())
}

impl EnvironmentGpu {
    fn new(
        device: &RenderDevice,
        queue: &RenderQueue,
        key: EnvironmentKey,
        map: &EnvironmentMap,
        rotation: Quat,
    ) -> Self {
        let gpu = map.gpu(rotation);
        let uniform = device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("path_tracer_environment"),
            contents: bytemuck::bytes_of(&gpu),
            usage: BufferUsages::UNIFORM,
        });
        let radiance = float_texture(
            device,
            queue,
            "path_tracer_environment_radiance",
            map.size,
            TextureFormat::Rgba32Float,
            bytemuck::cast_slice(&map.radiance),
        );
        let cdf = float_texture(
            device,
            queue,
            "path_tracer_environment_cdf",
            UVec2::new(map.cdf_width, map.size.y + 1),
            TextureFormat::R32Float,
            bytemuck::cast_slice(&map.cdf),
        );
        Self {
            key,
            sampled: gpu.total > 0.0,
            uniform,
            radiance,
            cdf,
        }
    }
}

/// Bytes of the header at the start of a view's accumulation buffer: the 64-bit count of rays
/// traced since the last reset (low word, high word), padded to one pixel's size.
pub const ACCUMULATION_HEADER_BYTES: u64 = size_of::<GpuAccumulatedPixel>() as u64;

/// Bytes of the accumulation buffer of a view of `size` pixels.
pub fn accumulation_bytes(size: UVec2) -> u64 {
    ACCUMULATION_HEADER_BYTES
        + (size.x as u64) * (size.y as u64) * size_of::<GpuAccumulatedPixel>() as u64
}

/// The wavefront schedule's paths in flight for one view (`wavefront.wgsl`), sized for
/// `capacity` paths per wave with `shadow_slots` shadow rays each.
pub struct WaveBuffers {
    /// `WaveControl`: counters, then the path queues.
    pub control: Buffer,
    /// `WaveArgs`: the indirect dispatch arguments.
    pub args: Buffer,
    pub args_bind_group: BindGroup,
    paths: Buffer,
    hits: Buffer,
    shadow_rays: Buffer,
    capacity: u32,
    shadow_slots: u32,
    pub bind_group: BindGroup,
}

impl WaveBuffers {
    fn new(
        device: &RenderDevice,
        pipeline_cache: &PipelineCache,
        pipelines: &PathTracePipelines,
        capacity: u32,
        shadow_slots: u32,
        view: (&Buffer, &Buffer, &EnvironmentGpu),
    ) -> Self {
        let n = capacity as u64;
        let storage = |label: &'static str, size: u64, usage: BufferUsages| {
            device.create_buffer(&BufferDescriptor {
                label: Some(label),
                size,
                usage: BufferUsages::STORAGE | usage,
                mapped_at_creation: false,
            })
        };
        let control = storage(
            "path_tracer_wave_control",
            WAVE_CONTROL_HEADER_BYTES + WAVE_QUEUE_BYTES * n,
            BufferUsages::COPY_DST,
        );
        let args = storage(
            "path_tracer_wave_args",
            WAVE_ARGS_BYTES,
            BufferUsages::INDIRECT | BufferUsages::COPY_DST,
        );
        let args_bind_group = device.create_bind_group(
            "path_tracer_wave_args_bind_group",
            &pipeline_cache.get_bind_group_layout(&pipelines.wave_args_layout),
            &BindGroupEntries::single(args.as_entire_binding()),
        );
        let paths = storage(
            "path_tracer_wave_paths",
            WAVE_PATH_BYTES * n,
            BufferUsages::empty(),
        );
        let hits = storage(
            "path_tracer_wave_hits",
            WAVE_HIT_BYTES * n,
            BufferUsages::empty(),
        );
        let shadow_rays = storage(
            "path_tracer_wave_shadow_rays",
            WAVE_SHADOW_RAY_BYTES * shadow_slots as u64 * n,
            BufferUsages::empty(),
        );
        Self {
            bind_group: wave_bind_group(
                device,
                pipeline_cache,
                pipelines,
                view,
                [&control, &paths, &hits, &shadow_rays],
            ),
            control,
            args,
            args_bind_group,
            paths,
            hits,
            shadow_rays,
            capacity,
            shadow_slots,
        }
    }

    fn fits(&self, layout: &WaveLayout) -> bool {
        wave_buffers_fit(self.capacity, self.shadow_slots, layout)
    }

    fn rebind(
        &mut self,
        device: &RenderDevice,
        pipeline_cache: &PipelineCache,
        pipelines: &PathTracePipelines,
        view: (&Buffer, &Buffer, &EnvironmentGpu),
    ) {
        self.bind_group = wave_bind_group(
            device,
            pipeline_cache,
            pipelines,
            view,
            [&self.control, &self.paths, &self.hits, &self.shadow_rays],
        );
    }
}

/// Whether wave buffers of `capacity` paths with `shadow_slots` shadow rays each serve
/// `layout`: large enough, and not more than four times larger, so that a view that once traced
/// a big frame (an offline batch, a large window) gives the memory back, while small changes of
/// the frame's size do not reallocate every frame.
fn wave_buffers_fit(capacity: u32, shadow_slots: u32, layout: &WaveLayout) -> bool {
    capacity >= layout.wave_paths
        && capacity / 4 <= layout.wave_paths
        && shadow_slots == layout.shadow_slots
}

fn wave_bind_group(
    device: &RenderDevice,
    pipeline_cache: &PipelineCache,
    pipelines: &PathTracePipelines,
    (uniform, buffer, environment): (&Buffer, &Buffer, &EnvironmentGpu),
    [control, paths, hits, shadow_rays]: [&Buffer; 4],
) -> BindGroup {
    device.create_bind_group(
        "path_tracer_wave_bind_group",
        &pipeline_cache.get_bind_group_layout(&pipelines.wave_layout),
        &BindGroupEntries::sequential((
            uniform.as_entire_binding(),
            buffer.as_entire_binding(),
            environment.uniform.as_entire_binding(),
            &environment.radiance,
            &environment.cdf,
            control.as_entire_binding(),
            paths.as_entire_binding(),
            hits.as_entire_binding(),
            shadow_rays.as_entire_binding(),
        )),
    )
}

/// The control header (`WaveControl` in `wavefront.wgsl`) and indirect arguments (`WaveArgs`)
/// for a frame's first wave of `paths` paths: wave 0, all its paths queued, the rest empty.
fn wave_first_header(paths: u32) -> ([u32; 8], [u32; 8]) {
    let mut control = [0u32; 8];
    control[0] = paths;
    let groups = paths.div_ceil(super::dispatch::TRACE_WORKGROUP_SIZE);
    // No shadow rays yet: the first `wave_trace` traces the camera rays alone.
    (control, [groups, 1, 1, 0, groups, 1, 1, 0])
}

/// A view's accumulated samples and the GPU objects that hold them.
#[derive(Component)]
pub struct ViewAccumulation {
    /// A header of [`ACCUMULATION_HEADER_BYTES`], then `size.x * size.y`
    /// [`GpuAccumulatedPixel`]s.
    pub buffer: Buffer,
    pub size: UVec2,
    /// Samples per pixel in `buffer` once this frame's dispatch (if any) has run.
    pub samples: u32,
    /// Samples this frame's dispatch adds; 0 when nothing is traced this frame.
    pub dispatch_samples: u32,
    /// The scene features of the kernels this frame's dispatch runs
    /// (`PathTracePipelines::trace_features`).
    pub trace_features: SceneFeatures,
    /// Restarts since this view started path tracing.
    pub resets: u32,
    /// Frames that traced samples since the image last restarted, this one included: what
    /// [`KernelTimer`]'s total must have timed to hold the image's whole GPU time.
    pub traced_frames: u32,
    pub converged: bool,
    /// This frame's dispatch draws a motion preview (see `MotionPreview`).
    pub previewing: bool,
    /// The trace dispatch's workgroup grid this frame (`TraceLayout::workgroups` over the
    /// frame's pixel blocks).
    pub workgroups: UVec2,
    /// This frame's waves where the view traces with the wavefront schedule; `None` for the
    /// megakernel.
    pub wave_layout: Option<WaveLayout>,
    /// Pixel blocks this frame traces (pixels, or preview blocks).
    pub block_count: u32,
    /// The bounce limit of this frame's paths (lower while a motion preview is drawn).
    pub max_bounces: u32,
    /// The wavefront schedule's buffers, once a frame has used it.
    pub wave: Option<WaveBuffers>,
    /// Timestamps and sums while [`PathTracerDispatch::kernel_timings`] or
    /// [`PathTracerDispatch::gpu_time`] is on.
    pub kernel_timer: Option<KernelTimer>,
    pub trace_bind_group: BindGroup,
    pub resolve_bind_group: BindGroup,
    /// Format of the view target the resolve pass writes.
    pub target_format: TextureFormat,
    uniform: Buffer,
    environment: EnvironmentGpu,
    key: AccumulationKey,
    scene_generation: u64,
}

/// Bevy's ambient light as uniform radiance: colour × brightness, in nits.
fn ambient(camera: Option<&AmbientLight>, global: Option<&GlobalAmbientLight>) -> Vec3 {
    let (color, brightness) = match (camera, global) {
        (Some(a), _) => (a.color, a.brightness),
        (None, Some(g)) => (g.color, g.brightness),
        (None, None) => return Vec3::ZERO,
    };
    let c = color.to_linear();
    let v = Vec3::new(c.red, c.green, c.blue) * brightness;
    if v.is_finite() {
        v.max(Vec3::ZERO)
    } else {
        Vec3::ZERO
    }
}

fn background(camera: &ExtractedCamera, clear_color: &ClearColor) -> Vec3 {
    let color = match camera.clear_color {
        ClearColorConfig::Default => clear_color.0,
        ClearColorConfig::Custom(c) => c,
        ClearColorConfig::None => Color::BLACK,
    };
    let c = color.to_linear();
    Vec3::new(c.red, c.green, c.blue).max(Vec3::ZERO)
}

/// Creates, resizes and resets each path-traced view's accumulation, and decides how many
/// samples this frame traces.
#[allow(clippy::too_many_arguments)]
pub fn prepare_accumulation(
    mut commands: Commands,
    mut views: Query<(
        Entity,
        &PathTracer,
        &ExtractedCamera,
        &ExtractedView,
        &ViewTarget,
        Option<&AmbientLight>,
        Option<&ExtractedEnvironment>,
        Option<&mut ViewAccumulation>,
    )>,
    global_ambient: Option<Res<GlobalAmbientLight>>,
    scene: Res<GpuScene>,
    mut pipelines: ResMut<PathTracePipelines>,
    pipeline_cache: Res<PipelineCache>,
    clear_color: Res<ClearColor>,
    dispatch_settings: Option<Res<PathTracerDispatch>>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let max_texture = device.limits().max_texture_dimension_2d;
    let dispatch_settings = dispatch_settings.map_or(PathTracerDispatch::default(), |d| *d);
    let target_threads = dispatch_settings.target_threads;
    let limits = device.limits();
    let wavefront = dispatch_settings.schedule == TraceSchedule::Wavefront
        && if limits.max_storage_buffers_per_shader_stage >= WAVEFRONT_STORAGE_BUFFERS {
            true
        } else {
            warn_once!(
                "path tracer: this GPU allows {} storage buffers per shader stage and the \
                 wavefront schedule needs {WAVEFRONT_STORAGE_BUFFERS}; tracing with the megakernel",
                limits.max_storage_buffers_per_shader_stage
            );
            false
        };
    let by_kernel = dispatch_settings.kernel_timings;
    let timing_kernels = (by_kernel || dispatch_settings.gpu_time)
        && if kernel_times::supported(&device) {
            true
        } else {
            warn_once!(
                "path tracer: kernel timings or the GPU time are on, but this GPU has no \
                 timestamp queries inside passes; nothing is timed"
            );
            false
        };
    if timing_kernels {
        // Before the first timed frame, so that its sums do not wait on a compile.
        pipelines.queue_kernel_times(&pipeline_cache);
    }
    let max_binding = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    for (entity, settings, camera, view, target, ambient_light, environment, accumulation) in
        &mut views
    {
        let Some(size) = camera.physical_viewport_size else {
            continue;
        };
        if size.x == 0 || size.y == 0 || scene.bind_group.is_none() {
            continue;
        }
        let origin = camera
            .viewport
            .as_ref()
            .map_or(UVec2::ZERO, |v| v.physical_position);
        let world_from_clip = view.world_from_view.to_matrix() * view.clip_from_view.inverse();
        let environment = environment.filter(|e| {
            let fits = e.map.fits_texture_limit(max_texture);
            if !fits {
                warn_once!(
                    "path tracer: an environment of {}×{} texels (and its CDF, a row taller) \
                     exceeds this GPU's {max_texture}; using the clear colour instead",
                    e.map.size.x,
                    e.map.size.y
                );
            }
            fits
        });
        let background = background(camera, &clear_color);
        let environment_key = match environment {
            Some(e) => EnvironmentKey::Image {
                version: e.version,
                rotation: e.rotation,
            },
            None => EnvironmentKey::Uniform(background),
        };
        let key = AccumulationKey {
            world_from_clip,
            origin,
            size,
            environment: environment_key,
            ambient: ambient(ambient_light, global_ambient.as_deref()),
            max_bounces: settings.max_bounces,
            firefly_clamp: settings.firefly_clamp.max(0.0),
        };
        let target_format = target.main_texture_format();
        pipelines.queue_resolve(&pipeline_cache, target_format);
        let build_environment = || match environment {
            Some(e) => EnvironmentGpu::new(&device, &queue, environment_key, &e.map, e.rotation),
            None => EnvironmentGpu::new(
                &device,
                &queue,
                environment_key,
                &EnvironmentMap::uniform(background),
                Quat::IDENTITY,
            ),
        };

        let fresh = accumulation.as_ref().is_none_or(|a| a.size != size);
        let mut state = match accumulation {
            Some(a) if !fresh => a,
            previous => {
                let resets = previous.map_or(0, |a| a.resets + 1);
                let created = create_accumulation(
                    &device,
                    &pipeline_cache,
                    &pipelines,
                    size,
                    key,
                    build_environment(),
                    scene.generation,
                    resets,
                    target_format,
                );
                commands.entity(entity).insert(created);
                // The component lands after this system; trace from the next frame on.
                continue;
            }
        };

        if state.environment.key != environment_key {
            state.environment = build_environment();
            state.trace_bind_group = trace_bind_group(
                &device,
                &pipeline_cache,
                &pipelines,
                &state.uniform,
                &state.buffer,
                &state.environment,
            );
            let state = &mut *state;
            if let Some(wave) = &mut state.wave {
                wave.rebind(
                    &device,
                    &pipeline_cache,
                    &pipelines,
                    (&state.uniform, &state.buffer, &state.environment),
                );
            }
        }
        let camera_moved = state.key.world_from_clip != key.world_from_clip
            || state.key.size != key.size
            || state.key.origin != key.origin;
        let preview = settings.preview;
        let previewing = preview.enabled
            && camera_moved
            && (preview.pixel_size > 1 || preview.max_bounces < settings.max_bounces);
        // Leaving a preview restarts at full quality: preview samples never join the image.
        let leaving_preview = state.previewing && !previewing;
        if settings.reset
            || state.key != key
            || state.scene_generation != scene.generation
            || leaving_preview
        {
            state.samples = 0;
            state.traced_frames = 0;
            state.resets += 1;
            state.key = key;
            state.scene_generation = scene.generation;
        }
        state.target_format = target_format;

        let trace_features = pipelines.trace_features(&pipeline_cache, scene.features, wavefront);
        // A timed image waits for the summing kernel, so that its first frame is timed too.
        let ready = trace_features.is_some()
            && !scene.waiting_for_first_build()
            && pipelines
                .resolve_pipeline(&pipeline_cache, target_format)
                .is_some()
            && (!timing_kernels || pipelines.kernel_times_pipeline(&pipeline_cache).is_some());
        let remaining = match settings.max_samples {
            0 => u32::MAX,
            max => max.saturating_sub(state.samples),
        };
        let dispatch = match (ready, settings.paused, previewing) {
            (false, _, _) | (_, true, _) => 0,
            // The next frame restarts anyway (the camera moves, or it stops and full quality
            // begins), so one sample is all a preview frame is worth.
            (true, false, true) => remaining.min(1),
            (true, false, false) => settings.samples_per_frame.max(1).min(remaining),
        };
        let (pixel_size, max_bounces) = if previewing {
            (
                preview.pixel_size.clamp(1, 64),
                preview.max_bounces.min(settings.max_bounces),
            )
        } else {
            (1, settings.max_bounces)
        };
        let blocks = (size + pixel_size - 1) / pixel_size;
        let block_count = blocks.x * blocks.y;
        // The wavefront kernels index a frame's paths with 32 bits.
        let dispatch = if wavefront {
            dispatch.min((1u32 << 31) / block_count.max(1))
        } else {
            dispatch
        };
        let layout = TraceLayout::new(block_count, dispatch, target_threads);
        let wave_layout = (wavefront && dispatch > 0).then(|| {
            let shadow_slots = u32::from(scene.light_count > 0)
                + u32::from(state.environment.sampled)
                + scene.punctual_count;
            WaveLayout::new(
                block_count as u64 * dispatch as u64,
                shadow_slots,
                dispatch_settings.wave_memory,
                max_binding,
            )
        });
        if let Some(wave_layout) = &wave_layout {
            if !state.wave.as_ref().is_some_and(|w| w.fits(wave_layout)) {
                let state = &mut *state;
                state.wave = Some(WaveBuffers::new(
                    &device,
                    &pipeline_cache,
                    &pipelines,
                    wave_layout.wave_paths,
                    wave_layout.shadow_slots,
                    (&state.uniform, &state.buffer, &state.environment),
                ));
            }
            let first_wave = wave_layout.wave_paths.min(block_count * dispatch);
            let wave = state.wave.as_ref().unwrap();
            let (control, args) = wave_first_header(first_wave);
            queue.write_buffer(&wave.control, 0, bytemuck::bytes_of(&control));
            queue.write_buffer(&wave.args, 0, bytemuck::bytes_of(&args));
        }
        let gpu_view = GpuView {
            world_from_clip: world_from_clip.to_cols_array_2d(),
            origin: origin.to_array(),
            size: size.to_array(),
            ambient: key.ambient.to_array(),
            exposure: camera.exposure,
            sample_base: state.samples,
            sample_count: dispatch,
            max_bounces,
            seed: settings.seed,
            light_sampling: match settings.light_sampling {
                LightSampling::Mis => LIGHT_SAMPLING_MIS,
                LightSampling::Lights => LIGHT_SAMPLING_LIGHTS,
                LightSampling::Bsdf => LIGHT_SAMPLING_BSDF,
            },
            russian_roulette_depth: settings.russian_roulette_depth,
            firefly_clamp: key.firefly_clamp,
            pixel_size,
            sample_lanes: layout.sample_lanes,
            tile_width: layout.tile_width,
            wave_paths: wave_layout.map_or(0, |w| w.wave_paths),
            shadow_slots: wave_layout.map_or(0, |w| w.shadow_slots),
        };
        queue.write_buffer(&state.uniform, 0, bytemuck::bytes_of(&gpu_view));
        if timing_kernels && dispatch > 0 {
            let timer = state.kernel_timer.get_or_insert_with(|| {
                KernelTimer::new(&device, &pipeline_cache, &pipelines.kernel_times_layout)
            });
            timer.prepare(&queue, wave_layout, max_bounces, by_kernel);
        } else if !timing_kernels {
            state.kernel_timer = None;
        } else if let Some(timer) = &mut state.kernel_timer {
            timer.plan = None;
        }
        state.dispatch_samples = dispatch;
        state.trace_features = trace_features.unwrap_or(scene.features);
        state.previewing = previewing;
        state.workgroups = layout.workgroups(blocks);
        state.wave_layout = wave_layout;
        state.max_bounces = max_bounces;
        state.block_count = block_count;
        state.samples += dispatch;
        state.traced_frames += u32::from(dispatch > 0);
        state.converged = settings.max_samples != 0 && state.samples >= settings.max_samples;
    }
}

fn trace_bind_group(
    device: &RenderDevice,
    pipeline_cache: &PipelineCache,
    pipelines: &PathTracePipelines,
    uniform: &Buffer,
    buffer: &Buffer,
    environment: &EnvironmentGpu,
) -> BindGroup {
    device.create_bind_group(
        "path_tracer_trace_bind_group",
        &pipeline_cache.get_bind_group_layout(&pipelines.trace_layout),
        &BindGroupEntries::sequential((
            uniform.as_entire_binding(),
            buffer.as_entire_binding(),
            environment.uniform.as_entire_binding(),
            &environment.radiance,
            &environment.cdf,
        )),
    )
}

#[allow(clippy::too_many_arguments)]
fn create_accumulation(
    device: &RenderDevice,
    pipeline_cache: &PipelineCache,
    pipelines: &PathTracePipelines,
    size: UVec2,
    key: AccumulationKey,
    environment: EnvironmentGpu,
    scene_generation: u64,
    resets: u32,
    target_format: TextureFormat,
) -> ViewAccumulation {
    let buffer = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_accumulation"),
        size: accumulation_bytes(size),
        // COPY_DST: the ray counters in the header are cleared with `clear_buffer`.
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let uniform = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_view"),
        size: size_of::<GpuView>() as u64,
        usage: BufferUsages::UNIFORM | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let trace_bind_group = trace_bind_group(
        device,
        pipeline_cache,
        pipelines,
        &uniform,
        &buffer,
        &environment,
    );
    let resolve_bind_group = device.create_bind_group(
        "path_tracer_resolve_bind_group",
        &pipeline_cache.get_bind_group_layout(&pipelines.resolve_layout),
        &BindGroupEntries::sequential((uniform.as_entire_binding(), buffer.as_entire_binding())),
    );
    ViewAccumulation {
        buffer,
        size,
        samples: 0,
        dispatch_samples: 0,
        trace_features: SceneFeatures::default(),
        resets,
        traced_frames: 0,
        converged: false,
        previewing: false,
        workgroups: UVec2::ZERO,
        wave_layout: None,
        max_bounces: 0,
        block_count: 0,
        wave: None,
        kernel_timer: None,
        trace_bind_group,
        resolve_bind_group,
        target_format,
        uniform,
        environment,
        key,
        scene_generation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wave_buffers_are_reused_only_while_within_four_times_the_need() {
        let layout = |paths: u32, slots: u32| WaveLayout {
            wave_paths: paths,
            waves: 1,
            shadow_slots: slots,
        };
        assert!(wave_buffers_fit(1000, 1, &layout(1000, 1)));
        assert!(wave_buffers_fit(4000, 1, &layout(1000, 1)));
        assert!(!wave_buffers_fit(999, 1, &layout(1000, 1)));
        assert!(!wave_buffers_fit(4004, 1, &layout(1000, 1)));
        assert!(!wave_buffers_fit(1000, 2, &layout(1000, 1)));
    }
}
