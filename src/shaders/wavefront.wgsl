#import bevy_path_tracer::path::{PathState, start_path, shade_hit, add_sample, accumulate_block, begin_ray_count, end_ray_count, view, rays_traced, wave_path, wave_shadow_count, load_shadow_ray}
#import bevy_path_tracer::bvh::{RayHit, trace_ray, trace_occluded, RAY_T_FAR, RAY_CULL}
#import bevy_path_tracer::rng::rng_seed
#ifdef GUIDES
#import bevy_path_tracer::guides::set_guide_pixel
#endif

// The wavefront schedule (`TraceSchedule::Wavefront`; Laine, Karras and Aila,
// "Megakernels Considered Harmful: Wavefront Path Tracing on GPUs", HPG 2013). A wave of paths
// lives in `paths`; each bounce alternates two kernels over queues of path indices:
// `wave_trace` traces every live path's ray (and the previous bounce's shadow rays),
// `wave_shade` scatters at the hits and queues shadow rays and the next bounce's paths. The
// traversal kernel holds no shading state and the shading kernel holds no traversal state, and
// compaction keeps every warp full of live paths, however long each path turns out to be.
//
// Per frame: for each wave, `wave_generate` and `wave_trace` (the camera rays), then for each
// bounce `wave_shade`, `wave_advance` and `wave_trace` (that bounce's shadow rays and the next
// bounce's rays, in one dispatch), then `wave_gather` and `wave_next` (`trace::pass`).

/// The schedule's counters and queues. The CPU writes the header for the frame's first wave;
/// `wave_advance` and `wave_next` keep it from then on.
struct WaveControl {
    /// Paths in the current queue.
    active_paths: u32,
    /// Paths `wave_shade` has queued for the next bounce so far.
    next_count: atomic<u32>,
    /// Paths in the shadow queue.
    shadows: u32,
    /// Paths `wave_shade` has queued shadow rays for so far.
    shadow_next: atomic<u32>,
    /// Which of the two path queues is current.
    parity: u32,
    /// The wave being traced: it covers paths [wave · wave_paths, (wave + 1) · wave_paths) of
    /// the frame, ordered by sample, then block (`wave_block`).
    wave: u32,
    spare: vec2<u32>,
    /// Two path queues of `view.wave_paths` entries each, then the shadow queue.
    entries: array<u32>,
}

@group(2) @binding(0) var<storage, read_write> control: WaveControl;
/// The wave's paths, in 16-byte chunks in structure-of-arrays order (`path_chunk`), and their
/// closest hits in 8-byte chunks (`hit_chunk`). With whole structs at an 80-byte stride
/// (`array<PathState>`), `wave_generate`, which only writes paths, ran at a tenth of the memory's
/// bandwidth on an H200 (kernel timings, docs/notes/optimisation.md), as if each member word were
/// stored on its own, touching a cache sector per thread. A chunk of a warp's paths is 512
/// contiguous bytes, one vector store per thread, and the change took a third off the frame.
@group(2) @binding(1) var<storage, read_write> paths: array<vec4<u32>>;
@group(2) @binding(2) var<storage, read_write> hits: array<vec2<u32>>;

// A path's chunks: (o, bsdf_pdf), (d, bounce with bsdf_delta in bit 31), (throughput, rng),
// (radiance, shadow_count), and (absorption, unused) only where transmission is compiled in.
const PATH_DELTA_BIT: u32 = 0x80000000u;

fn path_chunk(k: u32, path: u32) -> u32 {
    return k * view.wave_paths + path;
}

