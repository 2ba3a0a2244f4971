#import bevy_path_tracer::denoise::{DenoiseParams, InstanceMotion, transform_affine, pixel_point, all_finite, unpack_guide}
#import bevy_path_tracer::camera::clip_ray
#import bevy_path_tracer::types::NO_HIT

// The last pass: temporal anti-aliasing of the image shown (Karis, "High Quality Temporal
// Supersampling", SIGGRAPH 2014; Salvi, "An Excursion in Temporal Supersampling", GDC 2016).
// The filter's image comes from one jittered sample per pixel, whose albedo, emission and
// object flip from frame to frame at every edge and in every texture finer than a pixel: the
// previous image shown, reprojected, is clipped to the neighbourhood of this frame's (so that
// what it holds of other surfaces cannot linger) and blended with it.

@group(0) @binding(0) var<uniform> params: DenoiseParams;
@group(0) @binding(1) var composite: texture_2d<f32>;
@group(0) @binding(2) var previous_display: texture_2d<f32>;
@group(0) @binding(3) var guide_position: texture_2d<f32>;
@group(0) @binding(4) var guide_surface: texture_2d<u32>;
@group(0) @binding(5) var<storage, read> motion: array<InstanceMotion>;
/// This and the previous frame's denoiser guides, for the objects seen.
@group(0) @binding(6) var guide: texture_2d<u32>;
@group(0) @binding(7) var previous_guide: texture_2d<u32>;
@group(0) @binding(8) var display: texture_storage_2d<rgba32float, write>;

/// Weight of this frame in the blend (about ten frames of history).
const BLEND: f32 = 0.1;
/// Half-width of the clipping box, in standard deviations of the neighbourhood.
const CLIP_SIGMAS: f32 = 1.25;

fn to_ycocg(c: vec3<f32>) -> vec3<f32> {
    return vec3(
        0.25 * c.r + 0.5 * c.g + 0.25 * c.b,
        0.5 * c.r - 0.5 * c.b,
        -0.25 * c.r + 0.5 * c.g - 0.25 * c.b,
    );
}

fn from_ycocg(c: vec3<f32>) -> vec3<f32> {
    return vec3(c.x + c.y - c.z, c.x + c.z, c.x - c.y - c.z);
}

/// Where this pixel's first hit was on the previous frame's screen, in pixels; negative where
/// it was behind the camera.
fn previous_pixel(pixel: vec2<u32>) -> vec2<f32> {
    let s = textureLoad(guide_surface, pixel, 0);
    var clip: vec4<f32>;
    if s.y == NO_HIT {
        // The sky moves with the camera's rotation alone: a point at infinity.
        let ray = clip_ray(params.world_from_clip, params.size, vec2<f32>(pixel) + 0.5);
        clip = params.previous_clip_from_world * vec4(ray[1], 0.0);
    } else {
        // The pixel's centre at the sample's distance, as the temporal pass reprojects.
        let t = textureLoad(guide_position, pixel, 0).w;
        let centre = pixel_point(params.world_from_clip, params.size, pixel, t);
        let was = transform_affine(motion[s.y].previous_from_current, centre);
        clip = params.previous_clip_from_world * vec4(was, 1.0);
    }
    if clip.w <= 0.0 {
        return vec2(-1.0);
    }
    let ndc = clip.xy / clip.w;
    return vec2((ndc.x + 1.0) * 0.5, (1.0 - ndc.y) * 0.5) * vec2<f32>(params.size);
}

/// Whether the previous frame saw `object` at or next to `at` (pixels). Where it did not, the
/// previous image there shows something this pixel's surface was behind or beside (a surface
/// the camera's move uncovered, or sky next to a silhouette): the clipping box of an edge's
/// neighbourhood spans both sides and would keep it, so the history is dropped instead.
fn saw_object(at: vec2<f32>, object: u32) -> bool {
    let nearest = vec2<i32>(floor(at));
    for (var dy = -1; dy <= 1; dy += 1) {
        for (var dx = -1; dx <= 1; dx += 1) {
            let q = nearest + vec2(dx, dy);
            if all(q >= vec2(0)) && all(q < vec2<i32>(params.size))
                && unpack_guide(textureLoad(previous_guide, q, 0)).object == object {
                return true;
            }
        }
    }
    return false;
}

/// The previous image, bilinearly, at `at` (pixels); `w` is 0 off screen.
fn previous_at(at: vec2<f32>) -> vec4<f32> {
    let f = at - 0.5;
    let base = vec2<i32>(floor(f));
    let w = f - floor(f);
    var sum = vec4(0.0);
    for (var k = 0u; k < 4u; k += 1u) {
        let o = vec2(i32(k & 1u), i32(k >> 1u));
        let q = base + o;
        if any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
            continue;
        }
        let weight = select(1.0 - w.x, w.x, o.x == 1) * select(1.0 - w.y, w.y, o.y == 1);
        sum += weight * vec4(textureLoad(previous_display, q, 0).rgb, 1.0);
    }
    return sum;
}

@compute @workgroup_size(8, 8, 1)
fn denoise_taa(@builtin(global_invocation_id) id: vec3<u32>) {
    let pixel = id.xy;
    if any(pixel >= params.size) {
        return;
    }
    let current = textureLoad(composite, pixel, 0).rgb;
    var shown = current;
    let at = previous_pixel(pixel);
    let history = previous_at(at);
    let object = unpack_guide(textureLoad(guide, pixel, 0)).object;
    if params.history_valid != 0u && history.w > 0.5 && saw_object(at, object) {
        var m1 = vec3(0.0);
        var m2 = vec3(0.0);
        var n = 0.0;
        for (var dy = -1; dy <= 1; dy += 1) {
            for (var dx = -1; dx <= 1; dx += 1) {
                let q = vec2<i32>(pixel) + vec2(dx, dy);
                if any(q < vec2(0)) || any(q >= vec2<i32>(params.size)) {
                    continue;
                }
                let c = to_ycocg(textureLoad(composite, q, 0).rgb);
                m1 += c;
                m2 += c * c;
                n += 1.0;
            }
        }
        let mean = m1 / n;
        let sigma = sqrt(max(m2 / n - mean * mean, vec3(0.0)));
        let h = clamp(to_ycocg(history.rgb / history.w), mean - CLIP_SIGMAS * sigma, mean + CLIP_SIGMAS * sigma);
        shown = mix(from_ycocg(h), current, BLEND);
    }
    var out = vec4(max(shown, vec3(0.0)), 1.0);
    if !all_finite(out) {
        out = vec4(max(current, vec3(0.0)), 1.0);
    }
    textureStore(display, pixel, out);
}
