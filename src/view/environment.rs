//! What escaping rays see: an equirectangular HDR image given with [`PathTracedEnvironment`],
//! Bevy's `GeneratedEnvironmentMapLight`, `EnvironmentMapLight` or `Skybox` cubemap converted to
//! one, or else the camera's clear colour. The image is decoded in the main world when it (or
//! its intensity) changes, and uploaded per view with its sampling tables (`environment.wgsl`).

use super::environment_map::EnvironmentMap;
use crate::gpu_types::GpuEnvironment;
use crate::settings::PathTracedEnvironment;
use bevy::ecs::entity::{EntityHashMap, EntityHashSet};
use bevy::platform::collections::HashSet;
use bevy::prelude::*;
use bevy::render::render_resource::{
    Buffer, BufferInitDescriptor, BufferUsages, Extent3d, TextureDataOrder, TextureDescriptor,
    TextureDimension, TextureFormat, TextureUsages, TextureView, TextureViewDescriptor,
};
use bevy::render::renderer::{RenderDevice, RenderQueue};
use std::sync::Arc;

/// The environment image of a path-traced camera, decoded in the main world. `version` changes
/// whenever the map does.
#[derive(Component, Clone)]
pub(crate) struct ExtractedEnvironment {
    pub map: Arc<EnvironmentMap>,
    pub rotation: Quat,
    pub version: u64,
}

/// The environment components a camera may carry, in order of precedence.
pub(crate) type EnvironmentSources<'a> = (
    Option<&'a PathTracedEnvironment>,
    Option<&'a bevy::light::GeneratedEnvironmentMapLight>,
    Option<&'a bevy::light::EnvironmentMapLight>,
    Option<&'a bevy::light::Skybox>,
);

/// Where a camera's environment comes from, in order of precedence: the path tracer's own
/// equirectangular [`PathTracedEnvironment`], then Bevy's `GeneratedEnvironmentMapLight` (whose
/// source cubemap is on the CPU unless the GPU writes it, where the `EnvironmentMapLight` Bevy
/// filters from it lives on the GPU only), then `EnvironmentMapLight` (what lights the raster
/// image), then its `Skybox` (what raster shows behind everything). Returns the image, its
/// radiance scale, its rotation and whether it is a cubemap.
fn environment_source(
    (traced, generated, light, skybox): EnvironmentSources,
) -> Option<(AssetId<Image>, f32, Quat, bool)> {
    if let Some(e) = traced {
        return Some((e.image.id(), e.intensity, e.rotation, false));
    }
    if let Some(g) = generated {
        return Some((g.environment_map.id(), g.intensity, g.rotation, true));
    }
    if let Some(l) = light {
        return Some((l.specular_map.id(), l.intensity, l.rotation, true));
    }
    skybox.and_then(|s| Some((s.image.as_ref()?.id(), s.brightness, s.rotation, true)))
}

/// A camera's decoded environment image, kept until the image or its intensity changes.
struct CachedEnvironment {
    image: AssetId<Image>,
    intensity: f32,
    cubemap: bool,
    extracted: ExtractedEnvironment,
}

/// Each path-traced camera's decoded environment, and the cameras already warned about.
#[derive(Default)]
pub(crate) struct EnvironmentCache {
    cameras: EntityHashMap<CachedEnvironment>,
    versions: u64,
    warned: EntityHashSet,
}

impl EnvironmentCache {
    /// The environment `camera` traces this frame, decoding its image where it is new or
    /// changed (`changed_images`), or `None` for the clear colour. An unusable environment is
    /// named in a warning once.
    pub(crate) fn extract(
        &mut self,
        camera: Entity,
        sources: EnvironmentSources,
        images: &Assets<Image>,
        changed_images: &HashSet<AssetId<Image>>,
    ) -> Option<ExtractedEnvironment> {
        let Some((id, intensity, rotation, cubemap)) = environment_source(sources) else {
            self.cameras.remove(&camera);
            return None;
        };
        // NaN is unequal to itself, so a NaN intensity would also look changed in every frame.
        if !(intensity.is_finite() && intensity >= 0.0 && rotation.is_finite()) {
            if self.warned.insert(camera) {
                warn!(
                    "path tracer: camera {camera}'s environment is unusable (intensity \
                     {intensity}, rotation {rotation}: each must be finite, the intensity \
                     non-negative); escaping rays see the clear colour"
                );
            }
            self.cameras.remove(&camera);
            return None;
        }
        let stale = self.cameras.get(&camera).is_none_or(|c| {
            c.image != id
                || c.intensity != intensity
                || c.cubemap != cubemap
                || changed_images.contains(&id)
        });
        if stale {
            self.cameras.remove(&camera);
            self.decode(camera, id, intensity, rotation, cubemap, images);
        }
        let cached = self.cameras.get_mut(&camera)?;
        cached.extracted.rotation = rotation;
        Some(cached.extracted.clone())
    }

