//! Headless rendering: a path-traced image of N samples per pixel as linear f32 radiance, with
//! no window. Tests, the command-line renderer and benchmarks are built on this.
//!
//! The app runs without pipelined rendering, so after `App::update` the render world holds the
//! frame just rendered and its buffers can be read back directly.

pub use crate::maths::luminance;
pub use crate::view::readback::RenderedImage;

use crate::PathTracerPlugin;
use crate::denoise::{DenoisePipelines, DenoiseView};
use crate::scene::GpuScene;
use crate::scene_file::{
    CameraSource, SceneFileError, load_scene, main_scene, scene_load_state, scene_view,
};
use crate::settings::{
    MotionPreview, PathTracer, PathTracerDispatch, PathTracerStats, TraceSchedule,
};
use crate::trace::pipelines::PathTracePipelines;
use crate::trace::schedule::TRACE_WORKGROUP_SIZE;
use crate::view::accumulation::{ViewAccumulation, accumulation_bytes};
use crate::view::readback::{decode_accumulation, resolved_preview};
use bevy::app::{PluginGroupBuilder, Plugins};
use bevy::asset::UnapprovedPathMode;
use bevy::camera::RenderTarget;
use bevy::gltf::Gltf;
use bevy::prelude::*;
use bevy::render::{
    RenderApp,
    pipelined_rendering::PipelinedRenderingPlugin,
    render_asset::RenderAssets,
    render_resource::{
        Buffer, BufferDescriptor, BufferUsages, CachedComputePipelineId, CachedPipelineState,
        CommandEncoderDescriptor, Extent3d, MapMode, PipelineCache, PollType, TexelCopyBufferInfo,
        TexelCopyBufferLayout, TextureFormat, TextureUsages,
    },
    renderer::{RenderDevice, RenderQueue},
    sync_world::MainEntity,
    texture::GpuImage,
};
use bevy::shader::ShaderCacheError;
use bevy::window::ExitCondition;
use bevy::world_serialization::WorldAssetRoot;
use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant};

/// How long a render may go without a new sample before it is given up (pipelines compiling on
/// a CPU driver take seconds, not minutes).
pub(crate) const STALL_TIMEOUT: Duration = Duration::from_secs(60);

/// Bevy's default plugins, set up to render without a window or an event loop, one frame per
/// `App::update`.
pub fn headless_plugins() -> PluginGroupBuilder {
    let plugins = DefaultPlugins
        .build()
        .set(WindowPlugin {
            primary_window: None,
            exit_condition: ExitCondition::DontExit,
            close_when_requested: false,
            ..default()
        })
        // Scenes and environments may be opened from anywhere on disk (see `scene_file`), and
        // so may the textures they refer to, which the glTF loader requests itself.
        .set(AssetPlugin {
            unapproved_path_mode: UnapprovedPathMode::Allow,
            ..default()
        })
        .disable::<PipelinedRenderingPlugin>();
    #[cfg(feature = "winit")]
    let plugins = plugins.disable::<bevy::winit::WinitPlugin>();
    plugins
}

/// An app with [`headless_plugins`] and [`PathTracerPlugin`], ready for a scene and a camera
/// that renders to an image (see [`image_target`]).
pub fn headless_app() -> App {
    headless_app_with(())
}

/// [`headless_app`] with further plugins (which must be added before the app is finished).
pub fn headless_app_with<M>(plugins: impl Plugins<M>) -> App {
    let mut app = App::new();
    app.add_plugins((headless_plugins(), PathTracerPlugin));
    app.add_plugins(plugins);
    app.finish();
    app.cleanup();
    app
}

