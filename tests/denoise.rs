//! The real-time mode's denoiser: it keeps energy, passes a constant image through unchanged,
//! reprojects history through camera and object motion, drops it where geometry was hidden,
//! where lighting changed and when a surface changed, and shows no NaN.

use crate::common::{
    GPU, TestApp, assert_finite, closed_emissive_box, lambert, spawn_mesh, test_app,
};
use crate::materials::hard_materials;
use bevy::prelude::*;
use bevy_path_tracer::offline::{luminance, read_displayed, render};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::testing::{denoise_moments, denoised_views};

/// A real-time tracer with the given light sampling.
fn real_time(light_sampling: LightSampling) -> PathTracer {
    PathTracer {
        mode: PathTracerMode::RealTime,
        light_sampling,
        ..default()
    }
}

fn stats(app: &App, camera: Entity) -> PathTracerStats {
    app.world().get::<PathTracerStats>(camera).cloned().unwrap()
}

/// Runs frames until the camera has shown `frames` denoised frames since its history last
/// started over (pipelines compile first, for up to two minutes).
fn run_frames(app: &mut App, camera: Entity, frames: u32) {
    let start = std::time::Instant::now();
    loop {
        app.update();
        if stats(app, camera).history_frames >= frames {
            return;
        }
        assert!(
            start.elapsed().as_secs() < 120,
            "never reached {frames} frames: {:?}",
            stats(app, camera)
        );
    }
}

fn mean(image: &[Vec3]) -> Vec3 {
    image.iter().sum::<Vec3>() / image.len() as f32
}

/// Standard deviation of luminance over the image's pixels.
fn spread(image: &[Vec3]) -> f32 {
    let m = luminance(mean(image));
    let v = image
        .iter()
        .map(|l| (luminance(*l) - m).powi(2))
        .sum::<f32>()
        / image.len() as f32;
    v.sqrt()
}

/// Inside a closed box whose walls emit Le and reflect ρ, every pixel sees the same radiance.
/// With BSDF sampling and no Russian roulette each sample is exactly that value, so the
/// denoiser must hand back a constant image unchanged, frame after frame; with every strategy
/// on, the samples are noisy and the denoised image must keep their mean.
#[test]
fn closed_box_keeps_its_energy_and_a_constant_image_passes_unchanged() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let rho = Vec3::new(0.3, 0.6, 0.9);
    let le = Vec3::new(0.5, 1.0, 2.0);
    let bounces = 4;
    let expected = le * (Vec3::ONE - rho.powf(bounces as f32 + 1.0)) / (Vec3::ONE - rho);
    let tracer = PathTracer {
        max_bounces: bounces,
        russian_roulette_depth: 0,
        ..real_time(LightSampling::Bsdf)
    };
    let mut t = closed_emissive_box(UVec2::new(32, 24), tracer, rho, le);
    run_frames(&mut t.app, t.camera, 6);
    assert_eq!(denoised_views(&mut t.app), 1, "the view denoises");
    let shown = read_displayed(&mut t.app, t.camera).unwrap();
    assert_finite(shown.iter().copied(), "constant box");
    for (p, l) in shown.iter().enumerate() {
        assert!(
            (*l - expected).abs().max_element() < 1e-4 * expected.max_element(),
            "pixel {p}: {l}, expected {expected}"
        );
    }

    // Noisy samples: every strategy, Russian roulette from the second bounce.
    {
        let mut tracer = t.app.world_mut().get_mut::<PathTracer>(t.camera).unwrap();
        tracer.light_sampling = LightSampling::Mis;
        tracer.russian_roulette_depth = 2;
    }
    let mut raw = Vec3::ZERO;
    let mut denoised = Vec3::ZERO;
    let (mut raw_spread, mut denoised_spread) = (0.0, 0.0);
    let frames = 24;
    run_frames(&mut t.app, t.camera, 1);
    for _ in 0..frames {
        t.app.update();
        let image = bevy_path_tracer::offline::read_accumulation(&mut t.app, t.camera).unwrap();
        raw += mean(&image.radiance);
        raw_spread += spread(&image.radiance);
        let shown = read_displayed(&mut t.app, t.camera).unwrap();
        assert_finite(shown.iter().copied(), "noisy box");
        denoised += mean(&shown);
        denoised_spread += spread(&shown);
    }
    let (raw, denoised) = (raw / frames as f32, denoised / frames as f32);
    // Every pixel sees the same radiance: the spread over pixels is the noise.
    assert!(
        denoised_spread < 0.2 * raw_spread,
        "noise: denoised {denoised_spread}, raw {raw_spread}"
    );
    let error = (luminance(denoised) - luminance(raw)).abs() / luminance(raw);
    assert!(error < 0.02, "denoised mean {denoised} against raw {raw}");
    let error = (luminance(raw) - luminance(expected)).abs() / luminance(expected);
    assert!(error < 0.02, "raw mean {raw} against {expected}");
}

