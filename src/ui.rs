//! An egui panel for path-traced cameras: the mode, the tracer's settings, tonemapping and
//! exposure, live statistics and progress, and reset / pause / save image, with keyboard
//! shortcuts. Needs the `ui` cargo feature.
//!
//! Every button sends a [`PathTracerAction`], which apps (and tests) can also send themselves;
//! [`PathTracerUiPlugin::headless`] handles the actions without drawing a panel.

use crate::offline::RenderedImage;
use crate::output::{write_exr, write_png};
use crate::readback::{AccumulationRead, ReadAccumulation};
use crate::settings::{LightSampling, PathTracer, PathTracerStats};
use crate::trace::dispatch::{PathTracerDispatch, TraceSchedule};
use crate::trace::kernel_times::TraceKernel;
use bevy::camera::{Exposure, RenderTarget};
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore};
use bevy::prelude::*;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy::render::renderer::RenderAdapterInfo;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::window::WindowRef;
use bevy_egui::{EguiContexts, EguiPlugin, EguiPrimaryContextPass, egui};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use wgpu_types::DeviceType;

/// A camera waiting for a copy of its image to set its exposure from.
#[derive(Component)]
struct PendingAutoExposure;

/// The EV100 at which an image of log-average luminance `key` shows as middle grey: Bevy's
/// exposure is 1 / (1.2 · 2^EV100), so 0.18 = key / (1.2 · 2^EV100).
pub fn auto_ev100(image: &RenderedImage) -> Option<f32> {
    let n = image.radiance.len();
    if n == 0 {
        return None;
    }
    // Black pixels (escaping rays, shadows) would drag a plain log-average to zero.
    let log_sum: f64 = image
        .radiance
        .iter()
        .map(|c| (crate::offline::luminance(*c).max(0.0) as f64 + 1e-4).ln())
        .sum();
    let key = (log_sum / n as f64).exp() as f32;
    let ev100 = (key / (0.18 * 1.2)).log2();
    ev100.is_finite().then_some(ev100)
}

/// Frames a save may wait for its two images before it is reported as failed.
const SAVE_TIMEOUT_FRAMES: u32 = 300;

/// The panel and the actions behind it, for the first active camera with a [`PathTracer`].
///
/// Shortcuts (unless [`PathTracerUi::key_bindings`] is off, and never while egui has the
/// keyboard): Space toggles raster ⇄ path traced, R restarts accumulation, P pauses, X sets the
/// exposure from the image, F12 saves the image, H hides the panel.
pub struct PathTracerUiPlugin {
    /// Draw the egui panel (`false`: handle [`PathTracerAction`]s and shortcuts only).
    pub panel: bool,
}

impl Default for PathTracerUiPlugin {
    fn default() -> Self {
        Self { panel: true }
    }
}

impl PathTracerUiPlugin {
    /// The actions without the panel, for apps without a window.
    pub fn headless() -> Self {
        Self { panel: false }
    }
}

/// What the panel's buttons and shortcuts do, for the camera the panel controls.
#[derive(Message, Clone, Debug, PartialEq, Eq)]
pub enum PathTracerAction {
    /// Switch between raster and path traced.
    ToggleMode,
    /// Discard the accumulated samples and start over.
    Reset,
    /// Stop or resume tracing, keeping the image.
    TogglePause,
    /// Set the camera's exposure from the image traced so far, so that its log-average
    /// luminance shows as middle grey (0.18).
    AutoExposure,
    /// Write the image: linear f32 EXR of the accumulated radiance (path traced only) and a PNG
    /// of what the camera displays, both named with the sample count (see [`ImageSaved`]).
    SaveImage,
}

/// The outcome of a [`PathTracerAction::SaveImage`].
#[derive(Message, Clone, Debug, PartialEq)]
pub struct ImageSaved {
    /// The camera whose image was saved.
    pub camera: Entity,
    /// The files written, or why nothing was.
    pub result: Result<Vec<PathBuf>, String>,
}

