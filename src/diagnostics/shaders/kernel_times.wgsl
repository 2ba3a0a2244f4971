// Sums a trace pass's per-dispatch GPU timestamps by kernel, and adds the whole pass to a running
// total (`diagnostics::kernel_times`). One thread: a frame has at most a few thousand dispatches, and
// this runs only while kernel timings or the GPU time are on.

#import bevy_path_tracer::diagnostics_types::KernelTimeParams

/// Kernels `diagnostics::kernel_times::TraceKernel` names; the last one is `Untimed`.
const KERNELS: u32 = 9u;

@group(0) @binding(0) var<uniform> params: KernelTimeParams;
/// The resolved 64-bit timestamps, as (low, high) words.
@group(0) @binding(1) var<storage, read> stamps: array<vec2<u32>>;
/// The kernel of each timed dispatch, as the CPU recorded them.
@group(0) @binding(2) var<storage, read> kernels: array<u32>;
@group(0) @binding(3) var<storage, read_write> times: array<f32, KERNELS>;
/// Since the image restarted: ticks (low, high word), frames timed, 0 (`TraceTimeTotal`).
@group(0) @binding(4) var<storage, read_write> totals: array<u32, 4>;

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
    // The pass from its opening stamp to its last, in exact 64-bit ticks: an f32 total would
    // stop growing once a long render's ticks outnumber its mantissa.
    let a = stamps[0];
    let b = stamps[params.timed + params.tail];
    if b.y > a.y || (b.y == a.y && b.x >= a.x) {
        let borrow = select(0u, 1u, b.x < a.x);
        let low = b.x - a.x;
        let high = b.y - a.y - borrow;
        let sum_low = totals[0] + low;
        totals[1] += high + select(0u, 1u, sum_low < low);
        totals[0] = sum_low;
    }
    totals[2] += 1u;
}
