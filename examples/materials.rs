//! Bevy's `StandardMaterial`, path traced: a grid of spheres from smooth to rough (columns),
//! dielectric above metal (rows), and in front glass (clear, frosted, absorbing), a textured
//! sphere and a normal-mapped one, on a tiled floor under a sun and a procedural sky. Every
//! texture is made in code.
//!
//! Space toggles raster ⇄ path traced, R restarts accumulation. `--screenshot FILE --samples N`
//! saves the window once N samples have accumulated, then exits.

#[path = "support/sky.rs"]
mod sky;
#[path = "support/mod.rs"]
mod support;

use bevy::asset::RenderAssetUsages;
use bevy::camera::Exposure;
use bevy::image::{ImageAddressMode, ImageSampler, ImageSamplerDescriptor};
use bevy::light::light_consts::lux;
use bevy::math::Affine2;
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use bevy::window::WindowResolution;
use bevy_path_tracer::prelude::*;
use sky::{HORIZON, ZENITH, sky_image};
use support::{DemoPlugin, RasterAmbient};

fn main() {
    App::new()
        .add_plugins((
            DefaultPlugins.set(WindowPlugin {
                primary_window: Some(Window {
                    title: "Materials".into(),
                    resolution: WindowResolution::new(800, 450),
                    ..default()
                }),
                ..default()
            }),
            PathTracerPlugin,
            DemoPlugin { title: "Materials" },
        ))
        .insert_resource(RasterAmbient(0.5 * (ZENITH + HORIZON)))
        .insert_resource(bevy::light::GlobalAmbientLight {
            brightness: 0.0,
            ..default()
        })
        .add_systems(Startup, setup)
        .run();
}

