//! Renders a glTF file headless to EXR and/or PNG.
//!
//! ```text
//! cargo run --release --example render -- scene.glb [--spp N] [--size WxH] [--camera K]
//!     [--max-bounces B] [--background r,g,b | --env sky.hdr] [--exposure EV100]
//!     [--seed S] [--out image.exr] [--out image.png] [--stats stats.json]
//! ```
//!
//! The EXR is linear f32 and scene-referred: radiance in Bevy's units before exposure and
//! tonemapping. The PNG is what the camera displays: exposure (Bevy's default EV100 9.7 unless
//! `--exposure`), Bevy's default tonemapping, sRGB. `--camera K` picks the file's K-th
//! perspective camera in node order (default 0); a file without cameras is seen from
//! `scene_file::fallback_camera`. `--seed` picks the random sequence (`PathTracer::seed`):
//! renders with different seeds are independent. Bevy's ambient light is off. `--stats` gives
//! `gpu_seconds`, the trace passes' time from timestamp queries (`PathTracerTimings::total`;
//! on lavapipe, the time its threads ran the trace work), or `null` where the adapter has none,
//! with the exact ray count, the triangle and instance counts and the BLAS build time. Bad input exits non-zero with a message,
//! never a panic.

use bevy::camera::Exposure;
use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::render::{RenderApp, renderer::RenderAdapterInfo};
use bevy_path_tracer::diagnostics::{
    PathTracerDiagnosticsPlugin, PathTracerTimings, trace_gpu_seconds,
};
use bevy_path_tracer::offline::{
    gltf_camera, headless_app_with, read_accumulation, read_image_target, spawn_gltf,
};
use bevy_path_tracer::output::write_exr;
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scene_file::{CameraSource, check_scene_path};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

const USAGE: &str = "usage: render SCENE.gltf|.glb [--spp N] [--size WxH] [--camera K] \
[--max-bounces B] [--background r,g,b | --env FILE.hdr] [--exposure EV100] [--seed S] \
[--out FILE.exr|.png]... [--stats FILE.json]";

struct Options {
    scene: PathBuf,
    spp: u32,
    size: UVec2,
    camera: Option<usize>,
    max_bounces: u32,
    background: Vec3,
    env: Option<PathBuf>,
    exposure: Option<f32>,
    seed: u32,
    exr: Option<PathBuf>,
    png: Option<PathBuf>,
    stats: Option<PathBuf>,
}

fn parse<T: std::str::FromStr>(option: &str, value: Option<String>) -> Result<T, String> {
    let value = value.ok_or(format!("{option} needs a value"))?;
    value
        .parse()
        .map_err(|_| format!("{option}: cannot read {value:?}"))
}

fn parse_args(args: impl Iterator<Item = String>) -> Result<Options, String> {
    let mut o = Options {
        scene: PathBuf::new(),
        spp: 64,
        size: UVec2::new(512, 512),
        camera: None,
        max_bounces: PathTracer::default().max_bounces,
        background: Vec3::ZERO,
        env: None,
        exposure: None,
        seed: PathTracer::default().seed,
        exr: None,
        png: None,
        stats: None,
    };
    let mut scene = None;
    let mut args = args.peekable();
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--spp" => o.spp = parse(&arg, args.next())?,
            "--size" => {
                let v: String = parse(&arg, args.next())?;
                let (w, h) = v
                    .split_once('x')
                    .ok_or(format!("--size: {v:?} is not WxH"))?;
                o.size = UVec2::new(
                    parse("--size width", Some(w.into()))?,
                    parse("--size height", Some(h.into()))?,
                );
            }
            "--camera" => o.camera = Some(parse(&arg, args.next())?),
            "--max-bounces" => o.max_bounces = parse(&arg, args.next())?,
            "--background" => {
                let v: String = parse(&arg, args.next())?;
                let c: Vec<f32> = v
                    .split(',')
                    .map(|x| parse("--background", Some(x.trim().into())))
                    .collect::<Result<_, _>>()?;
                let [r, g, b] = c[..] else {
                    return Err(format!("--background: {v:?} is not r,g,b"));
                };
                o.background = Vec3::new(r, g, b);
                if !o.background.is_finite() || o.background.min_element() < 0.0 {
                    return Err(format!(
                        "--background: {v:?} must be finite and non-negative"
                    ));
                }
            }
            "--env" => o.env = Some(parse(&arg, args.next())?),
            "--exposure" => o.exposure = Some(parse(&arg, args.next())?),
            "--seed" => o.seed = parse(&arg, args.next())?,
            "--out" => {
                let path: PathBuf = parse(&arg, args.next())?;
                match path
                    .extension()
                    .and_then(|e| e.to_str())
                    .map(str::to_lowercase)
                    .as_deref()
                {
                    Some("exr") => o.exr = Some(path),
                    Some("png") => o.png = Some(path),
                    _ => {
                        return Err(format!(
                            "--out {}: the name must end in .exr or .png",
                            path.display()
                        ));
                    }
                }
            }
            "--stats" => o.stats = Some(parse(&arg, args.next())?),
            a if a.starts_with('-') => return Err(format!("unknown option {a}")),
            _ if scene.is_some() => return Err(format!("a second scene file {arg:?}")),
            _ => scene = Some(PathBuf::from(arg)),
        }
    }
    o.scene = scene.ok_or("no scene file given")?;
    if o.size.x == 0 || o.size.y == 0 {
        return Err(format!(
            "--size {}x{}: both sides must be at least 1",
            o.size.x, o.size.y
        ));
    }
    if o.spp == 0 {
        return Err("--spp must be at least 1".into());
    }
    if o.env.is_some() && o.background != Vec3::ZERO {
        return Err("--background and --env exclude each other".into());
    }
    if o.exr.is_none() && o.png.is_none() {
        return Err("nothing to write: give --out FILE.exr and/or --out FILE.png".into());
    }
    Ok(o)
}

