//! Accumulation restarts on every change that alters the image, and only then; toggling the
//! component returns the raster image exactly.

use crate::common::{
    GPU, assert_finite, lambert, merge_static, scene_features, spawn_mesh, test_app,
};
use bevy::prelude::*;
use bevy::render::render_resource::Extent3d;
use bevy_path_tracer::diagnostics::cast_rays;
use bevy_path_tracer::offline::{read_accumulation, read_image_target};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::testing::WaveLayout;

fn stats(app: &App, camera: Entity) -> PathTracerStats {
    app.world().get::<PathTracerStats>(camera).cloned().unwrap()
}

/// Runs frames until `camera` has path traced at least `samples` samples, and returns the stats.
fn run_to(app: &mut App, camera: Entity, samples: u32) -> PathTracerStats {
    for _ in 0..2000 {
        app.update();
        let s = stats(app, camera);
        if s.samples >= samples {
            return s;
        }
    }
    panic!("never reached {samples} samples: {:?}", stats(app, camera));
}

/// Applies a change, then checks that the count restarted (resets went up by one and the
/// samples fell back) and that the image differs from `before`.
fn assert_restarts(
    t: &mut crate::common::TestApp,
    what: &str,
    change: impl FnOnce(&mut App),
) -> Vec<Vec3> {
    let before_stats = run_to(&mut t.app, t.camera, 4);
    let before = read_accumulation(&mut t.app, t.camera).unwrap().radiance;
    change(&mut t.app);
    // Stats are published at the next extraction, asset changes reach the camera a frame after
    // they are made, and a changed mesh restarts when its BVH (built in the background) lands,
    // so the restart shows within a few frames.
    let mut after = stats(&t.app, t.camera);
    for _ in 0..6 {
        t.app.update();
        after = stats(&t.app, t.camera);
        if after.resets != before_stats.resets {
            break;
        }
    }
    assert_eq!(
        after.resets,
        before_stats.resets + 1,
        "{what}: {before_stats:?} → {after:?}"
    );
    assert!(
        after.samples < before_stats.samples,
        "{what}: {before_stats:?} → {after:?}"
    );
    let image = read_accumulation(&mut t.app, t.camera).unwrap();
    assert_finite(image.radiance.iter().copied(), what);
    if image.radiance.len() == before.len() {
        assert_ne!(image.radiance, before, "{what}: the image did not change");
    }
    image.radiance
}

/// A red cube on a grey, faintly emissive plane under a directional light, seen by a camera at
/// (0, 1.5, 5) against a grey background: returns the cube and its material.
fn cube_on_plane(
    size: UVec2,
    tracer: PathTracer,
) -> (crate::common::TestApp, Entity, Handle<StandardMaterial>) {
    let mut t = test_app(size, Vec3::new(0.0, 1.5, 5.0), Vec3::ZERO, tracer);
    t.app
        .insert_resource(ClearColor(Color::linear_rgb(0.3, 0.3, 0.3)));
    t.app.world_mut().spawn((
        DirectionalLight::default(),
        Transform::default().looking_to(Vec3::new(-1.0, -1.0, -1.0), Vec3::Y),
    ));
    let (cube, material) = spawn_mesh(
        &mut t.app,
        Cuboid::new(1.0, 1.0, 1.0).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.8, 0.2, 0.2),
            ..default()
        },
        Transform::from_xyz(0.0, 0.5, 0.0),
    );
    spawn_mesh(
        &mut t.app,
        Plane3d::new(Vec3::Y, Vec2::splat(4.0)).mesh().build(),
        StandardMaterial {
            base_color: Color::linear_rgb(0.7, 0.7, 0.7),
            emissive: LinearRgba::rgb(0.1, 0.1, 0.1),
            ..default()
        },
        Transform::default(),
    );
    (t, cube, material)
}

