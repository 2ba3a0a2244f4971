//! Pipelines and the `Core3d` system that traces a view and writes it over the raster image.

use super::accumulate::{ACCUMULATION_HEADER_BYTES, ViewAccumulation};
use super::dispatch::{
    WAVE_ARGS_BYTES, WAVE_CONTROL_HEADER_BYTES, WAVE_HIT_BYTES, WAVE_PATH_BYTES, WAVE_QUEUE_BYTES,
    WAVE_SHADOW_RAY_BYTES, WaveLayout,
};
use super::kernel_times::{KernelTimer, TOTALS_BYTES, TraceKernel, reported, wave_kernels};
use crate::PathTracerShaders;
use crate::gpu_types::bindings::{read_only_storage, read_write_storage, uniform};
use crate::gpu_types::{
    GpuAccumulatedPixel, GpuCastHit, GpuCastRay, GpuEnvironment, GpuKernelTimeParams,
    GpuProbeQuery, GpuProbeResult, GpuThroughputHit, GpuThroughputView, GpuView,
};
use crate::readback::{ReadbackRequest, RenderReadbacks};
use crate::scene::gpu::{GpuScene, InstanceLevel, SceneBindGroupLayout, SceneFeatures};
use bevy::core_pipeline::FullscreenShader;
use bevy::core_pipeline::prepass::{
    DeferredPrepass, DepthPrepass, MotionVectorPrepass, NormalPrepass,
};
use bevy::ecs::system::SystemParam;
use bevy::pbr::{LightEntity, ViewLightEntities};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::{
    camera::ExtractedCamera,
    diagnostic::RecordDiagnostics,
    render_resource::{
        BindGroup, BindGroupEntries, BindGroupLayoutDescriptor, BindGroupLayoutEntries,
        CachedComputePipelineId, CachedRenderPipelineId, ColorTargetState, ColorWrites,
        ComputePassDescriptor, ComputePipeline, ComputePipelineDescriptor, FragmentState, LoadOp,
        PipelineCache, RenderPassDescriptor, RenderPipeline, RenderPipelineDescriptor,
        ShaderStages, StorageTextureAccess, TextureFormat, TextureSampleType, TextureUsages,
        TextureViewId,
        binding_types::{
            storage_buffer_read_only_sized, storage_buffer_sized, texture_2d, texture_storage_2d,
        },
    },
    renderer::{CurrentView, RenderContext, ViewQuery},
    sync_world::MainEntity,
    view::ViewTarget,
};

/// The view-target format the compute resolve writes (`texture_storage_2d<rgba16float, write>`
/// in `resolve.wgsl`): the HDR format [`crate::PathTracer`] asks for.
pub const STORAGE_RESOLVE_FORMAT: TextureFormat = TextureFormat::Rgba16Float;

/// Side of the compute resolve's square workgroups (`@workgroup_size(8, 8, 1)`).
const RESOLVE_WORKGROUP: u32 = 8;

/// Threads per workgroup of the ray-cast dispatch (`@workgroup_size(64)`).
pub const CAST_WORKGROUP: u32 = 64;

/// The trace and ray-cast pipelines for one set of scene features.
#[derive(Clone, Copy, Debug)]
pub struct ScenePipelines {
    pub trace: CachedComputePipelineId,
    pub cast: CachedComputePipelineId,
}

/// The wavefront schedule's six kernels (`wavefront.wgsl`): their pipeline ids for one set of
/// scene features ([`WavePipelines`]), or the compiled pipelines a frame dispatches.
#[derive(Clone, Copy, Debug)]
pub struct WaveKernels<T> {
    pub generate: T,
    pub trace: T,
    pub shade: T,
    pub advance: T,
    pub gather: T,
    pub next: T,
}

/// The wavefront kernels' pipeline ids.
pub type WavePipelines = WaveKernels<CachedComputePipelineId>;

impl<T: Copy> WaveKernels<T> {
    fn all(&self) -> [T; 6] {
        [
            self.generate,
            self.trace,
            self.shade,
            self.advance,
            self.gather,
            self.next,
        ]
    }

    /// Each kernel through `f`, or `None` if `f` gives `None` for any.
    fn try_map<U>(&self, mut f: impl FnMut(T) -> Option<U>) -> Option<WaveKernels<U>> {
        Some(WaveKernels {
            generate: f(self.generate)?,
            trace: f(self.trace)?,
            shade: f(self.shade)?,
            advance: f(self.advance)?,
            gather: f(self.gather)?,
            next: f(self.next)?,
        })
    }
}

