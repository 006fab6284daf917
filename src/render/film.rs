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
    /// pass as extra channels, the data window at the crop; ZIP-compressed, no metadata; atomically.
    pub fn write_exr(&self, path: impl AsRef<Path>, half: bool) -> Result<(), RenderError> {
        self.write_exr_with(path, &ExrOptions { half, ..ExrOptions::default() })
    }

    /// Write an EXR: linear premultiplied RGBA (32-bit floats, or 16-bit halves), each pass as
    /// extra channels (`Z` for depth, `alpha.A`, `lightN.R/G/B`), the data window at the crop
    /// inside the frame's display window, the options' compression and metadata; atomically.
    pub fn write_exr_with(&self, path: impl AsRef<Path>, opts: &ExrOptions) -> Result<(), RenderError> {
        use exr::prelude::*;
        let half = opts.half;
        let path = path.as_ref();
        if matches!(opts.compression, ExrCompression::Zip | ExrCompression::Zips) {
            return self.write_exr_zip(path, opts);
        }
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
        let mut attrs = LayerAttributes { layer_position: Vec2(self.window.x0 as i32, self.window.y0 as i32), ..LayerAttributes::default() };
        opts.metadata.apply(&mut attrs);
        let layer = Layer::new((w, h), attrs, opts.compression.encoding(), AnyChannels::sort(channels.into()));
        let mut img = exr::image::Image::from_layer(layer);
        img.attributes.display_window = IntegerBounds::new((0, 0), (self.width as usize, self.height as usize));
        write_atomic(path, |out| {
            img.write().to_buffered(out).map_err(|e| RenderError::Encode { path: path.to_path_buf(), message: e.to_string() })
        })
    }

    /// [`Film::write_exr_with`] for ZIP and ZIPS: the `exr` crate writes the header and the offset
    /// table, the scan-line blocks are laid out straight from the film's pixels and passes (no
    /// per-channel copies) and compressed in parallel (OpenEXR's byte split and delta predictor,
    /// then zlib by `flate2`'s zlib-rs backend, which is several times faster than the `exr`
    /// crate's fixed miniz level); a block that does not shrink is stored raw, as OpenEXR does.
    fn write_exr_zip(&self, path: &Path, opts: &ExrOptions) -> Result<(), RenderError> {
        use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
        use exr::block::writer::ChunksWriter;
        use exr::meta::attribute::{ChannelDescription, LineOrder, SampleType};
        use exr::meta::header::{Header, ImageAttributes};
        use exr::meta::BlockDescription;
        use exr::prelude::*;
        use rayon::prelude::*;
        let (w, h) = (self.window.width() as usize, self.window.height() as usize);
        let (lines, compression) =
            if opts.compression == ExrCompression::Zip { (16, exr::compression::Compression::ZIP16) } else { (1, exr::compression::Compression::ZIP1) };
        // Every channel: name, 32-bit or half, and where pixel i's value is (`data[i·stride + offset]`).
        let mut srcs: Vec<(String, bool, &[f32], usize, usize)> =
            ["R", "G", "B", "A"].iter().enumerate().map(|(c, n)| (n.to_string(), !opts.half, self.image.pixels.as_flattened(), 4, c)).collect();
        for p in &self.passes {
            let k = p.pass.channels();
            for (c, name) in p.pass.channel_names().into_iter().enumerate() {
                // Depth stays 32-bit: halves cannot hold large depths.
                srcs.push((name, !opts.half || p.pass == Pass::Depth, &p.data, k, c));
            }
        }
        // The order OpenEXR stores channels in (and the `exr` crate sorts them to).
        srcs.sort_by(|a, b| a.0.cmp(&b.0));
        let descs = srcs.iter().map(|s| ChannelDescription::named(s.0.as_str(), if s.1 { SampleType::F32 } else { SampleType::F16 })).collect();
        let mut attrs = LayerAttributes { layer_position: Vec2(self.window.x0 as i32, self.window.y0 as i32), ..LayerAttributes::default() };
        opts.metadata.apply(&mut attrs);
        let header = Header::new(Text::from("rgba"), (w, h), descs)
            .with_encoding(compression, BlockDescription::ScanLines, LineOrder::Increasing)
            .with_attributes(attrs)
            .with_shared_attributes(ImageAttributes::new(IntegerBounds::new((0, 0), (self.width as usize, self.height as usize))));
        let bpp: usize = srcs.iter().map(|s| if s.1 { 4 } else { 2 }).sum();
        // Scratch buffers and the zlib state are reused by each worker (fresh ones per block
        // would be mapped and faulted in anew: they are above malloc's mmap threshold).
        let scratch = || (Vec::new(), Vec::new(), Vec::new(), flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(ZIP_LEVEL)));
        let blocks: Vec<Vec<u8>> = (0..h.div_ceil(lines))
            .into_par_iter()
            .map_init(scratch, |(raw, t, p, z), b| {
                let (y0, y1) = (b * lines, (b * lines + lines).min(h));
                // Every byte is written below: sized once, no per-value pushes.
                raw.resize((y1 - y0) * w * bpp, 0);
                let mut at = 0;
                for y in y0..y1 {
                    for &(_, full, data, stride, offset) in &srcs {
                        let px = data[y * w * stride..(y + 1) * w * stride].chunks_exact(stride).map(|c| c[offset]);
                        if full {
                            let dst = &mut raw[at..at + 4 * w];
                            dst.chunks_exact_mut(4).zip(px).for_each(|(d, v)| d.copy_from_slice(&v.to_le_bytes()));
                            at += 4 * w;
                        } else {
                            let dst = &mut raw[at..at + 2 * w];
                            dst.chunks_exact_mut(2).zip(px).for_each(|(d, v)| d.copy_from_slice(&f16::from_f32(v).to_bits().to_le_bytes()));
                            at += 2 * w;
                        }
                    }
                }
                zip_block(raw, t, p, z)
            })
            .collect();
        let y_first = self.window.y0 as i32;
        let enc = |e: exr::error::Error| RenderError::Encode { path: path.to_path_buf(), message: e.to_string() };
        write_atomic(path, |out| {
            exr::block::write(out, smallvec::smallvec![header], true, |_, writer| {
                for (i, data) in blocks.into_iter().enumerate() {
                    let block = CompressedScanLineBlock { y_coordinate: y_first + (i * lines) as i32, compressed_pixels_le: data };
                    writer.write_chunk(i, Chunk { layer_index: 0, compressed_block: CompressedBlock::ScanLine(block) })?;
                }
                Ok(())
            })
            .map_err(enc)
        })
    }
}

