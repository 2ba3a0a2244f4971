#define_import_path bevy_path_tracer::path

// One path's life, shared by both trace schedules (`TraceSchedule`): the
// megakernel (`path_trace.wgsl`) calls `path_step` in a loop, one thread per path; the wavefront
// schedule (`wavefront.wgsl`) traces each ray in a kernel of its own and calls `shade_hit` in
// between, so traversal runs apart from shading. With `WAVEFRONT` defined, `shade_hit` queues
// its shadow rays in `shadow_rays` instead of tracing them.

#import bevy_path_tracer::types::{View, AccumulatedPixel, NO_HIT, MAX_SAMPLE_RADIANCE, LIGHT_SAMPLING_MIS, LIGHT_SAMPLING_LIGHTS, LIGHT_SAMPLING_BSDF}
#import bevy_path_tracer::scene_bindings::{Material, PunctualLight, MATERIAL_UNLIT, scene_info, punctual_lights}
#import bevy_path_tracer::rng::{rng_seed, rand_f32, rand_vec2}
#import bevy_path_tracer::camera::clip_ray
#import bevy_path_tracer::bvh::{RayHit, trace_ray, trace_occluded, RAY_T_FAR, RAY_CULL}
#import bevy_path_tracer::surface::{Surface, resolve_surface, offset_ray_origin}
#import bevy_render::maths::orthonormalize
#import bevy_path_tracer::maths::{luminance, is_finite_vec3}
#import bevy_path_tracer::bsdf::{BsdfSample, BSDF_FLAG_DELTA, Lobes, material_lobes, material_eval_lobes, material_pdf_lobes, material_sample_lobes, material_is_delta}
#import bevy_path_tracer::lights::{LightSample, sample_emissive_light, emissive_light_pdf, sample_punctual_light, hit_area_light, hit_sun_disc, is_area_light}
#import bevy_path_tracer::environment::{environment, environment_radiance_from, environment_pdf, sample_environment}
#ifdef GUIDES
#import bevy_path_tracer::guides::{write_surface_guides, write_sky_guides, demodulation_albedo}
#endif

@group(1) @binding(0) var<uniform> view: View;
/// The view's accumulation buffer: a 32-byte header of ray counters, then one pixel per texel.
/// `rays` is a 64-bit count (low word, high word) of every ray traced since the last reset,
/// cleared by the CPU when accumulation restarts.
struct Accumulation {
    rays: array<atomic<u32>, 8>,
    pixels: array<AccumulatedPixel>,
}

@group(1) @binding(1) var<storage, read_write> accumulation: Accumulation;

/// Rays this invocation has traced, summed per workgroup before one global atomic
/// (`begin_ray_count`, `end_ray_count`).
var<private> rays_traced: u32;
var<workgroup> workgroup_rays: atomic<u32>;

/// Clears the workgroup's ray count: workgroup memory starts undefined where the pipeline does
/// not ask for zeroing. Every invocation must call it, in uniform control flow.
fn begin_ray_count(local: u32) {
    if local == 0u {
        atomicStore(&workgroup_rays, 0u);
    }
    workgroupBarrier();
}