impl WavePipelines {
    /// Whether every kernel has compiled.
    pub fn ready(&self, cache: &PipelineCache) -> bool {
        self.try_map(|id| cache.get_compute_pipeline(id)).is_some()
    }
}

/// The ray-throughput benchmark's three dispatches (`ray_bench.wgsl`), compiled with or without
/// the ray counters.
#[derive(Clone, Copy, Debug)]
pub struct ThroughputPipelines {
    pub combined: CachedComputePipelineId,
    pub primary: CachedComputePipelineId,
    pub secondary: CachedComputePipelineId,
}

/// Every pipeline the path tracer owns: the trace and ray-cast pipelines once per combination
/// of scene features a scene has needed, the resolve pipeline once per view-target format.
#[derive(Resource)]
pub struct PathTracePipelines {
    pub scene_layout: BindGroupLayoutDescriptor,
    pub trace_layout: BindGroupLayoutDescriptor,
    pub wave_layout: BindGroupLayoutDescriptor,
    pub wave_args_layout: BindGroupLayoutDescriptor,
    pub resolve_layout: BindGroupLayoutDescriptor,
    /// The view target as a storage texture, the compute resolve's second group.
    pub resolve_target_layout: BindGroupLayoutDescriptor,
    pub cast_layout: BindGroupLayoutDescriptor,
    pub probe_layout: BindGroupLayoutDescriptor,
    pub throughput_layout: BindGroupLayoutDescriptor,
    pub kernel_times_layout: BindGroupLayoutDescriptor,
    probe: Option<CachedComputePipelineId>,
    kernel_times: Option<CachedComputePipelineId>,
    throughput: HashMap<(SceneFeatures, bool), ThroughputPipelines>,
    scene: HashMap<SceneFeatures, ScenePipelines>,
    wave: HashMap<SceneFeatures, WavePipelines>,
    resolve: HashMap<TextureFormat, CachedRenderPipelineId>,
    /// The compute resolve, for [`STORAGE_RESOLVE_FORMAT`] targets with storage usage.
    resolve_storage: Option<CachedComputePipelineId>,
    shaders: PathTracerShaders,
    fullscreen: FullscreenShader,
}

impl PathTracePipelines {
    /// Queues the trace and ray-cast pipelines for `features` unless they already are.
    pub fn queue_scene(
        &mut self,
        cache: &PipelineCache,
        features: SceneFeatures,
    ) -> ScenePipelines {
        if let Some(p) = self.scene.get(&features) {
            return *p;
        }
        let shader_defs = features.shader_defs();
        let trace = cache.queue_compute_pipeline(ComputePipelineDescriptor {
            label: Some("path_tracer_trace_pipeline".into()),
            layout: vec![self.scene_layout.clone(), self.trace_layout.clone()],
            shader: self.shaders.path_trace.clone(),
            shader_defs: shader_defs.clone(),
            entry_point: Some("path_trace".into()),
            ..default()
        });
        let cast = cache.queue_compute_pipeline(ComputePipelineDescriptor {
            label: Some("path_tracer_cast_pipeline".into()),
            layout: vec![self.scene_layout.clone(), self.cast_layout.clone()],
            shader: self.shaders.ray_cast.clone(),
            shader_defs,
            entry_point: Some("cast_rays".into()),
            ..default()
        });
        let p = ScenePipelines { trace, cast };
        self.scene.insert(features, p);
        p
    }

