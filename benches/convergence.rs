//! Speed against error: renders glTF scenes at 1, 2, 4, … samples per pixel against Mitsuba 3
//! references (`tools/reference`) and records wall time, GPU time, relMSE and FLIP at each,
//! then writes a CSV, a log–log plot and a table per scene, with the time to relMSE 1e-2 and
//! 1e-3, and a table over all scenes.
//!
//! ```text
//! cargo run --release --example convergence -- [--fixture REF.exr]... | [--scene FILE.glb --reference REF.exr]
//!     [--max-bounces B] [--max-spp N] [--rr-depth D] [--label NAME] [--out-dir DIR]
//!     [--mitsuba MITSUBA.csv | --mitsuba-dir DIR] [--spp-per-frame N] [--target-threads N]
//!     [--schedule megakernel|wavefront] [--independent] [--require-adapter NAME]
//! ```
//!
//! `--fixture` (repeatable) takes a reference of `tests/fixtures/reference` and, from the JSON
//! beside it, the scene and how the reference was rendered: its depth, background radiance and
//! environment map. `--scene` with `--reference` measures one scene against any reference, at
//! `--max-bounces` (default 8) with a black background. Without either, the glTF Cornell box of
//! `../shared/scenes` against `tests/fixtures/reference/cornell_box_64.exr`. Defaults: up to 1024
//! spp, output in `out/convergence/`, and as many samples per frame as `offline::batch_samples` gives the image and
//! the schedule (1024 at 64² with the wavefront schedule, 64 with the megakernel, whose lanes
//! share them). The plot's labels use DejaVuSans, or the TTF that `CONVERGENCE_FONT` names.
//! By default the spp levels are one progressive render, read back at each level, with the
//! clock summing the frames so far. `--independent` renders each level from scratch instead
//! (with its own seed) and times it alone: the protocol of `tools/reference/convergence.py`,
//! so that the two renderers' times to an error compare like for like.
//! `--mitsuba` adds Mitsuba's own curve (`tools/reference/convergence.py`) to the plot and the
//! table; `--mitsuba-dir` does so for each scene from `DIR/mitsuba_<reference stem>.csv`, the
//! name `benches/convergence_fixtures.sh` gives them. The clock runs while frames render and stops
//! once the GPU has finished the level's work; readbacks and metrics are not counted. GPU time
//! is the trace passes' timestamps, summed on the GPU and read with the image
//! (`PathTracerTimings::total`), so no frame is missed (on lavapipe, the time its threads
//! ran the trace work). relMSE = mean over pixels and channels of (I − R)² / (R² + 0.01); FLIP
//! (NVIDIA's ꟻLIP, LDR) compares both images after the same tonemap, x / (1 + x) at an exposure that puts the
//! reference's mean luminance at 0.18, then sRGB.
//!
//! The adapter's name is printed and recorded in every CSV. Bevy picks the adapter whose name
//! contains `WGPU_ADAPTER_NAME` where that is set, and otherwise (or where none matches) its
//! default; `--require-adapter NAME` fails before measuring unless the adapter's name contains
//! NAME (case-insensitive), so that a run meant for one GPU cannot quietly measure another.

use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::render::{RenderApp, renderer::RenderAdapterInfo};
use bevy_path_tracer::diagnostics::{
    PathTracerDiagnosticsPlugin, PathTracerTimings, trace_gpu_seconds,
};
use bevy_path_tracer::offline::{
    RenderedImage, batch_samples, gltf_camera, headless_app_with, load_environment, luminance,
    read_accumulation, spawn_gltf, wait_for_gpu,
};
use bevy_path_tracer::output::read_exr;
use bevy_path_tracer::prelude::*;
use plotters::element::{Circle as Dot, PathElement};
use plotters::prelude::{
    BLACK, BitMapBackend, ChartBuilder, FontStyle, IntoDrawingArea, IntoLogRange, LineSeries,
    Palette, Palette99, WHITE,
};
use plotters::style::Color as _;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[path = "support/metrics.rs"]
mod metrics;
use metrics::{flip_ldr, rel_mse, tonemapped};