/// Relative difference of two images of the same scene: the largest per pixel, and the
/// share of pixels that differ by more than rounding.
fn image_difference(a: &[Vec3], b: &[Vec3]) -> (f32, f32) {
    let mut worst = 0.0f32;
    let mut differing = 0;
    for (x, y) in a.iter().zip(b) {
        let d = (*x - *y).abs().max_element() / (x.max_element() + y.max_element() + 1e-3);
        worst = worst.max(d);
        differing += (d > 1e-4) as u32;
    }
    (worst, differing as f32 / a.len() as f32)
}

/// Static instances trace through one merged BVH with the same image as one by one (the same
/// random numbers pick the same lights; hits differ by rounding only), swapping it in restarts
/// nothing, and a merged instance that moves is seen where it is in the very next image.
#[test]
fn merged_static_instances_change_no_image_and_a_moved_one_leaves_at_once() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 3,
        ..default()
    };
    let (mut t, cube, _) = cube_on_plane(UVec2::new(24, 16), tracer);
    let render = |t: &mut crate::common::TestApp| {
        bevy_path_tracer::offline::render(&mut t.app, t.camera, 16)
            .unwrap()
            .radiance
    };
    merge_static(&mut t.app, true, 2);
    let merged = render(&mut t);
    merge_static(&mut t.app, false, 0);
    let separate = render(&mut t);
    let (worst, share) = image_difference(&merged, &separate);
    assert!(
        share < 0.02 && worst < 0.5,
        "merging changed the image: {:.1} % of pixels differ, by up to {worst}",
        share * 100.0
    );

    merge_static(&mut t.app, true, 2);
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .max_samples = 0;
    let before = run_to(&mut t.app, t.camera, 2);
    // The unit cube moves from x ∈ [−0.5, 0.5] to [0.5, 1.5].
    *t.app.world_mut().get_mut::<Transform>(cube).unwrap() = Transform::from_xyz(1.0, 0.5, 0.0);
    let mut after_move = stats(&t.app, t.camera);
    for _ in 0..100 {
        t.app.update();
        after_move = stats(&t.app, t.camera);
        if after_move.resets > before.resets && after_move.samples >= 1 {
            break;
        }
    }
    assert!(
        after_move.resets > before.resets,
        "{before:?} → {after_move:?}"
    );
    assert_eq!(after_move.merged_instances, 0, "{after_move:?}");
    // Straight down onto the cube's new top face, and onto the floor where the cube stood.
    let rays = [
        (Vec3::new(1.0, 3.0, 0.0), Vec3::NEG_Y, 1e30),
        (Vec3::new(-0.3, 3.0, 0.0), Vec3::NEG_Y, 1e30),
    ];
    let assert_moved = |t: &mut crate::common::TestApp, when: &str| {
        let hits = cast_rays(&mut t.app, &rays).unwrap();
        let (top, floor) = (hits[0].unwrap(), hits[1].unwrap());
        assert!(
            top.entity == cube && (top.t - 2.0).abs() < 1e-4,
            "{when}: {top:?}"
        );
        assert!(
            floor.entity != cube && (floor.t - 3.0).abs() < 1e-4,
            "{when}: {floor:?}"
        );
    };
    assert_moved(&mut t, "just moved");
    // The cube stands still again: it merges back, without a restart.
    let mut s = stats(&t.app, t.camera);
    let start = std::time::Instant::now();
    loop {
        assert!(start.elapsed().as_secs() < 120, "never merged again: {s:?}");
        t.app.update();
        s = stats(&t.app, t.camera);
        if s.merged_instances == 2 {
            break;
        }
    }
    assert_eq!(
        s.resets, after_move.resets,
        "merging restarted accumulation"
    );
    assert_moved(&mut t, "merged again");
}