/// Loads the glTF file at `path` (anywhere on disk) and spawns its main scene, running frames
/// until the file and everything it refers to has loaded and the scene's entities exist.
/// Returns the scene's root entity.
pub fn spawn_gltf(app: &mut App, path: &Path) -> Result<Entity, SceneFileError> {
    let handle = load_scene(app.world().resource::<AssetServer>(), path)?;
    let started = Instant::now();
    while !scene_load_state(app.world().resource::<AssetServer>(), &handle)? {
        if started.elapsed() > STALL_TIMEOUT {
            return Err(SceneFileError::Load {
                path: path.into(),
                reason: "still loading after a minute".into(),
            });
        }
        app.update();
    }
    let scene = app
        .world()
        .resource::<Assets<Gltf>>()
        .get(&handle)
        .and_then(main_scene);
    let Some(scene) = scene else {
        return Err(SceneFileError::Load {
            path: path.into(),
            reason: "the file has no scene".into(),
        });
    };
    let root = app.world_mut().spawn(WorldAssetRoot(scene)).id();
    // Spawning happens in the scene spawner's system; transforms propagate a frame later.
    for _ in 0..3 {
        app.update();
    }
    Ok(root)
}

/// A headless camera on a spawned glTF scene: the file's camera `index` (default 0) or the
/// fallback view (see [`scene_view`]), rendering `size` pixels to a new [`image_target`] with
/// `tracer` (its motion preview switched off: nothing moves in an offline render). Returns the
/// camera, its target image and where its view came from.
pub fn gltf_camera(
    app: &mut App,
    root: Entity,
    index: Option<usize>,
    size: UVec2,
    tracer: PathTracer,
) -> Result<(Entity, Handle<Image>, CameraSource), String> {
    let aspect = size.x as f32 / size.y.max(1) as f32;
    let (transform, projection, source) = scene_view(app.world_mut(), root, index, aspect)?;
    let target = image_target(app, size);
    let camera = app
        .world_mut()
        .spawn((
            Camera3d::default(),
            RenderTarget::Image(target.clone().into()),
            transform,
            projection,
            Msaa::Off,
            PathTracer {
                preview: MotionPreview {
                    enabled: false,
                    ..tracer.preview
                },
                ..tracer
            },
        ))
        .id();
    Ok((camera, target, source))
}

/// An 8-bit sRGB image a camera can render to, as `RenderTarget::Image(handle.into())`.
pub fn image_target(app: &mut App, size: UVec2) -> Handle<Image> {
    let mut image = Image::new_target_texture(size.x, size.y, TextureFormat::Rgba8UnormSrgb, None);
    // Readable by `read_image_target`.
    image.texture_descriptor.usage |= TextureUsages::COPY_SRC;
    app.world_mut().resource_mut::<Assets<Image>>().add(image)
}

/// Why a headless render failed.
#[derive(Debug, Clone, PartialEq)]
pub enum OfflineError {
    /// The camera entity has no `Camera`.
    NotACamera(Entity),
    /// No new sample arrived for a minute: the path tracer is disabled on this GPU, the
    /// scene never loaded, or the camera does not render.
    Stalled { samples: u32, wanted: u32 },
    /// The GPU refused the work.
    Gpu(String),
}

impl fmt::Display for OfflineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OfflineError::NotACamera(e) => write!(f, "entity {e} is not a camera"),
            OfflineError::Stalled { samples, wanted } => write!(
                f,
                "rendering stalled at {samples} of {wanted} samples (is the path tracer \
                 supported on this GPU, and does the camera render?)"
            ),
            OfflineError::Gpu(e) => write!(f, "GPU error: {e}"),
        }
    }
}

impl std::error::Error for OfflineError {}

/// Blocks until the GPU has finished all the work submitted so far. A clock stopped after it
/// counts the GPU's work, where one stopped after `app.update()` counts only its submission.
pub fn wait_for_gpu(app: &App) -> Result<(), OfflineError> {
    // Bevy puts the device in both worlds; the main world's is there with pipelined rendering.
    app.world()
        .resource::<RenderDevice>()
        .poll(PollType::Wait {
            submission_index: None,
            timeout: None,
        })
        .map(|_| ())
        .map_err(|e| OfflineError::Gpu(e.to_string()))
}

