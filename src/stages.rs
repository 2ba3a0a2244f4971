//! What the four stages share in the render app: the system sets their systems run in, in
//! order, and whether the adapter can path trace at all.

use bevy::app::SubApp;
use bevy::prelude::*;
use bevy::render::{
    ExtractSchedule, Render, RenderApp, RenderSystems, render_resource::DownlevelFlags,
    renderer::RenderAdapter,
};

/// Storage buffers the trace pass binds in one stage: seven for the scene, one for accumulation.
/// Eight is WebGPU's default limit, so every conforming adapter has them.
const REQUIRED_STORAGE_BUFFERS: u32 = 8;

/// The path tracer's systems in the render app, in the order they run.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum PathTracerSystems {
    /// What changed in meshes, materials, instances and lights (`scene`).
    ExtractScene,
    /// Path-traced cameras and their environments (`view`).
    ExtractViews,
    /// The scene bind group (`scene`).
    PrepareScene,
    /// Each view's accumulation, created, resized or restarted (`view`).
    PrepareViews,
    /// Each view's frame plan (`trace`).
    PrepareFrames,
    /// Each real-time view's denoiser state and the instances' motion (`denoise`).
    PrepareDenoise,
}

/// Whether the denoiser's pipelines are compiled (set by `denoise` before the frames are
/// planned): the trace stage holds a denoised view's frames until they are.
#[derive(Resource, Default)]
pub(crate) struct DenoiserReady(pub bool);

/// Marks a render app whose adapter can path trace; the stages add their render systems only
/// where it is present.
#[derive(Resource)]
struct PathTracingSupported;

/// Orders the sets and marks the render app supported, or warns once why the adapter is not,
/// so that the stages' plugins (whose `finish` runs after this) add nothing.
pub(crate) fn configure(app: &mut App) {
    let Some(render_app) = app.get_sub_app_mut(RenderApp) else {
        return;
    };
    if let Some(missing) = missing_gpu_support(render_app.world()) {
        warn!("path tracer disabled, cameras keep rendering raster: the GPU {missing}");
        return;
    }
    use PathTracerSystems::*;
    render_app
        .insert_resource(PathTracingSupported)
        .configure_sets(ExtractSchedule, (ExtractScene, ExtractViews).chain())
        .configure_sets(
            Render,
            (PrepareScene, PrepareViews, PrepareFrames, PrepareDenoise)
                .chain()
                .in_set(RenderSystems::PrepareResources),
        );
}

/// The render app, where the adapter can path trace.
pub(crate) fn supported_render_app(app: &mut App) -> Option<&mut SubApp> {
    app.get_sub_app_mut(RenderApp)
        .filter(|r| r.world().contains_resource::<PathTracingSupported>())
}

/// What the adapter lacks for path tracing, if anything.
fn missing_gpu_support(world: &World) -> Option<String> {
    let adapter = world.get_resource::<RenderAdapter>()?;
    let limits = adapter.limits();
    let flags = adapter.get_downlevel_capabilities().flags;
    if !flags.contains(DownlevelFlags::COMPUTE_SHADERS) {
        return Some("has no compute shaders".into());
    }
    // The fragment resolve (for view targets without storage usage) reads the accumulation
    // buffer in a fragment shader.
    if !flags.contains(DownlevelFlags::FRAGMENT_STORAGE) {
        return Some("cannot read storage buffers in fragment shaders".into());
    }
    if limits.max_storage_buffers_per_shader_stage < REQUIRED_STORAGE_BUFFERS {
        return Some(format!(
            "allows {} storage buffers per shader stage; {REQUIRED_STORAGE_BUFFERS} are needed",
            limits.max_storage_buffers_per_shader_stage
        ));
    }
    None
}
