#import bevy_path_tracer::denoise::{DenoiseParams, Guide, SKY, unpack_guide, footprint}
#import bevy_path_tracer::maths::luminance

// Two passes between the temporal and the spatial filter, over the illumination and its
// variance. `denoise_fireflies` clamps each pixel's luminance into the range of its eight
// neighbours on the same surface, so that a lone sample far brighter than everything around it
// (a rare path to a small bright light, before any history has diluted it) is not spread into
// a blob by what follows (the anti-firefly filter of NVIDIA's ReLAX), where the pixel's history
// is short. `denoise_variance` then
// estimates the variance where the history is too short to hold it (SVGF §4.3): pixels with
// fewer than four frames take the moments from their 7 × 7 neighbours on the same surface, and
// the neighbours' mean illumination too; the others pass through.

@group(0) @binding(0) var<uniform> params: DenoiseParams;
@group(0) @binding(1) var filter_in: texture_2d<f32>;
@group(0) @binding(2) var moments: texture_2d<f32>;
@group(0) @binding(3) var guide: texture_2d<u32>;
@group(0) @binding(4) var filter_out: texture_storage_2d<rgba32float, write>;
/// This frame's first hits: each neighbour's point on its surface.
@group(0) @binding(5) var guide_position: texture_2d<f32>;

/// History length below which the spatial estimate replaces the temporal one.
const SHORT_HISTORY: f32 = 4.0;

@compute @workgroup_size(8, 8, 1)
fn denoise_fireflies(@builtin(global_invocation_id) id: vec3<u32>) {
    let pixel = id.xy;
    if any(pixel >= params.size) {
        return;
    }
    var centre = textureLoad(filter_in, pixel, 0);
    let g = unpack_guide(textureLoad(guide, pixel, 0));
    // Only young pixels: a history has diluted its fireflies already, and clamping what feeds
    // the next frame's history would darken it a little more every frame.
    if g.object != SKY && textureLoad(moments, pixel, 0).z < SHORT_HISTORY {
        var brightest = -1.0;
        for (var dy = -1; dy <= 1; dy += 1) {
            for (var dx = -1; dx <= 1; dx += 1) {
                let q = vec2<i32>(pixel) + vec2(dx, dy);
                if (dx == 0 && dy == 0) || any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
                    continue;
                }
                if unpack_guide(textureLoad(guide, q, 0)).object == g.object {
                    brightest = max(brightest, luminance(textureLoad(filter_in, q, 0).rgb));
                }
            }
        }
        let l = luminance(centre.rgb);
        if brightest >= 0.0 && l > brightest {
            centre = vec4(centre.rgb * (brightest / l), centre.a);
        }
    }
    textureStore(filter_out, pixel, centre);
}

@compute @workgroup_size(8, 8, 1)
fn denoise_variance(@builtin(global_invocation_id) id: vec3<u32>) {
    let pixel = id.xy;
    if any(pixel >= params.size) {
        return;
    }
    let centre = textureLoad(filter_in, pixel, 0);
    let frames = textureLoad(moments, pixel, 0).z;
    let g = unpack_guide(textureLoad(guide, pixel, 0));
    if frames >= SHORT_HISTORY || g.object == SKY {
        textureStore(filter_out, pixel, centre);
        return;
    }
    let x = textureLoad(guide_position, pixel, 0).xyz;
    let scale = footprint(params, g.t);
    var illumination = vec3(0.0);
    var m = vec2(0.0);
    var sum = 0.0;
    for (var dy = -3; dy <= 3; dy += 1) {
        for (var dx = -3; dx <= 3; dx += 1) {
            let q = vec2<i32>(pixel) + vec2(dx, dy);
            if any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
                continue;
            }
            let gq = unpack_guide(textureLoad(guide, q, 0));
            if gq.object != g.object {
                continue;
            }
            let xq = textureLoad(guide_position, q, 0).xyz;
            let offset = length(vec2(f32(dx), f32(dy)));
            let w_plane = exp(-abs(dot(g.normal, xq - x)) / (scale * max(offset, 1.0)));
            let w_normal = pow(max(dot(g.normal, gq.normal), 0.0), 128.0);
            let w = w_plane * w_normal;
            illumination += w * textureLoad(filter_in, q, 0).rgb;
            m += w * textureLoad(moments, q, 0).xy;
            sum += w;
        }
    }
    // The centre always counts (weight 1), so `sum` ≥ 1.
    illumination /= sum;
    m /= sum;
    // Few frames: the estimate is rough, and a larger variance lets the filter blur more
    // (SVGF's boost of young pixels' variance).
    let variance = max(m.y - m.x * m.x, 0.0) * (SHORT_HISTORY / max(frames, 1.0));
    textureStore(filter_out, pixel, vec4(illumination, variance));
}
