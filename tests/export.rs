//! The in-code scenes reach the reference renderer through `export::export_glb`: the measured
//! Cornell box exports to a file that Bevy's glTF loader reads back as the same scene (same
//! materials, same image), and the tracer's render of the scene built in code agrees with
//! Mitsuba 3's render of the exported file (`tests/fixtures/reference/measured_cornell_box*`).

use crate::common::{GPU, test_app};
use crate::reference::{reference, rel_mse};
use bevy::prelude::*;
use bevy_path_tracer::export::export_glb;
use bevy_path_tracer::offline::{gltf_camera, headless_app, luminance, render, spawn_gltf};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::CameraSource;
use bevy_path_tracer::scenes::CornellBox;
use std::path::Path;

const FIXTURE: &str = "tests/fixtures/reference/measured_cornell_box.glb";

/// The in-code Cornell box with its published camera, black background, depth 8.
fn in_code_box(size: UVec2) -> crate::common::TestApp {
    let t_eye = CornellBox::camera_transform();
    let tracer = PathTracer {
        max_bounces: 8,
        max_samples: 0,
        ..default()
    };
    let mut t = test_app(
        size,
        t_eye.translation,
        t_eye.translation + t_eye.forward().as_vec3(),
        tracer,
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(CornellBox::projection());
    CornellBox::spawn_in(t.app.world_mut());
    t.app.update();
    t.app.update();
    t
}

fn materials_of(world: &mut World) -> Vec<StandardMaterial> {
    let mut q = world.query::<(Entity, &MeshMaterial3d<StandardMaterial>)>();
    let mut ids: Vec<_> = q.iter(world).map(|(e, m)| (e, m.id())).collect();
    ids.sort_by_key(|(e, _)| *e);
    let assets = world.resource::<Assets<StandardMaterial>>();
    ids.iter()
        .map(|(_, id)| assets.get(*id).unwrap().clone())
        .collect()
}

#[test]
fn measured_cornell_box_exports_to_gltf_that_loads_back_as_the_same_scene() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::splat(32);
    let mut t = in_code_box(size);
    let path = std::env::temp_dir().join(format!("bpt_export_{}.glb", std::process::id()));
    let report = export_glb(t.app.world_mut(), &path).unwrap();
    assert_eq!(
        (report.meshes, report.lights, report.camera),
        (8, 0, true),
        "{report:?}"
    );
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);
    // The committed fixture (what Mitsuba rendered) is this code's export of this scene.
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(FIXTURE).unwrap(),
        "{FIXTURE} is stale: regenerate it with `cargo run --release --example export -- --scene cornell-box --out {FIXTURE}` and its reference (tools/reference/README.md)"
    );

    let mut app = headless_app();
    app.insert_resource(bevy::light::GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .insert_resource(ClearColor(Color::BLACK));
    let root = spawn_gltf(&mut app, &path).unwrap();
    let tracer = PathTracer {
        max_bounces: 8,
        max_samples: 0,
        ..default()
    };
    let (camera, _, source) = gltf_camera(&mut app, root, None, size, tracer).unwrap();
    assert_eq!(source, CameraSource::File(0));
    std::fs::remove_file(&path).ok();

    // Same materials as far as the tracer reads them.
    let (ours, loaded) = (
        materials_of(t.app.world_mut()),
        materials_of(app.world_mut()),
    );
    assert_eq!(ours.len(), loaded.len());
    let mut key = |m: &StandardMaterial| {
        let b = m.base_color.to_linear();
        (
            [b.red, b.green, b.blue].map(|v| (v * 1e5).round() as i64),
            [m.emissive.red, m.emissive.green, m.emissive.blue].map(|v| (v * 1e4).round() as i64),
            (m.reflectance * 1e5).round() as i64,
            (m.perceptual_roughness * 1e5).round() as i64,
            (m.metallic * 1e5).round() as i64,
            format!("{:?}", m.cull_mode),
        )
    };
    let mut a: Vec<_> = ours.iter().map(&mut key).collect();
    let mut b: Vec<_> = loaded.iter().map(&mut key).collect();
    a.sort();
    b.sort();
    assert_eq!(a, b, "materials differ after the round trip");

    // Same image: both renders estimate one image, so their difference is noise alone.
    let x = render(&mut t.app, t.camera, 64).unwrap();
    let y = render(&mut app, camera, 64).unwrap();
    let n = x.radiance.len();
    let (mut diff, mut var) = (0.0f64, 0.0f64);
    for p in 0..n {
        diff += (luminance(x.radiance[p]) - luminance(y.radiance[p])) as f64;
        var += (x.luminance_variance(p) / x.samples as f32
            + y.luminance_variance(p) / y.samples as f32) as f64;
    }
    let (diff, sigma) = (diff / n as f64, var.sqrt() / n as f64);
    assert!(
        diff.abs() <= 4.0 * sigma,
        "mean luminance differs by {diff:.3e} (σ {sigma:.2e})"
    );
}

#[test]
fn in_code_cornell_box_agrees_with_mitsuba_on_its_exported_file() {
    assert!(Path::new(FIXTURE).exists());
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (size, reference, reference_var) = reference("measured_cornell_box_64");
    let mut t = in_code_box(size);
    let image = render(&mut t.app, t.camera, 256).unwrap();
    let (measured, predicted, spread) = rel_mse(&image, &reference, &reference_var);
    let bound = predicted + 4.0 * spread;
    assert!(
        measured <= bound,
        "relMSE {measured:.3e} exceeds the {bound:.3e} the variances allow (expected {predicted:.3e})"
    );
    let n = reference.len() as f64;
    let ours = image
        .radiance
        .iter()
        .map(|c| luminance(*c) as f64)
        .sum::<f64>()
        / n;
    let theirs = reference.iter().map(|&r| r as f64).sum::<f64>() / n;
    let sigma = (0..reference.len())
        .map(|p| {
            image.luminance_variance(p) as f64 / image.samples as f64 + reference_var[p] as f64
        })
        .sum::<f64>()
        .sqrt()
        / n;
    assert!(
        (ours - theirs).abs() <= 4.0 * sigma,
        "mean luminance {ours:.5} against Mitsuba's {theirs:.5} (σ {sigma:.2e})"
    );
}
