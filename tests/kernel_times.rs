//! Kernel timings (`diagnostics::kernel_times`): with them on, the trace pass reports a GPU time for
//! each kernel its schedule dispatches and for no other, every time finite, not negative and
//! within the trace pass's own; the image is the same with them off (up to rounding). The GPU
//! time read with an image covers exactly the frames since it restarted.

use crate::common::{GPU, TestApp, lambert, spawn_mesh, test_app, test_app_with};
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore};
use bevy::prelude::*;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy_path_tracer::diagnostics::{
    PathTracerTimings, TraceKernel, kernel_time_history, trace_gpu_seconds,
};
use bevy_path_tracer::offline::{read_accumulation, render, run_until_samples};
use bevy_path_tracer::prelude::*;

/// A lit floor and an emissive sphere.
fn spawn_scene(app: &mut App) {
    spawn_mesh(
        app,
        Plane3d::new(Vec3::Y, Vec2::splat(2.0)).mesh().build(),
        lambert(),
        Transform::default(),
    );
    spawn_mesh(
        app,
        Sphere::new(0.4).mesh().ico(2).unwrap(),
        StandardMaterial {
            emissive: LinearRgba::rgb(4.0, 4.0, 4.0),
            ..lambert()
        },
        Transform::from_xyz(0.0, 0.6, 0.0),
    );
}

fn traced(schedule: TraceSchedule, kernel_timings: bool) -> (Vec<Vec3>, App) {
    let tracer = PathTracer {
        samples_per_frame: 2,
        max_bounces: 3,
        ..default()
    };
    let mut t = test_app_with(
        UVec2::new(16, 12),
        Vec3::new(0.0, 1.0, 3.0),
        Vec3::ZERO,
        tracer,
        RenderDiagnosticsPlugin,
    );
    t.app.insert_resource(PathTracerDispatch {
        schedule,
        ..default()
    });
    t.app.insert_resource(PathTracerTimings {
        per_kernel: kernel_timings,
        ..default()
    });
    spawn_scene(&mut t.app);
    let image = render(&mut t.app, t.camera, 32).unwrap();
    // Then trace on until diagnostics (which read back a frame or two late) hold some frames
    // of each kernel: the summing kernel compiles only once timings are asked for.
    t.app
        .world_mut()
        .get_mut::<PathTracer>(t.camera)
        .unwrap()
        .max_samples = 0;
    let start = std::time::Instant::now();
    while start.elapsed().as_secs() < 60 {
        t.app.update();
        let store = t.app.world().resource::<DiagnosticsStore>();
        let frames = kernel_time_history(store, None)
            .first()
            .map_or(0, |(_, v)| v.len());
        if (!kernel_timings && start.elapsed().as_secs() >= 2) || frames >= 8 {
            break;
        }
    }
    (image.radiance, t.app)
}

#[test]
fn kernel_timings_report_each_dispatched_kernel_within_the_trace_pass() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    use TraceKernel::*;
    for (schedule, expected) in [
        (
            TraceSchedule::Wavefront,
            vec![Generate, CameraRays, Trace, Shade, Advance, Gather, Next],
        ),
        (TraceSchedule::Megakernel, vec![Megakernel]),
    ] {
        let (untimed_image, untimed) = traced(schedule, false);
        let store = untimed.world().resource::<DiagnosticsStore>();
        assert!(
            kernel_time_history(store, None).is_empty(),
            "{schedule:?}: kernels timed while kernel timings are off"
        );
        let (image, app) = traced(schedule, true);
        // Equal up to rounding: static instances merge at a frame that depends on timing.
        for (a, b) in image.iter().zip(&untimed_image) {
            assert!(
                (*a - *b).abs().max_element() <= 1e-4 * b.max_element().max(1e-3),
                "{schedule:?}: timing changed the image: {a} against {b}"
            );
        }
        let store = app.world().resource::<DiagnosticsStore>();
        let history = kernel_time_history(store, None);
        let kernels: Vec<TraceKernel> = history.iter().map(|(k, _)| *k).collect();
        assert_eq!(kernels, expected, "{schedule:?}: kernels reported");
        let pass: Vec<f64> = store
            .get(&DiagnosticPath::const_new(
                "render/path_tracer/trace/elapsed_gpu",
            ))
            .expect("the trace pass is timed")
            .measurements()
            .map(|m| m.value)
            .collect();
        let frames = history[0].1.len();
        assert!(frames >= 4, "{schedule:?}: only {frames} frames timed");
        assert!(pass.len() >= frames);
        for (kernel, values) in &history {
            assert_eq!(values.len(), frames, "{schedule:?}: frames of {kernel:?}");
            for v in values {
                assert!(
                    v.is_finite() && *v >= 0.0,
                    "{schedule:?}: {kernel:?} took {v} ms"
                );
            }
        }
        // Each frame's diagnostics arrive together, so the newest values are the same frames.
        // The pass's own stamps enclose the kernels' first and last.
        let pass = &pass[pass.len() - frames..];
        for (i, pass_ms) in pass.iter().enumerate() {
            let sum: f64 = history.iter().map(|(_, v)| v[i]).sum();
            assert!(
                sum <= pass_ms * 1.001 + 1e-4,
                "{schedule:?}, frame {i}: kernels sum to {sum} ms in a pass of {pass_ms} ms"
            );
        }
    }
}

