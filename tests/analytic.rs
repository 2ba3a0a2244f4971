//! Images whose pixel values are known in closed form.

use crate::common::{GPU, assert_finite, closed_emissive_box, lambert, spawn_mesh, test_app};
use bevy::prelude::*;
use bevy_path_tracer::offline::{luminance, render};
use bevy_path_tracer::prelude::*;

/// A camera inside a closed box whose walls all have albedo ρ and emit Le sees, after B
/// bounces, Le·(1 − ρ^(B+1))/(1 − ρ) in every pixel: each path vertex adds Le times the
/// throughput ρ^k so far, and no path escapes.
///
/// With BSDF sampling only and no Russian roulette, cosine-weighted Lambert sampling makes every
/// path's weight exactly ρ^k, so the per-sample variance is (nearly) zero and the bound is set by
/// f32 rounding; the 4σ term is computed from the samples all the same, so any real noise would
/// show. (`tests/lights.rs` repeats this box with every strategy on.)
#[test]
fn closed_emissive_box_matches_the_geometric_series() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let rho = Vec3::new(0.3, 0.6, 0.9);
    let le = Vec3::new(0.5, 1.0, 2.0);
    let size = UVec2::new(24, 16);
    let tracer = PathTracer {
        light_sampling: LightSampling::Bsdf,
        russian_roulette_depth: 0,
        ..default()
    };
    let mut t = closed_emissive_box(size, tracer, rho, le);
    for bounces in [0u32, 1, 4, 12] {
        t.app
            .world_mut()
            .get_mut::<PathTracer>(t.camera)
            .unwrap()
            .max_bounces = bounces;
        let samples = 16;
        let image = render(&mut t.app, t.camera, samples).unwrap();
        assert_eq!(image.size, size);
        assert_eq!(image.samples, samples);
        assert_finite(image.radiance.iter().copied(), "box");
        assert!(image.rejected.iter().all(|&r| r == 0));

        let k = (bounces + 1) as f32;
        let expected = le * (Vec3::ONE - rho.powf(k)) / (Vec3::ONE - rho);
        let n = image.radiance.len() as f32;
        let mean = image.radiance.iter().sum::<Vec3>() / n;
        // Standard error of the image mean of luminance, from the per-pixel sample variances.
        let variance_sum: f32 = (0..image.radiance.len())
            .map(|p| image.luminance_variance(p))
            .sum();
        let sigma = (variance_sum / samples as f32).sqrt() / n;
        for c in 0..3 {
            let tolerance = 4.0 * sigma + 2e-5 * expected[c];
            assert!(
                (mean[c] - expected[c]).abs() <= tolerance,
                "B = {bounces}, channel {c}: mean {} expected {} (tolerance {tolerance})",
                mean[c],
                expected[c]
            );
        }
        // Every pixel, not only the mean.
        for (p, l) in image.radiance.iter().enumerate() {
            assert!(
                (luminance(*l) - luminance(expected)).abs() < 1e-4 * luminance(expected),
                "B = {bounces}, pixel {p}: {l}"
            );
        }
    }
}

/// A camera looking at nothing sees the clear colour as uniform radiance; a Lambert plane of
/// albedo ρ under that uniform sky, with one bounce, reflects ρ times it (the upper hemisphere
/// is all sky), plus what it sees of itself, which is nothing for a plane.
#[test]
fn lambert_plane_under_uniform_sky_reflects_albedo() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let sky = Vec3::new(0.25, 0.5, 1.0);
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 2.0, 0.0),
        Vec3::ZERO,
        PathTracer::default(),
    );
    t.app
        .insert_resource(ClearColor(Color::linear_rgb(sky.x, sky.y, sky.z)));
    // Looking straight down needs an up vector other than +y.
    t.app
        .world_mut()
        .get_mut::<Transform>(t.camera)
        .unwrap()
        .rotation = Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(50.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.5, 0.5, 0.5),
            ..lambert()
        },
        Transform::default(),
    );
    let samples = 64;
    let image = render(&mut t.app, t.camera, samples).unwrap();
    let expected = 0.5 * sky;
    let n = image.radiance.len() as f32;
    let mean = image.radiance.iter().sum::<Vec3>() / n;
    // Each sample is ρ·sky exactly (the bounce always escapes to the sky), so again the error
    // is rounding plus whatever noise the samples show.
    let variance_sum: f32 = (0..image.radiance.len())
        .map(|p| image.luminance_variance(p))
        .sum();
    let sigma = (variance_sum / samples as f32).sqrt() / n;
    for c in 0..3 {
        assert!(
            (mean[c] - expected[c]).abs() <= 4.0 * sigma + 1e-5,
            "channel {c}: {} vs {}",
            mean[c],
            expected[c]
        );
    }

    // Bounce 0 shows only emission: a black plane.
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .max_bounces = 0;
    let image = render(&mut t.app, t.camera, 4).unwrap();
    assert!(image.radiance.iter().all(|l| *l == Vec3::ZERO));
}

