//! The ray-throughput benchmark's shader (`ray_bench.wgsl`) traces the workload it claims: the
//! primary rays are the traversal's closest hits along the camera's pixel rays, a secondary ray
//! leaves every primary hit and no other pixel, the counters count exactly those rays, and the
//! one-dispatch and two-dispatch forms agree.

use crate::common::{GPU, lambert, spawn_mesh, test_app};
use bevy::prelude::*;
use bevy_path_tracer::diagnostics::cast_rays;
use bevy_path_tracer::diagnostics::throughput::{ThroughputCamera, measure, trace_distances};
use bevy_path_tracer::prelude::*;

const SIZE: UVec2 = UVec2::new(40, 24);

fn scene() -> (crate::common::TestApp, ThroughputCamera) {
    let eye = Vec3::new(0.0, 0.2, 3.0);
    let mut t = test_app(SIZE, eye, Vec3::ZERO, PathTracer::default());
    // A floor, and a sphere on it: some primary rays miss (above the horizon), some secondary
    // rays escape, some hit the other object.
    spawn_mesh(
        &mut t.app,
        Plane3d::default().mesh().size(4.0, 4.0).into(),
        lambert(),
        Transform::from_xyz(0.0, -0.5, 0.0),
    );
    spawn_mesh(
        &mut t.app,
        Sphere::new(0.5).mesh().ico(4).unwrap(),
        lambert(),
        Transform::default(),
    );
    let camera = ThroughputCamera {
        eye,
        look_at: Vec3::ZERO,
        up: Vec3::Y,
        vertical_fov: 0.9,
    };
    (t, camera)
}

#[test]
fn primary_rays_are_the_traversals_closest_hits_and_every_hit_casts_one_secondary_ray() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (mut t, camera) = scene();
    let image = trace_distances(&mut t.app, &camera, SIZE, 3, false).unwrap();
    let pixels = (SIZE.x * SIZE.y) as usize;
    assert_eq!(image.distances.len(), pixels);
    assert_eq!(image.primary_rays, pixels as u64);

    let rays: Vec<_> = (0..SIZE.y)
        .flat_map(|y| (0..SIZE.x).map(move |x| UVec2::new(x, y)))
        .map(|p| (camera.eye, camera.direction(SIZE, p), 1e30))
        .collect();
    let hits = cast_rays(&mut t.app, &rays).unwrap();
    let (mut primary_hits, mut escaped) = (0u64, 0);
    for (k, (d, hit)) in image.distances.iter().zip(&hits).enumerate() {
        match hit {
            Some(h) => {
                primary_hits += 1;
                assert!(
                    (d.x - h.t).abs() <= 1e-5 * h.t,
                    "pixel {k}: primary t {} vs cast {}",
                    d.x,
                    h.t
                );
                // Inside the 4 m floor's bounding box any secondary ray that hits lands within it.
                assert!(
                    d.y == -1.0 || (d.y > 0.0 && d.y < 6.0),
                    "pixel {k}: secondary t {}",
                    d.y
                );
                escaped += (d.y == -1.0) as u32;
            }
            None => assert_eq!(
                *d,
                Vec2::new(-1.0, -2.0),
                "pixel {k} missed, so it casts no secondary ray"
            ),
        }
    }
    assert_eq!(image.secondary_rays, primary_hits);
    assert!(
        primary_hits > pixels as u64 / 4 && primary_hits < pixels as u64,
        "{primary_hits} of {pixels} hit: the scene should give both"
    );
    assert!(
        escaped > 0 && escaped < primary_hits as u32,
        "{escaped} secondary rays escaped"
    );

    // The two-dispatch form: same primary hits, same counts, and the same secondary rays up to the
    // normal's 16-bit octahedral encoding between the dispatches.
    let split = trace_distances(&mut t.app, &camera, SIZE, 3, true).unwrap();
    assert_eq!(
        (split.primary_rays, split.secondary_rays),
        (image.primary_rays, image.secondary_rays)
    );
    let mut differ = 0;
    for (a, b) in image.distances.iter().zip(&split.distances) {
        assert_eq!(a.x, b.x);
        assert_eq!(a.y == -2.0, b.y == -2.0);
        differ += ((a.y - b.y).abs() > 1e-3 * a.y.abs().max(1.0)) as u32;
    }
    assert!(
        differ as usize <= pixels / 100,
        "{differ} secondary rays differ between the one- and two-dispatch forms"
    );

    // Another seed draws other secondary directions.
    let other = trace_distances(&mut t.app, &camera, SIZE, 4, false).unwrap();
    let pairs = image.distances.iter().zip(&other.distances);
    let either_hit = pairs
        .clone()
        .filter(|(a, b)| a.y > 0.0 || b.y > 0.0)
        .count();
    let changed = pairs.filter(|(a, b)| a.y != b.y).count();
    assert!(
        either_hit > 20 && changed > either_hit / 2,
        "{changed} of {either_hit} secondary distances changed with the seed"
    );
}

#[test]
fn measure_reports_the_counted_rays_of_each_dispatch() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (mut t, camera) = scene();
    let r = measure(&mut t.app, &camera, SIZE, 1, 3).unwrap();
    let pixels = (SIZE.x * SIZE.y) as u64;
    assert_eq!(r.primary.rays, pixels);
    assert!(r.secondary.rays > 0 && r.secondary.rays < pixels);
    assert_eq!(r.combined.rays, r.primary.rays + r.secondary.rays);
    for d in [r.primary, r.secondary, r.combined] {
        assert!(
            d.min_seconds > 0.0
                && d.min_seconds <= d.median_seconds
                && d.median_seconds <= d.max_seconds
        );
        assert!(d.rays_per_second().is_finite());
    }
    // lavapipe's timestamps are not trusted: the wall clock times it.
    assert!(!r.timestamps);
    assert_eq!(
        measure(&mut t.app, &camera, UVec2::new(0, 4), 0, 1)
            .unwrap_err()
            .to_string(),
        "GPU error: image size 0x4 is empty"
    );
}