fn load_path(path: u32) -> PathState {
    let c0 = paths[path_chunk(0u, path)];
    let c1 = paths[path_chunk(1u, path)];
    let c2 = paths[path_chunk(2u, path)];
    let c3 = paths[path_chunk(3u, path)];
    var p: PathState;
    p.o = bitcast<vec3<f32>>(c0.xyz);
    p.bsdf_pdf = bitcast<f32>(c0.w);
    p.d = bitcast<vec3<f32>>(c1.xyz);
    p.bounce = c1.w & ~PATH_DELTA_BIT;
    p.bsdf_delta = select(0u, 1u, (c1.w & PATH_DELTA_BIT) != 0u);
    p.throughput = bitcast<vec3<f32>>(c2.xyz);
    p.rng = c2.w;
    p.radiance = bitcast<vec3<f32>>(c3.xyz);
    p.shadow_count = c3.w;
#ifdef TRANSMISSION
    p.absorption = bitcast<vec3<f32>>(paths[path_chunk(4u, path)].xyz);
#else
    p.absorption = vec3(0.0);
#endif
    return p;
}

fn store_path(path: u32, p: PathState) {
    let bounce = p.bounce | select(0u, PATH_DELTA_BIT, p.bsdf_delta != 0u);
    paths[path_chunk(0u, path)] = vec4(bitcast<vec3<u32>>(p.o), bitcast<u32>(p.bsdf_pdf));
    paths[path_chunk(1u, path)] = vec4(bitcast<vec3<u32>>(p.d), bounce);
    paths[path_chunk(2u, path)] = vec4(bitcast<vec3<u32>>(p.throughput), p.rng);
    paths[path_chunk(3u, path)] = vec4(bitcast<vec3<u32>>(p.radiance), p.shadow_count);
#ifdef TRANSMISSION
    paths[path_chunk(4u, path)] = vec4(bitcast<vec3<u32>>(p.absorption), 0u);
#endif
}

fn hit_chunk(k: u32, path: u32) -> u32 {
    return k * view.wave_paths + path;
}

fn store_hit(path: u32, h: RayHit) {
    hits[hit_chunk(0u, path)] = vec2(bitcast<u32>(h.t), h.instance);
    hits[hit_chunk(1u, path)] = vec2(h.triangle, bitcast<u32>(h.barycentrics.x));
    hits[hit_chunk(2u, path)] = vec2(bitcast<u32>(h.barycentrics.y), 0u);
}

fn load_hit(path: u32) -> RayHit {
    let a = hits[hit_chunk(0u, path)];
    let b = hits[hit_chunk(1u, path)];
    let c = hits[hit_chunk(2u, path)];
    var h: RayHit;
    h.t = bitcast<f32>(a.x);
    h.instance = a.y;
    h.triangle = b.x;
    h.barycentrics = bitcast<vec2<f32>>(vec2(b.y, c.x));
    return h;
}

/// Indirect dispatch arguments (x, y, z and an unused word). A group of its own, bound only by
/// `wave_advance` and `wave_next`: a dispatch cannot read its own arguments as storage.
struct WaveArgs {
    /// Workgroups of `wave_shade`: one thread per path in the current queue.
    shade: array<u32, 4>,
    /// Workgroups of `wave_trace`: one thread per shadow-queue entry and per current path.
    trace: array<u32, 4>,
}

@group(3) @binding(0) var<storage, read_write> wave_args: WaveArgs;

const WAVE_WORKGROUP_SIZE: u32 = 64u;

var<workgroup> group_next: atomic<u32>;
var<workgroup> group_shadows: atomic<u32>;
var<workgroup> group_next_base: u32;
var<workgroup> group_shadow_base: u32;

/// Pixel blocks of the frame (one pixel each at full quality; see `View::pixel_size`).
fn wave_blocks() -> vec2<u32> {
    let block = max(view.pixel_size, 1u);
    return (view.size + block - 1u) / block;
}

/// The block of the frame's `b`-th block in a tiled order: bands of eight rows, each cut into
/// tiles of 8 × 8 (narrower at the right edge, lower in the last band), so that the paths of a
/// warp start from neighbouring pixels, as in the megakernel's tiles.
fn wave_block(b: u32, blocks: vec2<u32>) -> vec2<u32> {
    let band = b / (8u * blocks.x);
    let band_y = band * 8u;
    let h = min(8u, blocks.y - band_y);
    let j = b - band * 8u * blocks.x;
    let tx = j / (8u * h);
    let w = min(8u, blocks.x - tx * 8u);
    let local = j - tx * 8u * h;
    return vec2(tx * 8u + local % w, band_y + local / w);
}

