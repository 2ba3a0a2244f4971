//! Interactive use, headless: the panel's actions, saving images, the motion preview, the ray
//! counter, and opening scene files that are missing or broken.

use crate::common::{GPU, TestApp, assert_finite, test_app_with};
use bevy::prelude::*;
use bevy_path_tracer::offline::{read_accumulation, read_image_target, spawn_gltf};
use bevy_path_tracer::output::read_exr;
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::{SceneFileError, check_scene_path};
use bevy_path_tracer::scenes::CornellBox;
use bevy_path_tracer::ui::{ImageSaved, PathTracerUi};
use std::path::PathBuf;

fn stats(t: &TestApp) -> PathTracerStats {
    t.app
        .world()
        .get::<PathTracerStats>(t.camera)
        .cloned()
        .unwrap()
}

fn tracer(t: &TestApp) -> PathTracer {
    t.app.world().get::<PathTracer>(t.camera).cloned().unwrap()
}

fn run_until(
    t: &mut TestApp,
    what: &str,
    done: impl Fn(&PathTracerStats) -> bool,
) -> PathTracerStats {
    for _ in 0..2000 {
        t.app.update();
        let s = stats(t);
        if done(&s) {
            return s;
        }
    }
    panic!("{what} never happened: {:?}", stats(t));
}

