//! Everything a user sets or reads: the camera components (what to trace, and what has been
//! traced so far, the environment its rays escape to), the light component a directional light
//! may carry, and the resources for the scene as a whole and for how dispatches use the GPU.

use bevy::camera::{CameraMainTextureUsages, Hdr};
use bevy::ecs::{lifecycle::HookContext, world::DeferredWorld};
use bevy::prelude::*;
use bevy::render::extract_resource::ExtractResource;
use bevy::render::render_resource::TextureUsages;

/// Path traces the view of the 3D camera it sits on, instead of showing the raster image.
///
/// In the [`PathTracerMode::Progressive`] mode (the default), samples accumulate frame after
/// frame into a per-view buffer whose running mean replaces the raster image before Bevy's
/// tonemapping, so exposure and tonemapping apply as usual and changing them costs no restart.
/// Accumulation restarts whenever the converged image would change: the camera's transform,
/// projection or viewport, any traced entity, mesh, material or texture, any light, the clear
/// colour or ambient light, `max_bounces`, `firefly_clamp`, or `reset`.
///
/// In the [`PathTracerMode::RealTime`] mode, each frame traces `samples_per_frame` new samples
/// and a spatio-temporal denoiser ([`RealTime`]) turns them, with the history it reprojects
/// from earlier frames, into the image shown: for moving cameras, objects and lights.
///
/// Adding it also adds storage usage to the camera's [`CameraMainTextureUsages`], so that the
/// traced image is written into the view target by a compute pass. A camera whose usages are set
/// without it afterwards still works, through a fragment pass, which is slower on GPUs with
/// little raster hardware.
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component, Default, Clone)]
#[require(Hdr, PathTracerStats)]
#[component(on_add = allow_storage_resolve)]
pub struct PathTracer {
    /// Path trace this view (`true`) or show Bevy's raster image (`false`). Turning it off
    /// drops the accumulated image; turning it on again starts from zero samples.
    pub enabled: bool,
    /// Exact accumulation for stills and references, or a denoised image every frame for
    /// moving scenes. Switching starts the image over.
    pub mode: PathTracerMode,
    /// The number of surface interactions a path may scatter at after the camera ray's first
    /// hit. 0 shows emission seen directly; each further bounce adds one more indirect step.
    /// Changing it restarts accumulation.
    pub max_bounces: u32,
    /// Samples per pixel traced each frame. Higher values converge in fewer frames but make each
    /// frame slower. It does not change the converged image, so changing it keeps the samples.
    /// In the real-time mode, the samples each frame brings to the denoiser.
    pub samples_per_frame: u32,
    /// Stop tracing once every pixel has this many samples (then the finished image is shown at
    /// no GPU cost beyond a copy). 0 means never stop. Progressive mode only.
    pub max_samples: u32,
    /// Set to `true` to discard the accumulated samples once; the plugin sets it back to `false`.
    pub reset: bool,
    /// How direct light from emissive surfaces is found. Every choice converges to the same
    /// image; they differ in noise, so changing it keeps the samples.
    pub light_sampling: LightSampling,
    /// From this bounce on, paths are ended at random with a probability that grows as their
    /// throughput falls, and survivors are reweighted (Russian roulette): unbiased, and cheaper
    /// per sample. 0 turns it off. It does not change the converged image. The default, 5, is
    /// Mitsuba 3's; from bounce 3 the glTF Cornell box reached a relMSE of 1e-3 1.9× later on an
    /// H100 (docs/notes/optimisation.md).
    pub russian_roulette_depth: u32,
    /// Caps the luminance of each sample at this value, scaling its colour down, to remove rare
    /// very bright samples ("fireflies") early in a render. Biased: the image converges to a
    /// darker one than the true mean wherever the cap bites. 0 (the default) turns it off.
    pub firefly_clamp: f32,
    /// Chooses the random sequence: images traced with different seeds are statistically
    /// independent (for error estimates over several renders). Changing it keeps the samples,
    /// which stay independent of the new ones.
    pub seed: u32,
    /// Keep the image accumulated so far on screen and trace nothing more until unpaused. A
    /// change that invalidates the image still discards it (the raster view shows until
    /// tracing resumes).
    pub paused: bool,
    /// The cheaper image drawn while the camera moves (progressive mode only).
    pub preview: MotionPreview,
    /// How the real-time mode turns each frame's samples into the image shown.
    pub real_time: RealTime,
}