/// Workgroups for `n` threads, in rows of 65 535 where one dispatch dimension cannot hold them
/// (only `wave_trace`, with up to two threads per path, gets there: `MAX_WAVE_PATHS`).
fn workgroups_for(n: u32) -> array<u32, 4> {
    let groups = (n + WAVE_WORKGROUP_SIZE - 1u) / WAVE_WORKGROUP_SIZE;
    if groups <= 65535u {
        return array(groups, 1u, 1u, 0u);
    }
    return array(65535u, (groups + 65534u) / 65535u, 1u, 0u);
}

/// Paths of the frame: every block's `view.sample_count` samples.
fn frame_paths() -> u32 {
    let blocks = wave_blocks();
    return blocks.x * blocks.y * view.sample_count;
}

/// Starts the wave's paths at the camera and queues them all.
@compute @workgroup_size(64, 1, 1)
fn wave_generate(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    let g = control.wave * view.wave_paths + i;
    if i >= view.wave_paths || g >= frame_paths() {
        return;
    }
    let blocks = wave_blocks();
    let count = blocks.x * blocks.y;
    let sample = g / count;
    let block = max(view.pixel_size, 1u);
    let corner = wave_block(g % count, blocks) * block;
    let pixel_index = corner.y * view.size.x + corner.x;
    let span = vec2<f32>(min(vec2(block), view.size - corner));
    var rng = rng_seed(pixel_index, view.sample_base + sample, view.seed);
    var p = start_path(vec2<f32>(corner), span, &rng);
    p.rng = rng;
    store_path(i, p);
    control.entries[i] = i;
}

/// Traces, in one dispatch, the shadow rays that the last `wave_shade` queued (threads
/// [0, shadows), adding what arrives to each path in the order `shade_hit` queued it) and the
/// next bounce of every path it kept (the threads after them, to their closest hits). One
/// dispatch instead of two halves the launches and the latency-bound tails of nearly empty
/// queues at late bounces. The two touch different fields of a path (`radiance`; `o`, `d`,
/// `bounce` and `hits`), so they need no ordering between them, and the next `wave_shade`
/// sees the shadow rays' light added before its own.
@compute @workgroup_size(64, 1, 1)
fn wave_trace(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    begin_ray_count(local);
    let i = id.y * groups.x * WAVE_WORKGROUP_SIZE + id.x;
    if i < control.shadows {
        let path = control.entries[2u * view.wave_paths + i];
        let c3 = paths[path_chunk(3u, path)];
        let n = c3.w;
        var radiance = bitcast<vec3<f32>>(c3.xyz);
        for (var j = 0u; j < n; j += 1u) {
            let r = load_shadow_ray(path * view.shadow_slots + j);
            rays_traced += 1u;
            if !trace_occluded(r.origin, r.direction, r.distance) {
                radiance += r.contribution;
            }
        }
        paths[path_chunk(3u, path)] = vec4(bitcast<vec3<u32>>(radiance), n);
    } else if i - control.shadows < control.active_paths {
        let path = control.entries[control.parity * view.wave_paths + i - control.shadows];
        let c0 = paths[path_chunk(0u, path)];
        let c1 = paths[path_chunk(1u, path)];
        let bounce = c1.w & ~PATH_DELTA_BIT;
        rays_traced += 1u;
        let hit = trace_ray(bitcast<vec3<f32>>(c0.xyz), bitcast<vec3<f32>>(c1.xyz), RAY_T_FAR, select(0u, RAY_CULL, bounce == 0u));
        store_hit(path, hit);
    }
    end_ray_count(local);
}

