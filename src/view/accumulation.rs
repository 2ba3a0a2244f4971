//! The per-view accumulation: a buffer sized to the viewport, the samples so far, and the key of
//! everything besides the scene that, when it changes, makes those samples wrong. Here a view's
//! image is created, resized and restarted; the trace stage (`trace::frame`) decides how many
//! samples each frame adds.

use super::environment::{EnvironmentGpu, EnvironmentKey, ExtractedEnvironment};
use crate::gpu_types::bindings::uniform;
use crate::gpu_types::{GpuAccumulatedPixel, GpuEnvironment, GpuView};
use crate::scene::GpuScene;
use crate::settings::PathTracer;
use bevy::camera::{ClearColor, ClearColorConfig};
use bevy::light::{AmbientLight, GlobalAmbientLight};
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    render_resource::{
        BindGroup, BindGroupEntries, BindGroupLayoutDescriptor, BindGroupLayoutEntries, Buffer,
        BufferDescriptor, BufferUsages, PipelineCache, ShaderStages, TextureFormat,
        TextureSampleType,
        binding_types::{storage_buffer_read_only_sized, storage_buffer_sized, texture_2d},
    },
    renderer::{RenderDevice, RenderQueue},
    view::{ExtractedView, ViewTarget},
};

/// Bytes of the header at the start of a view's accumulation buffer: the 64-bit count of rays
/// traced since the last reset (low word, high word), padded to one pixel's size.
pub(crate) const ACCUMULATION_HEADER_BYTES: u64 = size_of::<GpuAccumulatedPixel>() as u64;

/// Bytes of the accumulation buffer of a view of `size` pixels.
pub(crate) fn accumulation_bytes(size: UVec2) -> u64 {
    ACCUMULATION_HEADER_BYTES
        + (size.x as u64) * (size.y as u64) * size_of::<GpuAccumulatedPixel>() as u64
}

/// The smallest accumulation buffer a shader accepts: the ray-counter header and one pixel.
fn accumulation_min_size() -> Option<std::num::NonZeroU64> {
    std::num::NonZeroU64::new(ACCUMULATION_HEADER_BYTES + size_of::<GpuAccumulatedPixel>() as u64)
}

/// The layouts of the bind groups a view owns.
#[derive(Resource, Clone)]
pub(crate) struct ViewLayouts {
    /// Group 1 of every trace kernel: the view's uniform, its accumulation and its environment.
    pub view: BindGroupLayoutDescriptor,
    /// Group 0 of the resolve: the uniform and the accumulation, read only.
    pub resolve: BindGroupLayoutDescriptor,
}

impl Default for ViewLayouts {
    fn default() -> Self {
        let view = BindGroupLayoutDescriptor::new(
            "path_tracer_view_bind_group_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::COMPUTE,
                (
                    uniform::<GpuView>(),
                    storage_buffer_sized(false, accumulation_min_size()),
                    uniform::<GpuEnvironment>(),
                    texture_2d(TextureSampleType::Float { filterable: false }),
                    texture_2d(TextureSampleType::Float { filterable: false }),
                ),
            ),
        );
        let resolve = BindGroupLayoutDescriptor::new(
            "path_tracer_resolve_bind_group_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::FRAGMENT | ShaderStages::COMPUTE,
                (
                    uniform::<GpuView>(),
                    storage_buffer_read_only_sized(false, accumulation_min_size()),
                ),
            ),
        );
        Self { view, resolve }
    }
}

/// Everything the converged image depends on besides the scene. Exposure is absent on purpose:
/// it is applied after accumulation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct AccumulationKey {
    pub world_from_clip: Mat4,
    /// The viewport's corner in the target, in physical pixels.
    pub origin: UVec2,
    pub size: UVec2,
    pub environment: EnvironmentKey,
    /// Bevy's ambient light as uniform radiance, in nits.
    pub ambient: Vec3,
    pub max_bounces: u32,
    pub firefly_clamp: f32,
}

