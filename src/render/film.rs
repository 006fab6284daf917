//! The film a render writes into: the RGBA image of a pixel window (the whole frame or a crop),
//! named extra passes, and an optional per-sample sink for deep output.
//!
//! Pixel `(x, y)` of the frame (row 0 at the top) has its centre at `(x + 0.5, y + 0.5)`. A crop is
//! a window `[x0, x1) × [y0, y1)` of the frame; every random decision hashes the pixel's frame
//! coordinates, so the crops of a frame stitch bit-identically into the full render.

use super::error::{RenderError, invalid};
use super::image::Image;
use super::integrate::Segment;
use super::rays::Ray;
use crate::output::write_atomic_stream as write_atomic;
use std::path::Path;

/// A pixel window `[x0, x1) × [y0, y1)` of the frame (row 0 at the top).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct PixelWindow {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl PixelWindow {
    /// The whole `width × height` frame.
    pub fn full(width: u32, height: u32) -> Self {
        PixelWindow { x0: 0, y0: 0, x1: width, y1: height }
    }
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }
    /// Check that the window is non-empty and inside a `width × height` frame.
    pub fn validate(&self, width: u32, height: u32) -> Result<(), RenderError> {
        if self.x0 >= self.x1 || self.y0 >= self.y1 || self.x1 > width || self.y1 > height {
            return Err(invalid(
                "crop",
                format!(
                    "{},{},{},{} must satisfy x0 < x1 ≤ {width} and y0 < y1 ≤ {height} (pixels of the {width}x{height} frame)",
                    self.x0, self.y0, self.x1, self.y1
                ),
            ));
        }
        Ok(())
    }
}

/// An extra image a render can write besides RGBA.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Pass {
    /// Camera depth (world units along the view axis) where the mean visible opacity of a sample
    /// first reaches [`DEPTH_THRESHOLD`]; the nearest over the pixel's samples; +∞ where none does.
    Depth,
    /// The alpha of the RGBA image, as its own channel.
    Alpha,
    /// Radiance scattered from light `n` (0-based) alone, RGB, averaged like the image.
    Light(usize),
}

/// Mean visible opacity at which the depth pass records a sample's depth.
pub const DEPTH_THRESHOLD: f64 = 0.01;

impl Pass {
    /// Name as the scene file and `--pass` spell it: `depth`, `alpha`, `light1`, `light2`, ...
    pub fn name(&self) -> String {
        match self {
            Pass::Depth => "depth".into(),
            Pass::Alpha => "alpha".into(),
            Pass::Light(n) => format!("light{}", n + 1),
        }
    }
    /// Number of channels (1, or 3 for RGB passes).
    pub fn channels(&self) -> usize {
        match self {
            Pass::Light(_) => 3,
            _ => 1,
        }
    }
    /// EXR channel names of the pass.
    pub fn channel_names(&self) -> Vec<String> {
        match self {
            Pass::Depth => vec!["Z".into()],
            Pass::Alpha => vec!["alpha.A".into()],
            Pass::Light(_) => ["R", "G", "B"].iter().map(|c| format!("{}.{c}", self.name())).collect(),
        }
    }
}

impl std::str::FromStr for Pass {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim();
        match t {
            "depth" => Ok(Pass::Depth),
            "alpha" => Ok(Pass::Alpha),
            _ => match t.strip_prefix("light").map(str::parse::<usize>) {
                Some(Ok(n)) if n >= 1 => Ok(Pass::Light(n - 1)),
                _ => Err(format!("pass '{s}': expected depth, alpha or lightN (N = 1, 2, ... the light's number)")),
            },
        }
    }
}

impl<'de> serde::Deserialize<'de> for Pass {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl serde::Serialize for Pass {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

/// The pixels of one extra pass over the film's window, `channels` floats per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct PassImage {
    /// Which pass.
    pub pass: Pass,
    /// `window.width() × window.height() × pass.channels()` values.
    pub data: Vec<f32>,
}

/// What a render produced: RGBA over a window of the frame plus the passes asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The rendered window of the frame.
    pub window: PixelWindow,
    /// Linear premultiplied RGBA of the window (its pixel (0,0) is frame pixel (x0, y0)).
    pub image: Image,
    /// Extra passes, in the order asked for.
    pub passes: Vec<PassImage>,
}

/// Receives every camera sample's pieces as it is traced (from any worker thread), e.g. to build
/// deep images. Pieces are in ray order; see [`Segment`].
pub trait SampleSink: Sync {
    /// Sample `index` of frame pixel `(px, py)`, with weight `weight` in the pixel (1/N² for N×N
    /// samples), traced along `ray`, gave `segments`.
    fn sample(&self, px: u32, py: u32, index: u32, weight: f64, ray: &Ray, segments: &[Segment]);
}

impl Film {
    /// The pass `pass`, if it was rendered.
    pub fn pass(&self, pass: Pass) -> Option<&PassImage> {
        self.passes.iter().find(|p| p.pass == pass)
    }

    /// Write an EXR: linear premultiplied RGBA (32-bit floats, or 16-bit halves with `half`), each
    /// pass as extra channels (`Z` for depth, `alpha.A`, `lightN.R/G/B`), the data window at the
    /// crop inside the frame's display window; atomically.
    pub fn write_exr(&self, path: impl AsRef<Path>, half: bool) -> Result<(), RenderError> {
        if self.passes.is_empty() && self.window == PixelWindow::full(self.width, self.height) {
            return if half { self.image.write_exr_half(path) } else { self.image.write_exr(path) };
        }
        use exr::prelude::*;
        let path = path.as_ref();
        let (w, h) = (self.window.width() as usize, self.window.height() as usize);
        let samples = |v: Vec<f32>| if half { FlatSamples::F16(v.into_iter().map(f16::from_f32).collect()) } else { FlatSamples::F32(v) };
        let mut channels: Vec<AnyChannel<FlatSamples>> = Vec::new();
        for (c, name) in ["R", "G", "B", "A"].iter().enumerate() {
            channels.push(AnyChannel::new(*name, samples(self.image.pixels.iter().map(|p| p[c]).collect())));
        }
        for p in &self.passes {
            let k = p.pass.channels();
            for (c, name) in p.pass.channel_names().iter().enumerate() {
                let v: Vec<f32> = (0..w * h).map(|i| p.data[i * k + c]).collect();
                // Depth stays 32-bit: halves cannot hold large depths.
                let s = if p.pass == Pass::Depth { FlatSamples::F32(v) } else { samples(v) };
                channels.push(AnyChannel::new(name.as_str(), s));
            }
        }
        let attrs = LayerAttributes { layer_position: Vec2(self.window.x0 as i32, self.window.y0 as i32), ..LayerAttributes::default() };
        let layer = Layer::new((w, h), attrs, Encoding::default(), AnyChannels::sort(channels.into()));
        let mut img = exr::image::Image::from_layer(layer);
        img.attributes.display_window = IntegerBounds::new((0, 0), (self.width as usize, self.height as usize));
        write_atomic(path, |out| {
            img.write().to_buffered(out).map_err(|e| RenderError::Encode { path: path.to_path_buf(), message: e.to_string() })
        })
    }
}
