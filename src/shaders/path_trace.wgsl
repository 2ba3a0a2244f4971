#import bevy_path_tracer::types::{View, AccumulatedPixel, NO_HIT}
#import bevy_path_tracer::scene_bindings::Material
#import bevy_path_tracer::rng::{rng_seed, rand_vec2}
#import bevy_path_tracer::bvh::{RayHit, trace_closest, RAY_T_FAR}
#import bevy_path_tracer::surface::{Surface, resolve_surface, offset_ray_origin}
#import bevy_path_tracer::sampling::orthonormal_basis
#import bevy_path_tracer::bsdf::{BsdfSample, lambert_sample}

@group(1) @binding(0) var<uniform> view: View;
@group(1) @binding(1) var<storage, read_write> accumulation: array<AccumulatedPixel>;

/// WGSL gives no guarantee that `x != x` survives optimisation, so test the exponent bits.
fn is_finite_vec3(v: vec3<f32>) -> bool {
    let bits = bitcast<vec3<u32>>(v) & vec3(0x7fffffffu);
    return all(bits < vec3(0x7f800000u));
}

fn luminance(c: vec3<f32>) -> f32 {
    return dot(c, vec3(0.2126, 0.7152, 0.0722));
}

/// The primary ray through a jittered point of pixel `pixel`: two points on the ray are taken
/// from the inverse projection, so any projection Bevy rasterises (perspective, orthographic,
/// custom) is traced the same way.
fn camera_ray(pixel: vec2<f32>, jitter: vec2<f32>) -> array<vec3<f32>, 2> {
    let ndc = vec2(
        (pixel.x + jitter.x) / f32(view.size.x) * 2.0 - 1.0,
        1.0 - (pixel.y + jitter.y) / f32(view.size.y) * 2.0,
    );
    // Bevy uses reverse z: clip z = 1 is the near plane. z = 0.5 is finite for every projection.
    let near = view.world_from_clip * vec4(ndc, 1.0, 1.0);
    let mid = view.world_from_clip * vec4(ndc, 0.5, 1.0);
    let o = near.xyz / near.w;
    let d = normalize(mid.xyz / mid.w - o);
    return array(o, d);
}

fn radiance_sample(pixel: vec2<f32>, rng: ptr<function, u32>) -> vec3<f32> {
    let ray = camera_ray(pixel, rand_vec2(rng));
    var o = ray[0];
    var d = ray[1];
    var throughput = vec3(1.0);
    var radiance = vec3(0.0);
    for (var bounce = 0u; ; bounce += 1u) {
        let hit = trace_closest(o, d, RAY_T_FAR);
        if hit.instance == NO_HIT {
            radiance += throughput * view.background;
            break;
        }
        let s = resolve_surface(hit, d);
        radiance += throughput * s.material.emissive.rgb;
        if bounce >= view.max_bounces {
            break;
        }
        let frame = orthonormal_basis(s.shading_normal);
        let wo = -d * frame;
        let bs = lambert_sample(s.material.base_color.rgb, wo, rand_vec2(rng));
        if bs.pdf <= 0.0 {
            break;
        }
        let wi = frame * bs.wi;
        // A shading normal can tilt the sampled direction below the real surface: end the path
        // there instead of leaking light through the geometry.
        if dot(wi, s.geometric_normal) <= 0.0 {
            break;
        }
        throughput *= bs.f * abs(bs.wi.z) / bs.pdf;
        o = offset_ray_origin(s.position, s.geometric_normal);
        d = wi;
    }
    return radiance;
}

@compute @workgroup_size(8, 8, 1)
fn path_trace(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let pixel_index = id.y * view.size.x + id.x;
    var sum = vec3(0.0);
    var sum_sq = 0.0;
    var rejected = 0.0;
    for (var i = 0u; i < view.sample_count; i += 1u) {
        var rng = rng_seed(pixel_index, view.sample_base + i, view.seed);
        let l = radiance_sample(vec2<f32>(id.xy), &rng);
        if is_finite_vec3(l) {
            sum += l;
            let y = luminance(l);
            sum_sq += y * y;
        } else {
            rejected += 1.0;
        }
    }

    var acc: AccumulatedPixel;
    if view.sample_base == 0u {
        acc.sum = vec4(sum, sum_sq);
        acc.compensation = vec4(0.0, 0.0, 0.0, rejected);
    } else {
        acc = accumulation[pixel_index];
        // Kahan summation keeps the mean of a long accumulation from drifting.
        let y = sum - acc.compensation.rgb;
        let t = acc.sum.rgb + y;
        acc.compensation = vec4((t - acc.sum.rgb) - y, acc.compensation.a + rejected);
        acc.sum = vec4(t, acc.sum.a + sum_sq);
    }
    accumulation[pixel_index] = acc;
}