#[derive(Clone)]
struct Row {
    renderer: String,
    spp: u32,
    seconds: f64,
    gpu_seconds: Option<f64>,
    rel_mse: f64,
    flip: Option<f64>,
    /// Rays traced up to this row (camera, bounce and shadow rays, counted on the GPU).
    rays: Option<u64>,
}

fn time_or_not_reached(t: Option<f64>) -> String {
    t.map_or("not reached".into(), |t| format!("{t:.3} s"))
}

/// The seconds at which a log–log interpolation of `rows` first reaches `target`.
fn time_to(rows: &[&Row], target: f64) -> Option<f64> {
    for w in rows.windows(2) {
        let (a, b) = (w[0], w[1]);
        if a.rel_mse >= target && b.rel_mse <= target && a.seconds > 0.0 {
            let t = (target.ln() - a.rel_mse.ln()) / (b.rel_mse.ln() - a.rel_mse.ln());
            return Some((a.seconds.ln() + t * (b.seconds.ln() - a.seconds.ln())).exp());
        }
    }
    rows.first()
        .filter(|r| r.rel_mse <= target)
        .map(|r| r.seconds)
}

/// `s` as one CSV field: quoted where it holds a comma or a quote (adapter names do).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// One scene to measure: the glTF file, its reference, and how the reference was rendered.
struct SceneSpec {
    scene: PathBuf,
    reference: PathBuf,
    max_bounces: u32,
    /// Radiance of rays that escape.
    background: Vec3,
    /// An equirectangular environment and its intensity.
    environment: Option<(PathBuf, f32)>,
    /// Whether the file's punctual lights light it (a reference may leave them out).
    punctual_lights: bool,
}

/// What a fixture's JSON (beside its EXR, from `tools/reference/reference.py`) says of how it was
/// rendered, as the scene to measure against it. Paths in it are relative to the repository root,
/// where the fixtures are made; a reference rendered from an exported copy of a file names the
/// original as "(from FILE)", which the crate loads as the copy was written.
fn fixture_spec(reference: &Path) -> Result<SceneSpec, String> {
    let json_path = reference.with_extension("json");
    let text =
        std::fs::read_to_string(&json_path).map_err(|e| format!("{}: {e}", json_path.display()))?;
    let meta: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json_path.display()))?;
    let field = |k: &str| {
        meta.get(k)
            .ok_or_else(|| format!("{}: no {k:?}", json_path.display()))
    };
    let rgb = |k: &str| -> Result<Vec3, String> {
        let v = field(k)?
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or_else(|| format!("{}: {k:?} is not an RGB triple", json_path.display()))?;
        let c = |i: usize| v[i].as_f64().unwrap_or(f64::NAN) as f32;
        Ok(Vec3::new(c(0), c(1), c(2)))
    };
    let scene = field("scene")?
        .as_str()
        .ok_or_else(|| format!("{}: \"scene\" is not a path", json_path.display()))?;
    let scene = match scene.split_once(" (from ") {
        Some((_, original)) => original.trim_end_matches(')'),
        None => scene,
    };
    if rgb("ambient")? != Vec3::ZERO {
        return Err(format!(
            "{}: rendered with ambient light, which the tracer has no equivalent of",
            json_path.display()
        ));
    }
    let environment = match field("environment").ok().filter(|e| !e.is_null()) {
        None => None,
        Some(e) => {
            if e.get("rotation").and_then(|r| r.as_str()) != Some("identity") {
                return Err(format!(
                    "{}: a rotated environment is not supported here",
                    json_path.display()
                ));
            }
            let file = e
                .get("file")
                .and_then(|f| f.as_str())
                .ok_or_else(|| format!("{}: the environment names no file", json_path.display()))?;
            let intensity = e.get("intensity").and_then(|i| i.as_f64()).unwrap_or(1.0);
            Some((PathBuf::from(file), intensity as f32))
        }
    };
    Ok(SceneSpec {
        scene: scene.into(),
        reference: reference.into(),
        max_bounces: field("max_bounces")?
            .as_u64()
            .ok_or_else(|| format!("{}: \"max_bounces\" is not a count", json_path.display()))?
            as u32,
        background: rgb("background")?,
        environment,
        punctual_lights: meta
            .get("punctual_lights")
            .and_then(|p| p.as_bool())
            .unwrap_or(true),
    })
}