/// relMSE of `image` against `reference`, as the benchmarks compute it.
fn rel_mse(image: &[Vec3], reference: &[Vec3]) -> f32 {
    let mut sum = 0.0;
    for (i, r) in image.iter().zip(reference) {
        for c in 0..3 {
            sum += (i[c] - r[c]).powi(2) / (r[c] * r[c] + 0.01);
        }
    }
    sum / (3 * reference.len()) as f32
}

/// What a pixel of `cube_on_plane` shows: the grey background, the red cube or the plane.
fn surface_of(l: Vec3) -> u8 {
    if (l - Vec3::splat(0.3)).abs().max_element() < 1e-3 {
        0
    } else if l.x > 2.0 * l.y {
        1
    } else {
        2
    }
}

/// The pixels of an image `width` wide whose eight neighbours show the same surface.
fn interior(image: &[Vec3], width: usize) -> Vec<usize> {
    let height = image.len() / width;
    let surface = |x: usize, y: usize| surface_of(image[y * width + x]);
    let mut inside = Vec::new();
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let s = surface(x, y);
            if (0..9).all(|k| surface(x + k % 3 - 1, y + k / 3 - 1) == s) {
                inside.push(y * width + x);
            }
        }
    }
    inside
}

/// A red cube on a grey plane under a sun, seen from (0, 2, 5) against a grey sky.
fn cube_on_plane(tracer: PathTracer) -> (TestApp, Entity, Handle<StandardMaterial>) {
    let mut t = test_app(
        UVec2::new(64, 48),
        Vec3::new(0.0, 2.0, 5.0),
        Vec3::new(0.0, 0.3, 0.0),
        tracer,
    );
    t.app
        .insert_resource(ClearColor(Color::linear_rgb(0.3, 0.3, 0.3)));
    t.app.world_mut().spawn((
        DirectionalLight {
            illuminance: 2.0,
            ..default()
        },
        Transform::default().looking_to(Vec3::new(-0.3, -1.0, -0.4), Vec3::Y),
    ));
    let (cube, material) = spawn_mesh(
        &mut t.app,
        Cuboid::new(1.0, 1.0, 1.0).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.8, 0.1, 0.1),
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.5, 0.0),
    );
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(4.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.6, 0.6, 0.6),
            ..lambert()
        },
        Transform::default(),
    );
    (t, cube, material)
}

/// A progressive reference of what the camera sees now, then back to the real-time mode with
/// the history kept (the mode switch starts a new view, so the reference is made first and
/// the real-time frames after it are the ones compared).
fn progressive_reference(t: &mut TestApp, samples: u32) -> Vec<Vec3> {
    let tracer = t.app.world().get::<PathTracer>(t.camera).cloned().unwrap();
    t.app.world_mut().entity_mut(t.camera).insert(PathTracer {
        samples_per_frame: samples.min(32),
        ..tracer.clone()
    });
    let image = render(&mut t.app, t.camera, samples).unwrap();
    t.app.world_mut().entity_mut(t.camera).insert(tracer);
    image.radiance
}

