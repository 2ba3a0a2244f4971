//! StandardMaterial features in whole scenes, against closed-form answers: metal furnace, glass
//! slabs (Fresnel series, Beer–Lambert, thin sheets), texels and address modes, normal maps,
//! alpha modes, culling, unlit surfaces, and hard materials that must stay finite.

use crate::common::{
    GPU, TestApp, assert_finite, lambert, merge_static, settled_raster, spawn_mesh, test_app,
};
use bevy::asset::RenderAssetUsages;
use bevy::camera::ScalingMode;
use bevy::image::{ImageAddressMode, ImageFilterMode, ImageSampler, ImageSamplerDescriptor};
use bevy::math::Affine2;
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, Face, TextureDimension, TextureFormat};
use bevy_path_tracer::offline::{RenderedImage, luminance, render};
use bevy_path_tracer::prelude::*;

/// Mean radiance over the pixels of `image` inside `rect` (pixel coordinates, max exclusive),
/// and the standard error of its luminance.
fn region_mean(image: &RenderedImage, rect: URect) -> (Vec3, f32) {
    let mut sum = Vec3::ZERO;
    let mut variance = 0.0;
    let mut n = 0.0;
    for y in rect.min.y..rect.max.y {
        for x in rect.min.x..rect.max.x {
            let p = (y * image.size.x + x) as usize;
            sum += image.radiance[p];
            variance += image.luminance_variance(p);
            n += 1.0;
        }
    }
    (sum / n, (variance / image.samples.max(1) as f32).sqrt() / n)
}

fn centre(size: u32, half: u32) -> URect {
    URect::new(
        size / 2 - half,
        size / 2 - half,
        size / 2 + half,
        size / 2 + half,
    )
}

fn add_image(app: &mut App, image: Image) -> Handle<Image> {
    app.world_mut().resource_mut::<Assets<Image>>().add(image)
}

fn texture(width: u32, height: u32, texels: Vec<u8>, format: TextureFormat) -> Image {
    Image::new(
        Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        texels,
        format,
        RenderAssetUsages::all(),
    )
}

/// A camera at the origin looking down −z with an orthographic view of [−1, 1]², so that a
/// 2 × 2 rectangle at z = −1 fills the image exactly.
fn orthographic_app(size: u32, tracer: PathTracer) -> TestApp {
    let mut t = test_app(UVec2::splat(size), Vec3::ZERO, Vec3::NEG_Z, tracer);
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(Projection::Orthographic(OrthographicProjection {
            scaling_mode: ScalingMode::Fixed {
                width: 2.0,
                height: 2.0,
            },
            ..OrthographicProjection::default_3d()
        }));
    t
}

/// A white metal sphere under uniform radiance 1 reflects exactly 1 at every roughness once
/// the multiple-scattering compensation restores what single scattering loses.
#[test]
fn white_metal_furnace_is_one_at_every_roughness() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.0, 2.2),
        Vec3::ZERO,
        PathTracer {
            max_bounces: 8,
            ..default()
        },
    );
    t.app.insert_resource(ClearColor(Color::WHITE));
    let (_, material) = spawn_mesh(
        &mut t.app,
        Sphere::new(1.0).mesh().ico(8).unwrap(),
        StandardMaterial {
            base_color: Color::WHITE,
            metallic: 1.0,
            ..default()
        },
        Transform::default(),
    );
    for roughness in [0.1, 0.5, 1.0] {
        t.app
            .world_mut()
            .resource_mut::<Assets<StandardMaterial>>()
            .get_mut(&material)
            .unwrap()
            .perceptual_roughness = roughness;
        let image = render(&mut t.app, t.camera, 64).unwrap();
        let (mean, sigma) = image.mean_luminance();
        assert!(
            (mean - 1.0).abs() <= 0.01 + 4.0 * sigma,
            "roughness {roughness}: {mean} (σ = {sigma})"
        );
    }
}