/// When a scene's instances merge into one, its kernels for a single instance compile, and until
/// they have the view goes on accumulating with those that walk the instance tree: no frame
/// goes without its sample.
#[test]
fn accumulation_goes_on_while_the_single_instance_kernels_compile() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 1,
        samples_per_frame: 1,
        max_samples: 0,
        ..default()
    };
    let (mut t, _, _) = cube_on_plane(UVec2::new(8, 8), tracer);
    merge_static(&mut t.app, false, 0);
    let mut last = run_to(&mut t.app, t.camera, 2);
    assert!(!scene_features(&t.app).instances.is_single());
    t.app
        .world_mut()
        .resource_mut::<PathTracerSceneOptions>()
        .merge_static_instances = true;
    let start = std::time::Instant::now();
    let mut single_frames = 0;
    while single_frames < 5 {
        assert!(start.elapsed().as_secs() < 120, "never merged: {last:?}");
        t.app.update();
        let s = stats(&t.app, t.camera);
        assert_eq!(
            (s.samples, s.resets),
            (last.samples + 1, last.resets),
            "a frame without its sample: {last:?} → {s:?}"
        );
        last = s;
        single_frames += u32::from(scene_features(&t.app).instances.is_single());
    }
    assert_eq!(last.merged_instances, 2, "{last:?}");
}

