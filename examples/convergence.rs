//! Speed against error: renders a glTF scene at 1, 2, 4, … samples per pixel against a Mitsuba 3
//! reference (`tools/reference`) and records wall time, GPU time, relMSE and FLIP at each,
//! then writes a CSV, a log–log plot and a table, with the time to relMSE 1e-2 and 1e-3.
//!
//! ```text
//! cargo run --release --example convergence -- [--scene FILE.glb] [--reference REF.exr]
//!     [--max-bounces B] [--max-spp N] [--rr-depth D] [--label NAME] [--out-dir DIR]
//!     [--mitsuba MITSUBA.csv] [--spp-per-frame N] [--target-threads N]
//!     [--schedule megakernel|wavefront] [--independent]
//! ```
//!
//! Defaults: the glTF Cornell box of `../shared/scenes` against
//! `tests/fixtures/reference/cornell_box_64.exr`, depth 8, up to 1024 spp, output in
//! `docs/data/`, and as many samples per frame as `offline::batch_samples` gives the image and
//! the schedule (1024 at 64² with the wavefront schedule, 64 with the megakernel, whose lanes
//! share them). The plot's labels use DejaVuSans, or the TTF that `CONVERGENCE_FONT` names.
//! By default the spp levels are one progressive render, read back at each level, with the
//! clock summing the frames so far. `--independent` renders each level from scratch instead
//! (with its own seed) and times it alone: the protocol of `tools/reference/convergence.py`,
//! so that the two renderers' times to an error compare like for like.
//! `--mitsuba` adds Mitsuba's own curve (`tools/reference/convergence.py`) to the
//! plot and the table. The clock runs only while frames render: readbacks and metrics are not
//! counted. relMSE = mean over pixels and channels of (I − R)² / (R² + 0.01); FLIP (NVIDIA's ꟻLIP,
//! LDR) compares both images after the same tonemap, x / (1 + x) at an exposure that puts the
//! reference's mean luminance at 0.18, then sRGB.

