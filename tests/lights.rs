//! Next-event estimation and MIS against closed forms: every strategy must converge to the same,
//! known answer, within the Monte Carlo error measured from its own samples.

use crate::common::{
    GPU, assert_finite, lambert, render_with, settled_raster, spawn_mesh, test_app,
};
use bevy::prelude::*;
use bevy_path_tracer::diagnostics::cast_rays;
use bevy_path_tracer::offline::{luminance, render};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::{VeachMis, spawn_in};

/// A unit square emitter (Le = 1) at height 1 over a Lambert plane of albedo ρ: the point
/// below its centre sees it with view factor 0.239456 (the rectangle formula over four
/// quarters), so its radiance is ρ · 0.239456. The camera sees a patch a few millimetres wide
/// around that point, over which the view factor varies by less than 1e-5.
#[test]
fn square_light_over_lambert_point_agrees_for_every_strategy() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let rho = 0.5;
    let mut t = point_below_light(rho);
    spawn_mesh(
        &mut t.app,
        Rectangle::new(1.0, 1.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(1.0, 1.0, 1.0),
            ..lambert()
        },
        Transform::from_xyz(0.0, 1.0, 0.0)
            .with_rotation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)),
    );
    assert_every_strategy_converges(&mut t, rho * 0.239456, "square light");
}

/// A camera looking straight down from height 0.5 at a Lambert plane of albedo ρ through a
/// field of view of half a degree, so that it sees a patch a few millimetres wide around the
/// origin; single scattering only.
fn point_below_light(rho: f32) -> crate::common::TestApp {
    let tracer = PathTracer {
        max_bounces: 1,
        russian_roulette_depth: 0,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.5, 0.0),
        Vec3::ZERO,
        tracer,
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    let mut camera = t.app.world_mut().entity_mut(t.camera);
    camera.get_mut::<Transform>().unwrap().rotation =
        Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    camera.insert(Projection::Perspective(PerspectiveProjection {
        fov: 0.5f32.to_radians(),
        near: 0.01,
        ..default()
    }));
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(10.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(rho, rho, rho),
            ..lambert()
        },
        Transform::default(),
    );
    t
}

/// BSDF sampling, light sampling and MIS each converge to `expected` within 4σ of their own
/// samples; light sampling and MIS have at most half BSDF sampling's per-sample σ, as they
/// should for a light of this size.
fn assert_every_strategy_converges(t: &mut crate::common::TestApp, expected: f32, what: &str) {
    let mut sigmas = Vec::new();
    for (strategy, samples) in [
        (LightSampling::Bsdf, 512),
        (LightSampling::Lights, 64),
        (LightSampling::Mis, 64),
    ] {
        let image = render_with(t, strategy, samples);
        assert_finite(image.radiance.iter().copied(), what);
        let (mean, sigma) = image.mean_luminance();
        assert!(
            sigma > 0.0,
            "{what}, {strategy:?}: no noise at all is suspicious here"
        );
        assert!(
            (mean - expected).abs() <= 4.0 * sigma + 1e-5,
            "{what}, {strategy:?}: {mean} vs {expected} (σ = {sigma})"
        );
        // Per-sample standard deviation, comparable across sample counts.
        sigmas.push(sigma * (samples as f32 * image.radiance.len() as f32).sqrt());
    }
    assert!(
        sigmas[1] < 0.5 * sigmas[0],
        "{what}: NEE σ {} vs BSDF σ {}",
        sigmas[1],
        sigmas[0]
    );
    assert!(
        sigmas[2] < 0.5 * sigmas[0],
        "{what}: MIS σ {} vs BSDF σ {}",
        sigmas[2],
        sigmas[0]
    );
}

/// View factor from a point to a parallel a × b rectangle at height h with one corner straight
/// above it (Howell's catalogue of configuration factors, B-3).
fn corner_view_factor(a: f64, b: f64, h: f64) -> f64 {
    let (x, y) = (a / h, b / h);
    let (sx, sy) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    (x / sx * (y / sx).atan() + y / sy * (x / sy).atan()) / (2.0 * std::f64::consts::PI)
}

