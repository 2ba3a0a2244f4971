//! The Cornell box, built in code from the published measurements, path traced in a window.
//!
//! Space toggles raster ⇄ path traced, R restarts accumulation; the window title shows the
//! samples per pixel so far. `--screenshot FILE --samples N` saves the window once N samples
//! have accumulated, then exits.

#[path = "support/mod.rs"]
mod support;

use bevy::prelude::*;
use bevy::window::WindowResolution;
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::CornellBox;
use support::{DemoPlugin, RasterStandIn};

fn main() {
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
            DemoPlugin {
                title: "Cornell box",
            },
        ))
        .insert_resource(ClearColor(Color::BLACK))
        .insert_resource(bevy::light::GlobalAmbientLight {
            brightness: 0.0,
            ..default()
        })
        .add_systems(Startup, setup)
        .run();
}

fn setup(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    CornellBox::spawn(&mut commands, &mut meshes, &mut materials);
    commands.spawn((
        Camera3d::default(),
        CornellBox::camera_transform(),
        CornellBox::projection(),
        // The box's light is a few nits: an exposure of 1 shows it as the measured data intends.
        bevy::camera::Exposure {
            ev100: (1.0f32 / 1.2).log2(),
        },
        Msaa::Off,
        PathTracer::default(),
    ));
    // Raster has no area lights: a point light where the ceiling light hangs stands in for it.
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
