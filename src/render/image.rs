//! Rendered images and their atomic output as linear EXR and sRGB PNG preview.

use super::error::RenderError;
use crate::output::write_atomic_stream as write_atomic;
use std::path::Path;

/// Linear premultiplied RGBA image, row 0 at the top, pixels row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height` pixels, each linear premultiplied `[r, g, b, a]`.
    pub pixels: Vec<[f32; 4]>,
}

/// Linear value in [0,1] to the sRGB transfer curve.
fn srgb_encode(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 }
}

impl Image {
    /// Black transparent image.
    pub fn new(width: u32, height: u32) -> Self {
        Image { width, height, pixels: vec![[0.0; 4]; width as usize * height as usize] }
    }

    /// Pixel `(x, y)`, row 0 at the top.
    pub fn pixel(&self, x: u32, y: u32) -> [f32; 4] {
        self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// Write a linear premultiplied RGBA EXR (32-bit float channels, ZIP), atomically.
    pub fn write_exr(&self, path: impl AsRef<Path>) -> Result<(), RenderError> {
        use exr::prelude::*;
        let path = path.as_ref();
        let w = self.width as usize;
        write_atomic(path, |out| {
            let channels = SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
                let p = self.pixels[y * w + x];
                (p[0], p[1], p[2], p[3])
            });
            exr::image::Image::from_encoded_channels((w, self.height as usize), exr::image::Encoding::SMALL_LOSSLESS, channels)
                .write()
                .to_buffered(out)
                .map_err(|e| RenderError::Encode { path: path.to_path_buf(), message: e.to_string() })
        })
    }

    /// Write a linear premultiplied RGBA EXR with 16-bit half-float channels (ZIP), atomically.
    pub fn write_exr_half(&self, path: impl AsRef<Path>) -> Result<(), RenderError> {
        use exr::prelude::*;
        let path = path.as_ref();
        let w = self.width as usize;
        write_atomic(path, |out| {
            let channels = SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
                let p = self.pixels[y * w + x].map(f16::from_f32);
                (p[0], p[1], p[2], p[3])
            });
            exr::image::Image::from_encoded_channels((w, self.height as usize), exr::image::Encoding::SMALL_LOSSLESS, channels)
                .write()
                .to_buffered(out)
                .map_err(|e| RenderError::Encode { path: path.to_path_buf(), message: e.to_string() })
        })
    }

    /// Write an 8-bit sRGB PNG preview (colour clamped to `[0, 1]`, composited over black, opaque),
    /// atomically.
    pub fn write_png(&self, path: impl AsRef<Path>) -> Result<(), RenderError> {
        let path = path.as_ref();
        let enc_err = |e: png::EncodingError| RenderError::Encode { path: path.to_path_buf(), message: e.to_string() };
        let data: Vec<u8> = self
            .pixels
            .iter()
            .flat_map(|p| [p[0], p[1], p[2]].map(|c| (srgb_encode(c) * 255.0 + 0.5) as u8))
            .collect();
        write_atomic(path, |out| {
            let mut enc = png::Encoder::new(out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
            let mut wr = enc.write_header().map_err(enc_err)?;
            wr.write_image_data(&data).map_err(enc_err)?;
            wr.finish().map_err(enc_err)
        })
    }
}
