//! The crate's measuring instruments, behind the `diagnostics` cargo feature so that apps compile
//! and embed none of them: ray casts against the traced scene ([`cast_rays`]), the BSDF probe
//! that runs the shader's lobes on queries from the CPU ([`probe_bsdf`]), the ray-throughput
//! benchmark on tray_racing's workload ([`throughput`]), and GPU timings of the trace pass
//! ([`kernel_times`]). The tests and the benchmark examples use them.
//!
//! Add [`PathTracerDiagnosticsPlugin`] after [`PathTracerPlugin`](crate::PathTracerPlugin).
//! Every pipeline here is compiled on first use.

mod batch;
mod bsdf_probe;
pub mod gpu_types;
pub mod kernel_times;
mod ray_cast;
pub mod throughput;

pub use bsdf_probe::probe_bsdf;
pub use kernel_times::{
    PathTracerTimings, TraceKernel, kernel_time_history, trace_gpu_seconds, trace_gpu_times,
};
pub use ray_cast::{RayHit, cast_rays};

use crate::gpu_types::bindings::{read_only_storage, uniform};
use crate::scene::SceneBindGroupLayout;
use crate::scene::features::SceneFeatures;
use crate::stages::PathTracerSystems;
use bevy::asset::{embedded_asset, load_embedded_asset};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    Render, RenderApp, RenderStartup, RenderSystems,
    extract_resource::ExtractResourcePlugin,
    render_resource::{
        BindGroupLayoutDescriptor, BindGroupLayoutEntries, CachedComputePipelineId,
        ComputePipelineDescriptor, PipelineCache, ShaderStages,
        binding_types::{storage_buffer_read_only_sized, storage_buffer_sized},
    },
};
use bevy::shader::load_shader_library;
use gpu_types::{
    GpuCastHit, GpuCastRay, GpuKernelTimeParams, GpuProbeQuery, GpuProbeResult, GpuThroughputHit,
    GpuThroughputView,
};
use std::num::NonZeroU64;

/// Registers the diagnostics' shaders and, where the path tracer runs, their pipelines and the
/// kernel timer. Add it after [`PathTracerPlugin`](crate::PathTracerPlugin).
#[derive(Default)]
pub struct PathTracerDiagnosticsPlugin;

/// The diagnostics' entry-point shaders.
#[derive(Resource, Clone)]
struct DiagnosticShaders {
    ray_cast: Handle<Shader>,
    ray_bench: Handle<Shader>,
    bsdf_probe: Handle<Shader>,
    kernel_times: Handle<Shader>,
}

impl Plugin for PathTracerDiagnosticsPlugin {
    fn build(&self, app: &mut App) {
        load_shader_library!(app, "shaders/types.wgsl");
        embedded_asset!(app, "shaders/ray_cast.wgsl");
        embedded_asset!(app, "shaders/ray_bench.wgsl");
        embedded_asset!(app, "shaders/bsdf_probe.wgsl");
        embedded_asset!(app, "shaders/kernel_times.wgsl");
        let shaders = DiagnosticShaders {
            ray_cast: load_embedded_asset!(app, "shaders/ray_cast.wgsl"),
            ray_bench: load_embedded_asset!(app, "shaders/ray_bench.wgsl"),
            bsdf_probe: load_embedded_asset!(app, "shaders/bsdf_probe.wgsl"),
            kernel_times: load_embedded_asset!(app, "shaders/kernel_times.wgsl"),
        };
        app.register_type::<PathTracerTimings>()
            .init_resource::<PathTracerTimings>()
            .add_plugins(ExtractResourcePlugin::<PathTracerTimings>::default());
        if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
            render_app.insert_resource(shaders);
        }
    }

    fn finish(&self, app: &mut App) {
        let Some(render_app) = crate::stages::supported_render_app(app) else {
            return;
        };
        render_app
            .add_systems(RenderStartup, init_diagnostic_pipelines)
            .add_systems(
                Render,
                kernel_times::prepare_kernel_timers
                    .in_set(RenderSystems::PrepareResources)
                    .after(PathTracerSystems::PrepareViews)
                    .before(PathTracerSystems::PrepareFrames),
            );
    }
}

/// The ray-throughput benchmark's three dispatches (`ray_bench.wgsl`), compiled with or without
/// the ray counters.
#[derive(Clone, Copy, Debug)]
struct ThroughputPipelines {
    combined: CachedComputePipelineId,
    primary: CachedComputePipelineId,
    secondary: CachedComputePipelineId,
}

/// The diagnostics' pipelines, each queued on first use, and their layouts.
#[derive(Resource)]
pub(crate) struct DiagnosticPipelines {
    scene_layout: BindGroupLayoutDescriptor,
    cast_layout: BindGroupLayoutDescriptor,
    probe_layout: BindGroupLayoutDescriptor,
    throughput_layout: BindGroupLayoutDescriptor,
    kernel_times_layout: BindGroupLayoutDescriptor,
    cast: HashMap<SceneFeatures, CachedComputePipelineId>,
    probe: Option<CachedComputePipelineId>,
    throughput: HashMap<(SceneFeatures, bool), ThroughputPipelines>,
    kernel_times: Option<CachedComputePipelineId>,
    shaders: DiagnosticShaders,
}

