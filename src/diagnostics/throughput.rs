//! Ray throughput of the path tracer's traversal, on the workload of obvhs's GPU benchmark
//! (tray_racing, `src/rt_gpu/rt_gpu_software.hlsl`): at every pixel one primary ray, and from
//! each primary hit one cosine-distributed ray about the facing geometric normal, both
//! closest-hit and unbounded. `ray_bench.wgsl` traces it three ways: both rays in one dispatch
//! (tray_racing's), and primary and secondary rays in two dispatches, so that each kind is
//! timed on its own. Rays are counted in the shader, not estimated: by a build of it with
//! counters, run untimed on the same rays, since counting costs the timed dispatches time (as
//! tray_racing counts with a separate build). [`measure`] checks that both builds trace the same
//! rays.

use super::batch::wait_for_pipeline;
use super::gpu_types::{GpuThroughputHit, GpuThroughputView};
use super::{DiagnosticPipelines, ThroughputPipelines};
use crate::offline::{OfflineError, read_buffer};
use crate::scene::GpuScene;
use bevy::prelude::*;
use bevy::render::{
    RenderApp,
    render_resource::{
        BindGroup, BindGroupEntries, Buffer, BufferDescriptor, BufferInitDescriptor, BufferUsages,
        CommandEncoder, CommandEncoderDescriptor, ComputePassDescriptor, ComputePipeline,
        PipelineCache, PollType, WgpuFeatures,
    },
    renderer::{RenderAdapterInfo, RenderDevice, RenderQueue},
};
use std::time::Instant;

/// Threads per workgroup side (`@workgroup_size(8, 8)`), as tray_racing's.
const WORKGROUP: u32 = 8;
/// wgpu's limit on the queries of one set.
const MAX_QUERIES: u32 = 4096;

/// A pinhole camera: the image spans `vertical_fov` (radians) vertically, square pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThroughputCamera {
    pub eye: Vec3,
    pub look_at: Vec3,
    pub up: Vec3,
    pub vertical_fov: f32,
}

impl ThroughputCamera {
    /// The unnormalised direction through the centre of `pixel`, as `ray_bench.wgsl` computes it.
    pub fn direction(&self, size: UVec2, pixel: UVec2) -> Vec3 {
        let v = self.view(size, 0);
        let uv = (pixel.as_vec2() + 0.5) / size.as_vec2();
        Vec3::from(v.forward)
            + (2.0 * uv.x - 1.0) * Vec3::from(v.right)
            + (1.0 - 2.0 * uv.y) * Vec3::from(v.up)
    }

    fn view(&self, size: UVec2, seed: u32) -> GpuThroughputView {
        let forward = (self.look_at - self.eye).normalize();
        let right = forward.cross(self.up).normalize();
        let up = right.cross(forward);
        let half = (0.5 * self.vertical_fov).tan();
        let aspect = size.x as f32 / size.y as f32;
        GpuThroughputView {
            eye: self.eye.to_array(),
            seed,
            forward: forward.to_array(),
            width: size.x,
            right: (right * half * aspect).to_array(),
            height: size.y,
            up: (up * half).to_array(),
            _pad: 0,
        }
    }
}

/// Timings of one kind of dispatch over the measured iterations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DispatchTiming {
    /// Rays each dispatch traced, counted on the GPU.
    pub rays: u64,
    pub median_seconds: f64,
    pub min_seconds: f64,
    pub max_seconds: f64,
}

impl DispatchTiming {
    /// Rays per second at the median time.
    pub fn rays_per_second(&self) -> f64 {
        self.rays as f64 / self.median_seconds
    }
}

/// What [`measure`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct RayThroughput {
    pub size: UVec2,
    /// Primary rays alone (the dispatch that also stores the hits for the secondary rays).
    pub primary: DispatchTiming,
    /// Secondary rays alone, from the stored hits.
    pub secondary: DispatchTiming,
    /// Both in one dispatch: the workload tray_racing reports.
    pub combined: DispatchTiming,
    /// Whether the times are GPU timestamps around each dispatch; otherwise they are wall time
    /// of a submission each, which includes the submission's overhead.
    pub timestamps: bool,
    pub adapter: String,
}