/// A small turn of the camera keeps the history: the first frame after it is closer to the
/// reference than the first frame after a restart at the same place, and no restart is counted.
#[test]
fn a_moving_camera_keeps_its_history() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    // One à-trous iteration: the spatial filter alone then leaves visible noise, which the
    // reprojected history must remove.
    let tracer = PathTracer {
        real_time: RealTime {
            filter_iterations: 1,
            ..default()
        },
        ..real_time(LightSampling::Mis)
    };
    let (mut t, _, _) = cube_on_plane(tracer);
    let moved = Transform::from_xyz(0.25, 2.0, 4.95).looking_at(Vec3::new(0.0, 0.3, 0.0), Vec3::Y);
    *t.app.world_mut().get_mut::<Transform>(t.camera).unwrap() = moved;
    let reference = progressive_reference(&mut t, 2048);
    let start = Transform::from_xyz(0.0, 2.0, 5.0).looking_at(Vec3::new(0.0, 0.3, 0.0), Vec3::Y);
    *t.app.world_mut().get_mut::<Transform>(t.camera).unwrap() = start;
    run_frames(&mut t.app, t.camera, 24);
    let before = stats(&t.app, t.camera);
    *t.app.world_mut().get_mut::<Transform>(t.camera).unwrap() = moved;
    t.app.update();
    let kept = read_displayed(&mut t.app, t.camera).unwrap();
    let after = stats(&t.app, t.camera);
    assert_eq!(
        after.resets, before.resets,
        "the move restarted the history"
    );
    assert!(
        after.history_frames > before.history_frames,
        "{before:?} → {after:?}"
    );

    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .reset = true;
    let resets = stats(&t.app, t.camera).resets;
    run_frames(&mut t.app, t.camera, 0);
    while stats(&t.app, t.camera).resets == resets {
        t.app.update();
    }
    let restarted = read_displayed(&mut t.app, t.camera).unwrap();
    assert_eq!(stats(&t.app, t.camera).history_frames, 1);
    // Inside the surfaces: at their edges one sample per pixel shows one side or the other,
    // which history does not change in one frame and which would hide the noise compared.
    let inside = interior(&reference, 64);
    let error = |image: &[Vec3]| {
        let pick = |i: &[Vec3]| inside.iter().map(|&p| i[p]).collect::<Vec<_>>();
        rel_mse(&pick(image), &pick(&reference))
    };
    let (kept, restarted) = (error(&kept), error(&restarted));
    assert!(
        kept < 0.75 * restarted,
        "relMSE after the move {kept}, after a restart {restarted}"
    );
}

/// The cube moves aside in one frame: the plane it uncovers has no history (and shows no red
/// smeared from where the cube was), while the cube itself, found where it was through its
/// instance's motion, and the plane elsewhere keep theirs.
#[test]
fn disocclusion_drops_history_and_moving_objects_keep_theirs() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (mut t, cube, _) = cube_on_plane(real_time(LightSampling::Mis));
    let red = |l: &Vec3| surface_of(*l) == 1;
    // The grey background, which has no history to keep.
    let sky = |l: &Vec3| surface_of(*l) == 0;
    let before = progressive_reference(&mut t, 32);
    let there = Transform::from_xyz(1.2, 0.5, 0.0);
    *t.app.world_mut().get_mut::<Transform>(cube).unwrap() = there;
    let after = progressive_reference(&mut t, 32);
    *t.app.world_mut().get_mut::<Transform>(cube).unwrap() = Transform::from_xyz(0.0, 0.5, 0.0);
    run_frames(&mut t.app, t.camera, 24);
    *t.app.world_mut().get_mut::<Transform>(cube).unwrap() = there;
    t.app.update();
    let moments = denoise_moments(&mut t.app, t.camera).unwrap();
    let shown = read_displayed(&mut t.app, t.camera).unwrap();
    let (mut uncovered, mut covered, mut still) = (Vec::new(), Vec::new(), Vec::new());
    for p in 0..before.len() {
        match (red(&before[p]), red(&after[p])) {
            (true, false) => uncovered.push(p),
            (true, true) | (false, true) => covered.push(p),
            (false, false) if !sky(&before[p]) && !sky(&after[p]) => still.push(p),
            (false, false) => {}
        }
    }
    assert!(
        uncovered.len() > 20 && covered.len() > 20,
        "{} {}",
        uncovered.len(),
        covered.len()
    );
    let fresh =
        |ps: &[usize]| ps.iter().filter(|&&p| moments[p].z <= 1.0).count() as f32 / ps.len() as f32;
    assert!(
        fresh(&uncovered) > 0.8,
        "uncovered pixels with history: {}",
        1.0 - fresh(&uncovered)
    );
    // Where the cube is now and was before overlap, it kept its history through its motion.
    let cube_now: Vec<usize> = covered
        .iter()
        .copied()
        .filter(|&p| red(&after[p]))
        .collect();
    assert!(
        fresh(&cube_now) < 0.3,
        "moved cube pixels without history: {}",
        fresh(&cube_now)
    );
    assert!(
        fresh(&still) < 0.1,
        "plane pixels without history: {}",
        fresh(&still)
    );
    let smeared =
        uncovered.iter().filter(|&&p| red(&shown[p])).count() as f32 / uncovered.len() as f32;
    assert!(smeared < 0.05, "{smeared} of the uncovered plane shows red");
}