/// A `RectLight` of Φ lumens over a Lambert plane of albedo ρ, facing down from height 1: the
/// point below its centre has radiance ρ · F · L · window, with L = Φ / (π A) (Bevy's raster
/// units), F the four quarters' view factor and window Bevy's range falloff from the centre.
/// The light is scaled and turned about the vertical, which must change neither. Every
/// strategy converges there within 4σ; light sampling and MIS beat BSDF sampling; and the
/// light turned to face up lights nothing.
#[test]
fn rect_light_over_lambert_point_agrees_for_every_strategy() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let rho = 0.5;
    // 1 m × 0.5 m stretched to 2 m × 0.5 m by the scale: A = 1 m², so Φ = 2π lm gives 2 nits.
    let (width, height, scale) = (1.0f32, 0.5f32, 2.0f32);
    let nits = 2.0;
    let range = 1.5f32;
    let quarter = corner_view_factor((width * scale / 2.0) as f64, (height / 2.0) as f64, 1.0);
    let window = (1.0 - (1.0 / (range * range)).powi(2))
        .clamp(0.0, 1.0)
        .powi(2);
    let mut t = point_below_light(rho);
    // Local −Z, the emitting side, turned to point down.
    let down = Quat::from_rotation_y(0.6) * Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    let light = t
        .app
        .world_mut()
        .spawn((
            bevy::light::RectLight {
                intensity: nits * std::f32::consts::PI * width * scale * height,
                width,
                height,
                range,
                ..default()
            },
            Transform::from_xyz(0.0, 1.0, 0.0)
                .with_rotation(down)
                .with_scale(Vec3::new(scale, 1.0, 1.0)),
        ))
        .id();
    let expected = rho * 4.0 * quarter as f32 * nits * window;
    assert_every_strategy_converges(&mut t, expected, "rect light");

    // Its back face is dark to both strategies.
    t.app
        .world_mut()
        .get_mut::<Transform>(light)
        .unwrap()
        .rotation = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    for strategy in [LightSampling::Bsdf, LightSampling::Mis] {
        let image = render_with(&mut t, strategy, 16);
        let (mean, _) = image.mean_luminance();
        assert_eq!(mean, 0.0, "{strategy:?}: the back of a rect light shines");
    }
}

/// The closed emissive box again (every wall emits Le with albedo ρ), now with next-event
/// estimation, MIS and Russian roulette, so every sample is random: the mean must still be the
/// geometric series Le·(1 − ρ^(B+1))/(1 − ρ).
#[test]
fn closed_emissive_box_is_unbiased_with_mis_and_roulette() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (rho, le, bounces) = (0.7f32, 0.5f32, 5u32);
    let tracer = PathTracer {
        max_bounces: bounces,
        russian_roulette_depth: 1,
        light_sampling: LightSampling::Mis,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.3, 0.2, -0.1),
        Vec3::new(-1.0, -0.3, 0.5),
        tracer,
    );
    spawn_mesh(
        &mut t.app,
        Cuboid::new(2.0, 1.5, 3.0).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(rho, rho, rho),
            emissive: LinearRgba::rgb(le, le, le),
            ..lambert()
        },
        Transform::default(),
    );
    let expected = le * (1.0 - rho.powi(bounces as i32 + 1)) / (1.0 - rho);
    for strategy in [LightSampling::Mis, LightSampling::Lights] {
        let image = render_with(&mut t, strategy, 64);
        assert_finite(image.radiance.iter().copied(), "box");
        let (mean, sigma) = image.mean_luminance();
        assert!(sigma > 0.0);
        assert!(
            (mean - expected).abs() <= 4.0 * sigma,
            "{strategy:?}: {mean} vs {expected} (σ = {sigma})"
        );
    }
}

/// A camera looking straight down at a Lambert plane of albedo ρ, at exposure 1, tracing single
/// scattering only.
fn plane_scene(
    size: UVec2,
    projection: Projection,
    height: f32,
    rho: f32,
) -> crate::common::TestApp {
    let tracer = PathTracer {
        max_bounces: 1,
        russian_roulette_depth: 0,
        ..default()
    };
    let mut t = test_app(size, Vec3::new(0.0, height, 0.0), Vec3::ZERO, tracer);
    t.app.insert_resource(ClearColor(Color::BLACK));
    let mut camera = t.app.world_mut().entity_mut(t.camera);
    camera.get_mut::<Transform>().unwrap().rotation =
        Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    camera.insert((
        projection,
        bevy::camera::Exposure {
            ev100: (1.0f32 / 1.2).log2(),
        },
    ));
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(20.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(rho, rho, rho),
            perceptual_roughness: 1.0,
            reflectance: 0.0,
            ..lambert()
        },
        Transform::default(),
    );
    t
}

