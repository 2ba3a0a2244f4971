//! GPU time per trace kernel. With [`PathTracerTimings::per_kernel`] on, the trace pass writes
//! a timestamp after each dispatch, and a one-thread kernel (`kernel_times.wgsl`) sums the
//! intervals by kernel into Bevy's render diagnostics, `render/path_tracer/kernels/<kernel>`, in
//! milliseconds per frame. The sums cover the whole pass, so they say where a frame's trace time
//! goes without a GPU profiler.
//!
//! Each interval runs from the end of one dispatch to the end of the next, so it also holds the
//! barrier and launch between them, which is a real cost of the schedule.
//!
//! The same kernel also adds each frame's whole trace time to a running total on the GPU, which
//! restarts with the image ([`PathTracerTimings::total`], read by [`trace_gpu_seconds`]; with
//! only that on, a frame writes two timestamps, not one per dispatch). Render diagnostics keep
//! only the newest frame that reached the CPU (`bevy_render`'s `RenderDiagnosticsMutex`), so
//! when two frames' readbacks land together one is lost; a total read with the image loses none.
//!
//! The view's kernel timer plugs into the trace pass through `trace::timing`.

use super::DiagnosticPipelines;
use super::gpu_types::GpuKernelTimeParams;
use crate::offline::read_buffer;
use crate::trace::schedule::{WaveKernel, WaveLayout, wave_kernels};
use crate::trace::timing::{DispatchTimer, ViewTimer};
use crate::view::accumulation::ViewAccumulation;
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore};
use bevy::platform::time::Instant;
use bevy::prelude::*;
use bevy::render::{
    RenderApp,
    diagnostic::{DiagnosticsRecorder, RecordDiagnostics},
    extract_resource::ExtractResource,
    render_resource::{
        BindGroup, BindGroupEntries, Buffer, BufferDescriptor, BufferUsages, CommandEncoder,
        ComputePass, ComputePassDescriptor, ComputePipeline, PipelineCache, WgpuFeatures,
    },
    renderer::{RenderAdapterInfo, RenderDevice, RenderQueue},
    sync_world::MainEntity,
};
use std::any::Any;
use wgpu::{QuerySet, QuerySetDescriptor, QueryType};

/// Which GPU timings the trace pass takes (a resource; off by default). Both need an adapter
/// with timestamp queries inside passes.
#[derive(Resource, ExtractResource, Clone, Copy, Debug, Default, PartialEq, Eq, Reflect)]
#[reflect(Resource, Default, Clone)]
pub struct PathTracerTimings {
    /// Time every trace dispatch and report the sums per kernel as render diagnostics
    /// (`render/path_tracer/kernels/<kernel>`, milliseconds per frame). Needs Bevy's
    /// `RenderDiagnosticsPlugin`; a timestamp after every dispatch costs a little. Implies
    /// [`total`](Self::total).
    pub per_kernel: bool,
    /// Time each frame's trace pass (two timestamps a frame) and keep the sum since the image
    /// last restarted, on the GPU, so that no frame's time is lost on the way back:
    /// [`trace_gpu_seconds`] reads it.
    pub total: bool,
}

/// A trace kernel whose GPU time the timings report. The order is `kernel_times.wgsl`'s.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TraceKernel {
    /// The megakernel schedule's single dispatch: every path from camera to end.
    Megakernel,
    /// Wavefront (`trace::schedule::WaveKernel` says what each does): `wave_generate`.
    Generate,
    /// Wavefront: the camera rays' `wave_trace`.
    CameraRays,
    /// Wavefront: every later `wave_trace`.
    Trace,
    /// Wavefront: `wave_shade`.
    Shade,
    /// Wavefront: `wave_advance`.
    Advance,
    /// Wavefront: `wave_gather`.
    Gather,
    /// Wavefront: `wave_next`.
    Next,
    /// Dispatches past the most a frame can time one by one ([`MAX_TIMESTAMPS`]), timed as one.
    Untimed,
}

