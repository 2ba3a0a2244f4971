//! The per-view accumulation state machine: a buffer sized to the viewport, the samples so far,
//! and the key of everything that, when it changes, makes those samples wrong.

use super::pass::PathTracePipelines;
use crate::gpu_types::{
    GpuAccumulatedPixel, GpuView, LIGHT_SAMPLING_BSDF, LIGHT_SAMPLING_LIGHTS, LIGHT_SAMPLING_MIS,
};
use crate::scene::gpu::GpuScene;
use crate::settings::{LightSampling, PathTracer};
use bevy::camera::{ClearColor, ClearColorConfig};
use bevy::light::{AmbientLight, GlobalAmbientLight};
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    render_resource::{
        BindGroup, BindGroupEntries, Buffer, BufferDescriptor, BufferUsages, PipelineCache,
        TextureFormat,
    },
    renderer::{RenderDevice, RenderQueue},
    view::{ExtractedView, ViewTarget},
};

/// Everything the converged image depends on besides the scene. Exposure is absent on purpose:
/// it is applied after accumulation.
#[derive(Clone, Copy, Debug, PartialEq)]
struct AccumulationKey {
    world_from_clip: Mat4,
    origin: UVec2,
    size: UVec2,
    background: Vec3,
    ambient: Vec3,
    max_bounces: u32,
    firefly_clamp: f32,
}

/// A view's accumulated samples and the GPU objects that hold them.
#[derive(Component)]
pub struct ViewAccumulation {
    /// `size.x * size.y` [`GpuAccumulatedPixel`]s.
    pub buffer: Buffer,
    pub size: UVec2,
    /// Samples per pixel in `buffer` once this frame's dispatch (if any) has run.
    pub samples: u32,
    /// Samples this frame's dispatch adds; 0 when nothing is traced this frame.
    pub dispatch_samples: u32,
    /// Restarts since this view started path tracing.
    pub resets: u32,
    pub converged: bool,
    pub trace_bind_group: BindGroup,
    pub resolve_bind_group: BindGroup,
    /// Format of the view target the resolve pass writes.
    pub target_format: TextureFormat,
    uniform: Buffer,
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
    if v.is_finite() { v.max(Vec3::ZERO) } else { Vec3::ZERO }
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
        Option<&mut ViewAccumulation>,
    )>,
    global_ambient: Option<Res<GlobalAmbientLight>>,
    scene: Res<GpuScene>,
    mut pipelines: ResMut<PathTracePipelines>,
    pipeline_cache: Res<PipelineCache>,
    clear_color: Res<ClearColor>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    for (entity, settings, camera, view, target, ambient_light, accumulation) in &mut views {
        let Some(size) = camera.physical_viewport_size else {
            continue;
        };
        if size.x == 0 || size.y == 0 || scene.bind_group.is_none() {
            continue;
        }
        let origin = camera.viewport.as_ref().map_or(UVec2::ZERO, |v| v.physical_position);
        let world_from_clip = view.world_from_view.to_matrix() * view.clip_from_view.inverse();
        let key = AccumulationKey {
            world_from_clip,
            origin,
            size,
            background: background(camera, &clear_color),
            ambient: ambient(ambient_light, global_ambient.as_deref()),
            max_bounces: settings.max_bounces,
            firefly_clamp: settings.firefly_clamp.max(0.0),
        };
        let target_format = target.main_texture_format();
        pipelines.queue_resolve(&pipeline_cache, target_format);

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
                    scene.generation,
                    resets,
                    target_format,
                );
                commands.entity(entity).insert(created);
                // The component lands after this system; trace from the next frame on.
                continue;
            }
        };

        if settings.reset || state.key != key || state.scene_generation != scene.generation {
            state.samples = 0;
            state.resets += 1;
            state.key = key;
            state.scene_generation = scene.generation;
        }
        state.target_format = target_format;

        let ready = pipeline_cache.get_compute_pipeline(pipelines.trace).is_some()
            && pipelines.resolve_pipeline(&pipeline_cache, target_format).is_some();
        let remaining = match settings.max_samples {
            0 => u32::MAX,
            max => max.saturating_sub(state.samples),
        };
        let dispatch = if ready { settings.samples_per_frame.max(1).min(remaining) } else { 0 };
        let gpu_view = GpuView {
            world_from_clip: world_from_clip.to_cols_array_2d(),
            origin: origin.to_array(),
            size: size.to_array(),
            background: key.background.to_array(),
            exposure: camera.exposure,
            ambient: key.ambient.to_array(),
            sample_base: state.samples,
            sample_count: dispatch,
            max_bounces: settings.max_bounces,
            seed: 0,
            light_sampling: match settings.light_sampling {
                LightSampling::Mis => LIGHT_SAMPLING_MIS,
                LightSampling::Lights => LIGHT_SAMPLING_LIGHTS,
                LightSampling::Bsdf => LIGHT_SAMPLING_BSDF,
            },
            russian_roulette_depth: settings.russian_roulette_depth,
            firefly_clamp: key.firefly_clamp,
            _pad: [0; 2],
        };
        queue.write_buffer(&state.uniform, 0, bytemuck::bytes_of(&gpu_view));
        state.dispatch_samples = dispatch;
        state.samples += dispatch;
        state.converged = settings.max_samples != 0 && state.samples >= settings.max_samples;
    }
}

#[allow(clippy::too_many_arguments)]
fn create_accumulation(
    device: &RenderDevice,
    pipeline_cache: &PipelineCache,
    pipelines: &PathTracePipelines,
    size: UVec2,
    key: AccumulationKey,
    scene_generation: u64,
    resets: u32,
    target_format: TextureFormat,
) -> ViewAccumulation {
    let buffer = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_accumulation"),
        size: (size.x as u64) * (size.y as u64) * size_of::<GpuAccumulatedPixel>() as u64,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let uniform = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_view"),
        size: size_of::<GpuView>() as u64,
        usage: BufferUsages::UNIFORM | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let trace_bind_group = device.create_bind_group(
        "path_tracer_trace_bind_group",
        &pipeline_cache.get_bind_group_layout(&pipelines.trace_layout),
        &BindGroupEntries::sequential((uniform.as_entire_binding(), buffer.as_entire_binding())),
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
        resets,
        converged: false,
        trace_bind_group,
        resolve_bind_group,
        target_format,
        uniform,
        key,
        scene_generation,
    }
}
