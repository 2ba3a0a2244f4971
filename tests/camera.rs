//! Camera rays follow the raster projection exactly: the path-traced coverage of a polygon's
//! edges agrees with Bevy's rasteriser pixel for pixel.

use crate::common::{GPU, TestApp, lambert, settled_raster, spawn_mesh, test_app};
use bevy::camera::{CameraMainTextureUsages, Exposure, RenderTarget, Viewport};
use bevy::core_pipeline::{Core3d, Core3dSystems};
use bevy::pbr::{LightEntity, ViewLightEntities};
use bevy::prelude::*;
use bevy::render::{
    RenderApp, render_resource::TextureUsages, renderer::ViewQuery, sync_world::MainEntity,
    view::ViewTarget,
};
use bevy_path_tracer::offline::{read_image_target, render};
use bevy_path_tracer::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

/// For a straight edge through a pixel, the pixel centre is covered exactly when more than half
/// the pixel is, so raster coverage (sampled at centres) and path-traced coverage (the mean over
/// jittered samples) must agree about which side of 1/2 every edge pixel is on, up to the Monte
/// Carlo error of the coverage. A camera off by a fraction of a pixel fails this along the edges.
#[test]
fn path_traced_edges_land_on_raster_pixels() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(48, 32);
    let tracer = PathTracer {
        max_bounces: 0,
        ..default()
    };
    let mut t = test_app(
        size,
        Vec3::new(0.2, -0.1, 0.0),
        Vec3::new(0.2, -0.1, -1.0),
        tracer,
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    // Exposure 1: raster shows emissive unscaled, the path tracer scales radiance by exposure.
    t.app.world_mut().entity_mut(t.camera).insert(Exposure {
        ev100: (1.0f32 / 1.2).log2(),
    });
    let emission = 0.5;
    spawn_mesh(
        &mut t.app,
        Rectangle::new(1.6, 1.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(emission, emission, emission),
            reflectance: 0.0,
            unlit: false,
            ..lambert()
        },
        Transform::from_xyz(0.3, -0.15, -2.0).with_rotation(Quat::from_rotation_z(0.35)),
    );

    // Raster first: the same camera with the path tracer off, once the quad shows.
    let raster = settled_raster(&mut t, |p| p.chunks_exact(4).any(|p| p[0] > 127));
    assert_eq!(raster.len(), (4 * size.x * size.y) as usize);
    let samples = 256;
    let image = render(&mut t.app, t.camera, samples).unwrap();

    let sigma_max = (0.25f32 / samples as f32).sqrt();
    let (mut inside, mut outside, mut edge) = (0, 0, 0);
    for y in 0..size.y {
        for x in 0..size.x {
            let i = (y * size.x + x) as usize;
            let covered = raster[4 * i] > 127;
            let coverage = image.radiance[i].x / emission;
            assert!(
                (-1e-6..=1.0 + 1e-5).contains(&coverage),
                "pixel ({x}, {y}): coverage {coverage}"
            );
            if covered {
                inside += 1;
                assert!(
                    coverage > 0.5 - 4.0 * sigma_max,
                    "pixel ({x}, {y}) raster-covered, traced {coverage}"
                );
            } else {
                outside += 1;
                assert!(
                    coverage < 0.5 + 4.0 * sigma_max,
                    "pixel ({x}, {y}) raster-empty, traced {coverage}"
                );
            }
            if coverage > 0.05 && coverage < 0.95 {
                edge += 1;
            }
        }
    }
    assert!(
        inside > 200 && outside > 200 && edge > 40,
        "{inside} in, {outside} out, {edge} on edges"
    );
}

/// Runs of Bevy's main-pass set, counted by a system placed in it, and the sun's shadow
/// cascades the camera's view listed in the last frame, which Bevy's shadow passes render.
#[derive(Resource, Clone, Default)]
struct RasterWork {
    main_passes: Arc<AtomicU32>,
    cascades: Arc<AtomicU32>,
}

