#import bevy_path_tracer::types::{View, AccumulatedPixel, NO_HIT, LIGHT_SAMPLING_MIS, LIGHT_SAMPLING_LIGHTS, LIGHT_SAMPLING_BSDF}
#import bevy_path_tracer::scene_bindings::{Material, PunctualLight, scene_info, punctual_lights}
#import bevy_path_tracer::rng::{rng_seed, rand_f32, rand_vec2}
#import bevy_path_tracer::bvh::{RayHit, trace_closest, trace_occluded, RAY_T_FAR}
#import bevy_path_tracer::surface::{Surface, resolve_surface, offset_ray_origin}
#import bevy_path_tracer::sampling::orthonormal_basis
#import bevy_path_tracer::bsdf::{BsdfSample, BSDF_FLAG_DELTA, lambert_eval, lambert_pdf, lambert_sample}
#import bevy_path_tracer::lights::{LightSample, sample_emissive_light, emissive_light_pdf, sample_punctual_light}
#import bevy_path_tracer::environment::{environment, environment_radiance_from, environment_pdf, sample_environment}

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

/// Veach's power heuristic (β = 2) for the strategy of density `a` against one of density `b`.
fn power_heuristic(a: f32, b: f32) -> f32 {
    let a2 = a * a;
    let b2 = b * b;
    return select(0.0, a2 / (a2 + b2), a2 > 0.0);
}

fn radiance_sample(pixel: vec2<f32>, rng: ptr<function, u32>) -> vec3<f32> {
    let ray = camera_ray(pixel, rand_vec2(rng));
    var o = ray[0];
    var d = ray[1];
    var throughput = vec3(1.0);
    var radiance = vec3(0.0);
    let use_lights = view.light_sampling != LIGHT_SAMPLING_BSDF && scene_info.light_count > 0u;
    let use_environment = view.light_sampling != LIGHT_SAMPLING_BSDF && environment.total > 0.0;
    let use_bsdf_hits = view.light_sampling != LIGHT_SAMPLING_LIGHTS;
    // The density with which the current ray's direction was sampled, and whether that sample
    // was a delta lobe, which light sampling cannot reach.
    var bsdf_pdf = 0.0;
    var bsdf_delta = true;
    for (var bounce = 0u; ; bounce += 1u) {
        let hit = trace_closest(o, d, RAY_T_FAR);
        if hit.instance == NO_HIT {
            // The environment, weighed against its own light sampling; Bevy's ambient light is
            // never light-sampled, so BSDF sampling carries all of it.
            var weight = 1.0;
            if !bsdf_delta && use_environment {
                weight = select(0.0, power_heuristic(bsdf_pdf, environment_pdf(d)), use_bsdf_hits);
            }
            var sky = weight * environment_radiance_from(d);
            if bounce > 0u {
                sky += view.ambient;
            }
            radiance += throughput * sky;
            break;
        }
        let s = resolve_surface(hit, d);
        let le = s.material.emissive.rgb;
        if any(le > vec3(0.0)) {
            // Emission found by the camera ray or a delta bounce has no light-sampling
            // counterpart; otherwise weigh it against next-event estimation's density.
            var weight = 1.0;
            if !bsdf_delta && use_lights {
                let light_pdf = emissive_light_pdf(le, hit.t, abs(dot(s.geometric_normal, d)));
                weight = select(0.0, power_heuristic(bsdf_pdf, light_pdf), use_bsdf_hits);
            }
            radiance += throughput * le * weight;
        }
        if bounce >= view.max_bounces {
            break;
        }
        let frame = orthonormal_basis(s.shading_normal);
        let wo = -d * frame;
        let albedo = s.material.base_color.rgb;
        let origin = offset_ray_origin(s.position, s.geometric_normal);

        if use_lights {
            let u = vec4(rand_vec2(rng), rand_vec2(rng));
            let ls = sample_emissive_light(s.position, u);
            let wi = ls.direction * frame;
            if ls.pdf > 0.0 && dot(ls.direction, s.geometric_normal) > 0.0 && wi.z > 0.0 {
                let f = lambert_eval(albedo, wo, wi);
                // Stop short of the light so the shadow ray does not hit the emitter itself.
                if any(f > vec3(0.0)) && !trace_occluded(origin, ls.direction, ls.distance * (1.0 - 1e-4)) {
                    var weight = 1.0;
                    if use_bsdf_hits {
                        weight = power_heuristic(ls.pdf, lambert_pdf(wo, wi));
                    }
                    radiance += throughput * f * wi.z * ls.radiance * (weight / ls.pdf);
                }
            }
        }

        if use_environment {
            let ls = sample_environment(rand_vec2(rng));
            let wi = ls.direction * frame;
            if ls.pdf > 0.0 && dot(ls.direction, s.geometric_normal) > 0.0 && wi.z > 0.0 {
                let f = lambert_eval(albedo, wo, wi);
                if any(f > vec3(0.0)) && !trace_occluded(origin, ls.direction, RAY_T_FAR) {
                    var weight = 1.0;
                    if use_bsdf_hits {
                        weight = power_heuristic(ls.pdf, lambert_pdf(wo, wi));
                    }
                    radiance += throughput * f * wi.z * ls.radiance * (weight / ls.pdf);
                }
            }
        }

        // Bevy's lights are not in the BVH, so light sampling is their only strategy: no MIS.
        for (var i = 0u; i < punctual_lights.count; i += 1u) {
            let ls = sample_punctual_light(punctual_lights.lights[i], s.position, rand_vec2(rng));
            let wi = ls.direction * frame;
            if ls.pdf > 0.0 && dot(ls.direction, s.geometric_normal) > 0.0 && wi.z > 0.0 {
                let f = lambert_eval(albedo, wo, wi);
                if any(f > vec3(0.0)) && !trace_occluded(origin, ls.direction, ls.distance * (1.0 - 1e-4)) {
                    radiance += throughput * f * wi.z * ls.radiance / ls.pdf;
                }
            }
        }

        let bs = lambert_sample(albedo, wo, rand_vec2(rng));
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
        bsdf_pdf = bs.pdf;
        bsdf_delta = (bs.flags & BSDF_FLAG_DELTA) != 0u;

        // Russian roulette: continue with probability tied to the throughput and reweight the
        // survivors, which keeps the estimate unbiased while cutting paths that add little.
        if view.russian_roulette_depth > 0u && bounce + 1u >= view.russian_roulette_depth {
            let survive = clamp(max(throughput.x, max(throughput.y, throughput.z)), 0.05, 1.0);
            if rand_f32(rng) >= survive {
                break;
            }
            throughput /= survive;
        }
        o = origin;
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
        var l = radiance_sample(vec2<f32>(id.xy), &rng);
        if view.firefly_clamp > 0.0 {
            let y = luminance(l);
            l *= select(1.0, view.firefly_clamp / y, y > view.firefly_clamp);
        }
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
