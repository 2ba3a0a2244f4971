// Sums a trace pass's per-dispatch GPU timestamps by kernel (`trace::kernel_times`). One thread:
// a frame has at most a few thousand dispatches, and this runs only while kernel timings are on.

#import bevy_path_tracer::types::KernelTimeParams

/// Kernels `trace::kernel_times::TraceKernel` names; the last one is `Untimed`.
const KERNELS: u32 = 9u;

@group(0) @binding(0) var<uniform> params: KernelTimeParams;
/// The resolved 64-bit timestamps, as (low, high) words.
@group(0) @binding(1) var<storage, read> stamps: array<vec2<u32>>;
/// The kernel of each timed dispatch, as the CPU recorded them.
@group(0) @binding(2) var<storage, read> kernels: array<u32>;
@group(0) @binding(3) var<storage, read_write> times: array<f32, KERNELS>;

/// Ticks from `a` to `b`; 0 if a driver reports them out of order.
fn ticks(a: vec2<u32>, b: vec2<u32>) -> f32 {
    if b.y < a.y || (b.y == a.y && b.x < a.x) {
        return 0.0;
    }
    let borrow = select(0u, 1u, b.x < a.x);
    return f32(b.y - a.y - borrow) * 4294967296.0 + f32(b.x - a.x);
}

@compute @workgroup_size(1, 1, 1)
fn sum_kernel_times() {
    var sums: array<f32, KERNELS>;
    for (var i = 0u; i < params.timed; i += 1u) {
        sums[min(kernels[i], KERNELS - 1u)] += ticks(stamps[i], stamps[i + 1u]);
    }
    if params.tail != 0u {
        sums[KERNELS - 1u] += ticks(stamps[params.timed], stamps[params.timed + 1u]);
    }
    for (var k = 0u; k < KERNELS; k += 1u) {
        times[k] = sums[k] * params.period_ms;
    }
}