/// Everything but the scenes.
struct Options {
    max_spp: u32,
    roulette: u32,
    label: String,
    out_dir: PathBuf,
    mitsuba: Option<PathBuf>,
    mitsuba_dir: Option<PathBuf>,
    batch: Option<u32>,
    dispatch: PathTracerDispatch,
    independent: bool,
    /// Part of the adapter's name that the run must have.
    require_adapter: Option<String>,
}

fn fail(message: impl std::fmt::Display, code: i32) -> ! {
    eprintln!("convergence: {message}");
    std::process::exit(code)
}

fn parse() -> (Vec<SceneSpec>, Options) {
    let mut args = std::env::args().skip(1);
    let (mut scene, mut reference, mut max_bounces) = (None, None, None);
    let mut fixtures = Vec::new();
    let mut o = Options {
        max_spp: 1024,
        roulette: PathTracer::default().russian_roulette_depth,
        label: "bevy_path_tracer".into(),
        out_dir: "out/convergence".into(),
        mitsuba: None,
        mitsuba_dir: None,
        batch: None,
        dispatch: PathTracerDispatch::default(),
        independent: false,
        require_adapter: None,
    };
    while let Some(arg) = args.next() {
        if arg == "--independent" {
            o.independent = true;
            continue;
        }
        let value = args
            .next()
            .unwrap_or_else(|| fail(format!("{arg} needs a value"), 2));
        let number = |v: &str| {
            v.parse::<u32>()
                .unwrap_or_else(|_| fail(format!("{arg}: {v:?} is not a number"), 2))
        };
        match arg.as_str() {
            "--fixture" => fixtures.push(PathBuf::from(value)),
            "--scene" => scene = Some(PathBuf::from(value)),
            "--reference" => reference = Some(PathBuf::from(value)),
            "--max-bounces" => max_bounces = Some(number(&value)),
            "--max-spp" => o.max_spp = number(&value).max(1),
            "--out-dir" => o.out_dir = value.into(),
            "--mitsuba" => o.mitsuba = Some(value.into()),
            "--mitsuba-dir" => o.mitsuba_dir = Some(value.into()),
            "--spp-per-frame" => o.batch = Some(number(&value).max(1)),
            "--target-threads" => o.dispatch.target_threads = number(&value).max(1),
            "--schedule" => {
                o.dispatch.schedule = match value.as_str() {
                    "megakernel" => TraceSchedule::Megakernel,
                    "wavefront" => TraceSchedule::Wavefront,
                    other => fail(format!("--schedule megakernel|wavefront, not {other:?}"), 2),
                }
            }
            "--rr-depth" => o.roulette = number(&value),
            "--label" => o.label = value,
            "--require-adapter" => o.require_adapter = Some(value),
            other => fail(format!("unknown option {other}"), 2),
        }
    }
    let mut specs = Vec::new();
    if scene.is_some() || reference.is_some() {
        if !fixtures.is_empty() {
            fail("--scene/--reference and --fixture exclude each other", 2);
        }
        specs.push(SceneSpec {
            scene: scene.unwrap_or_else(|| DEFAULT_SCENE.into()),
            reference: reference.unwrap_or_else(|| DEFAULT_FIXTURE.into()),
            max_bounces: max_bounces.unwrap_or(8),
            background: Vec3::ZERO,
            environment: None,
            punctual_lights: true,
        });
    } else {
        if fixtures.is_empty() {
            fixtures.push(DEFAULT_FIXTURE.into());
        }
        for f in fixtures {
            let mut spec = fixture_spec(&f).unwrap_or_else(|e| fail(e, 1));
            if let Some(b) = max_bounces {
                spec.max_bounces = b;
            }
            specs.push(spec);
        }
    }
    if o.mitsuba.is_some() && specs.len() > 1 {
        fail(
            "--mitsuba names one scene's CSV; with several, use --mitsuba-dir",
            2,
        );
    }
    (specs, o)
}

