//! The real-time mode against references: a scripted camera path through each scene, shown
//! three ways, each frame compared with a progressive render of the same view.
//!
//! `cargo run --release --example realtime -- [--size 480x270] [--frames 60] [--still 24]
//! [--reference-spp 512] [--reference-every 6] [--scenes cornell,helmet,lights,switch]
//! [--out out/realtime] [--timing 1920x1080] [--timing-frames 100] [--reference-cache DIR]
//! [--gradient-tolerance X] [--max-history N] [--iterations N] [--scene-dir DIR]
//! [--timing-only]`
//!
//! The denoiser's [`RealTime`] settings are the defaults unless the three flags before the last
//! set them; `--scene-dir` is where the helmet and its sky are found (`../shared/scenes`).
//!
//! Each scene's camera orbits its focus for `--frames` frames, then holds still for `--still`
//! frames. The sequence is shown as
//! - **raw**: each frame's own sample per pixel, as the progressive mode shows a moving camera
//!   with its motion preview off (`RealTime::denoise` off);
//! - **preview**: the progressive mode's motion preview (one sample per 2 × 2 block, three
//!   bounces) while the camera moves, accumulation once it holds still;
//! - **denoised**: the real-time mode.
//!
//! Every `--reference-every`-th frame of the path, and the still pose, has a reference: the
//! progressive mode at that view with `--reference-spp` samples, whose own relMSE (from its
//! per-pixel variance) is reported beside it. Per scene and display: mean FLIP (LDR, after the
//! camera's exposure and a Reinhard curve) and relMSE over the path's reference frames and at
//! the still pose; temporal stability, the mean frame-to-frame change of luminance over the
//! still frames after the first eight, relative to the reference's mean luminance.
//!
//! The `switch` sequence is the Lights stage with a still camera whose rect light goes off
//! after `--still` frames: lag after 1, 4 and 16 frames is the share of the light's
//! contribution (the difference of the references with it on and off, over the image) still
//! shown.
//!
//! `--timing WxH` then (or alone, with `--timing-only`) runs each scene's path again at that size, denoised and raw, and reports
//! the median GPU time per frame of the denoiser, the trace and the whole frame (every GPU span
//! of Bevy's render diagnostics, summed).
//!
//! Writes `realtime.csv`, `summary.md` (also printed last) and, per scene, a PNG of the middle
//! reference frame: raw | denoised | reference. `--reference-cache` keeps the references
//! between runs (keyed by scene, size, samples and path length), for tuning the denoiser.

use bevy::camera::{Exposure, RenderTarget};
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::light::GlobalAmbientLight;
use bevy::prelude::*;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy::render::renderer::RenderAdapterInfo;
use bevy_path_tracer::offline::{
    headless_app_with, image_target, load_environment, luminance, read_displayed, render,
    spawn_gltf,
};
use bevy_path_tracer::prelude::*;
use bevy_path_tracer::scenes::{CornellBox, LightsStage};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[path = "support/metrics.rs"]
mod metrics;
use metrics::{flip_ldr, rel_mse, tonemapped};

struct Options {
    size: UVec2,
    frames: u32,
    still: u32,
    reference_spp: u32,
    reference_every: u32,
    scenes: Vec<SceneName>,
    out: PathBuf,
    timing: Option<UVec2>,
    timing_frames: u32,
    cache: Option<PathBuf>,
    real_time: RealTime,
    /// Where the helmet and its sky are: `../shared/scenes` beside the checkout by default.
    scene_dir: PathBuf,
    /// Measure against references (`--timing-only` turns it off).
    quality: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum SceneName {
    Cornell,
    Helmet,
    Lights,
    Switch,
}

impl SceneName {
    fn name(self) -> &'static str {
        match self {
            SceneName::Cornell => "cornell",
            SceneName::Helmet => "helmet",
            SceneName::Lights => "lights",
            SceneName::Switch => "switch",
        }
    }
}

/// The three ways a sequence is shown.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Display {
    Raw,
    Preview,
    Denoised,
}

impl Display {
    const ALL: [Display; 3] = [Display::Raw, Display::Preview, Display::Denoised];

