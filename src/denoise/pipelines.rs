//! The denoiser's six compute pipelines and their bind-group layouts, queued when a view first
//! denoises, so that apps without real-time views compile none of them.

use super::gpu_types::{GpuDenoiseParams, GpuInstanceMotion};
use crate::gpu_types::GpuAccumulatedPixel;
use crate::gpu_types::bindings::{read_only_storage, uniform};
use bevy::prelude::*;
use bevy::render::render_resource::{
    BindGroupLayoutDescriptor, BindGroupLayoutEntries, CachedComputePipelineId, ComputePipeline,
    ComputePipelineDescriptor, PipelineCache, ShaderStages, StorageTextureAccess, TextureFormat,
    TextureSampleType,
    binding_types::{texture_2d, texture_storage_2d},
};

/// Illumination with its variance, moments, history and the image shown.
pub(crate) const FILTER_FORMAT: TextureFormat = TextureFormat::Rgba32Float;
/// The denoiser's own guide of each pixel: distance, normal, object (`Guide` in `denoise.wgsl`).
pub(crate) const DENOISE_GUIDE_FORMAT: TextureFormat = TextureFormat::Rgba32Uint;

/// The denoiser's shaders.
#[derive(Resource, Clone)]
pub(crate) struct DenoiseShaders {
    pub temporal: Handle<Shader>,
    pub variance: Handle<Shader>,
    pub atrous: Handle<Shader>,
    pub taa: Handle<Shader>,
}

/// The layouts of the denoiser's bind groups.
#[derive(Clone)]
pub(crate) struct DenoiseLayouts {
    /// Group 0 of both temporal passes: the constants, this frame's samples and guides, the
    /// instances' motion and the previous frame's guides, history and moments.
    pub temporal_inputs: BindGroupLayoutDescriptor,
    /// Group 1 of the tile pass: the tiles it writes.
    pub tiles: BindGroupLayoutDescriptor,
    /// Group 1 of the temporal pass: the tiles, and what it writes.
    pub temporal_outputs: BindGroupLayoutDescriptor,
    /// Group 0 of the firefly and variance passes.
    pub variance: BindGroupLayoutDescriptor,
    /// Group 0 of each à-trous iteration.
    pub atrous: BindGroupLayoutDescriptor,
    /// Group 0 of the temporal anti-aliasing pass: the constants, the filter's image, the
    /// previous image shown, this frame's guides, the motion, this and the previous frame's
    /// denoiser guides, and the image it writes.
    pub taa: BindGroupLayoutDescriptor,
}

impl Default for DenoiseLayouts {
    fn default() -> Self {
        let float = || texture_2d(TextureSampleType::Float { filterable: false });
        let uint = || texture_2d(TextureSampleType::Uint);
        let write = |format| texture_storage_2d(format, StorageTextureAccess::WriteOnly);
        let compute = ShaderStages::COMPUTE;
        let layout = BindGroupLayoutDescriptor::new;
        Self {
            temporal_inputs: layout(
                "path_tracer_denoise_temporal_inputs_layout",
                &BindGroupLayoutEntries::sequential(
                    compute,
                    (
                        uniform::<GpuDenoiseParams>(),
                        read_only_storage::<GpuAccumulatedPixel>(),
                        float(),
                        uint(),
                        float(),
                        read_only_storage::<GpuInstanceMotion>(),
                        uint(),
                        float(),
                        float(),
                    ),
                ),
            ),
            tiles: layout(
                "path_tracer_denoise_tiles_layout",
                &BindGroupLayoutEntries::single(compute, write(FILTER_FORMAT)),
            ),
            temporal_outputs: layout(
                "path_tracer_denoise_temporal_outputs_layout",
                &BindGroupLayoutEntries::sequential(
                    compute,
                    (
                        float(),
                        write(FILTER_FORMAT),
                        write(FILTER_FORMAT),
                        write(DENOISE_GUIDE_FORMAT),
                    ),
                ),
            ),
            variance: layout(
                "path_tracer_denoise_variance_layout",
                &BindGroupLayoutEntries::sequential(
                    compute,
                    (
                        uniform::<GpuDenoiseParams>(),
                        float(),
                        float(),
                        uint(),
                        write(FILTER_FORMAT),
                        float(),
                    ),
                ),
            ),
            atrous: layout(
                "path_tracer_denoise_atrous_layout",
                &BindGroupLayoutEntries::sequential(
                    compute,
                    (
                        uniform::<GpuDenoiseParams>(),
                        float(),
                        uint(),
                        uint(),
                        float(),
                        write(FILTER_FORMAT),
                        write(FILTER_FORMAT),
                        write(FILTER_FORMAT),
                        float(),
                    ),
                ),
            ),
            taa: layout(
                "path_tracer_denoise_taa_layout",
                &BindGroupLayoutEntries::sequential(
                    compute,
                    (
                        uniform::<GpuDenoiseParams>(),
                        float(),
                        float(),
                        float(),
                        uint(),
                        read_only_storage::<GpuInstanceMotion>(),
                        uint(),
                        uint(),
                        write(FILTER_FORMAT),
                    ),
                ),
            ),
        }
    }
}