/// Where the ray through viewport point `p` meets the plane y = 0, by Bevy's own projection.
fn ground_point(app: &mut App, camera: Entity, p: Vec2) -> Vec3 {
    let mut q = app.world_mut().query::<(&Camera, &GlobalTransform)>();
    let (cam, transform) = q.get(app.world(), camera).unwrap();
    let ray = cam.viewport_to_world(transform, p).unwrap();
    let t = -ray.origin.y / ray.direction.y;
    ray.origin + ray.direction * t
}

/// The mean of `f` over a 4×4 grid inside each pixel: the box-filtered reference a jittered
/// renderer converges to.
fn reference_image(
    app: &mut App,
    camera: Entity,
    size: UVec2,
    f: impl Fn(Vec3) -> f32,
) -> Vec<f32> {
    // The camera knows its viewport once a frame has run.
    app.update();
    let mut out = Vec::new();
    for y in 0..size.y {
        for x in 0..size.x {
            let mut sum = 0.0;
            for j in 0..4 {
                for i in 0..4 {
                    let p = Vec2::new(
                        x as f32 + (i as f32 + 0.5) / 4.0,
                        y as f32 + (j as f32 + 0.5) / 4.0,
                    );
                    sum += f(ground_point(app, camera, p));
                }
            }
            out.push(sum / 16.0);
        }
    }
    out
}

fn srgb_to_linear(v: u8) -> f32 {
    let c = v as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A point light of Φ lumens over a Lambert plane: radiance ρ/π · (Φ/4π) · cos θ / d², Bevy's
/// photometric convention, to 1% in every lit pixel; and Bevy's raster shows the same value
/// within 2% where both renderers' diffuse models coincide (near normal incidence).
#[test]
fn point_light_matches_the_inverse_square_law_and_raster() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(40, 40);
    let rho = 0.5;
    let projection = Projection::Perspective(PerspectiveProjection {
        fov: 0.9,
        near: 0.01,
        ..default()
    });
    let mut t = plane_scene(size, projection, 3.0, rho);
    let lumens = 4.0 * std::f32::consts::PI * 2.0;
    let light_position = Vec3::new(0.3, 1.0, -0.2);
    t.app.world_mut().spawn((
        PointLight {
            intensity: lumens,
            range: 100.0,
            radius: 0.0,
            ..default()
        },
        Transform::from_translation(light_position),
    ));
    let candela = lumens / (4.0 * std::f32::consts::PI);
    let analytic = |q: Vec3| {
        let to_light = light_position - q;
        let d2 = to_light.length_squared();
        let cos = to_light.y / d2.sqrt();
        // Bevy's range window, negligible at this range but part of the model.
        let window = (1.0 - (d2 / 1e4).powi(2)).clamp(0.0, 1.0).powi(2);
        rho / std::f32::consts::PI * candela * cos / d2 * window
    };
    let reference = reference_image(&mut t.app, t.camera, size, analytic);

    // Raster first, then the path tracer on the same camera.
    let raster = settled_raster(&mut t, |p| p.chunks_exact(4).any(|p| p[0] > 20));
    let image = render(&mut t.app, t.camera, 64).unwrap();
    assert_finite(image.radiance.iter().copied(), "point light");

    let peak = reference.iter().copied().fold(0.0, f32::max);
    let mut compared_raster = 0;
    for (i, (&r, l)) in reference.iter().zip(&image.radiance).enumerate() {
        // Jitter inside the pixel footprint is the only noise; its 4σ comes from the samples.
        let sigma = (image.luminance_variance(i) / image.samples as f32).sqrt();
        assert!(
            (l.x - r).abs() <= 0.01 * r + 4.0 * sigma + 1e-5 * peak,
            "pixel {i}: traced {} vs analytic {r} (σ = {sigma})",
            l.x
        );
        let (x, y) = (
            (i as u32 % size.x) as f32 + 0.5,
            (i as u32 / size.x) as f32 + 0.5,
        );
        let q = ground_point(&mut t.app, t.camera, Vec2::new(x, y));
        let cos_light = (light_position - q).normalize().y;
        let cos_view = (Vec3::new(0.0, 3.0, 0.0) - q).normalize().y;
        if cos_light > 0.97 && cos_view > 0.97 {
            let shown = srgb_to_linear(raster[4 * i]);
            // 8-bit storage adds up to half a step of rounding.
            let step = srgb_to_linear(raster[4 * i].saturating_add(1)) - shown;
            assert!(
                (shown - l.x).abs() <= 0.02 * l.x + step,
                "pixel {i}: raster {shown} vs traced {}",
                l.x
            );
            compared_raster += 1;
        }
    }
    assert!(
        compared_raster >= 20,
        "only {compared_raster} pixels compared with raster"
    );
}