/// The panel's configuration and state.
#[derive(Resource, Clone, Debug)]
pub struct PathTracerUi {
    /// Whether the panel is drawn (H toggles it).
    pub show_panel: bool,
    /// Whether the keyboard shortcuts are active.
    pub key_bindings: bool,
    /// Where saved images go.
    pub save_directory: PathBuf,
    /// Saved files are named `{file_stem}_{samples}spp.exr` / `.png` (`_raster.png` in raster).
    pub file_stem: String,
    /// Further (keys, action) lines for the panel's controls section, such as an app's camera
    /// controller.
    pub help: Vec<(String, String)>,
    /// The last save's outcome, shown in the panel.
    pub status: Option<String>,
}

impl Default for PathTracerUi {
    fn default() -> Self {
        Self {
            show_panel: true,
            key_bindings: true,
            save_directory: PathBuf::from("."),
            file_stem: "render".into(),
            help: Vec::new(),
            status: None,
        }
    }
}

/// A save waiting for its images: the accumulated radiance (if path traced) and the displayed
/// frame, captured in the same frame.
#[derive(Component)]
struct PendingSave {
    traced: bool,
    exr: Option<RenderedImage>,
    png: Option<Image>,
    frames: u32,
}

/// Wall-clock progress of the controlled camera's accumulation.
#[derive(Resource, Default)]
struct Progress {
    camera: Option<Entity>,
    resets: u32,
    started: Option<Instant>,
    elapsed: Duration,
    /// Wall-clock seconds per frame, smoothed.
    frame_seconds: f32,
}

impl Plugin for PathTracerUiPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<RenderDiagnosticsPlugin>() {
            app.add_plugins(RenderDiagnosticsPlugin);
        }
        app.init_resource::<PathTracerUi>()
            .init_resource::<Progress>()
            .add_message::<PathTracerAction>()
            .add_message::<ImageSaved>()
            .add_observer(store_accumulation)
            .add_observer(apply_auto_exposure)
            .add_systems(
                Update,
                (shortcuts, apply_actions, finish_saves, track_progress).chain(),
            );
        if self.panel {
            if !app.is_plugin_added::<EguiPlugin>() {
                app.add_plugins(EguiPlugin::default());
            }
            app.add_systems(EguiPrimaryContextPass, panel);
        }
    }
}

/// The camera the panel controls: the first active camera with a [`PathTracer`].
fn controlled<'a, T>(mut cameras: impl Iterator<Item = (&'a Camera, T)>) -> Option<T> {
    cameras.find(|(c, _)| c.is_active).map(|(_, t)| t)
}

fn shortcuts(
    mut ui: ResMut<PathTracerUi>,
    keys: Option<Res<ButtonInput<KeyCode>>>,
    egui_input: Option<Res<bevy_egui::input::EguiWantsInput>>,
    mut actions: MessageWriter<PathTracerAction>,
) {
    let Some(keys) = keys else { return };
    if !ui.key_bindings || egui_input.is_some_and(|e| e.wants_any_keyboard_input()) {
        return;
    }
    for (key, action) in [
        (KeyCode::Space, PathTracerAction::ToggleMode),
        (KeyCode::KeyR, PathTracerAction::Reset),
        (KeyCode::KeyP, PathTracerAction::TogglePause),
        (KeyCode::F12, PathTracerAction::SaveImage),
        (KeyCode::KeyX, PathTracerAction::AutoExposure),
    ] {
        if keys.just_pressed(key) {
            actions.write(action);
        }
    }
    if keys.just_pressed(KeyCode::KeyH) {
        ui.show_panel = !ui.show_panel;
    }
}

