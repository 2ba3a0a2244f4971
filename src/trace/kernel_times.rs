//! GPU time per trace kernel: with [`PathTracerDispatch::kernel_timings`] on, the trace pass
//! writes a timestamp after each dispatch, and a one-thread kernel (`kernel_times.wgsl`) sums the
//! intervals by kernel into Bevy's render diagnostics, `render/path_tracer/kernels/<kernel>`, in
//! milliseconds per frame. The sums cover the whole pass, so they say where a frame's trace time
//! goes without a GPU profiler.
//!
//! Each interval runs from the end of one dispatch to the end of the next, so it also holds the
//! barrier and launch between them, which is a real cost of the schedule.
//!
//! The same kernel also adds each frame's whole trace time to a running total on the GPU, which
//! restarts with the image ([`PathTracerDispatch::gpu_time`]; with only that on, a frame writes
//! two timestamps, not one per dispatch). Render diagnostics keep only the newest frame that
//! reached the CPU (`bevy_render`'s `RenderDiagnosticsMutex`), so when two frames' readbacks
//! land together one is lost; a total read with the image loses none.
//!
//! [`PathTracerDispatch::kernel_timings`]: super::dispatch::PathTracerDispatch::kernel_timings
//! [`PathTracerDispatch::gpu_time`]: super::dispatch::PathTracerDispatch::gpu_time

use super::dispatch::WaveLayout;
use crate::gpu_types::GpuKernelTimeParams;
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore};
use bevy::platform::time::Instant;
use bevy::render::{
    render_resource::{
        BindGroup, BindGroupEntries, Buffer, BufferDescriptor, BufferUsages, PipelineCache,
        WgpuFeatures,
    },
    renderer::{RenderDevice, RenderQueue},
};
use wgpu::{QuerySet, QuerySetDescriptor, QueryType};