/// zlib level of ZIP EXR blocks: zlib-rs's fast matcher; on the bunny frames as small (within 1 %)
/// as the `exr` crate's level 4, and faster than zlib-rs's level 4.
const ZIP_LEVEL: u32 = 2;

/// One ZIP block of an EXR from its little-endian scan-line bytes `raw`: OpenEXR's predictor (even
/// bytes, then odd bytes, into the scratch `t`; each byte replaced by its difference to the
/// previous one + 128, into the scratch `p`), then zlib through `z` (left reset for the next
/// block); a copy of the raw bytes when that does not shrink them.
fn zip_block(raw: &[u8], t: &mut Vec<u8>, p: &mut Vec<u8>, z: &mut flate2::write::ZlibEncoder<Vec<u8>>) -> Vec<u8> {
    use std::io::Write;
    let n = raw.len();
    let half = n.div_ceil(2);
    t.resize(n, 0);
    let (even, odd) = t.split_at_mut(half);
    for ((e, o), pair) in even.iter_mut().zip(odd.iter_mut()).zip(raw.chunks_exact(2)) {
        (*e, *o) = (pair[0], pair[1]);
    }
    if n % 2 == 1 {
        even[half - 1] = raw[n - 1];
    }
    p.resize(n, 0);
    if let Some(&first) = t.first() {
        p[0] = first;
        // From the split bytes (not in place), so that the differences vectorize.
        for (d, w) in p[1..].iter_mut().zip(t.windows(2)) {
            *d = w[1].wrapping_sub(w[0]).wrapping_add(128);
        }
    }
    // Writing into a Vec cannot fail; `reset` finishes the stream and hands back its bytes.
    let packed = z.write_all(p).and_then(|_| z.reset(Vec::new())).unwrap_or_default();
    if !packed.is_empty() && packed.len() < n { packed } else { raw.to_vec() }
}