const DEFAULT_SCENE: &str = "../shared/scenes/cornell-box-gltf/CornellBox.glb";
const DEFAULT_FIXTURE: &str = "tests/fixtures/reference/cornell_box_64.exr";

fn main() {
    let (specs, o) = parse();
    let mut summary = Vec::new();
    for spec in &specs {
        summary.push(run_scene(spec, &o));
    }
    println!();
    println!(
        "| scene | size | depth | adapter | spp | ours: to relMSE 1e-2 | to 1e-3 | GPU time to 1e-3 | M rays/s | Mitsuba: to 1e-2 | to 1e-3 | Mitsuba's time to 1e-3 / ours |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut csv = String::from(
        "scene,width,height,max_bounces,adapter,max_spp,rays_per_second,to_1e-2,to_1e-3,gpu_to_1e-3,mitsuba,mitsuba_to_1e-2,mitsuba_to_1e-3\n",
    );
    let fmt = time_or_not_reached;
    let opt = |t: Option<f64>| t.map_or(String::new(), |t| format!("{t:.6}"));
    for s in &summary {
        let ratio = match (s.mitsuba_to_1e3, s.to_1e3) {
            (Some(m), Some(ours)) => format!("{:.2}", m / ours),
            _ => "–".into(),
        };
        println!(
            "| {} | {}×{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {ratio} |",
            s.name,
            s.size.x,
            s.size.y,
            s.max_bounces,
            s.adapter,
            s.max_spp,
            fmt(s.to_1e2),
            fmt(s.to_1e3),
            s.gpu_to_1e3.map_or("–".into(), |t| format!("{t:.4} s")),
            s.rays_per_second
                .map_or("–".into(), |r| format!("{:.1}", r * 1e-6)),
            s.mitsuba
                .as_ref()
                .map_or("–".into(), |_| fmt(s.mitsuba_to_1e2)),
            s.mitsuba
                .as_ref()
                .map_or("–".into(), |_| fmt(s.mitsuba_to_1e3)),
        );
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.name,
            s.size.x,
            s.size.y,
            s.max_bounces,
            csv_field(&s.adapter),
            s.max_spp,
            opt(s.rays_per_second),
            opt(s.to_1e2),
            opt(s.to_1e3),
            opt(s.gpu_to_1e3),
            s.mitsuba.as_deref().unwrap_or(""),
            opt(s.mitsuba_to_1e2),
            opt(s.mitsuba_to_1e3),
        )
        .unwrap();
    }
    if specs.len() > 1 {
        let path = o.out_dir.join("convergence_summary.csv");
        std::fs::write(&path, csv).unwrap_or_else(|e| fail(format!("{}: {e}", path.display()), 1));
        println!("wrote {}", path.display());
    }
}

/// One scene's outcome, for the table over all scenes.
struct SceneSummary {
    name: String,
    size: UVec2,
    max_bounces: u32,
    adapter: String,
    max_spp: u32,
    /// Over the whole render (the last row).
    rays_per_second: Option<f64>,
    to_1e2: Option<f64>,
    to_1e3: Option<f64>,
    /// The time to relMSE 1e-3 by the GPU's clock, where every level has a GPU time.
    gpu_to_1e3: Option<f64>,
    /// The Mitsuba renderer whose CSV was read, if any.
    mitsuba: Option<String>,
    mitsuba_to_1e2: Option<f64>,
    mitsuba_to_1e3: Option<f64>,
}