/// Scatters every path of the current queue at its hit: queues its shadow rays, and the path
/// itself for the next bounce if it goes on. Queue slots are taken per workgroup, with one
/// global atomic per queue.
@compute @workgroup_size(64, 1, 1)
fn wave_shade(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    if local == 0u {
        atomicStore(&group_next, 0u);
        atomicStore(&group_shadows, 0u);
    }
    workgroupBarrier();
    let i = id.x;
    var path = 0u;
    var alive = false;
    var queued = false;
    var next_slot = 0u;
    var shadow_slot = 0u;
    if i < control.active_paths {
        path = control.entries[control.parity * view.wave_paths + i];
        var p = load_path(path);
        var rng = p.rng;
        wave_path = path;
        wave_shadow_count = 0u;
#ifdef GUIDES
        // Paths are ordered by sample, then block: the frame's first `count` are sample 0.
        let blocks = wave_blocks();
        let g = control.wave * view.wave_paths + path;
        let count = blocks.x * blocks.y;
        set_guide_pixel(wave_block(g % count, blocks) * max(view.pixel_size, 1u), p.bounce == 0u && g < count);
#endif
        alive = shade_hit(&p, load_hit(path), &rng);
        p.rng = rng;
        p.shadow_count = wave_shadow_count;
        store_path(path, p);
        queued = wave_shadow_count > 0u;
        if alive {
            next_slot = atomicAdd(&group_next, 1u);
        }
        if queued {
            shadow_slot = atomicAdd(&group_shadows, 1u);
        }
    }
    workgroupBarrier();
    if local == 0u {
        group_next_base = atomicAdd(&control.next_count, atomicLoad(&group_next));
        group_shadow_base = atomicAdd(&control.shadow_next, atomicLoad(&group_shadows));
    }
    workgroupBarrier();
    if alive {
        control.entries[(1u - control.parity) * view.wave_paths + group_next_base + next_slot] = path;
    }
    if queued {
        control.entries[2u * view.wave_paths + group_shadow_base + shadow_slot] = path;
    }
}

/// Between `wave_shade` and `wave_trace`: the queued paths become the current queue and the
/// queued shadow rays the shadow queue, with their dispatch sizes.
@compute @workgroup_size(1, 1, 1)
fn wave_advance() {
    let next = atomicLoad(&control.next_count);
    atomicStore(&control.next_count, 0u);
    control.active_paths = next;
    wave_args.shade = workgroups_for(next);
    let shadows = atomicLoad(&control.shadow_next);
    atomicStore(&control.shadow_next, 0u);
    control.shadows = shadows;
    wave_args.trace = workgroups_for(shadows + next);
    control.parity = 1u - control.parity;
}

/// Adds each block's samples in this wave to its pixels, in sample order. One thread per block,
/// over a two-dimensional grid of workgroups (`trace::schedule::WaveLayout::gather_workgroups`).
@compute @workgroup_size(64, 1, 1)
fn wave_gather(@builtin(workgroup_id) group: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let blocks = wave_blocks();
    let count = blocks.x * blocks.y;
    let b = (group.y * groups.x + group.x) * WAVE_WORKGROUP_SIZE + local;
    if b >= count {
        return;
    }
    let start = control.wave * view.wave_paths;
    let end = min(start + view.wave_paths, count * view.sample_count);
    // This wave holds sample s of block b where start <= s · count + b < end.
    var first = 0u;
    if start > b {
        first = (start - b + count - 1u) / count;
    }
    var last = 0u;
    if end > b {
        last = (end - b + count - 1u) / count;
    }
    if first >= last {
        return;
    }
    var share = vec4(0.0);
    var rejected = 0.0;
    for (var s = first; s < last; s += 1u) {
        add_sample(bitcast<vec3<f32>>(paths[path_chunk(3u, s * count + b - start)].xyz), &share, &rejected);
    }
    let block = max(view.pixel_size, 1u);
    let corner = wave_block(b, blocks) * block;
    accumulate_block(corner, block, share, rejected, view.sample_base == 0u && first == 0u);
}

/// After a wave: the next one starts with all its paths queued.
@compute @workgroup_size(1, 1, 1)
fn wave_next() {
    control.wave += 1u;
    control.parity = 0u;
    let start = control.wave * view.wave_paths;
    let total = frame_paths();
    let paths_left = select(0u, min(view.wave_paths, total - start), total > start);
    control.active_paths = paths_left;
    control.shadows = 0u;
    wave_args.shade = workgroups_for(paths_left);
    wave_args.trace = workgroups_for(paths_left);
}
