//! Path-tracing throughput on the Cornell box, headless: wall time per frame over many frames
//! after warm-up, with the GPU drained before the clock stops, so the figure is the sustained
//! rate of frames (CPU and GPU overlapped), not one frame's latency.
//!
//! `cargo run --release --example bench -- [--size 1920x1080] [--spp 1,4,16] [--frames 60]
//! [--bounces 8] [--rr-depth 5] [--light-sampling mis|lights|bsdf] [--target-threads N]
//! [--schedule megakernel|wavefront] [--wave-memory BYTES] [--merge on|off]
//! [--axis-copies on|off] [--kernel-times]
//! [--static-frames 200] [--pipelined] [--fragment-resolve] [--sun] [--all-features]
//! [--wgsl NAME=FILE ...]`
//!
//! `--wgsl bvh.wgsl=variant.wgsl` replaces one of the crate's shaders before anything is measured
//! (as in `benches/rays.rs`).
//!
//! `GPU ms per spp` is the trace pass's median time per frame from GPU timestamps (Bevy's render
//! diagnostics), where the adapter has them: the GPU's share of a frame without Bevy's CPU side.
//!
//! `--target-threads` and `--schedule` set [`PathTracerDispatch`]: how many threads the
//! megakernel aims for, and which schedule traces the paths. `--merge off` traces each of the
//! box's instances through its own BVH instead of one merged BVH, and `--axis-copies off` keeps one
//! copy of the triangles instead of one per cyclic axis order ([`PathTracerSceneOptions`]).
//!
//! `--kernel-times` turns on `PathTracerTimings::per_kernel` and prints, per row, each
//! trace kernel's median GPU time per frame and per sample (a timestamp after every dispatch,
//! summed by kernel; the timestamps themselves cost a little, so compare `GPU ms per spp` only
//! between runs with the same setting).
//!
//! Each row also lists every GPU span of Bevy's render diagnostics beside the trace's (what
//! Bevy still runs under a traced view), median per frame.
//!
//! Last, it times the CPU side of a frame for the static scene once converged (nothing
//! dispatched), against the same app rendering raster, `--static-frames` frames each.
//!
//! `--pipelined` runs the render world on its own thread, one frame behind the main world, as
//! Bevy's default plugins do in a windowed app (the headless default renders each frame inside
//! its `App::update`). The frame time is then the longer of the two worlds' CPU time and the
//! GPU's, which is what a user's app sustains. The render world cannot be read between
//! updates then, so rays per path (from the accumulation buffer) are not printed.
//!
//! `--fragment-resolve` takes storage usage off the camera's main texture, so the traced image
//! is written into it by the fragment pass instead of the compute pass.
//!
//! `--sun` adds a directional light with shadow maps above the box (its roof keeps the light
//! out), whose four shadow cascades Bevy renders for a raster view and not for a traced one; the
//! GPU spans of the static scene's raster frames are printed as well, to show what they cost.
//!
//! `--all-features` adds one speck far outside the box whose material uses every optional
//! shader feature (alpha mask, texture, normal map, transmission, culling), so the same image
//! is traced by the pipeline with all of them compiled in: the cost a scene would pay if the
//! tracer did not specialise its shader.

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy::render::{pipelined_rendering::PipelinedRenderingPlugin, renderer::RenderAdapterInfo};
use bevy_path_tracer::diagnostics::{
    PathTracerDiagnosticsPlugin, PathTracerTimings, TraceKernel, kernel_time_history,
    trace_gpu_times,
};
use bevy_path_tracer::offline::{
    headless_app_with, headless_plugins, image_target, read_accumulation, wait_for_gpu,
};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::{CornellBox, spawn_in};
use std::time::Instant;

#[path = "support/on_off.rs"]
mod on_off;
use on_off::on_off;
#[path = "support/shader_override.rs"]
mod shader_override;

/// Waits for the GPU to finish what was submitted; a clock read after a failed wait would time
/// nothing, so the benchmark stops instead.
fn wait_or_exit(app: &App) {
    if let Err(e) = wait_for_gpu(app) {
        eprintln!("bench: {e}");
        std::process::exit(1);
    }
}