fn run_scene(spec: &SceneSpec, o: &Options) -> SceneSummary {
    let (size, reference_image) = read_exr(&spec.reference).unwrap_or_else(|e| fail(e, 1));
    let name = spec
        .reference
        .file_stem()
        .map_or("scene".into(), |s| s.to_string_lossy().into_owned());
    let label = &o.label;
    let max_bounces = spec.max_bounces;

    let mut app = headless_app_with(PathTracerDiagnosticsPlugin);
    if let Some(wanted) = &o.require_adapter {
        let name = &app
            .sub_app(RenderApp)
            .world()
            .resource::<RenderAdapterInfo>()
            .name;
        if !name.to_lowercase().contains(&wanted.to_lowercase()) {
            fail(
                format!(
                    "the adapter is {name:?}, not one named like {wanted:?} \
                     (WGPU_ADAPTER_NAME picks one by name)"
                ),
                1,
            );
        }
    }
    let b = spec.background;
    app.insert_resource(GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .insert_resource(ClearColor(Color::linear_rgb(b.x, b.y, b.z)))
    .insert_resource(o.dispatch)
    .insert_resource(PathTracerTimings {
        total: true,
        ..default()
    });
    let root = spawn_gltf(&mut app, &spec.scene).unwrap_or_else(|e| fail(e, 1));
    let tracer = PathTracer {
        max_bounces,
        max_samples: 1,
        samples_per_frame: o.batch.unwrap_or_else(|| batch_samples(size, &o.dispatch)),
        russian_roulette_depth: o.roulette,
        seed: 7,
        ..default()
    };
    let (camera, _, _) =
        gltf_camera(&mut app, root, None, size, tracer).unwrap_or_else(|e| fail(e, 1));
    if !spec.punctual_lights {
        let mut lights = app.world_mut().query_filtered::<Entity, Or<(
            With<DirectionalLight>,
            With<PointLight>,
            With<SpotLight>,
        )>>();
        let lights: Vec<Entity> = lights.iter(app.world()).collect();
        for light in lights {
            app.world_mut().despawn(light);
        }
    }
    if let Some((file, intensity)) = &spec.environment {
        let image = load_environment(&mut app, file).unwrap_or_else(|e| fail(e, 1));
        app.world_mut()
            .entity_mut(camera)
            .insert(PathTracedEnvironment {
                image,
                intensity: *intensity,
                ..default()
            });
    }
    let adapter = app
        .sub_app(RenderApp)
        .world()
        .resource::<RenderAdapterInfo>()
        .name
        .clone();
    eprintln!(
        "convergence: {} on {adapter}, {}x{}, depth {max_bounces}",
        spec.scene.display(),
        size.x,
        size.y
    );

    // Warm up: pipelines compile and the scene uploads before the clock starts.
    bevy_path_tracer::offline::render(&mut app, camera, 1).unwrap_or_else(|e| fail(e, 1));
    // Start over, paused, so that no sample is traced before the clock runs.
    {
        let mut tracer = app.world_mut().get_mut::<PathTracer>(camera).unwrap();
        tracer.reset = true;
        tracer.paused = true;
    }
    app.update();
    app.update();

    let exposure = 0.18
        / (reference_image.iter().map(|c| luminance(*c)).sum::<f32>()
            / reference_image.len() as f32)
            .max(1e-6);
    let reference_ldr = tonemapped(&reference_image, exposure);
    let mut rows = Vec::new();
    let mut clock = Duration::ZERO;
    let mut spp = 1;
    while spp <= o.max_spp {
        {
            let mut tracer = app.world_mut().get_mut::<PathTracer>(camera).unwrap();
            tracer.max_samples = spp;
            tracer.paused = false;
            if o.independent {
                tracer.reset = true;
                tracer.seed = 1000 + spp.trailing_zeros();
                clock = Duration::ZERO;
            }
        }
        let started = Instant::now();
        let image: RenderedImage = loop {
            app.update();
            let samples = app
                .world()
                .get::<PathTracerStats>(camera)
                .map_or(0, |s| s.samples);
            if samples >= spp {
                // The level ends when the GPU has traced it, not when its last frame is queued.
                wait_for_gpu(&app).unwrap_or_else(|e| fail(e, 1));
                clock += started.elapsed();
                app.world_mut()
                    .get_mut::<PathTracer>(camera)
                    .unwrap()
                    .paused = true;
                break read_accumulation(&mut app, camera).expect("the camera traces");
            }
        };
        let flip = flip_ldr(&tonemapped(&image.radiance, exposure), &reference_ldr, size);
        rows.push(Row {
            renderer: label.clone(),
            spp: image.samples,
            seconds: clock.as_secs_f64(),
            // The GPU's own total since the image restarted: every level's frames so far in a
            // progressive render, this level's alone in an independent one, as the clock.
            gpu_seconds: trace_gpu_seconds(&mut app, camera),
            rel_mse: rel_mse(&image.radiance, &reference_image),
            flip: Some(flip),
            rays: Some(image.rays),
        });
        spp *= 2;
    }
    let mitsuba_csv = o.mitsuba.clone().or_else(|| {
        o.mitsuba_dir
            .as_ref()
            .map(|d| d.join(format!("mitsuba_{name}.csv")))
    });
    if let Some(path) = &mitsuba_csv {
        match std::fs::read_to_string(path) {
            Ok(csv) => rows.extend(read_mitsuba(&csv)),
            Err(e) => eprintln!("convergence: {}: {e}", path.display()),
        }
    }

    std::fs::create_dir_all(&o.out_dir)
        .unwrap_or_else(|e| fail(format!("{}: {e}", o.out_dir.display()), 1));
    let mut csv = String::from("renderer,scene,adapter,spp,seconds,gpu_seconds,relmse,flip,rays\n");
    for r in &rows {
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6e}"));
        writeln!(
            csv,
            "{},{name},{},{},{:.6},{},{:.6e},{},{}",
            r.renderer,
            if r.renderer == *label {
                csv_field(&adapter)
            } else {
                String::new()
            },
            r.spp,
            r.seconds,
            opt(r.gpu_seconds),
            r.rel_mse,
            opt(r.flip),
            r.rays.map_or(String::new(), |n| n.to_string())
        )
        .unwrap();
    }
    let csv_path = o.out_dir.join(format!("convergence_{name}.csv"));
    std::fs::write(&csv_path, csv)
        .unwrap_or_else(|e| fail(format!("{}: {e}", csv_path.display()), 1));
    let plot_path = o.out_dir.join(format!("convergence_{name}.png"));
    if let Err(e) = plot(&plot_path, &rows, &format!("{name} on {adapter}")) {
        eprintln!("convergence: no plot: {e}");
    }

    println!("## {name}: {}", spec.scene.display());
    println!();
    println!("| renderer | spp | seconds | GPU seconds | relMSE | FLIP | M rays/s |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for r in &rows {
        println!(
            "| {} | {} | {:.4} | {} | {:.3e} | {} | {} |",
            r.renderer,
            r.spp,
            r.seconds,
            r.gpu_seconds.map_or("–".into(), |v| format!("{v:.4}")),
            r.rel_mse,
            r.flip.map_or("–".into(), |v| format!("{v:.4}")),
            r.rays.map_or("–".into(), |n| format!(
                "{:.1}",
                n as f64 / r.seconds * 1e-6
            ))
        );
    }
    let mut renderers: Vec<&str> = rows.iter().map(|r| r.renderer.as_str()).collect();
    renderers.dedup();
    let mut summary = SceneSummary {
        name: name.clone(),
        size,
        max_bounces,
        adapter: adapter.clone(),
        max_spp: rows
            .iter()
            .filter(|r| r.renderer == *label)
            .map(|r| r.spp)
            .max()
            .unwrap_or(0),
        rays_per_second: rows
            .iter()
            .rfind(|r| r.renderer == *label)
            .and_then(|r| r.rays.map(|n| n as f64 / r.seconds.max(1e-9))),
        to_1e2: None,
        to_1e3: None,
        gpu_to_1e3: None,
        mitsuba: None,
        mitsuba_to_1e2: None,
        mitsuba_to_1e3: None,
    };
    for renderer in renderers {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.renderer == renderer).collect();
        let fmt = time_or_not_reached;
        let (to_1e2, to_1e3) = (time_to(&mine, 1e-2), time_to(&mine, 1e-3));
        println!(
            "{renderer}: time to relMSE 1e-2 {}, to 1e-3 {}",
            fmt(to_1e2),
            fmt(to_1e3)
        );
        if renderer == label {
            (summary.to_1e2, summary.to_1e3) = (to_1e2, to_1e3);
            // The same curve on the GPU's clock, which leaves out the CPU side of each frame.
            let by_gpu: Option<Vec<Row>> = mine
                .iter()
                .map(|r| {
                    r.gpu_seconds.map(|g| Row {
                        seconds: g,
                        ..(*r).clone()
                    })
                })
                .collect();
            summary.gpu_to_1e3 =
                by_gpu.and_then(|rows| time_to(&rows.iter().collect::<Vec<_>>(), 1e-3));
        } else {
            summary.mitsuba = Some(renderer.to_string());
            (summary.mitsuba_to_1e2, summary.mitsuba_to_1e3) = (to_1e2, to_1e3);
        }
    }
    println!("wrote {} and {}", csv_path.display(), plot_path.display());
    println!();
    summary
}