/// How a [`PathTracer`] camera shows what it traces.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum PathTracerMode {
    /// Samples accumulate into an exact running mean until anything visible changes, then the
    /// image starts over: the reference, converging to the unbiased image.
    #[default]
    Progressive,
    /// Each frame traces [`PathTracer::samples_per_frame`] samples and the denoiser
    /// ([`RealTime`]) shows a clean image at once. History follows the camera and moving
    /// objects instead of restarting; it is dropped only where it no longer holds: where
    /// geometry was hidden, where lighting changed, and everywhere when a mesh, material,
    /// texture or setting that changes the image changes. Biased, as every denoiser is: use the
    /// progressive mode for references.
    RealTime,
}

/// Settings of the real-time mode's denoiser: temporal accumulation with reprojection, per-pixel
/// variance and an edge-stopping à-trous wavelet filter guided by it (Schied et al.,
/// "Spatiotemporal Variance-Guided Filtering", HPG 2017), with history dropped where lighting
/// changed (a stratified temporal gradient in the spirit of Schied et al., "Gradient Estimation
/// for Real-Time Adaptive Temporal Filtering", HPG 2018). It filters illumination, not colour:
/// each pixel's radiance is divided by its surface's albedo first and multiplied back after, so
/// textures stay sharp. The guides (depth, normal, object, albedo) come from the tracer's own
/// first hit.
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
pub struct RealTime {
    /// Filter the samples (`true`), or show each frame's own samples raw, for comparison.
    pub denoise: bool,
    /// The most frames of history a pixel averages over. More is smoother while nothing
    /// changes; the gradient test drops history where lighting changes whatever this is.
    pub max_history: u32,
    /// À-trous iterations (1 to 8): the filter's radius doubles with each, from 2 pixels to
    /// 2^(iterations + 1).
    pub filter_iterations: u32,
    /// How readily history is dropped where this frame's samples disagree with it, as standard
    /// errors of their difference that count as noise: lower reacts faster to lighting changes,
    /// higher keeps more history through noise. 0 turns the test off.
    pub gradient_tolerance: f32,
}

impl Default for RealTime {
    fn default() -> Self {
        Self {
            denoise: true,
            max_history: 32,
            filter_iterations: 5,
            gradient_tolerance: 2.0,
        }
    }
}

/// A cheaper image for frames in which the camera moves, where accumulation restarts every
/// frame anyway: one sample per block of `pixel_size`² pixels, shown interpolated between the
/// blocks' centres, with at most `max_bounces` bounces. The first frame the camera holds still restarts accumulation at
/// full quality, so previews never mix into the converged image.
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
pub struct MotionPreview {
    /// Draw previews while the camera moves (`false`: every frame at full quality).
    pub enabled: bool,
    /// Side of the pixel blocks traced as one; 1 keeps the full resolution.
    pub pixel_size: u32,
    /// Bounce limit of preview paths; the camera's `max_bounces` applies if it is lower.
    pub max_bounces: u32,
}

impl Default for MotionPreview {
    fn default() -> Self {
        Self {
            enabled: true,
            pixel_size: 2,
            max_bounces: 3,
        }
    }
}

/// Strategies for finding light, for [`PathTracer::light_sampling`].
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LightSampling {
    /// Sample lights and the BSDF at every vertex and weigh the two with the power heuristic
    /// (multiple importance sampling, Veach 1997). Robust for small and large lights alike.
    #[default]
    Mis,
    /// Next-event estimation only: emission reached by BSDF sampling is ignored past the camera
    /// ray. Low noise for small lights, high for large glossy reflections.
    Lights,
    /// BSDF sampling only: emission counts only where a path happens to hit it. The reference
    /// that the other two must agree with.
    Bsdf,
}