/// A material edit drops the history at once (the next image shows the new colour, not a blend
/// with the old one), and so does a mesh edit; a light that moves keeps it.
#[test]
fn surface_edits_drop_the_history_and_light_changes_keep_it() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (mut t, cube, material) = cube_on_plane(real_time(LightSampling::Mis));
    run_frames(&mut t.app, t.camera, 16);
    let red_pixel = {
        let image = read_displayed(&mut t.app, t.camera).unwrap();
        image
            .iter()
            .position(|l| l.x > 2.0 * l.y)
            .expect("a red pixel")
    };
    let resets = stats(&t.app, t.camera).resets;
    t.app
        .world_mut()
        .resource_mut::<Assets<StandardMaterial>>()
        .get_mut(&material)
        .unwrap()
        .base_color = Color::linear_rgb(0.1, 0.1, 0.8);
    let mut frames = 0;
    while stats(&t.app, t.camera).resets == resets {
        t.app.update();
        frames += 1;
        assert!(frames < 10, "the material edit never reset the history");
    }
    assert_eq!(stats(&t.app, t.camera).history_frames, 1);
    let shown = read_displayed(&mut t.app, t.camera).unwrap();
    assert!(
        shown[red_pixel].z > shown[red_pixel].x,
        "pixel {red_pixel}: {}",
        shown[red_pixel]
    );

    run_frames(&mut t.app, t.camera, 4);
    let resets = stats(&t.app, t.camera).resets;
    let mesh = t.app.world().get::<Mesh3d>(cube).unwrap().0.clone();
    *t.app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .get_mut(&mesh)
        .unwrap() = Cuboid::new(1.0, 1.5, 1.0).mesh().build();
    let mut frames = 0;
    while stats(&t.app, t.camera).resets == resets {
        t.app.update();
        frames += 1;
        assert!(frames < 200, "the mesh edit never reset the history");
    }

    run_frames(&mut t.app, t.camera, 6);
    let before = stats(&t.app, t.camera);
    let mut lights = t
        .app
        .world_mut()
        .query_filtered::<&mut Transform, With<DirectionalLight>>();
    for mut light in lights.iter_mut(t.app.world_mut()) {
        light.rotate_x(0.2);
    }
    for _ in 0..3 {
        t.app.update();
    }
    let after = stats(&t.app, t.camera);
    assert_eq!(
        after.resets, before.resets,
        "a moved light dropped the history"
    );
    assert!(
        after.history_frames >= before.history_frames + 3,
        "{before:?} → {after:?}"
    );
}

/// The sun goes out: the gradient test drops the history where it lit, so that four frames
/// later less than a tenth of its light is still shown.
#[test]
fn a_light_switched_off_fades_within_four_frames() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (mut t, _, _) = cube_on_plane(real_time(LightSampling::Mis));
    let lit = mean(&progressive_reference(&mut t, 64));
    let set = |t: &mut TestApp, illuminance: f32| {
        let mut lights = t.app.world_mut().query::<&mut DirectionalLight>();
        for mut light in lights.iter_mut(t.app.world_mut()) {
            light.illuminance = illuminance;
        }
    };
    set(&mut t, 0.0);
    let dark = mean(&progressive_reference(&mut t, 64));
    set(&mut t, 2.0);
    run_frames(&mut t.app, t.camera, 24);
    set(&mut t, 0.0);
    let mut lag = Vec::new();
    for _ in 0..4 {
        t.app.update();
        let shown = mean(&read_displayed(&mut t.app, t.camera).unwrap());
        lag.push((luminance(shown) - luminance(dark)) / (luminance(lit) - luminance(dark)));
    }
    assert!(
        lag[3] < 0.1,
        "share of the light still shown, frame by frame: {lag:?}"
    );
}

/// Every extreme material and an emitter of 10²⁰ nits, in the real-time mode: nothing
/// non-finite reaches the image shown.
#[test]
fn hard_cases_show_no_nan_in_real_time() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let (mut t, _, _) = cube_on_plane(real_time(LightSampling::Mis));
    // The still-image test's extreme materials, an emitter of 10²⁰ nits and an unlit black.
    let mut materials = hard_materials(&mut t.app);
    materials.push(StandardMaterial {
        base_color: Color::BLACK,
        emissive: LinearRgba::rgb(1e20, 1e20, 1e20),
        ..lambert()
    });
    materials.push(StandardMaterial {
        base_color: Color::BLACK,
        unlit: true,
        ..default()
    });
    for (i, m) in materials.into_iter().enumerate() {
        spawn_mesh(
            &mut t.app,
            Sphere::new(0.25).mesh().uv(16, 8),
            m,
            Transform::from_xyz(i as f32 * 0.55 - 1.925, 0.25, 1.2),
        );
    }
    run_frames(&mut t.app, t.camera, 8);
    for f in 0..4 {
        let mut camera = t.app.world_mut().get_mut::<Transform>(t.camera).unwrap();
        camera.translation.x += 0.05;
        t.app.update();
        let shown = read_displayed(&mut t.app, t.camera).unwrap();
        assert_finite(shown.iter().copied(), &format!("frame {f}"));
    }
}
