//! Environments: importance sampled by luminance, and unbiased whichever strategy finds them.

use crate::common::{
    GPU, assert_finite, beach_hdr, lambert, render_with, settled_raster, spawn_mesh, test_app,
};
use bevy::asset::RenderAssetUsages;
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
            ..lambert()
        },
        Transform::default(),
    );
    for strategy in [
        LightSampling::Mis,
        LightSampling::Lights,
        LightSampling::Bsdf,
    ] {
        let image = render_with(&mut t, strategy, 32);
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
    let hdr = beach_hdr();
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
            ..lambert()
        },
        Transform::default(),
    );
    let mut results = Vec::new();
    for strategy in [
        LightSampling::Bsdf,
        LightSampling::Lights,
        LightSampling::Mis,
    ] {
        let image = render_with(&mut t, strategy, 128);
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

/// A Bevy `Skybox` cubemap is traced as raster shows it: a cube with a different colour on each
/// face, rotated, looks the same through both renderers, face for face (the cube's left-handed
/// convention and the rotation both included). Only pixels on the seams may differ: raster blends
/// them bilinearly, the tracer averages its jittered samples across them.
#[test]
fn skybox_cubemap_matches_raster_face_for_face() {
    use bevy::render::render_resource::{
        Extent3d, TextureDimension, TextureFormat, TextureViewDescriptor, TextureViewDimension,
    };
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let faces: [[u8; 3]; 6] = [
        [255, 0, 0],
        [0, 255, 255],
        [0, 255, 0],
        [255, 0, 255],
        [0, 0, 255],
        [255, 255, 0],
    ];
    let n = 64u32;
    let mut data = Vec::new();
    for face in faces {
        for _ in 0..n * n {
            data.extend_from_slice(&[face[0], face[1], face[2], 255]);
        }
    }
    let mut cube = Image::new(
        Extent3d {
            width: n,
            height: n,
            depth_or_array_layers: 6,
        },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::default(),
    );
    cube.texture_view_descriptor = Some(TextureViewDescriptor {
        dimension: Some(TextureViewDimension::Cube),
        ..default()
    });
    let size = UVec2::new(48, 32);
    let tracer = PathTracer {
        max_bounces: 0,
        ..default()
    };
    let mut t = test_app(size, Vec3::ZERO, Vec3::new(0.3, 0.4, -1.0), tracer);
    let handle = t.app.world_mut().resource_mut::<Assets<Image>>().add(cube);
    t.app.world_mut().entity_mut(t.camera).insert((
        bevy::light::Skybox {
            image: Some(handle),
            brightness: 1.0,
            rotation: Quat::from_rotation_y(0.6) * Quat::from_rotation_x(0.2),
        },
        Projection::Perspective(PerspectiveProjection {
            fov: 1.9,
            ..default()
        }),
        bevy::camera::Exposure {
            ev100: (1.0f32 / 1.2).log2(),
        },
    ));

    let raster = settled_raster(&mut t, |p| {
        p.chunks_exact(4)
            .filter(|p| p[0] > 200 || p[1] > 200 || p[2] > 200)
            .count()
            > 100
    });
    let image = render(&mut t.app, t.camera, 4).unwrap();
    let nearest_face = |rgb: [f32; 3]| {
        let mut best = (f32::INFINITY, 0);
        for (i, f) in faces.iter().enumerate() {
            let d: f32 = (0..3).map(|c| (rgb[c] - f[c] as f32 / 255.0).powi(2)).sum();
            if d < best.0 {
                best = (d, i);
            }
        }
        best
    };
    let (mut seams, mut seen) = (0, std::collections::HashSet::new());
    for i in 0..(size.x * size.y) as usize {
        let shown = [raster[4 * i], raster[4 * i + 1], raster[4 * i + 2]].map(|v| v as f32 / 255.0);
        // The traced radiance is linear; raster stored sRGB.
        let traced = image.radiance[i]
            .to_array()
            .map(|v| Color::linear_rgb(v, v, v).to_srgba().red);
        let (traced_distance, traced_face) = nearest_face(traced);
        let (raster_distance, raster_face) = nearest_face(shown);
        if raster_distance > 0.01 || traced_distance > 1e-3 {
            seams += 1;
            continue;
        }
        assert_eq!(
            raster_face, traced_face,
            "pixel {i}: raster face {raster_face}, traced {traced_face}"
        );
        seen.insert(traced_face);
    }
    assert!(
        seen.len() >= 3,
        "the view should span several faces: {seen:?}"
    );
    assert!(
        seams < (size.x * size.y) as usize / 8,
        "{seams} seam pixels"
    );

    // The same cubemap as the source of a `GeneratedEnvironmentMapLight` is traced as the same
    // sky: Bevy's filtered map lives on the GPU only, its source on the CPU.
    let rotation = Quat::from_rotation_y(0.6) * Quat::from_rotation_x(0.2);
    let sky = t
        .app
        .world_mut()
        .entity_mut(t.camera)
        .take::<bevy::light::Skybox>()
        .unwrap();
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(bevy::light::GeneratedEnvironmentMapLight {
            environment_map: sky.image.unwrap(),
            intensity: 1.0,
            rotation,
            ..default()
        });
    let generated = render(&mut t.app, t.camera, 4).unwrap();
    assert_eq!(
        generated.radiance, image.radiance,
        "a generated environment's source is traced unlike the same Skybox"
    );

    // Unless the GPU writes that source (as Bevy's atmosphere does): its CPU pixels are not
    // the sky, and the clear colour stands in, uniform.
    let mut texels: Vec<u8> = Vec::new();
    for face in faces {
        for _ in 0..n * n {
            for c in [face[0], face[1], face[2], 255] {
                texels.extend((c as f32 / 255.0).to_ne_bytes());
            }
        }
    }
    let mut written_cube = Image::new(
        Extent3d {
            width: n,
            height: n,
            depth_or_array_layers: 6,
        },
        TextureDimension::D2,
        texels,
        TextureFormat::Rgba32Float,
        RenderAssetUsages::default(),
    );
    written_cube.texture_view_descriptor = Some(TextureViewDescriptor {
        dimension: Some(TextureViewDimension::Cube),
        ..default()
    });
    written_cube.texture_descriptor.usage |=
        bevy::render::render_resource::TextureUsages::STORAGE_BINDING;
    let written_cube = t
        .app
        .world_mut()
        .resource_mut::<Assets<Image>>()
        .add(written_cube);
    t.app
        .world_mut()
        .get_mut::<bevy::light::GeneratedEnvironmentMapLight>(t.camera)
        .unwrap()
        .environment_map = written_cube;
    let written = render(&mut t.app, t.camera, 4).unwrap();
    assert!(
        written.radiance.iter().all(|&l| l == written.radiance[0]),
        "a GPU-written environment was traced"
    );
}