    /// Queues the wavefront schedule's kernels for `features` unless they already are: only
    /// views that use the schedule compile them.
    pub fn queue_wave(&mut self, cache: &PipelineCache, features: SceneFeatures) -> WavePipelines {
        if let Some(p) = self.wave.get(&features) {
            return *p;
        }
        let mut shader_defs = features.shader_defs();
        shader_defs.push("WAVEFRONT".into());
        // Only the kernels that write the indirect arguments bind them (group 2).
        let queue = |entry_point: &'static str| {
            let mut layout = vec![self.scene_layout.clone(), self.wave_layout.clone()];
            if matches!(entry_point, "wave_advance" | "wave_next") {
                layout.push(self.wave_args_layout.clone());
            }
            cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some(format!("path_tracer_{entry_point}_pipeline").into()),
                layout,
                shader: self.shaders.wavefront.clone(),
                shader_defs: shader_defs.clone(),
                entry_point: Some(entry_point.into()),
                ..default()
            })
        };
        let p = WavePipelines {
            generate: queue("wave_generate"),
            trace: queue("wave_trace"),
            shade: queue("wave_shade"),
            advance: queue("wave_advance"),
            gather: queue("wave_gather"),
            next: queue("wave_next"),
        };
        self.wave.insert(features, p);
        p
    }

    /// The scene features whose trace kernels a frame can dispatch now, queuing `features`' own
    /// if need be: those once they have compiled; until then, for a scene of one instance, the
    /// kernels that walk the instance tree, which trace it as well, if they have compiled
    /// already. A scene whose static instances merge into one thus goes on accumulating while
    /// its single-instance kernels compile, as it does across the merge itself.
    pub fn trace_features(
        &mut self,
        cache: &PipelineCache,
        features: SceneFeatures,
        wavefront: bool,
    ) -> Option<SceneFeatures> {
        if wavefront {
            self.queue_wave(cache, features);
        } else {
            self.queue_scene(cache, features);
        }
        let ready = |f: SceneFeatures| {
            if wavefront {
                self.wave_pipelines(f).is_some_and(|p| p.ready(cache))
            } else {
                self.scene_pipelines(f)
                    .is_some_and(|p| cache.get_compute_pipeline(p.trace).is_some())
            }
        };
        let tree = SceneFeatures {
            instances: InstanceLevel::Tree,
            ..features
        };
        [features, tree].into_iter().find(|&f| ready(f))
    }

    /// The wavefront kernels queued for `features`, if any.
    pub fn wave_pipelines(&self, features: SceneFeatures) -> Option<WavePipelines> {
        self.wave.get(&features).copied()
    }

    /// Queues the BSDF probe (`offline::probe_bsdf`) on first use: apps that never probe never
    /// compile it.
    pub fn queue_probe(&mut self, cache: &PipelineCache) -> CachedComputePipelineId {
        *self.probe.get_or_insert_with(|| {
            cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("path_tracer_bsdf_probe_pipeline".into()),
                layout: vec![self.scene_layout.clone(), self.probe_layout.clone()],
                shader: self.shaders.bsdf_probe.clone(),
                shader_defs: SceneFeatures::ALL.shader_defs(),
                entry_point: Some("probe_bsdf".into()),
                ..default()
            })
        })
    }

    /// Queues the kernel-timing sum (`trace::kernel_times`) on first use: apps that never time
    /// kernels never compile it.
    pub fn queue_kernel_times(&mut self, cache: &PipelineCache) -> CachedComputePipelineId {
        *self.kernel_times.get_or_insert_with(|| {
            cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("path_tracer_kernel_times_pipeline".into()),
                layout: vec![self.kernel_times_layout.clone()],
                shader: self.shaders.kernel_times.clone(),
                entry_point: Some("sum_kernel_times".into()),
                ..default()
            })
        })
    }

    /// The compiled kernel-timing sum, once queued and ready.
    pub fn kernel_times_pipeline<'a>(
        &self,
        cache: &'a PipelineCache,
    ) -> Option<&'a ComputePipeline> {
        cache.get_compute_pipeline(self.kernel_times?)
    }

    /// Queues the ray-throughput benchmark's pipelines for `features` on first use
    /// (`throughput::measure`); `counted` compiles in the ray counters (`COUNT_RAYS`), which
    /// the timed dispatches leave out.
    pub fn queue_throughput(
        &mut self,
        cache: &PipelineCache,
        features: SceneFeatures,
        counted: bool,
    ) -> ThroughputPipelines {
        if let Some(p) = self.throughput.get(&(features, counted)) {
            return *p;
        }
        let mut shader_defs = features.shader_defs();
        if counted {
            shader_defs.push("COUNT_RAYS".into());
        }
        let queue = |entry_point: &'static str| {
            cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some(format!("path_tracer_{entry_point}_pipeline").into()),
                layout: vec![self.scene_layout.clone(), self.throughput_layout.clone()],
                shader: self.shaders.ray_bench.clone(),
                shader_defs: shader_defs.clone(),
                entry_point: Some(entry_point.into()),
                ..default()
            })
        };
        let p = ThroughputPipelines {
            combined: queue("combined_rays"),
            primary: queue("primary_rays"),
            secondary: queue("secondary_rays"),
        };
        self.throughput.insert((features, counted), p);
        p
    }

    /// The pipelines queued for `features`, if any.
    pub fn scene_pipelines(&self, features: SceneFeatures) -> Option<ScenePipelines> {
        self.scene.get(&features).copied()
    }

    /// Every queued compute pipeline, for error reporting.
    pub fn all_compute_pipelines(&self) -> impl Iterator<Item = CachedComputePipelineId> + '_ {
        self.scene
            .values()
            .flat_map(|p| [p.trace, p.cast])
            .chain(self.wave.values().flat_map(|p| p.all()))
            .chain(self.probe)
            .chain(self.kernel_times)
            .chain(
                self.throughput
                    .values()
                    .flat_map(|p| [p.combined, p.primary, p.secondary]),
            )
    }

    /// Queues the resolve pipelines for `format` unless they already are: the fragment one, and
    /// for [`STORAGE_RESOLVE_FORMAT`] the compute one.
    pub fn queue_resolve(&mut self, cache: &PipelineCache, format: TextureFormat) {
        if format == STORAGE_RESOLVE_FORMAT && self.resolve_storage.is_none() {
            self.resolve_storage = Some(cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("path_tracer_resolve_storage_pipeline".into()),
                layout: vec![
                    self.resolve_layout.clone(),
                    self.resolve_target_layout.clone(),
                ],
                shader: self.shaders.resolve.clone(),
                shader_defs: vec!["RESOLVE_TO_STORAGE".into()],
                entry_point: Some("resolve_to_storage".into()),
                ..default()
            }));
        }
        if self.resolve.contains_key(&format) {
            return;
        }
        let id = cache.queue_render_pipeline(RenderPipelineDescriptor {
            label: Some("path_tracer_resolve_pipeline".into()),
            layout: vec![self.resolve_layout.clone()],
            vertex: self.fullscreen.to_vertex_state(),
            fragment: Some(FragmentState {
                shader: self.shaders.resolve.clone(),
                shader_defs: vec![],
                entry_point: Some("resolve".into()),
                targets: vec![Some(ColorTargetState {
                    format,
                    blend: None,
                    write_mask: ColorWrites::ALL,
                })],
            }),
            ..default()
        });
        self.resolve.insert(format, id);
    }

    /// The compiled resolve pipeline for `format`, once ready.
    pub fn resolve_pipeline<'a>(
        &self,
        cache: &'a PipelineCache,
        format: TextureFormat,
    ) -> Option<&'a RenderPipeline> {
        cache.get_render_pipeline(*self.resolve.get(&format)?)
    }

    /// The compiled compute resolve, once ready.
    pub fn resolve_storage_pipeline<'a>(
        &self,
        cache: &'a PipelineCache,
    ) -> Option<&'a ComputePipeline> {
        cache.get_compute_pipeline(self.resolve_storage?)
    }
}

