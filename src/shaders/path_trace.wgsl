#import bevy_path_tracer::path::{PathState, start_path, path_step, add_sample, accumulate_block, begin_ray_count, end_ray_count, view}
#import bevy_path_tracer::rng::rng_seed
#ifdef GUIDES
#import bevy_path_tracer::guides::set_guide_pixel
#endif

// The megakernel schedule: each thread traces its paths from camera to end, shading and
// shadow rays included (`TraceSchedule::Megakernel`).

/// Threads per trace workgroup (`trace::schedule::TRACE_WORKGROUP_SIZE`).
const TRACE_WORKGROUP_SIZE: u32 = 64u;

/// Each thread's share of its block's samples where `view.sample_lanes` threads share a block:
/// radiance sum and squared-luminance sum (w), and the number of non-finite samples rejected.
var<workgroup> lane_sums: array<vec4<f32>, TRACE_WORKGROUP_SIZE>;
var<workgroup> lane_rejected: array<f32, TRACE_WORKGROUP_SIZE>;

/// Traces `view.sample_count` samples for each block of `view.pixel_size`² pixels (one pixel at
/// full quality; a coarser block while a motion preview is drawn) and adds them to every pixel
/// of the block. `view.sample_lanes` threads share a block's samples (`trace::schedule`), and a
/// thread starts its next sample as soon as a path ends.
@compute @workgroup_size(64, 1, 1)
fn path_trace(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    begin_ray_count(local);
    let lanes = view.sample_lanes;
    let lane = local % lanes;
    let slot = local / lanes;
    let tile_height = TRACE_WORKGROUP_SIZE / lanes / view.tile_width;
    let block_coord = group.xy * vec2(view.tile_width, tile_height) + vec2(slot % view.tile_width, slot / view.tile_width);
    let block = max(view.pixel_size, 1u);
    let corner = block_coord * block;
    let inside = corner.x < view.size.x && corner.y < view.size.y;
    let pixel_index = corner.y * view.size.x + corner.x;
    let span = vec2<f32>(min(vec2(block), view.size - corner));

    // No early return: every invocation must reach the workgroup barriers.
    var share = vec4(0.0);
    var rejected = 0.0;
    // This lane's samples: lane, lane + lanes, … below sample_count. The loop runs one bounce
    // per iteration and starts the next sample where a path ended, so a warp waits for the
    // longest *sum* of its lanes' path lengths, not for the longest path of every sample.
    var sample = lane;
    var path: PathState;
    var rng = 0u;
    var alive = false;
    loop {
        if !inside {
            break;
        }
        if !alive {
            if sample >= view.sample_count {
                break;
            }
            rng = rng_seed(pixel_index, view.sample_base + sample, view.seed);
#ifdef GUIDES
            set_guide_pixel(corner, sample == 0u);
#endif
            path = start_path(vec2<f32>(corner), span, &rng);
            sample += lanes;
        }
        alive = path_step(&path, &rng);
        if !alive {
            add_sample(path.radiance, &share, &rejected);
        }
    }
    lane_sums[local] = share;
    lane_rejected[local] = rejected;
    workgroupBarrier();
    if inside && lane == 0u {
        // In lane order, so an image is reproducible for a given layout.
        var sum = vec4(0.0);
        var block_rejected = 0.0;
        for (var l = 0u; l < lanes; l += 1u) {
            sum += lane_sums[local + l];
            block_rejected += lane_rejected[local + l];
        }
        accumulate_block(corner, block, sum, block_rejected, view.sample_base == 0u);
    }
    end_ray_count(local);
}

