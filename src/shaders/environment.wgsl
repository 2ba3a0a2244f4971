#define_import_path bevy_path_tracer::environment

#import bevy_path_tracer::types::Environment
#import bevy_path_tracer::lights::LightSample
#import bevy_path_tracer::maths::luminance
#import bevy_render::maths::PI

// The view's environment and its importance-sampling tables (built by `view::environment_map`):
// radiance per equirectangular texel, a conditional CDF per row, and the marginal CDF over rows
// in the last row of `environment_cdf`.
@group(1) @binding(2) var<uniform> environment: Environment;
@group(1) @binding(3) var environment_radiance: texture_2d<f32>;
@group(1) @binding(4) var environment_cdf: texture_2d<f32>;

/// u = ½ + atan2(x, −z) / 2π, v = acos(y) / π, as `view::environment_map::direction_to_uv`.
fn env_uv(d_env: vec3<f32>) -> vec2<f32> {
    let u = fract(0.5 + atan2(d_env.x, -d_env.z) / (2.0 * PI));
    let v = acos(clamp(d_env.y, -1.0, 1.0)) / PI;
    return vec2(u, v);
}

fn env_texel(uv: vec2<f32>) -> vec2<u32> {
    return min(vec2<u32>(uv * vec2<f32>(environment.size)), environment.size - 1u);
}

fn to_env(d: vec3<f32>) -> vec3<f32> {
    return (environment.env_from_world * vec4(d, 0.0)).xyz;
}

/// Radiance arriving from world direction `d`.
fn environment_radiance_from(d: vec3<f32>) -> vec3<f32> {
    return textureLoad(environment_radiance, env_texel(env_uv(to_env(d))), 0).rgb;
}

/// Solid-angle density of `sample_environment` at a direction within `texel` at polar sine
/// `sin_theta`: P(texel) · W·H / (2π² sin θ), with P = luminance · sin θ(row centre) / total.
fn environment_texel_pdf(texel: vec2<u32>, sin_theta: f32) -> f32 {
    if sin_theta <= 0.0 {
        return 0.0;
    }
    let row_sin = sin(PI * (f32(texel.y) + 0.5) / f32(environment.size.y));
    let p = luminance(textureLoad(environment_radiance, texel, 0).rgb) * row_sin / environment.total;
    let texels = f32(environment.size.x) * f32(environment.size.y);
    return p * texels / (2.0 * PI * PI * sin_theta);
}

/// Solid-angle density with which `sample_environment` returns world direction `d`.
fn environment_pdf(d: vec3<f32>) -> f32 {
    if environment.total <= 0.0 {
        return 0.0;
    }
    let de = to_env(d);
    return environment_texel_pdf(env_texel(env_uv(de)), sqrt(max(1.0 - de.y * de.y, 0.0)));
}

/// The interval of a CDF stored without its leading 0 in row `row` (`count` entries, the last
/// 1) that holds u: the number of entries ≤ u, kept below `count`.
fn find_interval(row: u32, count: u32, u: f32) -> u32 {
    var lo = 0u;
    var hi = count;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if textureLoad(environment_cdf, vec2(mid, row), 0).r <= u {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return min(lo, count - 1u);
}

/// The CDF value before interval `i` of row `row`, and at its end.
fn cdf_bounds(row: u32, i: u32) -> vec2<f32> {
    let start = select(0.0, textureLoad(environment_cdf, vec2(max(i, 1u) - 1u, row), 0).r, i > 0u);
    return vec2(start, textureLoad(environment_cdf, vec2(i, row), 0).r);
}

/// A direction drawn with probability proportional to luminance · sin θ per texel, uniform
/// within the texel.
fn sample_environment(u: vec2<f32>) -> LightSample {
    var s: LightSample;
    s.pdf = 0.0;
    if environment.total <= 0.0 {
        return s;
    }
    let w = environment.size.x;
    let h = environment.size.y;
    let j = find_interval(h, h, u.y);
    let m = cdf_bounds(h, j);
    let dv = select(0.5, (u.y - m.x) / (m.y - m.x), m.y > m.x);
    let i = find_interval(j, w, u.x);
    let c = cdf_bounds(j, i);
    let du = select(0.5, (u.x - c.x) / (c.y - c.x), c.y > c.x);
    let uv = vec2((f32(i) + clamp(du, 0.0, 1.0)) / f32(w), (f32(j) + clamp(dv, 0.0, 1.0)) / f32(h));
    let phi = (uv.x - 0.5) * 2.0 * PI;
    let theta = uv.y * PI;
    let d_env = vec3(sin(theta) * sin(phi), cos(theta), -sin(theta) * cos(phi));
    // env_from_world is a rotation: its transpose maps back to the world.
    s.direction = normalize((vec4(d_env, 0.0) * environment.env_from_world).xyz);
    s.distance = 3.0e38;
    s.radiance = textureLoad(environment_radiance, vec2(i, j), 0).rgb;
    // The density of the texel drawn, not of the texel the direction maps back to: within a few
    // ulps of a texel edge the round trip through the rotation can land in the neighbour, and
    // beside a sun a thousand times brighter than its neighbours that one sample in a few
    // hundred, weighed by the neighbour's density, doubled the sun's light on a diffuse floor
    // (measured against Mitsuba, tests/reference.rs).
    s.pdf = environment_texel_pdf(vec2(i, j), sin(theta));
    return s;
}
