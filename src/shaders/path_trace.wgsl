#import bevy_path_tracer::types::{View, AccumulatedPixel, NO_HIT, LIGHT_SAMPLING_MIS, LIGHT_SAMPLING_LIGHTS, LIGHT_SAMPLING_BSDF}
#import bevy_path_tracer::scene_bindings::{Material, PunctualLight, MATERIAL_UNLIT, scene_info, punctual_lights}
#import bevy_path_tracer::rng::{rng_seed, rand_f32, rand_vec2}
#import bevy_path_tracer::bvh::{RayHit, trace_ray, trace_occluded, RAY_T_FAR, RAY_CULL}
#import bevy_path_tracer::surface::{Surface, resolve_surface, offset_ray_origin}
#import bevy_path_tracer::sampling::orthonormal_basis
#import bevy_path_tracer::bsdf::{BsdfSample, BSDF_FLAG_DELTA, Lobes, material_lobes, material_eval_lobes, material_pdf_lobes, material_sample_lobes, material_is_delta}
#import bevy_path_tracer::lights::{LightSample, sample_emissive_light, emissive_light_pdf, sample_punctual_light, hit_sphere_light, hit_sun_disc, is_sphere_light}
#import bevy_path_tracer::environment::{environment, environment_radiance_from, environment_pdf, sample_environment}

@group(1) @binding(0) var<uniform> view: View;
/// The view's accumulation buffer: a 32-byte header of ray counters, then one pixel per texel.
/// `rays` is a 64-bit count (low word, high word) of every ray traced since the last reset,
/// cleared by the CPU when accumulation restarts.
struct Accumulation {
    rays: array<atomic<u32>, 8>,
    pixels: array<AccumulatedPixel>,
}

@group(1) @binding(1) var<storage, read_write> accumulation: Accumulation;

/// Rays this invocation has traced, summed per workgroup before one global atomic.
var<private> rays_traced: u32;
var<workgroup> workgroup_rays: atomic<u32>;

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

/// The MIS weight of emission that a BSDF-sampled ray found, from a light that next-event
/// estimation also samples (`light_sampled`) with solid-angle density `light_pdf`. Light that
/// light sampling cannot reach — through a delta bounce, or from a light it does not sample —
/// counts in full; with BSDF hits switched off, the rest is left to light sampling alone.
fn bsdf_hit_weight(light_sampled: bool, light_pdf: f32, bsdf_pdf: f32, bsdf_delta: bool, use_bsdf_hits: bool) -> f32 {
    if bsdf_delta || !light_sampled {
        return 1.0;
    }
    return select(0.0, power_heuristic(bsdf_pdf, light_pdf), use_bsdf_hits);
}

/// One light sample's contribution at surface `s`, or 0 if the BSDF cannot scatter towards it or
/// it is shadowed. `mis` weighs it against BSDF sampling (off for lights BSDF rays cannot hit).
fn direct_light(s: Surface, lobes: Lobes, frame: mat3x3<f32>, wo: vec3<f32>, ls: LightSample, mis: bool) -> vec3<f32> {
    let wi = ls.direction * frame;
    // The direction must leave on the same side of the real surface as of the shading normal.
    let side = dot(ls.direction, s.geometric_normal);
    if ls.pdf <= 0.0 || wi.z == 0.0 || side * wi.z <= 0.0 {
        return vec3(0.0);
    }
    let f = material_eval_lobes(s.material, lobes, wo, wi);
    if all(f <= vec3(0.0)) {
        return vec3(0.0);
    }
    let origin = offset_ray_origin(s.position, select(-s.geometric_normal, s.geometric_normal, side > 0.0));
    // Stop short of the light so the shadow ray does not hit the emitter itself. For an emissive
    // triangle, its end moves off the triangle by a few ulps along its normal, as the origin
    // does: at grazing angles a relative shortening leaves the end within rounding of the
    // triangle's plane, and the light shadowed itself (a wall beside a light hanging 0.89 mm
    // below it received 4 % of its light 10 mm from the light's edge).
    var shadow_direction = ls.direction;
    var shadow_distance = ls.distance * (1.0 - 1e-4);
    if any(ls.light_normal != vec3(0.0)) {
        let q = s.position + ls.direction * ls.distance;
        let towards = select(ls.light_normal, -ls.light_normal, dot(ls.light_normal, ls.direction) > 0.0);
        let to_end = offset_ray_origin(q, towards) - origin;
        shadow_distance = length(to_end);
        shadow_direction = to_end / max(shadow_distance, 1e-30);
    }
    rays_traced += 1u;
    if trace_occluded(origin, shadow_direction, shadow_distance) {
        return vec3(0.0);
    }
    var weight = 1.0;
    if mis {
        weight = power_heuristic(ls.pdf, material_pdf_lobes(s.material, lobes, wo, wi));
    }
    return f * abs(wi.z) * ls.radiance * (weight / ls.pdf);
}

