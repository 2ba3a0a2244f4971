//! The path tracer's WGSL: one library per concern, each naming itself with
//! `#define_import_path bevy_path_tracer::<file>`, and three entry-point shaders. Each stage's
//! plugin registers the files it owns through the functions here; the files themselves say what
//! they hold.
//!
//! | stage | libraries | entry points |
//! | --- | --- | --- |
//! | scene | `scene_bindings`, `textures`, `bvh`, `surface`, `lights` | |
//! | view | `types`, `camera`, `environment` | |
//! | trace | `maths`, `rng`, `sampling`, `bsdf`, `guides`, `path` | `path_trace`, `wavefront`, `resolve` |
//! | denoise | `denoise` (in `src/denoise/shaders`) | `temporal`, `variance`, `atrous` |
//!
//! Bevy's `bevy_render::maths` supplies π and the orthonormal basis around a normal.

use bevy::asset::{embedded_asset, load_embedded_asset};
use bevy::prelude::*;
use bevy::shader::load_shader_library;

/// Registers the scene's libraries: its bindings and structs, textures, traversal, hit
/// surfaces and light sampling.
pub(crate) fn load_scene_libraries(app: &mut App) {
    load_shader_library!(app, "scene_bindings.wgsl");
    load_shader_library!(app, "textures.wgsl");
    load_shader_library!(app, "bvh.wgsl");
    load_shader_library!(app, "surface.wgsl");
    load_shader_library!(app, "lights.wgsl");
}

/// Registers the view's libraries: its uniform's structs, its camera rays and the environment
/// it binds.
pub(crate) fn load_view_libraries(app: &mut App) {
    load_shader_library!(app, "types.wgsl");
    load_shader_library!(app, "camera.wgsl");
    load_shader_library!(app, "environment.wgsl");
}

/// The entry-point shaders of the trace stage.
#[derive(Resource, Clone)]
pub(crate) struct TraceShaders {
    pub path_trace: Handle<Shader>,
    pub wavefront: Handle<Shader>,
    pub resolve: Handle<Shader>,
}

/// Registers the trace stage's libraries (shared numerics, random numbers, sampling, BSDFs and
/// the path itself) and loads its entry points.
pub(crate) fn load_trace_shaders(app: &mut App) -> TraceShaders {
    load_shader_library!(app, "maths.wgsl");
    load_shader_library!(app, "rng.wgsl");
    load_shader_library!(app, "sampling.wgsl");
    load_shader_library!(app, "bsdf.wgsl");
    load_shader_library!(app, "guides.wgsl");
    load_shader_library!(app, "path.wgsl");
    embedded_asset!(app, "path_trace.wgsl");
    embedded_asset!(app, "wavefront.wgsl");
    embedded_asset!(app, "resolve.wgsl");
    TraceShaders {
        path_trace: load_embedded_asset!(app, "path_trace.wgsl"),
        wavefront: load_embedded_asset!(app, "wavefront.wgsl"),
        resolve: load_embedded_asset!(app, "resolve.wgsl"),
    }
}