    /// Decodes image `id` for `camera`. While it is still loading, the clear colour stands in
    /// until it arrives.
    fn decode(
        &mut self,
        camera: Entity,
        id: AssetId<Image>,
        intensity: f32,
        rotation: Quat,
        cubemap: bool,
        images: &Assets<Image>,
    ) {
        let Some(image) = images.get(id) else {
            return;
        };
        let decoded = if image
            .texture_descriptor
            .usage
            .contains(TextureUsages::STORAGE_BINDING)
        {
            // Bevy's atmosphere renders its sky into such an image, whose CPU copy stays as it
            // was created (black).
            Err(
                "it is written on the GPU (by an atmosphere, say), so its pixels on the CPU \
                 are not what raster shows"
                    .to_string(),
            )
        } else if cubemap {
            EnvironmentMap::from_cubemap(image, intensity)
        } else {
            EnvironmentMap::from_image(image, intensity)
        };
        match decoded {
            Err(reason) => {
                if self.warned.insert(camera) {
                    warn!(
                        "path tracer: camera {camera}'s environment image {id} is unusable \
                         ({reason}); escaping rays see the clear colour"
                    );
                }
            }
            Ok(map) => {
                self.versions += 1;
                let extracted = ExtractedEnvironment {
                    map: Arc::new(map),
                    rotation,
                    version: self.versions,
                };
                let cached = CachedEnvironment {
                    image: id,
                    intensity,
                    cubemap,
                    extracted,
                };
                self.cameras.insert(camera, cached);
            }
        }
    }

    /// Forgets `camera`'s environment (it stopped path tracing).
    pub(crate) fn remove(&mut self, camera: Entity) {
        self.cameras.remove(&camera);
    }
}

/// Which environment a view's GPU objects hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum EnvironmentKey {
    Image {
        version: u64,
        rotation: Quat,
    },
    /// The clear colour, as uniform radiance.
    Uniform(Vec3),
}

/// A view's environment on the GPU: the uniform block and the radiance and CDF textures
/// (bindings 2–4 of the view bind group).
pub(crate) struct EnvironmentGpu {
    pub key: EnvironmentKey,
    /// Whether the environment is light-sampled (it has radiance), so path vertices queue a
    /// shadow ray towards it.
    pub sampled: bool,
    pub uniform: Buffer,
    pub radiance: TextureView,
    pub cdf: TextureView,
}

impl EnvironmentGpu {
    /// Uploads `environment`, or the clear colour `background` as uniform radiance.
    pub(crate) fn new(
        device: &RenderDevice,
        queue: &RenderQueue,
        key: EnvironmentKey,
        environment: Option<&ExtractedEnvironment>,
        background: Vec3,
    ) -> Self {
        let uniform_map;
        let (map, rotation) = match environment {
            Some(e) => (&*e.map, e.rotation),
            None => {
                uniform_map = EnvironmentMap::uniform(background);
                (&uniform_map, Quat::IDENTITY)
            }
        };
        let gpu: GpuEnvironment = map.gpu(rotation);
        let uniform = device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("path_tracer_environment"),
            contents: bytemuck::bytes_of(&gpu),
            usage: BufferUsages::UNIFORM,
        });
        let radiance = float_texture(
            (device, queue),
            "path_tracer_environment_radiance",
            map.size,
            TextureFormat::Rgba32Float,
            bytemuck::cast_slice(&map.radiance),
        );
        let cdf = float_texture(
            (device, queue),
            "path_tracer_environment_cdf",
            UVec2::new(map.cdf_width, map.size.y + 1),
            TextureFormat::R32Float,
            bytemuck::cast_slice(&map.cdf),
        );
        Self {
            key,
            sampled: gpu.total > 0.0,
            uniform,
            radiance,
            cdf,
        }
    }
}

fn float_texture(
    (device, queue): (&RenderDevice, &RenderQueue),
    label: &'static str,
    size: UVec2,
    format: TextureFormat,
    data: &[u8],
) -> TextureView {
    device
        .create_texture_with_data(
            queue,
            &TextureDescriptor {
                label: Some(label),
                size: Extent3d {
                    width: size.x,
                    height: size.y,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: TextureDimension::D2,
                format,
                usage: TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            TextureDataOrder::LayerMajor,
            data,
        )
        .create_view(&TextureViewDescriptor::default())
}
