//! Camera rays follow the raster projection exactly: the path-traced coverage of a polygon's
//! edges agrees with Bevy's rasteriser pixel for pixel.

use crate::common::{GPU, lambert, settled_raster, spawn_mesh, test_app};
use bevy::camera::Exposure;
use bevy::prelude::*;
use bevy_path_tracer::offline::render;
use bevy_path_tracer::prelude::*;

/// For a straight edge through a pixel, the pixel centre is covered exactly when more than half
/// the pixel is, so raster coverage (sampled at centres) and path-traced coverage (the mean over
/// jittered samples) must agree about which side of 1/2 every edge pixel is on, up to the Monte
/// Carlo error of the coverage. A camera off by a fraction of a pixel fails this along the edges.
#[test]
fn path_traced_edges_land_on_raster_pixels() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(48, 32);
    let tracer = PathTracer {
        max_bounces: 0,
        ..default()
    };
    let mut t = test_app(
        size,
        Vec3::new(0.2, -0.1, 0.0),
        Vec3::new(0.2, -0.1, -1.0),
        tracer,
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    // Exposure 1: raster shows emissive unscaled, the path tracer scales radiance by exposure.
    t.app.world_mut().entity_mut(t.camera).insert(Exposure {
        ev100: (1.0f32 / 1.2).log2(),
    });
    let emission = 0.5;
    spawn_mesh(
        &mut t.app,
        Rectangle::new(1.6, 1.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(emission, emission, emission),
            reflectance: 0.0,
            unlit: false,
            ..lambert()
        },
        Transform::from_xyz(0.3, -0.15, -2.0).with_rotation(Quat::from_rotation_z(0.35)),
    );

    // Raster first: the same camera with the path tracer off, once the quad shows.
    let raster = settled_raster(&mut t, |p| p.chunks_exact(4).any(|p| p[0] > 127));
    assert_eq!(raster.len(), (4 * size.x * size.y) as usize);
    let samples = 256;
    let image = render(&mut t.app, t.camera, samples).unwrap();

    let sigma_max = (0.25f32 / samples as f32).sqrt();
    let (mut inside, mut outside, mut edge) = (0, 0, 0);
    for y in 0..size.y {
        for x in 0..size.x {
            let i = (y * size.x + x) as usize;
            let covered = raster[4 * i] > 127;
            let coverage = image.radiance[i].x / emission;
            assert!(
                (-1e-6..=1.0 + 1e-5).contains(&coverage),
                "pixel ({x}, {y}): coverage {coverage}"
            );
            if covered {
                inside += 1;
                assert!(
                    coverage > 0.5 - 4.0 * sigma_max,
                    "pixel ({x}, {y}) raster-covered, traced {coverage}"
                );
            } else {
                outside += 1;
                assert!(
                    coverage < 0.5 + 4.0 * sigma_max,
                    "pixel ({x}, {y}) raster-empty, traced {coverage}"
                );
            }
            if coverage > 0.05 && coverage < 0.95 {
                edge += 1;
            }
        }
    }
    assert!(
        inside > 200 && outside > 200 && edge > 40,
        "{inside} in, {outside} out, {edge} on edges"
    );
}