    fn name(self) -> &'static str {
        match self {
            Display::Raw => "raw 1 spp",
            Display::Preview => "2×2 preview",
            Display::Denoised => "denoised",
        }
    }

    fn tracer(self, base: &PathTracer) -> PathTracer {
        match self {
            Display::Raw => PathTracer {
                mode: PathTracerMode::RealTime,
                real_time: RealTime {
                    denoise: false,
                    ..base.real_time
                },
                ..base.clone()
            },
            Display::Preview => PathTracer {
                mode: PathTracerMode::Progressive,
                max_samples: 0,
                preview: MotionPreview::default(),
                ..base.clone()
            },
            Display::Denoised => PathTracer {
                mode: PathTracerMode::RealTime,
                ..base.clone()
            },
        }
    }
}

fn fail(message: impl std::fmt::Display) -> ! {
    eprintln!("realtime: {message}");
    std::process::exit(2);
}

fn parse_size(s: &str) -> UVec2 {
    let (w, h) = s
        .split_once('x')
        .unwrap_or_else(|| fail(format!("size {s}: want WxH")));
    UVec2::new(
        w.parse().unwrap_or_else(|_| fail(format!("size {s}"))),
        h.parse().unwrap_or_else(|_| fail(format!("size {s}"))),
    )
}

fn parse() -> Options {
    let mut o = Options {
        size: UVec2::new(480, 270),
        frames: 60,
        still: 24,
        reference_spp: 512,
        reference_every: 6,
        scenes: vec![
            SceneName::Cornell,
            SceneName::Helmet,
            SceneName::Lights,
            SceneName::Switch,
        ],
        out: PathBuf::from("out/realtime"),
        timing: None,
        timing_frames: 100,
        cache: None,
        real_time: RealTime::default(),
        scene_dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes"),
        quality: true,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || {
            args.next()
                .unwrap_or_else(|| fail(format!("{flag} needs a value")))
        };
        let number = |v: String| -> u32 {
            v.parse()
                .unwrap_or_else(|_| fail(format!("{v}: not a number")))
        };
        match flag.as_str() {
            "--size" => o.size = parse_size(&value()),
            "--frames" => o.frames = number(value()).max(2),
            "--still" => o.still = number(value()).max(10),
            "--reference-spp" => o.reference_spp = number(value()).max(1),
            "--reference-every" => o.reference_every = number(value()).max(1),
            "--out" => o.out = PathBuf::from(value()),
            "--timing" => o.timing = Some(parse_size(&value())),
            "--timing-frames" => o.timing_frames = number(value()).max(10),
            "--reference-cache" => o.cache = Some(PathBuf::from(value())),
            "--scene-dir" => o.scene_dir = PathBuf::from(value()),
            "--timing-only" => o.quality = false,
            "--gradient-tolerance" => {
                o.real_time.gradient_tolerance = value()
                    .parse()
                    .unwrap_or_else(|_| fail("--gradient-tolerance"))
            }
            "--max-history" => o.real_time.max_history = number(value()),
            "--iterations" => o.real_time.filter_iterations = number(value()),
            "--scenes" => {
                o.scenes = value()
                    .split(',')
                    .map(|s| match s {
                        "cornell" => SceneName::Cornell,
                        "helmet" => SceneName::Helmet,
                        "lights" => SceneName::Lights,
                        "switch" => SceneName::Switch,
                        _ => fail(format!("scene {s}: cornell, helmet, lights or switch")),
                    })
                    .collect()
            }
            _ => fail(format!("unknown flag {flag}")),
        }
    }
    o
}

/// A scene set up in its own app: the camera, its path and what switches off.
struct Stage {
    app: App,
    camera: Entity,
    focus: Vec3,
    start: Transform,
    /// Orbit angle of the whole path, radians.
    sweep: f32,
    exposure: f32,
    /// The light the switch sequence turns off.
    switch: Option<Entity>,
    base: PathTracer,
}

impl Stage {
    /// The camera at frame `f` of a path of `frames` moving frames (held at the end after it).
    fn pose(&self, f: u32, frames: u32) -> Transform {
        if self.switch.is_some() {
            return self.start;
        }
        let s = (f.min(frames - 1) as f32 / (frames - 1) as f32) * 2.0 - 1.0;
        let offset = self.start.translation - self.focus;
        let turn = Quat::from_rotation_y(0.5 * self.sweep * s);
        // A slow dolly in as well, so that parallax and scale both change.
        let dolly = 1.0 - 0.08 * (s + 1.0);
        Transform::from_translation(self.focus + turn * offset * dolly)
            .looking_at(self.focus, Vec3::Y)
    }
}

