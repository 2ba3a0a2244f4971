//! The egui panel: mode and actions, statistics, the tracer's settings, display (tonemapping
//! and exposure) and the controls, one function per section.

use super::save::PendingSave;
use super::{PathTracerAction, PathTracerUi, Progress, controlled};
use crate::settings::{
    LightSampling, PathTracer, PathTracerDispatch, PathTracerMode, PathTracerStats, RealTime,
    TraceSchedule,
};
use bevy::camera::Exposure;
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore};
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy::render::renderer::RenderAdapterInfo;
use bevy_egui::{EguiContexts, egui};
use wgpu_types::DeviceType;

/// The GPU timings the panel can switch (the `diagnostics` feature's, else none).
#[cfg(feature = "diagnostics")]
type Timings<'w> = Option<ResMut<'w, crate::diagnostics::PathTracerTimings>>;
#[cfg(not(feature = "diagnostics"))]
type Timings<'w> = ();

/// What the panel reads besides the camera.
#[derive(SystemParam)]
pub(super) struct PanelState<'w> {
    ui_state: Res<'w, PathTracerUi>,
    diagnostics: Option<Res<'w, DiagnosticsStore>>,
    adapter: Option<Res<'w, RenderAdapterInfo>>,
    progress: Res<'w, Progress>,
    dispatch: Option<ResMut<'w, PathTracerDispatch>>,
    timings: Timings<'w>,
}

/// The controlled camera's components the panel shows and edits.
type ControlledCamera<'a> = (
    Entity,
    &'a mut PathTracer,
    &'a PathTracerStats,
    Option<&'a mut Tonemapping>,
    Option<&'a mut Exposure>,
    Has<PendingSave>,
);