/// The pipelines' ids once queued.
#[derive(Clone, Copy)]
struct DenoisePipelineIds {
    tiles: CachedComputePipelineId,
    temporal: CachedComputePipelineId,
    fireflies: CachedComputePipelineId,
    variance: CachedComputePipelineId,
    atrous: CachedComputePipelineId,
    taa: CachedComputePipelineId,
}

/// The compiled pipelines a frame dispatches.
pub(crate) struct DenoiseKernels<'a> {
    pub tiles: &'a ComputePipeline,
    pub temporal: &'a ComputePipeline,
    pub fireflies: &'a ComputePipeline,
    pub variance: &'a ComputePipeline,
    pub atrous: &'a ComputePipeline,
    pub taa: &'a ComputePipeline,
}

/// The denoiser's layouts and pipelines.
#[derive(Resource)]
pub(crate) struct DenoisePipelines {
    pub(crate) layouts: DenoiseLayouts,
    shaders: DenoiseShaders,
    ids: Option<DenoisePipelineIds>,
}

impl DenoisePipelines {
    pub(crate) fn new(shaders: DenoiseShaders) -> Self {
        Self {
            layouts: DenoiseLayouts::default(),
            shaders,
            ids: None,
        }
    }

    /// Queues the pipelines unless they already are; whether all have compiled.
    pub(crate) fn queue(&mut self, cache: &PipelineCache) -> bool {
        let ids = *self.ids.get_or_insert_with(|| {
            let l = &self.layouts;
            let queue = |label: &'static str,
                         layout: Vec<_>,
                         shader: &Handle<Shader>,
                         entry: &'static str,
                         defs: Vec<bevy::shader::ShaderDefVal>| {
                cache.queue_compute_pipeline(ComputePipelineDescriptor {
                    label: Some(label.into()),
                    layout,
                    shader: shader.clone(),
                    shader_defs: defs,
                    entry_point: Some(entry.into()),
                    ..default()
                })
            };
            let s = &self.shaders;
            DenoisePipelineIds {
                tiles: queue(
                    "path_tracer_denoise_tiles_pipeline",
                    vec![l.temporal_inputs.clone(), l.tiles.clone()],
                    &s.temporal,
                    "denoise_tiles",
                    vec!["TILES".into()],
                ),
                temporal: queue(
                    "path_tracer_denoise_temporal_pipeline",
                    vec![l.temporal_inputs.clone(), l.temporal_outputs.clone()],
                    &s.temporal,
                    "denoise_temporal",
                    vec![],
                ),
                fireflies: queue(
                    "path_tracer_denoise_fireflies_pipeline",
                    vec![l.variance.clone()],
                    &s.variance,
                    "denoise_fireflies",
                    vec![],
                ),
                variance: queue(
                    "path_tracer_denoise_variance_pipeline",
                    vec![l.variance.clone()],
                    &s.variance,
                    "denoise_variance",
                    vec![],
                ),
                atrous: queue(
                    "path_tracer_denoise_atrous_pipeline",
                    vec![l.atrous.clone()],
                    &s.atrous,
                    "denoise_atrous",
                    vec![],
                ),
                taa: queue(
                    "path_tracer_denoise_taa_pipeline",
                    vec![l.taa.clone()],
                    &s.taa,
                    "denoise_taa",
                    vec![],
                ),
            }
        });
        self.kernels_of(cache, ids).is_some()
    }

    /// The compiled pipelines, once all are.
    pub(crate) fn kernels<'a>(&self, cache: &'a PipelineCache) -> Option<DenoiseKernels<'a>> {
        self.kernels_of(cache, self.ids?)
    }

    fn kernels_of<'a>(
        &self,
        cache: &'a PipelineCache,
        ids: DenoisePipelineIds,
    ) -> Option<DenoiseKernels<'a>> {
        Some(DenoiseKernels {
            tiles: cache.get_compute_pipeline(ids.tiles)?,
            temporal: cache.get_compute_pipeline(ids.temporal)?,
            fireflies: cache.get_compute_pipeline(ids.fireflies)?,
            variance: cache.get_compute_pipeline(ids.variance)?,
            atrous: cache.get_compute_pipeline(ids.atrous)?,
            taa: cache.get_compute_pipeline(ids.taa)?,
        })
    }

    /// Every queued pipeline, for error reporting.
    pub(crate) fn all(&self) -> impl Iterator<Item = CachedComputePipelineId> + '_ {
        self.ids.iter().flat_map(|i| {
            [
                i.tiles,
                i.temporal,
                i.fireflies,
                i.variance,
                i.atrous,
                i.taa,
            ]
        })
    }
}