/// The smallest accumulation buffer a shader accepts: the ray-counter header and one pixel.
fn accumulation_min_size() -> Option<std::num::NonZeroU64> {
    std::num::NonZeroU64::new(ACCUMULATION_HEADER_BYTES + size_of::<GpuAccumulatedPixel>() as u64)
}

/// Queues the path tracer's pipelines.
pub fn init_path_trace_pipelines(
    mut commands: Commands,
    pipeline_cache: Res<PipelineCache>,
    scene_layout: Res<SceneBindGroupLayout>,
    shaders: Res<PathTracerShaders>,
    fullscreen: Res<FullscreenShader>,
) {
    let trace_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_trace_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                uniform::<GpuView>(),
                storage_buffer_sized(false, accumulation_min_size()),
                uniform::<GpuEnvironment>(),
                texture_2d(TextureSampleType::Float { filterable: false }),
                texture_2d(TextureSampleType::Float { filterable: false }),
            ),
        ),
    );
    let wave_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_wave_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                uniform::<GpuView>(),
                storage_buffer_sized(false, accumulation_min_size()),
                uniform::<GpuEnvironment>(),
                texture_2d(TextureSampleType::Float { filterable: false }),
                texture_2d(TextureSampleType::Float { filterable: false }),
                storage_buffer_sized(
                    false,
                    std::num::NonZeroU64::new(WAVE_CONTROL_HEADER_BYTES + WAVE_QUEUE_BYTES),
                ),
                storage_buffer_sized(false, std::num::NonZeroU64::new(WAVE_PATH_BYTES)),
                storage_buffer_sized(false, std::num::NonZeroU64::new(WAVE_HIT_BYTES)),
                storage_buffer_sized(false, std::num::NonZeroU64::new(WAVE_SHADOW_RAY_BYTES)),
            ),
        ),
    );
    let wave_args_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_wave_args_bind_group_layout",
        &BindGroupLayoutEntries::single(
            ShaderStages::COMPUTE,
            storage_buffer_sized(false, std::num::NonZeroU64::new(WAVE_ARGS_BYTES)),
        ),
    );
    let resolve_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_resolve_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::FRAGMENT | ShaderStages::COMPUTE,
            (
                uniform::<GpuView>(),
                storage_buffer_read_only_sized(false, accumulation_min_size()),
            ),
        ),
    );
    let resolve_target_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_resolve_target_bind_group_layout",
        &BindGroupLayoutEntries::single(
            ShaderStages::COMPUTE,
            texture_storage_2d(STORAGE_RESOLVE_FORMAT, StorageTextureAccess::WriteOnly),
        ),
    );
    let cast_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_cast_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                read_only_storage::<GpuCastRay>(),
                read_write_storage::<GpuCastHit>(),
            ),
        ),
    );
    let probe_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_bsdf_probe_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                read_only_storage::<GpuProbeQuery>(),
                read_write_storage::<GpuProbeResult>(),
            ),
        ),
    );
    let throughput_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_throughput_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                uniform::<GpuThroughputView>(),
                storage_buffer_sized(false, std::num::NonZeroU64::new(8)),
                read_write_storage::<[f32; 2]>(),
                read_write_storage::<GpuThroughputHit>(),
            ),
        ),
    );
    let kernel_times_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_kernel_times_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                uniform::<GpuKernelTimeParams>(),
                storage_buffer_read_only_sized(false, std::num::NonZeroU64::new(8)),
                storage_buffer_read_only_sized(false, std::num::NonZeroU64::new(4)),
                storage_buffer_sized(
                    false,
                    std::num::NonZeroU64::new(4 * TraceKernel::ALL.len() as u64),
                ),
                storage_buffer_sized(false, std::num::NonZeroU64::new(TOTALS_BYTES)),
            ),
        ),
    );
    let mut pipelines = PathTracePipelines {
        scene_layout: scene_layout.0.clone(),
        trace_layout,
        wave_layout,
        wave_args_layout,
        resolve_layout,
        resolve_target_layout,
        cast_layout,
        probe_layout,
        throughput_layout,
        kernel_times_layout,
        probe: None,
        kernel_times: None,
        throughput: HashMap::default(),
        scene: HashMap::default(),
        wave: HashMap::default(),
        resolve: HashMap::default(),
        resolve_storage: None,
        shaders: shaders.clone(),
        fullscreen: fullscreen.clone(),
    };
    // The plainest scene's pipelines compile while the first scene is still being extracted.
    pipelines.queue_scene(&pipeline_cache, SceneFeatures::default());
    commands.insert_resource(pipelines);
}