/// A view's accumulated samples and the GPU objects that hold them.
#[derive(Component)]
pub(crate) struct ViewAccumulation {
    /// A header of [`ACCUMULATION_HEADER_BYTES`], then `size.x * size.y`
    /// [`GpuAccumulatedPixel`]s.
    pub buffer: Buffer,
    /// The view's `View` uniform, which the trace stage writes each frame.
    pub uniform: Buffer,
    pub size: UVec2,
    /// Samples per pixel in `buffer` once this frame's dispatch (if any) has run.
    pub samples: u32,
    /// Restarts since this view started path tracing.
    pub resets: u32,
    pub converged: bool,
    /// The camera moves and its motion preview is on: this frame draws a preview (see
    /// `MotionPreview`).
    pub previewing: bool,
    /// The view bind group (group 1 of the trace kernels): uniform, accumulation, environment.
    pub bind_group: BindGroup,
    /// Grows whenever `bind_group` is made again, so that bind groups sharing its buffers follow.
    pub bindings_version: u64,
    pub resolve_bind_group: BindGroup,
    /// Format of the view target the resolve pass writes.
    pub target_format: TextureFormat,
    pub environment: EnvironmentGpu,
    pub key: AccumulationKey,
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

/// The GPU objects a view's accumulation is made of, shared by the functions that make them.
struct ViewGpu<'a> {
    device: &'a RenderDevice,
    pipeline_cache: &'a PipelineCache,
    layouts: &'a ViewLayouts,
}

/// A path-traced view as [`prepare_accumulation`] reads it.
type ViewItem<'a> = (
    Entity,
    &'a PathTracer,
    &'a ExtractedCamera,
    &'a ExtractedView,
    &'a ViewTarget,
    Option<&'a AmbientLight>,
    Option<&'a ExtractedEnvironment>,
);

/// Creates, resizes and restarts each path-traced view's accumulation.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare_accumulation(
    mut commands: Commands,
    mut views: Query<(ViewItem, Option<&mut ViewAccumulation>)>,
    global_ambient: Option<Res<GlobalAmbientLight>>,
    scene: Res<GpuScene>,
    clear_color: Res<ClearColor>,
    layouts: Res<ViewLayouts>,
    pipeline_cache: Res<PipelineCache>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let gpu = ViewGpu {
        device: &device,
        pipeline_cache: &pipeline_cache,
        layouts: &layouts,
    };
    let max_texture = device.limits().max_texture_dimension_2d;
    for (item, accumulation) in &mut views {
        let (entity, settings, camera, view, target, ambient_light, environment) = item;
        let Some(size) = camera.physical_viewport_size else {
            continue;
        };
        if size.x == 0 || size.y == 0 || scene.bind_group.is_none() {
            continue;
        }
        let environment = environment.filter(|e| fits(e, max_texture));
        let background = background(camera, &clear_color);
        let key = AccumulationKey {
            world_from_clip: view.world_from_view.to_matrix() * view.clip_from_view.inverse(),
            origin: camera
                .viewport
                .as_ref()
                .map_or(UVec2::ZERO, |v| v.physical_position),
            size,
            environment: match environment {
                Some(e) => EnvironmentKey::Image {
                    version: e.version,
                    rotation: e.rotation,
                },
                None => EnvironmentKey::Uniform(background),
            },
            ambient: ambient(ambient_light, global_ambient.as_deref()),
            max_bounces: settings.max_bounces,
            firefly_clamp: settings.firefly_clamp.max(0.0),
        };
        let target_format = target.main_texture_format();
        let build_environment =
            || EnvironmentGpu::new(&device, &queue, key.environment, environment, background);
        match accumulation {
            Some(mut state) if state.size == size => {
                if state.environment.key != key.environment {
                    state.environment = build_environment();
                    state.rebind(&gpu);
                }
                state.target_format = target_format;
                state.restart_if_stale(settings, key, scene.generation);
            }
            previous => {
                let resets = previous.map_or(0, |a| a.resets + 1);
                let (environment, generation) = (build_environment(), scene.generation);
                let created = ViewAccumulation::new(
                    &gpu,
                    key,
                    environment,
                    generation,
                    resets,
                    target_format,
                );
                commands.entity(entity).insert(created);
            }
        }
    }
}

