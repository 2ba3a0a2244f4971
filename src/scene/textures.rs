//! Material textures for the shader: every image decoded to rgba8 on the CPU and packed into the
//! layers of one `texture_2d_array`, which `textures.wgsl` reads with `textureLoad`.
//!
//! One array instead of one binding per texture keeps the bind group within WebGPU's default
//! limits (16 sampled textures a stage, no binding arrays) whatever the scene holds: hundreds of
//! textures of mixed sizes pack into a few layers. Filtering and address modes are the shader's
//! work, per texture, so texels of neighbours never bleed into each other and no gutters are
//! needed. sRGB images keep their encoding and are decoded per texel before filtering, as the
//! GPU does for `*Srgb` formats.

use crate::gpu_types::{
    ADDRESS_CLAMP, ADDRESS_MIRROR, ADDRESS_REPEAT, GpuTextureRef, TEXTURE_ADDRESS_U_SHIFT,
    TEXTURE_ADDRESS_V_SHIFT, TEXTURE_NEAREST, TEXTURE_PRESENT, TEXTURE_SRGB, TEXTURE_TWO_CHANNEL,
};
use bevy::image::{ImageAddressMode, ImageFilterMode, ImageSampler, ImageSamplerDescriptor};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::render_resource::{
    Extent3d, Origin3d, TexelCopyBufferLayout, TexelCopyTextureInfo, TextureAspect,
    TextureDescriptor, TextureDimension, TextureFormat, TextureUsages, TextureView,
    TextureViewDescriptor, TextureViewDimension,
};
use bevy::render::renderer::{RenderDevice, RenderQueue};
use std::fmt;

/// Side of an atlas layer, unless the device allows less; larger images are halved to fit.
pub(crate) const MAX_LAYER_SIZE: u32 = 4096;

/// An image ready for the atlas: rgba8 texels and how the shader samples them.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct DecodedTexture {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<u8>,
    /// `TextureRef` flags except `TEXTURE_PRESENT`: address modes, filter, sRGB, two channels.
    pub flags: u32,
}

/// Why an image cannot be used as a material texture.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum TextureError {
    /// The image's texels were not kept on the CPU (`RenderAssetUsages::RENDER_WORLD` only).
    NoData,
    /// Block-compressed and other formats the tracer does not decode.
    Format(TextureFormat),
    /// Arrays, cubemaps and 3D images.
    NotTwoDimensional,
    /// Zero-sized, or the data is shorter than the size says.
    Size {
        width: u32,
        height: u32,
        bytes: usize,
    },
}

impl fmt::Display for TextureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoData => write!(
                f,
                "its texels are not kept in the main world (give it RenderAssetUsages::MAIN_WORLD)"
            ),
            Self::Format(format) => write!(f, "its format {format:?} is not decoded"),
            Self::NotTwoDimensional => write!(f, "it is not a single 2D image"),
            Self::Size {
                width,
                height,
                bytes,
            } => write!(f, "it is {width}×{height} with {bytes} bytes of data"),
        }
    }
}

fn address_mode(mode: ImageAddressMode) -> u32 {
    match mode {
        ImageAddressMode::Repeat => ADDRESS_REPEAT,
        ImageAddressMode::MirrorRepeat => ADDRESS_MIRROR,
        ImageAddressMode::ClampToEdge | ImageAddressMode::ClampToBorder => ADDRESS_CLAMP,
    }
}

/// The sampler flags of `image`, with `default` standing in for `ImageSampler::Default` (the
/// app's `ImagePlugin` setting).
fn sampler_flags(image: &Image, default: &ImageSamplerDescriptor) -> u32 {
    let descriptor = match &image.sampler {
        ImageSampler::Default => default,
        ImageSampler::Descriptor(d) => d,
    };
    let mut flags = (address_mode(descriptor.address_mode_u) << TEXTURE_ADDRESS_U_SHIFT)
        | (address_mode(descriptor.address_mode_v) << TEXTURE_ADDRESS_V_SHIFT);
    if descriptor.mag_filter == ImageFilterMode::Nearest {
        flags |= TEXTURE_NEAREST;
    }
    flags
}

