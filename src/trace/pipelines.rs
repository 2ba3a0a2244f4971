//! Every pipeline the trace stage owns: the trace kernels once per combination of scene features
//! a scene has needed (`scene::features`), and the resolve once per view-target format. Each is
//! queued on first use, so a scene compiles only what it uses.

use super::schedule::{
    WAVE_ARGS_BYTES, WAVE_CONTROL_HEADER_BYTES, WAVE_HIT_BYTES, WAVE_PATH_BYTES, WAVE_QUEUE_BYTES,
    WAVE_SHADOW_RAY_BYTES,
};
use crate::scene::SceneBindGroupLayout;
use crate::scene::features::{InstanceLevel, SceneFeatures};
use crate::shaders::TraceShaders;
use crate::view::accumulation::ViewLayouts;
use bevy::core_pipeline::FullscreenShader;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::render_resource::{
    BindGroupLayoutDescriptor, BindGroupLayoutEntries, CachedComputePipelineId,
    CachedRenderPipelineId, ColorTargetState, ColorWrites, ComputePipeline,
    ComputePipelineDescriptor, FragmentState, PipelineCache, RenderPipeline,
    RenderPipelineDescriptor, ShaderStages, StorageTextureAccess, TextureFormat,
    binding_types::{storage_buffer_sized, texture_storage_2d},
};
use std::num::NonZeroU64;

/// The view-target format the compute resolve writes (`texture_storage_2d<rgba16float, write>`
/// in `resolve.wgsl`): the HDR format [`crate::PathTracer`] asks for.
pub(crate) const STORAGE_RESOLVE_FORMAT: TextureFormat = TextureFormat::Rgba16Float;

/// What one set of trace kernels is compiled for: the scene's features, and whether the kernels
/// write the denoiser's guides at each pixel's first hit (a real-time view).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct KernelFeatures {
    pub scene: SceneFeatures,
    pub guides: bool,
}

impl KernelFeatures {
    fn shader_defs(&self) -> Vec<bevy::shader::ShaderDefVal> {
        let mut defs = self.scene.shader_defs();
        if self.guides {
            defs.push("GUIDES".into());
        }
        defs
    }
}

/// What the resolve reads: the accumulated samples, or a denoised image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum ResolveSource {
    Accumulation,
    Display,
}

impl ResolveSource {
    fn index(self) -> usize {
        self as usize
    }

    fn shader_defs(self) -> Vec<bevy::shader::ShaderDefVal> {
        match self {
            ResolveSource::Accumulation => vec![],
            ResolveSource::Display => vec!["DISPLAY_TEXTURE".into()],
        }
    }
}

/// The wavefront schedule's six kernels (`wavefront.wgsl`): their pipeline ids for one set of
/// scene features, or the compiled pipelines a frame dispatches.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WaveKernels<T> {
    pub generate: T,
    pub trace: T,
    pub shade: T,
    pub advance: T,
    pub gather: T,
    pub next: T,
}