/// Draws the panel for the camera the UI controls, and applies what was changed in it.
pub(super) fn panel(
    mut contexts: EguiContexts,
    mut state: PanelState,
    mut cameras: Query<(&Camera, ControlledCamera)>,
    mut actions: MessageWriter<PathTracerAction>,
    mut commands: Commands,
) -> Result {
    let Some((entity, mut tracer, stats, tonemapping, exposure, saving)) =
        controlled(cameras.iter_mut())
    else {
        return Ok(());
    };
    // Hidden while a save captures the window, so the PNG shows the image alone.
    if !state.ui_state.show_panel || saving {
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    let mut settings = tracer.clone();
    let mut schedule = state.dispatch.as_ref().map(|d| d.schedule);
    let mut kernel_timings = timings_per_kernel(&state.timings);
    let mut display = Display {
        tonemapping: tonemapping.as_deref().copied().unwrap_or_default(),
        ev100: exposure
            .as_deref()
            .map_or(Exposure::default().ev100, |e| e.ev100),
    };
    egui::Window::new("Path tracer")
        .default_pos([12.0, 12.0])
        .default_width(280.0)
        .resizable(false)
        .show(ctx, |ui| {
            header_section(ui, &mut settings, stats, &state.ui_state, &mut actions);
            egui::CollapsingHeader::new("Statistics")
                .default_open(true)
                .show(ui, |ui| {
                    statistics_section(ui, &settings, stats, &state, kernel_timings == Some(true))
                });
            ui.collapsing("Settings", |ui| {
                settings_section(ui, &mut settings, &mut schedule, &mut kernel_timings)
            });
            ui.collapsing("Display", |ui| {
                display_section(ui, &mut display, &mut actions)
            });
            ui.collapsing("Controls", |ui| controls_section(ui, &state.ui_state));
        });
    if settings != *tracer {
        *tracer = settings;
    }
    display.apply(&mut commands, entity, tonemapping, exposure);
    if let (Some(dispatch), Some(schedule)) = (&mut state.dispatch, schedule)
        && dispatch.schedule != schedule
    {
        dispatch.schedule = schedule;
    }
    set_timings_per_kernel(&mut state.timings, kernel_timings);
    Ok(())
}

/// The mode, the actions and the progress bar.
fn header_section(
    ui: &mut egui::Ui,
    settings: &mut PathTracer,
    stats: &PathTracerStats,
    ui_state: &PathTracerUi,
    actions: &mut MessageWriter<PathTracerAction>,
) {
    ui.horizontal(|ui| {
        ui.label("Mode");
        ui.selectable_value(&mut settings.enabled, false, "Raster");
        ui.selectable_value(&mut settings.enabled, true, "Path traced");
    });
    // The mode starts the image over; the real-time settings below keep its history.
    ui.add_enabled_ui(settings.enabled, |ui| {
        ui.horizontal(|ui| {
            ui.label("Image");
            ui.selectable_value(
                &mut settings.mode,
                PathTracerMode::Progressive,
                "Progressive",
            )
            .on_hover_text("exact accumulation, restarting on any change: the reference");
            ui.selectable_value(&mut settings.mode, PathTracerMode::RealTime, "Real time")
                .on_hover_text("samples of each frame, denoised with reprojected history");
        });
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
    if settings.enabled && settings.mode == PathTracerMode::RealTime {
        let max = settings.real_time.max_history.max(1);
        let fraction = stats.history_frames.min(max) as f32 / max as f32;
        let text = format!("{} frames of history", stats.history_frames);
        ui.add(egui::ProgressBar::new(fraction).text(text));
    } else if settings.enabled {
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
}

fn row(ui: &mut egui::Ui, k: &str, v: String) {
    ui.label(k);
    ui.label(v);
    ui.end_row();
}

/// Samples, state, time, speed and the scene's size.
fn statistics_section(
    ui: &mut egui::Ui,
    settings: &PathTracer,
    stats: &PathTracerStats,
    state: &PanelState,
    kernel_timings: bool,
) {
    egui::Grid::new("stats").num_columns(2).show(ui, |ui| {
        row(ui, "samples", stats.samples.to_string());
        row(ui, "restarts", stats.resets.to_string());
        let real_time = settings.mode == PathTracerMode::RealTime;
        let mode = match (stats.converged, settings.paused, stats.previewing) {
            (_, true, _) => "paused",
            _ if real_time && settings.real_time.denoise => "real time, denoised",
            _ if real_time => "real time, raw",
            (true, _, _) => "converged",
            (_, _, true) => "motion preview",
            _ => "accumulating",
        };
        let mode = if stats.building_bvh {
            format!("{mode}, building BVH")
        } else {
            mode.to_owned()
        };
        row(ui, "state", mode);
        let elapsed = state.progress.elapsed.as_secs_f32();
        row(ui, "time", format!("{elapsed:.1} s"));
        speed_rows(ui, settings, stats, state, kernel_timings);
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
        let build_ms = stats.blas_build_seconds * 1e3;
        row(ui, "BVH build", format!("{build_ms:.1} ms"));
    });
}

/// Time per sample (frame and GPU), each kernel's share while kernel timings are on, and rays
/// per second.
fn speed_rows(
    ui: &mut egui::Ui,
    settings: &PathTracer,
    stats: &PathTracerStats,
    state: &PanelState,
    kernel_timings: bool,
) {
    let diagnostics = state.diagnostics.as_deref();
    let per_frame = if stats.previewing {
        1
    } else {
        settings.samples_per_frame.max(1)
    } as f64;
    // A CPU adapter's timestamps (lavapipe's) do not time its work.
    let gpu_ms = diagnostics
        .and_then(|d| latest(d, "render/path_tracer/trace/elapsed_gpu"))
        .filter(|_| {
            state
                .adapter
                .as_deref()
                .is_none_or(|a| a.device_type != DeviceType::Cpu)
        });
    let tracing = settings.enabled && !stats.converged && !settings.paused;
    let frame_ms = state.progress.frame_seconds as f64 * 1e3;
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
            if kernel_timings && let Some(d) = diagnostics {
                kernel_rows(ui, d, per_frame);
            }
        }
        Some(_) => {}
        None => row(ui, "GPU time", "n/a (no trusted timestamps)".into()),
    }
    let rays = diagnostics.and_then(rays_last_frame);
    if let (true, Some(rays)) = (tracing, rays) {
        let seconds = gpu_ms.unwrap_or(frame_ms) * 1e-3;
        let rate = if seconds > 0.0 { rays / seconds } else { 0.0 };
        let basis = if gpu_ms.is_some() { "GPU" } else { "frame" };
        row(ui, &format!("rays / s ({basis} time)"), human(rate, ""));
    }
}

/// Each trace kernel's GPU milliseconds per sample.
#[cfg(feature = "diagnostics")]
fn kernel_rows(ui: &mut egui::Ui, diagnostics: &DiagnosticsStore, per_frame: f64) {
    for kernel in crate::diagnostics::TraceKernel::ALL {
        if let Some(ms) = diagnostics
            .get(&kernel.diagnostic_path())
            .and_then(|d| d.value())
        {
            row(
                ui,
                &format!("  {}", kernel.name()),
                format!("{:.3}", ms / per_frame),
            );
        }
    }
}

#[cfg(not(feature = "diagnostics"))]
fn kernel_rows(_: &mut egui::Ui, _: &DiagnosticsStore, _: f64) {}

/// Whether kernel timings are on, where they can be switched at all.
#[cfg(feature = "diagnostics")]
fn timings_per_kernel(timings: &Timings) -> Option<bool> {
    timings.as_ref().map(|t| t.per_kernel)
}

#[cfg(not(feature = "diagnostics"))]
fn timings_per_kernel(_: &Timings) -> Option<bool> {
    None
}

#[cfg(feature = "diagnostics")]
fn set_timings_per_kernel(timings: &mut Timings, on: Option<bool>) {
    if let (Some(timings), Some(on)) = (timings, on)
        && timings.per_kernel != on
    {
        timings.per_kernel = on;
    }
}

#[cfg(not(feature = "diagnostics"))]
fn set_timings_per_kernel(_: &mut Timings, _: Option<bool>) {}

/// The tracer's settings, the schedule and, where they exist, kernel timings.
fn settings_section(
    ui: &mut egui::Ui,
    settings: &mut PathTracer,
    schedule: &mut Option<TraceSchedule>,
    kernel_timings: &mut Option<bool>,
) {
    ui.add(egui::Slider::new(&mut settings.max_bounces, 0..=32).text("max bounces"));
    ui.add(egui::Slider::new(&mut settings.samples_per_frame, 1..=64).text("samples / frame"));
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
    if let Some(schedule) = schedule {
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
    if let Some(on) = kernel_timings {
        ui.checkbox(on, "time each kernel (GPU)");
    }
    match settings.mode {
        PathTracerMode::Progressive => preview_settings(ui, settings),
        PathTracerMode::RealTime => real_time_settings(ui, &mut settings.real_time),
    }
}

/// The progressive mode's motion preview.
fn preview_settings(ui: &mut egui::Ui, settings: &mut PathTracer) {
    let preview = &mut settings.preview;
    ui.checkbox(&mut preview.enabled, "preview while moving");
    ui.add_enabled(
        preview.enabled,
        egui::Slider::new(&mut preview.pixel_size, 1..=8).text("preview pixel size"),
    );
    ui.add_enabled(
        preview.enabled,
        egui::Slider::new(&mut preview.max_bounces, 0..=32).text("preview bounces"),
    );
}

/// The real-time mode's denoiser. Its settings keep the history; the denoiser switched off
/// keeps none, so switching it back on starts a new one.
fn real_time_settings(ui: &mut egui::Ui, real_time: &mut RealTime) {
    ui.checkbox(&mut real_time.denoise, "denoise");
    ui.add_enabled_ui(real_time.denoise, |ui| {
        ui.add(egui::Slider::new(&mut real_time.max_history, 1..=128).text("max history (frames)"));
        ui.add(
            egui::Slider::new(&mut real_time.filter_iterations, 1..=8).text("filter iterations"),
        );
        ui.add(
            egui::Slider::new(&mut real_time.gradient_tolerance, 0.0..=8.0)
                .text("gradient tolerance (0: off)"),
        );
    });
}

/// The display settings the panel edits: the camera's tonemapping and exposure.
struct Display {
    tonemapping: Tonemapping,
    ev100: f32,
}

impl Display {
    /// Writes the edited values back, inserting the components where the camera lacks them.
    fn apply(
        &self,
        commands: &mut Commands,
        camera: Entity,
        tonemapping: Option<Mut<Tonemapping>>,
        exposure: Option<Mut<Exposure>>,
    ) {
        match tonemapping {
            Some(mut t) => {
                t.set_if_neq(self.tonemapping);
            }
            None if self.tonemapping != Tonemapping::default() => {
                commands.entity(camera).insert(self.tonemapping);
            }
            None => {}
        }
        let ev100 = self.ev100;
        match exposure {
            Some(mut e) if e.ev100 != ev100 => e.ev100 = ev100,
            None if ev100 != Exposure::default().ev100 => {
                commands.entity(camera).insert(Exposure { ev100 });
            }
            _ => {}
        }
    }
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

/// Tonemapping and exposure, with the button that sets the exposure from the image.
fn display_section(
    ui: &mut egui::Ui,
    display: &mut Display,
    actions: &mut MessageWriter<PathTracerAction>,
) {
    let current = &mut display.tonemapping;
    egui::ComboBox::from_label("tonemapping")
        .selected_text(
            TONEMAPPERS
                .iter()
                .find(|(t, _)| t == current)
                .map_or("?", |(_, n)| n),
        )
        .show_ui(ui, |ui| {
            for (t, name) in TONEMAPPERS {
                ui.selectable_value(current, t, name);
            }
        });
    ui.horizontal(|ui| {
        ui.add(egui::Slider::new(&mut display.ev100, -8.0..=20.0).text("EV100"));
        if ui.button("Auto").clicked() {
            actions.write(PathTracerAction::AutoExposure);
        }
    });
}

const SHORTCUTS: [(&str, &str); 7] = [
    ("Space", "raster ⇄ path traced"),
    ("T", "progressive ⇄ real time"),
    ("R", "restart accumulation"),
    ("P", "pause / resume"),
    ("X", "auto exposure"),
    ("F12", "save image (EXR + PNG)"),
    ("H", "hide / show this panel"),
];

/// The keyboard shortcuts, and the app's own lines (`PathTracerUi::help`).
fn controls_section(ui: &mut egui::Ui, ui_state: &PathTracerUi) {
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
