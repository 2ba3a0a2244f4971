//! The Cornell box, built in code from the published measurements, path traced in a window.
//!
//! Space toggles raster ⇄ path traced, R restarts accumulation. The window title shows the
//! mode and the samples per pixel so far.
//!
//! `--screenshot FILE --samples N` saves the window once N samples have accumulated, then exits.

use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::window::WindowResolution;
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::CornellBox;

/// Lights that exist only to make the raster view resemble the traced one.
#[derive(Component)]
struct RasterStandIn;

#[derive(Resource, Default)]
struct ScreenshotRequest {
    path: Option<String>,
    samples: u32,
    taken: bool,
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut request = ScreenshotRequest { samples: 256, ..default() };
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--screenshot" => request.path = args.next(),
            "--samples" => request.samples = args.next().and_then(|s| s.parse().ok()).unwrap_or(256),
            other => {
                eprintln!("unknown argument {other}; use --screenshot FILE --samples N");
                std::process::exit(2);
            }
        }
    }
    App::new()
        .add_plugins((
            DefaultPlugins.set(WindowPlugin {
                primary_window: Some(Window {
                    title: "Cornell box".into(),
                    resolution: WindowResolution::new(512, 512),
                    ..default()
                }),
                ..default()
            }),
            PathTracerPlugin,
        ))
        .insert_resource(ClearColor(Color::BLACK))
        .insert_resource(request)
        .add_systems(Startup, setup)
        .add_systems(Update, (toggle, show_samples, screenshot_when_done))
        .run();
}

fn setup(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    request: Res<ScreenshotRequest>,
) {
    CornellBox::spawn(&mut commands, &mut meshes, &mut materials);
    commands.spawn((
        Camera3d::default(),
        CornellBox::camera_transform(),
        CornellBox::projection(),
        // The box's light is a few nits: an exposure of 1 shows it as the measured data intends.
        bevy::camera::Exposure { ev100: (1.0f32 / 1.2).log2() },
        Msaa::Off,
        PathTracer { max_samples: request.samples.max(1), ..default() },
    ));
    // Raster has no area lights: a point light where the ceiling light hangs stands in for it,
    // shown only while the view is raster (the path tracer traces the real emitter).
    commands.spawn((
        RasterStandIn,
        Visibility::Hidden,
        PointLight {
            color: Color::linear_rgb(1.0, 0.6, 0.15),
            intensity: 2.0,
            shadow_maps_enabled: true,
            ..default()
        },
        Transform::from_xyz(0.278, 0.5, 0.28),
    ));
}

fn toggle(
    keys: Res<ButtonInput<KeyCode>>,
    mut tracers: Query<&mut PathTracer>,
    mut stand_ins: Query<&mut Visibility, With<RasterStandIn>>,
) {
    for mut tracer in &mut tracers {
        if keys.just_pressed(KeyCode::Space) {
            tracer.enabled = !tracer.enabled;
        }
        if keys.just_pressed(KeyCode::KeyR) {
            tracer.reset = true;
        }
        let wanted = if tracer.enabled { Visibility::Hidden } else { Visibility::Visible };
        for mut visibility in &mut stand_ins {
            visibility.set_if_neq(wanted);
        }
    }
}

fn show_samples(cameras: Query<(&PathTracer, &PathTracerStats)>, mut windows: Query<&mut Window>) {
    let (Ok((tracer, stats)), Ok(mut window)) = (cameras.single(), windows.single_mut()) else {
        return;
    };
    let title = if tracer.enabled {
        format!("Cornell box: path traced, {} spp (Space: raster)", stats.samples)
    } else {
        "Cornell box: raster (Space: path traced)".to_string()
    };
    if window.title != title {
        window.title = title;
    }
}

fn screenshot_when_done(
    mut commands: Commands,
    mut request: ResMut<ScreenshotRequest>,
    cameras: Query<&PathTracerStats>,
    mut frames_since: Local<u32>,
    mut exit: MessageWriter<AppExit>,
) {
    let Some(path) = request.path.clone() else {
        return;
    };
    if request.taken {
        // Give the capture a few frames to be read back and written.
        *frames_since += 1;
        if *frames_since > 10 {
            exit.write(AppExit::Success);
        }
        return;
    }
    if cameras.single().is_ok_and(|s| s.converged) {
        commands.spawn(Screenshot::primary_window()).observe(save_to_disk(path));
        request.taken = true;
    }
}