/// A traced view's image replaces the raster one, so Bevy's prepass and main pass do not run
/// for it in the frames the trace draws; they run again as soon as the view shows raster. The
/// target still looks as it does under raster: the clear colour around the camera's viewport,
/// and the traced image inside it. The sun's shadow cascades, which only the main pass reads,
/// are not rendered either.
#[test]
fn traced_views_skip_the_raster_passes_and_still_clear_around_their_viewport() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(32, 24);
    let tracer = PathTracer {
        max_bounces: 0,
        ..default()
    };
    let mut t = test_app(size, Vec3::ZERO, Vec3::NEG_Z, tracer);
    let (corner, inner) = (UVec2::new(8, 4), UVec2::new(16, 12));
    t.app
        .insert_resource(ClearColor(Color::srgb(0.0, 0.0, 1.0)));
    t.app.world_mut().entity_mut(t.camera).insert((
        Camera {
            viewport: Some(Viewport {
                physical_position: corner,
                physical_size: inner,
                ..default()
            }),
            ..default()
        },
        Exposure {
            ev100: (1.0f32 / 1.2).log2(),
        },
    ));
    // An emissive wall filling the view: red in the traced image.
    spawn_red_wall(&mut t.app);
    t.app.world_mut().spawn((
        DirectionalLight {
            shadow_maps_enabled: true,
            ..default()
        },
        Transform::default().looking_to(Vec3::new(0.3, -1.0, -0.5), Vec3::Y),
    ));
    let work = RasterWork::default();
    let render_app = t.app.sub_app_mut(RenderApp);
    render_app.insert_resource(work.clone());
    render_app.add_systems(
        Core3d,
        (
            (|work: Res<RasterWork>| {
                work.main_passes.fetch_add(1, Ordering::Relaxed);
            })
            .in_set(Core3dSystems::MainPass),
            (|work: Res<RasterWork>,
              view: ViewQuery<&ViewLightEntities>,
              lights: Query<&LightEntity>| {
                let cascades = view
                    .into_inner()
                    .lights
                    .iter()
                    .filter(|&&e| matches!(lights.get(e), Ok(LightEntity::Directional { .. })))
                    .count();
                work.cascades.store(cascades as u32, Ordering::Relaxed);
            })
            .before(Core3dSystems::MainPass),
        ),
    );
    let runs = &work.main_passes;
    let mut frames = 0;
    while stats(&t).samples < 2 {
        t.app.update();
        frames += 1;
        assert!(frames < 2000, "the view never traced");
    }
    let before = runs.load(Ordering::Relaxed);
    let traced_before = stats(&t).samples;
    for _ in 0..5 {
        t.app.update();
    }
    assert!(stats(&t).samples > traced_before, "tracing stopped");
    assert_eq!(
        runs.load(Ordering::Relaxed),
        before,
        "the main pass ran for a view the trace draws"
    );
    assert_eq!(
        work.cascades.load(Ordering::Relaxed),
        0,
        "cascades of a traced view"
    );
    let (_, pixels) = read_image_target(&mut t.app, &t.target).unwrap();
    assert_red_in_blue(&pixels, size, corner, inner);
    // Raster again: the main pass runs every frame, and the viewport's surroundings are the same.
    let raster = settled_raster(&mut t, |p| p.chunks_exact(4).any(|p| p[0] > 0));
    let outside = |p: &[u8]| {
        p.chunks_exact(4)
            .enumerate()
            .filter(|(i, _)| {
                let (x, y) = (*i as u32 % size.x, *i as u32 / size.x);
                !((corner.x..corner.x + inner.x).contains(&x)
                    && (corner.y..corner.y + inner.y).contains(&y))
            })
            .map(|(_, p)| [p[0], p[1], p[2]])
            .collect::<Vec<_>>()
    };
    assert_eq!(outside(&raster), outside(&pixels), "around the viewport");
    let before = runs.load(Ordering::Relaxed);
    for _ in 0..5 {
        t.app.update();
    }
    assert_eq!(runs.load(Ordering::Relaxed), before + 5, "raster frames");
    assert_eq!(
        work.cascades.load(Ordering::Relaxed),
        4,
        "cascades of a raster view"
    );

    // Traced again, then the viewport moves: accumulation restarts and the trace draws the very
    // next frame, with no raster pass in between; the old viewport's pixels show the clear colour
    // and the new ones the traced image at once.
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .enabled = true;
    let mut frames = 0;
    while stats(&t).samples < 2 {
        t.app.update();
        frames += 1;
        assert!(frames < 2000, "the view never traced again");
    }
    let moved = UVec2::new(16, 12);
    t.app
        .world_mut()
        .get_mut::<Camera>(t.camera)
        .unwrap()
        .viewport
        .as_mut()
        .unwrap()
        .physical_position = moved;
    let (resets_before, runs_before) = (stats(&t).resets, runs.load(Ordering::Relaxed));
    for _ in 0..5 {
        t.app.update();
    }
    assert!(
        stats(&t).resets > resets_before,
        "moving the viewport restarted nothing"
    );
    assert_eq!(
        runs.load(Ordering::Relaxed),
        runs_before,
        "the main pass ran when the viewport moved"
    );
    let (_, pixels) = read_image_target(&mut t.app, &t.target).unwrap();
    assert_red_in_blue(&pixels, size, moved, inner);
}