#[test]
fn changes_restart_accumulation_and_toggle_restores_raster() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 2,
        samples_per_frame: 1,
        max_samples: 0,
        ..default()
    };
    let (mut t, cube, material) = cube_on_plane(UVec2::new(32, 24), tracer);

    // Steady state: samples grow, no spurious restarts.
    let s = run_to(&mut t.app, t.camera, 6);
    for _ in 0..5 {
        t.app.update();
    }
    let later = stats(&t.app, t.camera);
    assert_eq!(later.resets, s.resets, "a static scene restarted");
    assert_eq!(later.samples, s.samples + 5);
    assert_eq!(later.instances, 2);
    assert_eq!(later.triangles, 12 + 2);
    // The emissive plane's two triangles make the light list.
    assert_eq!(later.emissive_triangles, 2);

    assert_restarts(&mut t, "material colour", |app| {
        let mut materials = app.world_mut().resource_mut::<Assets<StandardMaterial>>();
        materials.get_mut(&material).unwrap().base_color = Color::linear_rgb(0.2, 0.8, 0.2);
    });
    let texture = t
        .app
        .world_mut()
        .resource_mut::<Assets<Image>>()
        .add(Image::new_fill(
            Extent3d::default(),
            bevy::render::render_resource::TextureDimension::D2,
            &[255, 255, 255, 255],
            bevy::render::render_resource::TextureFormat::Rgba8UnormSrgb,
            bevy::asset::RenderAssetUsages::all(),
        ));
    assert_restarts(&mut t, "texture assigned", |app| {
        let mut materials = app.world_mut().resource_mut::<Assets<StandardMaterial>>();
        materials.get_mut(&material).unwrap().base_color_texture = Some(texture.clone());
    });
    assert_restarts(&mut t, "texture edited", |app| {
        let mut images = app.world_mut().resource_mut::<Assets<Image>>();
        images.get_mut(&texture).unwrap().data = Some(vec![40, 40, 255, 255]);
    });
    assert_restarts(&mut t, "camera transform", |app| {
        let camera = t_camera(app);
        app.world_mut()
            .get_mut::<Transform>(camera)
            .unwrap()
            .translation
            .x += 0.5;
    });
    assert_restarts(&mut t, "camera projection", |app| {
        let camera = t_camera(app);
        if let Projection::Perspective(p) =
            &mut *app.world_mut().get_mut::<Projection>(camera).unwrap()
        {
            p.fov *= 0.8;
        }
    });
    assert_restarts(&mut t, "entity moved", |app| {
        app.world_mut()
            .get_mut::<Transform>(cube)
            .unwrap()
            .translation
            .y += 0.3;
    });
    assert_restarts(&mut t, "entity hidden", |app| {
        app.world_mut().entity_mut(cube).insert(Visibility::Hidden);
    });
    assert_restarts(&mut t, "entity shown", |app| {
        app.world_mut().entity_mut(cube).insert(Visibility::Visible);
    });
    assert_restarts(&mut t, "entity removed", |app| {
        app.world_mut().entity_mut(cube).remove::<Mesh3d>();
    });
    assert_restarts(&mut t, "clear colour", |app| {
        app.insert_resource(ClearColor(Color::linear_rgb(0.6, 0.1, 0.1)));
    });
    assert_restarts(&mut t, "max bounces", |app| {
        let camera = t_camera(app);
        app.world_mut()
            .get_mut::<PathTracer>(camera)
            .unwrap()
            .max_bounces = 1;
    });
    assert_restarts(&mut t, "firefly clamp", |app| {
        let camera = t_camera(app);
        app.world_mut()
            .get_mut::<PathTracer>(camera)
            .unwrap()
            .firefly_clamp = 0.05;
    });
    assert_restarts(&mut t, "ambient light", |app| {
        app.insert_resource(bevy::light::GlobalAmbientLight {
            brightness: 500.0,
            ..default()
        });
    });
    let sun = t
        .app
        .world_mut()
        .query_filtered::<Entity, With<DirectionalLight>>()
        .single(t.app.world())
        .unwrap();
    assert_restarts(&mut t, "light turned", |app| {
        app.world_mut()
            .get_mut::<Transform>(sun)
            .unwrap()
            .rotate_y(0.3);
    });
    assert_restarts(&mut t, "light dimmed", |app| {
        app.world_mut()
            .get_mut::<DirectionalLight>(sun)
            .unwrap()
            .illuminance *= 0.5;
    });
    assert_restarts(&mut t, "rect light added", |app| {
        app.world_mut().spawn((
            bevy::light::RectLight {
                intensity: 20_000.0,
                ..default()
            },
            Transform::from_xyz(0.0, 2.0, 1.0).looking_at(Vec3::ZERO, Vec3::Y),
        ));
    });
    // Lights that cannot be traced are skipped: no NaN, and no restart in every frame (NaN is
    // unequal to itself, so a NaN light would look changed in each).
    t.app.world_mut().spawn((
        PointLight::default(),
        Transform::from_xyz(f32::NAN, 1.0, 0.0),
    ));
    t.app.world_mut().spawn((
        SpotLight::default(),
        Transform::from_xyz(0.0, 2.0, 0.0).with_scale(Vec3::ZERO),
    ));
    // So is an environment of NaN intensity.
    let texel: Vec<u8> = [1.0f32; 4].iter().flat_map(|v| v.to_ne_bytes()).collect();
    let sky = t
        .app
        .world_mut()
        .resource_mut::<Assets<Image>>()
        .add(Image::new_fill(
            Extent3d {
                width: 4,
                height: 2,
                depth_or_array_layers: 1,
            },
            bevy::render::render_resource::TextureDimension::D2,
            &texel,
            bevy::render::render_resource::TextureFormat::Rgba32Float,
            bevy::asset::RenderAssetUsages::all(),
        ));
    t.app
        .world_mut()
        .entity_mut(t.camera)
        .insert(PathTracedEnvironment {
            image: sky,
            intensity: f32::NAN,
            rotation: Quat::IDENTITY,
        });
    let s = run_to(&mut t.app, t.camera, 2);
    for _ in 0..5 {
        t.app.update();
    }
    let later = stats(&t.app, t.camera);
    assert_eq!(
        later.resets, s.resets,
        "bad lights or environment restarted accumulation"
    );
    assert_eq!(later.samples, s.samples + 5);
    let image = read_accumulation(&mut t.app, t.camera).unwrap();
    assert_finite(image.radiance.iter().copied(), "bad lights");
    // The manual reset does not change the image; it only restarts it, then clears itself.
    let before = run_to(&mut t.app, t.camera, 4);
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .reset = true;
    t.app.update();
    t.app.update();
    let after = stats(&t.app, t.camera);
    assert_eq!(after.resets, before.resets + 1);
    assert!(
        !t.app.world().get::<PathTracer>(t.camera).unwrap().reset,
        "reset did not clear"
    );

    let target = t.target.clone();
    let resized = assert_restarts(&mut t, "viewport resize", |app| {
        let mut images = app.world_mut().resource_mut::<Assets<Image>>();
        images.get_mut(&target).unwrap().resize(Extent3d {
            width: 20,
            height: 10,
            depth_or_array_layers: 1,
        });
    });
    assert_eq!(resized.len(), 20 * 10);

    // max_samples stops tracing but keeps showing the image.
    let camera = t.camera;
    t.app
        .world_mut()
        .get_mut::<PathTracer>(camera)
        .unwrap()
        .max_samples = 12;
    let done = run_to(&mut t.app, camera, 12);
    for _ in 0..4 {
        t.app.update();
    }
    let held = stats(&t.app, camera);
    assert_eq!(held.samples, 12);
    assert!(held.converged);
    assert_eq!(held.resets, done.resets);

    // Toggle: raster, path traced, raster again. The raster frames must be identical.
    let path_traced = read_image_target(&mut t.app, &target).unwrap();
    t.app
        .world_mut()
        .get_mut::<PathTracer>(camera)
        .unwrap()
        .enabled = false;
    t.app.update();
    t.app.update();
    let raster = read_image_target(&mut t.app, &target).unwrap();
    assert_eq!(stats(&t.app, camera), PathTracerStats::default());
    assert!(read_accumulation(&mut t.app, camera).is_none());
    // The trace stage's per-view state (frame plan, wave buffers) goes with the image.
    assert_eq!(
        bevy_path_tracer::testing::traced_view_state(&mut t.app).0,
        0
    );
    assert_ne!(
        raster.1, path_traced.1,
        "disabling did not bring raster back"
    );
    t.app
        .world_mut()
        .get_mut::<PathTracer>(camera)
        .unwrap()
        .enabled = true;
    run_to(&mut t.app, camera, 3);
    let traced_again = read_image_target(&mut t.app, &target).unwrap();
    assert_ne!(traced_again.1, raster.1);
    t.app.world_mut().entity_mut(camera).remove::<PathTracer>();
    t.app.update();
    t.app.update();
    let raster_again = read_image_target(&mut t.app, &target).unwrap();
    assert_eq!(
        raster_again, raster,
        "removing the component did not restore the raster image"
    );
}

