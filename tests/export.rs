//! The in-code scenes reach the reference renderer through `export::export_glb`: the measured
//! Cornell box exports to a file that Bevy's glTF loader reads back as the same scene (same
//! materials, same image), and the tracer's render of the scene built in code agrees with
//! Mitsuba 3's render of the exported file (`tests/fixtures/reference/measured_cornell_box*`);
//! so does Veach's MIS scene, with emissive spheres (`veach_mis*`) and with Bevy sphere lights
//! in their place (`veach_mis_sphere_lights*`), whose radii travel in the lights' `extras`.

use crate::common::{GPU, test_app};
use crate::reference::{means, reference, rel_mse};
use bevy::prelude::*;
use bevy_path_tracer::export::export_glb;
use bevy_path_tracer::offline::{
    RenderedImage, gltf_camera, headless_app, luminance, render, spawn_gltf,
};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::CameraSource;
use bevy_path_tracer::scenes::{CornellBox, VeachMis, spawn_in};
use bevy_path_tracer::testing::{directional_light, point_light, spot_light};
use std::path::Path;

const FIXTURE: &str = "tests/fixtures/reference/measured_cornell_box.glb";

/// The in-code Cornell box with its published camera, black background, depth 8.
fn in_code_box(size: UVec2) -> crate::common::TestApp {
    let t_eye = CornellBox::camera_transform();
    let tracer = PathTracer {
        max_bounces: 8,
        max_samples: 0,
        ..default()
    };
    let mut t = test_app(
        size,
        t_eye.translation,
        t_eye.translation + t_eye.forward().as_vec3(),
        tracer,
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(CornellBox::projection());
    CornellBox::spawn_in(t.app.world_mut());
    t.app.update();
    t.app.update();
    t
}

fn materials_of(world: &mut World) -> Vec<StandardMaterial> {
    let mut q = world.query::<(Entity, &MeshMaterial3d<StandardMaterial>)>();
    let mut ids: Vec<_> = q.iter(world).map(|(e, m)| (e, m.id())).collect();
    ids.sort_by_key(|(e, _)| *e);
    let assets = world.resource::<Assets<StandardMaterial>>();
    ids.iter()
        .map(|(_, id)| assets.get(*id).unwrap().clone())
        .collect()
}

#[test]
fn measured_cornell_box_exports_to_gltf_that_loads_back_as_the_same_scene() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::splat(32);
    let mut t = in_code_box(size);
    let path = std::env::temp_dir().join(format!("bpt_export_{}.glb", std::process::id()));
    let report = export_glb(t.app.world_mut(), &path).unwrap();
    assert_eq!(
        (report.meshes, report.lights, report.camera),
        (8, 0, true),
        "{report:?}"
    );
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);
    // The committed fixture (what Mitsuba rendered) is this code's export of this scene.
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(FIXTURE).unwrap(),
        "{FIXTURE} is stale: regenerate it with `cargo run --release --example export -- --scene cornell-box --out {FIXTURE}` and its reference (tools/reference/README.md)"
    );

    let mut app = headless_app();
    app.insert_resource(bevy::light::GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .insert_resource(ClearColor(Color::BLACK));
    let root = spawn_gltf(&mut app, &path).unwrap();
    let tracer = PathTracer {
        max_bounces: 8,
        max_samples: 0,
        ..default()
    };
    let (camera, _, source) = gltf_camera(&mut app, root, None, size, tracer).unwrap();
    assert_eq!(source, CameraSource::File(0));
    std::fs::remove_file(&path).ok();

    // Same materials as far as the tracer reads them.
    let (ours, loaded) = (
        materials_of(t.app.world_mut()),
        materials_of(app.world_mut()),
    );
    assert_eq!(ours.len(), loaded.len());
    let mut key = |m: &StandardMaterial| {
        let b = m.base_color.to_linear();
        (
            [b.red, b.green, b.blue].map(|v| (v * 1e5).round() as i64),
            [m.emissive.red, m.emissive.green, m.emissive.blue].map(|v| (v * 1e4).round() as i64),
            (m.reflectance * 1e5).round() as i64,
            (m.perceptual_roughness * 1e5).round() as i64,
            (m.metallic * 1e5).round() as i64,
            format!("{:?}", m.cull_mode),
        )
    };
    let mut a: Vec<_> = ours.iter().map(&mut key).collect();
    let mut b: Vec<_> = loaded.iter().map(&mut key).collect();
    a.sort();
    b.sort();
    assert_eq!(a, b, "materials differ after the round trip");

    // Same image: both renders estimate one image, so their difference is noise alone.
    let x = render(&mut t.app, t.camera, 64).unwrap();
    let y = render(&mut app, camera, 64).unwrap();
    let n = x.radiance.len();
    let (mut diff, mut var) = (0.0f64, 0.0f64);
    for p in 0..n {
        diff += (luminance(x.radiance[p]) - luminance(y.radiance[p])) as f64;
        var += (x.luminance_variance(p) / x.samples as f32
            + y.luminance_variance(p) / y.samples as f32) as f64;
    }
    let (diff, sigma) = (diff / n as f64, var.sqrt() / n as f64);
    assert!(
        diff.abs() <= 4.0 * sigma,
        "mean luminance differs by {diff:.3e} (σ {sigma:.2e})"
    );
}

