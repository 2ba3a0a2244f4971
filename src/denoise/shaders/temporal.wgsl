#import bevy_path_tracer::denoise::{DenoiseParams, InstanceMotion, Guide, TILE_SIZE, SKY, unpack_guide, unpack_albedo, pixel_point, footprint, transform_affine, rotate_affine, all_finite}
#import bevy_path_tracer::types::{AccumulatedPixel, NO_HIT}
#import bevy_path_tracer::maths::{luminance, decode_octahedral, encode_octahedral}

// The temporal half of the denoiser: this frame's samples, demodulated, blended with the
// history reprojected from the previous frame (Schied et al., "Spatiotemporal Variance-Guided
// Filtering", HPG 2017, §4.1–4.2). Two entry points share it: `denoise_tiles` first measures,
// per tile of 8 × 8 pixels, how far this frame's samples are from the reprojected history (the
// temporal gradient), then `denoise_temporal` blends each pixel, dropping history in
// proportion to how much more that distance is than noise explains.

@group(0) @binding(0) var<uniform> params: DenoiseParams;
/// The view's accumulation: a header the size of one pixel, then this frame's sums.
@group(0) @binding(1) var<storage, read> accumulation: array<AccumulatedPixel>;
@group(0) @binding(2) var guide_position: texture_2d<f32>;
@group(0) @binding(3) var guide_surface: texture_2d<u32>;
@group(0) @binding(4) var guide_emission: texture_2d<f32>;
@group(0) @binding(5) var<storage, read> motion: array<InstanceMotion>;
@group(0) @binding(6) var previous_guide: texture_2d<u32>;
@group(0) @binding(7) var previous_history: texture_2d<f32>;
@group(0) @binding(8) var previous_moments: texture_2d<f32>;

#ifdef TILES
/// Per tile: this frame's demodulated luminance summed over the pixels with history, its
/// squares, the history's, and how many pixels.
@group(1) @binding(0) var tiles_out: texture_storage_2d<rgba32float, write>;
#else
@group(1) @binding(0) var tiles: texture_2d<f32>;
/// Illumination and its variance, for the spatial passes.
@group(1) @binding(1) var filter_out: texture_storage_2d<rgba32float, write>;
/// Luminance moments (mean, mean square), history length and the gradient's weight.
@group(1) @binding(2) var moments_out: texture_storage_2d<rgba32float, write>;
@group(1) @binding(3) var guide_out: texture_storage_2d<rgba32uint, write>;
#endif

/// One pixel's samples this frame, as the denoiser sees them.
struct Current {
    /// Radiance less the camera ray's emission, divided by the albedo.
    illumination: vec3<f32>,
    position: vec3<f32>,
    t: f32,
    normal: vec3<f32>,
    /// The GPU instance the camera ray hit, `NO_HIT` if it escaped.
    instance: u32,
    roughness: u32,
}

fn current(pixel: vec2<u32>) -> Current {
    let p = textureLoad(guide_position, pixel, 0);
    let s = textureLoad(guide_surface, pixel, 0);
    let emission = textureLoad(guide_emission, pixel, 0).rgb;
    let sum = accumulation[1u + pixel.y * params.size.x + pixel.x].sum.rgb;
    let radiance = sum / f32(max(params.samples, 1u));
    var c: Current;
    c.illumination = (radiance - emission) / unpack_albedo(s.z);
    if !all_finite(vec4(c.illumination, 0.0)) {
        c.illumination = vec3(0.0);
    }
    c.position = p.xyz;
    c.t = p.w;
    c.normal = decode_octahedral(s.x);
    c.instance = s.y;
    c.roughness = s.w;
    return c;
}

fn object_of(c: Current) -> u32 {
    return select(motion[c.instance].object, SKY, c.instance == NO_HIT);
}

/// The previous frame's history at this pixel's surface point: illumination, and moments with
/// the history length in `z`. `weight` is 0 where there is none (the point was hidden, off
/// screen or on another object, or there is no history).
struct History {
    illumination: vec3<f32>,
    moments: vec3<f32>,
    weight: f32,
}