/// One path's radiance through a random point of the `span` pixels from `pixel` on.
fn radiance_sample(pixel: vec2<f32>, span: vec2<f32>, rng: ptr<function, u32>) -> vec3<f32> {
    let ray = camera_ray(pixel, rand_vec2(rng) * span);
    var o = ray[0];
    var d = ray[1];
    var throughput = vec3(1.0);
    var radiance = vec3(0.0);
    let use_lights = view.light_sampling != LIGHT_SAMPLING_BSDF && scene_info.light_count > 0u;
    let use_environment = view.light_sampling != LIGHT_SAMPLING_BSDF && environment.total > 0.0;
    let use_bsdf_hits = view.light_sampling != LIGHT_SAMPLING_LIGHTS;
    // Sphere lights and sun discs are light-sampled unless BSDF sampling alone is asked for.
    let use_punctual_spheres = view.light_sampling != LIGHT_SAMPLING_BSDF;
    // The density with which the current ray's direction was sampled, and whether that sample
    // was a delta lobe, which light sampling cannot reach.
    var bsdf_pdf = 0.0;
    var bsdf_delta = true;
    // Beer–Lambert coefficient of the solid the ray travels through (0 outside every solid).
    var absorption = vec3(0.0);
    for (var bounce = 0u; ; bounce += 1u) {
        // One call site for both kinds of ray: the traversal is inlined once, not twice.
        rays_traced += 1u;
        let hit = trace_ray(o, d, RAY_T_FAR, select(0u, RAY_CULL, bounce == 0u));
        // Sphere lights (a PointLight or SpotLight with a radius) are not in the BVH and do not
        // occlude, as in raster; a ray that passes through one collects its radiance, weighed
        // against light sampling. The camera does not see them, as raster does not.
        if bounce > 0u {
            for (var i = 0u; i < punctual_lights.count; i += 1u) {
                let ls = hit_sphere_light(punctual_lights.lights[i], o, d, hit.t);
                if ls.pdf > 0.0 {
                    let weight = bsdf_hit_weight(use_punctual_spheres, ls.pdf, bsdf_pdf, bsdf_delta, use_bsdf_hits);
                    radiance += throughput * ls.radiance * weight;
                }
            }
        }
        if hit.instance == NO_HIT {
            // The environment, weighed against its own light sampling; Bevy's ambient light is
            // never light-sampled, so BSDF sampling carries all of it.
            // The density lookup reads the CDF textures: only where a weight needs it.
            var environment_density = 0.0;
            if use_environment && !bsdf_delta {
                environment_density = environment_pdf(d);
            }
            let weight = bsdf_hit_weight(use_environment, environment_density, bsdf_pdf, bsdf_delta, use_bsdf_hits);
            var sky = weight * environment_radiance_from(d);
            if bounce > 0u {
                sky += view.ambient;
                for (var i = 0u; i < punctual_lights.count; i += 1u) {
                    let ls = hit_sun_disc(punctual_lights.lights[i], d);
                    if ls.pdf > 0.0 {
                        sky += ls.radiance * bsdf_hit_weight(use_punctual_spheres, ls.pdf, bsdf_pdf, bsdf_delta, use_bsdf_hits);
                    }
                }
            }
            radiance += throughput * sky;
            break;
        }
#ifdef TRANSMISSION
        if any(absorption > vec3(0.0)) {
            throughput *= exp(-absorption * hit.t);
        }
#endif
        let s = resolve_surface(hit, d);
        if (s.flags & MATERIAL_UNLIT) != 0u {
            // Unlit surfaces show their base colour as raster does, so they emit it divided by
            // the exposure the resolve pass applies; they are not lights, so only BSDF rays find
            // them, and they scatter nothing.
            radiance += throughput * s.material.base_color / view.exposure;
            break;
        }
        let le = s.emission;
        if any(le > vec3(0.0)) {
            // Emission found by the camera ray or a delta bounce has no light-sampling
            // counterpart; otherwise weigh it against next-event estimation's density.
            let light_pdf = emissive_light_pdf(s.emissive_factor, hit.t, abs(dot(s.geometric_normal, d)));
            radiance += throughput * le * bsdf_hit_weight(use_lights, light_pdf, bsdf_pdf, bsdf_delta, use_bsdf_hits);
        }
        if bounce >= view.max_bounces {
            break;
        }
        let frame = orthonormal_basis(s.shading_normal);
        let wo = -d * frame;
        let lobes = material_lobes(s.material, wo);

        if !material_is_delta(s.material) {
            if use_lights {
                let ls = sample_emissive_light(s.position, vec4(rand_vec2(rng), rand_vec2(rng)));
                radiance += throughput * direct_light(s, lobes, frame, wo, ls, use_bsdf_hits);
            }
            if use_environment {
                var ls = sample_environment(rand_vec2(rng));
                ls.distance = RAY_T_FAR;
                radiance += throughput * direct_light(s, lobes, frame, wo, ls, use_bsdf_hits);
            }
            // Delta lights have only light sampling; sphere lights and sun discs, which BSDF rays
            // also find (above and at the environment), are weighed by MIS, or left to BSDF
            // sampling alone when it is asked for.
            for (var i = 0u; i < punctual_lights.count; i += 1u) {
                let light = punctual_lights.lights[i];
                let ls = sample_punctual_light(light, s.position, rand_vec2(rng));
                let sphere = is_sphere_light(light, s.position) || light.one_minus_cos_angular_radius > 0.0;
                if sphere && !use_punctual_spheres {
                    continue;
                }
                radiance += throughput * direct_light(s, lobes, frame, wo, ls, sphere && use_bsdf_hits);
            }
        }

        let bs = material_sample_lobes(s.material, lobes, wo, vec3(rand_vec2(rng), rand_f32(rng)));
        if bs.pdf <= 0.0 {
            break;
        }
        let wi = frame * bs.wi;
        // A shading normal can tilt the sampled direction to the other side of the real surface:
        // end the path there instead of leaking light through the geometry.
        let side = dot(wi, s.geometric_normal);
        if side * bs.wi.z <= 0.0 {
            break;
        }
        throughput *= bs.f * abs(bs.wi.z) / bs.pdf;
        bsdf_pdf = bs.pdf;
        bsdf_delta = (bs.flags & BSDF_FLAG_DELTA) != 0u;
#ifdef TRANSMISSION
        if side < 0.0 && s.material.thin == 0u {
            // Through the boundary of a solid: into it from the front, out of it from the back.
            absorption = select(vec3(0.0), s.absorption, s.front_face);
        }
#endif

        // Russian roulette: continue with probability tied to the throughput and reweight the
        // survivors, which keeps the estimate unbiased while cutting paths that add little.
        if view.russian_roulette_depth > 0u && bounce + 1u >= view.russian_roulette_depth {
            let survive = clamp(max(throughput.x, max(throughput.y, throughput.z)), 0.05, 1.0);
            if rand_f32(rng) >= survive {
                break;
            }
            throughput /= survive;
        }
        o = offset_ray_origin(s.position, select(-s.geometric_normal, s.geometric_normal, side > 0.0));
        d = wi;
    }
    return radiance;
}

