//! Veach's multiple-importance-sampling scene (`scenes::VeachMis`): four plates from nearly
//! mirror to glossy reflecting four lights from tiny and bright to large and dim. Light
//! sampling alone is noisy on the sharp plates, BSDF sampling alone on the small lights; MIS
//! is clean everywhere.
//!
//! Space toggles raster ⇄ path traced, R restarts accumulation, L cycles the light-sampling
//! strategy (MIS, lights only, BSDF only). `--screenshot FILE --samples N` saves the window
//! once N samples have accumulated, then exits.

#[path = "support/mod.rs"]
mod support;

use bevy::camera::Exposure;
use bevy::prelude::*;
use bevy::window::WindowResolution;
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::VeachMis;
use support::{DemoPlugin, RasterStandIn};

fn main() {
    App::new()
        .add_plugins((
            DefaultPlugins.set(WindowPlugin {
                primary_window: Some(Window {
                    title: "Veach MIS".into(),
                    resolution: WindowResolution::new(768, 512),
                    ..default()
                }),
                ..default()
            }),
            PathTracerPlugin,
            DemoPlugin { title: "Veach MIS" },
        ))
        .insert_resource(ClearColor(Color::BLACK))
        .insert_resource(bevy::light::GlobalAmbientLight {
            brightness: 0.0,
            ..default()
        })
        .add_systems(Startup, setup)
        .add_systems(Update, cycle_strategy)
        .run();
}

fn setup(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    VeachMis::spawn(&mut commands, &mut meshes, &mut materials);
    // Raster has no area lights: a point light at each sphere stands in for it.
    for (x, radius, radiance) in VeachMis::LIGHTS {
        // A sphere of radiance L emits 4π² r² L lumens-equivalent (π L per unit area).
        let power = 4.0 * std::f32::consts::PI.powi(2) * radius * radius * radiance;
        commands.spawn((
            PointLight {
                intensity: power,
                radius,
                shadow_maps_enabled: false,
                ..default()
            },
            Transform::from_xyz(x, 0.0, 0.0),
            RasterStandIn,
        ));
    }
    commands.spawn((
        Camera3d::default(),
        VeachMis::camera_transform(),
        VeachMis::projection(),
        Exposure { ev100: 2.0 },
        Msaa::Off,
        PathTracer {
            max_bounces: 1,
            ..default()
        },
    ));
}

fn cycle_strategy(keys: Res<ButtonInput<KeyCode>>, mut tracers: Query<&mut PathTracer>) {
    if !keys.just_pressed(KeyCode::KeyL) {
        return;
    }
    for mut tracer in &mut tracers {
        tracer.light_sampling = match tracer.light_sampling {
            LightSampling::Mis => LightSampling::Lights,
            LightSampling::Lights => LightSampling::Bsdf,
            LightSampling::Bsdf => LightSampling::Mis,
        };
        info!("light sampling: {:?}", tracer.light_sampling);
    }
}