/// A spot light's cone follows Bevy's falloff saturate(cos · scale + offset)² between its inner
/// and outer angles.
#[test]
fn spot_light_cone_follows_bevys_falloff() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(40, 40);
    let rho = 0.8;
    let projection = Projection::Perspective(PerspectiveProjection {
        fov: 1.0,
        near: 0.01,
        ..default()
    });
    let mut t = plane_scene(size, projection, 3.0, rho);
    let (inner, outer) = (0.25f32, 0.5f32);
    let position = Vec3::new(-0.2, 1.5, 0.1);
    let axis = Vec3::new(0.2, -1.0, 0.1).normalize();
    let lumens = 4.0 * std::f32::consts::PI * 3.0;
    t.app.world_mut().spawn((
        SpotLight {
            intensity: lumens,
            range: 100.0,
            inner_angle: inner,
            outer_angle: outer,
            ..default()
        },
        Transform::from_translation(position).looking_to(axis, Vec3::X),
    ));
    let scale = 1.0 / (inner.cos() - outer.cos());
    let offset = -outer.cos() * scale;
    let analytic = |q: Vec3| {
        let to_light = position - q;
        let d2 = to_light.length_squared();
        let l = to_light / d2.sqrt();
        let cone = (axis.dot(-l) * scale + offset).clamp(0.0, 1.0).powi(2);
        let window = (1.0 - (d2 / 1e4).powi(2)).clamp(0.0, 1.0).powi(2);
        rho / std::f32::consts::PI * 3.0 * l.y / d2 * cone * window
    };
    let reference = reference_image(&mut t.app, t.camera, size, analytic);
    let image = render(&mut t.app, t.camera, 64).unwrap();
    let peak = reference.iter().copied().fold(0.0, f32::max);
    let (mut lit, mut dark) = (0, 0);
    for (i, (&r, l)) in reference.iter().zip(&image.radiance).enumerate() {
        // Jitter inside the pixel footprint is the only noise; at the cone's edge, where the
        // falloff bends within a pixel, 16 reference points leave up to 1% of the peak.
        let sigma = (image.luminance_variance(i) / image.samples as f32).sqrt();
        assert!(
            (l.x - r).abs() <= 0.01 * r + 4.0 * sigma + 0.01 * peak,
            "pixel {i}: traced {} vs Bevy's {r} (σ = {sigma})",
            l.x
        );
        if r > 0.5 * peak {
            lit += 1
        }
        if r == 0.0 {
            dark += 1
        }
    }
    assert!(
        lit > 20 && dark > 20,
        "the cone must be inside the view: {lit} lit, {dark} dark"
    );
}