/// Writes a timestamp after each dispatch of a timed frame (`trace::kernel_times`).
struct Stamps<'a> {
    timer: Option<&'a KernelTimer>,
    /// The next stamp's index; stamp 0 opens the pass.
    next: u32,
    timed: u32,
}

impl<'a> Stamps<'a> {
    fn new(timer: Option<&'a KernelTimer>) -> Self {
        let timed = timer.and_then(|t| t.plan).map_or(0, |p| p.timed);
        Self {
            timer: timer.filter(|t| t.plan.is_some()),
            next: 0,
            timed,
        }
    }

    /// Stamps the end of the dispatch just recorded (or, first, the pass's start), while the
    /// plan times dispatches one by one.
    fn stamp(&mut self, pass: &mut bevy::render::render_resource::ComputePass) {
        if let Some(timer) = self.timer {
            if self.next <= self.timed {
                pass.write_timestamp(&timer.query_set, self.next);
            }
            self.next += 1;
        }
    }

    /// Closes the dispatches past the timed ones with one stamp.
    fn finish(&mut self, pass: &mut bevy::render::render_resource::ComputePass) {
        if let Some(timer) = self.timer
            && timer.plan.is_some_and(|p| p.tail)
        {
            pass.write_timestamp(&timer.query_set, self.timed + 1);
        }
    }
}

/// The compiled kernels of one frame's trace.
enum TraceKernels<'a> {
    Megakernel(&'a ComputePipeline),
    Wavefront(WaveLayout, WaveKernels<&'a ComputePipeline>),
}

/// What [`path_trace`] needs to draw a view this frame: found by [`trace_plan`], which the
/// raster passes' run condition calls too, so that they are skipped exactly in the frames whose
/// image the trace writes over.
struct TracePlan<'a> {
    scene_bind_group: &'a BindGroup,
    resolve: &'a RenderPipeline,
    /// The compute resolve, where its pipeline is ready (used for targets with storage usage).
    resolve_storage: Option<&'a ComputePipeline>,
    /// `None` in a frame that only resolves (a converged or paused view).
    trace: Option<TraceKernels<'a>>,
}

