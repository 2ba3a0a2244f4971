//! Shared scaffolding: a headless app with a camera that renders to an image.

use bevy::app::Plugins;
use bevy::camera::RenderTarget;
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::prelude::*;
use bevy_path_tracer::diagnostics::PathTracerDiagnosticsPlugin;
use bevy_path_tracer::offline::{headless_app_with, image_target};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::testing::GpuScene;
use std::sync::Mutex;

/// GPU tests share one device and two cores; running them one at a time keeps each fast and
/// their timings meaningful.
pub static GPU: Mutex<()> = Mutex::new(());

pub struct TestApp {
    pub app: App,
    pub camera: Entity,
    pub target: Handle<Image>,
}

/// A headless app whose camera sits at `eye` looking at `target`, renders `size` pixels to an
/// image with no tonemapping and no MSAA, and path traces with `tracer`.
pub fn test_app(size: UVec2, eye: Vec3, look_at: Vec3, tracer: PathTracer) -> TestApp {
    test_app_with(size, eye, look_at, tracer, ())
}

/// [`test_app`] with further plugins.
pub fn test_app_with<M>(
    size: UVec2,
    eye: Vec3,
    look_at: Vec3,
    tracer: PathTracer,
    plugins: impl Plugins<M>,
) -> TestApp {
    let mut app = headless_app_with((PathTracerDiagnosticsPlugin, plugins));
    // Bevy's default ambient light (80 nits) would light every escaping bounce; tests that want
    // it set it themselves.
    app.insert_resource(bevy::light::GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    });
    let target = image_target(&mut app, size);
    let camera = app
        .world_mut()
        .spawn((
            Camera3d::default(),
            RenderTarget::Image(target.clone().into()),
            Transform::from_translation(eye).looking_at(look_at, Vec3::Y),
            Tonemapping::None,
            Msaa::Off,
            tracer,
        ))
        .id();
    TestApp {
        app,
        camera,
        target,
    }
}

/// Spawns a mesh with a fresh material.
pub fn spawn_mesh(
    app: &mut App,
    mesh: Mesh,
    material: StandardMaterial,
    transform: Transform,
) -> (Entity, Handle<StandardMaterial>) {
    let mesh = app.world_mut().resource_mut::<Assets<Mesh>>().add(mesh);
    let material = app
        .world_mut()
        .resource_mut::<Assets<StandardMaterial>>()
        .add(material);
    let entity = app
        .world_mut()
        .spawn((Mesh3d(mesh), MeshMaterial3d(material.clone()), transform))
        .id();
    (entity, material)
}

/// Runs frames until `done` holds for the render world's scene and no build is left, for up to
/// 120 s, then panics with `state`'s account of it. By time, not frames: a build queues on the
/// async compute pool behind shader compilation, which may take many fast frames on a CPU
/// driver.
fn run_until_scene(
    app: &mut App,
    state: impl Fn(&GpuScene) -> String,
    done: impl Fn(&GpuScene) -> bool,
) {
    let start = std::time::Instant::now();
    while start.elapsed().as_secs() < 120 {
        app.update();
        let scene = app
            .sub_app(bevy::render::RenderApp)
            .world()
            .resource::<GpuScene>();
        if done(scene) && !scene.building {
            return;
        }
    }
    let scene = app
        .sub_app(bevy::render::RenderApp)
        .world()
        .resource::<GpuScene>();
    panic!("after 120 s: {}", state(scene));
}

/// Sets whether static instances merge into one BVH ([`PathTracerSceneOptions`]) and runs
/// frames until the render world traces `merged` instances through it, with no build left.
pub fn merge_static(app: &mut App, enabled: bool, merged: u32) {
    app.world_mut()
        .resource_mut::<PathTracerSceneOptions>()
        .merge_static_instances = enabled;
    run_until_scene(
        app,
        |s| format!("{} instances merged, not {merged}", s.merged_instances),
        |s| s.merged_instances == merged,
    );
}

/// Sets [`PathTracerSceneOptions::axis_order_copies`] and runs frames until the render world's
/// scene has repacked its triangles accordingly.
pub fn set_axis_copies(app: &mut App, enabled: bool) {
    app.world_mut()
        .resource_mut::<PathTracerSceneOptions>()
        .axis_order_copies = enabled;
    run_until_scene(
        app,
        |s| {
            format!(
                "axis-order copies {}, not {enabled}",
                s.features.axis_order_copies
            )
        },
        |s| s.features.axis_order_copies == enabled,
    );
}