#[test]
fn in_code_cornell_box_agrees_with_mitsuba_on_its_exported_file() {
    assert!(Path::new(FIXTURE).exists());
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (size, reference, reference_var) = reference("measured_cornell_box_64");
    let mut t = in_code_box(size);
    let image = render(&mut t.app, t.camera, 256).unwrap();
    assert_agrees(&image, &reference, &reference_var, "in-code Cornell box");
}

/// The relMSE within what both images' per-pixel variances predict (plus 4σ), and the mean
/// luminance within 4σ of the reference's.
fn assert_agrees(image: &RenderedImage, reference: &[f32], reference_var: &[f32], name: &str) {
    let (measured, predicted, spread) = rel_mse(image, reference, reference_var);
    let bound = predicted + 4.0 * spread;
    eprintln!(
        "{name}: {} spp, relMSE {measured:.3e}, expected {predicted:.3e} ± {spread:.1e}",
        image.samples
    );
    assert!(
        measured <= bound,
        "{name}: relMSE {measured:.3e} exceeds the {bound:.3e} the variances allow (expected {predicted:.3e})"
    );
    let (ours, theirs, sigma) = means(image, reference, reference_var);
    assert!(
        (ours - theirs).abs() <= 4.0 * sigma,
        "{name}: mean luminance {ours:.5} against Mitsuba's {theirs:.5} (σ {sigma:.2e})"
    );
}

/// An RGBA8 image of `size`² texels from a function of the texel coordinates.
fn procedural(
    size: u32,
    format: bevy::render::render_resource::TextureFormat,
    sampler: bevy::image::ImageSampler,
    texel: impl Fn(u32, u32) -> [u8; 4],
) -> Image {
    let data = (0..size * size)
        .flat_map(|i| texel(i % size, i / size))
        .collect();
    let mut image = Image::new(
        bevy::render::render_resource::Extent3d {
            width: size,
            height: size,
            depth_or_array_layers: 1,
        },
        bevy::render::render_resource::TextureDimension::D2,
        data,
        format,
        bevy::asset::RenderAssetUsages::default(),
    );
    image.sampler = sampler;
    image
}