/// Decodes the first layer and mip level of `image` into rgba8.
pub(crate) fn decode_texture(
    image: &Image,
    default_sampler: &ImageSamplerDescriptor,
) -> Result<DecodedTexture, TextureError> {
    let descriptor = &image.texture_descriptor;
    if descriptor.dimension != TextureDimension::D2 || descriptor.size.depth_or_array_layers != 1 {
        return Err(TextureError::NotTwoDimensional);
    }
    let format = descriptor.format;
    if image.is_compressed() {
        return Err(TextureError::Format(format));
    }
    let data = image.data.as_ref().ok_or(TextureError::NoData)?;
    let (width, height) = (descriptor.size.width, descriptor.size.height);
    let texel_count = (width as usize) * (height as usize);
    let size_error = || TextureError::Size {
        width,
        height,
        bytes: data.len(),
    };
    if width == 0 || height == 0 {
        return Err(size_error());
    }
    let mut flags = sampler_flags(image, default_sampler);
    let texels = match format {
        TextureFormat::Rgba8Unorm | TextureFormat::Rgba8UnormSrgb => {
            data.get(..texel_count * 4).ok_or_else(size_error)?.to_vec()
        }
        TextureFormat::Bgra8Unorm | TextureFormat::Bgra8UnormSrgb => data
            .get(..texel_count * 4)
            .ok_or_else(size_error)?
            .chunks_exact(4)
            .flat_map(|p| [p[2], p[1], p[0], p[3]])
            .collect(),
        TextureFormat::R8Unorm => data
            .get(..texel_count)
            .ok_or_else(size_error)?
            .iter()
            .flat_map(|&r| [r, r, r, 255])
            .collect(),
        TextureFormat::Rg8Unorm => {
            flags |= TEXTURE_TWO_CHANNEL;
            data.get(..texel_count * 2)
                .ok_or_else(size_error)?
                .chunks_exact(2)
                .flat_map(|p| [p[0], p[1], 0, 255])
                .collect()
        }
        _ => {
            // Everything else Bevy can read texel by texel, in linear values.
            if image.get_color_at(0, 0).is_err() {
                return Err(TextureError::Format(format));
            }
            let mut texels = Vec::with_capacity(texel_count * 4);
            for y in 0..height {
                for x in 0..width {
                    let c = image
                        .get_color_at(x, y)
                        .map_err(|_| TextureError::Format(format))?
                        .to_linear();
                    texels.extend(
                        [c.red, c.green, c.blue, c.alpha]
                            .map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8),
                    );
                }
            }
            if matches!(format, TextureFormat::Rg16Unorm | TextureFormat::Rg16Float) {
                flags |= TEXTURE_TWO_CHANNEL;
            }
            return Ok(DecodedTexture {
                width,
                height,
                texels,
                flags,
            });
        }
    };
    if format.is_srgb() {
        flags |= TEXTURE_SRGB;
    }
    Ok(DecodedTexture {
        width,
        height,
        texels,
        flags,
    })
}

/// Halves a texture with a 2×2 box filter (in the stored encoding), for images larger than an
/// atlas layer.
fn halve(t: &DecodedTexture) -> DecodedTexture {
    let (w, h) = ((t.width / 2).max(1), (t.height / 2).max(1));
    let mut texels = Vec::with_capacity((w * h * 4) as usize);
    for y in 0..h {
        for x in 0..w {
            for c in 0..4 {
                let mut sum = 0u32;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let sx = (2 * x + dx).min(t.width - 1);
                    let sy = (2 * y + dy).min(t.height - 1);
                    sum += t.texels[((sy * t.width + sx) * 4 + c) as usize] as u32;
                }
                texels.push(((sum + 2) / 4) as u8);
            }
        }
    }
    DecodedTexture {
        width: w,
        height: h,
        texels,
        flags: t.flags,
    }
}

/// Where each texture went: layer and offset in the array.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct AtlasLayout {
    pub layer_size: u32,
    pub layers: u32,
    /// For each input texture, its placement, or `None` when the array ran out of layers.
    pub placements: Vec<Option<(u32, UVec2)>>,
}

/// Packs rectangles of `sizes` into square layers of side `layer_size`, at most `max_layers`.
/// Tallest first into the first layer with room (guillotine allocation per layer).
pub(crate) fn pack(sizes: &[UVec2], layer_size: u32, max_layers: u32) -> AtlasLayout {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse((sizes[i].y, sizes[i].x)));
    let side = layer_size as i32;
    let mut allocators: Vec<guillotiere::AtlasAllocator> = Vec::new();
    let mut placements = vec![None; sizes.len()];
    for i in order {
        let request = guillotiere::size2(sizes[i].x as i32, sizes[i].y as i32);
        let mut placed = None;
        for (layer, allocator) in allocators.iter_mut().enumerate() {
            if let Some(a) = allocator.allocate(request) {
                placed = Some((layer as u32, a.rectangle.min));
                break;
            }
        }
        if placed.is_none() && (allocators.len() as u32) < max_layers {
            let mut allocator = guillotiere::AtlasAllocator::new(guillotiere::size2(side, side));
            if let Some(a) = allocator.allocate(request) {
                placed = Some((allocators.len() as u32, a.rectangle.min));
            }
            allocators.push(allocator);
        }
        placements[i] = placed.map(|(layer, p)| (layer, UVec2::new(p.x as u32, p.y as u32)));
    }
    AtlasLayout {
        layer_size,
        layers: allocators.len().max(1) as u32,
        placements,
    }
}

