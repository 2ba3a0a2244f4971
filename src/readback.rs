//! Copies of a camera's accumulated image delivered to the main world while the app runs,
//! without stalling a frame: the copy is recorded after that frame's samples and mapped
//! asynchronously, and arrives one or two frames later as an [`AccumulationRead`] event.

use crate::offline::{RenderedImage, decode_accumulation};
use crate::trace::accumulate::{ViewAccumulation, accumulation_bytes};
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

/// Render-world marker: copy this view's accumulation after this frame's dispatch.
#[derive(Component, Clone, Copy)]
pub struct ReadbackRequest;

/// A copy recorded into this frame's commands, to be mapped once they are submitted.
struct Pending {
    camera: Entity,
    size: UVec2,
    samples: u32,
    staging: Buffer,
}

/// Render-world side: copies recorded this frame, and where finished copies go.
#[derive(Resource)]
pub struct RenderReadbacks {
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