impl Default for PathTracer {
    fn default() -> Self {
        Self {
            enabled: true,
            mode: PathTracerMode::Progressive,
            max_bounces: 8,
            samples_per_frame: 1,
            max_samples: 4096,
            reset: false,
            light_sampling: LightSampling::Mis,
            russian_roulette_depth: 5,
            firefly_clamp: 0.0,
            seed: 0,
            paused: false,
            preview: MotionPreview::default(),
            real_time: RealTime::default(),
        }
    }
}

/// Adds storage usage to the main texture of a camera that gains a [`PathTracer`].
fn allow_storage_resolve(mut world: DeferredWorld, context: HookContext) {
    let usages = world
        .get::<CameraMainTextureUsages>(context.entity)
        .copied()
        .unwrap_or_default();
    world
        .commands()
        .entity(context.entity)
        .insert(usages.with(TextureUsages::STORAGE_BINDING));
}

/// What the path tracer has done for this camera, updated every frame from the render world.
///
/// Added automatically with [`PathTracer`]. All zeros while the camera renders raster.
#[derive(Component, Reflect, Clone, Debug, Default, PartialEq)]
#[reflect(Component, Default, Clone)]
pub struct PathTracerStats {
    /// Samples per pixel accumulated in the image now shown.
    pub samples: u32,
    /// How many times accumulation has restarted since the camera started path tracing.
    pub resets: u32,
    /// Triangles in the traced scene, counting each instance.
    pub triangles: u64,
    /// Mesh instances in the traced scene.
    pub instances: u32,
    /// Of those, the static instances traced through one merged BLAS
    /// ([`PathTracerSceneOptions::merge_static_instances`]).
    pub merged_instances: u32,
    /// Emissive triangles in the light list, counting each instance.
    pub emissive_triangles: u32,
    /// Seconds spent building bottom-level BVHs the last time meshes changed.
    pub blas_build_seconds: f32,
    /// `true` while BVHs of changed meshes build in the background; the image shown still
    /// traces their previous BVHs, and accumulation restarts when the new ones swap in. Also
    /// `true` while the merged BVH of static instances builds, which restarts nothing.
    pub building_bvh: bool,
    /// `true` once `samples` has reached [`PathTracer::max_samples`].
    pub converged: bool,
    /// `true` while the image shown is a motion preview (see [`MotionPreview`]).
    pub previewing: bool,
    /// Real-time mode: frames traced since the history was last dropped everywhere (a reset or
    /// a changed mesh, material, texture or setting); 0 in the progressive mode. Each pixel
    /// averages at most `RealTime::max_history` of them, fewer where it was hidden or its
    /// lighting changed.
    pub history_frames: u32,
}

/// Options of the traced scene as a whole (a resource, which [`crate::PathTracerPlugin`]
/// inserts with the defaults).
#[derive(Resource, ExtractResource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource, Default, Clone)]
pub struct PathTracerSceneOptions {
    /// Trace static instances (opaque, their transform unchanged for a few frames) through one
    /// BVH built over all of them in world space, up to a million triangles, smallest meshes
    /// first, instead of one BVH each under the instance tree. Rays through scenes made of many separate entities, whose boxes overlap,
    /// get faster (a quarter faster on a five-object Cornell box); images do not change beyond
    /// rounding, and a moved instance leaves the merged BVH in the same frame. Default `true`.
    pub merge_static_instances: bool,
    /// Keep each triangle's vertices in all three cyclic axis orders, so that the watertight
    /// ray/triangle test reads them in the order its ray needs instead of permuting them per
    /// test, for scenes of up to 2¹⁸ triangles (larger ones never get them). It triples the
    /// triangles' GPU memory (48 → 144 bytes a triangle, at most 36 MiB) and made the path
    /// tracer 2.7 % faster per sample on the 1080p Cornell box on an H100
    /// (docs/notes/optimisation.md). Default `true`.
    pub axis_order_copies: bool,
}

