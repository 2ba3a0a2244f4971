#define_import_path bevy_path_tracer::guides

// What the first sample of each pixel saw at its first hit, written for the real-time denoiser
// (`view::guides`, `denoise`): compiled into the trace kernels with `GUIDES` only. Both
// schedules say which pixel the path being shaded is the first sample of (`guide_pixel`), and
// `shade_hit` writes its guides there, so they are exactly what the traced image saw.

#import bevy_path_tracer::maths::{encode_octahedral, is_finite_vec3}
#import bevy_path_tracer::types::{ShadingMaterial, NO_HIT, MAX_SAMPLE_RADIANCE}
#import bevy_path_tracer::bsdf::{fresnel_schlick, ggx_directional_albedo, ggx_energy_compensation}

@group(1) @binding(5) var guide_position: texture_storage_2d<rgba32float, write>;
@group(1) @binding(6) var guide_surface: texture_storage_2d<rgba32uint, write>;
@group(1) @binding(7) var guide_emission: texture_storage_2d<rgba32float, write>;

/// The pixel whose guides the path being shaded writes at its first hit, where `guide_wanted`:
/// the path is that pixel's first sample this frame.
var<private> guide_pixel: vec2<u32>;
var<private> guide_wanted: bool;

/// Albedo below this is written as this, so that dividing radiance by it stays finite.
const MIN_GUIDE_ALBEDO: f32 = 0.01;

/// The colour the denoiser divides a pixel's radiance by before filtering and multiplies back
/// after (demodulation): what the surface reflects and transmits in all towards `mu`, the
/// cosine of the view direction, so that the filtered illumination is free of texture and of
/// Fresnel's rise at grazing angles. Any positive colour gives the same image where the filter
/// changes nothing; one close to the surface's directional albedo keeps both out of the blur.
/// The specular part is the GGX lobe's directional albedo (the table multiple-scattering
/// compensation uses) times Schlick's Fresnel at the view angle and that compensation.
fn demodulation_albedo(m: ShadingMaterial, mu: f32) -> vec3<f32> {
    let c = saturate(mu);
    let specular = fresnel_schlick(m.normal_reflectance, c) * ggx_directional_albedo(c, m.perceptual_roughness)
        * ggx_energy_compensation(m.normal_reflectance, c, m.perceptual_roughness);
    let reflected = m.diffuse + specular * (1.0 - m.transmission);
    let transmitted = m.base_color * m.transmission + m.diffuse_transmission;
    return clamp(reflected + transmitted, vec3(MIN_GUIDE_ALBEDO), vec3(1.0));
}

/// An albedo in [0, 1] as 11-11-10 unorm bits (red low).
fn pack_albedo(a: vec3<f32>) -> u32 {
    let q = vec3<u32>(round(saturate(a) * vec3(2047.0, 2047.0, 1023.0)));
    return q.x | (q.y << 11u) | (q.z << 22u);
}

/// The emission a guide records: as the accumulation rejects samples (`add_sample` in
/// `path.wgsl`), a non-finite or absurdly bright one counts as none.
fn recorded_emission(e: vec3<f32>) -> vec3<f32> {
    return select(vec3(0.0), e, is_finite_vec3(e) && all(e <= vec3(MAX_SAMPLE_RADIANCE)));
}

/// Marks whether the path about to be shaded is the first sample of `pixel` this frame.
fn set_guide_pixel(pixel: vec2<u32>, wanted: bool) {
    guide_pixel = pixel;
    guide_wanted = wanted;
}

/// Writes the guides of a first hit at `position`, `t` along the camera ray, on `instance`,
/// facing `normal`, where the camera ray collected `emission`.
fn write_surface_guides(position: vec3<f32>, t: f32, normal: vec3<f32>, instance: u32, albedo: vec3<f32>, perceptual_roughness: f32, emission: vec3<f32>) {
    if !guide_wanted {
        return;
    }
    textureStore(guide_position, guide_pixel, vec4(position, t));
    let roughness = u32(round(saturate(perceptual_roughness) * 65535.0));
    textureStore(guide_surface, guide_pixel, vec4(encode_octahedral(normal), instance, pack_albedo(albedo), roughness));
    textureStore(guide_emission, guide_pixel, vec4(recorded_emission(emission), 0.0));
}

/// Writes the guides of a camera ray that escaped, having seen `emission`.
fn write_sky_guides(emission: vec3<f32>) {
    if !guide_wanted {
        return;
    }
    textureStore(guide_position, guide_pixel, vec4(0.0, 0.0, 0.0, -1.0));
    textureStore(guide_surface, guide_pixel, vec4(0u, NO_HIT, pack_albedo(vec3(1.0)), 0u));
    textureStore(guide_emission, guide_pixel, vec4(recorded_emission(emission), 0.0));
}