/// Whether the previous frame saw, at pixel `q`, the surface a point now seen was on: the same
/// object, facing the same way, with the point on its plane.
fn same_surface(q: vec2<i32>, object: u32, facing: vec3<f32>, was: vec3<f32>, tolerance: f32) -> bool {
    if any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
        return false;
    }
    let g = unpack_guide(textureLoad(previous_guide, q, 0));
    if g.object != object || g.t < 0.0 || dot(g.normal, facing) < 0.8 {
        return false;
    }
    let there = pixel_point(params.previous_world_from_clip, params.size, vec2<u32>(q), g.t);
    return abs(dot(g.normal, there - was)) <= tolerance;
}

/// The previous frame's history where the point seen at `pixel` was: bilinear taps around it,
/// each kept only where the previous frame saw the same surface there; where none is, the
/// taps of the 3 × 3 pixels around that do (SVGF's fallback, which keeps the history of thin
/// features and of edges whose one jittered sample fell on the other side last frame).
fn reproject(c: Current, pixel: vec2<u32>) -> History {
    var h: History;
    h.weight = 0.0;
    h.illumination = vec3(0.0);
    h.moments = vec3(0.0);
    if params.history_valid == 0u || c.instance == NO_HIT {
        return h;
    }
    let m = motion[c.instance];
    // Where the pixel's centre, not its jittered sample, was: a still camera then reads its
    // history back from the same pixel, instead of resampling it a little off every frame (which
    // blurs it a little more every frame).
    let centre = pixel_point(params.world_from_clip, params.size, pixel, c.t);
    let was = transform_affine(m.previous_from_current, centre);
    let facing = normalize(rotate_affine(m.previous_from_current, c.normal));
    let clip = params.previous_clip_from_world * vec4(was, 1.0);
    if clip.w <= 0.0 {
        return h;
    }
    let ndc = clip.xy / clip.w;
    let at = vec2((ndc.x + 1.0) * 0.5, (1.0 - ndc.y) * 0.5) * vec2<f32>(params.size) - 0.5;
    let base = vec2<i32>(floor(at));
    let f = at - floor(at);
    // The previous frame's points sit on its pixel-centre rays at the distance a jittered ray
    // found: up to half a pixel off their surface, and two footprints of slack cover it.
    let tolerance = 2.0 * footprint(params, c.t) + 1e-4 * c.t;
    var sum = 0.0;
    for (var k = 0u; k < 4u; k += 1u) {
        let o = vec2(i32(k & 1u), i32(k >> 1u));
        let q = base + o;
        let w = select(1.0 - f.x, f.x, o.x == 1) * select(1.0 - f.y, f.y, o.y == 1);
        if w > 0.0 && same_surface(q, m.object, facing, was, tolerance) {
            h.illumination += w * textureLoad(previous_history, q, 0).rgb;
            h.moments += w * textureLoad(previous_moments, q, 0).xyz;
            sum += w;
        }
    }
    if sum <= 1e-3 {
        sum = 0.0;
        let nearest = vec2<i32>(round(at));
        for (var dy = -1; dy <= 1; dy += 1) {
            for (var dx = -1; dx <= 1; dx += 1) {
                let q = nearest + vec2(dx, dy);
                if same_surface(q, m.object, facing, was, tolerance) {
                    h.illumination += textureLoad(previous_history, q, 0).rgb;
                    h.moments += textureLoad(previous_moments, q, 0).xyz;
                    sum += 1.0;
                }
            }
        }
    }
    if sum > 1e-3 {
        h.illumination /= sum;
        h.moments /= sum;
        h.weight = sum;
    }
    return h;
}

/// How far above the history's mean (in its standard deviations) a sample's luminance may lie
/// before it is clamped as a firefly, and the history length from which the clamp applies.
const FIREFLY_SIGMAS: f32 = 4.0;
const FIREFLY_HISTORY: f32 = 4.0;
/// How strongly a measured change drops history: a relative change of 1 / GRADIENT_GAIN (after
/// the noise allowance) drops all of it. Above 1 because a light that went out leaves the
/// light around it, so the relative change understates the share of the history that is wrong.
const GRADIENT_GAIN: f32 = 2.0;

#ifdef TILES
var<workgroup> tile_sums: array<vec4<f32>, 64>;