/// The Cornell box seen through its published camera, `size` pixels, with the panel's
/// actions (no panel).
fn cornell(size: UVec2, tracer: PathTracer) -> TestApp {
    let mut t = test_app_with(
        size,
        Vec3::ZERO,
        Vec3::Z,
        tracer,
        PathTracerUiPlugin::headless(),
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    let world = t.app.world_mut();
    world.resource_scope(|world, mut meshes: Mut<Assets<Mesh>>| {
        world.resource_scope(|world, mut materials: Mut<Assets<StandardMaterial>>| {
            let mut commands = world.commands();
            CornellBox::spawn(&mut commands, &mut meshes, &mut materials);
        });
    });
    world.flush();
    world
        .entity_mut(t.camera)
        .insert((CornellBox::camera_transform(), CornellBox::projection()));
    t
}

/// Moves the camera by 1, 2, 3 and 4 × `step` in four frames; returns the stats after them.
fn move_camera_every_frame(t: &mut TestApp, step: Vec3) -> PathTracerStats {
    for i in 0..4 {
        t.app
            .world_mut()
            .get_mut::<Transform>(t.camera)
            .unwrap()
            .translation += step * (i + 1) as f32;
        t.app.update();
    }
    stats(t)
}

fn act(t: &mut TestApp, action: PathTracerAction) {
    t.app.world_mut().write_message(action);
}

/// Sends `SaveImage` and runs frames until its `ImageSaved` arrives.
fn save(t: &mut TestApp) -> Result<Vec<PathBuf>, String> {
    let mut cursor = t
        .app
        .world()
        .resource::<Messages<ImageSaved>>()
        .get_cursor_current();
    act(t, PathTracerAction::SaveImage);
    // By time, not frames: the screenshot's pipeline compiles on the task pool, and on a busy
    // machine that can outlast a hundred of these tiny frames.
    let started = std::time::Instant::now();
    while started.elapsed() < std::time::Duration::from_secs(60) {
        t.app.update();
        let messages = t.app.world().resource::<Messages<ImageSaved>>();
        if let Some(m) = cursor.read(messages).last() {
            return m.result.clone();
        }
    }
    panic!("no ImageSaved message within 60 s");
}

fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bevy_path_tracer_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn panel_actions_toggle_reset_pause_and_save() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = cornell(
        UVec2::new(24, 16),
        PathTracer {
            max_bounces: 2,
            max_samples: 0,
            ..default()
        },
    );
    let dir = scratch_dir("save");
    {
        let mut ui = t.app.world_mut().resource_mut::<PathTracerUi>();
        ui.save_directory = dir.clone();
        ui.file_stem = "cornell".into();
    }
    run_until(&mut t, "tracing", |s| s.samples >= 3);

    // Toggle: raster, then path traced again from zero.
    act(&mut t, PathTracerAction::ToggleMode);
    t.app.update();
    assert!(!tracer(&t).enabled);
    run_until(&mut t, "raster", |s| s.samples == 0);
    act(&mut t, PathTracerAction::ToggleMode);
    t.app.update();
    assert!(tracer(&t).enabled);
    let s = run_until(&mut t, "tracing again", |s| s.samples >= 3);

    // Reset: one more restart, and the count starts over.
    act(&mut t, PathTracerAction::Reset);
    let after = run_until(&mut t, "the reset", |a| a.resets > s.resets);
    assert_eq!(after.resets, s.resets + 1);
    assert!(after.samples < s.samples, "{s:?} → {after:?}");

    // Pause holds the count; resume lets it grow.
    run_until(&mut t, "tracing", |s| s.samples >= 2);
    act(&mut t, PathTracerAction::TogglePause);
    t.app.update();
    assert!(tracer(&t).paused);
    t.app.update();
    let held = stats(&t).samples;
    for _ in 0..5 {
        t.app.update();
    }
    assert_eq!(stats(&t).samples, held, "paused tracing went on");

    // Save while paused: the EXR holds exactly the accumulated radiance, the PNG exactly the
    // displayed pixels, and both names carry the sample count.
    let expected = read_accumulation(&mut t.app, t.camera).unwrap();
    let (size, displayed) = read_image_target(&mut t.app, &t.target).unwrap();
    let files = save(&mut t).expect("the save failed");
    let stem = format!("cornell_{:05}spp", held);
    assert_eq!(
        files,
        vec![
            dir.join(format!("{stem}.exr")),
            dir.join(format!("{stem}.png"))
        ]
    );
    let (exr_size, exr) = read_exr(&files[0]).unwrap();
    assert_eq!(exr_size, expected.size);
    assert_eq!(
        exr, expected.radiance,
        "the EXR differs from the accumulation"
    );
    assert!(
        exr.iter().any(|c| c.max_element() > 0.0),
        "the EXR is black"
    );
    let png = image::open(&files[1]).unwrap().to_rgb8();
    assert_eq!(UVec2::new(png.width(), png.height()), size);
    let displayed_rgb: Vec<u8> = displayed
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    assert_eq!(
        png.into_raw(),
        displayed_rgb,
        "the PNG differs from the display"
    );
    assert!(
        t.app
            .world()
            .resource::<PathTracerUi>()
            .status
            .as_deref()
            .unwrap()
            .contains(&stem),
        "the panel's status line does not name the file"
    );

    // A second save does not overwrite the first.
    let second = save(&mut t).unwrap();
    assert_eq!(second[0], dir.join(format!("{stem}_2.exr")));

    act(&mut t, PathTracerAction::TogglePause);
    t.app.update();
    assert!(!tracer(&t).paused);
    run_until(&mut t, "resumed tracing", |s| s.samples > held);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A motion preview is shown interpolated between its blocks, not as blocks: the edge of an
/// emissive plane, on a block boundary, comes out as a ramp a block wide in every row.
#[test]
fn motion_preview_is_shown_interpolated_between_blocks() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let size = UVec2::new(32, 16);
    let mut t = test_app_with(
        size,
        Vec3::new(0.0, 0.0, 4.0),
        Vec3::ZERO,
        PathTracer {
            max_bounces: 1,
            max_samples: 0,
            preview: MotionPreview {
                enabled: true,
                pixel_size: 4,
                max_bounces: 1,
            },
            ..default()
        },
        PathTracerUiPlugin::headless(),
    );
    t.app.insert_resource(ClearColor(Color::BLACK));
    // The left half of the view, its edge at x = 0: the image's middle column, a block boundary.
    crate::common::spawn_mesh(
        &mut t.app,
        Rectangle::new(20.0, 20.0).into(),
        StandardMaterial {
            base_color: Color::BLACK,
            emissive: LinearRgba::rgb(300.0, 300.0, 300.0),
            ..default()
        },
        Transform::from_xyz(-10.0, 0.0, 0.0),
    );
    run_until(&mut t, "tracing", |s| s.samples >= 1);
    let moving = move_camera_every_frame(&mut t, Vec3::Y * 0.001);
    assert!(moving.previewing, "{moving:?}");
    let (got, pixels) = read_image_target(&mut t.app, &t.target).unwrap();
    assert_eq!(got, size);
    for y in 0..size.y as usize {
        let row: Vec<u8> = (0..size.x as usize)
            .map(|x| pixels[(y * size.x as usize + x) * 4])
            .collect();
        let bright = row[0];
        assert!(bright > 100 && row[31] == 0, "row {y}: {row:?}");
        assert!(
            row.windows(2).all(|w| w[1] <= w[0]),
            "row {y} is not a ramp down: {row:?}"
        );
        // Pixels 14–17 lie between the centres of the last lit block and the first dark one.
        let between = row.iter().filter(|&&v| v > 0 && v < bright).count();
        assert!(between >= 3, "row {y} is blocky: {row:?}");
    }
}