impl TraceKernel {
    /// Every kernel, in `kernel_times.wgsl`'s order.
    pub const ALL: [TraceKernel; 9] = [
        TraceKernel::Megakernel,
        TraceKernel::Generate,
        TraceKernel::CameraRays,
        TraceKernel::Trace,
        TraceKernel::Shade,
        TraceKernel::Advance,
        TraceKernel::Gather,
        TraceKernel::Next,
        TraceKernel::Untimed,
    ];

    /// A short name: `shade`, `camera_rays`, …
    pub fn name(self) -> &'static str {
        match self {
            TraceKernel::Megakernel => "megakernel",
            TraceKernel::Generate => "generate",
            TraceKernel::CameraRays => "camera_rays",
            TraceKernel::Trace => "trace",
            TraceKernel::Shade => "shade",
            TraceKernel::Advance => "advance",
            TraceKernel::Gather => "gather",
            TraceKernel::Next => "next",
            TraceKernel::Untimed => "untimed",
        }
    }

    /// The render diagnostic (without Bevy's `render/` prefix) the trace pass records.
    fn recorded_name(self) -> String {
        format!("path_tracer/kernels/{}", self.name())
    }

    /// Where the kernel's GPU milliseconds per frame land in the [`DiagnosticsStore`].
    pub fn diagnostic_path(self) -> DiagnosticPath {
        DiagnosticPath::from_components(["render", "path_tracer", "kernels", self.name()])
    }
}

impl From<WaveKernel> for TraceKernel {
    fn from(k: WaveKernel) -> Self {
        match k {
            WaveKernel::Generate => TraceKernel::Generate,
            WaveKernel::CameraRays => TraceKernel::CameraRays,
            WaveKernel::Trace => TraceKernel::Trace,
            WaveKernel::Shade => TraceKernel::Shade,
            WaveKernel::Advance => TraceKernel::Advance,
            WaveKernel::Gather => TraceKernel::Gather,
            WaveKernel::Next => TraceKernel::Next,
        }
    }
}

/// Every kernel's GPU milliseconds per frame that the store holds from after `since` on, oldest
/// first, for the kernels measured at all.
pub fn kernel_time_history(
    store: &DiagnosticsStore,
    since: Option<Instant>,
) -> Vec<(TraceKernel, Vec<f64>)> {
    TraceKernel::ALL
        .into_iter()
        .filter_map(|k| {
            let values: Vec<f64> = store
                .get(&k.diagnostic_path())?
                .measurements()
                .filter(|m| since.is_none_or(|s| m.time > s))
                .map(|m| m.value)
                .collect();
            (!values.is_empty()).then_some((k, values))
        })
        .collect()
}

/// The most timestamps one frame writes (wgpu's limit per query set): a frame with more
/// dispatches times the rest as one ([`TraceKernel::Untimed`]).
pub const MAX_TIMESTAMPS: u32 = 4096;

/// How a frame's dispatches map onto timestamps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct TimestampPlan {
    /// Dispatches timed one by one.
    pub timed: u32,
    /// Whether one more stamp closes the dispatches after them.
    pub tail: bool,
    /// Waves of the frame; 0 for the megakernel's single dispatch.
    pub waves: u32,
    /// The bounce limit, which sets a wave's dispatches ([`wave_kernels`]).
    pub max_bounces: u32,
    /// Whether kernels are timed one by one; if not, one stamp opens the pass and one closes it,
    /// for the frame's total alone.
    pub by_kernel: bool,
}

impl TimestampPlan {
    /// The plan for a frame of `wave_layout`'s waves (or one megakernel dispatch), timing each
    /// dispatch if `by_kernel`, else only the whole pass.
    pub(crate) fn new(wave_layout: Option<WaveLayout>, max_bounces: u32, by_kernel: bool) -> Self {
        let waves = wave_layout.map_or(0, |w| w.waves);
        let total = match wave_layout {
            Some(_) => waves as u64 * wave_kernels(max_bounces).count() as u64,
            None => 1,
        };
        // Stamp 0 opens the pass; a tail needs one stamp more.
        let most = MAX_TIMESTAMPS as u64 - 1;
        let (timed, tail) = if !by_kernel {
            (0, true)
        } else if total <= most {
            (total as u32, false)
        } else {
            (most as u32 - 1, true)
        };
        Self {
            timed,
            tail,
            waves,
            max_bounces,
            by_kernel,
        }
    }

