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

// Bevy systems name their queries inline; aliases for each would hide what a system touches.
#![allow(clippy::type_complexity)]

pub mod export;
pub mod gpu_types;
pub mod offline;
pub mod output;
pub mod readback;
pub mod scene;
pub mod scene_file;
pub mod scenes;
mod settings;
pub mod throughput;
pub mod trace;
#[cfg(feature = "ui")]
pub mod ui;

pub use scene::lights::SunDisc;
pub use settings::{
    LightSampling, MotionPreview, PathTracer, PathTracerSceneOptions, PathTracerStats,
};
pub use trace::dispatch::{PathTracerDispatch, TraceSchedule};
pub use trace::environment::PathTracedEnvironment;

/// The types most apps need.
pub mod prelude {
    #[cfg(feature = "ui")]
    pub use crate::ui::{PathTracerAction, PathTracerUiPlugin};
    pub use crate::{
        LightSampling, MotionPreview, PathTracedEnvironment, PathTracer, PathTracerDispatch,
        PathTracerPlugin, PathTracerSceneOptions, PathTracerStats, SunDisc, TraceSchedule,
    };
}

use bevy::asset::AssetEvent;
use bevy::asset::{embedded_asset, load_embedded_asset};
use bevy::core_pipeline::{Core3d, Core3dSystems, tonemapping::tonemapping};
use bevy::ecs::entity::{EntityHashMap, EntityHashSet};
use bevy::platform::collections::HashSet;
use bevy::prelude::*;
use bevy::render::{
    Extract, ExtractSchedule, MainWorld, Render, RenderApp, RenderStartup, RenderSystems,
    extract_resource::ExtractResourcePlugin, render_resource::DownlevelFlags,
    renderer::RenderAdapter, sync_world::MainEntity, sync_world::RenderEntity,
};
use bevy::shader::load_shader_library;
use readback::{ReadAccumulation, ReadbackRequest};
use scene::{
    extract::{ExtractedScene, extract_scene},
    gpu::{GpuScene, SceneBindGroupLayout, prepare_scene},
    lights::{ExtractedLights, extract_punctual_lights},
};
use trace::environment::EnvironmentMap;
use trace::{
    accumulate::{ExtractedEnvironment, ViewAccumulation, prepare_accumulation},
    pass::{
        init_path_trace_pipelines, path_trace, rasterizes_view, runs_prepass,
        skip_shadow_cascades_of_traced_views,
    },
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

/// Handles of the entry-point shaders, loaded once in the main world and used in the render
/// world.
#[derive(Resource, Clone)]
pub struct PathTracerShaders {
    pub path_trace: Handle<Shader>,
    pub wavefront: Handle<Shader>,
    pub resolve: Handle<Shader>,
    pub ray_cast: Handle<Shader>,
    pub ray_bench: Handle<Shader>,
    pub bsdf_probe: Handle<Shader>,
    pub kernel_times: Handle<Shader>,
}

impl Plugin for PathTracerPlugin {
    fn build(&self, app: &mut App) {
        load_shader_library!(app, "shaders/types.wgsl");
        load_shader_library!(app, "shaders/rng.wgsl");
        load_shader_library!(app, "shaders/sampling.wgsl");
        load_shader_library!(app, "shaders/bsdf.wgsl");
        load_shader_library!(app, "shaders/scene_bindings.wgsl");
        load_shader_library!(app, "shaders/textures.wgsl");
        load_shader_library!(app, "shaders/bvh.wgsl");
        load_shader_library!(app, "shaders/surface.wgsl");
        load_shader_library!(app, "shaders/lights.wgsl");
        load_shader_library!(app, "shaders/environment.wgsl");
        load_shader_library!(app, "shaders/path.wgsl");
        embedded_asset!(app, "shaders/path_trace.wgsl");
        embedded_asset!(app, "shaders/wavefront.wgsl");
        embedded_asset!(app, "shaders/resolve.wgsl");
        embedded_asset!(app, "shaders/ray_cast.wgsl");
        embedded_asset!(app, "shaders/ray_bench.wgsl");
        embedded_asset!(app, "shaders/bsdf_probe.wgsl");
        embedded_asset!(app, "shaders/kernel_times.wgsl");
        let shaders = PathTracerShaders {
            path_trace: load_embedded_asset!(app, "shaders/path_trace.wgsl"),
            wavefront: load_embedded_asset!(app, "shaders/wavefront.wgsl"),
            resolve: load_embedded_asset!(app, "shaders/resolve.wgsl"),
            ray_cast: load_embedded_asset!(app, "shaders/ray_cast.wgsl"),
            ray_bench: load_embedded_asset!(app, "shaders/ray_bench.wgsl"),
            bsdf_probe: load_embedded_asset!(app, "shaders/bsdf_probe.wgsl"),
            kernel_times: load_embedded_asset!(app, "shaders/kernel_times.wgsl"),
        };
        app.register_type::<PathTracer>()
            .register_type::<PathTracerStats>()
            .register_type::<SunDisc>()
            .register_type::<PathTracedEnvironment>()
            .register_type::<PathTracerDispatch>()
            .init_resource::<PathTracerDispatch>()
            .add_plugins(ExtractResourcePlugin::<PathTracerDispatch>::default())
            .register_type::<PathTracerSceneOptions>()
            .init_resource::<PathTracerSceneOptions>()
            .add_plugins(ExtractResourcePlugin::<PathTracerSceneOptions>::default())
            .insert_resource(shaders.clone());
        let (render_readbacks, main_readbacks) = readback::channels();
        app.insert_resource(main_readbacks)
            .add_systems(First, readback::deliver_readbacks)
            .add_systems(PostUpdate, scene_file::apply_gltf_light_extras);
        if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
            render_app
                .insert_resource(shaders)
                .insert_resource(render_readbacks)
                .add_systems(
                    Render,
                    readback::map_readbacks.in_set(RenderSystems::Cleanup),
                );
        }
    }

    fn finish(&self, app: &mut App) {
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else {
            return;
        };
        if let Some(missing) = missing_gpu_support(render_app.world()) {
            warn!("path tracer disabled, cameras keep rendering raster: the GPU {missing}");
            return;
        }
        render_app
            .init_resource::<ExtractedScene>()
            .init_resource::<ExtractedLights>()
            .init_resource::<GpuScene>()
            .init_resource::<SceneBindGroupLayout>()
            .add_systems(RenderStartup, init_path_trace_pipelines)
            .add_systems(
                ExtractSchedule,
                (
                    extract_scene,
                    extract_punctual_lights,
                    extract_path_tracer_views,
                    sync_main_world,
                )
                    .chain(),
            )
            .add_systems(
                Render,
                (prepare_scene, prepare_accumulation)
                    .chain()
                    .in_set(RenderSystems::PrepareResources),
            )
            .add_systems(
                Render,
                skip_shadow_cascades_of_traced_views.in_set(RenderSystems::PrepareBindGroups),
            )
            .configure_sets(Core3d, Core3dSystems::Prepass.run_if(runs_prepass))
            .configure_sets(Core3d, Core3dSystems::MainPass.run_if(rasterizes_view))
            .add_systems(
                Core3d,
                path_trace
                    .after(Core3dSystems::MainPass)
                    .before(tonemapping),
            );
    }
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

/// A camera's decoded environment image, kept until the image or its intensity changes.
struct CachedEnvironment {
    image: AssetId<Image>,
    intensity: f32,
    cubemap: bool,
    extracted: ExtractedEnvironment,
}

/// Where a camera's environment comes from, in order of precedence: the path tracer's own
/// equirectangular [`PathTracedEnvironment`], then Bevy's `GeneratedEnvironmentMapLight` (whose
/// source cubemap is on the CPU unless the GPU writes it, where the `EnvironmentMapLight` Bevy
/// filters from it lives on the GPU only), then `EnvironmentMapLight` (what lights the raster
/// image), then its `Skybox` (what raster shows behind everything). Returns the image, its
/// radiance scale, its rotation and whether it is a cubemap.
fn environment_source(
    traced: Option<&PathTracedEnvironment>,
    generated: Option<&bevy::light::GeneratedEnvironmentMapLight>,
    light: Option<&bevy::light::EnvironmentMapLight>,
    skybox: Option<&bevy::light::Skybox>,
) -> Option<(AssetId<Image>, f32, Quat, bool)> {
    if let Some(e) = traced {
        return Some((e.image.id(), e.intensity, e.rotation, false));
    }
    if let Some(g) = generated {
        return Some((g.environment_map.id(), g.intensity, g.rotation, true));
    }
    if let Some(l) = light {
        return Some((l.specular_map.id(), l.intensity, l.rotation, true));
    }
    skybox.and_then(|s| Some((s.image.as_ref()?.id(), s.brightness, s.rotation, true)))
}

/// Mirrors each camera's [`PathTracer`] (and environment) into the render world while it is
/// enabled and the camera active, and removes it (and the accumulation) otherwise, so the raster
/// image returns at once.
fn extract_path_tracer_views(
    mut commands: Commands,
    cameras: Extract<
        Query<(
            Entity,
            RenderEntity,
            &Camera,
            Option<&PathTracer>,
            Option<&PathTracedEnvironment>,
            Option<&bevy::light::GeneratedEnvironmentMapLight>,
            Option<&bevy::light::EnvironmentMapLight>,
            Option<&bevy::light::Skybox>,
            Has<ReadAccumulation>,
        )>,
    >,
    images: Extract<Res<Assets<Image>>>,
    mut image_events: Extract<MessageReader<AssetEvent<Image>>>,
    mut cache: Local<EntityHashMap<CachedEnvironment>>,
    mut versions: Local<u64>,
    mut warned: Local<EntityHashSet>,
) {
    let changed_images: HashSet<AssetId<Image>> = image_events
        .read()
        .filter_map(|e| match *e {
            AssetEvent::Added { id } | AssetEvent::Modified { id } | AssetEvent::Removed { id } => {
                Some(id)
            }
            _ => None,
        })
        .collect();
    for (main_entity, entity, camera, tracer, traced, generated, light, skybox, read) in &cameras {
        let Ok(mut render_entity) = commands.get_entity(entity) else {
            continue;
        };
        let Some(tracer) = tracer.filter(|t| t.enabled && camera.is_active) else {
            render_entity.remove::<(
                PathTracer,
                ViewAccumulation,
                ExtractedEnvironment,
                ReadbackRequest,
            )>();
            continue;
        };
        render_entity.insert(tracer.clone());
        if read {
            render_entity.insert(ReadbackRequest);
        } else {
            render_entity.remove::<ReadbackRequest>();
        }
        let Some((id, intensity, rotation, cubemap)) =
            environment_source(traced, generated, light, skybox)
        else {
            cache.remove(&main_entity);
            render_entity.remove::<ExtractedEnvironment>();
            continue;
        };
        // NaN is unequal to itself, so a NaN intensity would also look changed in every frame.
        if !(intensity.is_finite() && intensity >= 0.0 && rotation.is_finite()) {
            if warned.insert(main_entity) {
                warn!(
                    "path tracer: camera {main_entity}'s environment is unusable (intensity \
                     {intensity}, rotation {rotation}: each must be finite, the intensity \
                     non-negative); escaping rays see the clear colour"
                );
            }
            cache.remove(&main_entity);
            render_entity.remove::<ExtractedEnvironment>();
            continue;
        }
        let stale = cache.get(&main_entity).is_none_or(|c| {
            c.image != id
                || c.intensity != intensity
                || c.cubemap != cubemap
                || changed_images.contains(&id)
        });
        if stale {
            cache.remove(&main_entity);
            let decoded = images.get(id).map(|image| {
                let gpu_written = image
                    .texture_descriptor
                    .usage
                    .contains(bevy::render::render_resource::TextureUsages::STORAGE_BINDING);
                if gpu_written {
                    // Bevy's atmosphere renders its sky into such an image, whose CPU copy
                    // stays as it was created (black).
                    Err(
                        "it is written on the GPU (by an atmosphere, say), so its pixels on \
                         the CPU are not what raster shows"
                            .to_string(),
                    )
                } else if cubemap {
                    EnvironmentMap::from_cubemap(image, intensity)
                } else {
                    EnvironmentMap::from_image(image, intensity)
                }
            });
            match decoded {
                // Still loading: the clear colour stands in until it arrives.
                None => {}
                Some(Err(reason)) if warned.insert(main_entity) => {
                    warn!(
                        "path tracer: camera {main_entity}'s environment image {id} is unusable \
                         ({reason}); escaping rays see the clear colour"
                    );
                }
                Some(Err(_)) => {}
                Some(Ok(map)) => {
                    *versions += 1;
                    let extracted = ExtractedEnvironment {
                        map: std::sync::Arc::new(map),
                        rotation,
                        version: *versions,
                    };
                    cache.insert(
                        main_entity,
                        CachedEnvironment {
                            image: id,
                            intensity,
                            cubemap,
                            extracted,
                        },
                    );
                }
            }
        }
        match cache.get_mut(&main_entity) {
            Some(cached) => {
                cached.extracted.rotation = rotation;
                render_entity.insert(cached.extracted.clone());
            }
            None => {
                render_entity.remove::<ExtractedEnvironment>();
            }
        }
    }
}

/// The writes the render world makes into the main world: consuming one-shot `reset` flags and
/// [`ReadAccumulation`] requests (so each is seen by exactly one extraction), and publishing
/// [`PathTracerStats`] from the last rendered frame.
fn sync_main_world(
    mut main_world: ResMut<MainWorld>,
    views: Query<(&MainEntity, &ViewAccumulation)>,
    gpu_scene: Res<GpuScene>,
    mut tracers: Local<
        Option<
            QueryState<(
                Entity,
                &'static mut PathTracer,
                &'static mut PathTracerStats,
            )>,
        >,
    >,
    mut read_requests: Local<Option<QueryState<Entity, With<ReadAccumulation>>>>,
) {
    let requests = read_requests.get_or_insert_with(|| main_world.query_filtered());
    let requested: Vec<Entity> = requests.iter(&main_world).collect();
    for entity in requested {
        main_world.entity_mut(entity).remove::<ReadAccumulation>();
    }
    let query = tracers.get_or_insert_with(|| main_world.query());
    for (entity, mut tracer, mut stats) in query.iter_mut(&mut main_world) {
        if tracer.reset {
            tracer.bypass_change_detection().reset = false;
        }
        let new = views
            .iter()
            .find(|(main, _)| main.id() == entity)
            .map(|(_, a)| PathTracerStats {
                samples: a.samples,
                resets: a.resets,
                triangles: gpu_scene.triangle_count,
                instances: gpu_scene.instance_count(),
                merged_instances: gpu_scene.merged_instances,
                emissive_triangles: gpu_scene.light_count,
                blas_build_seconds: gpu_scene.blas_build_time.as_secs_f32(),
                building_bvh: gpu_scene.building(),
                converged: a.converged,
                previewing: a.previewing,
            })
            .unwrap_or_default();
        stats.set_if_neq(new);
    }
}