/// Looks through a glass slab of IOR 1.5 at an emitter of radiance 1 at normal incidence:
/// every internal reflection adds up to T = (1 − R)² e^(−σd) / (1 − R² e^(−2σd)), with
/// R = ((n − 1)/(n + 1))² and σ the absorption over thickness d.
#[test]
fn glass_slab_transmits_the_fresnel_series_and_beer_lambert() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 24,
        russian_roulette_depth: 0,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.0, 4.0),
        Vec3::ZERO,
        tracer,
    );
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(Projection::Perspective(PerspectiveProjection {
            fov: 0.05,
            ..default()
        }));
    t.app.insert_resource(ClearColor(Color::BLACK));
    spawn_mesh(
        &mut t.app,
        Rectangle::new(20.0, 20.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(1.0, 1.0, 1.0),
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.0, -2.0),
    );
    let thickness = 0.2;
    let (_, glass) = spawn_mesh(
        &mut t.app,
        Cuboid::new(3.0, 3.0, thickness).mesh().build(),
        StandardMaterial {
            base_color: Color::WHITE,
            specular_transmission: 1.0,
            perceptual_roughness: 0.0,
            ior: 1.5,
            thickness,
            ..default()
        },
        Transform::default(),
    );
    let r: f32 = ((1.5 - 1.0) / (1.5 + 1.0) as f32).powi(2);
    let series = |a: f32| (1.0 - r).powi(2) * a / (1.0 - r * r * a * a);

    let image = render(&mut t.app, t.camera, 16).unwrap();
    let (mean, sigma) = region_mean(&image, centre(16, 4));
    let expected = series(1.0);
    assert!(
        (mean.x - expected).abs() <= 4.0 * sigma + 1e-4,
        "clear slab: {mean} vs {expected} (σ = {sigma})"
    );

    // Absorption: attenuation_color is what survives attenuation_distance of travel.
    let attenuation = Vec3::new(0.5, 0.8, 0.25);
    {
        let mut materials = t.app.world_mut().resource_mut::<Assets<StandardMaterial>>();
        let mut m = materials.get_mut(&glass).unwrap();
        m.attenuation_color = Color::linear_rgb(attenuation.x, attenuation.y, attenuation.z);
        m.attenuation_distance = thickness;
    }
    let image = render(&mut t.app, t.camera, 16).unwrap();
    let (mean, sigma) = region_mean(&image, centre(16, 4));
    for c in 0..3 {
        let expected = series(attenuation[c]);
        assert!(
            (mean[c] - expected).abs() <= 4.0 * sigma + 1e-4,
            "channel {c}: {} vs {expected}",
            mean[c]
        );
    }

    // A thin-walled sheet (thickness 0) is the same two interfaces without a volume between.
    {
        let mut materials = t.app.world_mut().resource_mut::<Assets<StandardMaterial>>();
        let mut m = materials.get_mut(&glass).unwrap();
        m.attenuation_distance = f32::INFINITY;
        m.thickness = 0.0;
    }
    let image = render(&mut t.app, t.camera, 16).unwrap();
    let (mean, sigma) = region_mean(&image, centre(16, 4));
    // The slab's two faces are now two sheets, each transmitting (1 − R)/(1 + R).
    let sheet = (1.0 - r) / (1.0 + r);
    let two_sheets = sheet * sheet / (1.0 - (1.0 - sheet).powi(2));
    assert!(
        (mean.x - two_sheets).abs() <= 4.0 * sigma + 1e-4,
        "two sheets: {} vs {two_sheets}",
        mean.x
    );
}