fn apply_actions(
    mut commands: Commands,
    mut actions: MessageReader<PathTracerAction>,
    mut cameras: Query<(
        &Camera,
        (
            Entity,
            &mut PathTracer,
            Option<&RenderTarget>,
            Has<PendingSave>,
        ),
    )>,
    mut saved: MessageWriter<ImageSaved>,
) {
    for action in actions.read() {
        let Some((entity, mut tracer, target, saving)) = controlled(cameras.iter_mut()) else {
            warn!("path tracer UI: {action:?} ignored, no active camera has a PathTracer");
            continue;
        };
        match action {
            PathTracerAction::ToggleMode => tracer.enabled = !tracer.enabled,
            PathTracerAction::Reset => tracer.reset = true,
            PathTracerAction::TogglePause => tracer.paused = !tracer.paused,
            PathTracerAction::AutoExposure if tracer.enabled => {
                commands
                    .entity(entity)
                    .insert((ReadAccumulation, PendingAutoExposure));
            }
            PathTracerAction::AutoExposure => {
                warn!("path tracer UI: auto exposure needs the path-traced image");
            }
            PathTracerAction::SaveImage if saving => {}
            PathTracerAction::SaveImage => {
                let screenshot = match target.cloned().unwrap_or_default() {
                    RenderTarget::Window(WindowRef::Primary) => Screenshot::primary_window(),
                    RenderTarget::Window(WindowRef::Entity(w)) => Screenshot::window(w),
                    RenderTarget::Image(image) => Screenshot::image(image.handle),
                    RenderTarget::TextureView(view) => Screenshot::texture_view(view),
                    RenderTarget::None { .. } => {
                        saved.write(ImageSaved {
                            camera: entity,
                            result: Err("the camera renders to no image".into()),
                        });
                        continue;
                    }
                };
                let traced = tracer.enabled;
                let mut camera = commands.entity(entity);
                camera.insert(PendingSave {
                    traced,
                    exr: None,
                    png: None,
                    frames: 0,
                });
                if traced {
                    camera.insert(ReadAccumulation);
                }
                commands.spawn(screenshot).observe(
                    move |captured: On<ScreenshotCaptured>, mut saves: Query<&mut PendingSave>| {
                        if let Ok(mut save) = saves.get_mut(entity) {
                            save.png = Some(captured.image.clone());
                        }
                    },
                );
            }
        }
    }
}

fn apply_auto_exposure(
    read: On<AccumulationRead>,
    mut commands: Commands,
    pending: Query<(), With<PendingAutoExposure>>,
) {
    if pending.get(read.entity).is_err() {
        return;
    }
    let mut camera = commands.entity(read.entity);
    camera.remove::<PendingAutoExposure>();
    match auto_ev100(&read.image) {
        Some(ev100) => {
            camera.insert(Exposure { ev100 });
        }
        None => warn!("path tracer UI: the image is empty; exposure unchanged"),
    }
}

fn store_accumulation(read: On<AccumulationRead>, mut saves: Query<&mut PendingSave>) {
    if let Ok(mut save) = saves.get_mut(read.entity) {
        save.exr = Some(read.image.clone());
    }
}

/// `stem` in `directory` with `extension`, suffixed `_2`, `_3`… past existing files.
fn unused_path(directory: &Path, stem: &str, extensions: &[&str]) -> PathBuf {
    let free = |base: &str| {
        extensions
            .iter()
            .all(|e| !directory.join(format!("{base}.{e}")).exists())
    };
    let mut base = stem.to_string();
    let mut n = 2;
    while !free(&base) {
        base = format!("{stem}_{n}");
        n += 1;
    }
    directory.join(base)
}

