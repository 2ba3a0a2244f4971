//! What every demo shares: a window with the path tracer's panel, the orbit camera, the built-in
//! scenes, raster stand-ins, and `--screenshot FILE --samples N [--panel]`.

pub mod camera;
pub mod scenes;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::render::render_resource::PipelineCache;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::render::{Render, RenderApp, RenderSystems};
use bevy::window::WindowResolution;
use bevy_egui::{EguiContexts, EguiPrimaryContextPass, egui};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::ui::PathTracerUi;
use camera::{OrbitCamera, OrbitCameraPlugin};
use scenes::{DemoScene, SceneView, spawn_scene};

/// Lights that make the raster view resemble the traced one where raster cannot do what the
/// tracer does (area lights, sky light). Shown only while the view is raster.
#[derive(Component)]
pub struct RasterStandIn;

/// The demo camera.
#[derive(Component)]
pub struct DemoCamera;

/// The scene shown and its raster ambient stand-in for sky light.
#[derive(Resource)]
pub struct Demo {
    pub scene: DemoScene,
    raster_ambient: f32,
    switchable: bool,
    screenshot: Option<String>,
    samples: u32,
    keep_panel: bool,
    /// Start in raster rather than path traced, to compare the two.
    raster: bool,
    taken: bool,
}

/// Parses `--screenshot FILE --samples N --panel --raster --scene NAME` (and nothing else).
fn parse_args(demo: &mut Demo) {
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--screenshot" => demo.screenshot = args.next(),
            "--samples" => {
                demo.samples = args
                    .next()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(demo.samples)
            }
            "--panel" => demo.keep_panel = true,
            "--raster" => demo.raster = true,
            "--scene" if demo.switchable => {
                let name = args.next().unwrap_or_default();
                match DemoScene::ALL
                    .into_iter()
                    .find(|s| s.name().replace(' ', "_").eq_ignore_ascii_case(&name))
                {
                    Some(scene) => demo.scene = scene,
                    None => {
                        eprintln!(
                            "unknown scene {name}; one of {}",
                            DemoScene::ALL
                                .map(|s| s.name().replace(' ', "_"))
                                .join(", ")
                        );
                        std::process::exit(2);
                    }
                }
            }
            other => {
                eprintln!(
                    "unknown argument {other}; use --screenshot FILE --samples N [--panel] [--raster]{}",
                    if demo.switchable {
                        " [--scene NAME]"
                    } else {
                        ""
                    }
                );
                std::process::exit(2);
            }
        }
    }
}

/// A windowed app showing `scene`; with `switchable`, a window lets the user pick any
/// built-in scene.
pub fn app(scene: DemoScene, switchable: bool) -> App {
    let mut demo = Demo {
        scene,
        raster_ambient: 0.0,
        switchable,
        screenshot: None,
        samples: 1024,
        keep_panel: false,
        raster: false,
        taken: false,
    };
    parse_args(&mut demo);
    let size = demo.scene.resolution();
    let title = if switchable {
        "bevy_path_tracer showcase"
    } else {
        demo.scene.name()
    };
    let mut app = App::new();
    app.add_plugins((
        DefaultPlugins.set(WindowPlugin {
            primary_window: Some(Window {
                title: title.into(),
                resolution: WindowResolution::new(size.x, size.y),
                ..default()
            }),
            ..default()
        }),
        PathTracerPlugin,
        PathTracerUiPlugin::default(),
        OrbitCameraPlugin,
    ))
    .insert_resource(demo)
    .insert_resource(GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .add_systems(Startup, setup)
    .add_systems(Update, (sync_stand_ins, screenshot_when_done));
    let ready = PipelinesReady::default();
    app.insert_resource(ready.clone());
    if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
        render_app
            .insert_resource(ready)
            .add_systems(Render, note_pipelines_ready.in_set(RenderSystems::Cleanup));
    }
    if switchable {
        app.add_systems(EguiPrimaryContextPass, scene_picker);
    }
    app
}

fn setup(
    mut commands: Commands,
    mut demo: ResMut<Demo>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
    mut ui: ResMut<PathTracerUi>,
) {
    ui.help = camera::HELP
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    // A screenshot shows the image alone unless the panel is asked for.
    ui.show_panel = demo.screenshot.is_none() || demo.keep_panel;
    let view = spawn_scene(
        demo.scene,
        &mut commands,
        &mut meshes,
        &mut materials,
        &mut images,
    );
    ui.file_stem = demo.scene.name().to_lowercase().replace(' ', "_");
    let mut camera = commands.spawn((
        DemoCamera,
        Camera3d::default(),
        Msaa::Off,
        PathTracer {
            enabled: !demo.raster,
            max_samples: demo.samples.max(1),
            max_bounces: view.max_bounces,
            ..default()
        },
    ));
    apply_view(&mut camera, &view, &mut demo);
}