/// A `size`² image from a function of (u, v) to RGBA8.
fn procedural(size: u32, format: TextureFormat, texel: impl Fn(f32, f32) -> [u8; 4]) -> Image {
    let mut data = Vec::with_capacity((size * size * 4) as usize);
    for y in 0..size {
        for x in 0..size {
            data.extend(texel(
                (x as f32 + 0.5) / size as f32,
                (y as f32 + 0.5) / size as f32,
            ));
        }
    }
    let mut image = Image::new(
        Extent3d {
            width: size,
            height: size,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        data,
        format,
        RenderAssetUsages::default(),
    );
    image.sampler = ImageSampler::Descriptor(ImageSamplerDescriptor {
        address_mode_u: ImageAddressMode::Repeat,
        address_mode_v: ImageAddressMode::Repeat,
        ..ImageSamplerDescriptor::linear()
    });
    image
}

fn checker(a: [u8; 3], b: [u8; 3], cells: f32) -> impl Fn(f32, f32) -> [u8; 4] {
    move |u, v| {
        let odd = ((u * cells).floor() + (v * cells).floor()) as i32 % 2 != 0;
        let c = if odd { a } else { b };
        [c[0], c[1], c[2], 255]
    }
}

/// A tangent-space normal map of round bumps on a grid, from the gradient of a height field.
fn bumps(u: f32, v: f32) -> [u8; 4] {
    let (cells, depth) = (8.0, 0.6);
    let (fu, fv) = ((u * cells).fract() - 0.5, (v * 2.0 * cells).fract() - 0.5);
    let r2 = fu * fu + fv * fv;
    // h = depth · (0.16 − r²) inside a disc of radius 0.4, so ∇h = −2 · depth · (fu, fv).
    let (dx, dy) = if r2 < 0.16 {
        (-2.0 * depth * fu, -2.0 * depth * fv)
    } else {
        (0.0, 0.0)
    };
    let n = Vec3::new(-dx, -dy, 1.0).normalize();
    let encode = |x: f32| ((x * 0.5 + 0.5) * 255.0).round() as u8;
    [encode(n.x), encode(n.y), encode(n.z), 255]
}

fn setup(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
) {
    let sphere = meshes.add(
        Sphere::new(0.45)
            .mesh()
            .uv(64, 32)
            .with_generated_tangents()
            .expect("a UV sphere has UVs"),
    );
    let floor_texture = images.add(procedural(
        64,
        TextureFormat::Rgba8UnormSrgb,
        checker([200, 200, 200], [90, 90, 95], 2.0),
    ));
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::new(Vec3::Y, Vec2::splat(2000.0)).mesh().build())),
        MeshMaterial3d(materials.add(StandardMaterial {
            base_color_texture: Some(floor_texture),
            uv_transform: Affine2::from_scale(Vec2::splat(2000.0)),
            perceptual_roughness: 0.8,
            ..default()
        })),
    ));

    // Columns: perceptual roughness 0 → 1. Rows: red dielectric, gold metal.
    for column in 0..6 {
        let roughness = column as f32 / 5.0;
        let x = (column as f32 - 2.5) * 1.05;
        for (row, (base, metallic)) in [
            (Color::srgb(0.8, 0.1, 0.08), 0.0),
            (Color::srgb(1.0, 0.78, 0.34), 1.0),
        ]
        .into_iter()
        .enumerate()
        {
            commands.spawn((
                Mesh3d(sphere.clone()),
                MeshMaterial3d(materials.add(StandardMaterial {
                    base_color: base,
                    metallic,
                    perceptual_roughness: roughness,
                    ..default()
                })),
                Transform::from_xyz(x, 0.45, -1.3 - row as f32 * 1.3),
            ));
        }
    }

    let textured = images.add(procedural(
        128,
        TextureFormat::Rgba8UnormSrgb,
        checker([30, 90, 200], [235, 225, 200], 8.0),
    ));
    let normal_map = images.add(procedural(256, TextureFormat::Rgba8Unorm, bumps));
    let front = [
        StandardMaterial {
            specular_transmission: 1.0,
            perceptual_roughness: 0.0,
            thickness: 0.9,
            ior: 1.5,
            ..default()
        },
        StandardMaterial {
            specular_transmission: 1.0,
            perceptual_roughness: 0.35,
            thickness: 0.9,
            ior: 1.5,
            ..default()
        },
        StandardMaterial {
            specular_transmission: 1.0,
            perceptual_roughness: 0.05,
            thickness: 0.9,
            ior: 1.5,
            attenuation_color: Color::srgb(0.2, 0.75, 0.45),
            attenuation_distance: 0.4,
            ..default()
        },
        StandardMaterial {
            base_color_texture: Some(textured),
            perceptual_roughness: 0.3,
            ..default()
        },
        StandardMaterial {
            base_color: Color::srgb(0.75, 0.75, 0.78),
            metallic: 1.0,
            perceptual_roughness: 0.25,
            normal_map_texture: Some(normal_map),
            ..default()
        },
    ];
    for (i, material) in front.into_iter().enumerate() {
        commands.spawn((
            Mesh3d(sphere.clone()),
            MeshMaterial3d(materials.add(material)),
            Transform::from_xyz((i as f32 - 2.0) * 1.2, 0.45, 0.4)
                .with_rotation(Quat::from_rotation_y(0.6)),
        ));
    }

    commands.spawn((
        DirectionalLight {
            illuminance: lux::DIRECT_SUNLIGHT,
            shadow_maps_enabled: true,
            ..default()
        },
        SunDisc::default(),
        Transform::default().looking_to(Vec3::new(-0.4, -0.75, -0.5), Vec3::Y),
    ));
    commands.spawn((
        Camera3d::default(),
        Transform::from_xyz(0.0, 3.6, 5.2).looking_at(Vec3::new(0.0, 0.2, -1.0), Vec3::Y),
        Exposure::SUNLIGHT,
        Msaa::Off,
        PathTracer {
            max_bounces: 12,
            ..default()
        },
        PathTracedEnvironment {
            image: images.add(sky_image()),
            ..default()
        },
    ));
}