/// A thin sheet with diffuse transmission, in front of an emitter that fills its back
/// hemisphere, shows base · diffuse_transmission of the emitter's radiance.
#[test]
fn diffuse_transmission_passes_its_share() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::ZERO,
        PathTracer {
            max_bounces: 4,
            ..default()
        },
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    spawn_mesh(
        &mut t.app,
        Rectangle::new(2000.0, 2000.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(1.0, 1.0, 1.0),
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.0, -0.5),
    );
    spawn_mesh(
        &mut t.app,
        Rectangle::new(50.0, 50.0).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.8, 0.8, 0.8),
            diffuse_transmission: 0.75,
            ..lambert()
        },
        Transform::default(),
    );
    let image = render(&mut t.app, t.camera, 64).unwrap();
    let (mean, sigma) = image.mean_luminance();
    let expected = 0.8 * 0.75;
    // The emitter subtends all but 0.05 % of the back hemisphere's projected solid angle.
    assert!(
        (mean - expected).abs() <= 4.0 * sigma + 1e-3,
        "{mean} vs {expected} (σ = {sigma})"
    );
}

/// An unlit quad with a nearest-filtered sRGB texture fills an orthographic view: every pixel
/// shows its texel's linear value exactly (unlit radiance is base colour over exposure, so the
/// displayed value equals raster's), and the address modes and `uv_transform` place texels as
/// wgpu's samplers would.
#[test]
fn textured_quad_shows_its_texels_with_every_address_mode() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = 32;
    let mut t = orthographic_app(size, PathTracer::default());
    // 4 × 4 texels, each a distinct colour.
    let texels: Vec<u8> = (0..16u8)
        .flat_map(|i| [i * 16, 255 - i * 16, (i * 37) % 255, 255])
        .collect();
    let mut image = texture(4, 4, texels.clone(), TextureFormat::Rgba8UnormSrgb);
    image.sampler = ImageSampler::Descriptor(ImageSamplerDescriptor {
        mag_filter: ImageFilterMode::Nearest,
        address_mode_u: ImageAddressMode::Repeat,
        address_mode_v: ImageAddressMode::MirrorRepeat,
        ..default()
    });
    let handle = add_image(&mut t.app, image);
    let (_, material) = spawn_mesh(
        &mut t.app,
        Rectangle::new(2.0, 2.0).mesh().build(),
        StandardMaterial {
            base_color_texture: Some(handle),
            unlit: true,
            ..default()
        },
        Transform::from_xyz(0.0, 0.0, -1.0),
    );
    let exposure = bevy::camera::Exposure::default().exposure();
    let srgb = |v: u8| Color::srgb_u8(v, 0, 0).to_linear().red;
    let texel = |i: usize, j: usize| {
        let k = (j * 4 + i) * 4;
        Vec3::new(srgb(texels[k]), srgb(texels[k + 1]), srgb(texels[k + 2]))
    };
    let check = |image: &RenderedImage, expect: &dyn Fn(u32, u32) -> Vec3, what: &str| {
        for y in 0..size {
            for x in 0..size {
                let got = image.radiance[(y * size + x) as usize] * exposure;
                let want = expect(x, y);
                assert!(
                    (got - want).abs().max_element() < 2e-4,
                    "{what}: pixel ({x}, {y}) is {got}, texel says {want}"
                );
            }
        }
    };

    let first = render(&mut t.app, t.camera, 1).unwrap();
    check(
        &first,
        &|x, y| texel((x / 8) as usize, (y / 8) as usize),
        "plain",
    );
    // Deterministic: the same frame again is the same to the bit.
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .reset = true;
    let again = render(&mut t.app, t.camera, 1).unwrap();
    assert_eq!(first.radiance, again.radiance);

    // uv × 2: u repeats, v mirrors.
    t.app
        .world_mut()
        .resource_mut::<Assets<StandardMaterial>>()
        .get_mut(&material)
        .unwrap()
        .uv_transform = Affine2::from_scale(Vec2::splat(2.0));
    let tiled = render(&mut t.app, t.camera, 1).unwrap();
    check(
        &tiled,
        &|x, y| {
            let (i, j) = ((x / 4) % 4, y / 4);
            let j = if j < 4 { j } else { 7 - j };
            texel(i as usize, j as usize)
        },
        "repeat × mirror",
    );
}

