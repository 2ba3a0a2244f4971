//! Environments: importance sampled by luminance, and unbiased whichever strategy finds them.

use crate::common::{GPU, assert_finite, spawn_mesh, test_app};
use bevy::asset::RenderAssetUsages;
use bevy::image::{CompressedImageFormats, ImageSampler, ImageType};
use bevy::prelude::*;
use bevy_path_tracer::offline::render;
use bevy_path_tracer::prelude::*;

/// White furnace: a white Lambert sphere under uniform radiance 1 reflects exactly 1 wherever
/// it is seen, with the environment sampled by next-event estimation, MIS and Russian roulette
/// all on. Any energy gained or lost shows as a mean away from 1.
#[test]
fn white_furnace_is_exactly_one_with_mis() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 16,
        russian_roulette_depth: 2,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.0, 2.2),
        Vec3::ZERO,
        tracer,
    );
    t.app.insert_resource(ClearColor(Color::WHITE));
    spawn_mesh(
        &mut t.app,
        Sphere::new(1.0).mesh().ico(8).unwrap(),
        StandardMaterial {
            base_color: Color::WHITE,
            ..default()
        },
        Transform::default(),
    );
    for strategy in [
        LightSampling::Mis,
        LightSampling::Lights,
        LightSampling::Bsdf,
    ] {
        t.app
            .world_mut()
            .get_mut::<PathTracer>(t.camera)
            .unwrap()
            .light_sampling = strategy;
        let image = render(&mut t.app, t.camera, 32).unwrap();
        assert_finite(image.radiance.iter().copied(), "furnace");
        let (mean, sigma) = image.mean_luminance();
        assert!(
            (mean - 1.0).abs() <= 4.0 * sigma + 1e-5,
            "{strategy:?}: {mean} (σ = {sigma})"
        );
    }
}

/// The shared HDR environment (a beach at 1024×512) over a Lambert plane: BSDF sampling alone,
/// environment sampling alone and MIS agree on the mean, and importance sampling by luminance
/// has less variance than cosine sampling.
#[test]
fn hdr_environment_importance_sampling_is_unbiased_and_less_noisy() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/scenes/envmaps/spiaggia_di_mondello_1k.hdr"
    );
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let hdr = Image::from_buffer(
        &bytes,
        ImageType::Extension("hdr"),
        CompressedImageFormats::NONE,
        false,
        ImageSampler::Default,
        RenderAssetUsages::default(),
    )
    .unwrap();
    assert_eq!(hdr.width(), 1024);

    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 1,
        russian_roulette_depth: 0,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 1.0, 0.0),
        Vec3::ZERO,
        tracer,
    );
    let mut camera = t.app.world_mut().entity_mut(t.camera);
    camera.get_mut::<Transform>().unwrap().rotation =
        Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    let handle = t.app.world_mut().resource_mut::<Assets<Image>>().add(hdr);
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(PathTracedEnvironment {
            image: handle,
            intensity: 1.0,
            rotation: Quat::from_rotation_y(0.7),
        });
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(100.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.5, 0.5, 0.5),
            ..default()
        },
        Transform::default(),
    );
    let mut results = Vec::new();
    for strategy in [
        LightSampling::Bsdf,
        LightSampling::Lights,
        LightSampling::Mis,
    ] {
        t.app
            .world_mut()
            .get_mut::<PathTracer>(t.camera)
            .unwrap()
            .light_sampling = strategy;
        let image = render(&mut t.app, t.camera, 128).unwrap();
        assert_finite(image.radiance.iter().copied(), "environment");
        let (mean, sigma) = image.mean_luminance();
        assert!(mean > 0.0);
        results.push((strategy, mean, sigma));
    }
    let (_, reference, reference_sigma) = results[0];
    for &(strategy, mean, sigma) in &results[1..] {
        let tolerance = 4.0 * (sigma * sigma + reference_sigma * reference_sigma).sqrt();
        assert!(
            (mean - reference).abs() <= tolerance,
            "{strategy:?}: {mean} vs BSDF sampling's {reference} (tolerance {tolerance})"
        );
    }
    assert!(
        results[1].2 < results[0].2,
        "importance sampling σ {} ≥ cosine σ {}",
        results[1].2,
        results[0].2
    );
    assert!(
        results[2].2 < results[0].2,
        "MIS σ {} ≥ cosine σ {}",
        results[2].2,
        results[0].2
    );
}