/// The camera's accumulation statistics, as the main world last received them.
fn stats(t: &TestApp) -> PathTracerStats {
    t.app
        .world()
        .get::<PathTracerStats>(t.camera)
        .unwrap()
        .clone()
}

/// An emissive wall filling the view of a camera at the origin looking down −z: red at linear
/// 0.8 times the camera's exposure, in the traced image and in raster alike.
fn spawn_red_wall(app: &mut App) {
    spawn_mesh(
        app,
        Rectangle::new(20.0, 20.0).mesh().build(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(0.8, 0.0, 0.0),
            // Raster leaves emissive unexposed by default; the trace always exposes it.
            emissive_exposure_weight: 1.0,
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.0, -2.0),
    );
}

/// Asserts that the RGBA8 image of `size` shows the red traced wall inside the viewport at
/// `corner` of `inner` pixels, and the blue clear colour everywhere else.
fn assert_red_in_blue(pixels: &[u8], size: UVec2, corner: UVec2, inner: UVec2) {
    for y in 0..size.y {
        for x in 0..size.x {
            let p = &pixels[4 * (y * size.x + x) as usize..][..4];
            let inside = (corner.x..corner.x + inner.x).contains(&x)
                && (corner.y..corner.y + inner.y).contains(&y);
            if inside {
                assert!(
                    p[0] > 200 && p[2] == 0,
                    "({x}, {y}) in the viewport at {corner} shows {p:?}"
                );
            } else {
                assert_eq!(
                    p[..3],
                    [0, 0, 255],
                    "({x}, {y}) outside the viewport at {corner}"
                );
            }
        }
    }
}

/// Whether the camera's view target in the render world has storage usage, which decides
/// whether the traced image is written by the compute resolve or the fragment one.
fn target_has_storage(t: &mut TestApp) -> bool {
    let camera = t.camera;
    let world = t.app.sub_app_mut(RenderApp).world_mut();
    let mut views = world.query::<(&MainEntity, &ViewTarget)>();
    let (_, target) = views
        .iter(world)
        .find(|(m, _)| m.id() == camera)
        .expect("the camera has a view target");
    target
        .main_texture()
        .usage()
        .contains(TextureUsages::STORAGE_BINDING)
}

/// A traced camera gets storage usage on its main texture, and the compute pass that then
/// writes the image into it gives exactly what the fragment pass gives where that usage was
/// taken away again, pixel for pixel, in a converged image (so both read the same samples).
/// With MSAA too, where the view target has a multisampled texture beside the one written.
#[test]
fn compute_and_fragment_resolves_write_the_same_image() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    for msaa in [Msaa::Off, Msaa::Sample4] {
        resolves_agree(msaa);
    }
}