#[test]
fn motion_preview_is_coarse_then_hands_back_to_full_accumulation() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let preview = MotionPreview {
        enabled: true,
        pixel_size: 4,
        max_bounces: 1,
    };
    let size = UVec2::new(30, 22);
    let mut t = cornell(
        size,
        PathTracer {
            max_bounces: 4,
            max_samples: 0,
            preview,
            ..default()
        },
    );
    run_until(&mut t, "tracing", |s| s.samples >= 2);
    let still = stats(&t);
    assert!(!still.previewing);

    // Move the camera every frame: each frame is a one-sample preview.
    let moving = move_camera_every_frame(&mut t, Vec3::X * 0.01);
    // Stats lag a frame: the last frame published moved too.
    assert!(moving.previewing, "{moving:?}");
    assert_eq!(moving.samples, 1);
    let image = read_accumulation(&mut t.app, t.camera).unwrap();
    assert_eq!(image.size, size);
    assert_eq!(image.radiance.len(), (size.x * size.y) as usize);
    assert_finite(image.radiance.iter().copied(), "preview");
    // Blocks of 4×4 pixels (clipped at the edges) share one value.
    for y in 0..size.y {
        for x in 0..size.x {
            let corner = (y / 4 * 4) * size.x + x / 4 * 4;
            assert_eq!(
                image.radiance[(y * size.x + x) as usize],
                image.radiance[corner as usize],
                "pixel ({x}, {y}) differs from its block"
            );
        }
    }
    assert!(
        image.radiance.iter().any(|c| c.max_element() > 0.0),
        "the preview is black"
    );

    // The camera holds still: full quality restarts, and the count grows from there.
    let handed_back = run_until(&mut t, "the hand-back", |s| !s.previewing);
    assert!(
        handed_back.resets > moving.resets,
        "{moving:?} → {handed_back:?}"
    );
    let later = run_until(&mut t, "accumulation", |s| {
        s.samples >= handed_back.samples + 3
    });
    assert_eq!(later.resets, handed_back.resets, "it kept restarting");
    let full = read_accumulation(&mut t.app, t.camera).unwrap();
    // A block in the middle of the box, where every pixel sees lit walls.
    let block = (8..12)
        .flat_map(|y| (12..16).map(move |x| (y * size.x + x) as usize))
        .map(|i| full.radiance[i])
        .collect::<Vec<_>>();
    assert!(block.iter().all(|c| c.max_element() > 0.0), "{block:?}");
    assert!(
        block.windows(2).any(|w| w[0] != w[1]),
        "full quality still shows blocks"
    );

    // Switched off: moving the camera keeps full-resolution frames.
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .preview
        .enabled = false;
    t.app
        .world_mut()
        .get_mut::<Transform>(t.camera)
        .unwrap()
        .translation
        .x += 0.02;
    t.app.update();
    t.app.update();
    assert!(!stats(&t).previewing);
}