fn t_camera(app: &mut App) -> Entity {
    app.world_mut()
        .query_filtered::<Entity, With<Camera3d>>()
        .single(app.world())
        .unwrap()
}

/// Meshes the tracer cannot use are skipped (each with a warning) while the rest renders, and a
/// mesh repaired in place is picked up.
#[test]
fn bad_meshes_are_skipped_and_repairs_picked_up() {
    use bevy::asset::RenderAssetUsages;
    use bevy::mesh::{Indices, PrimitiveTopology};
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.0, 4.0),
        Vec3::ZERO,
        PathTracer::default(),
    );
    let lines = Mesh::new(PrimitiveTopology::LineList, RenderAssetUsages::default())
        .with_inserted_attribute(
            Mesh::ATTRIBUTE_POSITION,
            vec![[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0]],
        );
    spawn_mesh(
        &mut t.app,
        lines,
        StandardMaterial::default(),
        Transform::default(),
    );
    let broken = Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(
        Mesh::ATTRIBUTE_POSITION,
        vec![[-1.0f32, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]],
    )
    .with_inserted_indices(Indices::U32(vec![0, 1, 7]));
    let (broken_entity, _) = spawn_mesh(
        &mut t.app,
        broken,
        StandardMaterial::default(),
        Transform::default(),
    );
    spawn_mesh(
        &mut t.app,
        Sphere::new(0.5).mesh().ico(2).unwrap(),
        StandardMaterial {
            emissive: LinearRgba::rgb(1.0, 1.0, 1.0),
            ..default()
        },
        Transform::default(),
    );
    let s = run_to(&mut t.app, t.camera, 2);
    assert_eq!(s.instances, 1, "only the sphere is traceable");
    let image = read_accumulation(&mut t.app, t.camera).unwrap();
    assert_finite(image.radiance.iter().copied(), "bad meshes");
    assert!(
        image.radiance.iter().any(|l| l.x > 0.5),
        "the sphere is missing"
    );

    // Repair the broken mesh's indices: it joins the scene and the image restarts.
    let handle = t
        .app
        .world()
        .get::<Mesh3d>(broken_entity)
        .unwrap()
        .0
        .clone();
    t.app
        .world_mut()
        .resource_mut::<Assets<Mesh>>()
        .get_mut(&handle)
        .unwrap()
        .insert_indices(Indices::U32(vec![0, 1, 2]));
    let mut repaired = stats(&t.app, t.camera);
    for _ in 0..5 {
        t.app.update();
        repaired = stats(&t.app, t.camera);
        if repaired.instances == 2 {
            break;
        }
    }
    assert_eq!(repaired.instances, 2);
    assert_eq!(repaired.resets, s.resets + 1);
}