/// EXR compression of the images nimbus writes (ZIP by default); deep images allow only `none`,
/// `rle`, `zips` and `zip`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ExrCompression {
    /// Uncompressed.
    None,
    /// Run-length encoding.
    Rle,
    /// zlib, one scan line per block.
    Zips,
    /// zlib, 16 scan lines per block (the default).
    #[default]
    Zip,
    /// Wavelet (lossless).
    Piz,
    /// Lossy 24-bit float (lossless for halves).
    Pxr24,
    /// Lossy 4×4 blocks for halves.
    B44,
    /// B44, flat areas smaller.
    B44a,
}

impl ExrCompression {
    /// Every choice, in the order `--compression` lists them.
    pub const ALL: [ExrCompression; 8] = [Self::None, Self::Rle, Self::Zips, Self::Zip, Self::Piz, Self::Pxr24, Self::B44, Self::B44a];
    /// Name as the scene file and `--compression` spell it (OpenImageIO's names).
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Rle => "rle",
            Self::Zips => "zips",
            Self::Zip => "zip",
            Self::Piz => "piz",
            Self::Pxr24 => "pxr24",
            Self::B44 => "b44",
            Self::B44a => "b44a",
        }
    }
    /// Whether deep OpenEXR allows it.
    pub fn allows_deep(self) -> bool {
        matches!(self, Self::None | Self::Rle | Self::Zips | Self::Zip)
    }
    /// The `exr` crate's encoding: scan lines (increasing y) with this compression.
    fn encoding(self) -> exr::image::Encoding {
        use exr::compression::Compression as C;
        let compression = match self {
            Self::None => C::Uncompressed,
            Self::Rle => C::RLE,
            Self::Zips => C::ZIP1,
            Self::Zip => C::ZIP16,
            Self::Piz => C::PIZ,
            Self::Pxr24 => C::PXR24,
            Self::B44 => C::B44,
            Self::B44a => C::B44A,
        };
        exr::image::Encoding { compression, blocks: exr::image::Blocks::ScanLines, line_order: exr::meta::attribute::LineOrder::Increasing }
    }
}

impl std::str::FromStr for ExrCompression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim().to_ascii_lowercase();
        Self::ALL.into_iter().find(|c| c.name() == t).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|c| c.name()).collect();
            format!("compression '{s}': expected {}", names.join(", "))
        })
    }
}

impl<'de> serde::Deserialize<'de> for ExrCompression {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}

/// What compositors read from an EXR's header besides the pixels: the camera (`worldToCamera`,
/// `worldToNDC`, OpenEXR's standard attributes) and the render settings as strings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExrMetadata {
    /// World → camera (glam column-vector convention; camera looks down −Z as in
    /// [`crate::camera::Camera`]). Written as OpenEXR's `worldToCamera` (left-handed, +Z forward).
    pub world_to_camera: Option<glam::DMat4>,
    /// World → NDC, projective (column-vector): NDC `(0,0)` is the display window's top-left
    /// corner and `(1,1)` its bottom-right, after the homogeneous divide.
    pub world_to_ndc: Option<glam::DMat4>,
    /// String attributes (`nimbus/samples`, ...), in order.
    pub attributes: Vec<(String, String)>,
}

impl ExrMetadata {
    /// The camera matrices of `camera` for a `width × height` frame.
    pub fn for_camera(camera: &crate::camera::Camera) -> Self {
        use glam::{DMat4, DVec4};
        let w2c = camera.world_to_camera();
        let fw = camera.frame_width_at(1.0);
        let fh = fw / camera.aspect();
        // Rows of the projection in camera space (x right, y up, depth = −z).
        let proj = if camera.is_perspective() {
            DMat4::from_cols(
                DVec4::new(1.0 / fw, 0.0, 0.0, 0.0),
                DVec4::new(0.0, -1.0 / fh, 0.0, 0.0),
                DVec4::new(-0.5, -0.5, -1.0, -1.0),
                DVec4::ZERO,
            )
        } else {
            DMat4::from_cols(
                DVec4::new(1.0 / fw, 0.0, 0.0, 0.0),
                DVec4::new(0.0, -1.0 / fh, 0.0, 0.0),
                DVec4::new(0.0, 0.0, -1.0, 0.0),
                DVec4::new(0.5, 0.5, 0.0, 1.0),
            )
        };
        ExrMetadata { world_to_camera: Some(w2c), world_to_ndc: Some(proj * w2c), attributes: Vec::new() }
    }

