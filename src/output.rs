//! Image files: a traced image as linear, scene-referred OpenEXR, and what a camera displayed
//! as PNG.

use crate::offline::RenderedImage;
use bevy::prelude::*;
use std::io;
use std::path::Path;

/// Writes `image` as an RGB OpenEXR file of 32-bit floats: mean radiance per pixel in Bevy's
/// units, before exposure and tonemapping. Non-finite values (there should be none) are
/// written as 0 so that no reader chokes on them.
pub fn write_exr(path: &Path, image: &RenderedImage) -> io::Result<()> {
    let (w, h) = (image.size.x as usize, image.size.y as usize);
    if w == 0 || h == 0 || image.radiance.len() != w * h {
        return Err(io::Error::other(format!(
            "an image of {}×{} pixels with {} values cannot be written",
            w,
            h,
            image.radiance.len()
        )));
    }
    let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
    exr::prelude::write_rgb_file(path, w, h, |x, y| {
        let c = image.radiance[y * w + x];
        (finite(c.x), finite(c.y), finite(c.z))
    })
    .map_err(|e| io::Error::other(format!("writing {}: {e}", path.display())))
}

/// Reads an RGB(A) OpenEXR file back as linear radiance per pixel, row-major from the top-left.
pub fn read_exr(path: &Path) -> io::Result<(UVec2, Vec<Vec3>)> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |resolution, _| {
            (
                UVec2::new(resolution.width() as u32, resolution.height() as u32),
                vec![Vec3::ZERO; resolution.width() * resolution.height()],
            )
        },
        |(size, pixels): &mut (UVec2, Vec<Vec3>), position, (r, g, b, _a): (f32, f32, f32, f32)| {
            pixels[position.y() * size.x as usize + position.x()] = Vec3::new(r, g, b);
        },
    )
    .map_err(|e| io::Error::other(format!("reading {}: {e}", path.display())))?;
    Ok(image.layer_data.channel_data.pixels)
}

/// Writes an image a camera displayed (for example a `Screenshot` capture) as an 8-bit RGB PNG.
pub fn write_png(path: &Path, image: Image) -> io::Result<()> {
    let dynamic = image.try_into_dynamic().map_err(|e| {
        io::Error::other(format!("converting the image for {}: {e}", path.display()))
    })?;
    dynamic
        .to_rgb8()
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| io::Error::other(format!("writing {}: {e}", path.display())))
}