/// Loads an equirectangular HDR image (or any image Bevy reads) from `path`, anywhere on disk,
/// for [`crate::PathTracedEnvironment`], running frames until it has loaded.
pub fn load_environment(app: &mut App, path: &Path) -> Result<Handle<Image>, String> {
    let absolute = std::path::absolute(path).unwrap_or(path.to_path_buf());
    if !absolute.is_file() {
        return Err(format!("{}: no such file", path.display()));
    }
    let image: Handle<Image> = app
        .world()
        .resource::<AssetServer>()
        .load_builder()
        .override_unapproved()
        .load(absolute.to_string_lossy().into_owned());
    let started = Instant::now();
    loop {
        match app
            .world()
            .resource::<AssetServer>()
            .get_load_state(image.id())
        {
            Some(bevy::asset::LoadState::Loaded) => return Ok(image),
            Some(bevy::asset::LoadState::Failed(e)) => {
                return Err(format!("{}: {e}", path.display()));
            }
            _ if started.elapsed() > STALL_TIMEOUT => {
                return Err(format!(
                    "{}: still loading after {STALL_TIMEOUT:?}",
                    path.display()
                ));
            }
            _ => app.update(),
        }
    }
}

/// Samples per frame for an offline render of `size` pixels under `dispatch`, so that a small
/// image is not bound by the frame rate: enough for about [`PathTracerDispatch::target_threads`]
/// paths per frame with the megakernel (one sample per frame for 512² and larger, 64 for 64²),
/// and about 2²² with the wavefront schedule, which needs no threads per path to spare and so
/// takes whole waves (two samples at 1080p, 1024 at 64²). Each frame's GPU work stays about that
/// of one or two 1080p samples.
pub fn batch_samples(size: UVec2, dispatch: &PathTracerDispatch) -> u32 {
    let pixels = (size.x.max(1) as u64 * size.y.max(1) as u64).max(1);
    let (paths, most) = match dispatch.schedule {
        TraceSchedule::Megakernel => (
            dispatch.target_threads.max(1) as u64,
            TRACE_WORKGROUP_SIZE as u64,
        ),
        TraceSchedule::Wavefront => (WAVEFRONT_BATCH_PATHS, 1024),
    };
    paths.div_ceil(pixels).clamp(1, most) as u32
}

/// Paths per frame [`batch_samples`] aims for under the wavefront schedule.
const WAVEFRONT_BATCH_PATHS: u64 = 1 << 22;

/// Renders `samples` samples per pixel through `camera` (restarting its accumulation) and
/// returns the image. The camera gets a [`PathTracer`] if it has none; its other settings are
/// kept, with `enabled` on, the progressive mode, `paused` and the motion preview off and
/// `max_samples` set to `samples`.
pub fn render(app: &mut App, camera: Entity, samples: u32) -> Result<RenderedImage, OfflineError> {
    let samples = samples.max(1);
    {
        let mut entity = app.world_mut().entity_mut(camera);
        if !entity.contains::<Camera>() {
            return Err(OfflineError::NotACamera(camera));
        }
        let mut tracer = entity.get::<PathTracer>().cloned().unwrap_or_default();
        tracer.enabled = true;
        tracer.mode = crate::settings::PathTracerMode::Progressive;
        tracer.max_samples = samples;
        tracer.reset = true;
        // Offline images are full quality whatever the camera did in the frames before.
        tracer.preview.enabled = false;
        tracer.paused = false;
        entity.insert(tracer);
    }
    run_until_samples(app, camera, samples)?;
    read_accumulation(app, camera).ok_or(OfflineError::Stalled {
        samples: 0,
        wanted: samples,
    })
}

/// Runs frames until `camera`'s image holds at least `samples` samples.
pub fn run_until_samples(app: &mut App, camera: Entity, samples: u32) -> Result<(), OfflineError> {
    let mut last = (0, Instant::now());
    // A frame to consume `reset`, so stale statistics from before it are not mistaken for done.
    app.update();
    loop {
        app.update();
        pipeline_errors(app)?;
        let stats = app
            .world()
            .get::<PathTracerStats>(camera)
            .cloned()
            .unwrap_or_default();
        // Samples traced while a BVH still builds show the scene without it: wait for the swap,
        // which restarts accumulation in the same frame.
        if stats.samples >= samples
            && render_world_samples(app, camera) >= samples
            && !render_world_building(app)
        {
            return Ok(());
        }
        if stats.samples != last.0 {
            last = (stats.samples, Instant::now());
        } else if last.1.elapsed() > STALL_TIMEOUT {
            return Err(OfflineError::Stalled {
                samples: stats.samples,
                wanted: samples,
            });
        }
    }
}