/// Whether an environment fits the GPU's texture limit (warned about once if not).
fn fits(environment: &ExtractedEnvironment, max_texture: u32) -> bool {
    let fits = environment.map.fits_texture_limit(max_texture);
    if !fits {
        warn_once!(
            "path tracer: an environment of {}×{} texels (and its CDF, a row taller) exceeds this \
             GPU's {max_texture}; using the clear colour instead",
            environment.map.size.x,
            environment.map.size.y
        );
    }
    fits
}

impl ViewAccumulation {
    fn new(
        gpu: &ViewGpu,
        key: AccumulationKey,
        environment: EnvironmentGpu,
        scene_generation: u64,
        resets: u32,
        target_format: TextureFormat,
    ) -> Self {
        let buffer = gpu.device.create_buffer(&BufferDescriptor {
            label: Some("path_tracer_accumulation"),
            size: accumulation_bytes(key.size),
            // COPY_DST: the ray counters in the header are cleared with `clear_buffer`.
            usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let uniform = gpu.device.create_buffer(&BufferDescriptor {
            label: Some("path_tracer_view"),
            size: size_of::<GpuView>() as u64,
            usage: BufferUsages::UNIFORM | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = view_bind_group(gpu, &uniform, &buffer, &environment);
        let resolve_bind_group = gpu.device.create_bind_group(
            "path_tracer_resolve_bind_group",
            &gpu.pipeline_cache
                .get_bind_group_layout(&gpu.layouts.resolve),
            &BindGroupEntries::sequential((
                uniform.as_entire_binding(),
                buffer.as_entire_binding(),
            )),
        );
        Self {
            buffer,
            uniform,
            size: key.size,
            samples: 0,
            resets,
            converged: false,
            previewing: false,
            bind_group,
            bindings_version: 0,
            resolve_bind_group,
            target_format,
            environment,
            key,
            scene_generation,
        }
    }

    /// Makes the view bind group again, after its environment changed.
    fn rebind(&mut self, gpu: &ViewGpu) {
        self.bind_group = view_bind_group(gpu, &self.uniform, &self.buffer, &self.environment);
        self.bindings_version += 1;
    }

    /// Starts the image over where the samples no longer hold: a changed key or scene, a
    /// `reset`, or the first still frame after a motion preview (preview samples never join
    /// the image). Decides whether this frame is a preview.
    fn restart_if_stale(&mut self, settings: &PathTracer, key: AccumulationKey, generation: u64) {
        let camera_moved = self.key.world_from_clip != key.world_from_clip
            || self.key.size != key.size
            || self.key.origin != key.origin;
        let preview = settings.preview;
        let previewing = preview.enabled
            && camera_moved
            && (preview.pixel_size > 1 || preview.max_bounces < settings.max_bounces);
        let leaving_preview = self.previewing && !previewing;
        if settings.reset
            || self.key != key
            || self.scene_generation != generation
            || leaving_preview
        {
            self.samples = 0;
            self.resets += 1;
            self.key = key;
            self.scene_generation = generation;
        }
        self.previewing = previewing;
    }
}

fn view_bind_group(
    gpu: &ViewGpu,
    uniform: &Buffer,
    buffer: &Buffer,
    environment: &EnvironmentGpu,
) -> BindGroup {
    gpu.device.create_bind_group(
        "path_tracer_view_bind_group",
        &gpu.pipeline_cache.get_bind_group_layout(&gpu.layouts.view),
        &BindGroupEntries::sequential((
            uniform.as_entire_binding(),
            buffer.as_entire_binding(),
            environment.uniform.as_entire_binding(),
            &environment.radiance,
            &environment.cdf,
        )),
    )
}