/// The scene features the render world's pipelines are compiled for now.
pub fn scene_features(app: &App) -> bevy_path_tracer::testing::SceneFeatures {
    app.sub_app(bevy::render::RenderApp)
        .world()
        .resource::<GpuScene>()
        .features
}

/// Sets the camera's light-sampling strategy and renders `samples` samples per pixel.
pub fn render_with(
    t: &mut TestApp,
    strategy: LightSampling,
    samples: u32,
) -> bevy_path_tracer::offline::RenderedImage {
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .light_sampling = strategy;
    bevy_path_tracer::offline::render(&mut t.app, t.camera, samples).unwrap()
}

/// A small deterministic generator for test inputs (SplitMix64).
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    pub fn unit_vector(&mut self) -> Vec3 {
        let z = 2.0 * self.f32() - 1.0;
        let phi = std::f32::consts::TAU * self.f32();
        let r = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new(r * phi.cos(), r * phi.sin(), z)
    }
}

/// Asserts that every value is finite.
pub fn assert_finite(values: impl IntoIterator<Item = Vec3>, what: &str) {
    for (i, v) in values.into_iter().enumerate() {
        assert!(v.is_finite(), "{what}: pixel {i} is {v}");
    }
}

/// Turns the path tracer off and runs frames until the raster image satisfies `shows` (raster
/// pipelines compile in the background), then a few more so it has settled. Returns its RGBA8
/// pixels. Panics if it never does, rather than comparing against a blank image.
pub fn settled_raster(t: &mut TestApp, shows: impl Fn(&[u8]) -> bool) -> Vec<u8> {
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .enabled = false;
    for _ in 0..2000 {
        t.app.update();
        let (_, pixels) =
            bevy_path_tracer::offline::read_image_target(&mut t.app, &t.target).unwrap();
        if shows(&pixels) {
            for _ in 0..3 {
                t.app.update();
            }
            return bevy_path_tracer::offline::read_image_target(&mut t.app, &t.target)
                .unwrap()
                .1;
        }
    }
    panic!("the raster image never showed the scene");
}

/// The base of a pure Lambert material: reflectance 0 removes the specular lobe (in raster as
/// well), and both faces are seen, as analytic scenes viewed from inside need.
pub fn lambert() -> StandardMaterial {
    StandardMaterial {
        reflectance: 0.0,
        cull_mode: None,
        double_sided: true,
        ..default()
    }
}

/// `../shared/scenes/envmaps/spiaggia_di_mondello_1k.hdr`, an equirectangular beach whose sun
/// carries half the power in about 50 of its 512 K texels, up to 72 704 times the mean.
pub fn beach_hdr() -> Image {
    use bevy::asset::RenderAssetUsages;
    use bevy::image::{CompressedImageFormats, ImageSampler, ImageType};
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/scenes/envmaps/spiaggia_di_mondello_1k.hdr"
    );
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    Image::from_buffer(
        &bytes,
        ImageType::Extension("hdr"),
        CompressedImageFormats::NONE,
        false,
        ImageSampler::Default,
        RenderAssetUsages::default(),
    )
    .unwrap()
}

/// A closed 2 m cube around a camera inside it (`size` pixels), whose walls reflect `rho`
/// (Lambert) and emit `le`: after n bounces every pixel sees le (1 − ρⁿ⁺¹) / (1 − ρ).
pub fn closed_emissive_box(size: UVec2, tracer: PathTracer, rho: Vec3, le: Vec3) -> TestApp {
    let mut t = test_app(
        size,
        Vec3::new(0.2, -0.1, 0.3),
        Vec3::new(1.0, 0.4, -1.0),
        tracer,
    );
    spawn_mesh(
        &mut t.app,
        Cuboid::new(2.0, 2.0, 2.0).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(rho.x, rho.y, rho.z),
            emissive: LinearRgba::rgb(le.x, le.y, le.z),
            ..lambert()
        },
        Transform::default(),
    );
    t
}
