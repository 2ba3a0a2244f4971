//! The accumulated image as the CPU reads it ([`RenderedImage`]), and copies of it delivered to
//! the main world while the app runs, without stalling a frame: the copy is recorded after that
//! frame's samples and mapped asynchronously, and arrives one or two frames later as an
//! [`AccumulationRead`] event.

use super::accumulation::{ACCUMULATION_HEADER_BYTES, ViewAccumulation, accumulation_bytes};
use crate::gpu_types::GpuAccumulatedPixel;
use crate::maths::luminance;
use bevy::prelude::*;
use bevy::render::{
    render_resource::{Buffer, BufferDescriptor, BufferUsages, CommandEncoder, MapMode},
    renderer::RenderDevice,
};
use std::sync::Mutex;
use std::sync::mpsc::{Receiver, Sender, channel};

/// Insert on a path-traced camera to get a copy of its accumulated image: radiance before
/// exposure and tonemapping, as [`offline::render`](crate::offline::render) returns it. The
/// plugin removes the marker and triggers [`AccumulationRead`] on the camera once the copy
/// has been read back. A camera that is not path tracing gets no event.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct ReadAccumulation;

/// A camera's accumulated image, as asked for with [`ReadAccumulation`].
#[derive(EntityEvent, Clone, Debug)]
pub struct AccumulationRead {
    /// The camera.
    pub entity: Entity,
    /// Its accumulated image at the frame the copy was made.
    pub image: RenderedImage,
}

/// A converged (or partial) path-traced image, scene-referred: radiance in Bevy's units before
/// exposure and tonemapping.
#[derive(Clone, Debug)]
pub struct RenderedImage {
    pub size: UVec2,
    /// Samples per pixel.
    pub samples: u32,
    /// Mean radiance per pixel, row-major from the top-left. Rejected samples count as zero.
    pub radiance: Vec<Vec3>,
    /// Mean of squared luminance per pixel, for Monte Carlo error estimates.
    pub luminance_second_moment: Vec<f32>,
    /// Samples per pixel rejected as NaN, infinite, or brighter than 10¹⁶ nits in a channel
    /// (which would overflow the running sums).
    pub rejected: Vec<u32>,
    /// Rays traced for this image (camera, bounce and shadow rays), counted on the GPU.
    pub rays: u64,
}

impl RenderedImage {
    /// The mean luminance over all pixels and its standard error, from each pixel's sample
    /// variance (pixels are independent: each draws its own random numbers).
    pub fn mean_luminance(&self) -> (f32, f32) {
        let n = self.radiance.len() as f32;
        let mean = self.radiance.iter().map(|l| luminance(*l)).sum::<f32>() / n;
        let variance: f32 = (0..self.radiance.len())
            .map(|p| self.luminance_variance(p))
            .sum();
        (mean, (variance / self.samples.max(1) as f32).sqrt() / n)
    }

    /// The unbiased sample variance of one pixel's luminance.
    pub fn luminance_variance(&self, pixel: usize) -> f32 {
        let n = self.samples as f32;
        if n < 2.0 {
            return 0.0;
        }
        let mean = luminance(self.radiance[pixel]);
        ((self.luminance_second_moment[pixel] - mean * mean) * n / (n - 1.0)).max(0.0)
    }
}

/// The image in the bytes of an accumulation buffer (header included) holding `samples`
/// samples per pixel.
pub(crate) fn decode_accumulation(size: UVec2, samples: u32, data: &[u8]) -> RenderedImage {
    let (header, pixels) = data.split_at(ACCUMULATION_HEADER_BYTES as usize);
    let pixels: &[GpuAccumulatedPixel] = bytemuck::cast_slice(pixels);
    let words: &[u32] = bytemuck::cast_slice(header);
    let rays = words[0] as u64 | (words[1] as u64) << 32;
    let n = samples.max(1) as f32;
    RenderedImage {
        size,
        samples,
        radiance: pixels
            .iter()
            .map(|p| Vec3::from_slice(&p.sum[..3]) / n)
            .collect(),
        luminance_second_moment: pixels.iter().map(|p| p.sum[3] / n).collect(),
        rejected: pixels.iter().map(|p| p.compensation[3] as u32).collect(),
        rays,
    }
}

/// Render-world marker: copy this view's accumulation after this frame's dispatch.
#[derive(Component, Clone, Copy)]
pub(crate) struct ReadbackRequest;

