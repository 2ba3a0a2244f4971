//! Writes one of the built-in demo scenes to a binary glTF with its camera
//! (`bevy_path_tracer::export`), so the Mitsuba 3 reference tool can render the same input.
//!
//! `cargo run --release --example export -- --scene cornell-box --out cornell_box.glb`
//!
//! Scenes: cornell-box, materials, veach-mis, glass, outdoor. What glTF cannot carry (area
//! lights' radii, the sky, exposure) is listed as it is left out.

// Only the scenes are used here; the windowed demo's app is not.
#[allow(dead_code)]
mod support;

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy_path_tracer::export::export_glb;
use bevy_path_tracer::offline::{headless_app, image_target};
use bevy_path_tracer::prelude::*;
use support::scenes::{DemoScene, spawn_scene};

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut scene, mut out) = (None, None);
    while let Some(arg) = args.next() {
        let value = args.next();
        match (arg.as_str(), value) {
            ("--scene", Some(v)) => scene = Some(v),
            ("--out", Some(v)) => out = Some(v),
            (other, _) => {
                eprintln!("export: unknown or incomplete option {other}");
                std::process::exit(2);
            }
        }
    }
    let names = ["cornell-box", "materials", "veach-mis", "glass", "outdoor"];
    let Some(index) = scene
        .as_deref()
        .and_then(|s| names.iter().position(|n| *n == s))
    else {
        eprintln!("export: --scene takes one of {}", names.join(", "));
        std::process::exit(2);
    };
    let Some(out) = out else {
        eprintln!("export: --out FILE.glb is required");
        std::process::exit(2);
    };
    let scene = DemoScene::ALL[index];

    let mut app = headless_app();
    let target = image_target(&mut app, scene.resolution());
    let world = app.world_mut();
    let view = world.resource_scope(|world, mut meshes: Mut<Assets<Mesh>>| {
        world.resource_scope(|world, mut materials: Mut<Assets<StandardMaterial>>| {
            world.resource_scope(|world, mut images: Mut<Assets<Image>>| {
                let mut queue = bevy::ecs::world::CommandQueue::default();
                let mut commands = Commands::new(&mut queue, world);
                let view = spawn_scene(
                    scene,
                    &mut commands,
                    &mut meshes,
                    &mut materials,
                    &mut images,
                );
                queue.apply(world);
                view
            })
        })
    });
    if view.environment.is_some() {
        eprintln!("export: left out the sky (glTF has no environment light)");
    }
    app.world_mut().spawn((
        Camera3d::default(),
        RenderTarget::Image(target.into()),
        view.transform,
        view.projection,
        PathTracer::default(),
    ));
    // Transforms propagate and the camera learns its target's size.
    app.update();
    app.update();
    match export_glb(app.world_mut(), out.as_ref()) {
        Ok(report) => {
            for line in &report.skipped {
                eprintln!("export: left out {line}");
            }
            println!(
                "export: {out}: {} meshes, {} materials, {} lights, camera: {}",
                report.meshes, report.materials, report.lights, report.camera
            );
        }
        Err(e) => {
            eprintln!("export: {out}: {e}");
            std::process::exit(1);
        }
    }
}