fn stage(name: SceneName, size: UVec2, o: &Options) -> Stage {
    let real_time = o.real_time;
    let mut app = headless_app_with(RenderDiagnosticsPlugin);
    app.insert_resource(GlobalAmbientLight {
        brightness: 0.0,
        ..default()
    });
    let target = image_target(&mut app, size);
    let base = PathTracer {
        real_time,
        ..default()
    };
    let (start, focus, sweep, exposure_setting, projection, switch) = match name {
        SceneName::Cornell => {
            CornellBox::spawn_in(app.world_mut());
            let focus = Vec3::new(0.278, 0.273, 0.28);
            let exposure = Exposure {
                ev100: (1.0f32 / 1.2).log2(),
            };
            (
                CornellBox::camera_transform(),
                focus,
                0.35,
                exposure,
                CornellBox::projection(),
                None,
            )
        }
        SceneName::Helmet => {
            let path = o.scene_dir.join("damaged-helmet/DamagedHelmet.glb");
            spawn_gltf(&mut app, &path).unwrap_or_else(|e| fail(e));
            let sky = o.scene_dir.join("envmaps/spiaggia_di_mondello_1k.hdr");
            let image = load_environment(&mut app, &sky).unwrap_or_else(|e| fail(e));
            app.insert_resource(HelmetSky(image));
            let start = Transform::from_xyz(0.0, 0.3, 3.2).looking_at(Vec3::ZERO, Vec3::Y);
            (
                start,
                Vec3::ZERO,
                1.2,
                Exposure { ev100: 0.0 },
                Projection::default(),
                None,
            )
        }
        SceneName::Lights | SceneName::Switch => {
            let lights = bevy_path_tracer::scenes::spawn_in(app.world_mut(), LightsStage::spawn);
            let switch = (name == SceneName::Switch).then_some(lights[0]);
            (
                LightsStage::camera_transform(),
                LightsStage::FOCUS,
                0.6,
                Exposure::BLENDER,
                Projection::default(),
                switch,
            )
        }
    };
    let mut camera = app.world_mut().spawn((
        Camera3d::default(),
        RenderTarget::Image(target.into()),
        start,
        projection,
        exposure_setting,
        Tonemapping::None,
        Msaa::Off,
        base.clone(),
    ));
    if let Some(sky) = camera
        .world()
        .get_resource::<HelmetSky>()
        .map(|s| s.0.clone())
    {
        camera.insert(PathTracedEnvironment {
            image: sky,
            ..default()
        });
    }
    let camera = camera.id();
    Stage {
        app,
        camera,
        focus,
        start,
        sweep,
        exposure: exposure_setting.exposure(),
        switch,
        base,
    }
}

#[derive(Resource)]
struct HelmetSky(Handle<Image>);

