//! A sunlit yard under a procedural sky: a `DirectionalLight` with a sun disc for soft shadows,
//! and the sky as an importance-sampled environment. Everything is made in code.
//!
//! Space toggles raster ⇄ path traced, R restarts accumulation. `--screenshot FILE --samples N`
//! saves the window once N samples have accumulated, then exits.

#[path = "support/sky.rs"]
mod sky;
#[path = "support/mod.rs"]
mod support;

use bevy::camera::Exposure;
use bevy::light::light_consts::lux;
use bevy::prelude::*;
use bevy::window::WindowResolution;
use bevy_path_tracer::prelude::*;
use sky::{HORIZON, ZENITH, sky_image};
use support::{DemoPlugin, RasterAmbient};

fn main() {
    App::new()
        .add_plugins((
            DefaultPlugins.set(WindowPlugin {
                primary_window: Some(Window {
                    title: "Outdoor".into(),
                    resolution: WindowResolution::new(640, 400),
                    ..default()
                }),
                ..default()
            }),
            PathTracerPlugin,
            DemoPlugin { title: "Outdoor" },
        ))
        // Raster has no sky light: ambient light at the sky's mean radiance stands in for it.
        .insert_resource(RasterAmbient(0.5 * (ZENITH + HORIZON)))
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
    mut images: ResMut<Assets<Image>>,
) {
    let mut diffuse = |color: Color| {
        materials.add(StandardMaterial {
            base_color: color,
            perceptual_roughness: 1.0,
            reflectance: 0.0,
            ..default()
        })
    };
    let ground = diffuse(Color::srgb(0.45, 0.42, 0.38));
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::new(Vec3::Y, Vec2::splat(40.0)).mesh().build())),
        MeshMaterial3d(ground),
        Transform::default(),
    ));
    let colours = [
        Color::srgb(0.8, 0.25, 0.2),
        Color::srgb(0.9, 0.75, 0.3),
        Color::srgb(0.25, 0.55, 0.8),
        Color::srgb(0.85, 0.85, 0.85),
        Color::srgb(0.3, 0.65, 0.35),
    ];
    for (i, colour) in colours.into_iter().enumerate() {
        let x = i as f32 * 1.6 - 3.2;
        let material = diffuse(colour);
        let (mesh, y) = if i % 2 == 0 {
            (meshes.add(Sphere::new(0.6).mesh().ico(12).unwrap()), 0.6)
        } else {
            (meshes.add(Cuboid::new(1.0, 1.6, 1.0).mesh().build()), 0.8)
        };
        commands.spawn((
            Mesh3d(mesh),
            MeshMaterial3d(material),
            Transform::from_xyz(x, y, (i as f32 * 1.3).sin())
                .with_rotation(Quat::from_rotation_y(i as f32 * 0.5)),
        ));
    }
    commands.spawn((
        DirectionalLight {
            illuminance: lux::DIRECT_SUNLIGHT,
            shadow_maps_enabled: true,
            ..default()
        },
        SunDisc::default(),
        Transform::default().looking_to(Vec3::new(-0.5, -0.8, -0.35), Vec3::Y),
    ));
    commands.spawn((
        Camera3d::default(),
        Transform::from_xyz(0.5, 2.2, 7.5).looking_at(Vec3::new(0.0, 0.6, 0.0), Vec3::Y),
        Exposure::SUNLIGHT,
        Msaa::Off,
        PathTracer::default(),
        PathTracedEnvironment {
            image: images.add(sky_image()),
            ..default()
        },
    ));
}
