//! Opens any glTF file (`.gltf` or `.glb`) given on the command line or dropped on the window,
//! frames it (or looks through the file's first camera) and path traces it, with the panel.
//!
//! `cargo run --release --example gltf_viewer -- [scene.glb] [--env sky.hdr]
//! [--screenshot FILE --samples N]`
//!
//! Without `--env` a procedural sky lights the scene. Once a scene has a few samples its
//! exposure is set from the image (X does it again). Space toggles raster ⇄ path traced; the
//! panel's Controls section lists the other keys. A file that cannot be opened shows its error
//! in the window.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use bevy::asset::UnapprovedPathMode;
use bevy::camera::Exposure;
use bevy::camera::primitives::Aabb;
use bevy::gltf::Gltf;
use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::window::{FileDragAndDrop, WindowResolution};
use bevy::world_serialization::WorldAssetRoot;
use bevy_egui::{EguiContexts, EguiPrimaryContextPass, egui};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::{
    load_scene, main_scene, scene_load_state, scene_view, vertex_bounds,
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
    /// `--screenshot FILE`: saved once the image has `samples` samples, or once an error has
    /// been on screen for a moment; then the app exits.
    screenshot: Option<String>,
    samples: u32,
    /// Set the exposure from the image once a newly framed scene has a few samples.
    expose: bool,
}

#[derive(Component)]
struct ViewerCamera;

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut file, mut env) = (None, None);
    let (mut screenshot, mut samples) = (None, 4096u32);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--env" => env = args.next().map(PathBuf::from),
            "--screenshot" => screenshot = args.next(),
            "--samples" => samples = args.next().and_then(|s| s.parse().ok()).unwrap_or(samples),
            a if a.starts_with("--") => {
                eprintln!(
                    "unknown option {a}; usage: gltf_viewer [scene.gltf|.glb] [--env sky.hdr]"
                );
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
                // The file, the textures it refers to and the environment may lie anywhere on
                // disk. (With `Deny`, Bevy 0.19's glTF loader panics on a texture outside the
                // asset folder, since its own requests for them are not exempt.)
                .set(AssetPlugin {
                    unapproved_path_mode: UnapprovedPathMode::Allow,
                    ..default()
                }),
            PathTracerPlugin,
            PathTracerUiPlugin::default(),
            OrbitCameraPlugin,
        ))
        .insert_resource(Viewer {
            path: file,
            screenshot,
            samples,
            ..default()
        })
        .insert_resource(GlobalAmbientLight {
            brightness: 0.0,
            ..default()
        })
        .insert_resource(ClearColor(Color::BLACK))
        .add_systems(
            Startup,
            move |commands: Commands,
                  assets: Res<AssetServer>,
                  images: ResMut<Assets<Image>>,
                  ui: ResMut<PathTracerUi>,
                  viewer: Res<Viewer>| {
                setup(commands, assets, images, ui, viewer, env.clone())
            },
        )
        .add_systems(
            Update,
            (
                drop_files,
                open_file,
                spawn_loaded,
                frame_scene,
                expose_once,
                screenshot_when_done,
            )
                .chain(),
        )
        .add_systems(EguiPrimaryContextPass, show_error)
        .run();
}

fn setup(
    mut commands: Commands,
    assets: Res<AssetServer>,
    mut images: ResMut<Assets<Image>>,
    mut ui: ResMut<PathTracerUi>,
    viewer: Res<Viewer>,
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
                error!(
                    "--env {}: no such file; using the procedural sky",
                    path.display()
                );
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
        PathTracer {
            max_samples: viewer.samples.max(1),
            ..default()
        },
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
/// one (switching the file's own cameras off), else frames the scene as `render` does
/// (`scene_file::fallback_camera`: from the front, the bounding box filling the view).
fn frame_scene(world: &mut World) {
    let (Some(root), Some(frames)) = ({
        let v = world.resource::<Viewer>();
        (v.root, v.waiting)
    }) else {
        return;
    };
    let loaded = world
        .query_filtered::<(), (With<Mesh3d>, With<Aabb>)>()
        .iter(world)
        .next()
        .is_some();
    if !loaded {
        let mut viewer = world.resource_mut::<Viewer>();
        viewer.waiting = Some(frames + 1);
        if frames > 120 {
            viewer.waiting = None;
            viewer.error = Some("the scene has no meshes to show".into());
        }
        return;
    }
    {
        let mut viewer = world.resource_mut::<Viewer>();
        viewer.waiting = None;
        viewer.expose = true;
    }
    let aspect = world
        .query::<&Window>()
        .iter(world)
        .next()
        .map_or(1.6, |w| w.width() / w.height().max(1.0));
    let bounds = vertex_bounds(world, root);
    let view = scene_view(world, root, None, aspect);
    let Ok((transform, projection, _)) = view else {
        world.resource_mut::<Viewer>().error = view.err();
        return;
    };
    let centre = bounds.map_or(Vec3::ZERO, |(lo, hi)| (lo + hi) * 0.5);
    let focus =
        transform.translation + transform.forward() * (centre - transform.translation).length();
    let mut ours = world.query_filtered::<Entity, With<ViewerCamera>>();
    if let Some(camera) = ours.iter(world).next() {
        world.entity_mut(camera).insert((
            transform,
            projection,
            OrbitCamera::looking_at(&transform, focus),
        ));
    }
}

fn show_error(mut contexts: EguiContexts, mut viewer: ResMut<Viewer>) -> Result {
    let Some(message) = viewer.error.clone() else {
        return Ok(());
    };
    let mut open = true;
    egui::Window::new("Cannot open the file")
        .open(&mut open)
        .default_width(420.0)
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

/// A scene's brightness is unknown until it is traced (a sunlit yard or a box lit by a few
/// nits): expose the first image for middle grey, once, after a few samples.
fn expose_once(
    mut viewer: ResMut<Viewer>,
    stats: Query<&PathTracerStats, With<ViewerCamera>>,
    mut actions: MessageWriter<PathTracerAction>,
) {
    if viewer.expose && stats.single().is_ok_and(|s| s.samples >= 4) {
        viewer.expose = false;
        actions.write(PathTracerAction::AutoExposure);
    }
}

fn screenshot_when_done(
    mut commands: Commands,
    viewer: Res<Viewer>,
    stats: Query<&PathTracerStats, With<ViewerCamera>>,
    mut frames: Local<u32>,
    mut exit: MessageWriter<AppExit>,
) {
    let Some(path) = viewer.screenshot.clone() else {
        return;
    };
    let done = stats.single().is_ok_and(|s| s.converged) || viewer.error.is_some();
    if done || *frames > 0 {
        *frames += 1;
    }
    // Frames for the window's pipelines and the panel (or the error) to settle, then a few for
    // the capture.
    if *frames == 60 {
        commands
            .spawn(bevy::render::view::screenshot::Screenshot::primary_window())
            .observe(bevy::render::view::screenshot::save_to_disk(path));
    }
    if *frames > 70 {
        exit.write(AppExit::Success);
    }
}
