#define_import_path bevy_path_tracer::rng

// PCG-RXS-M-XS 32-bit, from Jarzynski & Olano, "Hash Functions for GPU Rendering", JCGT 2020:
// a small-state generator whose output passes the tests that matter for Monte Carlo integration.

fn pcg_hash(x: u32) -> u32 {
    let state = x * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

/// A generator seeded from a pixel, a sample index and a per-frame seed, so that every sample of
/// every pixel draws an independent stream, reproducibly.
fn rng_seed(pixel_index: u32, sample_index: u32, seed: u32) -> u32 {
    return pcg_hash(pixel_index ^ pcg_hash(sample_index ^ pcg_hash(seed)));
}

fn rand_u32(state: ptr<function, u32>) -> u32 {
    let old = *state;
    *state = old * 747796405u + 2891336453u;
    let word = ((old >> ((old >> 28u) + 4u)) ^ old) * 277803737u;
    return (word >> 22u) ^ word;
}

/// Uniform in [0, 1): the top 24 bits, so every value is exactly representable and 1 never occurs.
fn rand_f32(state: ptr<function, u32>) -> f32 {
    return f32(rand_u32(state) >> 8u) * (1.0 / 16777216.0);
}

fn rand_vec2(state: ptr<function, u32>) -> vec2<f32> {
    let x = rand_f32(state);
    let y = rand_f32(state);
    return vec2(x, y);
}
