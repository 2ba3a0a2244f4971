//! Rays cast against the traced scene on the GPU, with the traversal the path tracer uses
//! (`ray_cast.wgsl`): what the traversal tests compare against brute force.

use super::DiagnosticPipelines;
use super::batch::{run_batch, wait_for_pipeline};
use super::gpu_types::{GpuCastHit, GpuCastRay};
use crate::gpu_types::NO_HIT;
use crate::offline::OfflineError;
use crate::scene::GpuScene;
use bevy::prelude::*;
use bevy::render::RenderApp;

/// The closest hit of a cast ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    pub entity: Entity,
    /// The triangle's index in its mesh (as in the mesh's index list).
    pub triangle: u32,
    pub t: f32,
    /// Barycentric weights of the triangle's second and third vertex.
    pub barycentrics: Vec2,
}

/// Casts world-space rays `(origin, direction, t_max)` against the traced scene on the GPU,
/// with the traversal the path tracer uses. Runs frames until the scene and pipeline are ready.
pub fn cast_rays(
    app: &mut App,
    rays: &[(Vec3, Vec3, f32)],
) -> Result<Vec<Option<RayHit>>, OfflineError> {
    if rays.is_empty() {
        return Ok(Vec::new());
    }
    let cast = wait_for_pipeline(app, |p, cache, scene| p.queue_cast(cache, scene.features))?;
    let gpu_rays: Vec<GpuCastRay> = rays
        .iter()
        .map(|(o, d, t)| GpuCastRay {
            origin: o.to_array(),
            t_max: *t,
            direction: d.to_array(),
            _pad: 0,
        })
        .collect();
    let world = app.sub_app(RenderApp).world();
    let layout = &world.resource::<DiagnosticPipelines>().cast_layout;
    let hits: Vec<GpuCastHit> = run_batch(world, cast, layout, &gpu_rays)?;
    let scene = world.resource::<GpuScene>();
    Ok(hits
        .iter()
        .map(|h| {
            if h.instance == NO_HIT {
                return None;
            }
            let (entity, blas) = scene.instances.get(h.instance as usize)?.as_ref()?;
            Some(RayHit {
                entity: *entity,
                triangle: *blas.source_triangles.get(h.triangle as usize)?,
                t: h.t,
                barycentrics: Vec2::from(h.barycentrics),
            })
        })
        .collect())
}
