//! The hook through which GPU timings see the trace pass. A view may carry a [`ViewTimer`]; the
//! frame planner asks it whether it is ready and tells it the frame's dispatches, and the pass
//! stamps after each dispatch. The one timer is the kernel timer of the `diagnostics` feature
//! (`diagnostics::kernel_times`), which inserts it; without that feature no view ever has one,
//! and the trace stage does no timing work at all.

use super::schedule::WaveLayout;
use bevy::prelude::*;
use bevy::render::diagnostic::DiagnosticsRecorder;
use bevy::render::render_resource::{CommandEncoder, ComputePass};
use bevy::render::renderer::RenderQueue;
use std::any::Any;

/// What a per-view timer of trace dispatches does. The module that made a timer finds it again
/// by downcasting it as `dyn Any`.
pub(crate) trait DispatchTimer: Any + Send + Sync {
    /// Whether the timer can time the next frame (its pipeline has compiled); a timed image
    /// waits for it, so that its first frame is timed too.
    fn ready(&self) -> bool;
    /// Plans the frame's timestamps: `waves` of the wavefront schedule (`None`: one megakernel
    /// dispatch) at `max_bounces`, or nothing traced this frame; `restart` is the image's first
    /// traced frame.
    fn plan(
        &mut self,
        queue: &RenderQueue,
        frame: Option<(Option<WaveLayout>, u32)>,
        restart: bool,
    );
    /// Before the frame's trace pass; `restart` is its first since the image restarted.
    fn begin(&self, encoder: &mut CommandEncoder, restart: bool);
    /// Stamp `index`: 0 after the pass opens, then one after each dispatch.
    fn stamp(&self, pass: &mut ComputePass, index: u32);
    /// Before the pass closes.
    fn finish(&self, pass: &mut ComputePass);
    /// After the pass: resolves and sums the timestamps, and records the sums as render
    /// diagnostics where they are on.
    fn record(&self, encoder: &mut CommandEncoder, diagnostics: Option<&DiagnosticsRecorder>);
}

/// A view's dispatch timer (render world).
#[derive(Component)]
pub(crate) struct ViewTimer(pub Box<dyn DispatchTimer>);
