//! A real-time view's denoiser state (`DenoiseView`): its textures, two of each that the next
//! frame reads back (guides, history, moments) swapped every frame, the constants of each pass,
//! and the bind groups over them, made again only when what they bind changes.

use super::gpu_types::{GpuDenoiseParams, ITERATION_FIRST, ITERATION_LAST, tile_grid};
use super::motion::InstanceMotions;
use super::pipelines::{DENOISE_GUIDE_FORMAT, DenoiseLayouts, FILTER_FORMAT};
use crate::settings::RealTime;
use crate::view::accumulation::{ViewAccumulation, ViewLayouts};
use crate::view::guides::{ViewTexture, view_texture};
use bevy::prelude::*;
use bevy::render::{
    render_resource::{
        BindGroup, BindGroupEntries, BindingResource, Buffer, BufferBinding, BufferDescriptor,
        BufferId, BufferUsages, PipelineCache, TextureViewId,
    },
    renderer::{RenderDevice, RenderQueue},
};
use std::num::NonZeroU64;

/// The most à-trous iterations a view runs (`RealTime::filter_iterations` is clamped to it).
pub(crate) const MAX_ITERATIONS: u32 = 8;

/// Bytes between the pass constants in the parameter buffer: one `GpuDenoiseParams`, at the
/// 256-byte uniform offset alignment every adapter accepts.
const PARAMS_STRIDE: u64 = 256;
const _: () = assert!(size_of::<GpuDenoiseParams>() as u64 <= PARAMS_STRIDE);

/// A real-time view's denoiser: what it keeps between frames and what one frame dispatches.
#[derive(Component)]
pub(crate) struct DenoiseView {
    pub size: UVec2,
    /// Of each pair, `[parity]` is this frame's and the other the previous frame's.
    guide: [ViewTexture; 2],
    history: [ViewTexture; 2],
    moments: [ViewTexture; 2],
    /// Ping-pong between the spatial passes.
    filter: [ViewTexture; 2],
    tiles: ViewTexture,
    /// The filter's image, before anti-aliasing.
    composite: ViewTexture,
    /// The image shown: radiance before exposure, read by the resolve; `[parity]` is this
    /// frame's, the other the previous frame's, which the anti-aliasing reprojects.
    display: [ViewTexture; 2],
    /// The frame's constants (the temporal and variance passes), then one per à-trous iteration.
    params: Buffer,
    /// The resolve's group 0 for each parity: the view's uniform and that `display`.
    resolve_bind_groups: [BindGroup; 2],
    bind_groups: Option<(BindingsKey, [FrameBindGroups; 2])>,
    /// Which of each pair this frame writes.
    pub parity: usize,
    /// À-trous iterations this frame.
    pub iterations: u32,
    /// The previous frame's samples are in the history (false after a reset, and at first).
    history_valid: bool,
    previous_world_from_clip: Option<Mat4>,
}

/// What the bind groups hold, so that they are made again when it changes.
#[derive(Clone, Copy, PartialEq)]
struct BindingsKey {
    accumulation: BufferId,
    uniform: BufferId,
    guides: TextureViewId,
    motion: u64,
}

/// The bind groups of one frame parity.
pub(crate) struct FrameBindGroups {
    pub temporal_inputs: BindGroup,
    pub tiles: BindGroup,
    pub temporal_outputs: BindGroup,
    pub fireflies: BindGroup,
    pub variance: BindGroup,
    /// One per iteration up to [`MAX_ITERATIONS`].
    pub atrous: Vec<BindGroup>,
    pub taa: BindGroup,
}

/// What making the view's bind groups reads.
pub(crate) struct DenoiseGpu<'a> {
    pub device: &'a RenderDevice,
    pub queue: &'a RenderQueue,
    pub cache: &'a PipelineCache,
    pub layouts: &'a DenoiseLayouts,
    pub view_layouts: &'a ViewLayouts,
}

