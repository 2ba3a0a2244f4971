#import bevy_path_tracer::types::{View, AccumulatedPixel}

@group(0) @binding(0) var<uniform> view: View;

#ifdef DISPLAY_TEXTURE
/// The denoised image of a real-time view, radiance before exposure (`denoise`).
@group(0) @binding(1) var display: texture_2d<f32>;

fn resolved(p: vec2<u32>) -> vec4<f32> {
    return vec4(textureLoad(display, p, 0).rgb * view.exposure, 1.0);
}
#else
@group(0) @binding(1) var<storage, read> accumulation: array<AccumulatedPixel>;

/// The running sum of the pixel at `p` (relative to the view's origin); the first element of
/// the buffer is the ray-counter header (see `path_trace.wgsl`).
fn pixel_sum(p: vec2<u32>) -> vec3<f32> {
    return accumulation[1u + p.y * view.size.x + p.x].sum.rgb;
}

/// The running mean at `p` (relative to the view's origin), times the camera's exposure: what
/// the HDR view target receives, where Bevy's tonemapping takes over. Rejected samples count as
/// zero radiance, so the estimate stays a mean over every sample taken. A motion preview, one
/// sample per block of `pixel_size`² pixels, is shown interpolated bilinearly between the
/// blocks' centres rather than as blocks.
fn resolved(p: vec2<u32>) -> vec4<f32> {
    let samples = f32(max(view.sample_base + view.sample_count, 1u));
    var sum = pixel_sum(p);
    let block = view.pixel_size;
    if block > 1u {
        // Every pixel of a block holds the block's sum: read one per block.
        let blocks = (view.size + block - 1u) / block;
        let f = max((vec2<f32>(p) + 0.5) / f32(block) - 0.5, vec2(0.0));
        let b0 = min(vec2<u32>(f), blocks - 1u);
        let b1 = min(b0 + 1u, blocks - 1u);
        let w = f - floor(f);
        let top = mix(pixel_sum(b0 * block), pixel_sum(vec2(b1.x, b0.y) * block), w.x);
        let bottom = mix(pixel_sum(vec2(b0.x, b1.y) * block), pixel_sum(b1 * block), w.x);
        sum = mix(top, bottom, w.y);
    }
    return vec4(sum / samples * view.exposure, 1.0);
}
#endif

#ifdef RESOLVE_TO_STORAGE
/// The view target, written as a storage texture. A compute pass runs at the GPU's full rate,
/// where a fragment pass goes through its raster hardware, of which a compute-oriented GPU has
/// little: on an H100, Bevy's 1080p tonemapping pass takes 0.65 ms
/// (docs/BENCHMARKS.md#cpu-time-per-frame-of-a-static-scene).
@group(1) @binding(0) var view_target: texture_storage_2d<rgba16float, write>;

@compute @workgroup_size(8, 8, 1)
fn resolve_to_storage(@builtin(global_invocation_id) id: vec3<u32>) {
    if any(id.xy >= view.size) {
        return;
    }
    textureStore(view_target, view.origin + id.xy, resolved(id.xy));
}
#else
struct FullscreenVertexOutput {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

/// [`resolved`] drawn over the view's viewport, for targets without storage usage.
@fragment
fn resolve(in: FullscreenVertexOutput) -> @location(0) vec4<f32> {
    return resolved(vec2<u32>(in.position.xy) - view.origin);
}
#endif