/// Meshes convert and BVHs build off the render thread: while a new mesh's BVH builds, the scene
/// without it keeps accumulating (no restart, no stall), the restart comes once, when it swaps
/// in, and a mesh edited in place is traced with its previous BVH until the new one is ready.
/// No frame waits for the conversion (MikkTSpace tangents, over 100 ms here): no frame of the
/// build is half as long, in at least one of three edits. At start-up, nothing is traced until
/// the first BVH exists.
#[test]
fn bvh_builds_never_block_a_frame_and_restart_only_when_they_swap_in() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 1,
        samples_per_frame: 1,
        max_samples: 0,
        ..default()
    };
    let mut t = test_app(
        UVec2::new(16, 16),
        Vec3::new(0.0, 0.0, 4.0),
        Vec3::ZERO,
        tracer,
    );
    t.app
        .insert_resource(ClearColor(Color::linear_rgb(1.0, 1.0, 1.0)));
    // 81,920 triangles with UVs and no tangents: a conversion (MikkTSpace) and BVH build of
    // many frames of a 16² image.
    let sphere = || Sphere::new(1.0).mesh().uv(256, 160);
    let (entity, _) = spawn_mesh(
        &mut t.app,
        sphere(),
        StandardMaterial {
            base_color: Color::BLACK,
            ..lambert()
        },
        Transform::default(),
    );

    // Start-up: the raster image stays (no samples) until the first BVH is in.
    let mut waited = 0;
    loop {
        t.app.update();
        let s = stats(&t.app, t.camera);
        if s.triangles > 0 {
            break;
        }
        assert_eq!(
            s.samples, 0,
            "traced an empty scene while its first BVH built: {s:?}"
        );
        waited += s.building_bvh as u32;
        assert!(waited < 10_000);
    }
    run_to(&mut t.app, t.camera, 3);
    let centre = |t: &mut crate::common::TestApp| {
        let image = read_accumulation(&mut t.app, t.camera).unwrap();
        image.radiance[8 * 16 + 8]
    };
    assert_eq!(
        centre(&mut t),
        Vec3::ZERO,
        "the black sphere fills the centre"
    );

    // Edit the mesh in place: move it aside, and back, and aside again if the frames' timing
    // needs another try.
    let handle = t.app.world().get::<Mesh3d>(entity).unwrap().0.clone();
    let mut offset = 0.0;
    for attempt in 1.. {
        offset = 3.0 - offset;
        let edited = sphere().translated_by(Vec3::new(offset, 0.0, 0.0));
        let started = std::time::Instant::now();
        bevy_path_tracer::testing::MeshGeometry::from_mesh(&edited).unwrap();
        let conversion = started.elapsed();
        let before = run_to(&mut t.app, t.camera, 4);
        *t.app
            .world_mut()
            .resource_mut::<Assets<Mesh>>()
            .get_mut(&handle)
            .unwrap() = edited;
        let (mut building_frames, mut last) = (0, before.clone());
        let mut longest_frame = std::time::Duration::ZERO;
        loop {
            let started = std::time::Instant::now();
            t.app.update();
            longest_frame = longest_frame.max(started.elapsed());
            let s = stats(&t.app, t.camera);
            if s.building_bvh {
                building_frames += 1;
                // The old BVH is still traced: accumulation goes on.
                assert_eq!(
                    s.resets, before.resets,
                    "restarted before the new BVH landed: {s:?}"
                );
                assert!(s.samples >= last.samples, "{last:?} → {s:?}");
            } else if s.resets != before.resets {
                assert_eq!(s.resets, before.resets + 1, "{before:?} → {s:?}");
                break;
            }
            last = s;
            assert!(building_frames < 10_000);
        }
        assert!(
            building_frames > 0,
            "the build never showed: it blocked a frame or was too quick to test"
        );
        assert!(
            last.samples > before.samples,
            "no samples were traced while the BVH built: {before:?} → {last:?}"
        );
        // A conversion on the render thread puts all of it into one frame, every time. On two
        // shared cores a frame is at times descheduled for as long (the other tests of the
        // binary, the host), so only three slow edits in a row fail.
        if longest_frame < conversion / 2 {
            break;
        }
        assert!(
            attempt < 3,
            "a frame took {longest_frame:?}, against {conversion:?} for the mesh's conversion, \
             in {attempt} edits in a row: it was converted on the render thread"
        );
        eprintln!(
            "a frame took {longest_frame:?} against {conversion:?} for the conversion; editing again"
        );
    }
    run_to(&mut t.app, t.camera, 2);
    let (expected, what) = if offset == 0.0 {
        (Vec3::ZERO, "the sphere is back in the centre")
    } else {
        (
            Vec3::ONE,
            "the moved sphere has left the centre: the white background shows",
        )
    };
    assert_eq!(centre(&mut t), expected, "{what}");
}

