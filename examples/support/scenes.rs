//! The built-in demo scenes, each with the view it is meant to be seen from. Every mesh, texture
//! and sky is made in code.

use bevy::asset::RenderAssetUsages;
use bevy::camera::Exposure;
use bevy::image::{ImageAddressMode, ImageSampler, ImageSamplerDescriptor};
use bevy::light::light_consts::lux;
use bevy::math::Affine2;
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::{CornellBox, LightsStage, VeachMis};

use super::RasterStandIn;

/// The scenes the demos show.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DemoScene {
    CornellBox,
    Materials,
    VeachMis,
    Glass,
    Outdoor,
    Lights,
}

impl DemoScene {
    pub const ALL: [DemoScene; 6] = [
        DemoScene::CornellBox,
        DemoScene::Materials,
        DemoScene::VeachMis,
        DemoScene::Glass,
        DemoScene::Outdoor,
        DemoScene::Lights,
    ];

    pub fn name(self) -> &'static str {
        match self {
            DemoScene::CornellBox => "Cornell box",
            DemoScene::Materials => "Materials",
            DemoScene::VeachMis => "Veach MIS",
            DemoScene::Glass => "Glass",
            DemoScene::Outdoor => "Outdoor",
            DemoScene::Lights => "Lights",
        }
    }

    /// The window size each scene's screenshot is made at.
    pub fn resolution(self) -> UVec2 {
        match self {
            DemoScene::CornellBox => UVec2::new(512, 512),
            DemoScene::Materials => UVec2::new(800, 450),
            DemoScene::VeachMis => UVec2::new(768, 512),
            DemoScene::Glass => UVec2::new(720, 450),
            DemoScene::Outdoor => UVec2::new(640, 400),
            DemoScene::Lights => UVec2::new(720, 450),
        }
    }
}

/// How a scene is meant to be seen: the camera and what surrounds the scene.
pub struct SceneView {
    pub transform: Transform,
    /// The point the orbit controller turns around.
    pub focus: Vec3,
    pub projection: Projection,
    pub exposure: Exposure,
    pub max_bounces: u32,
    /// The sky escaping rays see; `None`: the clear colour.
    pub environment: Option<Handle<Image>>,
    pub clear_color: Color,
    /// Bevy's ambient light standing in for sky light while the view is raster.
    pub raster_ambient: f32,
}

impl SceneView {
    fn sky(transform: Transform, focus: Vec3, sky: Handle<Image>, max_bounces: u32) -> Self {
        Self {
            transform,
            focus,
            projection: Projection::default(),
            exposure: Exposure::SUNLIGHT,
            max_bounces,
            environment: Some(sky),
            clear_color: Color::BLACK,
            raster_ambient: 0.5 * (ZENITH + HORIZON),
        }
    }
}

/// Spawns `scene`'s meshes and lights (no camera) and returns its view.
pub fn spawn_scene(
    scene: DemoScene,
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    images: &mut Assets<Image>,
) -> SceneView {
    match scene {
        DemoScene::CornellBox => {
            CornellBox::spawn(commands, meshes, materials);
            // Raster has no area lights: a point light where the ceiling light hangs stands in.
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
            SceneView {
                transform: CornellBox::camera_transform(),
                focus: Vec3::new(0.278, 0.273, 0.28),
                projection: CornellBox::projection(),
                // The box's light is a few nits: this exposure shows it as the data intends.
                exposure: Exposure {
                    ev100: (1.0f32 / 1.2).log2(),
                },
                max_bounces: 8,
                environment: None,
                clear_color: Color::BLACK,
                raster_ambient: 0.0,
            }
        }
        DemoScene::VeachMis => {
            VeachMis::spawn(commands, meshes, materials);
            // Raster has no area lights: a sphere light at each sphere stands in for it.
            for light in VeachMis::sphere_lights() {
                commands.spawn((light, RasterStandIn));
            }
            SceneView {
                transform: VeachMis::camera_transform(),
                focus: VeachMis::TARGET,
                projection: VeachMis::projection(),
                exposure: Exposure { ev100: 2.0 },
                // Direct light only, as in Veach's figure.
                max_bounces: 1,
                environment: None,
                clear_color: Color::BLACK,
                raster_ambient: 0.0,
            }
        }
        DemoScene::Materials => {
            materials_scene(commands, meshes, materials, images);
            sun(commands, Vec3::new(-0.4, -0.75, -0.5));
            let camera =
                Transform::from_xyz(0.0, 3.6, 5.2).looking_at(Vec3::new(0.0, 0.2, -1.0), Vec3::Y);
            SceneView::sky(
                camera,
                Vec3::new(0.0, 0.2, -1.0),
                images.add(sky_image()),
                12,
            )
        }
        DemoScene::Outdoor => {
            outdoor_scene(commands, meshes, materials);
            sun(commands, Vec3::new(-0.5, -0.8, -0.35));
            let camera =
                Transform::from_xyz(0.5, 2.2, 7.5).looking_at(Vec3::new(0.0, 0.6, 0.0), Vec3::Y);
            SceneView::sky(camera, Vec3::new(0.0, 0.6, 0.0), images.add(sky_image()), 8)
        }
        DemoScene::Glass => {
            glass_scene(commands, meshes, materials, images);
            sun(commands, Vec3::new(0.45, -0.6, -0.65));
            let focus = Vec3::new(0.0, 0.5, 0.0);
            let camera = Transform::from_xyz(0.0, 1.9, 4.6).looking_at(focus, Vec3::Y);
            SceneView::sky(camera, focus, images.add(sky_image()), 16)
        }
        DemoScene::Lights => {
            LightsStage::spawn(commands, meshes, materials);
            SceneView {
                transform: LightsStage::camera_transform(),
                focus: LightsStage::FOCUS,
                projection: Projection::default(),
                exposure: Exposure::BLENDER,
                max_bounces: 8,
                environment: None,
                clear_color: Color::BLACK,
                raster_ambient: 0.0,
            }
        }
    }
}

