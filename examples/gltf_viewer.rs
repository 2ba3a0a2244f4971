//! Opens any glTF file (`.gltf` or `.glb`) given on the command line or dropped on the window,
//! frames it (or looks through the file's first camera) and path traces it, with the panel.
//!
//! `cargo run --release --example gltf_viewer -- [scene.glb] [--env sky.hdr]`
//!
//! Without `--env` a procedural sky lights the scene. Space toggles raster ⇄ path traced; the
//! panel's Controls section lists the other keys. A file that cannot be opened shows its error
//! in the window.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use bevy::asset::UnapprovedPathMode;
use bevy::camera::Exposure;
use bevy::camera::primitives::Aabb;
use bevy::gltf::Gltf;
use bevy::world_serialization::WorldAssetRoot;
use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::window::{FileDragAndDrop, WindowResolution};
use bevy_egui::{EguiContexts, EguiPrimaryContextPass, egui};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::{
    framing_transform, load_scene, main_scene, scene_load_state, world_bounds,
};
use bevy_path_tracer::ui::PathTracerUi;
use std::path::PathBuf;
use support::camera::{OrbitCamera, OrbitCameraPlugin};

#[derive(Resource, Default)]
struct Viewer {
    path: Option<PathBuf>,
    handle: Option<Handle<Gltf>>,
    root: Option<Entity>,
    /// Frames since the scene was spawned, until it is framed.
    waiting: Option<u32>,
    error: Option<String>,
}

#[derive(Component)]
struct ViewerCamera;

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut file, mut env) = (None, None);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--env" => env = args.next().map(PathBuf::from),
            a if a.starts_with("--") => {
                eprintln!("unknown option {a}; usage: gltf_viewer [scene.gltf|.glb] [--env sky.hdr]");
                std::process::exit(2);
            }
            _ => file = Some(PathBuf::from(arg)),
        }
    }
    App::new()
        .add_plugins((
            DefaultPlugins
                .set(WindowPlugin {
                    primary_window: Some(Window {
                        title: "glTF viewer: drop a .gltf or .glb here".into(),
                        resolution: WindowResolution::new(1024, 640),
                        ..default()
                    }),
                    ..default()
                })
                // The file and its environment may lie anywhere on disk.
                .set(AssetPlugin {
                    unapproved_path_mode: UnapprovedPathMode::Deny,
                    ..default()
                }),
            PathTracerPlugin,
            PathTracerUiPlugin::default(),
            OrbitCameraPlugin,
        ))
        .insert_resource(Viewer {
            path: file,
            ..default()
        })
        .insert_resource(GlobalAmbientLight {
            brightness: 0.0,
            ..default()
        })
        .insert_resource(ClearColor(Color::BLACK))
        .add_systems(Startup, move |commands: Commands,
                                    assets: Res<AssetServer>,
                                    images: ResMut<Assets<Image>>,
                                    ui: ResMut<PathTracerUi>| {
            setup(commands, assets, images, ui, env.clone())
        })
        .add_systems(Update, (drop_files, open_file, spawn_loaded, frame_scene).chain())
        .add_systems(EguiPrimaryContextPass, show_error)
        .run();
}

fn setup(
    mut commands: Commands,
    assets: Res<AssetServer>,
    mut images: ResMut<Assets<Image>>,
    mut ui: ResMut<PathTracerUi>,
    env: Option<PathBuf>,
) {
    ui.help = support::camera::HELP
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .chain([("Drop a file".to_string(), "open it".to_string())])
        .collect();
    ui.file_stem = "gltf_viewer".into();
    let environment = match env {
        Some(path) => {
            let path = std::path::absolute(&path).unwrap_or(path);
            if !path.is_file() {
                error!("--env {}: no such file; using the procedural sky", path.display());
                images.add(support::scenes::sky_image())
            } else {
                assets
                    .load_builder()
                    .override_unapproved()
                    .load(path.to_string_lossy().into_owned())
            }
        }
        None => images.add(support::scenes::sky_image()),
    };
    let transform = Transform::from_xyz(0.0, 1.0, 4.0).looking_at(Vec3::ZERO, Vec3::Y);
    commands.spawn((
        ViewerCamera,
        Camera3d::default(),
        transform,
        OrbitCamera::looking_at(&transform, Vec3::ZERO),
        Exposure::SUNLIGHT,
        Msaa::Off,
        PathTracer::default(),
        PathTracedEnvironment {
            image: environment,
            ..default()
        },
    ));
}

