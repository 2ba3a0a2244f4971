#define_import_path bevy_path_tracer::lights

#import bevy_path_tracer::scene_bindings::{INSTANCE_MATERIAL_MASK, LightTriangle, Instance, Triangle, Material, SceneInfo, PunctualLight, LIGHT_KIND_DIRECTIONAL, LIGHT_KIND_SPOT, LIGHT_KIND_RECT, lights, scene_info, instances, load_triangle, vertices, materials}
#import bevy_path_tracer::textures::{sample_texture, material_uv}
#import bevy_path_tracer::bvh::transform_point
#import bevy_render::maths::orthonormalize
#import bevy_path_tracer::maths::luminance

// Next-event estimation towards emissive triangles. Both functions give solid-angle densities,
// so that MIS can weigh them against BSDF sampling with the same measure.

struct LightSample {
    /// Unit direction from the shading point to the sampled point.
    direction: vec3<f32>,
    distance: f32,
    radiance: vec3<f32>,
    /// Solid-angle density of `direction`; 0 when nothing was sampled.
    pdf: f32,
    /// The unit normal of the sampled emissive triangle, either side; zero for lights that are
    /// not scene geometry (shadow rays need not avoid those).
    light_normal: vec3<f32>,
}

/// Density of choosing, by `sample_emissive_light`, a direction that reaches an emitter of
/// emissive factor `le` (without its texture: the table weighs triangles by the factor) at
/// distance `t` whose geometric normal makes `cos_light` with it:
/// p = (luminance(le)·A / total) · (1/A) · t² / cos = luminance(le) · t² / (total · cos).
/// The triangle's area cancels, so a hit needs no lookup into the light list.
fn emissive_light_pdf(le: vec3<f32>, t: f32, cos_light: f32) -> f32 {
    if scene_info.light_count == 0u || cos_light <= 0.0 || scene_info.total_light_power <= 0.0 {
        return 0.0;
    }
    return luminance(le) * t * t / (scene_info.total_light_power * cos_light);
}

/// Picks an emissive triangle by power through the alias table (u.xy), then a uniform point on
/// it (u.zw, with the square-root map of Osada et al., "Shape Distributions", TOG 2002).
/// Emitters radiate from both faces.
fn sample_emissive_light(p: vec3<f32>, u: vec4<f32>) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    let count = scene_info.light_count;
    if count == 0u {
        return s;
    }
    let slot = min(u32(u.x * f32(count)), count - 1u);
    var entry = lights[slot];
    if u.y >= entry.probability {
        entry = lights[entry.alias_slot];
    }
    let inst = instances[entry.instance];
    let tri = load_triangle(inst.triangle_offset + entry.triangle);
    let a = transform_point(inst.world_from_object, tri.a);
    let b = transform_point(inst.world_from_object, tri.b);
    let c = transform_point(inst.world_from_object, tri.c);
    let su = sqrt(u.z);
    let w = vec3(1.0 - su, u.w * su, su - u.w * su);
    let q = w.x * a + w.y * b + w.z * c;
    let n = cross(b - a, c - a);
    let to_light = q - p;
    let distance_squared = dot(to_light, to_light);
    let len_n = length(n);
    if distance_squared <= 0.0 || len_n <= 0.0 {
        return s;
    }
    s.distance = sqrt(distance_squared);
    s.direction = to_light / s.distance;
    let cos_light = abs(dot(n, s.direction)) / len_n;
    s.light_normal = n / len_n;
    let m = materials[inst.material & INSTANCE_MATERIAL_MASK];
    s.pdf = emissive_light_pdf(m.emissive, s.distance, cos_light);
    s.radiance = m.emissive;
    if m.emissive_texture.flags != 0u {
        let uv = w.x * vertices[inst.vertex_offset + tri.index_a].uv
            + w.y * vertices[inst.vertex_offset + tri.index_b].uv
            + w.z * vertices[inst.vertex_offset + tri.index_c].uv;
        s.radiance *= sample_texture(m.emissive_texture, material_uv(m, uv)).rgb;
    }
    return s;
}

/// 1 − √(1 − x) without the cancellation that loses small x (distant small spheres).
fn one_minus_sqrt_one_minus(x: f32) -> f32 {
    return x / (1.0 + sqrt(max(1.0 - x, 0.0)));
}

/// A direction uniformly in the cone of half-angle θ around unit `axis`, given 1 − cos θ;
/// pdf 1 / (2π (1 − cos θ)).
fn sample_cone(axis: vec3<f32>, one_minus_cos_max: f32, u: vec2<f32>) -> vec3<f32> {
    let one_minus_cos = u.x * one_minus_cos_max;
    let cos_theta = 1.0 - one_minus_cos;
    // sin² = (1 − cos)(1 + cos), exact for tiny cones.
    let sin_theta = sqrt(max(one_minus_cos * (2.0 - one_minus_cos), 0.0));
    let phi = 6.283185307179586 * u.y;
    return orthonormalize(axis) * vec3(sin_theta * cos(phi), sin_theta * sin(phi), cos_theta);
}