/// Textures, their samplers and `uv_transform`, and mesh tangents survive the round trip:
/// Bevy's loader reads back the same texels, address modes, filters and transform, and the
/// reloaded scene renders the image the scene built in code renders (per pixel, within what
/// both images' noise allows).
#[test]
fn textured_scene_exports_its_textures_and_tangents() {
    use bevy::image::{ImageAddressMode, ImageFilterMode, ImageSampler, ImageSamplerDescriptor};
    use bevy::render::render_resource::TextureFormat;
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::splat(32);
    let tracer = PathTracer {
        max_bounces: 3,
        max_samples: 0,
        ..default()
    };
    let mut t = test_app(
        size,
        Vec3::new(0.0, 1.6, 2.4),
        Vec3::new(0.0, 0.3, 0.0),
        tracer,
    );
    t.app
        .insert_resource(ClearColor(Color::linear_rgb(0.4, 0.45, 0.5)));
    let world = t.app.world_mut();
    let repeat_nearest = ImageSampler::Descriptor(ImageSamplerDescriptor {
        address_mode_u: ImageAddressMode::Repeat,
        address_mode_v: ImageAddressMode::MirrorRepeat,
        mag_filter: ImageFilterMode::Nearest,
        min_filter: ImageFilterMode::Nearest,
        ..ImageSamplerDescriptor::linear()
    });
    let mut images = world.resource_mut::<Assets<Image>>();
    let checker = images.add(procedural(
        16,
        TextureFormat::Rgba8UnormSrgb,
        repeat_nearest,
        |x, y| {
            if (x / 4 + y / 4) % 2 == 0 {
                [230, 200, 60, 255]
            } else {
                [40, 60, 160, 255]
            }
        },
    ));
    let bumps = images.add(procedural(
        32,
        TextureFormat::Rgba8Unorm,
        ImageSampler::Default,
        |x, _| {
            // A tilted normal in stripes: the shading changes where the map says.
            if (x / 4) % 2 == 0 {
                [200, 128, 220, 255]
            } else {
                [56, 128, 220, 255]
            }
        },
    ));
    let metal_rough = images.add(procedural(
        8,
        TextureFormat::Rgba8Unorm,
        ImageSampler::Default,
        |x, _| [0, (40 + 25 * x) as u8, if x < 4 { 255 } else { 0 }, 255],
    ));
    let glow = images.add(procedural(
        8,
        TextureFormat::Rgba8UnormSrgb,
        ImageSampler::Default,
        |_, y| [255, (30 * y) as u8, 40, 255],
    ));
    let mut meshes = world.resource_mut::<Assets<Mesh>>();
    let plane = meshes.add(Plane3d::new(Vec3::Y, Vec2::splat(1.5)).mesh().build());
    let sphere = meshes.add(
        Sphere::new(0.4)
            .mesh()
            .uv(32, 16)
            .with_generated_tangents()
            .unwrap(),
    );
    let mut materials = world.resource_mut::<Assets<StandardMaterial>>();
    let floor = materials.add(StandardMaterial {
        base_color_texture: Some(checker),
        uv_transform: bevy::math::Affine2::from_scale_angle_translation(
            Vec2::new(3.0, 2.0),
            0.3,
            Vec2::new(0.1, -0.2),
        ),
        perceptual_roughness: 0.9,
        ..default()
    });
    let ball = materials.add(StandardMaterial {
        base_color: Color::srgb(0.8, 0.8, 0.8),
        metallic: 1.0,
        perceptual_roughness: 1.0,
        metallic_roughness_texture: Some(metal_rough),
        normal_map_texture: Some(bumps),
        emissive: LinearRgba::rgb(0.5, 0.5, 0.5),
        emissive_texture: Some(glow),
        ..default()
    });
    world.spawn((Mesh3d(plane), MeshMaterial3d(floor)));
    world.spawn((
        Mesh3d(sphere),
        MeshMaterial3d(ball),
        Transform::from_xyz(0.0, 0.4, 0.0).with_rotation(Quat::from_rotation_y(0.5)),
    ));
    world.spawn((
        DirectionalLight {
            illuminance: 2.0,
            ..default()
        },
        Transform::default().looking_to(Vec3::new(-0.3, -1.0, -0.4), Vec3::Y),
    ));
    t.app.update();
    t.app.update();

    let path = std::env::temp_dir().join(format!("bpt_export_tex_{}.glb", std::process::id()));
    let report = export_glb(t.app.world_mut(), &path).unwrap();
    assert_eq!((report.meshes, report.textures), (2, 4), "{report:?}");
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);

    let mut app = headless_app();
    app.insert_resource(bevy::light::GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .insert_resource(ClearColor(Color::linear_rgb(0.4, 0.45, 0.5)));
    let root = spawn_gltf(&mut app, &path).unwrap();
    let tracer = PathTracer {
        max_bounces: 3,
        max_samples: 0,
        ..default()
    };
    let (camera, _, _) = gltf_camera(&mut app, root, None, size, tracer).unwrap();
    std::fs::remove_file(&path).ok();

    // Each material's textures: the same texels, sampler and transform.
    let slots = |m: &StandardMaterial| {
        [
            m.base_color_texture.clone(),
            m.metallic_roughness_texture.clone(),
            m.normal_map_texture.clone(),
            m.emissive_texture.clone(),
        ]
    };
    let texture_key = |world: &World, m: &StandardMaterial| {
        let images = world.resource::<Assets<Image>>();
        let slots: Vec<_> = slots(m)
            .iter()
            .map(|h| {
                h.as_ref().map(|h| {
                    let image = images.get(h).expect("texture loaded");
                    let sampler = match &image.sampler {
                        ImageSampler::Default => ImageSamplerDescriptor::linear(),
                        ImageSampler::Descriptor(d) => d.clone(),
                    };
                    let texels = image.data.as_ref().map(|d| {
                        use std::hash::{Hash, Hasher};
                        let mut h = std::hash::DefaultHasher::new();
                        d.hash(&mut h);
                        (d.len(), h.finish())
                    });
                    (
                        image.texture_descriptor.format,
                        texels,
                        sampler.address_mode_u,
                        sampler.address_mode_v,
                        sampler.mag_filter,
                    )
                })
            })
            .collect();
        let uv = m
            .uv_transform
            .to_cols_array()
            .map(|v| (v * 1e4).round() as i64);
        (format!("{slots:?}"), uv)
    };
    let mut ours: Vec<_> = materials_of(t.app.world_mut())
        .iter()
        .map(|m| texture_key(t.app.world(), m))
        .collect();
    let mut loaded: Vec<_> = materials_of(app.world_mut())
        .iter()
        .map(|m| texture_key(app.world(), m))
        .collect();
    ours.sort();
    loaded.sort();
    assert_eq!(ours, loaded, "textures differ after the round trip");
    let tangents = app
        .world()
        .resource::<Assets<Mesh>>()
        .iter()
        .filter(|(_, m)| m.attribute(Mesh::ATTRIBUTE_TANGENT).is_some())
        .count();
    assert!(tangents >= 1, "the sphere's tangents were not exported");

    // The same image, pixel by pixel: the squared differences are what the variances predict.
    let x = render(&mut t.app, t.camera, 64).unwrap();
    let y = render(&mut app, camera, 64).unwrap();
    let (mut measured, mut predicted, mut spread) = (0.0f64, 0.0f64, 0.0f64);
    for p in 0..x.radiance.len() {
        let d = (luminance(x.radiance[p]) - luminance(y.radiance[p])) as f64;
        let e = (x.luminance_variance(p) / x.samples as f32
            + y.luminance_variance(p) / y.samples as f32) as f64;
        measured += d * d;
        predicted += e;
        spread += 2.0 * e * e;
    }
    assert!(
        measured <= predicted + 4.0 * spread.sqrt(),
        "squared difference {measured:.3e} against {predicted:.3e} ± {:.1e} from noise",
        spread.sqrt()
    );
}