/// The scene's material textures on the GPU: the atlas (binding 10 of the scene bind group),
/// rebuilt whenever a texture the scene uses is decoded, changed or dropped.
#[derive(Default)]
pub(crate) struct SceneTextures {
    pub atlas: Option<TextureAtlas>,
}

impl SceneTextures {
    /// Rebuilds the atlas if extraction changed the textures (or none exists yet); returns
    /// whether it did, which changes every material's texture references.
    pub(crate) fn update(
        &mut self,
        device: &RenderDevice,
        queue: &RenderQueue,
        textures: &HashMap<AssetId<Image>, Option<std::sync::Arc<DecodedTexture>>>,
        changed: bool,
    ) -> bool {
        if !changed && self.atlas.is_some() {
            return false;
        }
        let mut decoded: Vec<_> = textures
            .iter()
            .filter_map(|(id, t)| Some((*id, t.as_deref()?)))
            .collect();
        // A stable order packs the same scene the same way every time.
        decoded.sort_by_key(|(id, _)| format!("{id:?}"));
        self.atlas = Some(build_atlas(device, queue, &decoded));
        true
    }
}

/// The atlas on the GPU and where each image lies in it.
pub(crate) struct TextureAtlas {
    /// The array texture's view (which keeps the texture alive).
    pub view: TextureView,
    pub refs: HashMap<AssetId<Image>, GpuTextureRef>,
}