/// Form factor from a differential area to a parallel a × b rectangle at distance h whose corner
/// lies on the area's normal (Howell's catalogue, configuration B-3).
fn corner_form_factor(a: f64, b: f64, h: f64) -> f64 {
    let (x, y) = (a / h, b / h);
    let (sx, sy) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    (x / sx * (y / sx).atan() + y / sy * (x / sy).atan()) / (2.0 * std::f64::consts::PI)
}

/// A Lambert wall lit by an emissive rectangle that hangs parallel just below it, as the Cornell
/// box's light hangs 0.89 mm below its ceiling. A wall point beside the rectangle, at distance
/// `x` from its edge, has radiance ρ·Le·F, with F the form factor to the rectangle (by
/// superposition of corner rectangles). Checked at the Cornell box's scale and coordinates
/// (millimetres, around (278, 548.8, 280)) and at unit scale, where the gap is the same fraction.
#[test]
fn wall_beside_a_light_hanging_just_below_it_matches_the_form_factor() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut failures: Vec<String> = Vec::new();
    for (scale, origin) in [
        (1.0f32, Vec3::new(278.0, 548.8, 280.0)),
        (1.0 / 550.0, Vec3::ZERO),
    ] {
        let (h, half_a, half_b, rho, le) = (0.89f64, 65.0f64, 52.5f64, 0.7f64, 10.0f64);
        // The camera looks straight up at one wall point beside the light's +x edge, through a
        // narrow view that sees only wall.
        for x in [2.0f64, 10.0, 40.0] {
            let target = origin + Vec3::new((half_a + x) as f32, 0.0, 0.0) * scale;
            let eye = target - Vec3::new(0.0, 200.0, 0.0) * scale;
            let tracer = PathTracer {
                max_bounces: 1,
                max_samples: 0,
                ..default()
            };
            let mut t = test_app(UVec2::new(8, 8), eye, target, tracer);
            t.app.insert_resource(ClearColor(Color::BLACK));
            t.app
                .world_mut()
                .entity_mut(t.camera)
                .insert(Projection::Perspective(PerspectiveProjection {
                    fov: 0.002,
                    near: 1e-3 * scale,
                    ..default()
                }));
            // The wall, facing down, and the light below it, black so it only emits.
            let wall = Plane3d::new(Vec3::NEG_Y, Vec2::splat(400.0 * scale))
                .mesh()
                .build();
            spawn_mesh(
                &mut t.app,
                wall,
                StandardMaterial {
                    base_color: Color::linear_rgb(rho as f32, rho as f32, rho as f32),
                    ..lambert()
                },
                Transform::from_translation(origin),
            );
            let light = Plane3d::new(Vec3::NEG_Y, Vec2::new(half_a as f32, half_b as f32) * scale)
                .mesh()
                .build();
            spawn_mesh(
                &mut t.app,
                light,
                StandardMaterial {
                    base_color: Color::BLACK,
                    emissive: LinearRgba::rgb(le as f32, le as f32, le as f32),
                    ..lambert()
                },
                Transform::from_translation(origin - Vec3::new(0.0, h as f32, 0.0) * scale),
            );
            let image = render(&mut t.app, t.camera, 1024).unwrap();
            let n = image.radiance.len();
            let mean = image
                .radiance
                .iter()
                .map(|c| luminance(*c) as f64)
                .sum::<f64>()
                / n as f64;
            let sigma = ((0..n)
                .map(|p| image.luminance_variance(p) as f64)
                .sum::<f64>()
                / image.samples as f64)
                .sqrt()
                / n as f64;
            // Superposition: the rectangle spans [x, x + 2a] from the foot of the normal along x
            // and [−b, b] along z.
            let f = 2.0
                * (corner_form_factor(x + 2.0 * half_a, half_b, h)
                    - corner_form_factor(x, half_b, h));
            let expected = rho * le * f;
            eprintln!(
                "scale {scale}, x {x}: {mean:.5} ± {sigma:.5}, expected {expected:.5} ({:+.2} %)",
                100.0 * (mean / expected - 1.0)
            );
            if (mean - expected).abs() > 4.0 * sigma + 1e-3 * expected {
                failures.push(format!(
                    "scale {scale}, x = {x}: {mean} against {expected} (σ {sigma})"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