/// Traces `view.sample_count` samples for one block of `view.pixel_size`² pixels (one pixel at
/// full quality; a coarser block while a motion preview is drawn) and adds them to every pixel
/// of the block.
@compute @workgroup_size(8, 8, 1)
fn path_trace(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    // Workgroup memory starts undefined where the pipeline does not ask for zeroing.
    if local == 0u {
        atomicStore(&workgroup_rays, 0u);
    }
    workgroupBarrier();
    let block = max(view.pixel_size, 1u);
    let corner = id.xy * block;
    // No early return: every invocation must reach the workgroup barriers.
    if corner.x < view.size.x && corner.y < view.size.y {
        trace_block(corner, block);
    }
    atomicAdd(&workgroup_rays, rays_traced);
    workgroupBarrier();
    if local == 0u {
        let n = atomicLoad(&workgroup_rays);
        let low = atomicAdd(&accumulation.rays[0], n);
        if low + n < low {
            atomicAdd(&accumulation.rays[1], 1u);
        }
    }
}

fn trace_block(corner: vec2<u32>, block: u32) {
    let pixel_index = corner.y * view.size.x + corner.x;
    // The block's samples, drawn over its whole area but clamped to the image.
    let span = vec2<f32>(min(vec2(block), view.size - corner));
    var sum = vec3(0.0);
    var sum_sq = 0.0;
    var rejected = 0.0;
    for (var i = 0u; i < view.sample_count; i += 1u) {
        var rng = rng_seed(pixel_index, view.sample_base + i, view.seed);
        var l = radiance_sample(vec2<f32>(corner), span, &rng);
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
        acc = accumulation.pixels[pixel_index];
        // Kahan summation keeps the mean of a long accumulation from drifting.
        let y = sum - acc.compensation.rgb;
        let t = acc.sum.rgb + y;
        acc.compensation = vec4((t - acc.sum.rgb) - y, acc.compensation.a + rejected);
        acc.sum = vec4(t, acc.sum.a + sum_sq);
    }
    // A preview block shows its samples on each of its pixels (a nearest-neighbour upscale);
    // previews never accumulate past one frame, so the copies are never read back as sums.
    for (var y = 0u; y < u32(span.y); y += 1u) {
        for (var x = 0u; x < u32(span.x); x += 1u) {
            accumulation.pixels[pixel_index + y * view.size.x + x] = acc;
        }
    }
}
