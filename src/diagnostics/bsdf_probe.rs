//! The BSDF probe: the lobes of `bsdf.wgsl` run on the GPU for queries from the CPU, so that the
//! statistical tests check the shader's own sampling, evaluation and densities.

use super::DiagnosticPipelines;
use super::batch::{run_batch, wait_for_pipeline};
use super::gpu_types::{GpuProbeQuery, GpuProbeResult};
use crate::offline::OfflineError;
use bevy::prelude::*;
use bevy::render::RenderApp;

/// Queries per probe dispatch, keeping each buffer well under the 128 MiB binding limit.
const PROBE_BATCH: usize = 1 << 18;

/// Runs the BSDF lobes of `bsdf.wgsl` on the GPU for each query: samples with the query's
/// random numbers and evaluates at its `wi` (see `ProbeQuery` in the diagnostics' `types.wgsl`).
/// The probe's pipeline compiles on first use.
pub fn probe_bsdf(
    app: &mut App,
    queries: &[GpuProbeQuery],
) -> Result<Vec<GpuProbeResult>, OfflineError> {
    let probe = wait_for_pipeline(app, |p, cache, _| p.queue_probe(cache))?;
    let world = app.sub_app(RenderApp).world();
    let layout = &world.resource::<DiagnosticPipelines>().probe_layout;
    let mut results = Vec::with_capacity(queries.len());
    for chunk in queries.chunks(PROBE_BATCH) {
        results.extend(run_batch::<_, GpuProbeResult>(world, probe, layout, chunk)?);
    }
    Ok(results)
}