/// Puts `view` on the demo camera and in the app's resources.
fn apply_view(camera: &mut EntityCommands, view: &SceneView, demo: &mut Demo) {
    demo.raster_ambient = view.raster_ambient;
    let environment = view.environment.clone();
    let clear = view.clear_color;
    camera.insert((
        view.transform,
        view.projection.clone(),
        view.exposure,
        OrbitCamera::looking_at(&view.transform, view.focus),
    ));
    match environment {
        Some(image) => camera.insert(PathTracedEnvironment { image, ..default() }),
        None => camera.remove::<PathTracedEnvironment>(),
    };
    camera.commands().insert_resource(ClearColor(clear));
}

/// Shows the raster stand-ins (and the ambient light standing in for the sky) only while the
/// view is raster.
fn sync_stand_ins(
    demo: Res<Demo>,
    tracers: Query<&PathTracer, With<DemoCamera>>,
    mut stand_ins: Query<&mut Visibility, With<RasterStandIn>>,
    mut ambient: ResMut<GlobalAmbientLight>,
) {
    let Ok(tracer) = tracers.single() else {
        return;
    };
    let wanted = if tracer.enabled {
        Visibility::Hidden
    } else {
        Visibility::Visible
    };
    for mut visibility in &mut stand_ins {
        visibility.set_if_neq(wanted);
    }
    let brightness = if tracer.enabled {
        0.0
    } else {
        demo.raster_ambient
    };
    if ambient.brightness != brightness {
        ambient.brightness = brightness;
    }
}

/// The showcase's scene list: switching despawns the scene's meshes and lights and spawns the
/// next, with its own view.
#[allow(clippy::too_many_arguments)]
/// What a demo scene spawns, and a scene switch despawns.
type SceneEntityFilter = Or<(
    With<Mesh3d>,
    With<PointLight>,
    With<SpotLight>,
    With<RectLight>,
    With<DirectionalLight>,
)>;

// A system's parameters are the resources it touches; bundling them would only hide that.
#[allow(clippy::too_many_arguments)]
fn scene_picker(
    mut contexts: EguiContexts,
    mut commands: Commands,
    mut demo: ResMut<Demo>,
    mut camera: Query<(Entity, &mut PathTracer), With<DemoCamera>>,
    scene_entities: Query<Entity, SceneEntityFilter>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
    mut path_tracer_ui: ResMut<PathTracerUi>,
) -> Result {
    if !path_tracer_ui.show_panel {
        return Ok(());
    }
    let mut chosen = demo.scene;
    egui::Window::new("Scenes")
        .anchor(egui::Align2::RIGHT_TOP, [-12.0, 12.0])
        .resizable(false)
        .show(contexts.ctx_mut()?, |ui| {
            for scene in DemoScene::ALL {
                ui.radio_value(&mut chosen, scene, scene.name());
            }
        });
    if chosen == demo.scene {
        return Ok(());
    }
    for entity in &scene_entities {
        commands.entity(entity).despawn();
    }
    demo.scene = chosen;
    let view = spawn_scene(
        chosen,
        &mut commands,
        &mut meshes,
        &mut materials,
        &mut images,
    );
    path_tracer_ui.file_stem = chosen.name().to_lowercase().replace(' ', "_");
    if let Ok((camera, mut tracer)) = camera.single_mut() {
        tracer.max_bounces = view.max_bounces;
        apply_view(&mut commands.entity(camera), &view, &mut demo);
    }
    Ok(())
}

/// Whether the render world has no pipeline left to compile, so that a raster screenshot is not
/// taken while the meshes' shaders compile, which can take seconds on a CPU adapter.
#[derive(Resource, Clone, Default)]
struct PipelinesReady(Arc<AtomicBool>);

fn note_pipelines_ready(cache: Res<PipelineCache>, ready: Res<PipelinesReady>) {
    ready.0.store(
        cache.waiting_pipelines().next().is_none(),
        Ordering::Relaxed,
    );
}

fn screenshot_when_done(
    mut commands: Commands,
    mut demo: ResMut<Demo>,
    ready: Res<PipelinesReady>,
    cameras: Query<(&PathTracer, Option<&PathTracerStats>), With<DemoCamera>>,
    mut frames_since: Local<u32>,
    mut exit: MessageWriter<AppExit>,
) {
    let Some(path) = demo.screenshot.clone() else {
        return;
    };
    if demo.taken {
        // Give the capture a few frames to be read back and written.
        *frames_since += 1;
        if *frames_since > 10 {
            exit.write(AppExit::Success);
        }
        return;
    }
    let Ok((tracer, stats)) = cameras.single() else {
        return;
    };
    if tracer.enabled {
        // A few frames after convergence, so the panel's text (drawn with --panel) has settled.
        if stats.is_some_and(|s| s.converged) {
            *frames_since += 1;
        }
    } else if ready.0.load(Ordering::Relaxed) {
        // A raster view has nothing to converge: it waits as many frames with every pipeline
        // compiled.
        *frames_since += 1;
    } else {
        // A pipeline queued late (a shadow map's) starts the count again.
        *frames_since = 0;
    }
    if *frames_since > 5 {
        *frames_since = 0;
        commands
            .spawn(Screenshot::primary_window())
            .observe(save_to_disk(path));
        demo.taken = true;
    }
}