/// Bilinear filtering of a linear two-texel texture is a ramp between the texel centres,
/// clamped beyond them; the jittered samples average to the ramp at each pixel's centre.
#[test]
fn bilinear_filtering_ramps_between_texel_centres() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = 32;
    let mut t = orthographic_app(size, PathTracer::default());
    let handle = add_image(
        &mut t.app,
        texture(
            2,
            1,
            vec![0, 0, 0, 255, 255, 255, 255, 255],
            TextureFormat::Rgba8Unorm,
        ),
    );
    spawn_mesh(
        &mut t.app,
        Rectangle::new(2.0, 2.0).mesh().build(),
        StandardMaterial {
            base_color_texture: Some(handle),
            unlit: true,
            ..default()
        },
        Transform::from_xyz(0.0, 0.0, -1.0),
    );
    let exposure = bevy::camera::Exposure::default().exposure();
    let image = render(&mut t.app, t.camera, 64).unwrap();
    for x in 0..size {
        let u = (x as f32 + 0.5) / size as f32;
        let want = ((u - 0.25) / 0.5).clamp(0.0, 1.0);
        // Clamped pixels straddling a texel centre are not linear over their footprint.
        if (u - 0.25).abs() < 1.0 / size as f32 || (u - 0.75).abs() < 1.0 / size as f32 {
            continue;
        }
        let p = (size / 2 * size + x) as usize;
        let got = image.radiance[p].x * exposure;
        let sigma = (image.luminance_variance(p) / image.samples as f32).sqrt() * exposure;
        assert!(
            (got - want).abs() <= 4.0 * sigma + 1e-3,
            "column {x}: {got} vs {want}"
        );
    }
}

/// A Lambert plane whose normal map tilts the normal by 40° under a light straight above
/// reflects ρ E cos 40° / π; a normal map pointing into the surface falls back to the geometric
/// normal instead of sending light below it.
#[test]
fn normal_map_tilts_the_shading_normal() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 3.0, 0.0),
        Vec3::ZERO,
        PathTracer {
            max_bounces: 1,
            ..default()
        },
    );
    t.app
        .world_mut()
        .get_mut::<Transform>(t.camera)
        .unwrap()
        .rotation = Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    let illuminance = 1000.0;
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app.world_mut().spawn((
        DirectionalLight {
            illuminance,
            shadow_maps_enabled: false,
            ..default()
        },
        Transform::default().looking_to(Vec3::NEG_Y, Vec3::Z),
    ));
    let encode = |v: f32| ((v * 0.5 + 0.5) * 255.0).round() as u8;
    let tilt = 40f32.to_radians();
    let map = [encode(tilt.sin()), encode(0.0), encode(tilt.cos()), 255];
    let handle = add_image(
        &mut t.app,
        texture(1, 1, map.to_vec(), TextureFormat::Rgba8Unorm),
    );
    let rho = 0.5;
    let (_, material) = spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(20.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(rho, rho, rho),
            normal_map_texture: Some(handle),
            ..lambert()
        },
        Transform::default(),
    );
    // The expected cosine of the normal the shader decodes from the 8-bit texel.
    let decoded = Vec3::new(map[0] as f32, map[1] as f32, map[2] as f32) / 255.0 * 2.0 - 1.0;
    let cos = decoded.normalize().z;
    let image = render(&mut t.app, t.camera, 4).unwrap();
    let (mean, _) = image.mean_luminance();
    let expected = rho * illuminance * cos / std::f32::consts::PI;
    assert!(
        (mean - expected).abs() <= 1e-3 * expected,
        "tilted: {mean} vs {expected}"
    );

    let inverted = add_image(
        &mut t.app,
        texture(1, 1, vec![128, 128, 0, 255], TextureFormat::Rgba8Unorm),
    );
    t.app
        .world_mut()
        .resource_mut::<Assets<StandardMaterial>>()
        .get_mut(&material)
        .unwrap()
        .normal_map_texture = Some(inverted);
    let image = render(&mut t.app, t.camera, 4).unwrap();
    assert_finite(image.radiance.iter().copied(), "inverted normal map");
    let (mean, _) = image.mean_luminance();
    let expected = rho * illuminance / std::f32::consts::PI;
    assert!(
        (mean - expected).abs() <= 1e-3 * expected,
        "inverted: {mean} vs {expected}"
    );
}

