// The ray-throughput benchmark: tray_racing's workload (one primary ray per pixel, then one
// cosine-distributed closest-hit ray from every primary hit) over the path tracer's own
// traversal, in three dispatches so primary and secondary rays can be timed apart.

#import bevy_path_tracer::diagnostics_types::{ThroughputView, ThroughputHit}
#import bevy_path_tracer::types::NO_HIT
#import bevy_path_tracer::maths::{encode_octahedral, decode_octahedral}
#import bevy_render::maths::orthonormalize
#import bevy_path_tracer::bvh::{RayHit, trace_closest, transform_normal, RAY_T_FAR}
#import bevy_path_tracer::scene_bindings::{load_triangle, instances}
#import bevy_path_tracer::sampling::sample_cosine_hemisphere
#import bevy_path_tracer::surface::offset_ray_origin
#import bevy_path_tracer::rng::{rng_seed, rand_vec2}

@group(1) @binding(0) var<uniform> view: ThroughputView;
/// Rays traced, primary then secondary, summed over every dispatch since the last clear; only
/// written with `COUNT_RAYS`, which the timed dispatches leave out (two atomics and two barriers
/// per workgroup cost them 1.4 % on an H100), as tray_racing counts in a separate build.
@group(1) @binding(1) var<storage, read_write> ray_counts: array<atomic<u32>, 2>;
/// Per pixel: primary t and secondary t (−1 for a miss, −2 where no secondary ray was traced).
@group(1) @binding(2) var<storage, read_write> distances: array<vec2<f32>>;
/// Per pixel: the primary hit, written by `primary_rays` and read by `secondary_rays`.
@group(1) @binding(3) var<storage, read_write> primary_hits: array<ThroughputHit>;

#ifdef COUNT_RAYS
var<workgroup> group_counts: array<atomic<u32>, 2>;
#endif

/// The facing normal of a primary hit, encoded; the one code that marks a miss (`NO_HIT`) is
/// moved to its neighbour, a change of 3·10⁻⁵ in the normal.
fn encode_hit_normal(n: vec3<f32>) -> u32 {
    let packed = encode_octahedral(n);
    return select(packed, NO_HIT - 1u, packed == NO_HIT);
}

fn camera_direction(pixel: vec2<u32>) -> vec3<f32> {
    let uv = (vec2<f32>(pixel) + 0.5) / vec2(f32(view.width), f32(view.height));
    return view.forward + (2.0 * uv.x - 1.0) * view.right + (1.0 - 2.0 * uv.y) * view.up;
}

/// The geometric normal of a hit, facing the incoming ray.
fn facing_normal(h: RayHit, d: vec3<f32>) -> vec3<f32> {
    let inst = instances[h.instance];
    let tri = load_triangle(inst.triangle_offset + h.triangle);
    let n = normalize(transform_normal(inst.object_from_world, cross(tri.b - tri.a, tri.c - tri.a)));
    return select(n, -n, dot(n, d) > 0.0);
}

/// The secondary ray's distance from an offset origin and a facing normal.
fn trace_secondary(origin: vec3<f32>, n: vec3<f32>, pixel_index: u32) -> f32 {
    var rng = rng_seed(pixel_index, 0u, view.seed);
    let d = orthonormalize(n) * sample_cosine_hemisphere(rand_vec2(&rng));
    let h = trace_closest(origin, d, RAY_T_FAR);
    return select(h.t, -1.0, h.instance == NO_HIT);
}

fn count_rays(local_index: u32, primary: u32, secondary: u32) {
#ifdef COUNT_RAYS
    if local_index == 0u {
        atomicStore(&group_counts[0], 0u);
        atomicStore(&group_counts[1], 0u);
    }
    workgroupBarrier();
    if primary != 0u {
        atomicAdd(&group_counts[0], primary);
    }
    if secondary != 0u {
        atomicAdd(&group_counts[1], secondary);
    }
    workgroupBarrier();
    if local_index == 0u {
        atomicAdd(&ray_counts[0], atomicLoad(&group_counts[0]));
        atomicAdd(&ray_counts[1], atomicLoad(&group_counts[1]));
    }
#endif
}

/// Both rays in one thread: tray_racing's dispatch.
@compute @workgroup_size(8, 8, 1)
fn combined_rays(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) local_index: u32) {
    let inside = id.x < view.width && id.y < view.height;
    var primary = 0u;
    var secondary = 0u;
    if inside {
        let index = id.y * view.width + id.x;
        let d = camera_direction(id.xy);
        let h = trace_closest(view.eye, d, RAY_T_FAR);
        primary = 1u;
        var out = vec2(-1.0, -2.0);
        if h.instance != NO_HIT {
            let n = facing_normal(h, d);
            out = vec2(h.t, trace_secondary(offset_ray_origin(view.eye + h.t * d, n), n, index));
            secondary = 1u;
        }
        distances[index] = out;
    }
    count_rays(local_index, primary, secondary);
}

/// Primary rays only; keeps each hit for `secondary_rays`.
@compute @workgroup_size(8, 8, 1)
fn primary_rays(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) local_index: u32) {
    let inside = id.x < view.width && id.y < view.height;
    if inside {
        let index = id.y * view.width + id.x;
        let d = camera_direction(id.xy);
        let h = trace_closest(view.eye, d, RAY_T_FAR);
        var hit: ThroughputHit;
        hit.normal = NO_HIT;
        var t = -1.0;
        if h.instance != NO_HIT {
            let n = facing_normal(h, d);
            hit.origin = offset_ray_origin(view.eye + h.t * d, n);
            hit.normal = encode_hit_normal(n);
            t = h.t;
        }
        primary_hits[index] = hit;
        distances[index].x = t;
    }
    count_rays(local_index, u32(inside), 0u);
}

/// Secondary rays from the hits `primary_rays` kept.
@compute @workgroup_size(8, 8, 1)
fn secondary_rays(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) local_index: u32) {
    var secondary = 0u;
    if id.x < view.width && id.y < view.height {
        let index = id.y * view.width + id.x;
        let hit = primary_hits[index];
        var t = -2.0;
        if hit.normal != NO_HIT {
            t = trace_secondary(hit.origin, decode_octahedral(hit.normal), index);
            secondary = 1u;
        }
        distances[index].y = t;
    }
    count_rays(local_index, 0u, secondary);
}