/// How a dispatch spreads its paths over threads (`trace::schedule`) must not change the image:
/// sample i of a pixel draws the same random numbers however the samples are batched and laid
/// out. One sample per frame, one thread per pixel, is held against batches shared by 16 lanes,
/// by 4 lanes (one of them tracing two samples, then a last batch of 1) and by 2 (a lower
/// `target_threads`), and against 16 samples per frame on one thread per pixel (a
/// `target_threads` below the pixel count), where each thread starts its next sample as soon as
/// a path ends. The wavefront schedule (`wavefront.wgsl`) is held to the same: in one wave per
/// frame, and in waves of 100 paths, which split a frame's samples of a pixel between waves and
/// leave the last wave part-full. All must agree up to the order of the floating-point sums,
/// and trace exactly the same rays. The scene has a light slot of each kind (emissive plane,
/// uniform environment, directional light).
#[test]
fn dispatch_layouts_match_one_sample_per_frame() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let render = |samples_per_frame: u32, dispatch: PathTracerDispatch| {
        let tracer = PathTracer {
            max_bounces: 3,
            samples_per_frame,
            russian_roulette_depth: 1,
            ..default()
        };
        let (mut t, _, _) = cube_on_plane(UVec2::new(16, 12), tracer);
        t.app.insert_resource(dispatch);
        bevy_path_tracer::offline::render(&mut t.app, t.camera, 16).unwrap()
    };
    let megakernel = |target_threads| PathTracerDispatch {
        target_threads,
        schedule: TraceSchedule::Megakernel,
        ..default()
    };
    let wavefront = |wave_paths: u64| PathTracerDispatch {
        schedule: TraceSchedule::Wavefront,
        wave_memory: wave_paths * WaveLayout::bytes_per_path(3),
        ..default()
    };
    let default_target = PathTracerDispatch::default().target_threads;
    let one = render(1, megakernel(default_target));
    assert_finite(one.radiance.iter().copied(), "one sample per frame");
    let peak = one
        .radiance
        .iter()
        .map(|c| c.max_element())
        .fold(0.0, f32::max);
    assert!(peak > 0.0, "the scene renders black");
    // 192 pixels: 1024 target threads give two lanes, 64 one.
    for (batch, dispatch) in [
        (16, megakernel(default_target)),
        (5, megakernel(default_target)),
        (3, megakernel(1024)),
        (16, megakernel(64)),
        (1, wavefront(1 << 20)),
        (16, wavefront(1 << 20)),
        (5, wavefront(100)),
    ] {
        let what = format!("{batch} samples per frame, {dispatch:?}");
        let image = render(batch, dispatch);
        assert_eq!(image.samples, 16);
        assert_eq!(image.rays, one.rays, "{what}: other rays were traced");
        for (i, (a, b)) in one.radiance.iter().zip(&image.radiance).enumerate() {
            let tolerance = 1e-5 * peak.max(a.max_element());
            assert!(
                (*a - *b).abs().max_element() <= tolerance,
                "{what}: pixel {i} is {b}, one sample per frame gave {a}"
            );
        }
        for (i, (a, b)) in one
            .luminance_second_moment
            .iter()
            .zip(&image.luminance_second_moment)
            .enumerate()
        {
            assert!(
                (a - b).abs() <= 1e-5 * a.max(1e-6),
                "{what}: pixel {i}'s second moment is {b}, against {a}"
            );
        }
    }
}