use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::render::{RenderApp, diagnostic::RenderDiagnosticsPlugin, renderer::RenderAdapterInfo};
use bevy_path_tracer::offline::{
    RenderedImage, batch_samples, gltf_camera, headless_app_with, luminance, read_accumulation,
    spawn_gltf, trace_gpu_times,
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

fn rel_mse(image: &[Vec3], reference: &[Vec3]) -> f64 {
    let mut sum = 0.0;
    for (i, r) in image.iter().zip(reference) {
        for c in 0..3 {
            let (i, r) = (i[c] as f64, r[c] as f64);
            sum += (i - r).powi(2) / (r * r + 0.01);
        }
    }
    sum / (3 * reference.len()) as f64
}

fn tonemapped(image: &[Vec3], exposure: f32) -> Vec<u8> {
    let encode = |x: f32| {
        let x = (x * exposure).max(0.0);
        let x = x / (1.0 + x);
        let s = if x <= 0.0031308 {
            12.92 * x
        } else {
            1.055 * x.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0).round().clamp(0.0, 255.0) as u8
    };
    image
        .iter()
        .flat_map(|c| [encode(c.x), encode(c.y), encode(c.z)])
        .collect()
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

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = PathBuf::from("../shared/scenes/cornell-box-gltf/CornellBox.glb");
    let mut reference = PathBuf::from("tests/fixtures/reference/cornell_box_64.exr");
    let (mut max_bounces, mut max_spp) = (8u32, 1024u32);
    let mut roulette = PathTracer::default().russian_roulette_depth;
    let mut label = "bevy_path_tracer".to_string();
    let mut out_dir = PathBuf::from("docs/data");
    let mut mitsuba = None;
    let mut batch = None;
    let mut dispatch = PathTracerDispatch::default();
    let mut independent = false;
    while let Some(arg) = args.next() {
        if arg == "--independent" {
            independent = true;
            continue;
        }
        let value = args.next().unwrap_or_else(|| {
            eprintln!("convergence: {arg} needs a value");
            std::process::exit(2)
        });
        let number = |v: &str| {
            v.parse::<u32>().unwrap_or_else(|_| {
                eprintln!("convergence: {arg}: {v:?} is not a number");
                std::process::exit(2)
            })
        };
        match arg.as_str() {
            "--scene" => scene = value.into(),
            "--reference" => reference = value.into(),
            "--max-bounces" => max_bounces = number(&value),
            "--max-spp" => max_spp = number(&value).max(1),
            "--out-dir" => out_dir = value.into(),
            "--mitsuba" => mitsuba = Some(PathBuf::from(value)),
            "--spp-per-frame" => batch = Some(number(&value).max(1)),
            "--target-threads" => dispatch.target_threads = number(&value).max(1),
            "--schedule" => {
                dispatch.schedule = match value.as_str() {
                    "megakernel" => TraceSchedule::Megakernel,
                    "wavefront" => TraceSchedule::Wavefront,
                    other => {
                        eprintln!("convergence: --schedule megakernel|wavefront, not {other:?}");
                        std::process::exit(2)
                    }
                }
            }
            "--rr-depth" => roulette = number(&value),
            "--label" => label = value,
            other => {
                eprintln!("convergence: unknown option {other}");
                std::process::exit(2);
            }
        }
    }
    let (size, reference_image) = read_exr(&reference).unwrap_or_else(|e| {
        eprintln!("convergence: {e}");
        std::process::exit(1)
    });
    let name = reference
        .file_stem()
        .map_or("scene".into(), |s| s.to_string_lossy().into_owned());

    let mut app = headless_app_with(RenderDiagnosticsPlugin);
    app.insert_resource(GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    })
    .insert_resource(ClearColor(Color::BLACK))
    .insert_resource(dispatch);
    let root = spawn_gltf(&mut app, &scene).unwrap_or_else(|e| {
        eprintln!("convergence: {e}");
        std::process::exit(1)
    });
    let tracer = PathTracer {
        max_bounces,
        max_samples: 1,
        samples_per_frame: batch.unwrap_or_else(|| batch_samples(size, &dispatch)),
        russian_roulette_depth: roulette,
        seed: 7,
        ..default()
    };
    let (camera, _, _) = gltf_camera(&mut app, root, None, size, tracer).unwrap_or_else(|e| {
        eprintln!("convergence: {e}");
        std::process::exit(1)
    });
    let adapter = app
        .sub_app(RenderApp)
        .world()
        .resource::<RenderAdapterInfo>()
        .name
        .clone();
    eprintln!(
        "convergence: {} on {adapter}, {}x{}, depth {max_bounces}",
        scene.display(),
        size.x,
        size.y
    );

    // Warm up: pipelines compile and the scene uploads before the clock starts.
    bevy_path_tracer::offline::render(&mut app, camera, 1).unwrap();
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
    let (mut clock, mut gpu) = (Duration::ZERO, 0.0f64);
    let mut seen: Option<Instant> = None;
    let mut gpu_measured = false;
    let mut spp = 1;
    while spp <= max_spp {
        {
            let mut tracer = app.world_mut().get_mut::<PathTracer>(camera).unwrap();
            tracer.max_samples = spp;
            tracer.paused = false;
            if independent {
                tracer.reset = true;
                tracer.seed = 1000 + spp.trailing_zeros();
                clock = Duration::ZERO;
                gpu = 0.0;
            }
        }
        let started = Instant::now();
        let image: RenderedImage = loop {
            app.update();
            for ms in trace_gpu_times(&app, &mut seen) {
                gpu += ms * 1e-3;
                gpu_measured = true;
            }
            let done = app
                .world()
                .get::<PathTracerStats>(camera)
                .is_some_and(|s| s.samples >= spp);
            if done {
                clock += started.elapsed();
                if independent {
                    // Off the clock: the GPU times of this render's last frames arrive late.
                    app.world_mut()
                        .get_mut::<PathTracer>(camera)
                        .unwrap()
                        .paused = true;
                    for _ in 0..3 {
                        app.update();
                        for ms in trace_gpu_times(&app, &mut seen) {
                            gpu += ms * 1e-3;
                        }
                    }
                }
                break read_accumulation(&mut app, camera).expect("the camera traces");
            }
        };
        let flip = nv_flip::flip(
            nv_flip::FlipImageRgb8::with_data(size.x, size.y, &reference_ldr),
            nv_flip::FlipImageRgb8::with_data(
                size.x,
                size.y,
                &tonemapped(&image.radiance, exposure),
            ),
            nv_flip::DEFAULT_PIXELS_PER_DEGREE,
        );
        rows.push(Row {
            renderer: label.clone(),
            spp: image.samples,
            seconds: clock.as_secs_f64(),
            gpu_seconds: gpu_measured.then_some(gpu),
            rel_mse: rel_mse(&image.radiance, &reference_image),
            flip: Some(nv_flip::FlipPool::from_image(&flip).mean() as f64),
            rays: Some(image.rays),
        });
        spp *= 2;
    }
    if let Some(path) = &mitsuba {
        match std::fs::read_to_string(path) {
            Ok(csv) => rows.extend(read_mitsuba(&csv)),
            Err(e) => eprintln!("convergence: {}: {e}", path.display()),
        }
    }

    std::fs::create_dir_all(&out_dir).unwrap();
    let mut csv = String::from("renderer,scene,adapter,spp,seconds,gpu_seconds,relmse,flip,rays\n");
    for r in &rows {
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6e}"));
        writeln!(
            csv,
            "{},{name},{},{},{:.6},{},{:.6e},{},{}",
            r.renderer,
            if r.renderer == label {
                adapter.as_str()
            } else {
                ""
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
    let csv_path = out_dir.join(format!("convergence_{name}.csv"));
    std::fs::write(&csv_path, csv).unwrap();
    let plot_path = out_dir.join(format!("convergence_{name}.png"));
    if let Err(e) = plot(&plot_path, &rows, &format!("{name} on {adapter}")) {
        eprintln!("convergence: no plot: {e}");
    }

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
    for renderer in renderers {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.renderer == renderer).collect();
        let fmt = |t: Option<f64>| t.map_or("not reached".into(), |t| format!("{t:.3} s"));
        println!(
            "{renderer}: time to relMSE 1e-2 {}, to 1e-3 {}",
            fmt(time_to(&mine, 1e-2)),
            fmt(time_to(&mine, 1e-3))
        );
    }
    println!("wrote {} and {}", csv_path.display(), plot_path.display());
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