/// A sun disc of angular radius θ behind a straight edge at height H casts a penumbra whose
/// profile is the visible fraction of the disc: 1 − (acos u − u √(1 − u²)) / π with
/// u = atan(x / H) / θ, x the distance from the geometric shadow line.
#[test]
fn sun_disc_penumbra_matches_the_occluded_disc() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(64, 16);
    let projection = Projection::Orthographic(OrthographicProjection {
        scaling_mode: bevy::camera::ScalingMode::Fixed {
            width: 0.64,
            height: 0.16,
        },
        ..OrthographicProjection::default_3d()
    });
    let rho = 1.0;
    // The camera sits between the plane and the occluder, so it sees the shadow, not the edge.
    let mut t = plane_scene(size, projection, 0.5, rho);
    let (height, half_angle) = (1.0f32, 5.0f32.to_radians());
    spawn_mesh(
        &mut t.app,
        Cuboid::new(4.0, 0.02, 4.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            ..lambert()
        },
        Transform::from_xyz(-2.0, height, 0.0),
    );
    let illuminance = 3.0;
    t.app.world_mut().spawn((
        DirectionalLight {
            illuminance,
            ..default()
        },
        SunDisc {
            angular_diameter: 2.0 * half_angle,
        },
        Transform::default().looking_to(Vec3::NEG_Y, Vec3::X),
    ));
    let samples = 256;
    let image = render(&mut t.app, t.camera, samples).unwrap();
    assert_finite(image.radiance.iter().copied(), "penumbra");
    let full = rho / std::f32::consts::PI * illuminance;
    let visible = |x: f32| {
        let u = ((x / (height - 0.01)).atan() / half_angle).clamp(-1.0, 1.0);
        1.0 - (u.acos() - u * (1.0 - u * u).sqrt()) / std::f32::consts::PI
    };
    let mut in_penumbra = 0;
    for column in 0..size.x {
        let mut reference = 0.0;
        for i in 0..8 {
            let p = Vec2::new(column as f32 + (i as f32 + 0.5) / 8.0, size.y as f32 / 2.0);
            reference += full * visible(ground_point(&mut t.app, t.camera, p).x) / 8.0;
        }
        let pixels: Vec<usize> = (0..size.y)
            .map(|y| (y * size.x + column) as usize)
            .collect();
        let mean = pixels.iter().map(|&i| image.radiance[i].x).sum::<f32>() / size.y as f32;
        // Each sample sees the disc or not: the column mean's error follows from the samples.
        let var: f32 = pixels
            .iter()
            .map(|&i| image.luminance_variance(i))
            .sum::<f32>();
        let sigma = (var / samples as f32).sqrt() / size.y as f32;
        assert!(
            (mean - reference).abs() <= 4.0 * sigma + 0.01 * full,
            "column {column}: traced {mean} vs {reference} (σ = {sigma})"
        );
        if reference > 0.1 * full && reference < 0.9 * full {
            in_penumbra += 1;
        }
    }
    // The penumbra is 2 H tan θ ≈ 0.175 m wide: about 14 of the 64 columns.
    assert!(
        (10..=20).contains(&in_penumbra),
        "{in_penumbra} columns in the penumbra"
    );
}

/// Bevy's ambient light lights every surface a bounce sees and is not itself visible: a Lambert
/// plane under ambient radiance A and a black clear colour shows ρ·A.
#[test]
fn ambient_light_lights_bounces_but_is_not_seen() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let projection = Projection::Perspective(PerspectiveProjection {
        fov: 0.3,
        near: 0.01,
        ..default()
    });
    let mut t = plane_scene(UVec2::new(8, 8), projection, 1.0, 0.6);
    t.app.insert_resource(bevy::light::GlobalAmbientLight {
        color: Color::linear_rgb(1.0, 0.5, 0.25),
        brightness: 2.0,
        ..default()
    });
    let image = render(&mut t.app, t.camera, 8).unwrap();
    let expected = Vec3::new(1.0, 0.5, 0.25) * 2.0 * 0.6;
    for l in &image.radiance {
        assert!(
            (*l - expected).abs().max_element() < 1e-4,
            "{l} vs {expected}"
        );
    }
    // Looking at the sky instead: the clear colour, not the ambient light.
    t.app
        .world_mut()
        .get_mut::<Transform>(t.camera)
        .unwrap()
        .rotation = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    let image = render(&mut t.app, t.camera, 2).unwrap();
    assert!(image.radiance.iter().all(|l| *l == Vec3::ZERO));
}