impl DenoiseView {
    pub(crate) fn new(gpu: &DenoiseGpu, accumulation: &ViewAccumulation) -> Self {
        let size = accumulation.size;
        let texture = |label, format| view_texture(gpu.device, label, format, size);
        let pair = |label, format| [texture(label, format), texture(label, format)];
        let display = pair("path_tracer_denoise_display", FILTER_FORMAT);
        let tiles = view_texture(
            gpu.device,
            "path_tracer_denoise_tiles",
            FILTER_FORMAT,
            tile_grid(size),
        );
        let resolve_bind_groups = [0, 1].map(|parity| {
            gpu.device.create_bind_group(
                "path_tracer_resolve_display_bind_group",
                &gpu.cache
                    .get_bind_group_layout(&gpu.view_layouts.resolve_display),
                &BindGroupEntries::sequential((
                    accumulation.uniform.as_entire_binding(),
                    &display[parity].view,
                )),
            )
        });
        Self {
            size,
            guide: pair("path_tracer_denoise_guide", DENOISE_GUIDE_FORMAT),
            history: pair("path_tracer_denoise_history", FILTER_FORMAT),
            moments: pair("path_tracer_denoise_moments", FILTER_FORMAT),
            filter: pair("path_tracer_denoise_filter", FILTER_FORMAT),
            tiles,
            composite: texture("path_tracer_denoise_composite", FILTER_FORMAT),
            display,
            params: gpu.device.create_buffer(&BufferDescriptor {
                label: Some("path_tracer_denoise_params"),
                size: PARAMS_STRIDE * (1 + MAX_ITERATIONS as u64),
                usage: BufferUsages::UNIFORM | BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            resolve_bind_groups,
            bind_groups: None,
            parity: 0,
            iterations: 1,
            history_valid: false,
            previous_world_from_clip: None,
        }
    }

    /// The resolve's bind group: the image shown this frame (the last denoised one, if this
    /// frame does not denoise).
    pub(crate) fn resolve_bind_group(&self) -> &BindGroup {
        &self.resolve_bind_groups[self.parity]
    }

    /// The image shown this frame.
    pub(crate) fn display(&self) -> &ViewTexture {
        &self.display[self.parity]
    }

    /// Whether this state still serves `accumulation` (same size and view uniform).
    pub(crate) fn serves(&self, accumulation: &ViewAccumulation) -> bool {
        self.size == accumulation.size
            && self
                .bind_groups
                .as_ref()
                .is_none_or(|(k, _)| k.uniform == accumulation.uniform.id())
    }

    /// Drops the history: the next frame's samples start it over.
    pub(crate) fn drop_history(&mut self) {
        self.history_valid = false;
    }

    /// Sets up this frame's dispatches: swaps the pairs, writes the passes' constants for the
    /// camera `world_from_clip` and makes the bind groups again where what they hold changed.
    pub(crate) fn begin_frame(
        &mut self,
        gpu: &DenoiseGpu,
        accumulation: &ViewAccumulation,
        motion: &InstanceMotions,
        settings: &RealTime,
    ) {
        self.parity = 1 - self.parity;
        self.iterations = settings.filter_iterations.clamp(1, MAX_ITERATIONS);
        let world_from_clip = accumulation.key.world_from_clip;
        let previous = self.previous_world_from_clip.unwrap_or(world_from_clip);
        let frame = frame_params(
            world_from_clip,
            previous,
            accumulation,
            settings,
            self.history_valid && self.previous_world_from_clip.is_some(),
        );
        let mut bytes = vec![0u8; (PARAMS_STRIDE * (1 + self.iterations as u64)) as usize];
        for i in 0..=self.iterations {
            let mut p = frame;
            if i > 0 {
                p.step = 1 << (i - 1);
                p.iteration_flags = if i == 1 { ITERATION_FIRST } else { 0 }
                    | if i == self.iterations {
                        ITERATION_LAST
                    } else {
                        0
                    };
            }
            let at = (PARAMS_STRIDE * i as u64) as usize;
            bytes[at..at + size_of::<GpuDenoiseParams>()].copy_from_slice(bytemuck::bytes_of(&p));
        }
        gpu.queue.write_buffer(&self.params, 0, &bytes);
        self.update_bind_groups(gpu, accumulation, motion);
        self.previous_world_from_clip = Some(world_from_clip);
        self.history_valid = true;
    }

    /// The moments this frame wrote: luminance mean and mean square, history length, and the
    /// share of history the gradient dropped.
    #[cfg(feature = "testing")]
    pub(crate) fn moments(&self) -> &ViewTexture {
        &self.moments[self.parity]
    }

    /// This frame's bind groups (after [`Self::begin_frame`]).
    pub(crate) fn bind_groups(&self) -> Option<&FrameBindGroups> {
        self.bind_groups.as_ref().map(|(_, b)| &b[self.parity])
    }

    fn update_bind_groups(
        &mut self,
        gpu: &DenoiseGpu,
        accumulation: &ViewAccumulation,
        motion: &InstanceMotions,
    ) {
        let Some(motion_buffer) = motion.buffer.as_ref() else {
            return;
        };
        let key = BindingsKey {
            accumulation: accumulation.buffer.id(),
            uniform: accumulation.uniform.id(),
            guides: accumulation.guides.position.view.id(),
            motion: motion.version,
        };
        if self.bind_groups.as_ref().is_some_and(|(k, _)| *k == key) {
            return;
        }
        let groups =
            [0, 1].map(|parity| self.frame_bind_groups(gpu, accumulation, motion_buffer, parity));
        self.bind_groups = Some((key, groups));
    }

    /// The pass constants at slice `i` of the parameter buffer.
    fn params_slice(&self, i: u32) -> BindingResource<'_> {
        BindingResource::Buffer(BufferBinding {
            buffer: &self.params,
            offset: PARAMS_STRIDE * i as u64,
            size: NonZeroU64::new(size_of::<GpuDenoiseParams>() as u64),
        })
    }

    fn frame_bind_groups(
        &self,
        gpu: &DenoiseGpu,
        accumulation: &ViewAccumulation,
        motion: &Buffer,
        parity: usize,
    ) -> FrameBindGroups {
        let (now, before) = (parity, 1 - parity);
        let l = gpu.layouts;
        let make = |label, layout, entries: &[bevy::render::render_resource::BindGroupEntry]| {
            gpu.device
                .create_bind_group(label, &gpu.cache.get_bind_group_layout(layout), entries)
        };
        let guides = &accumulation.guides;
        let temporal_inputs = make(
            "path_tracer_denoise_temporal_inputs",
            &l.temporal_inputs,
            &BindGroupEntries::sequential((
                self.params_slice(0),
                accumulation.buffer.as_entire_binding(),
                &guides.position.view,
                &guides.surface.view,
                &guides.emission.view,
                motion.as_entire_binding(),
                &self.guide[before].view,
                &self.history[before].view,
                &self.moments[before].view,
            )),
        );
        let tiles = make(
            "path_tracer_denoise_tiles",
            &l.tiles,
            &BindGroupEntries::single(&self.tiles.view),
        );
        let temporal_outputs = make(
            "path_tracer_denoise_temporal_outputs",
            &l.temporal_outputs,
            &BindGroupEntries::sequential((
                &self.tiles.view,
                &self.filter[0].view,
                &self.moments[now].view,
                &self.guide[now].view,
            )),
        );
        // Temporal → filter[0] → fireflies → filter[1] → variance → filter[0] → à-trous.
        let spatial = |label, input: usize| {
            make(
                label,
                &l.variance,
                &BindGroupEntries::sequential((
                    self.params_slice(0),
                    &self.filter[input].view,
                    &self.moments[now].view,
                    &self.guide[now].view,
                    &self.filter[1 - input].view,
                    &guides.position.view,
                )),
            )
        };
        let fireflies = spatial("path_tracer_denoise_fireflies", 0);
        let variance = spatial("path_tracer_denoise_variance", 1);
        // Iteration i reads what the one before wrote, the first what the variance pass wrote.
        let atrous = (1..=MAX_ITERATIONS)
            .map(|i| {
                let (input, output) = if i % 2 == 1 { (0, 1) } else { (1, 0) };
                make(
                    "path_tracer_denoise_atrous",
                    &l.atrous,
                    &BindGroupEntries::sequential((
                        self.params_slice(i),
                        &self.filter[input].view,
                        &self.guide[now].view,
                        &guides.surface.view,
                        &guides.emission.view,
                        &self.filter[output].view,
                        &self.history[now].view,
                        &self.composite.view,
                        &guides.position.view,
                    )),
                )
            })
            .collect();
        let taa = make(
            "path_tracer_denoise_taa",
            &l.taa,
            &BindGroupEntries::sequential((
                self.params_slice(0),
                &self.composite.view,
                &self.display[before].view,
                &guides.position.view,
                &guides.surface.view,
                motion.as_entire_binding(),
                &self.guide[now].view,
                &self.guide[before].view,
                &self.display[now].view,
            )),
        );
        FrameBindGroups {
            temporal_inputs,
            tiles,
            temporal_outputs,
            fireflies,
            variance,
            atrous,
            taa,
        }
    }
}

/// The constants every pass of a frame shares.
fn frame_params(
    world_from_clip: Mat4,
    previous_world_from_clip: Mat4,
    accumulation: &ViewAccumulation,
    settings: &RealTime,
    history_valid: bool,
) -> GpuDenoiseParams {
    let size = accumulation.size;
    GpuDenoiseParams {
        world_from_clip: world_from_clip.to_cols_array_2d(),
        previous_world_from_clip: previous_world_from_clip.to_cols_array_2d(),
        previous_clip_from_world: previous_world_from_clip.inverse().to_cols_array_2d(),
        size: size.to_array(),
        tiles: tile_grid(size).to_array(),
        footprint: pixel_footprint(world_from_clip, size).to_array(),
        samples: accumulation.samples,
        history_valid: history_valid as u32,
        max_history: settings.max_history.max(1) as f32,
        gradient_tolerance: settings.gradient_tolerance.max(0.0),
        step: 0,
        iteration_flags: 0,
        _pad: [0; 4],
    }
}

/// The camera ray through point `pixel` of a view of `size` pixels, as `camera::clip_ray` in
/// WGSL builds it: origin on the near plane, unit direction.
fn clip_ray(world_from_clip: Mat4, size: UVec2, pixel: Vec2) -> (Vec3, Vec3) {
    let ndc = Vec2::new(
        pixel.x / size.x as f32 * 2.0 - 1.0,
        1.0 - pixel.y / size.y as f32 * 2.0,
    );
    let near = world_from_clip * ndc.extend(1.0).extend(1.0);
    let mid = world_from_clip * ndc.extend(0.5).extend(1.0);
    let o = near.truncate() / near.w;
    (o, (mid.truncate() / mid.w - o).normalize())
}

/// How far apart the rays through neighbouring pixels at the view's centre are: at their
/// origins (an orthographic camera's footprint) and per unit of distance (a perspective one's).
fn pixel_footprint(world_from_clip: Mat4, size: UVec2) -> Vec2 {
    let centre = size.as_vec2() * 0.5;
    let (o0, d0) = clip_ray(world_from_clip, size, centre);
    let (o1, d1) = clip_ray(world_from_clip, size, centre + Vec2::X);
    let footprint = Vec2::new(o0.distance(o1), d0.distance(d1));
    if footprint.is_finite() {
        footprint
    } else {
        Vec2::ZERO
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A perspective camera's footprint grows with distance, an orthographic one's does not.
    #[test]
    fn pixel_footprints_follow_the_projection() {
        let size = UVec2::new(200, 100);
        let perspective = Mat4::perspective_infinite_reverse_rh(1.0, 2.0, 0.1).inverse();
        let f = pixel_footprint(perspective, size);
        // 2 tan(0.5) / 100 pixels at unit distance.
        assert!((f.y - 2.0 * 0.5f32.tan() / 100.0).abs() < 1e-4, "{f}");
        // Rays start on the near plane, 0.1 from the eye, already that far apart.
        assert!((f.x - 0.1 * f.y).abs() < 1e-5, "{f}");
        let orthographic = Mat4::orthographic_rh(-2.0, 2.0, -1.0, 1.0, 0.1, 10.0).inverse();
        let f = pixel_footprint(orthographic, size);
        assert!((f.x - 0.02).abs() < 1e-5 && f.y < 1e-6, "{f}");
    }
}