#[test]
fn rays_are_counted_exactly() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    // With no bounces, a path is its camera ray alone: one ray per pixel per sample.
    let size = UVec2::new(20, 12);
    let mut t = cornell(
        size,
        PathTracer {
            max_bounces: 0,
            ..default()
        },
    );
    let image = bevy_path_tracer::offline::render(&mut t.app, t.camera, 5).unwrap();
    assert_eq!(image.samples, 5);
    assert_eq!(image.rays, (size.x * size.y * 5) as u64);
    // With bounces, every path adds bounce and shadow rays; the count restarts with the image.
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .max_bounces = 3;
    let image = bevy_path_tracer::offline::render(&mut t.app, t.camera, 2).unwrap();
    let camera_rays = (size.x * size.y * 2) as u64;
    assert!(
        image.rays > 2 * camera_rays && image.rays <= camera_rays * 8,
        "{} rays for {camera_rays} camera rays at 3 bounces",
        image.rays
    );
}

#[test]
fn scene_files_that_cannot_be_opened_say_why() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("files");
    let missing = dir.join("nowhere.glb");
    assert_eq!(
        check_scene_path(&missing),
        Err(SceneFileError::Missing(missing.clone()))
    );
    assert!(
        check_scene_path(&missing)
            .unwrap_err()
            .to_string()
            .contains("no such file")
    );
    assert_eq!(
        check_scene_path(&dir),
        Err(SceneFileError::NotAFile(dir.clone()))
    );
    let text = dir.join("notes.txt");
    std::fs::write(&text, "not a scene").unwrap();
    assert_eq!(
        check_scene_path(&text),
        Err(SceneFileError::NotGltf(text.clone()))
    );

    let mut app = bevy_path_tracer::offline::headless_app();
    assert!(matches!(
        spawn_gltf(&mut app, &missing),
        Err(SceneFileError::Missing(_))
    ));
    for (name, bytes) in [
        ("corrupt.glb", b"glTF\x02\x00\x00\x00garbage that is no binary glTF".to_vec()),
        ("corrupt.gltf", b"{ \"asset\": { \"version\": \"2.0\" }, \"scenes\": [ { \"nodes\": [ 7 ] } ".to_vec()),
        ("missing_buffer.gltf", br#"{"asset":{"version":"2.0"},"buffers":[{"uri":"gone.bin","byteLength":12}],"scenes":[{"nodes":[]}]}"#.to_vec()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        match spawn_gltf(&mut app, &path) {
            Err(e @ SceneFileError::Load { .. }) => {
                let message = e.to_string();
                assert!(message.contains(name), "{name}: {message}");
                assert!(message.len() > name.len() + 20, "{name}: no reason given: {message}");
            }
            other => panic!("{name}: {other:?}"),
        }
    }

    // And a real file opens, with its meshes, from outside the asset folder.
    let cornell = PathBuf::from("../shared/scenes/cornell-box-gltf/CornellBox.glb");
    if cornell.exists() {
        spawn_gltf(&mut app, &cornell).unwrap();
        let mut meshes = app.world_mut().query::<&Mesh3d>();
        assert!(meshes.iter(app.world()).count() > 0, "no meshes spawned");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn auto_exposure_puts_the_log_average_at_middle_grey() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = cornell(
        UVec2::new(16, 16),
        PathTracer {
            max_bounces: 2,
            max_samples: 4,
            ..default()
        },
    );
    run_until(&mut t, "convergence", |s| s.converged);
    let image = read_accumulation(&mut t.app, t.camera).unwrap();
    let expected = bevy_path_tracer::ui::auto_ev100(&image).unwrap();
    // The box's light is a few nits: far below the sunlit default of EV100 9.7.
    assert!(expected < 5.0, "EV100 {expected}");
    act(&mut t, PathTracerAction::AutoExposure);
    // The readback behind it is asynchronous: wait by time, not by a count of tiny frames.
    let exposure_of = |t: &TestApp| {
        t.app
            .world()
            .get::<bevy::camera::Exposure>(t.camera)
            .map(|e| e.ev100)
    };
    let started = std::time::Instant::now();
    while exposure_of(&t) != Some(expected) && started.elapsed().as_secs() < 60 {
        t.app.update();
    }
    assert_eq!(exposure_of(&t), Some(expected));
    // And the log-average luminance, exposed, is middle grey.
    let exposure = 1.0 / (1.2 * 2f32.powf(expected));
    let log_average = (image
        .radiance
        .iter()
        .map(|c| (bevy_path_tracer::offline::luminance(*c).max(0.0) as f64 + 1e-4).ln())
        .sum::<f64>()
        / image.radiance.len() as f64)
        .exp() as f32;
    assert!((log_average * exposure - 0.18).abs() < 1e-4);
}

