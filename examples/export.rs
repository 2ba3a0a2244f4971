//! Writes one of the built-in demo scenes to a binary glTF with its camera
//! (`bevy_path_tracer::export`), so the Mitsuba 3 reference tool can render the same input.
//!
//! `cargo run --release --example export -- --scene cornell-box --out cornell_box.glb`
//! `cargo run --release --example export -- --gltf FILE.glb [--size 64x64] --out out.glb`
//!
//! `--gltf` writes a glTF file back out as the crate loads it, with the camera `render` would
//! use (its first camera, or the fallback for `--size`'s aspect). The copy holds what Bevy
//! generated on loading, such as MikkTSpace tangents for normal-mapped meshes that have none, so
//! the reference tool can render exactly what the tracer sees.
//!
//! Scenes: cornell-box, materials, veach-mis, glass, outdoor, and veach-mis-sphere-lights (Veach's
//! scene with Bevy sphere lights in place of its emissive spheres). The file holds what the path
//! tracer sees: the raster stand-ins of area lights are left out. What glTF cannot carry (sun
//! discs, the sky, exposure) is listed as it is left out.

// Only the scenes are used here; the windowed demo's app is not.
#[allow(dead_code)]
mod support;

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy_path_tracer::export::export_glb;
use bevy_path_tracer::offline::{gltf_camera, headless_app, image_target, spawn_gltf};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::VeachMis;
use support::RasterStandIn;
use support::scenes::{DemoScene, spawn_scene};

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut scene, mut out, mut gltf, mut size) = (None, None, None, UVec2::splat(64));
    while let Some(arg) = args.next() {
        let value = args.next();
        match (arg.as_str(), value) {
            ("--scene", Some(v)) => scene = Some(v),
            ("--out", Some(v)) => out = Some(v),
            ("--gltf", Some(v)) => gltf = Some(v),
            ("--size", Some(v)) => {
                let parsed = v
                    .split_once('x')
                    .and_then(|(w, h)| Some(UVec2::new(w.parse().ok()?, h.parse().ok()?)))
                    .filter(|s| s.x > 0 && s.y > 0);
                let Some(parsed) = parsed else {
                    eprintln!("export: --size takes WxH, both above 0, not {v}");
                    std::process::exit(2);
                };
                size = parsed;
            }
            (other, _) => {
                eprintln!("export: unknown or incomplete option {other}");
                std::process::exit(2);
            }
        }
    }
    let Some(out) = out else {
        eprintln!("export: --out FILE.glb is required");
        std::process::exit(2);
    };
    if let Some(file) = gltf {
        let mut app = headless_app();
        let root = match spawn_gltf(&mut app, std::path::Path::new(&file)) {
            Ok(root) => root,
            Err(e) => {
                eprintln!("export: {e}");
                std::process::exit(1);
            }
        };
        if let Err(e) = gltf_camera(&mut app, root, None, size, PathTracer::default()) {
            eprintln!("export: {file}: {e}");
            std::process::exit(1);
        }
        write(app, &out);
        return;
    }
    let names = [
        "cornell-box",
        "materials",
        "veach-mis",
        "glass",
        "outdoor",
        "lights",
        "veach-mis-sphere-lights",
    ];
    let Some(index) = scene
        .as_deref()
        .and_then(|s| names.iter().position(|n| *n == s))
    else {
        eprintln!("export: --scene takes one of {}", names.join(", "));
        std::process::exit(2);
    };
    // The last name is the variant of Veach's scene; the others are the demo scenes in order.
    let sphere_lights = index == DemoScene::ALL.len();
    let scene = DemoScene::ALL
        .get(index)
        .copied()
        .unwrap_or(DemoScene::VeachMis);

    let mut app = headless_app();
    let target = image_target(&mut app, scene.resolution());
    let world = app.world_mut();
    let view = world.resource_scope(|world, mut meshes: Mut<Assets<Mesh>>| {
        world.resource_scope(|world, mut materials: Mut<Assets<StandardMaterial>>| {
            world.resource_scope(|world, mut images: Mut<Assets<Image>>| {
                let mut queue = bevy::ecs::world::CommandQueue::default();
                let mut commands = Commands::new(&mut queue, world);
                let view = if sphere_lights {
                    VeachMis::spawn_with_sphere_lights(&mut commands, &mut meshes, &mut materials);
                    (VeachMis::camera_transform(), VeachMis::projection(), false)
                } else {
                    let view = spawn_scene(
                        scene,
                        &mut commands,
                        &mut meshes,
                        &mut materials,
                        &mut images,
                    );
                    (view.transform, view.projection, view.environment.is_some())
                };
                queue.apply(world);
                view
            })
        })
    });
    let (transform, projection, sky) = view;
    if sky {
        eprintln!("export: left out the sky (glTF has no environment light)");
    }
    // The path-traced view hides the stand-ins; so does the file.
    let mut stand_ins = app
        .world_mut()
        .query_filtered::<Entity, With<RasterStandIn>>();
    let stand_ins: Vec<Entity> = stand_ins.iter(app.world()).collect();
    for entity in stand_ins {
        app.world_mut()
            .entity_mut(entity)
            .insert(Visibility::Hidden);
    }
    app.world_mut().spawn((
        Camera3d::default(),
        RenderTarget::Image(target.into()),
        transform,
        projection,
        PathTracer::default(),
    ));
    write(app, &out);
}

/// Writes the app's scene and camera to `out`, or exits with the reason it cannot.
fn write(mut app: App, out: &str) {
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