/// CPU milliseconds of one frame's three parts: the main world's schedule, the extraction into
/// the render world, and the render world's schedule (which records and submits the GPU work).
#[derive(Clone, Copy, Default)]
struct FrameParts {
    main: f64,
    extract: f64,
    render: f64,
}

/// One `App::update`, its parts timed apart: the same steps in the same order as Bevy's
/// `SubApps::update`. With pipelined rendering the render world is on its own thread, and only
/// the whole update is timed (as `main`).
fn timed_update(app: &mut App, pipelined: bool) -> FrameParts {
    let t0 = Instant::now();
    if pipelined {
        app.update();
        return FrameParts {
            main: t0.elapsed().as_secs_f64() * 1e3,
            ..default()
        };
    }
    let apps = app.sub_apps_mut();
    apps.main.run_default_schedule();
    let t1 = Instant::now();
    let (mut extract, mut render) = (0.0, 0.0);
    for sub_app in apps.sub_apps.values_mut() {
        let t = Instant::now();
        sub_app.extract(apps.main.world_mut());
        let t_extracted = Instant::now();
        sub_app.update();
        extract += (t_extracted - t).as_secs_f64() * 1e3;
        render += t_extracted.elapsed().as_secs_f64() * 1e3;
    }
    apps.main.world_mut().clear_trackers();
    FrameParts {
        main: (t1 - t0).as_secs_f64() * 1e3,
        extract,
        render,
    }
}

/// Medians of each part over `frames`.
fn median_parts(frames: &[FrameParts]) -> FrameParts {
    let part = |f: fn(&FrameParts) -> f64| median(frames.iter().map(f).collect()).unwrap_or(0.0);
    FrameParts {
        main: part(|p| p.main),
        extract: part(|p| p.extract),
        render: part(|p| p.render),
    }
}

/// The middle value (the upper one of an even count), or `None` for no values.
fn median(mut values: Vec<f64>) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied()
}