/// The firefly clamp caps every sample's luminance (so each pixel's mean and second moment obey
/// the cap), and restarts accumulation when it changes; with it off the image is unbiased again.
#[test]
fn firefly_clamp_caps_every_sample() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let cap = 0.2;
    let tracer = PathTracer {
        max_bounces: 2,
        firefly_clamp: cap,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(12, 12),
        Vec3::new(0.0, 0.0, 3.0),
        Vec3::ZERO,
        tracer,
    );
    spawn_mesh(
        &mut t.app,
        Sphere::new(0.7).mesh().ico(4).unwrap(),
        StandardMaterial {
            base_color: Color::WHITE,
            emissive: LinearRgba::rgb(2.0, 1.0, 0.5),
            ..lambert()
        },
        Transform::default(),
    );
    let image = render(&mut t.app, t.camera, 16).unwrap();
    let y_emitted = luminance(Vec3::new(2.0, 1.0, 0.5));
    assert!(y_emitted > cap);
    let mut capped = 0;
    for (i, l) in image.radiance.iter().enumerate() {
        assert!(luminance(*l) <= cap * (1.0 + 1e-5), "pixel {i}: {l}");
        assert!(image.luminance_second_moment[i] <= cap * cap * (1.0 + 1e-4));
        if (luminance(*l) - cap).abs() < 1e-4 {
            capped += 1;
        }
    }
    assert!(
        capped > 20,
        "the sphere's pixels should sit at the cap: {capped}"
    );
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .firefly_clamp = 0.0;
    let image = render(&mut t.app, t.camera, 4).unwrap();
    assert!(
        image
            .radiance
            .iter()
            .any(|l| luminance(*l) > y_emitted * 0.99)
    );
}

/// Veach's scene (`scenes::VeachMis`): on each plate and under each light (16 screen regions),
/// the variance of MIS is at most that of the better of light sampling and BSDF sampling, up to
/// Veach's bound for one sample per strategy, V ≤ min V_i + μ²/2 (Veach 1997, theorem 9.2),
/// and the three agree on the mean within 4σ. Direct light only, as in Veach's figure.
#[test]
fn mis_variance_is_at_most_the_better_strategy_in_every_region() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(96, 64);
    let mut t = test_app(
        size,
        VeachMis::CAMERA,
        VeachMis::TARGET,
        PathTracer {
            max_bounces: 1,
            ..default()
        },
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(VeachMis::projection());
    let plates = spawn_in(t.app.world_mut(), VeachMis::spawn)[..4].to_vec();
    t.app.update();

    // Which plate each pixel's centre sees.
    let rays: Vec<(Vec3, Vec3, f32)> = (0..size.x * size.y)
        .map(|i| {
            let p = Vec2::new((i % size.x) as f32 + 0.5, (i / size.x) as f32 + 0.5);
            let world = t.app.world();
            let camera = world.get::<Camera>(t.camera).unwrap();
            let transform = world.get::<GlobalTransform>(t.camera).unwrap();
            let ray = camera.viewport_to_world(transform, p).unwrap();
            (ray.origin, *ray.direction, 1e30)
        })
        .collect();
    let hits = cast_rays(&mut t.app, &rays).unwrap();
    let region = |i: usize| -> Option<usize> {
        let plate = plates
            .iter()
            .position(|&e| hits[i].is_some_and(|h| h.entity == e))?;
        let quarter = (i as u32 % size.x) * 4 / size.x;
        Some(plate * 4 + quarter as usize)
    };

    let mut variances = Vec::new();
    let mut means = Vec::new();
    let mut bounds = Vec::new();
    for strategy in [
        LightSampling::Lights,
        LightSampling::Bsdf,
        LightSampling::Mis,
    ] {
        let image = render_with(&mut t, strategy, 256);
        assert_finite(image.radiance.iter().copied(), "Veach");
        let mut variance = [0f64; 16];
        let mut mean = [0f64; 16];
        let mut mean_squared = [0f64; 16];
        for i in 0..image.radiance.len() {
            if let Some(r) = region(i) {
                let y = luminance(image.radiance[i]) as f64;
                variance[r] += image.luminance_variance(i) as f64;
                mean[r] += y;
                mean_squared[r] += y * y;
            }
        }
        variances.push(variance);
        means.push(mean);
        bounds.push(mean_squared);
    }
    let samples = 256.0;
    for r in 0..16 {
        let (lights, bsdf, mis) = (variances[0][r], variances[1][r], variances[2][r]);
        println!(
            "plate {} light {}: variance lights {lights:.3e}, BSDF {bsdf:.3e}, MIS {mis:.3e}; means {:.3} {:.3} {:.3}",
            r / 4,
            r % 4,
            means[0][r],
            means[1][r],
            means[2][r]
        );
        let veach = 0.5 * bounds[2][r];
        assert!(
            mis <= lights.min(bsdf) + veach,
            "region {r}: MIS {mis} vs lights {lights}, BSDF {bsdf} (+ {veach})"
        );
        for s in 0..2 {
            let sigma = ((variances[s][r] + mis) / samples).sqrt();
            assert!(
                (means[s][r] - means[2][r]).abs() <= 4.0 * sigma,
                "region {r}: mean {} vs MIS {} (σ = {sigma})",
                means[s][r],
                means[2][r]
            );
        }
    }
}

