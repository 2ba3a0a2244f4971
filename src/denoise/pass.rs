//! Records one view's denoiser dispatches for the frame (`denoise::mod` lists them), in four
//! compute passes timed apart: temporal, variance, à-trous and anti-aliasing.

use super::gpu_types::tile_grid;
use super::pipelines::DenoisePipelines;
use super::view::DenoiseView;
use bevy::render::{
    diagnostic::{DiagnosticsRecorder, RecordDiagnostics},
    render_resource::{CommandEncoder, ComputePass, ComputePassDescriptor, PipelineCache},
};

/// Side of the denoiser's square workgroups (`@workgroup_size(8, 8, 1)`).
const WORKGROUP: u32 = 8;

/// Records `view`'s denoising of this frame's samples; false (recording nothing) while its
/// pipelines or bind groups are not ready.
pub(crate) fn record_denoise(
    encoder: &mut CommandEncoder,
    pipelines: &DenoisePipelines,
    cache: &PipelineCache,
    view: &DenoiseView,
    diagnostics: Option<&DiagnosticsRecorder>,
) -> bool {
    let (Some(kernels), Some(groups)) = (pipelines.kernels(cache), view.bind_groups()) else {
        return false;
    };
    let size = view.size;
    let pixels = (size + WORKGROUP - 1) / WORKGROUP;
    let tiles = tile_grid(size);
    // One compute pass per stage, each timed on its own (Bevy's render diagnostics).
    let mut stage = |name: &'static str, record: &mut dyn FnMut(&mut ComputePass)| {
        let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
            label: Some(name),
            timestamp_writes: None,
        });
        let span = diagnostics.pass_span(&mut pass, name);
        record(&mut pass);
        span.end(&mut pass);
    };
    stage("path_tracer/denoise/temporal", &mut |pass| {
        pass.set_pipeline(kernels.tiles);
        pass.set_bind_group(0, &groups.temporal_inputs, &[]);
        pass.set_bind_group(1, &groups.tiles, &[]);
        pass.dispatch_workgroups(tiles.x, tiles.y, 1);
        pass.set_pipeline(kernels.temporal);
        pass.set_bind_group(1, &groups.temporal_outputs, &[]);
        pass.dispatch_workgroups(pixels.x, pixels.y, 1);
    });
    stage("path_tracer/denoise/variance", &mut |pass| {
        pass.set_pipeline(kernels.fireflies);
        pass.set_bind_group(0, &groups.fireflies, &[]);
        pass.dispatch_workgroups(pixels.x, pixels.y, 1);
        pass.set_pipeline(kernels.variance);
        pass.set_bind_group(0, &groups.variance, &[]);
        pass.dispatch_workgroups(pixels.x, pixels.y, 1);
    });
    stage("path_tracer/denoise/atrous", &mut |pass| {
        pass.set_pipeline(kernels.atrous);
        for group in &groups.atrous[..view.iterations as usize] {
            pass.set_bind_group(0, group, &[]);
            pass.dispatch_workgroups(pixels.x, pixels.y, 1);
        }
    });
    stage("path_tracer/denoise/taa", &mut |pass| {
        pass.set_pipeline(kernels.taa);
        pass.set_bind_group(0, &groups.taa, &[]);
        pass.dispatch_workgroups(pixels.x, pixels.y, 1);
    });
    true
}