/// The pipelines and bindings a view's trace and resolve need, or `None` while any of them is
/// missing (no samples yet, the scene not built, shaders still compiling): then the raster
/// image is what the view shows.
fn trace_plan<'a>(
    accumulation: &ViewAccumulation,
    pipelines: &PathTracePipelines,
    pipeline_cache: &'a PipelineCache,
    scene: &'a GpuScene,
) -> Option<TracePlan<'a>> {
    if accumulation.samples == 0 {
        return None;
    }
    let scene_bind_group = scene.bind_group.as_ref()?;
    let resolve = pipelines.resolve_pipeline(pipeline_cache, accumulation.target_format)?;
    // Only a frame that traces needs its kernels: a converged view still resolves.
    let trace = if accumulation.dispatch_samples == 0 {
        None
    } else {
        Some(match accumulation.wave_layout {
            Some(layout) => {
                let kernels = pipelines
                    .wave_pipelines(accumulation.trace_features)
                    .and_then(|p| p.try_map(|id| pipeline_cache.get_compute_pipeline(id)))?;
                TraceKernels::Wavefront(layout, kernels)
            }
            None => TraceKernels::Megakernel(
                pipelines
                    .scene_pipelines(accumulation.trace_features)
                    .and_then(|p| pipeline_cache.get_compute_pipeline(p.trace))?,
            ),
        })
    };
    Some(TracePlan {
        scene_bind_group,
        resolve,
        resolve_storage: pipelines.resolve_storage_pipeline(pipeline_cache),
        trace,
    })
}

/// What [`trace_plan`] reads besides the view: one parameter for the pass and the run conditions
/// that must agree with it.
#[derive(SystemParam)]
pub struct TracePlanner<'w> {
    pipelines: Res<'w, PathTracePipelines>,
    pipeline_cache: Res<'w, PipelineCache>,
    scene: Res<'w, GpuScene>,
}

impl TracePlanner<'_> {
    fn plan(&self, accumulation: &ViewAccumulation) -> Option<TracePlan<'_>> {
        trace_plan(
            accumulation,
            &self.pipelines,
            &self.pipeline_cache,
            &self.scene,
        )
    }

    fn traces(&self, accumulation: &ViewAccumulation) -> bool {
        self.plan(accumulation).is_some()
    }
}

/// Run condition of Bevy's prepass and main-pass sets in `Core3d`: false for a view whose image
/// the path tracer writes over this frame, so that no raster work is spent on it (draw calls,
/// clustering, and the GPU time of both; `docs/BENCHMARKS.md`). A view with a depth, normal,
/// motion-vector or deferred prepass keeps its prepass, since effects the user asked for may
/// read it.
pub fn rasterizes_view(
    current: Res<CurrentView>,
    views: Query<&ViewAccumulation>,
    planner: TracePlanner,
) -> bool {
    views.get(current.0).ok().is_none_or(|a| !planner.traces(a))
}

/// Run condition of Bevy's prepass set: [`rasterizes_view`], or the view asked for a prepass.
pub fn runs_prepass(
    current: Res<CurrentView>,
    prepasses: Query<
        (),
        Or<(
            With<DepthPrepass>,
            With<NormalPrepass>,
            With<MotionVectorPrepass>,
            With<DeferredPrepass>,
        )>,
    >,
    views: Query<&ViewAccumulation>,
    planner: TracePlanner,
) -> bool {
    prepasses.contains(current.0) || rasterizes_view(current, views, planner)
}

/// Takes the directional lights' shadow cascades of every view the trace draws this frame out
/// of the view's light list, so that Bevy neither preprocesses nor renders shadow maps which only
/// the skipped main pass would read ([`rasterizes_view`]). A sun's cascades are per view: four
/// renders of the scene at the shadow-map size each frame. Point and spot lights' shadow maps
/// serve every view, and stay.
pub fn skip_shadow_cascades_of_traced_views(
    mut views: Query<(&ViewAccumulation, &mut ViewLightEntities)>,
    light_views: Query<&LightEntity>,
    planner: TracePlanner,
) {
    for (accumulation, mut lights) in &mut views {
        if planner.traces(accumulation) {
            lights
                .lights
                .retain(|&e| !matches!(light_views.get(e), Ok(LightEntity::Directional { .. })));
        }
    }
}