/// Adds the workgroup's rays to the view's 64-bit total with one global atomic. Every
/// invocation must call it, in uniform control flow.
fn end_ray_count(local: u32) {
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

/// A shadow ray and what it brings if nothing blocks it: the unoccluded light-sample estimate,
/// already weighed by MIS and (where queued) by the path's throughput. 48 bytes, so queued rays
/// pack densely (`wavefront.wgsl`).
struct ShadowRay {
    origin: vec3<f32>,
    distance: f32,
    direction: vec3<f32>,
    /// Unused; keeps `contribution` 16-byte aligned in storage.
    spare: u32,
    contribution: vec3<f32>,
}

#ifdef WAVEFRONT
/// Shadow rays queued by `shade_hit`: `view.shadow_slots` per path, from slot
/// `path * shadow_slots`, as three 16-byte chunks in structure-of-arrays order
/// (`shadow_ray_chunk`): a warp's accesses to one chunk are then contiguous, full cache sectors,
/// where whole structs at a 48-byte stride split into scalar accesses that each touch a sector
/// per thread.
@group(2) @binding(3) var<storage, read_write> shadow_rays: array<vec4<u32>>;

/// Where chunk `k` of shadow-ray slot `slot` is.
fn shadow_ray_chunk(k: u32, slot: u32) -> u32 {
    return k * view.wave_paths * view.shadow_slots + slot;
}

fn store_shadow_ray(slot: u32, r: ShadowRay) {
    shadow_rays[shadow_ray_chunk(0u, slot)] = vec4(bitcast<vec3<u32>>(r.origin), bitcast<u32>(r.distance));
    shadow_rays[shadow_ray_chunk(1u, slot)] = vec4(bitcast<vec3<u32>>(r.direction), 0u);
    shadow_rays[shadow_ray_chunk(2u, slot)] = vec4(bitcast<vec3<u32>>(r.contribution), 0u);
}

fn load_shadow_ray(slot: u32) -> ShadowRay {
    let a = shadow_rays[shadow_ray_chunk(0u, slot)];
    let b = shadow_rays[shadow_ray_chunk(1u, slot)];
    let c = shadow_rays[shadow_ray_chunk(2u, slot)];
    var r: ShadowRay;
    r.origin = bitcast<vec3<f32>>(a.xyz);
    r.distance = bitcast<f32>(a.w);
    r.direction = bitcast<vec3<f32>>(b.xyz);
    r.contribution = bitcast<vec3<f32>>(c.xyz);
    return r;
}
/// The path `shade_hit` shades, and how many shadow rays it has queued for it so far.
var<private> wave_path: u32;
var<private> wave_shadow_count: u32;
#endif


/// The primary ray through a jittered point of pixel `pixel`.
fn camera_ray(pixel: vec2<f32>, jitter: vec2<f32>) -> array<vec3<f32>, 2> {
    return clip_ray(view.world_from_clip, view.size, pixel + jitter);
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

/// The shadow ray of one light sample at surface `s` and its contribution if unoccluded; the
/// contribution is 0 where the BSDF cannot scatter towards the light. `mis` weighs it against
/// BSDF sampling (off for lights BSDF rays cannot hit). Everything but the visibility is
/// evaluated here, so the shading state need not stay live across the shadow ray's traversal.
fn direct_light(s: Surface, lobes: Lobes, frame: mat3x3<f32>, wo: vec3<f32>, ls: LightSample, mis: bool) -> ShadowRay {
    var ray: ShadowRay;
    ray.contribution = vec3(0.0);
    let wi = ls.direction * frame;
    // The direction must leave on the same side of the real surface as of the shading normal.
    let side = dot(ls.direction, s.geometric_normal);
    if ls.pdf <= 0.0 || wi.z == 0.0 || side * wi.z <= 0.0 {
        return ray;
    }
    let f = material_eval_lobes(s.material, lobes, wo, wi);
    if all(f <= vec3(0.0)) {
        return ray;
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
    var weight = 1.0;
    if mis {
        weight = power_heuristic(ls.pdf, material_pdf_lobes(s.material, lobes, wo, wi));
    }
    ray.origin = origin;
    ray.direction = shadow_direction;
    ray.distance = shadow_distance;
    ray.contribution = f * abs(wi.z) * ls.radiance * (weight / ls.pdf);
    return ray;
}

/// A path in flight: its ray, what it carries and what it has gathered. Laid out for storage
/// (80 bytes), where the wavefront schedule keeps it between kernels.
struct PathState {
    o: vec3<f32>,
    /// The density with which the current ray's direction was sampled.
    bsdf_pdf: f32,
    d: vec3<f32>,
    bounce: u32,
    throughput: vec3<f32>,
    /// 1 if the current ray came from a delta lobe, which light sampling cannot reach.
    bsdf_delta: u32,
    radiance: vec3<f32>,
    /// The path's random-number state between wavefront kernels (the megakernel keeps it in a
    /// register instead).
    rng: u32,
    /// Beer–Lambert coefficient of the solid the ray travels through (0 outside every solid).
    absorption: vec3<f32>,
    /// Shadow rays queued for the path's current vertex (wavefront schedule).
    shadow_count: u32,
}

/// A new path through a random point of the `span` pixels from `pixel` on.
fn start_path(pixel: vec2<f32>, span: vec2<f32>, rng: ptr<function, u32>) -> PathState {
    let ray = camera_ray(pixel, rand_vec2(rng) * span);
    var p: PathState;
    p.o = ray[0];
    p.d = ray[1];
    p.throughput = vec3(1.0);
    p.radiance = vec3(0.0);
    p.absorption = vec3(0.0);
    p.bsdf_pdf = 0.0;
    p.bsdf_delta = 1u;
    p.bounce = 0u;
    p.rng = 0u;
    p.shadow_count = 0u;
    return p;
}

/// Traces the path's next ray and scatters at what it hits: false once the path has ended
/// (`radiance` then holds its sample).
fn path_step(p: ptr<function, PathState>, rng: ptr<function, u32>) -> bool {
    // One call site for both kinds of ray: the traversal is inlined once, not twice.
    rays_traced += 1u;
    let hit = trace_ray((*p).o, (*p).d, RAY_T_FAR, select(0u, RAY_CULL, (*p).bounce == 0u));
    return shade_hit(p, hit, rng);
}

/// Which ways of finding light this view uses (`PathTracer::light_sampling`).
struct Strategies {
    /// Emissive triangles are light-sampled.
    lights: bool,
    /// The environment is light-sampled.
    sky: bool,
    /// Emission that BSDF rays reach counts (weighed by MIS where light sampling finds it too).
    bsdf_hits: bool,
    /// Sphere and rect lights and sun discs are light-sampled, unless BSDF sampling alone is
    /// asked for.
    area_lights: bool,
}

fn strategies() -> Strategies {
    let sampled = view.light_sampling != LIGHT_SAMPLING_BSDF;
    return Strategies(
        sampled && scene_info.light_count > 0u,
        sampled && environment.total > 0.0,
        view.light_sampling != LIGHT_SAMPLING_LIGHTS,
        sampled,
    );
}

/// Scatters the path at `hit`, what its current ray found: adds the emission found there and
/// one light sample per light slot (traced here, or queued under `WAVEFRONT`), then samples the
/// next ray. False once the path has ended.
fn shade_hit(p: ptr<function, PathState>, hit: RayHit, rng: ptr<function, u32>) -> bool {
    let d = (*p).d;
    let st = strategies();
    if (*p).bounce > 0u {
        collect_area_lights(p, hit.t, st);
    }
    if hit.instance == NO_HIT {
        collect_environment(p, st);
#ifdef GUIDES
        if (*p).bounce == 0u {
            write_sky_guides((*p).radiance);
        }
#endif
        return false;
    }
#ifdef TRANSMISSION
    if any((*p).absorption > vec3(0.0)) {
        (*p).throughput *= exp(-(*p).absorption * hit.t);
    }
#endif
    let s = resolve_surface(hit, d);
    if (s.flags & MATERIAL_UNLIT) != 0u {
        // Unlit surfaces show their base colour as raster does, so they emit it divided by
        // the exposure the resolve pass applies; they are not lights, so only BSDF rays find
        // them, and they scatter nothing.
        (*p).radiance += (*p).throughput * s.material.base_color / view.exposure;
#ifdef GUIDES
        if (*p).bounce == 0u {
            write_surface_guides(s.position, hit.t, s.shading_normal, hit.instance, vec3(1.0), 1.0, (*p).radiance);
        }
#endif
        return false;
    }
    collect_emission(p, s, hit.t, st);
#ifdef GUIDES
    // The emission seen so far is the camera ray's alone: the denoiser passes it through and
    // filters the rest.
    if (*p).bounce == 0u {
        let albedo = demodulation_albedo(s.material, dot(-d, s.shading_normal));
        write_surface_guides(s.position, hit.t, s.shading_normal, hit.instance, albedo, s.material.perceptual_roughness, (*p).radiance);
    }
#endif
    if (*p).bounce >= view.max_bounces {
        return false;
    }
    let frame = orthonormalize(s.shading_normal);
    let wo = -d * frame;
    let lobes = material_lobes(s.material, wo);
    if !material_is_delta(s.material) {
        sample_direct_light(p, s, lobes, frame, wo, rng, st);
    }
    return scatter(p, s, lobes, frame, wo, rng);
}

/// Sphere lights (a PointLight or SpotLight with a radius) and rect lights are not in the BVH
/// and do not occlude, as in raster; a ray that meets one before `t` collects its radiance,
/// weighed against light sampling. The camera does not see them, as raster does not.
fn collect_area_lights(p: ptr<function, PathState>, t: f32, st: Strategies) {
    let bsdf_delta = (*p).bsdf_delta != 0u;
    for (var i = 0u; i < punctual_lights.count; i += 1u) {
        let ls = hit_area_light(punctual_lights.lights[i], (*p).o, (*p).d, t);
        if ls.pdf > 0.0 {
            let weight = bsdf_hit_weight(st.area_lights, ls.pdf, (*p).bsdf_pdf, bsdf_delta, st.bsdf_hits);
            (*p).radiance += (*p).throughput * ls.radiance * weight;
        }
    }
}

/// What an escaping ray sees: the environment, weighed against its own light sampling, and
/// past the camera ray Bevy's ambient light (never light-sampled, so BSDF sampling carries all
/// of it) and sun discs.
fn collect_environment(p: ptr<function, PathState>, st: Strategies) {
    let d = (*p).d;
    let bsdf_delta = (*p).bsdf_delta != 0u;
    // The density lookup reads the CDF textures: only where a weight needs it.
    var environment_density = 0.0;
    if st.sky && !bsdf_delta {
        environment_density = environment_pdf(d);
    }
    let weight = bsdf_hit_weight(st.sky, environment_density, (*p).bsdf_pdf, bsdf_delta, st.bsdf_hits);
    var sky = weight * environment_radiance_from(d);
    if (*p).bounce > 0u {
        sky += view.ambient;
        for (var i = 0u; i < punctual_lights.count; i += 1u) {
            let ls = hit_sun_disc(punctual_lights.lights[i], d);
            if ls.pdf > 0.0 {
                sky += ls.radiance * bsdf_hit_weight(st.area_lights, ls.pdf, (*p).bsdf_pdf, bsdf_delta, st.bsdf_hits);
            }
        }
    }
    (*p).radiance += (*p).throughput * sky;
}

/// Emission at the hit `t` along the ray. Emission found by the camera ray or a delta bounce
/// has no light-sampling counterpart; otherwise it is weighed against next-event estimation's
/// density.
fn collect_emission(p: ptr<function, PathState>, s: Surface, t: f32, st: Strategies) {
    let le = s.emission;
    if any(le > vec3(0.0)) {
        let light_pdf = emissive_light_pdf(s.emissive_factor, t, abs(dot(s.geometric_normal, (*p).d)));
        let weight = bsdf_hit_weight(st.lights, light_pdf, (*p).bsdf_pdf, (*p).bsdf_delta != 0u, st.bsdf_hits);
        (*p).radiance += (*p).throughput * le * weight;
    }
}

/// One light sample per strategy: emissive triangles (slot 0), the environment (slot 1), then
/// each punctual light. Delta lights have only light sampling; sphere and rect lights and sun
/// discs, which BSDF rays also find, are weighed by MIS, or left to BSDF sampling alone when it
/// is asked for. One call site, so the shadow ray's traversal is compiled once, not once per
/// kind of light.
fn sample_direct_light(p: ptr<function, PathState>, s: Surface, lobes: Lobes, frame: mat3x3<f32>, wo: vec3<f32>, rng: ptr<function, u32>, st: Strategies) {
    for (var k = 0u; k < 2u + punctual_lights.count; k += 1u) {
        var ls: LightSample;
        var mis = st.bsdf_hits;
        if k == 0u {
            if !st.lights {
                continue;
            }
            ls = sample_emissive_light(s.position, vec4(rand_vec2(rng), rand_vec2(rng)));
        } else if k == 1u {
            if !st.sky {
                continue;
            }
            ls = sample_environment(rand_vec2(rng));
            ls.distance = RAY_T_FAR;
        } else {
            let light = punctual_lights.lights[k - 2u];
            ls = sample_punctual_light(light, s.position, rand_vec2(rng));
            let area = is_area_light(light, s.position) || light.one_minus_cos_angular_radius > 0.0;
            if area && !st.area_lights {
                continue;
            }
            mis = area && st.bsdf_hits;
        }
        let shadow = direct_light(s, lobes, frame, wo, ls, mis);
        if any(shadow.contribution != vec3(0.0)) {
#ifdef WAVEFRONT
            if wave_shadow_count < view.shadow_slots {
                var queued = shadow;
                queued.contribution = (*p).throughput * shadow.contribution;
                store_shadow_ray(wave_path * view.shadow_slots + wave_shadow_count, queued);
                wave_shadow_count += 1u;
            }
#else
            rays_traced += 1u;
            if !trace_occluded(shadow.origin, shadow.direction, shadow.distance) {
                (*p).radiance += (*p).throughput * shadow.contribution;
            }
#endif
        }
    }
}

/// Samples the BSDF for the path's next ray: false where the path ends (no sample, a direction
/// under the real surface, or Russian roulette).
fn scatter(p: ptr<function, PathState>, s: Surface, lobes: Lobes, frame: mat3x3<f32>, wo: vec3<f32>, rng: ptr<function, u32>) -> bool {
    let bs = material_sample_lobes(s.material, lobes, wo, vec3(rand_vec2(rng), rand_f32(rng)));
    if bs.pdf <= 0.0 {
        return false;
    }
    let wi = frame * bs.wi;
    // A shading normal can tilt the sampled direction to the other side of the real surface:
    // end the path there instead of leaking light through the geometry.
    let side = dot(wi, s.geometric_normal);
    if side * bs.wi.z <= 0.0 {
        return false;
    }
    (*p).throughput *= bs.f * abs(bs.wi.z) / bs.pdf;
    (*p).bsdf_pdf = bs.pdf;
    (*p).bsdf_delta = select(0u, 1u, (bs.flags & BSDF_FLAG_DELTA) != 0u);
#ifdef TRANSMISSION
    if side < 0.0 && s.material.thin == 0u {
        // Through the boundary of a solid: into it from the front, out of it from the back.
        (*p).absorption = select(vec3(0.0), s.absorption, s.front_face);
    }
#endif
    let bounce = (*p).bounce;
    // Russian roulette: continue with probability tied to the throughput and reweight the
    // survivors, which keeps the estimate unbiased while cutting paths that add little.
    if view.russian_roulette_depth > 0u && bounce + 1u >= view.russian_roulette_depth {
        let survive = clamp(max((*p).throughput.x, max((*p).throughput.y, (*p).throughput.z)), 0.05, 1.0);
        if rand_f32(rng) >= survive {
            return false;
        }
        (*p).throughput /= survive;
    }
    (*p).o = offset_ray_origin(s.position, select(-s.geometric_normal, s.geometric_normal, side > 0.0));
    (*p).d = wi;
    (*p).bounce = bounce + 1u;
    return true;
}


/// Adds one finished path's radiance to a thread's share of its block's samples.
fn add_sample(radiance: vec3<f32>, share: ptr<function, vec4<f32>>, rejected: ptr<function, f32>) {
    var l = radiance;
    if view.firefly_clamp > 0.0 {
        let y = luminance(l);
        l *= select(1.0, view.firefly_clamp / y, y > view.firefly_clamp);
    }
    if is_finite_vec3(l) && all(l <= vec3(MAX_SAMPLE_RADIANCE)) {
        let y = luminance(l);
        *share += vec4(l, y * y);
    } else {
        *rejected += 1.0;
    }
}

/// Adds one dispatch's samples of a block (radiance sum, squared-luminance sum in w) to its
/// pixels' running sums; `first` starts them over (the first samples since a reset).
fn accumulate_block(corner: vec2<u32>, block: u32, samples: vec4<f32>, rejected: f32, first: bool) {
    let pixel_index = corner.y * view.size.x + corner.x;
    let span = min(vec2(block), view.size - corner);
    let sum = samples.rgb;
    let sum_sq = samples.a;
    var acc: AccumulatedPixel;
    if first {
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
    // A preview block's samples go to each of its pixels, so a readback sees a full-size image
    // (resolve interpolates between the blocks for display); previews never accumulate past
    // one frame, so the copies are never read back as sums.
    for (var y = 0u; y < span.y; y += 1u) {
        for (var x = 0u; x < span.x; x += 1u) {
            accumulation.pixels[pixel_index + y * view.size.x + x] = acc;
        }
    }
}
