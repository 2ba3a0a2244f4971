#import bevy_path_tracer::diagnostics_types::{CastRay, CastHit}
#import bevy_path_tracer::types::NO_HIT
#import bevy_path_tracer::bvh::{RayHit, trace_closest}

@group(1) @binding(0) var<storage, read> rays: array<CastRay>;
@group(1) @binding(1) var<storage, read_write> hits: array<CastHit>;

/// Closest hit for a batch of rays: the traversal the path tracer uses, exposed for queries and
/// for testing it against a CPU reference.
@compute @workgroup_size(64, 1, 1)
fn cast_rays(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    // Large batches spread over y, since a dispatch has at most 65535 groups a dimension.
    let index = id.x + id.y * groups.x * 64u;
    if index >= arrayLength(&rays) {
        return;
    }
    let ray = rays[index];
    let h = trace_closest(ray.origin, ray.direction, ray.t_max);
    var out: CastHit;
    out.t = select(h.t, -1.0, h.instance == NO_HIT);
    out.instance = h.instance;
    out.triangle = h.triangle;
    out.barycentrics = h.barycentrics;
    hits[index] = out;
}