/// Each render diagnostic ending in `elapsed_gpu` (one per GPU span Bevy's passes and the
/// tracer record): its path, median over the frames measured since `since`, and how many.
fn pass_gpu_times(world: &World, since: Instant) -> Vec<(String, f64, usize)> {
    let store = world.resource::<bevy::diagnostic::DiagnosticsStore>();
    let mut passes: Vec<(String, f64, usize)> = store
        .iter()
        .filter(|d| d.path().as_str().ends_with("/elapsed_gpu"))
        .filter_map(|d| {
            let values: Vec<f64> = d
                .measurements()
                .filter(|m| m.time > since)
                .map(|m| m.value)
                .collect();
            let n = values.len();
            Some((d.path().as_str().to_string(), median(values)?, n))
        })
        .collect();
    passes.sort_by(|a, b| b.1.total_cmp(&a.1));
    passes
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut size, mut spp_list, mut frames, mut bounces) =
        (UVec2::new(1920, 1080), vec![1u32, 4, 16], 60u32, 8u32);
    let mut all_features = false;
    let mut static_frames = 200usize;
    let mut pipelined = false;
    let mut fragment_resolve = false;
    let mut sun = false;
    let mut roulette = PathTracer::default().russian_roulette_depth;
    let mut light_sampling = LightSampling::Mis;
    let mut dispatch = PathTracerDispatch::default();
    let mut options = PathTracerSceneOptions::default();
    let mut timings = PathTracerTimings::default();
    let mut wgsl = Vec::new();
    while let Some(arg) = args.next() {
        if arg == "--all-features" {
            all_features = true;
            continue;
        }
        if arg == "--sun" {
            sun = true;
            continue;
        }
        if arg == "--fragment-resolve" {
            fragment_resolve = true;
            continue;
        }
        if arg == "--pipelined" {
            pipelined = true;
            continue;
        }
        if arg == "--kernel-times" {
            timings.per_kernel = true;
            continue;
        }
        let value = args.next().unwrap_or_default();
        match arg.as_str() {
            "--size" => {
                let (w, h) = value.split_once('x').expect("--size WxH");
                size = UVec2::new(w.parse().expect("width"), h.parse().expect("height"));
            }
            "--spp" => {
                spp_list = value
                    .split(',')
                    .map(|s| s.parse().expect("--spp N,M,…"))
                    .collect()
            }
            "--frames" => frames = value.parse().expect("--frames N"),
            "--static-frames" => static_frames = value.parse().expect("--static-frames N"),
            "--bounces" => bounces = value.parse().expect("--bounces N"),
            "--rr-depth" => roulette = value.parse().expect("--rr-depth N"),
            "--light-sampling" => {
                light_sampling = match value.as_str() {
                    "mis" => LightSampling::Mis,
                    "lights" => LightSampling::Lights,
                    "bsdf" => LightSampling::Bsdf,
                    other => panic!("--light-sampling mis|lights|bsdf, not {other:?}"),
                }
            }
            "--wave-memory" => dispatch.wave_memory = value.parse().expect("--wave-memory BYTES"),
            "--target-threads" => {
                dispatch.target_threads = value.parse().expect("--target-threads N")
            }
            "--schedule" => {
                dispatch.schedule = match value.as_str() {
                    "megakernel" => TraceSchedule::Megakernel,
                    "wavefront" => TraceSchedule::Wavefront,
                    other => panic!("--schedule megakernel|wavefront, not {other:?}"),
                }
            }
            "--merge" => {
                options.merge_static_instances =
                    on_off(&arg, &value).unwrap_or_else(|e| panic!("{e}"))
            }
            "--axis-copies" => {
                options.axis_order_copies = on_off(&arg, &value).unwrap_or_else(|e| panic!("{e}"))
            }
            "--wgsl" => wgsl.push(shader_override::parse(&value).unwrap_or_else(|e| panic!("{e}"))),
            other => {
                eprintln!("unknown argument {other}");
                std::process::exit(2);
            }
        }
    }

    // Render diagnostics time the trace pass with GPU timestamps where the adapter has them.
    let mut app = if pipelined {
        let mut app = App::new();
        app.add_plugins((
            headless_plugins().enable::<PipelinedRenderingPlugin>(),
            PathTracerPlugin,
            PathTracerDiagnosticsPlugin,
            RenderDiagnosticsPlugin,
        ));
        app.finish();
        app.cleanup();
        app
    } else {
        headless_app_with((PathTracerDiagnosticsPlugin, RenderDiagnosticsPlugin))
    };
    shader_override::apply(&mut app, &wgsl).unwrap_or_else(|e| panic!("{e}"));
    app.insert_resource(dispatch);
    app.insert_resource(timings);
    app.insert_resource(options.clone());
    app.insert_resource(bevy::light::GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    });
    app.insert_resource(ClearColor(Color::BLACK));
    let target = image_target(&mut app, size);
    let texture = app
        .world_mut()
        .resource_mut::<Assets<Image>>()
        .add(Image::default());
    spawn_in(app.world_mut(), |commands, meshes, materials| {
        CornellBox::spawn(commands, meshes, materials);
        if sun {
            commands.spawn((
                DirectionalLight {
                    shadow_maps_enabled: true,
                    ..default()
                },
                Transform::default().looking_to(Vec3::new(0.3, -1.0, 0.4), Vec3::Y),
            ));
        }
        if all_features {
            commands.spawn((
                Mesh3d(meshes.add(Sphere::new(1e-3).mesh().uv(8, 4))),
                MeshMaterial3d(materials.add(StandardMaterial {
                    base_color_texture: Some(texture.clone()),
                    normal_map_texture: Some(texture),
                    alpha_mode: AlphaMode::Mask(0.5),
                    specular_transmission: 0.5,
                    ..default()
                })),
                Transform::from_xyz(0.0, -1000.0, 0.0),
            ));
        }
    });
    let camera = app
        .world_mut()
        .spawn((
            Camera3d::default(),
            RenderTarget::Image(target.into()),
            CornellBox::camera_transform(),
            CornellBox::projection(),
            Msaa::Off,
            PathTracer {
                max_samples: 0,
                max_bounces: bounces,
                russian_roulette_depth: roulette,
                light_sampling,
                ..default()
            },
        ))
        .id();
    // `PathTracer`'s hook adds storage usage through a command: let it land, then undo it.
    app.world_mut().flush();
    if fragment_resolve {
        app.world_mut()
            .entity_mut(camera)
            .insert(bevy::camera::CameraMainTextureUsages::default());
    }

    // Warm up: pipelines compile, the BVH builds, the first samples land.
    let started = Instant::now();
    while app.world().get::<PathTracerStats>(camera).unwrap().samples == 0 {
        app.update();
        assert!(
            started.elapsed().as_secs() < 300,
            "the path tracer never started"
        );
    }
    // The merged BVH of the static instances lands a few frames after the first samples.
    while app
        .world()
        .get::<PathTracerStats>(camera)
        .unwrap()
        .building_bvh
    {
        app.update();
    }
    let stats = app.world().get::<PathTracerStats>(camera).unwrap().clone();
    let adapter = app.world().resource::<RenderAdapterInfo>().0.clone();
    println!(
        "adapter: {} ({:?}, {})",
        adapter.name, adapter.backend, adapter.driver_info
    );
    println!(
        "scene: Cornell box, {}x{}, {} instances ({} merged), max {bounces} bounces, light sampling {light_sampling:?}, Russian roulette from bounce {}{}",
        size.x,
        size.y,
        stats.instances,
        stats.merged_instances,
        roulette,
        if all_features {
            ", every shader feature compiled in"
        } else {
            ""
        }
    );

    if timings.per_kernel {
        // Kernel sums start once their pipeline has compiled: time no row before.
        let start = Instant::now();
        while start.elapsed().as_secs() < 60
            && kernel_time_history(
                app.world().resource::<bevy::diagnostic::DiagnosticsStore>(),
                None,
            )
            .is_empty()
        {
            app.update();
        }
    }
    let mut rows = Vec::new();
    let mut kernel_rows = Vec::new();
    let mut pass_rows = Vec::new();
    let mut cpu_rows = Vec::new();
    for &spp in &spp_list {
        app.world_mut()
            .get_mut::<PathTracer>(camera)
            .unwrap()
            .samples_per_frame = spp;
        let mut seen = None;
        let mut gpu_times = Vec::new();
        for _ in 0..10 {
            app.update();
        }
        wait_or_exit(&app);
        gpu_times.extend(trace_gpu_times(&app, &mut seen));
        gpu_times.clear();
        let t0 = Instant::now();
        let mut parts = Vec::new();
        for _ in 0..frames {
            parts.push(timed_update(&mut app, pipelined));
            gpu_times.extend(trace_gpu_times(&app, &mut seen));
        }
        wait_or_exit(&app);
        let elapsed = t0.elapsed().as_secs_f64();
        // Readbacks lag a frame or two: the last measurements arrive with later updates, which
        // trace more samples but are not on the clock.
        for _ in 0..3 {
            app.update();
            gpu_times.extend(trace_gpu_times(&app, &mut seen));
        }
        let gpu_ms_spp = median(gpu_times).map(|ms| ms / spp as f64);
        let ms_frame = elapsed * 1e3 / frames as f64;
        let ms_spp = ms_frame / spp as f64;
        let mpaths = (size.x as f64 * size.y as f64 * spp as f64 * frames as f64) / elapsed / 1e6;
        // Rays per path over everything accumulated so far (counted on the GPU), which turns
        // paths per second into rays per second.
        let rays_per_path = (!pipelined).then(|| {
            let image = read_accumulation(&mut app, camera).expect("the camera traces");
            image.rays as f64 / (size.x as f64 * size.y as f64 * image.samples.max(1) as f64)
        });
        rows.push((spp, ms_frame, ms_spp, gpu_ms_spp, mpaths, rays_per_path));
        cpu_rows.push((spp, median_parts(&parts)));
        pass_rows.push((spp, pass_gpu_times(app.world(), t0)));
        if timings.per_kernel {
            let store = app.world().resource::<bevy::diagnostic::DiagnosticsStore>();
            // The frames timed in this row, as for the trace pass's GPU time.
            let kernels: Vec<(TraceKernel, f64, usize)> = kernel_time_history(store, Some(t0))
                .into_iter()
                .filter_map(|(kernel, values)| {
                    let n = values.len();
                    Some((kernel, median(values)?, n))
                })
                .collect();
            kernel_rows.push((spp, kernels));
        }
    }
    println!();
    println!(
        "| spp/frame | ms/frame | ms per spp | GPU ms per spp (median frame) | Mpaths/s | rays per path | G rays/s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (spp, ms_frame, ms_spp, gpu_ms_spp, mpaths, rays_per_path) in rows {
        let gpu = gpu_ms_spp.map_or("–".into(), |g| format!("{g:.3}"));
        let (per_path, grays) = rays_per_path.map_or(("–".into(), "–".into()), |r| {
            (format!("{r:.2}"), format!("{:.2}", mpaths * r * 1e-3))
        });
        println!(
            "| {spp} | {ms_frame:.2} | {ms_spp:.3} | {gpu} | {mpaths:.1} | {per_path} | {grays} |"
        );
    }
    if !pipelined {
        println!();
        println!("| spp/frame | CPU ms per frame (median): main | extract | render |");
        println!("| --- | --- | --- | --- |");
        for (spp, p) in &cpu_rows {
            println!(
                "| {spp} | {:.3} | {:.3} | {:.3} |",
                p.main, p.extract, p.render
            );
        }
    }
    // Every GPU span Bevy's render diagnostics recorded, the trace among them: what else a
    // traced frame costs on the GPU (the raster passes still run under a traced view).
    for (spp, passes) in &pass_rows {
        println!();
        println!("| {spp} spp/frame: GPU span | ms per frame (median) | frames |");
        println!("| --- | --- | --- |");
        for (path, ms, n) in passes {
            println!("| {path} | {ms:.3} | {n} |");
        }
    }
    for (spp, kernels) in &kernel_rows {
        let total: f64 = kernels.iter().map(|(_, ms, _)| ms).sum();
        println!();
        println!(
            "| {spp} spp/frame: kernel | GPU ms per frame (median) | ms per spp | share | frames |"
        );
        println!("| --- | --- | --- | --- | --- |");
        for (kernel, ms, n) in kernels {
            println!(
                "| {} | {ms:.3} | {:.3} | {:.1} % | {n} |",
                kernel.name(),
                ms / *spp as f64,
                100.0 * ms / total.max(1e-12)
            );
        }
        println!("| sum | {total:.3} | {:.3} | | |", total / *spp as f64);
    }

    // CPU cost of a frame once the image has converged: nothing is dispatched, nothing changed,
    // so what remains is Bevy's own frame plus the tracer's change detection and extraction.
    // The median of many frames, each timed alone.
    let converged_at = app.world().get::<PathTracerStats>(camera).unwrap().samples + 1;
    app.world_mut()
        .get_mut::<PathTracer>(camera)
        .unwrap()
        .max_samples = converged_at;
    while !app
        .world()
        .get::<PathTracerStats>(camera)
        .unwrap()
        .converged
    {
        app.update();
    }
    wait_or_exit(&app);
    let frame_times = |app: &mut App| {
        let parts: Vec<FrameParts> = (0..static_frames.max(1))
            .map(|_| timed_update(app, pipelined))
            .collect();
        let mut times: Vec<f64> = parts
            .iter()
            .map(|p| p.main + p.extract + p.render)
            .collect();
        times.sort_by(f64::total_cmp);
        let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
        (at(0.5), at(0.1), at(0.9), median_parts(&parts))
    };
    let traced_since = Instant::now();
    let traced = frame_times(&mut app);
    let traced_passes = pass_gpu_times(app.world(), traced_since);
    // The same app rendering raster, for what Bevy's frame costs without the tracer's work.
    app.world_mut()
        .get_mut::<PathTracer>(camera)
        .unwrap()
        .enabled = false;
    for _ in 0..20 {
        app.update();
    }
    let raster_since = Instant::now();
    let raster = frame_times(&mut app);
    let raster_passes = pass_gpu_times(app.world(), raster_since);
    println!();
    println!(
        "| static scene, {static_frames} frames | median ms/frame | 10th–90th percentile | main | extract | render |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for (name, (median, low, high, p)) in [("path traced, converged", traced), ("raster", raster)] {
        println!(
            "| {name} | {median:.3} | {low:.3}–{high:.3} | {:.3} | {:.3} | {:.3} |",
            p.main, p.extract, p.render
        );
    }
    for (name, passes) in [
        ("path traced, converged", traced_passes),
        ("raster", raster_passes),
    ] {
        println!();
        println!("| static scene, {name}: GPU span | ms per frame (median) | frames |");
        println!("| --- | --- | --- |");
        for (path, ms, n) in passes {
            println!("| {path} | {ms:.3} | {n} |");
        }
    }
}