/// A progressive reference at the camera's current pose, and its own relMSE estimated from its
/// per-pixel variance; read from `cache` (a file of raw little-endian f32s) where it is there,
/// and written there otherwise.
fn reference(stage: &mut Stage, spp: u32, cache: Option<PathBuf>) -> (Vec<Vec3>, f64) {
    if let Some(bytes) = cache.as_ref().and_then(|c| std::fs::read(c).ok()) {
        let floats: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let (own, pixels) = floats
            .split_first()
            .unwrap_or_else(|| fail("empty cache file"));
        let image = pixels.chunks_exact(3).map(Vec3::from_slice).collect();
        return (image, *own as f64);
    }
    // Many samples a frame: a reference is thousands of samples, and frames cost CPU time too.
    set_tracer(
        stage,
        PathTracer {
            samples_per_frame: spp.min(32),
            ..stage.base.clone()
        },
    );
    let image = render(&mut stage.app, stage.camera, spp).unwrap_or_else(|e| fail(e));
    let n = image.samples.max(1) as f64;
    let own = (0..image.radiance.len())
        .map(|p| {
            let l = luminance(image.radiance[p]) as f64;
            image.luminance_variance(p) as f64 / n / (l * l + 0.01)
        })
        .sum::<f64>()
        / image.radiance.len() as f64;
    if let Some(cache) = cache {
        let mut bytes = (own as f32).to_le_bytes().to_vec();
        for p in &image.radiance {
            for c in p.to_array() {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        }
        let _ = std::fs::write(cache, bytes);
    }
    (image.radiance, own)
}

fn set_pose(stage: &mut Stage, pose: Transform) {
    *stage
        .app
        .world_mut()
        .get_mut::<Transform>(stage.camera)
        .unwrap() = pose;
}

fn set_switch(stage: &mut Stage, on: bool) {
    if let Some(light) = stage.switch {
        let mut rect = stage.app.world_mut().get_mut::<RectLight>(light).unwrap();
        rect.intensity = if on { 150_000.0 } else { 0.0 };
    }
}

fn set_tracer(stage: &mut Stage, tracer: PathTracer) {
    stage
        .app
        .world_mut()
        .entity_mut(stage.camera)
        .insert(tracer);
}

fn flip(image: &[Vec3], reference: &[Vec3], size: UVec2, exposure: f32) -> f64 {
    flip_ldr(
        &tonemapped(image, exposure),
        &tonemapped(reference, exposure),
        size,
    )
}

fn mean_luminance(image: &[Vec3]) -> f64 {
    image.iter().map(|l| luminance(*l) as f64).sum::<f64>() / image.len() as f64
}

/// Runs frames at the first pose until `tracer` shows an image, so that compiling pipelines is
/// not part of any sequence.
fn warm_up(stage: &mut Stage, tracer: PathTracer) {
    let real_time = tracer.mode == PathTracerMode::RealTime;
    set_tracer(
        stage,
        PathTracer {
            reset: true,
            ..tracer
        },
    );
    let started = Instant::now();
    // Stats arrive a frame late: the first frames may still show the previous display's.
    for _ in 0..2 {
        stage.app.update();
    }
    loop {
        stage.app.update();
        let stats = stage
            .app
            .world()
            .get::<PathTracerStats>(stage.camera)
            .cloned()
            .unwrap();
        let shows = match real_time {
            true => stats.history_frames > 2,
            false => stats.history_frames == 0 && stats.samples > 2,
        };
        if shows {
            break;
        }
        if started.elapsed().as_secs() > 300 {
            fail("the tracer never started");
        }
    }
}

/// What one display of one sequence measured.
#[derive(Default, Clone)]
struct Measured {
    path_flip: f64,
    path_rel_mse: f64,
    still_flip: f64,
    still_rel_mse: f64,
    stability: f64,
    lag: [f64; 3],
}

/// The references of a sequence: frame index and image, the still pose's, and for the switch
/// the image with the light off.
struct References {
    path: Vec<(u32, Vec<Vec3>)>,
    still: Vec<Vec3>,
    off: Option<Vec<Vec3>>,
    own_rel_mse: f64,
}

fn references(stage: &mut Stage, o: &Options, name: SceneName) -> References {
    let mut path = Vec::new();
    let mut own = Vec::new();
    let cache = |what: String| {
        o.cache.as_ref().map(|dir| {
            let _ = std::fs::create_dir_all(dir);
            dir.join(format!(
                "{}_{}x{}_{}spp_{}frames_{what}.f32",
                name.name(),
                o.size.x,
                o.size.y,
                o.reference_spp,
                o.frames
            ))
        })
    };
    if stage.switch.is_none() {
        for f in (0..o.frames).step_by(o.reference_every as usize) {
            let pose = stage.pose(f, o.frames);
            set_pose(stage, pose);
            let (image, e) = reference(stage, o.reference_spp, cache(format!("f{f}")));
            own.push(e);
            path.push((f, image));
        }
    }
    let pose = stage.pose(o.frames, o.frames);
    set_pose(stage, pose);
    let (still, e) = reference(stage, o.reference_spp, cache("still".into()));
    own.push(e);
    let off = stage.switch.map(|_| {
        set_switch(stage, false);
        let (image, e) = reference(stage, o.reference_spp, cache("off".into()));
        own.push(e);
        set_switch(stage, true);
        image
    });
    References {
        path,
        still,
        off,
        own_rel_mse: own.iter().sum::<f64>() / own.len() as f64,
    }
}

/// Shows the sequence one way and measures it; returns what the middle reference frame showed.
fn sequence(
    stage: &mut Stage,
    display: Display,
    refs: &References,
    o: &Options,
) -> (Measured, Vec<Vec3>) {
    let tracer = display.tracer(&stage.base);
    let first = stage.pose(0, o.frames);
    set_pose(stage, first);
    set_switch(stage, true);
    warm_up(stage, tracer.clone());
    set_tracer(
        stage,
        PathTracer {
            reset: true,
            ..tracer
        },
    );
    let mut m = Measured::default();
    let mut middle = Vec::new();
    let middle_frame = refs.path.get(refs.path.len() / 2).map(|(f, _)| *f);
    let mut previous: Option<Vec<Vec3>> = None;
    let mut changes = Vec::new();
    let switch_at = o.frames + o.still;
    let total = if stage.switch.is_some() {
        switch_at + 17
    } else {
        o.frames + o.still
    };
    let size = o.size;
    for f in 0..total {
        let pose = stage.pose(f, o.frames);
        set_pose(stage, pose);
        if f == switch_at {
            set_switch(stage, false);
        }
        stage.app.update();
        let shown =
            read_displayed(&mut stage.app, stage.camera).unwrap_or_else(|| fail("no image"));
        if let Some((_, r)) = refs.path.iter().find(|(rf, _)| *rf == f) {
            m.path_flip += flip(&shown, r, size, stage.exposure) / refs.path.len() as f64;
            m.path_rel_mse += rel_mse(&shown, r) / refs.path.len() as f64;
            if Some(f) == middle_frame {
                middle = shown.clone();
            }
        }
        let still_frame = f.checked_sub(o.frames);
        if let (Some(s), Some(p)) = (still_frame, &previous)
            && s >= 8
            && f < switch_at
        {
            let change: f64 = shown
                .iter()
                .zip(p)
                .map(|(a, b)| (luminance(*a) - luminance(*b)).abs() as f64)
                .sum::<f64>()
                / shown.len() as f64;
            changes.push(change / mean_luminance(&refs.still));
        }
        if f + 1 == switch_at.min(total) {
            m.still_flip = flip(&shown, &refs.still, size, stage.exposure);
            m.still_rel_mse = rel_mse(&shown, &refs.still);
            if middle.is_empty() {
                middle = shown.clone();
            }
        }
        if let (Some(off), Some(after)) = (&refs.off, f.checked_sub(switch_at)) {
            let on = mean_luminance(&refs.still);
            let off = mean_luminance(off);
            let lag = (mean_luminance(&shown) - off) / (on - off);
            for (k, n) in [1u32, 4, 16].iter().enumerate() {
                if after + 1 == *n {
                    m.lag[k] = lag;
                }
            }
        }
        previous = Some(shown);
    }
    m.stability = changes.iter().sum::<f64>() / changes.len().max(1) as f64;
    (m, middle)
}

/// Median GPU times per frame, in ms, of `display` along the path at `size`: the denoiser, the
/// trace, and every span summed.
fn timing(name: SceneName, display: Display, size: UVec2, o: &Options) -> (f64, f64, f64) {
    let mut stage = stage(name, size, o);
    let tracer = display.tracer(&stage.base);
    warm_up(&mut stage, tracer);
    let since = Instant::now();
    for f in 0..o.timing_frames {
        let pose = stage.pose(f % o.frames, o.frames);
        set_pose(&mut stage, pose);
        stage.app.update();
    }
    let _ = bevy_path_tracer::offline::wait_for_gpu(&stage.app);
    stage.app.update();
    let store = stage
        .app
        .world()
        .resource::<bevy::diagnostic::DiagnosticsStore>();
    let mut spans = Vec::new();
    for d in store
        .iter()
        .filter(|d| d.path().as_str().ends_with("/elapsed_gpu"))
    {
        let mut values: Vec<f64> = d
            .measurements()
            .filter(|m| m.time > since)
            .map(|m| m.value)
            .collect();
        values.sort_by(f64::total_cmp);
        if let Some(v) = values.get(values.len() / 2) {
            spans.push((d.path().as_str().to_string(), *v));
        }
    }
    let mut all = String::new();
    for (path, ms) in &spans {
        writeln!(all, "{},{},{path},{ms:.4}", name.name(), display.name()).unwrap();
    }
    let file = o.out.join("spans.csv");
    let mut old = std::fs::read_to_string(&file).unwrap_or_default();
    old.push_str(&all);
    let _ = std::fs::write(file, old);
    let span = |part: &str| {
        spans
            .iter()
            .filter(|(p, _)| p.contains(part))
            .map(|(_, v)| v)
            .sum::<f64>()
    };
    (
        span("path_tracer/denoise/"),
        span("path_tracer/trace/"),
        spans.iter().map(|(_, v)| v).sum(),
    )
}

fn side_by_side(path: &Path, images: [&[Vec3]; 3], size: UVec2, exposure: f32) {
    let mut out = image::RgbImage::new(size.x * 3, size.y);
    for (k, img) in images.iter().enumerate() {
        let ldr = tonemapped(img, exposure);
        for y in 0..size.y {
            for x in 0..size.x {
                let i = ((y * size.x + x) * 3) as usize;
                out.put_pixel(
                    k as u32 * size.x + x,
                    y,
                    image::Rgb([ldr[i], ldr[i + 1], ldr[i + 2]]),
                );
            }
        }
    }
    if let Err(e) = out.save(path) {
        eprintln!("realtime: {}: {e}", path.display());
    }
}

fn main() {
    let o = parse();
    std::fs::create_dir_all(&o.out).unwrap_or_else(|e| fail(format!("{}: {e}", o.out.display())));
    let mut csv = String::from(
        "scene,display,path_flip,path_relmse,still_flip,still_relmse,stability,lag1,lag4,lag16,reference_spp,reference_relmse\n",
    );
    let mut table = String::new();
    let mut adapter = String::new();
    writeln!(table, "| scene | display | FLIP (path) | relMSE (path) | FLIP (still) | relMSE (still) | frame-to-frame change | lag 1 / 4 / 16 |").unwrap();
    writeln!(table, "| --- | --- | --- | --- | --- | --- | --- | --- |").unwrap();
    let mut notes = String::new();
    for &name in o.scenes.iter().filter(|_| o.quality) {
        let mut stage = stage(name, o.size, &o);
        adapter = stage
            .app
            .sub_app(bevy::render::RenderApp)
            .world()
            .resource::<RenderAdapterInfo>()
            .name
            .clone();
        let t0 = Instant::now();
        let refs = references(&mut stage, &o, name);
        writeln!(
            notes,
            "- {}: {} references of {} spp in {:.0} s, their own relMSE {:.2e}",
            name.name(),
            refs.path.len() + 1 + refs.off.is_some() as usize,
            o.reference_spp,
            t0.elapsed().as_secs_f64(),
            refs.own_rel_mse
        )
        .unwrap();
        let mut middles = Vec::new();
        for display in Display::ALL {
            let (m, middle) = sequence(&mut stage, display, &refs, &o);
            writeln!(
                csv,
                "{},{},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{:.3e}",
                name.name(),
                display.name(),
                m.path_flip,
                m.path_rel_mse,
                m.still_flip,
                m.still_rel_mse,
                m.stability,
                m.lag[0],
                m.lag[1],
                m.lag[2],
                o.reference_spp,
                refs.own_rel_mse
            )
            .unwrap();
            let lag = if refs.off.is_some() {
                format!("{:.2} / {:.2} / {:.2}", m.lag[0], m.lag[1], m.lag[2])
            } else {
                "–".into()
            };
            let path = if refs.path.is_empty() {
                ("–".into(), "–".into())
            } else {
                (
                    format!("{:.3}", m.path_flip),
                    format!("{:.4}", m.path_rel_mse),
                )
            };
            writeln!(
                table,
                "| {} | {} | {} | {} | {:.3} | {:.4} | {:.4} | {lag} |",
                name.name(),
                display.name(),
                path.0,
                path.1,
                m.still_flip,
                m.still_rel_mse,
                m.stability
            )
            .unwrap();
            eprintln!("{} {}: done", name.name(), display.name());
            middles.push(middle);
        }
        let reference = refs
            .path
            .get(refs.path.len() / 2)
            .map_or(&refs.still, |(_, r)| r);
        side_by_side(
            &o.out.join(format!("{}.png", name.name())),
            [&middles[0], &middles[2], reference],
            o.size,
            stage.exposure,
        );
    }
    let mut summary = format!(
        "Adapter: {adapter}. {}×{}, {} moving frames then {} still, references of {} spp every {} frames.\n\n{table}\n{notes}",
        o.size.x, o.size.y, o.frames, o.still, o.reference_spp, o.reference_every
    );
    if let Some(size) = o.timing {
        writeln!(
            summary,
            "\nGPU ms per frame at {}×{} (median over {} frames):\n",
            size.x, size.y, o.timing_frames
        )
        .unwrap();
        writeln!(
            summary,
            "| scene | display | denoiser | trace | whole frame |"
        )
        .unwrap();
        writeln!(summary, "| --- | --- | --- | --- | --- |").unwrap();
        for &name in o.scenes.iter().filter(|s| **s != SceneName::Switch) {
            for display in [Display::Raw, Display::Denoised] {
                let (denoise, trace, frame) = timing(name, display, size, &o);
                writeln!(
                    summary,
                    "| {} | {} | {denoise:.3} | {trace:.3} | {frame:.3} |",
                    name.name(),
                    display.name()
                )
                .unwrap();
            }
        }
    }
    std::fs::write(o.out.join("realtime.csv"), csv).unwrap_or_else(|e| fail(e));
    std::fs::write(o.out.join("summary.md"), &summary).unwrap_or_else(|e| fail(e));
    println!("{summary}");
}