/// With `PathTracerTimings::total`, an image carries the GPU time of exactly the frames that
/// made it: none while the time is off, none when it was turned on partway (the first frames went
/// untimed), a positive time within the wall clock from its first frame on, one that restarts
/// with the image (a total kept across the restart would count more frames than the image has)
/// and grows as it goes on.
#[test]
fn the_gpu_time_covers_every_frame_since_the_image_restarted() {
    let _gpu = GPU.lock().unwrap_or_else(|e| e.into_inner());
    for schedule in [TraceSchedule::Wavefront, TraceSchedule::Megakernel] {
        let tracer = PathTracer {
            samples_per_frame: 2,
            max_bounces: 3,
            ..default()
        };
        let TestApp {
            mut app, camera, ..
        } = test_app(
            UVec2::new(16, 12),
            Vec3::new(0.0, 1.0, 3.0),
            Vec3::ZERO,
            tracer,
        );
        let timings = |total| PathTracerTimings { total, ..default() };
        app.insert_resource(PathTracerDispatch {
            schedule,
            ..default()
        });
        app.insert_resource(timings(false));
        spawn_scene(&mut app);
        render(&mut app, camera, 8).unwrap();
        let off = trace_gpu_seconds(&mut app, camera);
        assert_eq!(off, None, "{schedule:?}: timed while off");

        app.insert_resource(timings(true));
        app.world_mut()
            .get_mut::<PathTracer>(camera)
            .unwrap()
            .max_samples = 16;
        run_until_samples(&mut app, camera, 16).unwrap();
        let partly = read_accumulation(&mut app, camera).unwrap();
        assert_eq!(partly.samples, 16);
        assert_eq!(
            trace_gpu_seconds(&mut app, camera),
            None,
            "{schedule:?}: a time for an image whose first frames went untimed"
        );

        let started = std::time::Instant::now();
        render(&mut app, camera, 16).unwrap();
        let wall = started.elapsed().as_secs_f64();
        let seconds = trace_gpu_seconds(&mut app, camera)
            .unwrap_or_else(|| panic!("{schedule:?}: no time for an image timed throughout"));
        assert!(
            seconds.is_finite() && seconds > 0.0 && seconds <= wall,
            "{schedule:?}: {seconds} s of GPU time in {wall} s"
        );

        render(&mut app, camera, 4).unwrap();
        let first = trace_gpu_seconds(&mut app, camera)
            .unwrap_or_else(|| panic!("{schedule:?}: the total did not restart with the image"));
        app.world_mut()
            .get_mut::<PathTracer>(camera)
            .unwrap()
            .max_samples = 8;
        run_until_samples(&mut app, camera, 8).unwrap();
        let more = read_accumulation(&mut app, camera).unwrap();
        assert_eq!(more.samples, 8);
        let later = trace_gpu_seconds(&mut app, camera)
            .unwrap_or_else(|| panic!("{schedule:?}: no time after going on"));
        assert!(
            later > first,
            "{schedule:?}: {later} s at 8 spp against {first} s at 4"
        );
        // A camera back in raster keeps no timer.
        assert_eq!(bevy_path_tracer::testing::traced_view_state(&mut app).1, 1);
        app.world_mut()
            .get_mut::<PathTracer>(camera)
            .unwrap()
            .enabled = false;
        app.update();
        app.update();
        assert_eq!(
            bevy_path_tracer::testing::traced_view_state(&mut app),
            (0, 0),
            "{schedule:?}: the frame plan or the timer outlived the image"
        );
    }
}