/// Alpha modes and culling in front of an emitter of radiance 1: a masked texel below the
/// cutoff lets the ray through, one above it stops it; a blended surface of alpha a lets 1 − a
/// through on average; a culled face is invisible to the camera.
#[test]
fn alpha_and_culling_let_the_camera_see_through() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = 16;
    let mut t = orthographic_app(
        size,
        PathTracer {
            max_bounces: 2,
            ..default()
        },
    );
    spawn_mesh(
        &mut t.app,
        Rectangle::new(4.0, 4.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(1.0, 1.0, 1.0),
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.0, -3.0),
    );
    // Left half of the texture transparent, right half opaque.
    let handle = add_image(
        &mut t.app,
        texture(
            2,
            1,
            vec![0, 0, 0, 0, 0, 0, 0, 255],
            TextureFormat::Rgba8Unorm,
        ),
    );
    let (quad, material) = spawn_mesh(
        &mut t.app,
        Rectangle::new(2.0, 2.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            base_color_texture: Some(handle),
            alpha_mode: AlphaMode::Mask(0.5),
            reflectance: 0.0,
            ..default()
        },
        Transform::from_xyz(0.0, 0.0, -1.0),
    );
    let image = render(&mut t.app, t.camera, 4).unwrap();
    for y in 0..size {
        for x in 0..size {
            let v = image.radiance[(y * size + x) as usize].x;
            // Bilinear alpha crosses the cutoff half-way between the texel centres.
            let want = if x < size / 2 { 1.0 } else { 0.0 };
            if x == size / 2 - 1 || x == size / 2 {
                continue;
            }
            assert_eq!(v, want, "mask: pixel ({x}, {y})");
        }
    }

    {
        let mut materials = t.app.world_mut().resource_mut::<Assets<StandardMaterial>>();
        let mut m = materials.get_mut(&material).unwrap();
        m.base_color_texture = None;
        m.base_color = Color::linear_rgba(0.0, 0.0, 0.0, 0.3);
        m.alpha_mode = AlphaMode::Blend;
    }
    let image = render(&mut t.app, t.camera, 64).unwrap();
    let (mean, sigma) = image.mean_luminance();
    assert!(
        (mean - 0.7).abs() <= 4.0 * sigma,
        "blend: {mean} vs 0.7 (σ = {sigma})"
    );

    {
        let mut materials = t.app.world_mut().resource_mut::<Assets<StandardMaterial>>();
        let mut m = materials.get_mut(&material).unwrap();
        m.base_color = Color::BLACK;
        m.alpha_mode = AlphaMode::Opaque;
        m.cull_mode = Some(Face::Front);
    }
    // Culls `face` of the quad and checks that every pixel shows `want` (1: the light behind
    // it, 0: the black quad).
    let culls = |t: &mut TestApp, face: Face, want: f32, what: &str| {
        t.app
            .world_mut()
            .resource_mut::<Assets<StandardMaterial>>()
            .get_mut(&material)
            .unwrap()
            .cull_mode = Some(face);
        let image = render(&mut t.app, t.camera, 4).unwrap();
        assert!(image.radiance.iter().all(|l| l.x == want), "{what}");
    };
    culls(
        &mut t,
        Face::Front,
        1.0,
        "a culled front face still blocks the camera",
    );
    culls(
        &mut t,
        Face::Back,
        0.0,
        "the front face of a back-culled quad is not opaque",
    );

    // A mirroring transform flips the winding raster sees on screen, and with it the face it
    // culls (which is why Bevy's glTF loader gives mirrored nodes `cull_mode: Front`).
    t.app
        .world_mut()
        .get_mut::<Transform>(quad)
        .unwrap()
        .scale
        .x = -1.0;
    culls(
        &mut t,
        Face::Back,
        1.0,
        "a mirrored back-culled quad still blocks the camera",
    );
    culls(
        &mut t,
        Face::Front,
        0.0,
        "a mirrored front-culled quad is not opaque",
    );

    // The same once the quad, standing still, has merged with the background into one BVH in
    // world space (`scene::merge`), where the mirroring is in the triangles' winding and the
    // faces to cull come from each source's material.
    merge_static(&mut t.app, true, 2);
    culls(
        &mut t,
        Face::Front,
        0.0,
        "a merged mirrored front-culled quad is not opaque",
    );
    culls(
        &mut t,
        Face::Back,
        1.0,
        "a merged mirrored back-culled quad still blocks the camera",
    );
    assert_eq!(
        t.app
            .world()
            .get::<PathTracerStats>(t.camera)
            .unwrap()
            .merged_instances,
        2,
        "the quad left the merged BVH"
    );
}