/// A trace kernel whose GPU time [kernel timings](super::dispatch::PathTracerDispatch::kernel_timings)
/// report. The order is `kernel_times.wgsl`'s.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TraceKernel {
    /// The megakernel schedule's single dispatch: every path from camera to end.
    Megakernel,
    /// Wavefront: paths started at the camera (`wave_generate`).
    Generate,
    /// Wavefront: the camera rays' traversal (the first `wave_trace` of a wave).
    CameraRays,
    /// Wavefront: every later `wave_trace`, a bounce's shadow rays and the next bounce's rays.
    Trace,
    /// Wavefront: scattering at the hits, light sampling included (`wave_shade`).
    Shade,
    /// Wavefront: the single-thread queue swap between bounces (`wave_advance`).
    Advance,
    /// Wavefront: the wave's samples added to the image (`wave_gather`).
    Gather,
    /// Wavefront: the single-thread start of the next wave (`wave_next`).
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
    fn recorded_name(self) -> &'static str {
        match self {
            TraceKernel::Megakernel => "path_tracer/kernels/megakernel",
            TraceKernel::Generate => "path_tracer/kernels/generate",
            TraceKernel::CameraRays => "path_tracer/kernels/camera_rays",
            TraceKernel::Trace => "path_tracer/kernels/trace",
            TraceKernel::Shade => "path_tracer/kernels/shade",
            TraceKernel::Advance => "path_tracer/kernels/advance",
            TraceKernel::Gather => "path_tracer/kernels/gather",
            TraceKernel::Next => "path_tracer/kernels/next",
            TraceKernel::Untimed => "path_tracer/kernels/untimed",
        }
    }

    /// Where the kernel's GPU milliseconds per frame land in the [`DiagnosticsStore`].
    pub fn diagnostic_path(self) -> DiagnosticPath {
        DiagnosticPath::from_components(["render", "path_tracer", "kernels", self.name()])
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

/// The kernels of one wave at `max_bounces`, in the order the trace pass dispatches them:
/// generate and the camera rays; shade, advance and trace for each bounce but the last, which
/// has no trace (`shade_hit` ends every path there); gather and next.
pub fn wave_kernels(max_bounces: u32) -> impl Iterator<Item = TraceKernel> {
    use TraceKernel::*;
    [Generate, CameraRays]
        .into_iter()
        .chain((0..max_bounces).flat_map(|_| [Shade, Advance, Trace]))
        .chain([Shade, Advance, Gather, Next])
}

/// How a frame's dispatches map onto timestamps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimestampPlan {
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
    pub fn new(wave_layout: Option<WaveLayout>, max_bounces: u32, by_kernel: bool) -> Self {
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
    pub fn stamps(&self) -> u32 {
        self.timed + 1 + u32::from(self.tail)
    }

    /// The kernel of each timed dispatch.
    pub fn kernels(&self) -> Vec<TraceKernel> {
        let timed = self.timed as usize;
        if self.waves == 0 {
            return [TraceKernel::Megakernel].into_iter().take(timed).collect();
        }
        (0..self.waves)
            .flat_map(|_| wave_kernels(self.max_bounces))
            .take(timed)
            .collect()
    }
}

/// A view's timestamps and sums.
pub struct KernelTimer {
    /// One timestamp after each timed dispatch, and one before the first.
    pub query_set: QuerySet,
    /// The resolved timestamps.
    stamps: Buffer,
    params: Buffer,
    /// The kernel of each timed dispatch, as `u32`s in [`TraceKernel::ALL`]'s order.
    kernels: Buffer,
    /// One f32 per [`TraceKernel`], in milliseconds.
    pub times: Buffer,
    /// The running total since the image restarted: ticks (low, high word), frames timed, 0.
    totals: Buffer,
    pub bind_group: BindGroup,
    /// This frame's plan, written by `prepare_accumulation`.
    pub plan: Option<TimestampPlan>,
    /// The plan whose kernels `kernels` holds.
    uploaded: Option<TimestampPlan>,
}

/// Whether the device can time dispatches inside a compute pass.
pub fn supported(device: &RenderDevice) -> bool {
    device
        .features()
        .contains(WgpuFeatures::TIMESTAMP_QUERY | WgpuFeatures::TIMESTAMP_QUERY_INSIDE_PASSES)
}

impl KernelTimer {
    /// The query set and buffers, bound for `kernel_times.wgsl` through `layout`.
    pub fn new(
        device: &RenderDevice,
        pipeline_cache: &PipelineCache,
        layout: &bevy::render::render_resource::BindGroupLayoutDescriptor,
    ) -> Self {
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
        let stamps = buffer(
            "path_tracer_kernel_timestamps",
            MAX_TIMESTAMPS as u64 * 8,
            BufferUsages::QUERY_RESOLVE | BufferUsages::STORAGE,
        );
        let params = buffer(
            "path_tracer_kernel_time_params",
            size_of::<GpuKernelTimeParams>() as u64,
            BufferUsages::UNIFORM | BufferUsages::COPY_DST,
        );
        let kernels = buffer(
            "path_tracer_kernel_kinds",
            MAX_TIMESTAMPS as u64 * 4,
            BufferUsages::STORAGE | BufferUsages::COPY_DST,
        );
        let times = buffer(
            "path_tracer_kernel_times",
            TraceKernel::ALL.len() as u64 * 4,
            BufferUsages::STORAGE | BufferUsages::COPY_SRC,
        );
        let totals = buffer(
            "path_tracer_trace_time_totals",
            TOTALS_BYTES,
            BufferUsages::STORAGE | BufferUsages::COPY_SRC | BufferUsages::COPY_DST,
        );
        let bind_group = device.create_bind_group(
            "path_tracer_kernel_times_bind_group",
            &pipeline_cache.get_bind_group_layout(layout),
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
            plan: None,
            uploaded: None,
        }
    }

    /// Plans this frame's timestamps and writes what the summing kernel needs.
    pub fn prepare(
        &mut self,
        queue: &RenderQueue,
        wave_layout: Option<WaveLayout>,
        max_bounces: u32,
        by_kernel: bool,
    ) {
        let plan = TimestampPlan::new(wave_layout, max_bounces, by_kernel);
        if self.uploaded != Some(plan) {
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
        self.plan = Some(plan);
    }

    /// The resolved timestamps' buffer.
    pub fn stamps(&self) -> &Buffer {
        &self.stamps
    }

    /// The running total's buffer ([`TraceTimeTotal::decode`] reads it), cleared when the
    /// image restarts.
    pub fn totals(&self) -> &Buffer {
        &self.totals
    }
}

/// Bytes of [`KernelTimer::totals`].
pub const TOTALS_BYTES: u64 = 16;

/// The GPU time of a view's trace passes since its image last restarted, as the summing kernel
/// keeps it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraceTimeTotal {
    /// Timestamp ticks; the queue's timestamp period converts them to nanoseconds.
    pub ticks: u64,
    /// Frames whose time the total holds.
    pub frames: u32,
}

impl TraceTimeTotal {
    /// The total from the bytes of [`KernelTimer::totals`].
    pub fn decode(bytes: &[u8]) -> Self {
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

/// The kernels a frame of `plan` reports, with their diagnostic names and byte offsets in
/// [`KernelTimer::times`].
pub fn reported(plan: &TimestampPlan) -> impl Iterator<Item = (&'static str, u64)> {
    let plan = *plan;
    TraceKernel::ALL
        .into_iter()
        .enumerate()
        .filter(move |(_, k)| match k {
            _ if !plan.by_kernel => false,
            TraceKernel::Megakernel => plan.waves == 0,
            TraceKernel::Untimed => plan.tail,
            _ => plan.waves > 0,
        })
        .map(|(i, k)| (k.recorded_name(), i as u64 * 4))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wave_dispatches_three_kernels_a_bounce_between_its_ends() {
        use TraceKernel::*;
        let k: Vec<TraceKernel> = wave_kernels(2).collect();
        assert_eq!(
            k,
            [
                Generate, CameraRays, Shade, Advance, Trace, Shade, Advance, Trace, Shade, Advance,
                Gather, Next
            ]
        );
        assert_eq!(wave_kernels(0).count(), 6);
        assert_eq!(wave_kernels(8).count(), 30);
    }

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
        let names: Vec<&str> = reported(&p).map(|(n, _)| n).collect();
        assert!(names.contains(&"path_tracer/kernels/untimed"));
        assert!(!names.contains(&"path_tracer/kernels/megakernel"));
        assert_eq!(reported(&mega).count(), 1);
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
            assert_eq!(reported(&plan).count(), 0);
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