    /// `worldToCamera` as OpenEXR stores it: 16 floats, row-vector convention, +Z forward.
    pub fn world_to_camera_exr(&self) -> Option<[f32; 16]> {
        self.world_to_camera.map(|m| (glam::DMat4::from_scale(glam::DVec3::new(1.0, 1.0, -1.0)) * m).to_cols_array().map(|v| v as f32))
    }

    /// `worldToNDC` as OpenEXR stores it: 16 floats, row-vector convention.
    pub fn world_to_ndc_exr(&self) -> Option<[f32; 16]> {
        self.world_to_ndc.map(|m| m.to_cols_array().map(|v| v as f32))
    }

    /// Set the attributes on an `exr` layer (the camera matrices and `software` are standard
    /// attributes there, the rest custom text attributes).
    fn apply(&self, layer: &mut exr::meta::header::LayerAttributes) {
        use exr::meta::attribute::{AttributeValue, Text};
        layer.world_to_camera = self.world_to_camera_exr();
        layer.world_to_normalized_device = self.world_to_ndc_exr();
        for (k, v) in &self.attributes {
            let Some(v) = Text::new_or_none(v) else { continue };
            if k == "software" {
                layer.software_name = Some(v);
                continue;
            }
            let Some(k) = Text::new_or_none(k) else { continue };
            layer.other.insert(k, AttributeValue::Text(v));
        }
    }
}

/// How [`Film::write_exr_with`] writes: precision, compression, metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExrOptions {
    /// 16-bit half-float colour channels (depth stays 32-bit).
    pub half: bool,
    /// Compression (ZIP by default).
    pub compression: ExrCompression,
    /// Header attributes.
    pub metadata: ExrMetadata,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Projection};
    use glam::{DVec3, DVec4};

    #[test]
    fn world_to_ndc_puts_points_where_the_camera_images_them() {
        for proj in [Projection::Perspective { fov_x_deg: 40.0 }, Projection::Orthographic { frame_width: 6.0 }] {
            let cam = Camera::look_at(DVec3::new(1.0, 2.0, 9.0), DVec3::new(0.5, 1.0, 0.0), DVec3::Y, proj, 1.5, 0.1, 100.0).unwrap();
            let m = ExrMetadata::for_camera(&cam);
            let ndc = m.world_to_ndc.unwrap();
            for p in [DVec3::new(0.3, 1.2, 0.5), DVec3::new(-1.0, 2.5, -2.0), DVec3::new(2.0, 0.0, 3.0)] {
                let s = cam.world_to_screen(p);
                let h = ndc * DVec4::new(p.x, p.y, p.z, 1.0);
                let (x, y) = (h.x / h.w, h.y / h.w);
                assert!((x - s.x).abs() < 1e-12 && (y - (1.0 - s.y)).abs() < 1e-12, "{proj:?} {p}: ndc {x},{y} vs screen {s}");
                // worldToCamera (OpenEXR: +Z forward) puts the point at its depth.
                let c = m.world_to_camera_exr().unwrap();
                let cz = c[2] as f64 * p.x + c[6] as f64 * p.y + c[10] as f64 * p.z + c[14] as f64;
                assert!((cz - s.z).abs() < 1e-4 * s.z.abs().max(1.0), "depth {cz} vs {}", s.z);
            }
        }
    }

    #[test]
    fn compression_names_round_trip_and_unknown_names_list_the_choices() {
        for c in ExrCompression::ALL {
            assert_eq!(c.name().parse::<ExrCompression>().unwrap(), c);
        }
        assert_eq!(ExrCompression::default(), ExrCompression::Zip);
        let e = "lzw".parse::<ExrCompression>().unwrap_err();
        assert!(e.contains("zip") && e.contains("b44a"), "{e}");
        assert!(ExrCompression::Zips.allows_deep() && !ExrCompression::Piz.allows_deep());
    }
}