/// Every extreme material: a mirror, a rough surface of full reflectance, a black metal, clear
/// glass, frosted diffuse transmission, and a normal map pointing into the surface.
pub fn hard_materials(app: &mut App) -> Vec<StandardMaterial> {
    let inverted = add_image(
        app,
        texture(1, 1, vec![128, 128, 0, 255], TextureFormat::Rgba8Unorm),
    );
    vec![
        StandardMaterial {
            metallic: 1.0,
            perceptual_roughness: 0.0,
            ..default()
        },
        StandardMaterial {
            perceptual_roughness: 1.0,
            reflectance: 1.0,
            ..default()
        },
        StandardMaterial {
            base_color: Color::BLACK,
            metallic: 1.0,
            ..default()
        },
        StandardMaterial {
            specular_transmission: 1.0,
            perceptual_roughness: 0.0,
            thickness: 1.0,
            ..default()
        },
        StandardMaterial {
            specular_transmission: 1.0,
            diffuse_transmission: 0.5,
            perceptual_roughness: 1.0,
            ..default()
        },
        StandardMaterial {
            normal_map_texture: Some(inverted),
            perceptual_roughness: 0.2,
            ..default()
        },
    ]
}

/// Every extreme material at once, under a point light, a sun and a sky, seen at grazing
/// angles: the image is finite and no sample was rejected.
#[test]
fn hard_materials_render_without_nan() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::new(32, 16),
        Vec3::new(0.0, 0.15, 6.0),
        Vec3::new(0.0, 0.0, 0.0),
        PathTracer {
            max_bounces: 12,
            ..default()
        },
    );
    t.app
        .insert_resource(ClearColor(Color::linear_rgb(0.3, 0.4, 0.5)));
    t.app.world_mut().spawn((
        PointLight {
            intensity: 1e5,
            radius: 0.0,
            ..default()
        },
        Transform::from_xyz(0.0, 3.0, 2.0),
    ));
    t.app.world_mut().spawn((
        DirectionalLight::default(),
        Transform::default().looking_to(Vec3::new(0.2, -1.0, -0.3), Vec3::Y),
    ));
    let materials = hard_materials(&mut t.app);
    for (i, m) in materials.into_iter().enumerate() {
        spawn_mesh(
            &mut t.app,
            Sphere::new(0.4).mesh().uv(24, 12),
            m,
            Transform::from_xyz(i as f32 - 2.5, 0.4, 0.0),
        );
    }
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(50.0)).mesh().build(),
        StandardMaterial {
            perceptual_roughness: 0.0,
            metallic: 0.5,
            ..default()
        },
        Transform::default(),
    );
    let image = render(&mut t.app, t.camera, 16).unwrap();
    assert_finite(image.radiance.iter().copied(), "hard materials");
    assert!(
        image.rejected.iter().all(|&r| r == 0),
        "samples were rejected"
    );
    assert!(image.radiance.iter().any(|l| luminance(*l) > 0.0));
}