/// Veach's scene through its own camera at `size`, black background, direct light only
/// (`max_bounces` 1, as in Veach's figure and `examples/veach_mis.rs`): with its emissive
/// spheres, or with `sphere_lights`, [`VeachMis::sphere_lights`] in their place.
fn in_code_veach(size: UVec2, sphere_lights: bool) -> crate::common::TestApp {
    let tracer = PathTracer {
        max_bounces: 1,
        max_samples: 0,
        ..default()
    };
    let mut t = test_app(size, VeachMis::CAMERA, VeachMis::TARGET, tracer);
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert((VeachMis::camera_transform(), VeachMis::projection()));
    let spawn = if sphere_lights {
        VeachMis::spawn_with_sphere_lights
    } else {
        VeachMis::spawn
    };
    spawn_in(t.app.world_mut(), spawn);
    t.app.update();
    t.app.update();
    t
}

/// Renders Veach's scene built in code and holds it to Mitsuba's render of its exported file
/// `name`.glb (committed, and checked to be what the exporter writes today): the relMSE within
/// what both images' per-pixel variances predict (plus 4σ), the mean luminance within 4σ.
///
/// The small bright lights seen in the glossy plates would make that bound dishonest if their
/// highlights were rare events, which 256 samples could miss (underestimating mean and variance
/// at once). They are not: BSDF sampling finds them, weighed by MIS. The heavy-tailed pixels of
/// these images are dark slivers on silhouette edges (the reference's worst relative error,
/// 23 %, is at luminance 4·10⁻⁴), which the relMSE's +0.01 mutes. Over seven seeds the relMSE stayed within 2σ of its
/// prediction; broken roughness, radiance or MIS weights fail it (tools/reference/README.md).
fn veach_agrees_with_mitsuba(name: &str, sphere_lights: bool, samples: u32) {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (size, reference, reference_var) = reference(&format!("{name}_96x64"));
    let mut t = in_code_veach(size, sphere_lights);
    let fixture = format!("tests/fixtures/reference/{name}.glb");
    let path = std::env::temp_dir().join(format!("bpt_export_{name}_{}.glb", std::process::id()));
    let report = export_glb(t.app.world_mut(), &path).unwrap();
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);
    let scene = if sphere_lights {
        "veach-mis-sphere-lights"
    } else {
        "veach-mis"
    };
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&fixture).unwrap(),
        "{fixture} is stale: regenerate it with `cargo run --release --example export -- --scene {scene} --out {fixture}` and its reference (tools/reference/README.md)"
    );
    std::fs::remove_file(&path).ok();

    let image = render(&mut t.app, t.camera, samples).unwrap();
    assert_agrees(&image, &reference, &reference_var, name);
}

