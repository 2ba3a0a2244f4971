//! The wavefront schedule's paths in flight for one view (`wavefront.wgsl`): the control block
//! and queues, the path states, their hits and the shadow rays they queue, sized for one wave.

use super::pipelines::PathTracePipelines;
use super::schedule::{
    TRACE_WORKGROUP_SIZE, WAVE_ARGS_BYTES, WAVE_CONTROL_HEADER_BYTES, WAVE_HIT_BYTES,
    WAVE_PATH_BYTES, WAVE_QUEUE_BYTES, WAVE_SHADOW_RAY_BYTES, WaveLayout,
};
use bevy::render::{
    render_resource::{
        BindGroup, BindGroupEntries, Buffer, BufferDescriptor, BufferUsages, PipelineCache,
    },
    renderer::{RenderDevice, RenderQueue},
};

/// A view's wave buffers, bound as group 2 of the wavefront kernels, and the indirect dispatch
/// arguments, group 3 of the kernels that write them.
pub(crate) struct WaveBuffers {
    /// `WaveControl`: counters, then the path queues.
    control: Buffer,
    /// `WaveArgs`: the indirect dispatch arguments.
    pub args: Buffer,
    pub bind_group: BindGroup,
    pub args_bind_group: BindGroup,
    capacity: u32,
    shadow_slots: u32,
}

impl WaveBuffers {
    /// Buffers for `layout`'s waves.
    pub(crate) fn new(
        device: &RenderDevice,
        pipeline_cache: &PipelineCache,
        pipelines: &PathTracePipelines,
        layout: &WaveLayout,
    ) -> Self {
        let n = layout.wave_paths as u64;
        let storage = |label: &'static str, size: u64, usage: BufferUsages| {
            device.create_buffer(&BufferDescriptor {
                label: Some(label),
                size,
                usage: BufferUsages::STORAGE | usage,
                mapped_at_creation: false,
            })
        };
        let control = storage(
            "path_tracer_wave_control",
            WAVE_CONTROL_HEADER_BYTES + WAVE_QUEUE_BYTES * n,
            BufferUsages::COPY_DST,
        );
        let args = storage(
            "path_tracer_wave_args",
            WAVE_ARGS_BYTES,
            BufferUsages::INDIRECT | BufferUsages::COPY_DST,
        );
        let none = BufferUsages::empty();
        let paths = storage("path_tracer_wave_paths", WAVE_PATH_BYTES * n, none);
        let hits = storage("path_tracer_wave_hits", WAVE_HIT_BYTES * n, none);
        let shadow_bytes = WAVE_SHADOW_RAY_BYTES * layout.shadow_slots as u64 * n;
        let shadow_rays = storage("path_tracer_wave_shadow_rays", shadow_bytes, none);
        let bind_group = device.create_bind_group(
            "path_tracer_wave_bind_group",
            &pipeline_cache.get_bind_group_layout(&pipelines.wave_layout),
            &BindGroupEntries::sequential((
                control.as_entire_binding(),
                paths.as_entire_binding(),
                hits.as_entire_binding(),
                shadow_rays.as_entire_binding(),
            )),
        );
        let args_bind_group = device.create_bind_group(
            "path_tracer_wave_args_bind_group",
            &pipeline_cache.get_bind_group_layout(&pipelines.wave_args_layout),
            &BindGroupEntries::single(args.as_entire_binding()),
        );
        Self {
            control,
            args,
            bind_group,
            args_bind_group,
            capacity: layout.wave_paths,
            shadow_slots: layout.shadow_slots,
        }
    }

    /// Whether these buffers serve `layout` (see [`wave_buffers_fit`]).
    pub(crate) fn fits(&self, layout: &WaveLayout) -> bool {
        wave_buffers_fit(self.capacity, self.shadow_slots, layout)
    }

    /// Writes the control header and indirect arguments for a frame whose first wave holds
    /// `paths` paths: wave 0, all its paths queued, the rest empty.
    pub(crate) fn start_frame(&self, queue: &RenderQueue, paths: u32) {
        let mut control = [0u32; 8];
        control[0] = paths;
        let groups = paths.div_ceil(TRACE_WORKGROUP_SIZE);
        // No shadow rays yet: the first `wave_trace` traces the camera rays alone.
        let args = [groups, 1, 1, 0, groups, 1, 1, 0];
        queue.write_buffer(&self.control, 0, bytemuck::bytes_of(&control));
        queue.write_buffer(&self.args, 0, bytemuck::bytes_of(&args));
    }
}

/// Whether wave buffers of `capacity` paths with `shadow_slots` shadow rays each serve
/// `layout`: large enough, and not more than four times larger, so that a view that once traced
/// a big frame (an offline batch, a large window) gives the memory back, while small changes of
/// the frame's size do not reallocate every frame.
fn wave_buffers_fit(capacity: u32, shadow_slots: u32, layout: &WaveLayout) -> bool {
    capacity >= layout.wave_paths
        && capacity / 4 <= layout.wave_paths
        && shadow_slots == layout.shadow_slots
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wave_buffers_are_reused_only_while_within_four_times_the_need() {
        let layout = |paths: u32, slots: u32| WaveLayout {
            wave_paths: paths,
            waves: 1,
            shadow_slots: slots,
        };
        assert!(wave_buffers_fit(1000, 1, &layout(1000, 1)));
        assert!(wave_buffers_fit(4000, 1, &layout(1000, 1)));
        assert!(!wave_buffers_fit(999, 1, &layout(1000, 1)));
        assert!(!wave_buffers_fit(4004, 1, &layout(1000, 1)));
        assert!(!wave_buffers_fit(1000, 2, &layout(1000, 1)));
    }
}