fn resolves_agree(msaa: Msaa) {
    let size = UVec2::new(24, 16);
    let tracer = PathTracer {
        max_bounces: 2,
        samples_per_frame: 4,
        max_samples: 8,
        ..default()
    };
    let mut t = test_app(size, Vec3::new(0.0, 0.5, 2.0), Vec3::ZERO, tracer);
    t.app.world_mut().entity_mut(t.camera).insert(msaa);
    // A lit floor under an emissive panel: soft gradients and a hard edge to compare.
    spawn_mesh(
        &mut t.app,
        Plane3d::default().mesh().size(4.0, 4.0).build(),
        lambert(),
        Transform::default(),
    );
    spawn_mesh(
        &mut t.app,
        Rectangle::new(0.6, 0.6).mesh().build(),
        StandardMaterial {
            emissive: LinearRgba::rgb(4.0, 3.0, 2.0),
            ..lambert()
        },
        Transform::from_xyz(0.3, 0.8, 0.0).looking_to(Vec3::NEG_Y, Vec3::Z),
    );
    let mut frames = 0;
    while !stats(&t).converged {
        t.app.update();
        frames += 1;
        assert!(frames < 2000, "the view never converged");
    }
    for _ in 0..2 {
        t.app.update();
    }
    assert!(
        target_has_storage(&mut t),
        "a traced camera's main texture lacks storage usage"
    );
    let (_, compute) = read_image_target(&mut t.app, &t.target).unwrap();
    assert!(
        compute.chunks_exact(4).any(|p| p[0] > 0) && compute.chunks_exact(4).any(|p| p[0] == 0),
        "the image shows neither the light nor the shadowless dark"
    );
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(CameraMainTextureUsages::default());
    for _ in 0..3 {
        t.app.update();
    }
    assert!(
        !target_has_storage(&mut t),
        "the usages were not taken back"
    );
    let stats = t.app.world().get::<PathTracerStats>(t.camera).unwrap();
    assert_eq!(
        stats.samples, 8,
        "the samples changed with the texture usages"
    );
    let (_, fragment) = read_image_target(&mut t.app, &t.target).unwrap();
    assert_eq!(compute, fragment, "{msaa:?}: the two resolves differ");
}

/// Split screen: a raster camera and a traced camera draw the two halves of one target, whichever
/// of them draws first. The traced camera's main texture has storage usage and is HDR, the raster
/// camera's is neither, so the two share no main texture; each half must still reach the target,
/// the trace must leave the raster half alone and the raster camera the traced half. The halves
/// are told apart by exposure: the raster camera's is 2 EV lower.
#[test]
fn a_raster_camera_and_a_traced_camera_draw_their_halves_of_one_target() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(32, 16);
    let bright = (1.0f32 / 1.2).log2();
    let viewport = |x: u32| {
        Some(Viewport {
            physical_position: UVec2::new(x, 0),
            physical_size: UVec2::new(16, 16),
            ..default()
        })
    };
    for raster_order in [-1, 1] {
        let tracer = PathTracer {
            max_bounces: 0,
            ..default()
        };
        let mut t = test_app(size, Vec3::ZERO, Vec3::NEG_Z, tracer);
        t.app
            .insert_resource(ClearColor(Color::srgb(0.0, 0.0, 1.0)));
        t.app.world_mut().entity_mut(t.camera).insert((
            Camera {
                viewport: viewport(16),
                ..default()
            },
            Exposure { ev100: bright },
        ));
        t.app.world_mut().spawn((
            Camera3d::default(),
            Camera {
                viewport: viewport(0),
                order: raster_order,
                ..default()
            },
            RenderTarget::Image(t.target.clone().into()),
            Transform::default().looking_at(Vec3::NEG_Z, Vec3::Y),
            bevy::core_pipeline::tonemapping::Tonemapping::None,
            Msaa::Off,
            Exposure {
                ev100: bright + 2.0,
            },
        ));
        spawn_red_wall(&mut t.app);
        // Until the trace has samples and the raster camera's pipelines have compiled.
        let mut frames = 0;
        loop {
            t.app.update();
            let (_, pixels) = read_image_target(&mut t.app, &t.target).unwrap();
            if stats(&t).samples >= 2 && pixels[0] > 0 {
                break;
            }
            frames += 1;
            assert!(frames < 3000, "the two cameras never both drew");
        }
        for _ in 0..3 {
            t.app.update();
        }
        let (_, pixels) = read_image_target(&mut t.app, &t.target).unwrap();
        for y in 0..size.y {
            for x in 0..size.x {
                let p = &pixels[4 * (y * size.x + x) as usize..][..4];
                // Linear 0.8 and 0.2: sRGB 231 and 124.
                let (range, what) = if x >= 16 {
                    (215..=245, "traced")
                } else {
                    (105..=140, "raster")
                };
                assert!(
                    range.contains(&p[0]) && p[1] == 0 && p[2] == 0,
                    "raster camera's order {raster_order}: ({x}, {y}) in the {what} half shows {p:?}"
                );
            }
        }
    }
}