fn sun(commands: &mut Commands, direction: Vec3) {
    commands.spawn((
        DirectionalLight {
            illuminance: lux::DIRECT_SUNLIGHT,
            shadow_maps_enabled: true,
            ..default()
        },
        SunDisc::default(),
        Transform::default().looking_to(direction, Vec3::Y),
    ));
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

/// Spheres from smooth to rough (columns), dielectric above metal (rows), and in front glass
/// (clear, frosted, absorbing), a textured sphere and a normal-mapped one, on a tiled floor.
fn materials_scene(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    images: &mut Assets<Image>,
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
}

/// Diffuse spheres and boxes on diffuse ground.
fn outdoor_scene(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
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
}

/// Glass of several kinds on a tiled floor: a clear sphere (η 1.5), water (η 1.33), a dense
/// flint-like sphere (η 1.9), a coloured absorbing block, a frosted torus and a thin pane.
fn glass_scene(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    images: &mut Assets<Image>,
) {
    let floor_texture = images.add(procedural(
        64,
        TextureFormat::Rgba8UnormSrgb,
        checker([220, 215, 205], [60, 62, 70], 2.0),
    ));
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::new(Vec3::Y, Vec2::splat(200.0)).mesh().build())),
        MeshMaterial3d(materials.add(StandardMaterial {
            base_color_texture: Some(floor_texture),
            uv_transform: Affine2::from_scale(Vec2::splat(200.0)),
            perceptual_roughness: 0.6,
            ..default()
        })),
    ));
    let glass = |ior: f32, roughness: f32, tint: Option<(Color, f32)>| {
        let (attenuation_color, attenuation_distance) =
            tint.unwrap_or((Color::WHITE, f32::INFINITY));
        StandardMaterial {
            specular_transmission: 1.0,
            perceptual_roughness: roughness,
            thickness: 1.0,
            ior,
            attenuation_color,
            attenuation_distance,
            ..default()
        }
    };
    let sphere = meshes.add(Sphere::new(0.5).mesh().uv(96, 48));
    for (x, ior) in [(-1.25, 1.33), (0.0, 1.5), (1.25, 1.9)] {
        commands.spawn((
            Mesh3d(sphere.clone()),
            MeshMaterial3d(materials.add(glass(ior, 0.0, None))),
            Transform::from_xyz(x, 0.5, 0.0),
        ));
    }
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::new(0.7, 0.7, 0.7).mesh().build())),
        MeshMaterial3d(materials.add(glass(1.5, 0.02, Some((Color::srgb(0.95, 0.45, 0.2), 0.5))))),
        Transform::from_xyz(-0.7, 0.35, -1.3).with_rotation(Quat::from_rotation_y(0.5)),
    ));
    commands.spawn((
        Mesh3d(meshes.add(Torus::new(0.18, 0.42).mesh().build())),
        MeshMaterial3d(materials.add(glass(1.5, 0.3, None))),
        Transform::from_xyz(0.8, 0.42, -1.3)
            .with_rotation(Quat::from_rotation_x(1.2) * Quat::from_rotation_z(0.4)),
    ));
    // A thin pane: one quad, both sides, refraction without a volume.
    commands.spawn((
        Mesh3d(meshes.add(Rectangle::new(1.4, 0.9).mesh().build())),
        MeshMaterial3d(materials.add(StandardMaterial {
            thickness: 0.0,
            double_sided: true,
            cull_mode: None,
            ..glass(1.5, 0.0, Some((Color::srgb(0.6, 0.8, 1.0), 2.0)))
        })),
        Transform::from_xyz(2.2, 0.45, -0.9).with_rotation(Quat::from_rotation_y(-0.7)),
    ));
}

/// Luminance of the sky at the zenith and the horizon, in nits (a clear day).
pub const ZENITH: f32 = 4000.0;
pub const HORIZON: f32 = 9000.0;

/// An equirectangular sky: blue at the zenith, paler and brighter towards the horizon, and a
/// dim ground colour below it (hidden by a ground plane, but seen by downward rays past it).
pub fn sky_image() -> Image {
    let (w, h) = (256u32, 128u32);
    let mut data = Vec::with_capacity((w * h * 16) as usize);
    for y in 0..h {
        let elevation = 0.5 - (y as f32 + 0.5) / h as f32; // +0.5 at the zenith
        for _ in 0..w {
            let c = if elevation >= 0.0 {
                let t = (1.0 - 2.0 * elevation).powi(3); // 1 at the horizon
                let zenith = Vec3::new(0.25, 0.45, 1.0) * ZENITH;
                let horizon = Vec3::new(0.85, 0.9, 1.0) * HORIZON;
                zenith.lerp(horizon, t)
            } else {
                Vec3::new(0.3, 0.27, 0.22) * 1500.0
            };
            for v in [c.x, c.y, c.z, 1.0] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    Image::new(
        Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba32Float,
        RenderAssetUsages::default(),
    )
}