#[test]
fn textured_gltf_files_open_from_outside_the_asset_folder() {
    // External PNG textures beside a .gltf, and JPEG textures inside a .glb: the glTF loader
    // requests them itself, from outside the asset folder.
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    for file in [
        "../shared/scenes/flight-helmet/FlightHelmet.gltf",
        "../shared/scenes/damaged-helmet/DamagedHelmet.glb",
    ] {
        let mut app = bevy_path_tracer::offline::headless_app();
        spawn_gltf(&mut app, std::path::Path::new(file)).unwrap_or_else(|e| panic!("{e}"));
        let world = app.world_mut();
        let handles: Vec<Handle<StandardMaterial>> = world
            .query::<&MeshMaterial3d<StandardMaterial>>()
            .iter(world)
            .map(|m| m.0.clone())
            .collect();
        assert!(!handles.is_empty(), "{file}: no materials");
        let materials = world.resource::<Assets<StandardMaterial>>();
        let images = world.resource::<Assets<Image>>();
        let textures: Vec<_> = handles
            .iter()
            .filter_map(|h| materials.get(h)?.base_color_texture.clone())
            .collect();
        assert!(!textures.is_empty(), "{file}: no base colour textures");
        for t in &textures {
            let image = images
                .get(t)
                .unwrap_or_else(|| panic!("{file}: a texture did not load"));
            assert!(image.width() > 1 && image.height() > 1);
        }
    }
}

/// The panel's image switch (and its shortcut's action) starts the image over in the other
/// mode; the real-time settings change how history is filtered and keep it; the panel's Reset
/// drops it.
#[test]
fn the_real_time_switch_restarts_and_its_settings_keep_the_history() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = cornell(UVec2::new(32, 32), PathTracer::default());
    let progressive = run_until(&mut t, "progressive samples", |s| s.samples >= 4);
    assert_eq!(progressive.history_frames, 0);

    act(&mut t, PathTracerAction::ToggleRealTime);
    let real_time = run_until(&mut t, "real-time history", |s| s.history_frames >= 4);
    assert_eq!(tracer(&t).mode, PathTracerMode::RealTime);
    assert!(real_time.resets > progressive.resets, "{real_time:?}");

    let before = stats(&t);
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .real_time = RealTime {
        max_history: 8,
        filter_iterations: 2,
        gradient_tolerance: 3.0,
        ..default()
    };
    for _ in 0..3 {
        t.app.update();
    }
    let after = stats(&t);
    assert_eq!(
        after.resets, before.resets,
        "a real-time setting dropped the history"
    );
    assert!(
        after.history_frames >= before.history_frames + 3,
        "{before:?} → {after:?}"
    );

    act(&mut t, PathTracerAction::Reset);
    let reset = run_until(&mut t, "the reset", |s| s.resets > after.resets);
    assert!(reset.history_frames <= 1, "{reset:?}");

    act(&mut t, PathTracerAction::ToggleRealTime);
    let back = run_until(&mut t, "progressive again", |s| {
        s.history_frames == 0 && s.samples >= 2
    });
    assert_eq!(tracer(&t).mode, PathTracerMode::Progressive);
    assert!(back.resets > reset.resets, "{back:?}");
}