/// The wavefront kernels' pipeline ids.
pub(crate) type WavePipelines = WaveKernels<CachedComputePipelineId>;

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
    pub(crate) fn try_map<U>(&self, mut f: impl FnMut(T) -> Option<U>) -> Option<WaveKernels<U>> {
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

/// The pipelines, their layouts, and the shaders they are made from.
#[derive(Resource)]
pub(crate) struct PathTracePipelines {
    /// Group 0 of every kernel that traces rays: the scene.
    pub scene_layout: BindGroupLayoutDescriptor,
    /// Group 1 of every trace kernel: the view (`view::accumulation`).
    pub(crate) view_layout: BindGroupLayoutDescriptor,
    /// Group 2 of the wavefront kernels: the paths in flight (`trace::wavefront`).
    pub(crate) wave_layout: BindGroupLayoutDescriptor,
    /// Group 3 of the wavefront kernels that write the indirect arguments.
    pub(crate) wave_args_layout: BindGroupLayoutDescriptor,
    /// Group 0 of the resolve, for each [`ResolveSource`] (`view::accumulation`).
    resolve_layouts: [BindGroupLayoutDescriptor; 2],
    /// The view target as a storage texture, the compute resolve's second group.
    pub(crate) resolve_target_layout: BindGroupLayoutDescriptor,
    megakernel: HashMap<KernelFeatures, CachedComputePipelineId>,
    wave: HashMap<KernelFeatures, WavePipelines>,
    resolve: HashMap<(TextureFormat, ResolveSource), CachedRenderPipelineId>,
    /// The compute resolve, for [`STORAGE_RESOLVE_FORMAT`] targets with storage usage, for each
    /// [`ResolveSource`].
    resolve_storage: [Option<CachedComputePipelineId>; 2],
    shaders: TraceShaders,
    fullscreen: FullscreenShader,
}

impl PathTracePipelines {
    /// Queues the megakernel for `features` unless it already is.
    fn queue_megakernel(
        &mut self,
        cache: &PipelineCache,
        features: KernelFeatures,
    ) -> CachedComputePipelineId {
        let (scene, view, shader) = (&self.scene_layout, &self.view_layout, &self.shaders);
        *self.megakernel.entry(features).or_insert_with(|| {
            cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("path_tracer_trace_pipeline".into()),
                layout: vec![scene.clone(), view.clone()],
                shader: shader.path_trace.clone(),
                shader_defs: features.shader_defs(),
                entry_point: Some("path_trace".into()),
                ..default()
            })
        })
    }

    /// Queues the wavefront schedule's kernels for `features` unless they already are: only
    /// views that use the schedule compile them.
    fn queue_wave(&mut self, cache: &PipelineCache, features: KernelFeatures) -> WavePipelines {
        if let Some(p) = self.wave.get(&features) {
            return *p;
        }
        let mut shader_defs = features.shader_defs();
        shader_defs.push("WAVEFRONT".into());
        let queue = |entry_point: &'static str| {
            let mut layout = vec![
                self.scene_layout.clone(),
                self.view_layout.clone(),
                self.wave_layout.clone(),
            ];
            // Only the kernels that write the indirect arguments bind them.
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
    pub(crate) fn trace_features(
        &mut self,
        cache: &PipelineCache,
        features: KernelFeatures,
        wavefront: bool,
    ) -> Option<KernelFeatures> {
        if wavefront {
            self.queue_wave(cache, features);
        } else {
            self.queue_megakernel(cache, features);
        }
        let ready = |f: KernelFeatures| {
            if wavefront {
                self.wave_pipelines(cache, f).is_some()
            } else {
                self.megakernel_pipeline(cache, f).is_some()
            }
        };
        let tree = KernelFeatures {
            scene: SceneFeatures {
                instances: InstanceLevel::Tree,
                ..features.scene
            },
            ..features
        };
        [features, tree].into_iter().find(|&f| ready(f))
    }

    /// The compiled megakernel for `features`, if queued and ready.
    pub(crate) fn megakernel_pipeline<'a>(
        &self,
        cache: &'a PipelineCache,
        features: KernelFeatures,
    ) -> Option<&'a ComputePipeline> {
        cache.get_compute_pipeline(*self.megakernel.get(&features)?)
    }

    /// The compiled wavefront kernels for `features`, if queued and all ready.
    pub(crate) fn wave_pipelines<'a>(
        &self,
        cache: &'a PipelineCache,
        features: KernelFeatures,
    ) -> Option<WaveKernels<&'a ComputePipeline>> {
        self.wave
            .get(&features)?
            .try_map(|id| cache.get_compute_pipeline(id))
    }

    /// Every queued compute pipeline, for error reporting.
    pub(crate) fn all_compute_pipelines(
        &self,
    ) -> impl Iterator<Item = CachedComputePipelineId> + '_ {
        self.megakernel
            .values()
            .copied()
            .chain(self.wave.values().flat_map(|p| p.all()))
            .chain(self.resolve_storage.into_iter().flatten())
    }

    /// Queues the resolve pipelines for `format` and `source` unless they already are: the
    /// fragment one, and for [`STORAGE_RESOLVE_FORMAT`] the compute one.
    pub(crate) fn queue_resolve(
        &mut self,
        cache: &PipelineCache,
        format: TextureFormat,
        source: ResolveSource,
    ) {
        let layout = self.resolve_layouts[source.index()].clone();
        let storage = &mut self.resolve_storage[source.index()];
        if format == STORAGE_RESOLVE_FORMAT && storage.is_none() {
            let mut shader_defs = source.shader_defs();
            shader_defs.push("RESOLVE_TO_STORAGE".into());
            *storage = Some(cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some("path_tracer_resolve_storage_pipeline".into()),
                layout: vec![layout.clone(), self.resolve_target_layout.clone()],
                shader: self.shaders.resolve.clone(),
                shader_defs,
                entry_point: Some("resolve_to_storage".into()),
                ..default()
            }));
        }
        if self.resolve.contains_key(&(format, source)) {
            return;
        }
        let id = cache.queue_render_pipeline(RenderPipelineDescriptor {
            label: Some("path_tracer_resolve_pipeline".into()),
            layout: vec![layout],
            vertex: self.fullscreen.to_vertex_state(),
            fragment: Some(FragmentState {
                shader: self.shaders.resolve.clone(),
                shader_defs: source.shader_defs(),
                entry_point: Some("resolve".into()),
                targets: vec![Some(ColorTargetState {
                    format,
                    blend: None,
                    write_mask: ColorWrites::ALL,
                })],
            }),
            ..default()
        });
        self.resolve.insert((format, source), id);
    }

    /// The compiled resolve pipeline for `format` and `source`, once ready.
    pub(crate) fn resolve_pipeline<'a>(
        &self,
        cache: &'a PipelineCache,
        format: TextureFormat,
        source: ResolveSource,
    ) -> Option<&'a RenderPipeline> {
        cache.get_render_pipeline(*self.resolve.get(&(format, source))?)
    }

    /// The compiled compute resolve for `source`, once ready.
    pub(crate) fn resolve_storage_pipeline<'a>(
        &self,
        cache: &'a PipelineCache,
        source: ResolveSource,
    ) -> Option<&'a ComputePipeline> {
        cache.get_compute_pipeline(self.resolve_storage[source.index()]?)
    }
}