/// The path-trace pass: adds this frame's samples, then writes the running mean (times
/// exposure) over the view's raster colour, before tonemapping. Until the first samples exist
/// the raster image stays, so a view never flashes black while shaders compile. In the frames it
/// draws, Bevy's main pass does not run for the view ([`rasterizes_view`]), and the resolve
/// applies the camera's clear colour to the target instead.
pub fn path_trace(
    view: ViewQuery<(
        &ViewAccumulation,
        &ViewTarget,
        &ExtractedCamera,
        &MainEntity,
        Has<ReadbackRequest>,
    )>,
    readbacks: Res<RenderReadbacks>,
    planner: TracePlanner,
    mut target_bind_groups: Local<HashMap<Entity, (TextureViewId, BindGroup)>>,
    mut ctx: RenderContext,
) {
    let (accumulation, target, camera, main_entity, read) = view.into_inner();
    let (pipelines, pipeline_cache) = (&planner.pipelines, &planner.pipeline_cache);
    let Some(TracePlan {
        scene_bind_group,
        resolve,
        resolve_storage,
        trace,
    }) = planner.plan(accumulation)
    else {
        return;
    };
    let device = ctx.render_device().clone();
    let recorder = ctx.diagnostic_recorder();
    let diagnostics = recorder.as_deref();
    // Kernel timings go to the render diagnostics where they are on; the GPU time's total is
    // kept either way.
    let kernel_sum = pipelines.kernel_times_pipeline(pipeline_cache);
    let kernel_timer = accumulation
        .kernel_timer
        .as_ref()
        .filter(|_| kernel_sum.is_some());
    let encoder = ctx.command_encoder();
    if let Some(trace) = trace {
        if accumulation.samples == accumulation.dispatch_samples {
            // The first dispatch since a reset: the ray count and the GPU time start over.
            encoder.clear_buffer(&accumulation.buffer, 0, Some(ACCUMULATION_HEADER_BYTES));
            if let Some(timer) = &accumulation.kernel_timer {
                encoder.clear_buffer(timer.totals(), 0, None);
            }
        }
        let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
            label: Some("path_tracer_trace"),
            timestamp_writes: None,
        });
        let span = diagnostics.pass_span(&mut pass, "path_tracer/trace");
        let mut stamps = Stamps::new(kernel_timer);
        stamps.stamp(&mut pass);
        pass.set_bind_group(0, scene_bind_group, &[]);
        match trace {
            TraceKernels::Megakernel(trace) => {
                pass.set_pipeline(trace);
                pass.set_bind_group(1, &accumulation.trace_bind_group, &[]);
                let groups = accumulation.workgroups;
                pass.dispatch_workgroups(groups.x, groups.y, 1);
                stamps.stamp(&mut pass);
            }
            TraceKernels::Wavefront(layout, k) => {
                let wave = accumulation
                    .wave
                    .as_ref()
                    .expect("wave buffers exist wherever a wave layout does");
                pass.set_bind_group(1, &wave.bind_group, &[]);
                pass.set_bind_group(2, &wave.args_bind_group, &[]);
                let gather = WaveLayout::gather_workgroups(accumulation.block_count);
                // One list gives both the dispatch order and what each timestamp times.
                for _ in 0..layout.waves {
                    for kernel in wave_kernels(accumulation.max_bounces) {
                        match kernel {
                            TraceKernel::Generate => {
                                pass.set_pipeline(k.generate);
                                pass.dispatch_workgroups(layout.path_workgroups(), 1, 1);
                            }
                            TraceKernel::CameraRays | TraceKernel::Trace => {
                                pass.set_pipeline(k.trace);
                                pass.dispatch_workgroups_indirect(&wave.args, 16);
                            }
                            TraceKernel::Shade => {
                                pass.set_pipeline(k.shade);
                                pass.dispatch_workgroups_indirect(&wave.args, 0);
                            }
                            TraceKernel::Advance => {
                                pass.set_pipeline(k.advance);
                                pass.dispatch_workgroups(1, 1, 1);
                            }
                            TraceKernel::Gather => {
                                pass.set_pipeline(k.gather);
                                pass.dispatch_workgroups(gather.x, gather.y, 1);
                            }
                            TraceKernel::Next => {
                                pass.set_pipeline(k.next);
                                pass.dispatch_workgroups(1, 1, 1);
                            }
                            TraceKernel::Megakernel | TraceKernel::Untimed => {
                                unreachable!("not a wave's kernel")
                            }
                        }
                        stamps.stamp(&mut pass);
                    }
                }
            }
        }
        stamps.finish(&mut pass);
        span.end(&mut pass);
        drop(pass);
        if let (Some(timer), Some(sum)) = (kernel_timer, kernel_sum)
            && let Some(plan) = timer.plan
        {
            encoder.resolve_query_set(&timer.query_set, 0..plan.stamps(), timer.stamps(), 0);
            let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
                label: Some("path_tracer_kernel_times"),
                timestamp_writes: None,
            });
            pass.set_pipeline(sum);
            pass.set_bind_group(0, &timer.bind_group, &[]);
            pass.dispatch_workgroups(1, 1, 1);
            drop(pass);
            for (name, offset) in reported(&plan) {
                diagnostics.record_f32(encoder, &timer.times.slice(offset..offset + 4), name);
            }
        }
        // The running ray total, read back by Bevy's render diagnostics where they are on.
        for (word, name) in [(0, "path_tracer/rays_low"), (1, "path_tracer/rays_high")] {
            let offset = word * 4;
            diagnostics.record_u32(
                encoder,
                &accumulation.buffer.slice(offset..offset + 4),
                name,
            );
        }
    }
    if read {
        readbacks.record(&device, encoder, main_entity.id(), accumulation);
    }
    // The target's first pass this frame clears it to the camera's clear colour, as the main
    // pass would have. Bevy's upscaling copies only the viewport to the output, but effects that
    // read the main texture beyond it (bloom's mips, say) then see what they see under raster.
    let attachment = target.get_unsampled_color_attachment();
    let texture = target.main_texture();
    let storage = resolve_storage.filter(|_| {
        texture.usage().contains(TextureUsages::STORAGE_BINDING)
            && texture.format() == STORAGE_RESOLVE_FORMAT
    });
    if let Some(storage) = storage {
        let covers_target = camera.viewport.as_ref().is_none_or(|v| {
            v.physical_position == UVec2::ZERO
                && v.physical_size == UVec2::new(texture.width(), texture.height())
        });
        if matches!(attachment.ops.load, LoadOp::Clear(_)) && !covers_target {
            // A pass that only clears; the compute pass then writes the viewport.
            drop(encoder.begin_render_pass(&RenderPassDescriptor {
                label: Some("path_tracer_clear"),
                color_attachments: &[Some(attachment)],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            }));
        }
        let view_id = target.main_texture_view().id();
        let bind_group = match target_bind_groups.get(&main_entity.id()) {
            Some((id, group)) if *id == view_id => group.clone(),
            _ => {
                let group = device.create_bind_group(
                    "path_tracer_resolve_target_bind_group",
                    &pipeline_cache.get_bind_group_layout(&pipelines.resolve_target_layout),
                    &BindGroupEntries::single(target.main_texture_view()),
                );
                // Entries of despawned cameras would otherwise stay for good.
                if target_bind_groups.len() >= 64 {
                    target_bind_groups.clear();
                }
                target_bind_groups.insert(main_entity.id(), (view_id, group.clone()));
                group
            }
        };
        let mut pass = encoder.begin_compute_pass(&ComputePassDescriptor {
            label: Some("path_tracer_resolve"),
            timestamp_writes: None,
        });
        let span = diagnostics.pass_span(&mut pass, "path_tracer/resolve");
        pass.set_pipeline(storage);
        pass.set_bind_group(0, &accumulation.resolve_bind_group, &[]);
        pass.set_bind_group(1, &bind_group, &[]);
        let size = accumulation.size;
        pass.dispatch_workgroups(
            size.x.div_ceil(RESOLVE_WORKGROUP),
            size.y.div_ceil(RESOLVE_WORKGROUP),
            1,
        );
        span.end(&mut pass);
        return;
    }
    let mut pass = encoder.begin_render_pass(&RenderPassDescriptor {
        label: Some("path_tracer_resolve"),
        color_attachments: &[Some(attachment)],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    if let Some(viewport) = &camera.viewport {
        let (p, s) = (viewport.physical_position, viewport.physical_size);
        pass.set_viewport(p.x as f32, p.y as f32, s.x as f32, s.y as f32, 0.0, 1.0);
    }
    let span = diagnostics.pass_span(&mut pass, "path_tracer/resolve");
    pass.set_pipeline(resolve);
    pass.set_bind_group(0, &accumulation.resolve_bind_group, &[]);
    pass.draw(0..3, 0..1);
    span.end(&mut pass);
}