impl Default for PathTracerSceneOptions {
    fn default() -> Self {
        Self {
            merge_static_instances: true,
            axis_order_copies: true,
        }
    }
}

/// How trace dispatches use the GPU. None of these change the image beyond the order of
/// floating-point sums.
#[derive(Resource, ExtractResource, Clone, Copy, Debug, PartialEq, Eq, Reflect)]
#[reflect(Resource, Default, Clone)]
pub struct PathTracerDispatch {
    /// How many threads a megakernel dispatch aims for: images with fewer pixels than this
    /// share each pixel's samples between several threads. The default, 2¹⁸, is about what a
    /// large desktop GPU keeps resident (an H100: 132 SMs × 2048). Set it lower for a small GPU.
    pub target_threads: u32,
    /// How paths are scheduled on the GPU.
    pub schedule: TraceSchedule,
    /// The most GPU memory, in bytes, the wavefront schedule keeps per view for paths in
    /// flight; a frame with more paths traces them in several waves. The default, 768 MiB, holds
    /// one sample of a 1080p view with three light slots in one wave.
    pub wave_memory: u64,
}

impl Default for PathTracerDispatch {
    fn default() -> Self {
        Self {
            target_threads: 1 << 18,
            schedule: TraceSchedule::default(),
            wave_memory: 768 << 20,
        }
    }
}

/// How a frame's paths are scheduled on the GPU. The wavefront schedule is the default: on an
/// H200 it traced the Cornell box at 1080p, depth 8, 3.3–4.1× faster than the megakernel
/// (docs/notes/optimisation.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Reflect)]
pub enum TraceSchedule {
    /// One kernel traces each path from the camera to its end, shading and shadow rays
    /// included (`path_trace.wgsl`).
    Megakernel,
    /// Each bounce runs apart: a kernel traces every live path's ray and the shadow rays the
    /// last bounce queued, one shades the hits and queues shadow rays (`wavefront.wgsl`). Paths
    /// wait in GPU memory between kernels, in waves of at most
    /// [`PathTracerDispatch::wave_memory`] bytes. Falls back to the megakernel on adapters with
    /// fewer than 13 storage buffers per shader stage (WebGPU's default is 8).
    #[default]
    Wavefront,
}

/// Lights a path-traced camera's scene with an equirectangular (latitude-longitude) HDR image,
/// such as a `.hdr` file loaded as an `Image`. The image's centre column looks along −Z, its
/// top row straight up (+Y). Escaping rays see its radiance times `intensity`, camera rays
/// included. It takes precedence over the camera's `EnvironmentMapLight` and `Skybox`, which
/// are traced when it is absent; with none of them, escaping rays see the clear colour.
#[derive(Component, Reflect, Clone, Debug)]
#[reflect(Component, Default, Clone)]
pub struct PathTracedEnvironment {
    /// The image, in a format `Image::get_color_at` reads (8-bit, 16- or 32-bit float RGBA).
    pub image: Handle<Image>,
    /// Radiance scale: each texel's linear value times this is radiance in nits.
    pub intensity: f32,
    /// Orientation of the environment in the world.
    pub rotation: Quat,
}

impl Default for PathTracedEnvironment {
    fn default() -> Self {
        Self {
            image: Handle::default(),
            intensity: 1.0,
            rotation: Quat::IDENTITY,
        }
    }
}

/// Gives a `DirectionalLight` an angular size, so that it casts soft shadows in path-traced
/// views: the light becomes a uniform disc of this angular diameter around its direction, with
/// the same illuminance. Bevy's raster ignores it.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Component, Default, Clone)]
pub struct SunDisc {
    /// Full apparent angle across the disc, in radians. The Sun seen from Earth is about
    /// 0.0093 (0.53°).
    pub angular_diameter: f32,
}

impl Default for SunDisc {
    fn default() -> Self {
        Self {
            angular_diameter: 0.0093,
        }
    }
}