/// Rows of `tools/reference/convergence.py`'s CSV (renderer,variant,scene,size,spp,seconds,relmse).
fn read_mitsuba(csv: &str) -> Vec<Row> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let column = |name: &str| header.iter().position(|h| h.trim() == name);
    let (Some(variant), Some(spp), Some(seconds), Some(relmse)) = (
        column("variant"),
        column("spp"),
        column("seconds"),
        column("relmse"),
    ) else {
        eprintln!("convergence: the Mitsuba CSV lacks variant/spp/seconds/relmse columns");
        return Vec::new();
    };
    lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some(Row {
                renderer: format!("mitsuba {}", f.get(variant)?),
                spp: f.get(spp)?.parse().ok()?,
                seconds: f.get(seconds)?.parse().ok()?,
                gpu_seconds: None,
                rel_mse: f.get(relmse)?.parse().ok()?,
                flip: None,
                rays: None,
            })
        })
        .collect()
}

/// relMSE against time and against spp, log–log, one curve per renderer.
fn plot(path: &Path, rows: &[Row], title: &str) -> Result<(), Box<dyn std::error::Error>> {
    // A font for the labels: plotters rasterises text itself (ab_glyph).
    let font = [
        std::env::var("CONVERGENCE_FONT")
            .unwrap_or_default()
            .as_str(),
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    ]
    .iter()
    .find_map(|f| std::fs::read(f).ok())
    .ok_or("no DejaVuSans.ttf for the labels (CONVERGENCE_FONT names another TTF)")?;
    plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        Box::leak(font.into_boxed_slice()),
    )
    .map_err(|_| "the font did not load")?;
    let (w, h) = (1200u32, 500u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        let panels = root.split_evenly((1, 2));
        let mut renderers: Vec<&str> = rows.iter().map(|r| r.renderer.as_str()).collect();
        renderers.dedup();
        let lo = rows
            .iter()
            .map(|r| r.rel_mse)
            .fold(f64::MAX, f64::min)
            .max(1e-8)
            * 0.5;
        let hi = rows.iter().map(|r| r.rel_mse).fold(0.0, f64::max) * 2.0;
        for (panel, by_time) in panels.iter().zip([true, false]) {
            let x = |r: &Row| {
                if by_time {
                    r.seconds.max(1e-4)
                } else {
                    r.spp as f64
                }
            };
            let x_lo = rows.iter().map(x).fold(f64::MAX, f64::min) * 0.7;
            let x_hi = rows.iter().map(x).fold(0.0, f64::max) * 1.4;
            let mut chart = ChartBuilder::on(panel)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d((x_lo..x_hi).log_scale(), (lo..hi).log_scale())?;
            chart
                .configure_mesh()
                .x_desc(if by_time {
                    "seconds"
                } else {
                    "samples per pixel"
                })
                .y_desc("relMSE")
                .label_style(("sans-serif", 14))
                .draw()?;
            for (i, renderer) in renderers.iter().enumerate() {
                let colour = Palette99::pick(i).to_rgba();
                let points: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.renderer == *renderer)
                    .map(|r| (x(r), r.rel_mse))
                    .collect();
                chart
                    .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                    .label(*renderer)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                chart.draw_series(points.iter().map(|p| Dot::new(*p, 3, colour.filled())))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()?;
        }
        root.present()?;
    }
    image::RgbImage::from_raw(w, h, buffer)
        .ok_or("plot buffer")?
        .save_with_format(path, image::ImageFormat::Png)?;
    Ok(())
}