fn finish_saves(
    mut commands: Commands,
    mut saves: Query<(Entity, &mut PendingSave)>,
    mut ui: ResMut<PathTracerUi>,
    mut saved: MessageWriter<ImageSaved>,
) {
    for (camera, mut save) in &mut saves {
        save.frames += 1;
        let ready = save.png.is_some() && (save.exr.is_some() || !save.traced);
        if !ready && save.frames <= SAVE_TIMEOUT_FRAMES {
            continue;
        }
        commands.entity(camera).remove::<PendingSave>();
        let result = if !ready {
            Err("the image was not captured (did the camera stop rendering?)".to_string())
        } else {
            write_save(&ui, save.exr.take(), save.png.take().unwrap())
        };
        ui.status = Some(match &result {
            Ok(files) => format!(
                "saved {}",
                files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Err(e) => format!("save failed: {e}"),
        });
        match &result {
            Ok(_) => info!("path tracer UI: {}", ui.status.as_deref().unwrap_or("")),
            Err(e) => warn!("path tracer UI: saving the image failed: {e}"),
        }
        saved.write(ImageSaved { camera, result });
    }
}

fn write_save(
    ui: &PathTracerUi,
    exr: Option<RenderedImage>,
    png: Image,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(&ui.save_directory)
        .map_err(|e| format!("creating {}: {e}", ui.save_directory.display()))?;
    let stem = match &exr {
        Some(image) => format!("{}_{:05}spp", ui.file_stem, image.samples),
        None => format!("{}_raster", ui.file_stem),
    };
    let base = unused_path(&ui.save_directory, &stem, &["exr", "png"]);
    let mut files = Vec::new();
    if let Some(image) = &exr {
        let path = base.with_extension("exr");
        write_exr(&path, image).map_err(|e| e.to_string())?;
        files.push(path);
    }
    let path = base.with_extension("png");
    write_png(&path, png).map_err(|e| e.to_string())?;
    files.push(path);
    Ok(files)
}

fn track_progress(
    mut progress: ResMut<Progress>,
    time: Res<Time>,
    cameras: Query<(&Camera, (Entity, &PathTracer, &PathTracerStats))>,
) {
    let dt = time.delta_secs();
    progress.frame_seconds += (dt - progress.frame_seconds) * 0.1;
    let Some((entity, tracer, stats)) = controlled(cameras.iter()) else {
        return;
    };
    let restarted = progress.camera != Some(entity) || progress.resets != stats.resets;
    if restarted || !tracer.enabled || stats.samples == 0 {
        progress.camera = Some(entity);
        progress.resets = stats.resets;
        progress.started = None;
        progress.elapsed = Duration::ZERO;
    }
    if !tracer.enabled || stats.samples == 0 {
        return;
    }
    // The clock starts with the first sample and stops at convergence or pause.
    let started = *progress.started.get_or_insert_with(Instant::now);
    if !stats.converged && !tracer.paused {
        progress.elapsed = started.elapsed();
    }
}

/// The latest value of a render diagnostic, if Bevy's render diagnostics measured it.
fn latest(store: &DiagnosticsStore, path: &'static str) -> Option<f64> {
    store.get(&DiagnosticPath::const_new(path))?.value()
}

/// Rays traced in the last measured frame: the difference of the two latest running totals.
fn rays_last_frame(store: &DiagnosticsStore) -> Option<f64> {
    let low = store.get(&DiagnosticPath::const_new("render/path_tracer/rays_low"))?;
    let high = store.get(&DiagnosticPath::const_new("render/path_tracer/rays_high"))?;
    let totals: Vec<f64> = low
        .measurements()
        .zip(high.measurements())
        .map(|(l, h)| l.value + h.value * 4_294_967_296.0)
        .collect();
    let [.., before, now] = totals[..] else {
        return None;
    };
    // After a reset the total starts again from this frame's rays.
    Some(if now >= before { now - before } else { now })
}

fn human(value: f64, unit: &str) -> String {
    let (scaled, prefix) = match value {
        v if v >= 1e9 => (v / 1e9, "G"),
        v if v >= 1e6 => (v / 1e6, "M"),
        v if v >= 1e3 => (v / 1e3, "k"),
        v => return format!("{v:.0} {unit}").trim_end().to_string(),
    };
    format!("{scaled:.2} {prefix}{unit}")
}

const TONEMAPPERS: [(Tonemapping, &str); 8] = [
    (Tonemapping::None, "None"),
    (Tonemapping::Reinhard, "Reinhard"),
    (Tonemapping::ReinhardLuminance, "Reinhard (luminance)"),
    (Tonemapping::AcesFitted, "ACES fitted"),
    (Tonemapping::AgX, "AgX"),
    (
        Tonemapping::SomewhatBoringDisplayTransform,
        "Somewhat boring",
    ),
    (Tonemapping::TonyMcMapface, "TonyMcMapface"),
    (Tonemapping::BlenderFilmic, "Blender Filmic"),
];

const SHORTCUTS: [(&str, &str); 6] = [
    ("Space", "raster ⇄ path traced"),
    ("R", "restart accumulation"),
    ("P", "pause / resume"),
    ("X", "auto exposure"),
    ("F12", "save image (EXR + PNG)"),
    ("H", "hide / show this panel"),
];

#[allow(clippy::too_many_arguments)]
fn panel(
    mut contexts: EguiContexts,
    ui_state: Res<PathTracerUi>,
    mut cameras: Query<(
        &Camera,
        (
            Entity,
            &mut PathTracer,
            &PathTracerStats,
            Option<&mut Tonemapping>,
            Option<&mut Exposure>,
            Has<PendingSave>,
        ),
    )>,
    diagnostics: Option<Res<DiagnosticsStore>>,
    adapter: Option<Res<RenderAdapterInfo>>,
    progress: Res<Progress>,
    mut dispatch: Option<ResMut<PathTracerDispatch>>,
    mut actions: MessageWriter<PathTracerAction>,
    mut commands: Commands,
) -> Result {
    let Some((entity, mut tracer, stats, tonemapping, exposure, saving)) =
        controlled(cameras.iter_mut())
    else {
        return Ok(());
    };
    // Hidden while a save captures the window, so the PNG shows the image alone.
    if !ui_state.show_panel || saving {
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    let mut settings = tracer.clone();
    let mut schedule = dispatch.as_ref().map(|d| d.schedule);
    let mut kernel_timings = dispatch.as_ref().map(|d| d.kernel_timings);
    egui::Window::new("Path tracer")
        .default_pos([12.0, 12.0])
        .default_width(280.0)
        .resizable(false)
        .show(ctx, |ui| {
            ui.horizontal(|ui| {
                ui.label("Mode");
                ui.selectable_value(&mut settings.enabled, false, "Raster");
                ui.selectable_value(&mut settings.enabled, true, "Path traced");
            });
            ui.horizontal(|ui| {
                if ui.button("Reset").clicked() {
                    actions.write(PathTracerAction::Reset);
                }
                let pause = if settings.paused { "Resume" } else { "Pause" };
                if ui.button(pause).clicked() {
                    actions.write(PathTracerAction::TogglePause);
                }
                if ui.button("Save image").clicked() {
                    actions.write(PathTracerAction::SaveImage);
                }
            });
            if settings.enabled {
                let fraction = match settings.max_samples {
                    0 => 0.0,
                    max => stats.samples as f32 / max as f32,
                };
                let text = match settings.max_samples {
                    0 => format!("{} spp", stats.samples),
                    max => format!("{} / {max} spp", stats.samples),
                };
                ui.add(egui::ProgressBar::new(fraction.min(1.0)).text(text));
            }
            if let Some(status) = &ui_state.status {
                ui.small(status);
            }

            egui::CollapsingHeader::new("Statistics")
                .default_open(true)
                .show(ui, |ui| {
                    egui::Grid::new("stats").num_columns(2).show(ui, |ui| {
                        let row = |ui: &mut egui::Ui, k: &str, v: String| {
                            ui.label(k);
                            ui.label(v);
                            ui.end_row();
                        };
                        row(ui, "samples", stats.samples.to_string());
                        row(ui, "restarts", stats.resets.to_string());
                        let state = match (stats.converged, settings.paused, stats.previewing) {
                            (true, _, _) => "converged",
                            (_, true, _) => "paused",
                            (_, _, true) => "motion preview",
                            _ => "accumulating",
                        };
                        let state = if stats.building_bvh {
                            format!("{state}, building BVH")
                        } else {
                            state.to_owned()
                        };
                        row(ui, "state", state);
                        row(
                            ui,
                            "time",
                            format!("{:.1} s", progress.elapsed.as_secs_f32()),
                        );
                        let per_frame = if stats.previewing {
                            1
                        } else {
                            settings.samples_per_frame.max(1)
                        } as f64;
                        // A CPU adapter's timestamps (lavapipe's) do not time its work.
                        let gpu_ms = diagnostics
                            .as_deref()
                            .and_then(|d| latest(d, "render/path_tracer/trace/elapsed_gpu"))
                            .filter(|_| {
                                adapter
                                    .as_deref()
                                    .is_none_or(|a| a.device_type != DeviceType::Cpu)
                            });
                        let tracing = settings.enabled && !stats.converged && !settings.paused;
                        let frame_ms = progress.frame_seconds as f64 * 1e3;
                        if tracing {
                            row(
                                ui,
                                "ms / sample (frame)",
                                format!("{:.2}", frame_ms / per_frame),
                            );
                        }
                        match gpu_ms {
                            Some(ms) if tracing => {
                                row(ui, "GPU ms / sample", format!("{:.2}", ms / per_frame));
                                // Each kernel's share, while kernel timings are on.
                                let kernels = diagnostics
                                    .as_deref()
                                    .filter(|_| kernel_timings == Some(true));
                                for kernel in TraceKernel::ALL {
                                    let path = kernel.diagnostic_path();
                                    if let Some(ms) = kernels.and_then(|d| d.get(&path)?.value()) {
                                        row(
                                            ui,
                                            &format!("  {}", kernel.name()),
                                            format!("{:.3}", ms / per_frame),
                                        );
                                    }
                                }
                            }
                            Some(_) => {}
                            None => row(ui, "GPU time", "n/a (no trusted timestamps)".into()),
                        }
                        let rays = diagnostics.as_deref().and_then(rays_last_frame);
                        if let (true, Some(rays)) = (tracing, rays) {
                            let seconds = gpu_ms.unwrap_or(frame_ms) * 1e-3;
                            let rate = if seconds > 0.0 { rays / seconds } else { 0.0 };
                            let basis = if gpu_ms.is_some() { "GPU" } else { "frame" };
                            row(ui, &format!("rays / s ({basis} time)"), human(rate, ""));
                        }
                        row(ui, "triangles", human(stats.triangles as f64, ""));
                        row(
                            ui,
                            "instances (merged)",
                            format!("{} ({})", stats.instances, stats.merged_instances),
                        );
                        row(
                            ui,
                            "emissive triangles",
                            stats.emissive_triangles.to_string(),
                        );
                        row(
                            ui,
                            "BVH build",
                            format!("{:.1} ms", stats.blas_build_seconds * 1e3),
                        );
                    });
                });

            ui.collapsing("Settings", |ui| {
                ui.add(egui::Slider::new(&mut settings.max_bounces, 0..=32).text("max bounces"));
                ui.add(
                    egui::Slider::new(&mut settings.samples_per_frame, 1..=64)
                        .text("samples / frame"),
                );
                ui.horizontal(|ui| {
                    ui.add(egui::DragValue::new(&mut settings.max_samples).range(0..=1 << 20));
                    ui.label("max samples (0: no limit)");
                });
                ui.add(
                    egui::Slider::new(&mut settings.russian_roulette_depth, 0..=16)
                        .text("roulette from bounce (0: off)"),
                );
                ui.horizontal(|ui| {
                    ui.add(
                        egui::DragValue::new(&mut settings.firefly_clamp)
                            .speed(0.5)
                            .range(0.0..=1e6),
                    );
                    ui.label("firefly clamp (0: off, biased)");
                });
                egui::ComboBox::from_label("light sampling")
                    .selected_text(format!("{:?}", settings.light_sampling))
                    .show_ui(ui, |ui| {
                        for (v, name) in [
                            (LightSampling::Mis, "MIS"),
                            (LightSampling::Lights, "lights only"),
                            (LightSampling::Bsdf, "BSDF only"),
                        ] {
                            ui.selectable_value(&mut settings.light_sampling, v, name);
                        }
                    });
                if let Some(schedule) = &mut schedule {
                    // The same image either way; only the speed differs.
                    egui::ComboBox::from_label("schedule")
                        .selected_text(format!("{schedule:?}"))
                        .show_ui(ui, |ui| {
                            for (v, name) in [
                                (TraceSchedule::Wavefront, "wavefront"),
                                (TraceSchedule::Megakernel, "megakernel"),
                            ] {
                                ui.selectable_value(schedule, v, name);
                            }
                        });
                }
                if let Some(on) = &mut kernel_timings {
                    ui.checkbox(on, "time each kernel (GPU)");
                }
                ui.checkbox(&mut settings.preview.enabled, "preview while moving");
                ui.add_enabled(
                    settings.preview.enabled,
                    egui::Slider::new(&mut settings.preview.pixel_size, 1..=8)
                        .text("preview pixel size"),
                );
                ui.add_enabled(
                    settings.preview.enabled,
                    egui::Slider::new(&mut settings.preview.max_bounces, 0..=32)
                        .text("preview bounces"),
                );
            });

            ui.collapsing("Display", |ui| {
                let mut current = tonemapping.as_deref().copied().unwrap_or_default();
                egui::ComboBox::from_label("tonemapping")
                    .selected_text(
                        TONEMAPPERS
                            .iter()
                            .find(|(t, _)| *t == current)
                            .map_or("?", |(_, n)| n),
                    )
                    .show_ui(ui, |ui| {
                        for (t, name) in TONEMAPPERS {
                            ui.selectable_value(&mut current, t, name);
                        }
                    });
                match tonemapping {
                    Some(mut t) => {
                        t.set_if_neq(current);
                    }
                    None if current != Tonemapping::default() => {
                        commands.entity(entity).insert(current);
                    }
                    None => {}
                }
                let mut ev100 = exposure
                    .as_deref()
                    .map_or(Exposure::default().ev100, |e| e.ev100);
                ui.horizontal(|ui| {
                    ui.add(egui::Slider::new(&mut ev100, -8.0..=20.0).text("EV100"));
                    if ui.button("Auto").clicked() {
                        actions.write(PathTracerAction::AutoExposure);
                    }
                });
                match exposure {
                    Some(mut e) if e.ev100 != ev100 => e.ev100 = ev100,
                    None if ev100 != Exposure::default().ev100 => {
                        commands.entity(entity).insert(Exposure { ev100 });
                    }
                    _ => {}
                }
            });

            ui.collapsing("Controls", |ui| {
                egui::Grid::new("keys").num_columns(2).show(ui, |ui| {
                    for (k, v) in SHORTCUTS {
                        ui.monospace(k);
                        ui.label(v);
                        ui.end_row();
                    }
                    for (k, v) in &ui_state.help {
                        ui.monospace(k);
                        ui.label(v);
                        ui.end_row();
                    }
                });
            });
        });
    if settings != *tracer {
        *tracer = settings;
    }
    if let (Some(dispatch), Some(schedule)) = (&mut dispatch, schedule)
        && dispatch.schedule != schedule
    {
        dispatch.schedule = schedule;
    }
    if let (Some(dispatch), Some(on)) = (&mut dispatch, kernel_timings)
        && dispatch.kernel_timings != on
    {
        dispatch.kernel_timings = on;
    }
    Ok(())
}