fn drop_files(mut drops: MessageReader<FileDragAndDrop>, mut viewer: ResMut<Viewer>) {
    for drop in drops.read() {
        if let FileDragAndDrop::DroppedFile { path_buf, .. } = drop {
            viewer.path = Some(path_buf.clone());
        }
    }
}

/// Starts loading a newly given file, or records why it cannot be.
fn open_file(assets: Res<AssetServer>, mut viewer: ResMut<Viewer>) {
    let Some(path) = viewer.path.take() else {
        return;
    };
    match load_scene(&assets, &path) {
        Ok(handle) => {
            info!("opening {}", path.display());
            viewer.handle = Some(handle);
            viewer.error = None;
        }
        Err(e) => {
            error!("{e}");
            viewer.error = Some(e.to_string());
        }
    }
}

/// Replaces the shown scene with the loaded one, once it and its textures have loaded.
fn spawn_loaded(
    mut commands: Commands,
    assets: Res<AssetServer>,
    gltfs: Res<Assets<Gltf>>,
    mut viewer: ResMut<Viewer>,
) {
    let Some(handle) = viewer.handle.clone() else {
        return;
    };
    let scene = match scene_load_state(&assets, &handle) {
        Ok(false) => return,
        Ok(true) => gltfs.get(&handle).and_then(main_scene),
        Err(e) => {
            error!("{e}");
            viewer.error = Some(e.to_string());
            viewer.handle = None;
            return;
        }
    };
    viewer.handle = None;
    let Some(scene) = scene else {
        viewer.error = Some("the file has no scene to show".into());
        return;
    };
    if let Some(old) = viewer.root.take() {
        commands.entity(old).despawn();
    }
    viewer.root = Some(commands.spawn(WorldAssetRoot(scene)).id());
    viewer.waiting = Some(0);
}

/// Once the new scene's meshes have bounds: looks through the file's first camera if it has
/// one (switching the file's own cameras off), else frames everything.
fn frame_scene(
    mut viewer: ResMut<Viewer>,
    mut ours: Query<(&mut Transform, &mut Projection, &mut OrbitCamera), With<ViewerCamera>>,
    mut theirs: Query<
        (&mut Camera, &GlobalTransform, &Projection),
        (Without<ViewerCamera>, Without<Camera2d>),
    >,
    meshes: Query<(&Aabb, &GlobalTransform), With<Mesh3d>>,
) {
    let Some(frames) = viewer.waiting.as_mut() else {
        return;
    };
    *frames += 1;
    let Some((min, max)) = world_bounds(meshes.iter()) else {
        if *frames > 120 {
            viewer.waiting = None;
            viewer.error = Some("the scene has no meshes to show".into());
        }
        return;
    };
    viewer.waiting = None;
    let Ok((mut transform, mut projection, mut orbit)) = ours.single_mut() else {
        return;
    };
    let center = (min + max) * 0.5;
    let mut file_camera = None;
    for (mut camera, global, their_projection) in &mut theirs {
        if file_camera.is_none() {
            file_camera = Some((global.compute_transform(), their_projection.clone()));
        }
        camera.is_active = false;
    }
    match file_camera {
        Some((t, p)) => {
            *transform = t;
            *projection = p;
            let focus = t.translation + t.forward() * (center - t.translation).length();
            *orbit = OrbitCamera::looking_at(&t, focus);
        }
        None => {
            let fov = match &*projection {
                Projection::Perspective(p) => p.fov,
                _ => std::f32::consts::FRAC_PI_4,
            };
            *transform = framing_transform(min, max, fov);
            *orbit = OrbitCamera::looking_at(&transform, center);
            if let Projection::Perspective(p) = &mut *projection {
                // Near and far planes that keep the whole scene.
                p.near = ((max - min).length() * 1e-4).max(1e-4);
            }
        }
    }
}

fn show_error(mut contexts: EguiContexts, mut viewer: ResMut<Viewer>) -> Result {
    let Some(message) = viewer.error.clone() else {
        return Ok(());
    };
    let mut open = true;
    egui::Window::new("Cannot open the file")
        .open(&mut open)
        .anchor(egui::Align2::CENTER_CENTER, [0.0, 0.0])
        .show(contexts.ctx_mut()?, |ui| {
            ui.colored_label(egui::Color32::from_rgb(255, 120, 100), message);
            ui.label("Drop another .gltf or .glb on the window.");
        });
    if !open {
        viewer.error = None;
    }
    Ok(())
}