fn main() -> ExitCode {
    let options = match parse_args(std::env::args().skip(1)) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("render: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    match run(&options) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("render: {e}");
            ExitCode::from(1)
        }
    }
}

fn run(o: &Options) -> Result<(), String> {
    check_scene_path(&o.scene).map_err(|e| e.to_string())?;
    let started = Instant::now();
    // The GPU time in the JSON summary comes from the diagnostics' timer.
    let mut app = headless_app_with(PathTracerDiagnosticsPlugin);
    app.insert_resource(PathTracerTimings {
        total: true,
        ..default()
    });
    app.insert_resource(GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    });
    app.insert_resource(ClearColor(Color::linear_rgb(
        o.background.x,
        o.background.y,
        o.background.z,
    )));
    let root = spawn_gltf(&mut app, &o.scene).map_err(|e| e.to_string())?;
    let tracer = PathTracer {
        max_bounces: o.max_bounces,
        max_samples: o.spp,
        samples_per_frame: bevy_path_tracer::offline::batch_samples(
            o.size,
            &PathTracerDispatch::default(),
        ),
        seed: o.seed,
        ..default()
    };
    let (camera, target, source) = gltf_camera(&mut app, root, o.camera, o.size, tracer)
        .map_err(|e| format!("{}: {e}", o.scene.display()))?;
    let transform = *app.world().get::<Transform>(camera).unwrap();
    let mut camera = app.world_mut().entity_mut(camera);
    if let Some(ev100) = o.exposure {
        camera.insert(Exposure { ev100 });
    }
    let camera = camera.id();
    if let Some(env) = &o.env {
        let image = bevy_path_tracer::offline::load_environment(&mut app, env)
            .map_err(|e| format!("--env {e}"))?;
        app.world_mut()
            .entity_mut(camera)
            .insert(PathTracedEnvironment { image, ..default() });
    }
    match source {
        CameraSource::File(k) => eprintln!("render: {}: the file's camera {k}", o.scene.display()),
        CameraSource::Fallback => eprintln!(
            "render: {}: no camera in the file, using the fallback view from {}",
            o.scene.display(),
            transform.translation
        ),
    }

    // Frames until the image has every sample, with progress.
    let (mut last_sample, mut last_progress) = (Instant::now(), Instant::now());
    let mut samples = 0;
    let trace_started = Instant::now();
    while samples < o.spp {
        app.update();
        let stats = app
            .world()
            .get::<PathTracerStats>(camera)
            .cloned()
            .unwrap_or_default();
        if stats.samples > samples {
            samples = stats.samples;
            last_sample = Instant::now();
        } else if last_sample.elapsed() > Duration::from_secs(120) {
            return Err(format!(
                "no new sample for two minutes at {samples} of {} (does this GPU support the path tracer?)",
                o.spp
            ));
        }
        if last_progress.elapsed() > Duration::from_millis(500) || samples >= o.spp {
            last_progress = Instant::now();
            eprint!(
                "\rrender: {samples}/{} spp, {:.1} s",
                o.spp,
                trace_started.elapsed().as_secs_f32()
            );
            let _ = std::io::stderr().flush();
        }
    }
    eprintln!();
    // One more frame so the displayed image (for the PNG) shows the last sample.
    app.update();
    let image = read_accumulation(&mut app, camera).ok_or("the accumulated image is gone")?;
    let wall = started.elapsed().as_secs_f64();
    if let Some(path) = &o.exr {
        write_exr(path, &image).map_err(|e| e.to_string())?;
        eprintln!("render: wrote {}", path.display());
    }
    if let Some(path) = &o.png {
        let (size, pixels) =
            read_image_target(&mut app, &target).ok_or("the displayed image could not be read")?;
        let png = image::RgbaImage::from_raw(size.x, size.y, pixels)
            .ok_or("the displayed image has the wrong size")?;
        image::DynamicImage::ImageRgba8(png)
            .to_rgb8()
            .save_with_format(path, image::ImageFormat::Png)
            .map_err(|e| format!("writing {}: {e}", path.display()))?;
        eprintln!("render: wrote {}", path.display());
    }
    if let Some(path) = &o.stats {
        let stats = app
            .world()
            .get::<PathTracerStats>(camera)
            .cloned()
            .unwrap_or_default();
        let info = app
            .sub_app(RenderApp)
            .world()
            .get_resource::<RenderAdapterInfo>();
        let adapter = info.map_or("unknown".to_string(), |a| a.name.clone());
        let json = serde_json::json!({
            "scene": o.scene.display().to_string(),
            "size": [o.size.x, o.size.y],
            "samples": image.samples,
            "max_bounces": o.max_bounces,
            "wall_seconds": wall,
            "trace_seconds": trace_started.elapsed().as_secs_f64(),
            "gpu_seconds": trace_gpu_seconds(&mut app, camera),
            "rays": image.rays,
            "triangles": stats.triangles,
            "instances": stats.instances,
            "blas_build_seconds": stats.blas_build_seconds,
            "adapter": adapter,
        });
        let json = serde_json::to_string_pretty(&json).expect("plain values") + "\n";
        std::fs::write(path, json).map_err(|e| format!("writing {}: {e}", path.display()))?;
        eprintln!("render: wrote {}", path.display());
    }
    Ok(())
}