    /// Timestamps the frame writes.
    pub(crate) fn stamps(&self) -> u32 {
        self.timed + 1 + u32::from(self.tail)
    }

    /// The kernel of each timed dispatch.
    pub(crate) fn kernels(&self) -> Vec<TraceKernel> {
        let timed = self.timed as usize;
        if self.waves == 0 {
            return [TraceKernel::Megakernel].into_iter().take(timed).collect();
        }
        (0..self.waves)
            .flat_map(|_| wave_kernels(self.max_bounces).map(TraceKernel::from))
            .take(timed)
            .collect()
    }

    /// The kernels the frame reports, with their diagnostic names and byte offsets in the
    /// timer's `times` buffer.
    fn reported(&self) -> impl Iterator<Item = (String, u64)> + '_ {
        TraceKernel::ALL
            .into_iter()
            .enumerate()
            .filter(move |(_, k)| match k {
                _ if !self.by_kernel => false,
                TraceKernel::Megakernel => self.waves == 0,
                TraceKernel::Untimed => self.tail,
                _ => self.waves > 0,
            })
            .map(|(i, k)| (k.recorded_name(), i as u64 * 4))
    }
}

/// Bytes of the timer's running total: ticks (low, high word), frames timed, 0.
const TOTALS_BYTES: u64 = 16;

/// The GPU time of a view's trace passes since its image last restarted, as the summing kernel
/// keeps it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct TraceTimeTotal {
    /// Timestamp ticks; the queue's timestamp period converts them to nanoseconds.
    ticks: u64,
    /// Frames whose time the total holds.
    frames: u32,
}

impl TraceTimeTotal {
    /// The total from the bytes of the timer's running total.
    fn decode(bytes: &[u8]) -> Self {
        let words: Vec<u32> = bytes
            .chunks_exact(4)
            .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]))
            .collect();
        Self {
            ticks: words[0] as u64 | (words[1] as u64) << 32,
            frames: words[2],
        }
    }
}

/// A view's timestamps and sums (render world), as its [`ViewTimer`].
struct KernelTimer {
    /// One timestamp after each timed dispatch, and one before the first.
    query_set: QuerySet,
    /// The resolved timestamps.
    stamps: Buffer,
    params: Buffer,
    /// The kernel of each timed dispatch, as `u32`s in [`TraceKernel::ALL`]'s order.
    kernels: Buffer,
    /// One f32 per [`TraceKernel`], in milliseconds.
    times: Buffer,
    /// The running total since the image restarted.
    totals: Buffer,
    bind_group: BindGroup,
    /// The summing kernel, once compiled.
    sum: Option<ComputePipeline>,
    by_kernel: bool,
    /// This frame's plan; `None` in a frame that traces nothing.
    plan: Option<TimestampPlan>,
    /// The plan whose kernels `kernels` holds.
    uploaded: Option<TimestampPlan>,
    /// Frames planned since the image restarted: what the GPU's total must have timed to hold
    /// the image's whole GPU time.
    frames: u32,
    /// Whether this timer has seen the image's first traced frame, so that its total covers the
    /// whole image.
    complete: bool,
}

/// Whether the device can time dispatches inside a compute pass.
fn supported(device: &RenderDevice) -> bool {
    device
        .features()
        .contains(WgpuFeatures::TIMESTAMP_QUERY | WgpuFeatures::TIMESTAMP_QUERY_INSIDE_PASSES)
}