/// Per-pixel distances from [`trace_distances`]: primary t, secondary t (−1: missed; −2: no
/// secondary ray, since the primary missed), and the rays counted.
#[derive(Clone, Debug, PartialEq)]
pub struct ThroughputImage {
    pub distances: Vec<Vec2>,
    pub primary_rays: u64,
    pub secondary_rays: u64,
}

struct Resources {
    /// Combined, primary, secondary: without the ray counters, for timing.
    timed: [ComputePipeline; 3],
    /// The same with the counters.
    counted: [ComputePipeline; 3],
    bind_group: BindGroup,
    counts: Buffer,
    distances: Buffer,
    pixels: u64,
    groups: UVec2,
}

fn prepare(
    app: &mut App,
    camera: &ThroughputCamera,
    size: UVec2,
    seed: u32,
) -> Result<Resources, OfflineError> {
    if size.x == 0 || size.y == 0 {
        return Err(OfflineError::Gpu(format!(
            "image size {}x{} is empty",
            size.x, size.y
        )));
    }
    let mut ids = Vec::new();
    for counted in [false, true] {
        let queue = |p: &mut DiagnosticPipelines, cache: &PipelineCache, scene: &GpuScene| {
            p.queue_throughput(cache, scene.features, counted)
        };
        ids.push(ThroughputPipelines {
            combined: wait_for_pipeline(app, |p, c, s| queue(p, c, s).combined)?,
            primary: wait_for_pipeline(app, |p, c, s| queue(p, c, s).primary)?,
            secondary: wait_for_pipeline(app, |p, c, s| queue(p, c, s).secondary)?,
        });
    }
    let world = app.sub_app(RenderApp).world();
    let device = world.resource::<RenderDevice>();
    let cache = world.resource::<PipelineCache>();
    let pipelines = |ids: &ThroughputPipelines| -> Result<[ComputePipeline; 3], OfflineError> {
        let get = |id| {
            cache
                .get_compute_pipeline(id)
                .cloned()
                .ok_or_else(|| OfflineError::Gpu("the throughput pipeline is not ready".into()))
        };
        Ok([get(ids.combined)?, get(ids.primary)?, get(ids.secondary)?])
    };
    let (timed, counted) = (pipelines(&ids[0])?, pipelines(&ids[1])?);
    let pixels = size.x as u64 * size.y as u64;
    let view = device.create_buffer_with_data(&BufferInitDescriptor {
        label: Some("path_tracer_throughput_view"),
        contents: bytemuck::bytes_of(&camera.view(size, seed)),
        usage: BufferUsages::UNIFORM,
    });
    let counts = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_throughput_counts"),
        size: 8,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let distances = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_throughput_distances"),
        size: pixels * 8,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let hits = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_throughput_hits"),
        size: pixels * size_of::<GpuThroughputHit>() as u64,
        usage: BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let layout = &world.resource::<DiagnosticPipelines>().throughput_layout;
    let bind_group = device.create_bind_group(
        "path_tracer_throughput_bind_group",
        &cache.get_bind_group_layout(layout),
        &BindGroupEntries::sequential((
            view.as_entire_binding(),
            counts.as_entire_binding(),
            distances.as_entire_binding(),
            hits.as_entire_binding(),
        )),
    );
    Ok(Resources {
        timed,
        counted,
        bind_group,
        counts,
        distances,
        pixels,
        groups: UVec2::new(size.x.div_ceil(WORKGROUP), size.y.div_ceil(WORKGROUP)),
    })
}

/// Records one dispatch of pipeline `which` (0 combined, 1 primary, 2 secondary), from the build
/// with ray counters when `counted`, with timestamps at `query` and `query + 1` when a query set
/// is given.
fn dispatch(
    encoder: &mut CommandEncoder,
    world: &World,
    r: &Resources,
    which: usize,
    counted: bool,
    timestamps: Option<(&wgpu::QuerySet, u32)>,
) {
    let scene = world.resource::<GpuScene>();
    let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
        label: Some("path_tracer_throughput"),
        timestamp_writes: timestamps.map(|(set, q)| wgpu::ComputePassTimestampWrites {
            query_set: set,
            beginning_of_pass_write_index: Some(q),
            end_of_pass_write_index: Some(q + 1),
        }),
    });
    pass.set_pipeline(if counted {
        &r.counted[which]
    } else {
        &r.timed[which]
    });
    pass.set_bind_group(
        0,
        scene.bind_group.as_ref().expect("checked by prepare"),
        &[],
    );
    pass.set_bind_group(1, &r.bind_group, &[]);
    pass.dispatch_workgroups(r.groups.x, r.groups.y, 1);
}