/// Sums, over each tile's pixels that have history, this frame's luminance, its square and the
/// history's luminance.
@compute @workgroup_size(8, 8, 1)
fn denoise_tiles(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) local: u32, @builtin(workgroup_id) tile: vec3<u32>) {
    var s = vec4(0.0);
    if all(id.xy < params.size) {
        let c = current(id.xy);
        let h = reproject(c, id.xy);
        if h.weight > 0.0 {
            let l = luminance(c.illumination);
            s = vec4(l, l * l, luminance(h.illumination), 1.0);
        }
    }
    tile_sums[local] = s;
    workgroupBarrier();
    for (var half = 32u; half > 0u; half >>= 1u) {
        if local < half {
            tile_sums[local] += tile_sums[local + half];
        }
        workgroupBarrier();
    }
    if local == 0u {
        textureStore(tiles_out, tile.xy, tile_sums[0]);
    }
}
#else
/// How much of the history to drop at `pixel` because this frame disagrees with it: over the
/// 3 × 3 tiles around it, the difference of the means less `gradient_tolerance` standard errors,
/// relative to the brighter mean (0: keep everything, 1: drop it all). In the spirit of A-SVGF's
/// normalised temporal gradient (Schied et al. 2018), but from the tiles' means instead of
/// re-shaded samples, so the noise of each frame's own samples is allowed for statistically.
fn gradient(pixel: vec2<u32>) -> f32 {
    if params.gradient_tolerance <= 0.0 {
        return 0.0;
    }
    let tile = vec2<i32>(pixel / TILE_SIZE);
    var s = vec4(0.0);
    for (var y = -1; y <= 1; y += 1) {
        for (var x = -1; x <= 1; x += 1) {
            let t = tile + vec2(x, y);
            if all(t >= vec2(0)) && all(t < vec2<i32>(params.tiles)) {
                s += textureLoad(tiles, t, 0);
            }
        }
    }
    if s.w < 1.0 {
        return 0.0;
    }
    let mean = s.x / s.w;
    let variance = max(s.y / s.w - mean * mean, 0.0);
    let history = s.z / s.w;
    let noise = params.gradient_tolerance * sqrt(variance / s.w);
    let difference = max(abs(mean - history) - noise, 0.0);
    return saturate(GRADIENT_GAIN * difference / max(max(mean, history), 1e-20));
}

@compute @workgroup_size(8, 8, 1)
fn denoise_temporal(@builtin(global_invocation_id) id: vec3<u32>) {
    let pixel = id.xy;
    if any(pixel >= params.size) {
        return;
    }
    let c = current(pixel);
    let object = object_of(c);
    textureStore(guide_out, pixel, vec4(bitcast<u32>(c.t), encode_octahedral(c.normal), object, c.roughness));
    if c.instance == NO_HIT {
        textureStore(filter_out, pixel, vec4(0.0));
        textureStore(moments_out, pixel, vec4(0.0));
        return;
    }
    let h = reproject(c, pixel);
    var l = luminance(c.illumination);
    var illumination = c.illumination;
    var lambda = 0.0;
    if h.weight > 0.0 {
        lambda = gradient(pixel);
        // A sample far above what the pixel's history has seen is a firefly (a rare path that
        // found a small bright light): its energy would stay in the history for many frames and
        // spread in the filter. Its luminance is clamped to FIREFLY_SIGMAS deviations above the
        // history's mean, unless the gradient says the lighting itself changed.
        let sigma = sqrt(max(h.moments.y - h.moments.x * h.moments.x, 0.0));
        let bound = h.moments.x + FIREFLY_SIGMAS * sigma;
        if h.moments.z >= FIREFLY_HISTORY && lambda < 0.1 && l > bound {
            illumination *= bound / l;
            l = bound;
        }
    }
    var moments = vec3(l, l * l, 1.0);
    if h.weight > 0.0 {
        // The gradient raises this frame's weight towards 1 (A-SVGF's α' = (1 − λ) α + λ), and
        // the history's length shrinks to match, so that the frames after a change weigh their
        // own samples as a fresh history would.
        let base = 1.0 / min(h.moments.z + 1.0, params.max_history);
        let alpha = mix(base, 1.0, lambda);
        let frames = 1.0 / alpha;
        // Moments average over at least the last five frames, as SVGF's do, so that the
        // variance follows the noise of recent frames rather than of the whole history.
        let alpha_moments = max(alpha, 0.2);
        illumination = mix(h.illumination, illumination, alpha);
        moments = vec3(mix(h.moments.xy, moments.xy, alpha_moments), frames);
    }
    let variance = max(moments.y - moments.x * moments.x, 0.0);
    textureStore(filter_out, pixel, vec4(illumination, variance));
    textureStore(moments_out, pixel, vec4(moments, lambda));
}
#endif