/// The wavefront schedule's paths in flight (group 2) and its indirect arguments (group 3).
fn wave_layouts() -> (BindGroupLayoutDescriptor, BindGroupLayoutDescriptor) {
    let sized = |bytes: u64| storage_buffer_sized(false, NonZeroU64::new(bytes));
    let wave = BindGroupLayoutDescriptor::new(
        "path_tracer_wave_bind_group_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                sized(WAVE_CONTROL_HEADER_BYTES + WAVE_QUEUE_BYTES),
                sized(WAVE_PATH_BYTES),
                sized(WAVE_HIT_BYTES),
                sized(WAVE_SHADOW_RAY_BYTES),
            ),
        ),
    );
    let args = BindGroupLayoutDescriptor::new(
        "path_tracer_wave_args_bind_group_layout",
        &BindGroupLayoutEntries::single(ShaderStages::COMPUTE, sized(WAVE_ARGS_BYTES)),
    );
    (wave, args)
}

/// Creates the pipelines' layouts and queues the plainest scene's megakernel, which compiles
/// while the first scene is still being extracted.
pub(crate) fn init_path_trace_pipelines(
    mut commands: Commands,
    pipeline_cache: Res<PipelineCache>,
    scene_layout: Res<SceneBindGroupLayout>,
    view_layouts: Res<ViewLayouts>,
    shaders: Res<TraceShaders>,
    fullscreen: Res<FullscreenShader>,
) {
    let (wave_layout, wave_args_layout) = wave_layouts();
    let resolve_target_layout = BindGroupLayoutDescriptor::new(
        "path_tracer_resolve_target_bind_group_layout",
        &BindGroupLayoutEntries::single(
            ShaderStages::COMPUTE,
            texture_storage_2d(STORAGE_RESOLVE_FORMAT, StorageTextureAccess::WriteOnly),
        ),
    );
    let mut pipelines = PathTracePipelines {
        scene_layout: scene_layout.0.clone(),
        view_layout: view_layouts.view.clone(),
        wave_layout,
        wave_args_layout,
        resolve_layouts: [
            view_layouts.resolve.clone(),
            view_layouts.resolve_display.clone(),
        ],
        resolve_target_layout,
        megakernel: HashMap::default(),
        wave: HashMap::default(),
        resolve: HashMap::default(),
        resolve_storage: [None; 2],
        shaders: shaders.clone(),
        fullscreen: fullscreen.clone(),
    };
    let plainest = KernelFeatures {
        scene: SceneFeatures::default(),
        guides: false,
    };
    pipelines.queue_megakernel(&pipeline_cache, plainest);
    commands.insert_resource(pipelines);
}