#[test]
fn in_code_veach_mis_agrees_with_mitsuba_on_its_exported_file() {
    veach_agrees_with_mitsuba("veach_mis", false, 256);
}

#[test]
fn veach_mis_with_sphere_lights_agrees_with_mitsuba_on_its_exported_file() {
    veach_agrees_with_mitsuba("veach_mis_sphere_lights", true, 256);
}

/// Point and spot lights come back from the exported file as the tracer saw them: radius (from
/// the `extras`, undoing the spot light's radius = range of Bevy's loader), range, colour,
/// intensity, cone and direction, compared in the tracer's own GPU form.
#[test]
fn punctual_lights_keep_radius_range_and_colour_through_gltf() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::splat(16),
        Vec3::new(0.0, 3.0, 4.0),
        Vec3::ZERO,
        PathTracer::default(),
    );
    let world = t.app.world_mut();
    let floor = world
        .resource_mut::<Assets<Mesh>>()
        .add(Plane3d::new(Vec3::Y, Vec2::splat(2.0)).mesh().build());
    let material = world
        .resource_mut::<Assets<StandardMaterial>>()
        .add(StandardMaterial::default());
    world.spawn((Mesh3d(floor), MeshMaterial3d(material)));
    let down =
        |x: f32| Transform::from_xyz(x, 2.0, 0.0).looking_to(Vec3::new(0.2, -1.0, 0.1), Vec3::Z);
    world.spawn((
        PointLight {
            color: Color::srgb(1.0, 0.5, 0.2),
            intensity: 1000.0,
            radius: 0.25,
            range: 7.0,
            ..default()
        },
        Transform::from_xyz(-1.0, 2.0, 0.0),
    ));
    world.spawn((PointLight::default(), Transform::from_xyz(1.0, 2.0, 0.0)));
    world.spawn((
        SpotLight {
            color: Color::linear_rgb(0.3, 0.6, 0.9),
            intensity: 500.0,
            radius: 0.1,
            inner_angle: 0.2,
            outer_angle: 0.5,
            ..default()
        },
        down(-0.5),
    ));
    // Bevy's loader would make this one a sphere of radius 5 (its range).
    world.spawn((
        SpotLight {
            range: 5.0,
            radius: 0.0,
            ..default()
        },
        down(0.5),
    ));
    world.spawn((
        DirectionalLight {
            color: Color::srgb(1.0, 0.9, 0.8),
            illuminance: 3.0,
            ..default()
        },
        SunDisc {
            angular_diameter: 0.05,
        },
        Transform::default().looking_to(Vec3::new(0.3, -1.0, 0.2), Vec3::Y),
    ));
    t.app.update();
    t.app.update();
    let path = std::env::temp_dir().join(format!("bpt_export_lights_{}.glb", std::process::id()));
    let report = export_glb(t.app.world_mut(), &path).unwrap();
    assert_eq!(report.lights, 5, "{report:?}");
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);
    let glb = std::fs::read(&path).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&gltf::binary::Glb::from_slice(&glb).unwrap().json).unwrap();
    let radii: Vec<_> = json["extensions"]["KHR_lights_punctual"]["lights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["extras"][bevy_path_tracer::export::EXTRAS_KEY]["radius"].as_f64())
        .collect();
    assert_eq!(
        radii.iter().filter(|r| r.is_some()).count(),
        3,
        "radius extras on the sphere lights and the ranged spot light only: {radii:?}"
    );

    let mut app = headless_app();
    spawn_gltf(&mut app, &path).unwrap();
    std::fs::remove_file(&path).ok();
    let gpu_lights = |world: &mut World| {
        let mut lights: Vec<_> = world
            .query::<(&PointLight, &GlobalTransform)>()
            .iter(world)
            .map(|(l, t)| point_light(l, t).unwrap())
            .collect();
        let mut spots = world.query::<(&SpotLight, &GlobalTransform)>();
        lights.extend(spots.iter(world).map(|(l, t)| spot_light(l, t).unwrap()));
        lights.sort_by(|a, b| a.position[0].total_cmp(&b.position[0]));
        // The sun disc travels in the light's extras too.
        let mut suns = world.query::<(&DirectionalLight, &GlobalTransform, Option<&SunDisc>)>();
        lights.extend(
            suns.iter(world)
                .map(|(l, t, d)| directional_light(l, t, d).unwrap()),
        );
        lights
    };
    let (ours, loaded) = (gpu_lights(t.app.world_mut()), gpu_lights(app.world_mut()));
    assert_eq!(ours.len(), loaded.len());
    for (a, b) in ours.iter().zip(&loaded) {
        let (a, b): (&[f32], &[f32]) = (
            bytemuck::cast_slice(std::slice::from_ref(a)),
            bytemuck::cast_slice(std::slice::from_ref(b)),
        );
        for (x, y) in a.iter().zip(b) {
            assert!(
                (x - y).abs() <= 1e-5 * x.abs().max(1.0),
                "the tracer sees {b:?} after the round trip, {a:?} before"
            );
        }
    }
}