/// A copy recorded into this frame's commands, to be mapped once they are submitted.
struct Pending {
    camera: Entity,
    size: UVec2,
    samples: u32,
    staging: Buffer,
}

/// Render-world side: copies recorded this frame, and where finished copies go.
#[derive(Resource)]
pub(crate) struct RenderReadbacks {
    recorded: Mutex<Vec<Pending>>,
    sender: Sender<(Entity, RenderedImage)>,
}

/// Main-world side: finished copies waiting to be delivered as events.
#[derive(Resource)]
pub(crate) struct MainReadbacks(Mutex<Receiver<(Entity, RenderedImage)>>);

/// The two ends of the channel between the worlds.
pub(crate) fn channels() -> (RenderReadbacks, MainReadbacks) {
    let (sender, receiver) = channel();
    (
        RenderReadbacks {
            recorded: Mutex::new(Vec::new()),
            sender,
        },
        MainReadbacks(Mutex::new(receiver)),
    )
}

impl RenderReadbacks {
    /// Records a copy of `accumulation` into `encoder`, after the commands already in it.
    pub(crate) fn record(
        &self,
        device: &RenderDevice,
        encoder: &mut CommandEncoder,
        camera: Entity,
        accumulation: &ViewAccumulation,
    ) {
        let bytes = accumulation_bytes(accumulation.size);
        let staging = device.create_buffer(&BufferDescriptor {
            label: Some("path_tracer_accumulation_readback"),
            size: bytes,
            usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_buffer_to_buffer(&accumulation.buffer, 0, &staging, 0, bytes);
        self.recorded.lock().unwrap().push(Pending {
            camera,
            size: accumulation.size,
            samples: accumulation.samples,
            staging,
        });
    }
}

/// After the frame's commands are submitted: maps each recorded copy; the callback decodes it
/// and sends it to the main world.
pub(crate) fn map_readbacks(readbacks: Res<RenderReadbacks>) {
    for pending in readbacks.recorded.lock().unwrap().drain(..) {
        let sender = readbacks.sender.clone();
        let staging = pending.staging.clone();
        pending
            .staging
            .slice(..)
            .map_async(MapMode::Read, move |result| {
                if let Err(e) = result {
                    warn!("path tracer: reading back an accumulated image failed: {e}");
                    return;
                }
                let image = {
                    let data = staging.slice(..).get_mapped_range();
                    decode_accumulation(pending.size, pending.samples, &data)
                };
                staging.unmap();
                let _ = sender.send((pending.camera, image));
            });
    }
}

/// Delivers finished copies as [`AccumulationRead`] events on their cameras.
pub(crate) fn deliver_readbacks(mut commands: Commands, readbacks: Res<MainReadbacks>) {
    let receiver = readbacks.0.lock().unwrap();
    while let Ok((entity, image)) = receiver.try_recv() {
        if commands.get_entity(entity).is_ok() {
            commands.trigger(AccumulationRead { entity, image });
        }
    }
}

/// The image the resolve shows for an accumulation whose pixels hold the means of blocks of
/// `block`² pixels (a motion preview; 1 at full quality): each pixel interpolated bilinearly
/// between the blocks' centres, as `resolved` in `resolve.wgsl` does.
pub(crate) fn resolved_preview(image: &RenderedImage, block: u32) -> Vec<Vec3> {
    if block <= 1 {
        return image.radiance.clone();
    }
    let size = image.size;
    let blocks = (size + block - 1) / block;
    let at = |b: UVec2| image.radiance[((b.y * block) * size.x + b.x * block) as usize];
    let mut out = Vec::with_capacity(image.radiance.len());
    for y in 0..size.y {
        for x in 0..size.x {
            let f = ((UVec2::new(x, y).as_vec2() + 0.5) / block as f32 - 0.5).max(Vec2::ZERO);
            let b0 = f.as_uvec2().min(blocks - 1);
            let b1 = (b0 + 1).min(blocks - 1);
            let w = f - f.floor();
            let top = at(b0).lerp(at(UVec2::new(b1.x, b0.y)), w.x);
            let bottom = at(UVec2::new(b0.x, b1.y)).lerp(at(b1), w.x);
            out.push(top.lerp(bottom, w.y));
        }
    }
    out
}
