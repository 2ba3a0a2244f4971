//! The camera side of extraction: each path-traced camera's settings and environment into the
//! render world, and what the render world sends back (stats, consumed one-shot flags).

use super::accumulation::ViewAccumulation;
use super::environment::{EnvironmentCache, EnvironmentSources, ExtractedEnvironment};
use super::readback::{ReadAccumulation, ReadbackRequest};
use crate::scene::GpuScene;
use crate::settings::{PathTracer, PathTracerMode, PathTracerStats};
use bevy::asset::AssetEvent;
use bevy::platform::collections::HashSet;
use bevy::prelude::*;
use bevy::render::{
    Extract, MainWorld,
    sync_world::{MainEntity, RenderEntity},
};

/// The main world's cameras, as [`extract_path_tracer_views`] reads them.
type CameraQuery<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        RenderEntity,
        &'static Camera,
        Option<&'static PathTracer>,
        EnvironmentSources<'static>,
        Has<ReadAccumulation>,
    ),
>;

/// Mirrors each camera's [`PathTracer`] (and environment) into the render world while it is
/// enabled and the camera active, and removes it (and the accumulation) otherwise, so the raster
/// image returns at once.
pub(crate) fn extract_path_tracer_views(
    mut commands: Commands,
    cameras: Extract<CameraQuery>,
    images: Extract<Res<Assets<Image>>>,
    mut image_events: Extract<MessageReader<AssetEvent<Image>>>,
    mut environments: Local<EnvironmentCache>,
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
    for (main_entity, entity, camera, tracer, sources, read) in &cameras {
        let Ok(mut render_entity) = commands.get_entity(entity) else {
            continue;
        };
        let Some(tracer) = tracer.filter(|t| t.enabled && camera.is_active) else {
            environments.remove(main_entity);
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
        match environments.extract(main_entity, sources, &images, &changed_images) {
            Some(environment) => render_entity.insert(environment),
            None => render_entity.remove::<ExtractedEnvironment>(),
        };
    }
}

/// The writes the render world makes into the main world: consuming one-shot `reset` flags and
/// [`ReadAccumulation`] requests (so each is seen by exactly one extraction), and publishing
/// [`PathTracerStats`] from the last rendered frame.
pub(crate) fn sync_main_world(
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
                building_bvh: gpu_scene.building,
                converged: a.converged,
                previewing: a.previewing,
                history_frames: match a.key.mode {
                    PathTracerMode::RealTime => a.history_frames,
                    PathTracerMode::Progressive => 0,
                },
            })
            .unwrap_or_default();
        stats.set_if_neq(new);
    }
}