fn read_distances(world: &World, r: &Resources) -> Result<Vec<Vec2>, OfflineError> {
    let data = read_buffer(world, &r.distances, r.pixels * 8)?;
    Ok(bytemuck::cast_slice::<u8, [f32; 2]>(&data)
        .iter()
        .map(|d| Vec2::from(*d))
        .collect())
}

fn read_counts(world: &World, r: &Resources) -> Result<[u64; 2], OfflineError> {
    let data = read_buffer(world, &r.counts, 8)?;
    let words: &[u32] = bytemuck::cast_slice(&data);
    Ok([words[0] as u64, words[1] as u64])
}

/// Traces the benchmark's rays once, in one dispatch (`split == false`) or two, and reads back
/// every pixel's distances: what the timed dispatches compute, for checking them.
pub fn trace_distances(
    app: &mut App,
    camera: &ThroughputCamera,
    size: UVec2,
    seed: u32,
    split: bool,
) -> Result<ThroughputImage, OfflineError> {
    let r = prepare(app, camera, size, seed)?;
    let world = app.sub_app(RenderApp).world();
    let device = world.resource::<RenderDevice>();
    let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
    encoder.clear_buffer(&r.counts, 0, None);
    if split {
        dispatch(&mut encoder, world, &r, 1, true, None);
        dispatch(&mut encoder, world, &r, 2, true, None);
    } else {
        dispatch(&mut encoder, world, &r, 0, true, None);
    }
    world.resource::<RenderQueue>().submit([encoder.finish()]);
    let [primary_rays, secondary_rays] = read_counts(world, &r)?;
    let distances = read_distances(world, &r)?;
    Ok(ThroughputImage {
        distances,
        primary_rays,
        secondary_rays,
    })
}

fn median(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let m = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    (m, v[0], v[n - 1])
}

/// `iterations` timed rounds of each dispatch kind, in seconds per dispatch (`[which][round]`):
/// the combined dispatch alone, then primary and secondary in pairs. GPU timestamps around each
/// dispatch where `timestamps`, else the wall time of a submission each.
fn time_dispatches(
    world: &World,
    r: &Resources,
    timestamps: bool,
    iterations: u32,
) -> Result<[Vec<f64>; 3], OfflineError> {
    let device = world.resource::<RenderDevice>();
    let queue = world.resource::<RenderQueue>();
    let wait = || {
        let _ = device.poll(PollType::Wait {
            submission_index: None,
            timeout: None,
        });
    };
    // times[which][k]
    let mut times: [Vec<f64>; 3] = Default::default();
    for kinds in [[0usize].as_slice(), &[1, 2]] {
        if timestamps {
            let per_round = 2 * kinds.len() as u32;
            let batch = (MAX_QUERIES / per_round).min(iterations);
            let mut done = 0;
            while done < iterations {
                let n = batch.min(iterations - done);
                let set = device
                    .wgpu_device()
                    .create_query_set(&wgpu::QuerySetDescriptor {
                        label: Some("path_tracer_throughput_timestamps"),
                        ty: wgpu::QueryType::Timestamp,
                        count: n * per_round,
                    });
                let resolved = device.create_buffer(&BufferDescriptor {
                    label: Some("path_tracer_throughput_timestamps"),
                    size: 8 * (n * per_round) as u64,
                    usage: BufferUsages::QUERY_RESOLVE | BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                });
                let mut encoder =
                    device.create_command_encoder(&CommandEncoderDescriptor::default());
                for k in 0..n {
                    for (j, &which) in kinds.iter().enumerate() {
                        let q = k * per_round + 2 * j as u32;
                        dispatch(&mut encoder, world, r, which, false, Some((&set, q)));
                    }
                }
                encoder.resolve_query_set(&set, 0..n * per_round, &resolved, 0);
                queue.submit([encoder.finish()]);
                let data = read_buffer(world, &resolved, 8 * (n * per_round) as u64)?;
                let ticks: &[u64] = bytemuck::cast_slice(&data);
                let period = queue.get_timestamp_period() as f64 * 1e-9;
                for k in 0..n as usize {
                    for (j, &which) in kinds.iter().enumerate() {
                        let q = k * per_round as usize + 2 * j;
                        times[which].push(ticks[q + 1].wrapping_sub(ticks[q]) as f64 * period);
                    }
                }
                done += n;
            }
        } else {
            for _ in 0..iterations {
                for &which in kinds {
                    let mut encoder =
                        device.create_command_encoder(&CommandEncoderDescriptor::default());
                    dispatch(&mut encoder, world, r, which, false, None);
                    let start = Instant::now();
                    queue.submit([encoder.finish()]);
                    wait();
                    times[which].push(start.elapsed().as_secs_f64());
                }
            }
        }
    }

    Ok(times)
}