/// Fails fast when a path-tracer pipeline failed to compile, with the compiler's message.
pub(crate) fn pipeline_errors(app: &App) -> Result<(), OfflineError> {
    let world = app.sub_app(RenderApp).world();
    let Some(pipelines) = world.get_resource::<PathTracePipelines>() else {
        return Ok(());
    };
    compute_pipeline_errors(world, pipelines.all_compute_pipelines())?;
    match world.get_resource::<DenoisePipelines>() {
        Some(denoise) => compute_pipeline_errors(world, denoise.all()),
        None => Ok(()),
    }
}

/// The first compile error among `ids`, as an [`OfflineError`].
pub(crate) fn compute_pipeline_errors(
    world: &World,
    ids: impl IntoIterator<Item = CachedComputePipelineId>,
) -> Result<(), OfflineError> {
    let Some(cache) = world.get_resource::<PipelineCache>() else {
        return Ok(());
    };
    for id in ids {
        match cache.get_compute_pipeline_state(id) {
            // Shaders still loading: the cache retries these.
            CachedPipelineState::Err(
                ShaderCacheError::ShaderNotLoaded(_)
                | ShaderCacheError::ShaderImportNotYetAvailable,
            ) => {}
            CachedPipelineState::Err(error) => {
                return Err(OfflineError::Gpu(format!(
                    "a path tracer shader failed to build: {error}"
                )));
            }
            _ => {}
        }
    }
    Ok(())
}

fn render_world_building(app: &App) -> bool {
    app.sub_app(RenderApp)
        .world()
        .get_resource::<GpuScene>()
        .is_some_and(|s| s.building)
}

fn render_world_samples(app: &mut App, camera: Entity) -> u32 {
    let world = app.sub_app_mut(RenderApp).world_mut();
    let mut views = world.query::<(&MainEntity, &ViewAccumulation)>();
    views
        .iter(world)
        .find(|(m, _)| m.id() == camera)
        .map_or(0, |(_, a)| a.samples)
}

/// Copies a GPU buffer's first `size` bytes back to the CPU, blocking until done.
pub(crate) fn read_buffer(
    world: &World,
    source: &Buffer,
    size: u64,
) -> Result<Vec<u8>, OfflineError> {
    let device = world.resource::<RenderDevice>();
    let queue = world.resource::<RenderQueue>();
    let staging = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_readback"),
        size,
        usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
    encoder.copy_buffer_to_buffer(source, 0, &staging, 0, size);
    queue.submit([encoder.finish()]);
    map_and_read(device, &staging)
}

fn map_and_read(device: &RenderDevice, staging: &Buffer) -> Result<Vec<u8>, OfflineError> {
    let slice = staging.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(PollType::Wait {
            submission_index: None,
            timeout: None,
        })
        .map_err(|e| OfflineError::Gpu(e.to_string()))?;
    rx.recv()
        .map_err(|e| OfflineError::Gpu(e.to_string()))?
        .map_err(|e| OfflineError::Gpu(e.to_string()))?;
    let data = slice.get_mapped_range().to_vec();
    staging.unmap();
    Ok(data)
}

/// The image accumulated so far for `camera`, or `None` if it is not path tracing.
pub fn read_accumulation(app: &mut App, camera: Entity) -> Option<RenderedImage> {
    let world = app.sub_app_mut(RenderApp).world_mut();
    let mut views = world.query::<(&MainEntity, &ViewAccumulation)>();
    let (_, acc) = views.iter(world).find(|(m, _)| m.id() == camera)?;
    let (size, samples) = (acc.size, acc.samples);
    let data = read_buffer(world, &acc.buffer, accumulation_bytes(size)).ok()?;
    Some(decode_accumulation(size, samples, &data))
}