impl DiagnosticPipelines {
    /// A pipeline over the scene (group 0) and one group of the diagnostic's own.
    fn queue_over_scene(
        &self,
        cache: &PipelineCache,
        own: &BindGroupLayoutDescriptor,
        shader: &Handle<Shader>,
        shader_defs: Vec<bevy::shader::ShaderDefVal>,
        entry_point: &'static str,
    ) -> CachedComputePipelineId {
        cache.queue_compute_pipeline(ComputePipelineDescriptor {
            label: Some(format!("path_tracer_{entry_point}_pipeline").into()),
            layout: vec![self.scene_layout.clone(), own.clone()],
            shader: shader.clone(),
            shader_defs,
            entry_point: Some(entry_point.into()),
            ..default()
        })
    }

    /// The ray-cast kernel for a scene of `features`.
    fn queue_cast(
        &mut self,
        cache: &PipelineCache,
        features: SceneFeatures,
    ) -> CachedComputePipelineId {
        if let Some(id) = self.cast.get(&features) {
            return *id;
        }
        let defs = features.shader_defs();
        let id = self.queue_over_scene(
            cache,
            &self.cast_layout,
            &self.shaders.ray_cast,
            defs,
            "cast_rays",
        );
        self.cast.insert(features, id);
        id
    }

    /// The BSDF probe, with every material feature compiled in.
    fn queue_probe(&mut self, cache: &PipelineCache) -> CachedComputePipelineId {
        if let Some(id) = self.probe {
            return id;
        }
        let defs = SceneFeatures::ALL.shader_defs();
        let id = self.queue_over_scene(
            cache,
            &self.probe_layout,
            &self.shaders.bsdf_probe,
            defs,
            "probe_bsdf",
        );
        *self.probe.insert(id)
    }

    /// The ray-throughput benchmark's kernels for `features`; `counted` compiles in the ray
    /// counters (`COUNT_RAYS`), which the timed dispatches leave out.
    fn queue_throughput(
        &mut self,
        cache: &PipelineCache,
        features: SceneFeatures,
        counted: bool,
    ) -> ThroughputPipelines {
        if let Some(p) = self.throughput.get(&(features, counted)) {
            return *p;
        }
        let mut defs = features.shader_defs();
        if counted {
            defs.push("COUNT_RAYS".into());
        }
        let (layout, shader) = (&self.throughput_layout, &self.shaders.ray_bench);
        let queue =
            |entry: &'static str| self.queue_over_scene(cache, layout, shader, defs.clone(), entry);
        let p = ThroughputPipelines {
            combined: queue("combined_rays"),
            primary: queue("primary_rays"),
            secondary: queue("secondary_rays"),
        };
        self.throughput.insert((features, counted), p);
        p
    }

    /// The kernel that sums a pass's timestamps.
    fn queue_kernel_times(&mut self, cache: &PipelineCache) -> CachedComputePipelineId {
        let (layout, shader) = (&self.kernel_times_layout, &self.shaders.kernel_times);
        *self.kernel_times.get_or_insert_with(|| {
            cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("path_tracer_kernel_times_pipeline".into()),
                layout: vec![layout.clone()],
                shader: shader.clone(),
                entry_point: Some("sum_kernel_times".into()),
                ..default()
            })
        })
    }

    /// Every queued pipeline, for error reporting.
    fn all(&self) -> impl Iterator<Item = CachedComputePipelineId> + '_ {
        self.cast
            .values()
            .copied()
            .chain(self.probe)
            .chain(self.kernel_times)
            .chain(
                self.throughput
                    .values()
                    .flat_map(|p| [p.combined, p.primary, p.secondary]),
            )
    }
}

/// `var<storage, read_write> array<T>`.
fn read_write_storage<T>() -> bevy::render::render_resource::BindGroupLayoutEntryBuilder {
    storage_buffer_sized(false, NonZeroU64::new(size_of::<T>() as u64))
}

/// The diagnostics' layouts: each one's input and output arrays as group 1 over the scene, and
/// the timestamp sums' group.
fn init_diagnostic_pipelines(
    mut commands: Commands,
    scene_layout: Res<SceneBindGroupLayout>,
    shaders: Res<DiagnosticShaders>,
) {
    let pair = |label: &'static str, input, output| {
        BindGroupLayoutDescriptor::new(
            label,
            &BindGroupLayoutEntries::sequential(ShaderStages::COMPUTE, (input, output)),
        )
    };
    let sized = |read_only: bool, bytes: u64| match read_only {
        true => storage_buffer_read_only_sized(false, NonZeroU64::new(bytes)),
        false => storage_buffer_sized(false, NonZeroU64::new(bytes)),
    };
    let kernel_times_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_kernel_times_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                uniform::<GpuKernelTimeParams>(),
                sized(true, 8),
                sized(true, 4),
                sized(false, 4 * TraceKernel::ALL.len() as u64),
                sized(false, 16),
            ),
        ),
    );
    commands.insert_resource(DiagnosticPipelines {
        scene_layout: scene_layout.0.clone(),
        cast_layout: pair(
            "path_tracer_cast_bind_group_layout",
            read_only_storage::<GpuCastRay>(),
            read_write_storage::<GpuCastHit>(),
        ),
        probe_layout: pair(
            "path_tracer_bsdf_probe_bind_group_layout",
            read_only_storage::<GpuProbeQuery>(),
            read_write_storage::<GpuProbeResult>(),
        ),
        throughput_layout: BindGroupLayoutDescriptor::new(
            "path_tracer_throughput_bind_group_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::COMPUTE,
                (
                    uniform::<GpuThroughputView>(),
                    sized(false, 8),
                    read_write_storage::<[f32; 2]>(),
                    read_write_storage::<GpuThroughputHit>(),
                ),
            ),
        ),
        kernel_times_layout,
        cast: HashMap::default(),
        probe: None,
        throughput: HashMap::default(),
        kernel_times: None,
        shaders: shaders.clone(),
    });
}