/// Times the three dispatches: `warmup` untimed rounds, then `iterations` timed ones (at most
/// 1000), each dispatch timed on its own with GPU timestamps where the device has them. The
/// scene is the one the app's path tracer has uploaded; frames run until it and the pipelines
/// are ready.
pub fn measure(
    app: &mut App,
    camera: &ThroughputCamera,
    size: UVec2,
    warmup: u32,
    iterations: u32,
) -> Result<RayThroughput, OfflineError> {
    let iterations = iterations.clamp(1, 1000);
    let r = prepare(app, camera, size, 1)?;
    let world = app.sub_app(RenderApp).world();
    let device = world.resource::<RenderDevice>();
    let queue = world.resource::<RenderQueue>();
    let adapter = world.resource::<RenderAdapterInfo>().name.clone();
    let info = world.resource::<RenderAdapterInfo>();
    // A CPU adapter's timestamps are not the time the work took (lavapipe reports about 0.1 ms
    // for seconds of work), so there the wall clock times each dispatch.
    let timestamps = device.features().contains(WgpuFeatures::TIMESTAMP_QUERY)
        && info.device_type != wgpu_types::DeviceType::Cpu;
    let wait = || {
        let _ = device.poll(PollType::Wait {
            submission_index: None,
            timeout: None,
        });
    };

    // Warm-up: caches, clocks and first-use costs settle before anything is timed.
    for _ in 0..warmup {
        let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
        for which in 0..3 {
            dispatch(&mut encoder, world, &r, which, false, None);
        }
        queue.submit([encoder.finish()]);
        wait();
    }

    let times = time_dispatches(world, &r, timestamps, iterations)?;

    // The rays, counted by the build with counters, untimed; the timed build's own output (the
    // last split dispatches wrote every pixel) says how many secondary rays it traced, which
    // must be the same.
    let pixels = r.pixels;
    let timed_secondary = read_distances(world, &r)?
        .iter()
        .filter(|d| d.y != -2.0)
        .count() as u64;
    let count = |kinds: &[usize]| -> Result<[u64; 2], OfflineError> {
        let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
        encoder.clear_buffer(&r.counts, 0, None);
        for &which in kinds {
            dispatch(&mut encoder, world, &r, which, true, None);
        }
        queue.submit([encoder.finish()]);
        read_counts(world, &r)
    };
    let [combined_primary, combined_secondary] = count(&[0])?;
    let [primary_rays, secondary_rays] = count(&[1, 2])?;
    let combined_rays = combined_primary + combined_secondary;
    // A ray that grazes an edge may land differently in two compilations of the same test.
    let tolerance = pixels / 10_000;
    if primary_rays != pixels || secondary_rays.abs_diff(timed_secondary) > tolerance {
        return Err(OfflineError::Gpu(format!(
            "the counting build traced {primary_rays} primary and {secondary_rays} secondary rays \
             over {pixels} pixels, the timed build {timed_secondary} secondary rays"
        )));
    }
    let timing = |which: usize, rays: u64| {
        let (median_seconds, min_seconds, max_seconds) = median(times[which].clone());
        DispatchTiming {
            rays,
            median_seconds,
            min_seconds,
            max_seconds,
        }
    };
    if combined_rays != primary_rays + secondary_rays {
        return Err(OfflineError::Gpu(format!(
            "the combined dispatch traced {combined_rays} rays, the split ones {primary_rays} + \
             {secondary_rays}"
        )));
    }
    Ok(RayThroughput {
        size,
        primary: timing(1, primary_rays),
        secondary: timing(2, secondary_rays),
        combined: timing(0, combined_rays),
        timestamps,
        adapter,
    })
}
