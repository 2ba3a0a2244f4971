#import bevy_path_tracer::types::{View, AccumulatedPixel}

@group(0) @binding(0) var<uniform> view: View;
@group(0) @binding(1) var<storage, read> accumulation: array<AccumulatedPixel>;

struct FullscreenVertexOutput {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

/// Writes the running mean, times the camera's exposure, into the HDR view target, where Bevy's
/// tonemapping takes over. Rejected samples count as zero radiance, so the estimate stays a mean
/// over every sample taken.
@fragment
fn resolve(in: FullscreenVertexOutput) -> @location(0) vec4<f32> {
    let p = vec2<u32>(in.position.xy) - view.origin;
    // The first element is the ray-counter header (see `path_trace.wgsl`).
    let index = 1u + p.y * view.size.x + p.x;
    let samples = f32(max(view.sample_base + view.sample_count, 1u));
    let mean = accumulation[index].sum.rgb / samples;
    return vec4(mean * view.exposure, 1.0);
}
