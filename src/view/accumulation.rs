//! The per-view accumulation: a buffer sized to the viewport, the samples so far, and the key of
//! everything besides the scene that, when it changes, makes those samples wrong. Here a view's
//! image is created, resized and restarted; the trace stage (`trace::frame`) decides how many
//! samples each frame adds. A real-time view starts its samples over every frame and keeps its
//! guides here too (`view::guides`); what invalidates its denoiser's history is decided here as
//! well, since it is the same key with the camera taken out.

use super::environment::{EnvironmentGpu, EnvironmentKey, ExtractedEnvironment};
use super::guides::{
    GUIDE_EMISSION_FORMAT, GUIDE_POSITION_FORMAT, GUIDE_SURFACE_FORMAT, GuideTextures,
};
use crate::gpu_types::bindings::uniform;
use crate::gpu_types::{GpuAccumulatedPixel, GpuEnvironment, GpuView};
use crate::scene::GpuScene;
use crate::settings::{PathTracer, PathTracerMode};
use bevy::camera::{ClearColor, ClearColorConfig};
use bevy::light::{AmbientLight, GlobalAmbientLight};
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    render_resource::{
        BindGroup, BindGroupEntries, BindGroupLayoutDescriptor, BindGroupLayoutEntries, Buffer,
        BufferDescriptor, BufferUsages, PipelineCache, ShaderStages, StorageTextureAccess,
        TextureFormat, TextureSampleType,
        binding_types::{
            storage_buffer_read_only_sized, storage_buffer_sized, texture_2d, texture_storage_2d,
        },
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
    /// Group 1 of every trace kernel: the view's uniform, its accumulation, its environment and
    /// its guides.
    pub view: BindGroupLayoutDescriptor,
    /// Group 0 of the resolve: the uniform and the accumulation, read only.
    pub resolve: BindGroupLayoutDescriptor,
    /// Group 0 of the resolve of a denoised image: the uniform and the image, radiance in an
    /// `rgba32float` texture (`denoise`).
    pub resolve_display: BindGroupLayoutDescriptor,
}

impl Default for ViewLayouts {
    fn default() -> Self {
        let guide = |format| texture_storage_2d(format, StorageTextureAccess::WriteOnly);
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
                    guide(GUIDE_POSITION_FORMAT),
                    guide(GUIDE_SURFACE_FORMAT),
                    guide(GUIDE_EMISSION_FORMAT),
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
        let resolve_display = BindGroupLayoutDescriptor::new(
            "path_tracer_resolve_display_bind_group_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::FRAGMENT | ShaderStages::COMPUTE,
                (
                    uniform::<GpuView>(),
                    texture_2d(TextureSampleType::Float { filterable: false }),
                ),
            ),
        );
        Self {
            view,
            resolve,
            resolve_display,
        }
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
    pub mode: PathTracerMode,
}

impl AccumulationKey {
    /// Whether the change from `self` to `new` invalidates a real-time view's history, which
    /// follows the camera's moves by reprojection: anything but the camera's transform and
    /// projection.
    fn invalidates_history(&self, new: &AccumulationKey) -> bool {
        AccumulationKey {
            world_from_clip: new.world_from_clip,
            ..*self
        } != *new
    }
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
    /// Frames traced since the view was created, which the real-time mode's per-frame random
    /// sequences are drawn from.
    pub frame: u32,
    /// Real-time mode: the denoiser's history does not hold this frame (a reset, a changed
    /// setting, mesh, material or texture) and is dropped everywhere.
    pub history_reset: bool,
    /// Frames since the real-time history was last dropped everywhere.
    pub history_frames: u32,
    /// Where the tracer writes its first hits in the real-time mode (`view::guides`).
    pub guides: GuideTextures,
    /// The view bind group (group 1 of the trace kernels): uniform, accumulation, environment.
    pub bind_group: BindGroup,
    /// Grows whenever `bind_group` is made again, so that bind groups sharing its buffers follow.
    pub bindings_version: u64,
    pub resolve_bind_group: BindGroup,
    /// Format of the view target the resolve pass writes.
    pub target_format: TextureFormat,
    pub environment: EnvironmentGpu,
    pub key: AccumulationKey,
    scene_generation: SceneGenerations,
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
            mode: settings.mode,
        };
        let target_format = target.main_texture_format();
        let build_environment =
            || EnvironmentGpu::new(&device, &queue, key.environment, environment, background);
        match accumulation {
            // A new mode needs guides of another size: the view starts over as if resized.
            Some(mut state) if state.size == size && state.key.mode == key.mode => {
                if state.environment.key != key.environment {
                    state.environment = build_environment();
                    state.rebind(&gpu);
                }
                state.target_format = target_format;
                state.restart_if_stale(settings, key, &scene);
            }
            previous => {
                let resets = previous.map_or(0, |a| a.resets + 1);
                let created = ViewAccumulation::new(
                    &gpu,
                    key,
                    build_environment(),
                    SceneGenerations::of(&scene),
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
        scene_generation: SceneGenerations,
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
        let real_time = key.mode == PathTracerMode::RealTime;
        let guides = GuideTextures::new(gpu.device, real_time.then_some(key.size));
        let bind_group = view_bind_group(gpu, &uniform, &buffer, &environment, &guides);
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
            frame: 0,
            history_reset: true,
            history_frames: 0,
            guides,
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
        self.bind_group = view_bind_group(
            gpu,
            &self.uniform,
            &self.buffer,
            &self.environment,
            &self.guides,
        );
        self.bindings_version += 1;
    }

    /// Starts the image over where the samples no longer hold: a changed key or scene, a
    /// `reset`, or the first still frame after a motion preview (preview samples never join
    /// the image). Decides whether this frame is a preview. A real-time view starts its samples
    /// over every frame and only decides whether its history holds.
    fn restart_if_stale(&mut self, settings: &PathTracer, key: AccumulationKey, scene: &GpuScene) {
        let generations = SceneGenerations::of(scene);
        if key.mode == PathTracerMode::RealTime {
            self.previewing = false;
            self.history_reset = settings.reset
                || self.key.invalidates_history(&key)
                || self.scene_generation.surfaces != generations.surfaces;
            if self.history_reset {
                self.resets += 1;
            }
            // Paused, the last frame stays on screen until something invalidates it.
            if !settings.paused || self.history_reset {
                self.samples = 0;
            }
            self.key = key;
            self.scene_generation = generations;
            return;
        }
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
            || self.scene_generation.all != generations.all
            || leaving_preview
        {
            self.samples = 0;
            self.resets += 1;
            self.key = key;
            self.scene_generation = generations;
        }
        self.previewing = previewing;
    }
}

/// The scene's generations a view's image was traced at (see [`GpuScene`]).
#[derive(Clone, Copy, PartialEq, Eq)]
struct SceneGenerations {
    /// Any change to what the scene holds: progressive images restart.
    all: u64,
    /// Changes to what surfaces are (meshes, materials, textures): real-time history is
    /// dropped, where moved instances and changed lights keep it.
    surfaces: u64,
}

impl SceneGenerations {
    fn of(scene: &GpuScene) -> Self {
        Self {
            all: scene.generation,
            surfaces: scene.surface_generation,
        }
    }
}

fn view_bind_group(
    gpu: &ViewGpu,
    uniform: &Buffer,
    buffer: &Buffer,
    environment: &EnvironmentGpu,
    guides: &GuideTextures,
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
            &guides.position.view,
            &guides.surface.view,
            &guides.emission.view,
        )),
    )
}