/// Packs and uploads `textures`. Images larger than a layer are halved until they fit, and
/// images beyond the device's layer limit are left out, each with a warning.
pub(crate) fn build_atlas(
    device: &RenderDevice,
    queue: &RenderQueue,
    textures: &[(AssetId<Image>, &DecodedTexture)],
) -> TextureAtlas {
    let limits = device.limits();
    let max_side = MAX_LAYER_SIZE.min(limits.max_texture_dimension_2d);
    let mut fitted: Vec<std::borrow::Cow<DecodedTexture>> = Vec::with_capacity(textures.len());
    for (id, t) in textures {
        let mut t = std::borrow::Cow::Borrowed(*t);
        if t.width > max_side || t.height > max_side {
            warn!(
                "path tracer: image {id} is {}×{}, larger than a {max_side}² atlas layer; it is \
                 traced at reduced resolution",
                t.width, t.height
            );
            while t.width > max_side || t.height > max_side {
                t = std::borrow::Cow::Owned(halve(&t));
            }
        }
        fitted.push(t);
    }
    let largest = fitted
        .iter()
        .map(|t| t.width.max(t.height))
        .max()
        .unwrap_or(1);
    let layer_size = largest.next_power_of_two().clamp(64, max_side);
    let sizes: Vec<UVec2> = fitted
        .iter()
        .map(|t| UVec2::new(t.width, t.height))
        .collect();
    let layout = pack(&sizes, layer_size, limits.max_texture_array_layers);

    let texture = device.create_texture(&TextureDescriptor {
        label: Some("path_tracer_texture_atlas"),
        size: Extent3d {
            width: layer_size,
            height: layer_size,
            depth_or_array_layers: layout.layers,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: TextureDimension::D2,
        format: TextureFormat::Rgba8Unorm,
        usage: TextureUsages::TEXTURE_BINDING | TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let mut refs = HashMap::default();
    for (((id, _), t), placement) in textures.iter().zip(&fitted).zip(&layout.placements) {
        let Some((layer, origin)) = placement else {
            warn!(
                "path tracer: image {id} does not fit the texture atlas's {} layers; its \
                 materials are traced without it",
                layout.layers
            );
            continue;
        };
        queue.write_texture(
            TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: Origin3d {
                    x: origin.x,
                    y: origin.y,
                    z: *layer,
                },
                aspect: TextureAspect::All,
            },
            &t.texels,
            TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(t.width * 4),
                rows_per_image: Some(t.height),
            },
            Extent3d {
                width: t.width,
                height: t.height,
                depth_or_array_layers: 1,
            },
        );
        refs.insert(
            *id,
            GpuTextureRef {
                offset: origin.x | (origin.y << 16),
                size: t.width | (t.height << 16),
                layer: *layer,
                flags: t.flags | TEXTURE_PRESENT,
            },
        );
    }
    let view = texture.create_view(&TextureViewDescriptor {
        label: Some("path_tracer_texture_atlas_view"),
        dimension: Some(TextureViewDimension::D2Array),
        ..default()
    });
    TextureAtlas { view, refs }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::asset::RenderAssetUsages;

    #[test]
    fn packing_never_overlaps_and_stays_in_bounds() {
        // Hundreds of mixed sizes, as a real scene has.
        let mut sizes = Vec::new();
        let mut state = 12345u32;
        for _ in 0..400 {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            let w = 1 << (2 + (state >> 28) % 8);
            let h = 1 << (2 + (state >> 24) % 8);
            sizes.push(UVec2::new(w, h));
        }
        let layout = pack(&sizes, 1024, 256);
        let mut rects: Vec<(u32, URect)> = Vec::new();
        for (size, p) in sizes.iter().zip(&layout.placements) {
            let (layer, origin) = p.expect("256 layers hold everything");
            let r = URect::from_corners(origin, origin + *size);
            assert!(r.max.x <= 1024 && r.max.y <= 1024);
            for (other_layer, o) in &rects {
                assert!(
                    *other_layer != layer || o.intersect(r).is_empty(),
                    "{r:?} overlaps {o:?}"
                );
            }
            rects.push((layer, r));
        }
        let area: u32 = sizes.iter().map(|s| s.x * s.y).sum();
        // Guillotine packing of power-of-two rectangles wastes little.
        assert!(
            layout.layers <= area.div_ceil(1024 * 1024) + 1,
            "{}",
            layout.layers
        );
    }

    #[test]
    fn decodes_formats_and_sampler_state_as_bevy_samples_them() {
        let linear = ImageSamplerDescriptor::linear();
        let mut image = Image::new(
            Extent3d {
                width: 2,
                height: 1,
                depth_or_array_layers: 1,
            },
            TextureDimension::D2,
            vec![10, 20, 30, 40, 50, 60, 70, 80],
            TextureFormat::Bgra8UnormSrgb,
            RenderAssetUsages::all(),
        );
        image.sampler = ImageSampler::Descriptor(ImageSamplerDescriptor {
            address_mode_u: ImageAddressMode::Repeat,
            address_mode_v: ImageAddressMode::MirrorRepeat,
            mag_filter: ImageFilterMode::Nearest,
            ..default()
        });
        let t = decode_texture(&image, &linear).unwrap();
        assert_eq!(t.texels, vec![30, 20, 10, 40, 70, 60, 50, 80]);
        assert_eq!(
            t.flags,
            (ADDRESS_REPEAT << TEXTURE_ADDRESS_U_SHIFT)
                | (ADDRESS_MIRROR << TEXTURE_ADDRESS_V_SHIFT)
                | TEXTURE_NEAREST
                | TEXTURE_SRGB
        );

        let rg = Image::new(
            Extent3d {
                width: 1,
                height: 1,
                depth_or_array_layers: 1,
            },
            TextureDimension::D2,
            vec![1, 2],
            TextureFormat::Rg8Unorm,
            RenderAssetUsages::all(),
        );
        let t = decode_texture(&rg, &linear).unwrap();
        assert_eq!(t.texels, vec![1, 2, 0, 255]);
        assert_eq!(t.flags, TEXTURE_TWO_CHANNEL);

        let float = Image::new(
            Extent3d {
                width: 1,
                height: 1,
                depth_or_array_layers: 1,
            },
            TextureDimension::D2,
            bytemuck::cast_slice(&[0.5f32, 2.0, -1.0, 1.0]).to_vec(),
            TextureFormat::Rgba32Float,
            RenderAssetUsages::all(),
        );
        assert_eq!(
            decode_texture(&float, &linear).unwrap().texels,
            vec![128, 255, 0, 255]
        );
        // A zero-sized image says so, whatever its format.
        let mut empty = float.clone();
        empty.texture_descriptor.size.width = 0;
        assert!(matches!(
            decode_texture(&empty, &linear),
            Err(TextureError::Size { width: 0, .. })
        ));

        let mut compressed = rg.clone();
        compressed.texture_descriptor.format = TextureFormat::Bc1RgbaUnorm;
        assert_eq!(
            decode_texture(&compressed, &linear),
            Err(TextureError::Format(TextureFormat::Bc1RgbaUnorm))
        );
        let mut gone = rg;
        gone.data = None;
        assert_eq!(decode_texture(&gone, &linear), Err(TextureError::NoData));
    }

    #[test]
    fn halving_keeps_the_mean() {
        let t = DecodedTexture {
            width: 3,
            height: 2,
            texels: (0..24).map(|i| (i * 10) as u8).collect(),
            flags: 0,
        };
        let h = halve(&t);
        assert_eq!((h.width, h.height), (1, 1));
        // Texels (0,0),(1,0),(0,1),(1,1): red channels 0, 40, 120, 160.
        assert_eq!(h.texels[0], 80);
    }
}