/// What `camera` showed in the last frame, as radiance before exposure (what its resolve wrote
/// over the view target, divided by the exposure): the denoised image of a real-time view, or
/// the running mean, a motion preview interpolated between its blocks as the resolve does.
/// Row-major from the top-left; `None` if the camera is not path tracing.
pub fn read_displayed(app: &mut App, camera: Entity) -> Option<Vec<Vec3>> {
    let world = app.sub_app_mut(RenderApp).world_mut();
    let mut views = world.query::<(&MainEntity, &ViewAccumulation, Option<&DenoiseView>)>();
    let (_, accumulation, denoiser) = views.iter(world).find(|(m, _, _)| m.id() == camera)?;
    if let Some(denoiser) = denoiser {
        let size = denoiser.size;
        let data = read_texture(world, &denoiser.display().texture, size, 16).ok()?;
        let texels: &[[f32; 4]] = bytemuck::cast_slice(&data);
        return Some(texels.iter().map(|t| Vec3::new(t[0], t[1], t[2])).collect());
    }
    let (size, samples) = (accumulation.size, accumulation.samples);
    let data = read_buffer(world, &accumulation.buffer, accumulation_bytes(size)).ok()?;
    let image = decode_accumulation(size, samples, &data);
    let block = if accumulation.previewing {
        views_preview_block(world, camera)
    } else {
        1
    };
    Some(resolved_preview(&image, block))
}

/// The block size of `camera`'s last frame (1 unless it drew a motion preview).
fn views_preview_block(world: &mut World, camera: Entity) -> u32 {
    let mut frames = world.query::<(&MainEntity, &crate::trace::frame::TraceFrame)>();
    frames
        .iter(world)
        .find(|(m, _)| m.id() == camera)
        .map_or(1, |(_, f)| f.pixel_size)
}

/// Copies a 2D texture of `size` texels of `texel_bytes` each back to the CPU, rows unpadded,
/// blocking until done.
pub(crate) fn read_texture(
    world: &World,
    texture: &bevy::render::render_resource::Texture,
    size: UVec2,
    texel_bytes: u32,
) -> Result<Vec<u8>, OfflineError> {
    let row = size.x * texel_bytes;
    let padded = row.div_ceil(256) * 256;
    let device = world.resource::<RenderDevice>();
    let staging = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_texture_readback"),
        size: (padded * size.y) as u64,
        usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        TexelCopyBufferInfo {
            buffer: &staging,
            layout: TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded),
                rows_per_image: Some(size.y),
            },
        },
        Extent3d {
            width: size.x,
            height: size.y,
            depth_or_array_layers: 1,
        },
    );
    world.resource::<RenderQueue>().submit([encoder.finish()]);
    let data = map_and_read(device, &staging)?;
    Ok(data
        .chunks_exact(padded as usize)
        .flat_map(|r| r[..row as usize].iter().copied())
        .collect())
}

/// The displayed pixels of an 8-bit RGBA render-target image (what the camera last showed,
/// after tonemapping), row-major, 4 bytes a pixel.
pub fn read_image_target(app: &mut App, image: &Handle<Image>) -> Option<(UVec2, Vec<u8>)> {
    let world = app.sub_app_mut(RenderApp).world_mut();
    let gpu_image = world.resource::<RenderAssets<GpuImage>>().get(image.id())?;
    let (w, h) = (gpu_image.texture.width(), gpu_image.texture.height());
    let row = w * 4;
    let padded = row.div_ceil(256) * 256;
    let device = world.resource::<RenderDevice>();
    let staging = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_image_readback"),
        size: (padded * h) as u64,
        usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
    encoder.copy_texture_to_buffer(
        gpu_image.texture.as_image_copy(),
        TexelCopyBufferInfo {
            buffer: &staging,
            layout: TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded),
                rows_per_image: Some(h),
            },
        },
        Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    world.resource::<RenderQueue>().submit([encoder.finish()]);
    let data = map_and_read(world.resource::<RenderDevice>(), &staging).ok()?;
    let pixels = data
        .chunks_exact(padded as usize)
        .flat_map(|r| r[..row as usize].iter().copied())
        .collect();
    Some((UVec2::new(w, h), pixels))
}
