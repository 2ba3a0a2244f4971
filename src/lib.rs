//! A progressive, physically based path tracer for Bevy that runs as a wgpu compute shader over
//! a software BVH, so it needs no ray-tracing hardware.
//!
//! Add [`PathTracerPlugin`] to the app and a [`PathTracer`] component to a 3D camera. Every
//! visible `Mesh3d` with a `MeshMaterial3d<StandardMaterial>` is traced; the camera's clear
//! colour is the radiance of everything the rays escape to. Samples accumulate until anything
//! visible changes.
//!
//! ```no_run
//! use bevy::prelude::*;
//! use bevy_path_tracer::prelude::*;
//!
//! App::new()
//!     .add_plugins((DefaultPlugins, PathTracerPlugin))
//!     .add_systems(Startup, |mut commands: Commands| {
//!         commands.spawn((Camera3d::default(), PathTracer::default()));
//!     })
//!     .run();
//! ```
//!
//! The plugin is three stages, each a plugin of its own (`docs/ARCHITECTURE.md`): the scene
//! (meshes, materials, lights → one bind group), the views (cameras, environments,
//! accumulation) and the trace (pipelines, frame plans, the `Core3d` pass). [`offline`] renders
//! headless, [`export`] writes scenes for the reference renderer, and the `ui` feature adds a
//! panel ([`ui`]). The `diagnostics` feature adds the crate's measuring instruments.

// Bevy systems name their queries inline; aliases for each would hide what a system touches.
#![allow(clippy::type_complexity)]

#[cfg(feature = "diagnostics")]
pub mod diagnostics;
pub mod export;
mod gpu_types;
mod maths;
pub mod offline;
pub mod output;
mod scene;
pub mod scene_file;
pub mod scenes;
mod settings;
mod shaders;
#[cfg(feature = "testing")]
#[doc(hidden)]
pub mod testing;
mod trace;
#[cfg(feature = "ui")]
pub mod ui;
mod view;

pub use scene::lights::punctual::SunDisc;
pub use settings::{
    LightSampling, MotionPreview, PathTracer, PathTracerDispatch, PathTracerSceneOptions,
    PathTracerStats, TraceSchedule,
};
pub use view::environment::PathTracedEnvironment;
pub use view::readback::{AccumulationRead, ReadAccumulation, RenderedImage};

/// The types most apps need.
pub mod prelude {
    #[cfg(feature = "ui")]
    pub use crate::ui::{PathTracerAction, PathTracerUiPlugin};
    pub use crate::{
        LightSampling, MotionPreview, PathTracedEnvironment, PathTracer, PathTracerDispatch,
        PathTracerPlugin, PathTracerSceneOptions, PathTracerStats, SunDisc, TraceSchedule,
    };
}

use bevy::app::SubApp;
use bevy::prelude::*;
use bevy::render::{
    ExtractSchedule, Render, RenderApp, RenderSystems, render_resource::DownlevelFlags,
    renderer::RenderAdapter,
};

/// Storage buffers the trace pass binds in one stage: seven for the scene, one for accumulation.
/// Eight is WebGPU's default limit, so every conforming adapter has them.
const REQUIRED_STORAGE_BUFFERS: u32 = 8;

/// Adds path tracing for cameras that carry a [`PathTracer`] component.
///
/// Needs compute shaders and storage buffers (also readable in fragment shaders) only, and no
/// ray-tracing hardware. Where the GPU lacks them, the plugin warns once and every camera keeps
/// rendering raster.
#[derive(Default)]
pub struct PathTracerPlugin;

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
}

/// Marks a render app whose adapter can path trace; the stages add their render systems only
/// where it is present.
#[derive(Resource)]
struct PathTracingSupported;

impl Plugin for PathTracerPlugin {
    fn build(&self, app: &mut App) {
        app.register_type::<PathTracer>()
            .register_type::<PathTracerStats>()
            .add_plugins((scene::ScenePlugin, view::ViewPlugin, trace::TracePlugin));
    }

    /// Runs before the stages' own `finish` (they were added after this plugin), so that they
    /// see whether the adapter is supported.
    fn finish(&self, app: &mut App) {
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
                (PrepareScene, PrepareViews, PrepareFrames)
                    .chain()
                    .in_set(RenderSystems::PrepareResources),
            );
    }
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
