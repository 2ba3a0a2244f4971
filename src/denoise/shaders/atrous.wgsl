#import bevy_path_tracer::denoise::{DenoiseParams, Guide, SKY, ITERATION_FIRST, ITERATION_LAST, unpack_guide, unpack_albedo, footprint, all_finite}
#import bevy_path_tracer::maths::luminance

// One iteration of the edge-stopping à-trous wavelet filter (Dammertz et al., "Edge-Avoiding
// À-Trous Wavelet Transform for fast Global Illumination Filtering", HPG 2010), guided by
// variance as in SVGF (§4.4): a 5 × 5 B3-spline kernel whose taps lie `params.step` pixels
// apart, each weighed down by how far it lies off the centre's plane, how differently it faces,
// and how much its luminance differs relative to the centre's standard deviation. Variance is
// filtered with the squared weights. The first iteration's output is the next frame's history;
// the last one multiplies the albedo back and adds the camera ray's emission, which the
// anti-aliasing pass turns into the image shown.

@group(0) @binding(0) var<uniform> params: DenoiseParams;
@group(0) @binding(1) var filter_in: texture_2d<f32>;
@group(0) @binding(2) var guide: texture_2d<u32>;
@group(0) @binding(3) var guide_surface: texture_2d<u32>;
@group(0) @binding(4) var guide_emission: texture_2d<f32>;
@group(0) @binding(5) var filter_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(6) var history_out: texture_storage_2d<rgba32float, write>;
/// The last iteration's image, radiance, for the anti-aliasing pass (`taa.wgsl`).
@group(0) @binding(7) var composite: texture_storage_2d<rgba32float, write>;
/// This frame's first hits (`guides::GuideTextures::position`): each tap's point, exactly on
/// its surface, without reconstructing it from the camera.
@group(0) @binding(8) var guide_position: texture_2d<f32>;

/// Luminance edge-stopping: differences of this many (filtered) standard deviations weigh e⁻¹.
const SIGMA_LUMINANCE: f32 = 4.0;
/// Normal edge-stopping exponent.
const SIGMA_NORMAL: f32 = 128.0;
/// Plane edge-stopping: a tap this many footprints per pixel of offset off the plane weighs e⁻¹.
const SIGMA_PLANE: f32 = 1.0;

/// The filter's reach in pixels on a surface of perceptual roughness 1; a smoother surface's is
/// proportionally shorter (at least a pixel), so that its reflections, which change within a
/// few pixels however smooth the illumination around them, are left to the temporal
/// accumulation instead of being blurred.
const ROUGH_REACH: f32 = 64.0;

/// The B3-spline's weights at offsets 0, 1 and 2.
const KERNEL = array(3.0 / 8.0, 1.0 / 4.0, 1.0 / 16.0);

/// The centre's variance blurred over its 3 × 3 neighbours (Gaussian), for a steadier
/// luminance weight.
fn filtered_variance(pixel: vec2<i32>) -> f32 {
    let weights = array(0.25, 0.125, 0.0625);
    var sum = 0.0;
    var total = 0.0;
    for (var dy = -1; dy <= 1; dy += 1) {
        for (var dx = -1; dx <= 1; dx += 1) {
            let q = pixel + vec2(dx, dy);
            if any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
                continue;
            }
            let w = weights[abs(dx) + abs(dy)];
            sum += w * textureLoad(filter_in, q, 0).a;
            total += w;
        }
    }
    return sum / total;
}

@compute @workgroup_size(8, 8, 1)
fn denoise_atrous(@builtin(global_invocation_id) id: vec3<u32>) {
    let pixel = id.xy;
    if any(pixel >= params.size) {
        return;
    }
    let centre = textureLoad(filter_in, pixel, 0);
    let g = unpack_guide(textureLoad(guide, pixel, 0));
    var out = centre;
    let reach = max(ROUGH_REACH * g.roughness, 1.0);
    if g.object != SKY && f32(params.step) <= reach {
        let x = textureLoad(guide_position, pixel, 0).xyz;
        let scale = SIGMA_PLANE * footprint(params, g.t);
        let l = luminance(centre.rgb);
        let sigma_l = SIGMA_LUMINANCE * sqrt(max(filtered_variance(vec2<i32>(pixel)), 0.0)) + 1e-10;
        var illumination = vec3(0.0);
        var variance = 0.0;
        var sum = 0.0;
        let step = i32(params.step);
        for (var j = -2; j <= 2; j += 1) {
            for (var i = -2; i <= 2; i += 1) {
                let q = vec2<i32>(pixel) + vec2(i, j) * step;
                if any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
                    continue;
                }
                let gq = unpack_guide(textureLoad(guide, q, 0));
                if gq.object != g.object {
                    continue;
                }
                let tap = textureLoad(filter_in, q, 0);
                let xq = textureLoad(guide_position, q, 0).xyz;
                let offset = f32(step) * length(vec2(f32(i), f32(j)));
                let plane = abs(dot(g.normal, xq - x)) / (scale * max(offset, 1.0));
                let lum = abs(luminance(tap.rgb) - l) / sigma_l;
                let w_normal = pow(max(dot(g.normal, gq.normal), 0.0), SIGMA_NORMAL);
                let w = KERNEL[abs(i)] * KERNEL[abs(j)] * w_normal * exp(-plane - lum);
                illumination += w * tap.rgb;
                variance += w * w * tap.a;
                sum += w;
            }
        }
        // The centre's own weight is the kernel's, so `sum` > 0.
        out = vec4(illumination / sum, variance / (sum * sum));
    }
    textureStore(filter_out, pixel, out);
    if (params.iteration_flags & ITERATION_FIRST) != 0u {
        textureStore(history_out, pixel, vec4(out.rgb, 0.0));
    }
    if (params.iteration_flags & ITERATION_LAST) != 0u {
        let albedo = unpack_albedo(textureLoad(guide_surface, pixel, 0).z);
        let emission = textureLoad(guide_emission, pixel, 0).rgb;
        var shown = vec4(max(albedo * out.rgb, vec3(0.0)) + emission, 1.0);
        if !all_finite(shown) {
            shown = vec4(emission, 1.0);
        }
        textureStore(composite, pixel, shown);
    }
}
