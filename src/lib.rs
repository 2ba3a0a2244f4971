//! A progressive, physically based path tracer for Bevy that runs as a wgpu compute shader over
//! a software BVH, so it needs no ray-tracing hardware.
//!
//! Add [`PathTracerPlugin`] to the app and a [`PathTracer`] component to a 3D camera. Every
//! visible `Mesh3d` with a `MeshMaterial3d<StandardMaterial>` is traced; the camera's clear
//! colour is the radiance of everything the rays escape to. Samples accumulate until anything
//! visible changes, or, in the real-time mode, a denoiser shows a clean image every frame.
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
//! The plugin is four stages, each a plugin of its own (`docs/ARCHITECTURE.md`): the scene
//! (meshes, materials, lights → one bind group), the views (cameras, environments,
//! accumulation, guides), the trace (pipelines, frame plans, the `Core3d` pass) and the
//! denoiser of the real-time mode ([`PathTracerMode::RealTime`]). [`offline`] renders
//! headless, [`export`] writes scenes for the reference renderer, and the `ui` feature adds a
//! panel ([`ui`]). The `diagnostics` feature adds the crate's measuring instruments.

// Bevy systems name their queries inline; aliases for each would hide what a system touches.
#![allow(clippy::type_complexity)]

mod denoise;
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
mod stages;
#[cfg(feature = "testing")]
#[doc(hidden)]
pub mod testing;
mod trace;
#[cfg(feature = "ui")]
pub mod ui;
mod view;

pub use settings::{
    LightSampling, MotionPreview, PathTracedEnvironment, PathTracer, PathTracerDispatch,
    PathTracerMode, PathTracerSceneOptions, PathTracerStats, RealTime, SunDisc, TraceSchedule,
};
pub use view::readback::{AccumulationRead, ReadAccumulation, RenderedImage};

/// The types most apps need.
pub mod prelude {
    #[cfg(feature = "ui")]
    pub use crate::ui::{PathTracerAction, PathTracerUiPlugin};
    pub use crate::{
        LightSampling, MotionPreview, PathTracedEnvironment, PathTracer, PathTracerDispatch,
        PathTracerMode, PathTracerPlugin, PathTracerSceneOptions, PathTracerStats, RealTime,
        SunDisc, TraceSchedule,
    };
}

use bevy::prelude::*;

/// Adds path tracing for cameras that carry a [`PathTracer`] component.
///
/// Needs compute shaders and storage buffers (also readable in fragment shaders) only, and no
/// ray-tracing hardware. Where the GPU lacks them, the plugin warns once and every camera keeps
/// rendering raster.
#[derive(Default)]
pub struct PathTracerPlugin;

impl Plugin for PathTracerPlugin {
    fn build(&self, app: &mut App) {
        app.register_type::<PathTracer>()
            .register_type::<PathTracerStats>()
            .add_plugins((
                scene::ScenePlugin,
                view::ViewPlugin,
                trace::TracePlugin,
                denoise::DenoisePlugin,
            ));
    }

    /// Runs before the stages' own `finish` (they were added after this plugin), so that they
    /// see whether the adapter is supported.
    fn finish(&self, app: &mut App) {
        stages::configure(app);
    }
}