/// Switching the schedule while a view accumulates does not restart it, and the samples traced
/// by each schedule add up to the image either alone gives: sample i is the same path under
/// both.
#[test]
fn switching_the_schedule_keeps_accumulating() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    let tracer = PathTracer {
        max_bounces: 3,
        samples_per_frame: 4,
        max_samples: 16,
        russian_roulette_depth: 1,
        ..default()
    };
    let schedule = |schedule| PathTracerDispatch {
        schedule,
        ..default()
    };
    let (mut t, _, _) = cube_on_plane(UVec2::new(16, 12), tracer.clone());
    t.app.insert_resource(schedule(TraceSchedule::Megakernel));
    let halfway = run_to(&mut t.app, t.camera, 8);
    assert_eq!(halfway.samples, 8);
    t.app.insert_resource(schedule(TraceSchedule::Wavefront));
    let done = run_to(&mut t.app, t.camera, 16);
    assert_eq!(
        done.resets, halfway.resets,
        "the switch restarted accumulation"
    );
    let switched = read_accumulation(&mut t.app, t.camera).unwrap();
    assert_eq!(switched.samples, 16);

    let (mut t, _, _) = cube_on_plane(UVec2::new(16, 12), tracer);
    t.app.insert_resource(schedule(TraceSchedule::Wavefront));
    let alone = bevy_path_tracer::offline::render(&mut t.app, t.camera, 16).unwrap();
    assert_eq!(switched.rays, alone.rays, "other rays were traced");
    let peak = alone
        .radiance
        .iter()
        .map(|c| c.max_element())
        .fold(0.0, f32::max);
    assert!(peak > 0.0, "the scene renders black");
    for (i, (a, b)) in alone.radiance.iter().zip(&switched.radiance).enumerate() {
        assert!(
            (*a - *b).abs().max_element() <= 1e-5 * peak.max(a.max_element()),
            "pixel {i}: {b} after switching, {a} with the wavefront alone"
        );
    }
}