/// Bevy's smooth range window (`getRangeFalloff` in `bevy_pbr`'s `pbr_lighting.wgsl`), applied so
/// that lights fade out where raster fades them.
fn range_falloff(distance_squared: f32, inverse_range_squared: f32) -> f32 {
    if inverse_range_squared <= 0.0 {
        return 1.0;
    }
    let factor = distance_squared * inverse_range_squared;
    let smooth_factor = saturate(1.0 - factor * factor);
    return smooth_factor * smooth_factor;
}

/// A sample of Bevy light `light` seen from `p`. Delta lights (radius 0, no sun disc) report
/// pdf 1 and radiance that already holds the 1/d² of their irradiance, so that the estimator
/// f · cos · radiance / pdf is the same expression for every light.
fn sample_punctual_light(light: PunctualLight, p: vec3<f32>, u: vec2<f32>) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    if light.kind == LIGHT_KIND_DIRECTIONAL {
        s.distance = 3.0e38;
        if light.one_minus_cos_angular_radius > 0.0 {
            // A disc of uniform radiance L with the light's illuminance E at normal incidence:
            // E = L π sin²θ.
            let omc = light.one_minus_cos_angular_radius;
            let sin2 = omc * (2.0 - omc);
            s.direction = sample_cone(light.direction, omc, u);
            s.radiance = light.intensity / (3.141592653589793 * sin2);
            s.pdf = 1.0 / (6.283185307179586 * omc);
        } else {
            s.direction = light.direction;
            s.radiance = light.intensity;
            s.pdf = 1.0;
        }
        return s;
    }
    let to_centre = light.position - p;
    let d2 = dot(to_centre, to_centre);
    if light.kind == LIGHT_KIND_RECT {
        return sample_rect_light(light, p, d2, u);
    }
    if d2 <= 0.0 {
        return s;
    }
    let d = sqrt(d2);
    var falloff = range_falloff(d2, light.inverse_range_squared);
    if light.kind == LIGHT_KIND_SPOT {
        let cd = dot(light.direction, -to_centre / d);
        let a = saturate(cd * light.spot_scale + light.spot_offset);
        falloff *= a * a;
    }
    if falloff <= 0.0 {
        return s;
    }
    let r2 = light.radius * light.radius;
    if light.radius > 0.0 && r2 < d2 {
        // A sphere of radius r and intensity I has radiance I / (π r²); sample the cone it
        // subtends uniformly (pbrt-v4, Sphere::Sample by solid angle).
        let omc = one_minus_sqrt_one_minus(r2 / d2);
        let axis = to_centre / d;
        s.direction = sample_cone(axis, omc, u);
        let cos_theta = dot(s.direction, axis);
        s.distance = d * cos_theta - sqrt(max(r2 - d2 * (1.0 - cos_theta * cos_theta), 0.0));
        s.radiance = light.intensity * falloff / (3.141592653589793 * r2);
        s.pdf = 1.0 / (6.283185307179586 * omc);
    } else {
        // A point (or a shading point inside the sphere, where the sphere is treated as its centre).
        s.direction = to_centre / d;
        s.distance = d;
        s.radiance = light.intensity * falloff / d2;
        s.pdf = 1.0;
    }
    return s;
}

/// Where a ray o + t·d (unit d) enters the sphere of a punctual light with radius > 0, before
/// `t_max`: the light's radiance, the distance, and `sample_punctual_light`'s cone density from
/// o, for BSDF sampling's side of MIS (pdf 0: no hit). A shading point inside the sphere sees
/// no sphere, as light sampling treats it as a point there.
fn hit_sphere_light(light: PunctualLight, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    if light.radius <= 0.0 || light.kind == LIGHT_KIND_DIRECTIONAL || light.kind == LIGHT_KIND_RECT {
        return s;
    }
    let oc = o - light.position;
    let r2 = light.radius * light.radius;
    let d2 = dot(oc, oc);
    if d2 <= r2 {
        return s;
    }
    // Hearn & Baker's discriminant, r² − |oc − (oc·d) d|², exact for small, distant spheres
    // (Haines et al., "Precision Improvements for Ray/Sphere Intersection", Ray Tracing Gems ch. 7).
    let b = dot(oc, d);
    let f = oc - b * d;
    let discriminant = r2 - dot(f, f);
    if b >= 0.0 || discriminant < 0.0 {
        return s;
    }
    let t = -b - sqrt(discriminant);
    if t <= 0.0 || t >= t_max {
        return s;
    }
    var falloff = range_falloff(d2, light.inverse_range_squared);
    if light.kind == LIGHT_KIND_SPOT {
        let a = saturate(dot(light.direction, oc * inverseSqrt(d2)) * light.spot_scale + light.spot_offset);
        falloff *= a * a;
    }
    s.direction = d;
    s.distance = t;
    s.radiance = light.intensity * falloff / (3.141592653589793 * r2);
    s.pdf = 1.0 / (6.283185307179586 * one_minus_sqrt_one_minus(r2 / d2));
    return s;
}