impl KernelTimer {
    /// The query set and buffers, bound for `kernel_times.wgsl`.
    fn new(device: &RenderDevice, cache: &PipelineCache, pipelines: &DiagnosticPipelines) -> Self {
        let query_set = device.wgpu_device().create_query_set(&QuerySetDescriptor {
            label: Some("path_tracer_kernel_timestamps"),
            ty: QueryType::Timestamp,
            count: MAX_TIMESTAMPS,
        });
        let buffer = |label: &'static str, size: u64, usage: BufferUsages| {
            device.create_buffer(&BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let (storage, copy_src) = (BufferUsages::STORAGE, BufferUsages::COPY_SRC);
        let stamps = buffer(
            "path_tracer_kernel_timestamps",
            MAX_TIMESTAMPS as u64 * 8,
            BufferUsages::QUERY_RESOLVE | storage,
        );
        let params = buffer(
            "path_tracer_kernel_time_params",
            size_of::<GpuKernelTimeParams>() as u64,
            BufferUsages::UNIFORM | BufferUsages::COPY_DST,
        );
        let kernels = buffer(
            "path_tracer_kernel_kinds",
            MAX_TIMESTAMPS as u64 * 4,
            storage | BufferUsages::COPY_DST,
        );
        let times = buffer(
            "path_tracer_kernel_times",
            TraceKernel::ALL.len() as u64 * 4,
            storage | copy_src,
        );
        let totals = buffer(
            "path_tracer_trace_time_totals",
            TOTALS_BYTES,
            storage | copy_src | BufferUsages::COPY_DST,
        );
        let bind_group = device.create_bind_group(
            "path_tracer_kernel_times_bind_group",
            &cache.get_bind_group_layout(&pipelines.kernel_times_layout),
            &BindGroupEntries::sequential((
                params.as_entire_binding(),
                stamps.as_entire_binding(),
                kernels.as_entire_binding(),
                times.as_entire_binding(),
                totals.as_entire_binding(),
            )),
        );
        Self {
            query_set,
            stamps,
            params,
            kernels,
            times,
            totals,
            bind_group,
            sum: None,
            by_kernel: false,
            plan: None,
            uploaded: None,
            frames: 0,
            complete: false,
        }
    }

    /// Writes what the summing kernel needs for `plan`, where it changed.
    fn upload(&mut self, queue: &RenderQueue, plan: TimestampPlan) {
        if self.uploaded == Some(plan) {
            return;
        }
        let params = GpuKernelTimeParams {
            timed: plan.timed,
            tail: u32::from(plan.tail),
            period_ms: queue.get_timestamp_period() * 1e-6,
            _pad: 0,
        };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        let kernels: Vec<u32> = plan
            .kernels()
            .into_iter()
            .map(|k| TraceKernel::ALL.iter().position(|&a| a == k).unwrap() as u32)
            .collect();
        queue.write_buffer(&self.kernels, 0, bytemuck::cast_slice(&kernels));
        self.uploaded = Some(plan);
    }
}

impl DispatchTimer for KernelTimer {
    fn ready(&self) -> bool {
        self.sum.is_some()
    }

    fn plan(
        &mut self,
        queue: &RenderQueue,
        frame: Option<(Option<WaveLayout>, u32)>,
        restart: bool,
    ) {
        self.plan = frame
            .map(|(waves, max_bounces)| TimestampPlan::new(waves, max_bounces, self.by_kernel));
        if let Some(plan) = self.plan {
            self.upload(queue, plan);
            self.frames = if restart { 1 } else { self.frames + 1 };
            self.complete |= restart;
        }
    }

    fn begin(&self, encoder: &mut CommandEncoder, restart: bool) {
        if restart {
            encoder.clear_buffer(&self.totals, 0, None);
        }
    }

    fn stamp(&self, pass: &mut ComputePass, index: u32) {
        if let Some(plan) = self.plan
            && index <= plan.timed
        {
            pass.write_timestamp(&self.query_set, index);
        }
    }

    fn finish(&self, pass: &mut ComputePass) {
        if let Some(plan) = self.plan
            && plan.tail
        {
            pass.write_timestamp(&self.query_set, plan.timed + 1);
        }
    }