/// An emitter of 10²⁰ nits is finite, but its squared luminance is not, and a long run would
/// overflow its radiance sum into ∞ − ∞ = NaN in the compensated sum: its samples are rejected
/// and counted instead, and the image and its error estimate stay finite.
#[test]
fn overbright_samples_are_rejected_rather_than_overflowing_the_sums() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::new(8, 8),
        Vec3::new(0.0, 0.0, 3.0),
        Vec3::ZERO,
        PathTracer {
            max_bounces: 1,
            ..default()
        },
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Z, Vec2::splat(10.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(1e20, 1e20, 1e20),
            ..lambert()
        },
        Transform::default(),
    );
    let image = render(&mut t.app, t.camera, 8).unwrap();
    assert_finite(image.radiance.iter().copied(), "overbright emitter");
    assert!(
        image.luminance_second_moment.iter().all(|m| m.is_finite()),
        "the squared-luminance sums overflowed"
    );
    assert!(
        image.rejected.iter().all(|&r| r == image.samples),
        "every sample sees the emitter: {:?}",
        &image.rejected[..8]
    );
}

/// Toggling raster ⇄ path traced keeps the look: three spheres (plastic, metal, rough
/// dielectric) under one directional light, direct light only (no environment, no ambient), so
/// both renderers evaluate the same integral. Their mean brightness per sphere agrees within
/// 5 %, about the smallest change a viewer notices side by side; what remains is Burley
/// diffuse (raster) against Lambert, and raster's DFG table against ours. docs/MATERIALS.md
/// quotes the measured differences.
#[test]
fn raster_and_path_tracer_agree_on_materials_under_one_light() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(96, 32);
    let mut t = test_app(
        size,
        Vec3::new(0.0, 0.0, 6.0),
        Vec3::ZERO,
        PathTracer {
            max_bounces: 1,
            ..default()
        },
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    t.app.world_mut().spawn((
        DirectionalLight {
            illuminance: 3000.0,
            shadow_maps_enabled: false,
            ..default()
        },
        Transform::default().looking_to(Vec3::new(-0.3, -0.4, -1.0), Vec3::Y),
    ));
    let spheres = [
        StandardMaterial {
            base_color: Color::srgb(0.8, 0.3, 0.2),
            perceptual_roughness: 0.5,
            ..default()
        },
        StandardMaterial {
            base_color: Color::srgb(0.9, 0.8, 0.5),
            metallic: 1.0,
            perceptual_roughness: 0.5,
            ..default()
        },
        StandardMaterial {
            base_color: Color::srgb(0.3, 0.5, 0.8),
            perceptual_roughness: 1.0,
            ..default()
        },
    ];
    for (i, m) in spheres.into_iter().enumerate() {
        spawn_mesh(
            &mut t.app,
            Sphere::new(0.9).mesh().uv(64, 32),
            m,
            Transform::from_xyz((i as f32 - 1.0) * 2.0, 0.0, 0.0),
        );
    }
    let exposure = bevy::camera::Exposure::default().exposure();
    let traced = render(&mut t.app, t.camera, 64).unwrap();
    let raster = settled_raster(&mut t, |p| {
        p.chunks_exact(4).filter(|p| p[0] > 10).count() > 100
    });
    let srgb = |v: u8| Color::srgb_u8(v, 0, 0).to_linear().red;
    for sphere in 0..3u32 {
        let (mut sum_traced, mut sum_raster) = (Vec3::ZERO, Vec3::ZERO);
        for y in 0..size.y {
            for x in sphere * 32..(sphere + 1) * 32 {
                let i = (y * size.x + x) as usize;
                sum_traced += traced.radiance[i] * exposure;
                sum_raster += Vec3::new(
                    srgb(raster[4 * i]),
                    srgb(raster[4 * i + 1]),
                    srgb(raster[4 * i + 2]),
                );
            }
        }
        let (a, b) = (luminance(sum_traced), luminance(sum_raster));
        println!(
            "sphere {sphere}: traced {a:.2}, raster {b:.2}, difference {:+.1} %",
            100.0 * (b - a) / a
        );
        assert!(
            (a - b).abs() <= 0.05 * a,
            "sphere {sphere}: traced {a} vs raster {b}"
        );
    }
}