/// A `PointLight` with a radius and a `SunDisc` are found by BSDF rays as well as by light
/// sampling: over a glossy plane, BSDF sampling alone, light sampling alone and MIS agree on
/// the mean within 4σ, and MIS is less noisy than BSDF sampling alone.
#[test]
fn sphere_lights_and_sun_discs_are_found_by_both_strategies() {
    assert_strategies_agree_over_a_glossy_plane("sphere lights", |world| {
        world.spawn((
            PointLight {
                intensity: 4.0 * std::f32::consts::PI * 3.0,
                radius: 0.4,
                range: 100.0,
                ..default()
            },
            Transform::from_xyz(0.4, 1.2, -0.3),
        ));
        world.spawn((
            DirectionalLight {
                illuminance: 2.0,
                ..default()
            },
            SunDisc {
                angular_diameter: 0.3,
            },
            Transform::default().looking_to(Vec3::new(0.3, -1.0, 0.2), Vec3::Y),
        ));
    });
}

/// A `RectLight` mirrored in a glossy plane, where its MIS weights meet a lobe much narrower
/// than the Lambert test's: tilted, stretched by its scale, and seen in the camera's reflection,
/// every strategy still agrees with the others.
#[test]
fn rect_lights_are_found_by_both_strategies_over_a_glossy_plane() {
    assert_strategies_agree_over_a_glossy_plane("rect light", |world| {
        // Local −Z, the emitting side, turned down and then tilted towards the camera's view.
        let down =
            Quat::from_rotation_z(0.35) * Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
        world.spawn((
            bevy::light::RectLight {
                intensity: 6.0,
                width: 0.6,
                height: 0.4,
                range: 100.0,
                ..default()
            },
            Transform::from_xyz(-0.3, 1.1, 0.25)
                .with_rotation(down)
                .with_scale(Vec3::new(1.5, 1.0, 1.0)),
        ));
    });
}

/// A glossy metal plane (perceptual roughness 0.4), where BSDF sampling finds a light often
/// enough to be measured, lit by what `spawn` adds: BSDF sampling alone, light sampling alone
/// and MIS agree on the mean within 4σ, and MIS is less noisy than BSDF sampling alone.
fn assert_strategies_agree_over_a_glossy_plane(what: &str, spawn: impl FnOnce(&mut World)) {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(24, 24);
    let projection = Projection::Perspective(PerspectiveProjection {
        fov: 0.9,
        near: 0.01,
        ..default()
    });
    let mut t = plane_scene(size, projection, 3.0, 0.5);
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(20.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.5, 0.5, 0.5),
            perceptual_roughness: 0.4,
            metallic: 1.0,
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.001, 0.0),
    );
    spawn(t.app.world_mut());
    let mut results = Vec::new();
    for strategy in [
        LightSampling::Bsdf,
        LightSampling::Lights,
        LightSampling::Mis,
    ] {
        let image = render_with(&mut t, strategy, 256);
        assert_finite(image.radiance.iter().copied(), what);
        results.push((strategy, image.mean_luminance()));
    }
    let (mis_mean, mis_sigma) = results[2].1;
    assert!(mis_mean > 0.0, "{what}: nothing lit");
    for &(strategy, (mean, sigma)) in &results[..2] {
        let tolerance = 4.0 * (sigma * sigma + mis_sigma * mis_sigma).sqrt();
        assert!(
            (mean - mis_mean).abs() <= tolerance,
            "{what}, {strategy:?}: {mean} vs MIS {mis_mean} (±{tolerance})"
        );
    }
    assert!(
        mis_sigma < results[0].1.1,
        "{what}: MIS σ {mis_sigma} vs BSDF σ {}",
        results[0].1.1
    );
}