    fn record(&self, encoder: &mut CommandEncoder, diagnostics: Option<&DiagnosticsRecorder>) {
        let (Some(plan), Some(sum)) = (self.plan, &self.sum) else {
            return;
        };
        encoder.resolve_query_set(&self.query_set, 0..plan.stamps(), &self.stamps, 0);
        let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
            label: Some("path_tracer_kernel_times"),
            timestamp_writes: None,
        });
        pass.set_pipeline(sum);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups(1, 1, 1);
        drop(pass);
        for (name, offset) in plan.reported() {
            diagnostics.record_f32(encoder, &self.times.slice(offset..offset + 4), name);
        }
    }
}

/// Gives each path-traced view a timer while timings are on (and takes it away when they go
/// off), with the summing kernel once it has compiled. Runs before the frame plans, which wait
/// for the kernel.
pub(crate) fn prepare_kernel_timers(
    mut commands: Commands,
    mut views: Query<
        (Entity, Option<&mut ViewTimer>, Has<ViewAccumulation>),
        Or<(With<ViewAccumulation>, With<ViewTimer>)>,
    >,
    timings: Option<Res<PathTracerTimings>>,
    mut pipelines: ResMut<DiagnosticPipelines>,
    cache: Res<PipelineCache>,
    device: Res<RenderDevice>,
) {
    let timings = timings.map_or_else(PathTracerTimings::default, |t| *t);
    let wanted = (timings.per_kernel || timings.total)
        && if supported(&device) {
            true
        } else {
            warn_once!(
                "path tracer: GPU timings are on, but this GPU has no timestamp queries inside \
                 passes; nothing is timed"
            );
            false
        };
    // Before the first timed frame, so that its sums do not wait on a compile.
    let sum = wanted.then(|| {
        let id = pipelines.queue_kernel_times(&cache);
        cache.get_compute_pipeline(id).cloned()
    });
    for (entity, timer, traced) in &mut views {
        // A view that went back to raster drops its timer with its image.
        let sum = if traced { &sum } else { &None };
        let timer = timer.and_then(|t| {
            (t.into_inner().0.as_mut() as &mut dyn Any).downcast_mut::<KernelTimer>()
        });
        match (timer, sum) {
            (Some(timer), Some(sum)) => {
                timer.sum = sum.clone();
                timer.by_kernel = timings.per_kernel;
            }
            (None, Some(_)) => {
                let mut timer = KernelTimer::new(&device, &cache, &pipelines);
                timer.by_kernel = timings.per_kernel;
                commands.entity(entity).insert(ViewTimer(Box::new(timer)));
            }
            (Some(_), None) => {
                commands.entity(entity).remove::<ViewTimer>();
            }
            (None, None) => {}
        }
    }
}

/// GPU seconds the trace passes took for `camera`'s image, from the adapter's timestamps:
/// `None` unless [`PathTracerTimings`] timed every frame since the image last restarted. On a
/// CPU adapter (lavapipe) it is the time the driver's threads ran the trace work.
pub fn trace_gpu_seconds(app: &mut App, camera: Entity) -> Option<f64> {
    let world = app.sub_app_mut(RenderApp).world_mut();
    let mut views = world.query::<(&MainEntity, &ViewTimer)>();
    let (_, timer) = views.iter(world).find(|(m, _)| m.id() == camera)?;
    let timer = (timer.0.as_ref() as &dyn Any).downcast_ref::<KernelTimer>()?;
    let frames = timer.frames;
    if !timer.complete || frames == 0 {
        return None;
    }
    let total = TraceTimeTotal::decode(&read_buffer(world, &timer.totals, TOTALS_BYTES).ok()?);
    let period_ns = world.resource::<RenderQueue>().get_timestamp_period() as f64;
    (total.frames == frames).then_some(total.ticks as f64 * period_ns * 1e-9)
}