/// Hundreds of textures of mixed sizes in one scene: a 16 × 16 grid of quads, each with its own
/// nearest-filtered texture (1 to 32 texels a side, half sRGB base colours on unlit quads, half
/// emissive textures), all packed into the atlas. Each quad's centre shows its own texture's
/// centre texel, so every placement and lookup is right.
#[test]
fn hundreds_of_textures_pack_and_sample_correctly() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (cells, pixels_per_cell) = (16u32, 4u32);
    let size = cells * pixels_per_cell;
    let mut t = orthographic_app(size, PathTracer::default());
    let exposure = bevy::camera::Exposure::default().exposure();
    let mut expected = Vec::new();
    for cell in 0..cells * cells {
        let side = 1 << (cell % 6);
        let (w, h) = (side, (side >> (cell % 3)).max(1));
        // The middle half of the texture, which a pixel in the middle of the quad sees whatever
        // its jitter, holds the texture's own colour; the rest varies per texel.
        let middle = |x: u32, n: u32| x >= n / 4 && x < (3 * n).div_ceil(4);
        let value = move |x: u32, y: u32| {
            let v = if middle(x, w) && middle(y, h) {
                (cell * 37) % 256
            } else {
                (cell * 37 + x * 11 + y * 5 + 128) % 256
            };
            [v as u8, (255 - v) as u8, ((cell * 13) % 256) as u8, 255]
        };
        let texels: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).flat_map(move |x| value(x, y)))
            .collect();
        let emissive = cell % 2 == 1;
        let format = if emissive {
            TextureFormat::Rgba8Unorm
        } else {
            TextureFormat::Rgba8UnormSrgb
        };
        let mut image = texture(w, h, texels, format);
        image.sampler = ImageSampler::Descriptor(ImageSamplerDescriptor {
            mag_filter: ImageFilterMode::Nearest,
            ..default()
        });
        let handle = add_image(&mut t.app, image);
        let centre = value(w / 2, h / 2);
        let decode = |v: u8| {
            if emissive {
                v as f32 / 255.0
            } else {
                Color::srgb_u8(v, 0, 0).to_linear().red
            }
        };
        expected.push(Vec3::new(
            decode(centre[0]),
            decode(centre[1]),
            decode(centre[2]),
        ));
        let material = if emissive {
            StandardMaterial {
                base_color: Color::BLACK,
                emissive: LinearRgba::rgb(1.0, 1.0, 1.0) / exposure,
                emissive_texture: Some(handle),
                ..lambert()
            }
        } else {
            StandardMaterial {
                base_color_texture: Some(handle),
                unlit: true,
                ..default()
            }
        };
        let quad = 2.0 / cells as f32;
        let (i, j) = (cell % cells, cell / cells);
        spawn_mesh(
            &mut t.app,
            Rectangle::new(quad, quad).mesh().build(),
            material,
            Transform::from_xyz(
                -1.0 + (i as f32 + 0.5) * quad,
                1.0 - (j as f32 + 0.5) * quad,
                -1.0,
            ),
        );
    }
    let image = render(&mut t.app, t.camera, 1).unwrap();
    for cell in 0..cells * cells {
        let (i, j) = (cell % cells, cell / cells);
        // The pixel just right of and below the quad's centre sees only the middle half.
        let (x, y) = (
            i * pixels_per_cell + pixels_per_cell / 2,
            j * pixels_per_cell + pixels_per_cell / 2,
        );
        let got = image.radiance[(y * size + x) as usize] * exposure;
        let want = expected[cell as usize];
        assert!(
            (got - want).abs().max_element() < 1e-3 * want.max_element().max(1.0),
            "cell {cell}: {got} vs {want}"
        );
    }
}