/// Rect lights nearer than this cosine to edge-on are left out by both strategies alike, so that
/// the area-to-solid-angle density d² / (A cos) stays finite.
const RECT_MIN_COS: f32 = 1e-6;

/// A uniform point on rect light `light` seen from `p` (`d2` its squared distance to the
/// centre), as a direction with solid-angle density d² / (A cos θ_light) (pbrt-v4 §6.5.2,
/// the area-to-solid-angle change of measure). Only the emitting face, −Z in the light's frame,
/// shines.
fn sample_rect_light(light: PunctualLight, p: vec3<f32>, d2: f32, u: vec2<f32>) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    let falloff = range_falloff(d2, light.inverse_range_squared);
    let q = light.position + (2.0 * u.x - 1.0) * light.half_width + (2.0 * u.y - 1.0) * light.half_height;
    let to_light = q - p;
    let distance_squared = dot(to_light, to_light);
    if falloff <= 0.0 || distance_squared <= 0.0 {
        return s;
    }
    s.distance = sqrt(distance_squared);
    s.direction = to_light / s.distance;
    let cos_light = -dot(s.direction, light.direction);
    if cos_light <= RECT_MIN_COS {
        return s;
    }
    s.radiance = light.intensity * falloff;
    s.pdf = distance_squared / (light.area * cos_light);
    return s;
}

/// Where a ray o + t·d (unit d) meets the emitting face of rect light `light` before `t_max`:
/// its radiance, the distance, and `sample_rect_light`'s density from o (pdf 0: no hit).
fn hit_rect_light(light: PunctualLight, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    let cos_light = -dot(d, light.direction);
    if light.kind != LIGHT_KIND_RECT || cos_light <= RECT_MIN_COS {
        return s;
    }
    let oc = o - light.position;
    let t = dot(oc, light.direction) / cos_light;
    if t <= 0.0 || t >= t_max {
        return s;
    }
    // The hit's coordinates along the two edge vectors, which a transform may skew: solve the
    // 2×2 Gram system rather than project on each.
    let q = oc + t * d;
    let e1 = light.half_width;
    let e2 = light.half_height;
    let g11 = dot(e1, e1);
    let g22 = dot(e2, e2);
    let g12 = dot(e1, e2);
    let det = g11 * g22 - g12 * g12;
    let q1 = dot(q, e1);
    let q2 = dot(q, e2);
    let a = (q1 * g22 - q2 * g12) / det;
    let b = (q2 * g11 - q1 * g12) / det;
    if !(abs(a) <= 1.0 && abs(b) <= 1.0) {
        return s;
    }
    let falloff = range_falloff(dot(oc, oc), light.inverse_range_squared);
    if falloff <= 0.0 {
        return s;
    }
    s.direction = d;
    s.distance = t;
    s.radiance = light.intensity * falloff;
    s.pdf = t * t / (light.area * cos_light);
    return s;
}

/// A sphere or rect light that a BSDF ray may meet, before `t_max`.
fn hit_area_light(light: PunctualLight, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> LightSample {
    if light.kind == LIGHT_KIND_RECT {
        return hit_rect_light(light, o, d, t_max);
    }
    return hit_sphere_light(light, o, d, t_max);
}

/// Whether `light`, seen from `p`, is an area (a sphere or a rectangle) that BSDF rays can find
/// (`hit_area_light`), rather than a delta light.
fn is_area_light(light: PunctualLight, p: vec3<f32>) -> bool {
    let to_centre = light.position - p;
    let sphere = light.radius > 0.0 && dot(to_centre, to_centre) > light.radius * light.radius;
    return light.kind == LIGHT_KIND_RECT || (light.kind != LIGHT_KIND_DIRECTIONAL && sphere);
}

/// The sun disc of a directional light with an angular size, if the escaping direction `d`
/// falls inside it: its radiance and `sample_punctual_light`'s cone density.
fn hit_sun_disc(light: PunctualLight, d: vec3<f32>) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    let omc = light.one_minus_cos_angular_radius;
    if light.kind != LIGHT_KIND_DIRECTIONAL || omc <= 0.0 || 1.0 - dot(d, light.direction) > omc {
        return s;
    }
    s.direction = d;
    s.distance = 3.0e38;
    s.radiance = light.intensity / (3.141592653589793 * omc * (2.0 - omc));
    s.pdf = 1.0 / (6.283185307179586 * omc);
    return s;
}