/// The trace pass's GPU times in milliseconds, one per traced frame, that Bevy's render
/// diagnostics have read back since `seen` (which moves past them). Empty unless the app has
/// `RenderDiagnosticsPlugin` and the adapter has timestamp queries, and always empty on a CPU
/// adapter (lavapipe's pass timestamps once gave the same time for any amount of work; the
/// image's own total tracks it). Readbacks lag a frame or two behind the frame they time, and
/// Bevy keeps only the newest frame that has reached the CPU, so some frames' times never
/// arrive: fine for a median per frame, not for a total, which [`trace_gpu_seconds`] gives.
pub fn trace_gpu_times(app: &App, seen: &mut Option<Instant>) -> Vec<f64> {
    let cpu = app
        .get_sub_app(RenderApp)
        .and_then(|r| r.world().get_resource::<RenderAdapterInfo>())
        .is_none_or(|a| a.device_type == wgpu_types::DeviceType::Cpu);
    let path = DiagnosticPath::const_new("render/path_tracer/trace/elapsed_gpu");
    let Some(d) = app
        .world()
        .get_resource::<DiagnosticsStore>()
        .and_then(|store| store.get(&path))
        .filter(|_| !cpu)
    else {
        return Vec::new();
    };
    let mut times = Vec::new();
    for m in d.measurements() {
        if seen.is_none_or(|s| m.time > s) {
            times.push(m.value);
            *seen = Some(m.time);
        }
    }
    times
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_time_every_dispatch_until_the_query_set_is_full() {
        let layout = |waves| WaveLayout {
            wave_paths: 1000,
            waves,
            shadow_slots: 1,
        };
        let mega = TimestampPlan::new(None, 8, true);
        assert_eq!((mega.timed, mega.tail, mega.stamps()), (1, false, 2));
        assert_eq!(mega.kernels(), [TraceKernel::Megakernel]);
        let p = TimestampPlan::new(Some(layout(16)), 8, true);
        assert_eq!((p.timed, p.tail, p.stamps()), (480, false, 481));
        let kernels = p.kernels();
        assert_eq!(kernels.len(), 480);
        assert_eq!(kernels[30], TraceKernel::Generate);
        assert_eq!(kernels[479], TraceKernel::Next);
        // 682 waves of 6 dispatches fit with the opening stamp; 683 need a tail.
        let p = TimestampPlan::new(Some(layout(682)), 0, true);
        assert_eq!((p.timed, p.tail, p.stamps()), (4092, false, 4093));
        let p = TimestampPlan::new(Some(layout(683)), 0, true);
        assert_eq!((p.timed, p.tail, p.stamps()), (4094, true, 4096));
        assert_eq!(p.kernels().len(), 4094);
        assert!(TimestampPlan::new(Some(layout(1_000_000)), 64, true).stamps() <= MAX_TIMESTAMPS);
        let names: Vec<String> = p.reported().map(|(n, _)| n).collect();
        assert!(names.contains(&"path_tracer/kernels/untimed".to_string()));
        assert!(!names.contains(&"path_tracer/kernels/megakernel".to_string()));
        assert_eq!(mega.reported().count(), 1);
    }

    #[test]
    fn a_total_alone_takes_two_stamps_and_reports_no_kernel() {
        let layout = WaveLayout {
            wave_paths: 1000,
            waves: 700,
            shadow_slots: 1,
        };
        for plan in [
            TimestampPlan::new(None, 8, false),
            TimestampPlan::new(Some(layout), 8, false),
        ] {
            assert_eq!((plan.timed, plan.tail, plan.stamps()), (0, true, 2));
            assert!(plan.kernels().is_empty());
            assert_eq!(plan.reported().count(), 0);
        }
    }

    #[test]
    fn totals_decode_their_64_bit_ticks() {
        let words: [u32; 4] = [0xffff_fff0, 3, 17, 0];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        assert_eq!(
            TraceTimeTotal::decode(&bytes),
            TraceTimeTotal {
                ticks: 3 << 32 | 0xffff_fff0,
                frames: 17
            }
        );
    }
}
