//! One-shot compute dispatches over the traced scene: a pipeline with one thread per input
//! element, waited for and read back. The ray casts and the BSDF probe run this way.

use super::DiagnosticPipelines;
use crate::offline::{OfflineError, STALL_TIMEOUT, pipeline_errors, read_buffer};
use crate::scene::GpuScene;
use bevy::prelude::*;
use bevy::render::{
    RenderApp,
    render_resource::{
        BindGroupEntries, BindGroupLayoutDescriptor, BufferDescriptor, BufferInitDescriptor,
        BufferUsages, CachedComputePipelineId, CommandEncoderDescriptor, ComputePassDescriptor,
        PipelineCache,
    },
    renderer::{RenderDevice, RenderQueue},
};
use std::time::Instant;

/// Threads per workgroup of the batch dispatches (`@workgroup_size(64)`).
const BATCH_WORKGROUP: u32 = 64;

/// Runs frames until the compute pipeline that `queue` names (queueing it if needed) has
/// compiled and the scene bind group exists, failing fast on shader errors.
pub(crate) fn wait_for_pipeline(
    app: &mut App,
    queue: impl Fn(&mut DiagnosticPipelines, &PipelineCache, &GpuScene) -> CachedComputePipelineId,
) -> Result<CachedComputePipelineId, OfflineError> {
    let started = Instant::now();
    loop {
        app.update();
        let world = app.sub_app_mut(RenderApp).world_mut();
        if !world.contains_resource::<DiagnosticPipelines>() {
            if world.contains_resource::<crate::trace::pipelines::PathTracePipelines>() {
                return Err(OfflineError::Gpu(
                    "the diagnostics need PathTracerDiagnosticsPlugin, added after \
                     PathTracerPlugin"
                        .into(),
                ));
            }
        } else {
            let id = world.resource_scope(|world, mut p: Mut<DiagnosticPipelines>| {
                queue(
                    &mut p,
                    world.resource::<PipelineCache>(),
                    world.resource::<GpuScene>(),
                )
            });
            let world = app.sub_app(RenderApp).world();
            let scene = world.resource::<GpuScene>();
            let compiled = world.resource::<PipelineCache>().get_compute_pipeline(id);
            if compiled.is_some() && scene.bind_group.is_some() && !scene.building {
                return Ok(id);
            }
            let ids: Vec<_> = world.resource::<DiagnosticPipelines>().all().collect();
            crate::offline::compute_pipeline_errors(world, ids)?;
        }
        pipeline_errors(app)?;
        if started.elapsed() > STALL_TIMEOUT {
            return Err(OfflineError::Stalled {
                samples: 0,
                wanted: 0,
            });
        }
    }
}

/// Runs a one-thread-per-element compute pipeline (group 0 the scene, group 1 the input and
/// output arrays) over `inputs`, and reads the outputs back.
pub(crate) fn run_batch<In: bytemuck::Pod, Out: bytemuck::Pod>(
    world: &World,
    pipeline: CachedComputePipelineId,
    layout: &BindGroupLayoutDescriptor,
    inputs: &[In],
) -> Result<Vec<Out>, OfflineError> {
    let (device, queue) = (
        world.resource::<RenderDevice>(),
        world.resource::<RenderQueue>(),
    );
    let cache = world.resource::<PipelineCache>();
    let scene = world.resource::<GpuScene>();
    let (Some(pipeline), Some(scene_bind_group)) =
        (cache.get_compute_pipeline(pipeline), &scene.bind_group)
    else {
        return Err(OfflineError::Gpu(
            "the pipeline or scene is not ready".into(),
        ));
    };
    let input_buffer = device.create_buffer_with_data(&BufferInitDescriptor {
        label: Some("path_tracer_batch_input"),
        contents: bytemuck::cast_slice(inputs),
        usage: BufferUsages::STORAGE,
    });
    let output_bytes = (inputs.len() * size_of::<Out>()) as u64;
    let output_buffer = device.create_buffer(&BufferDescriptor {
        label: Some("path_tracer_batch_output"),
        size: output_bytes,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(
        "path_tracer_batch_bind_group",
        &cache.get_bind_group_layout(layout),
        &BindGroupEntries::sequential((
            input_buffer.as_entire_binding(),
            output_buffer.as_entire_binding(),
        )),
    );
    let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor::default());
    {
        let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
            label: Some("path_tracer_batch"),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, scene_bind_group, &[]);
        pass.set_bind_group(1, &bind_group, &[]);
        let groups = (inputs.len() as u32).div_ceil(BATCH_WORKGROUP);
        // Dispatches are limited to 65535 groups a dimension: spread large batches over y.
        let (x, y) = if groups <= 65535 {
            (groups, 1)
        } else {
            (65535, groups.div_ceil(65535))
        };
        pass.dispatch_workgroups(x, y, 1);
    }
    queue.submit([encoder.finish()]);
    let data = read_buffer(world, &output_buffer, output_bytes)?;
    Ok(bytemuck::cast_slice(&data).to_vec())
}
