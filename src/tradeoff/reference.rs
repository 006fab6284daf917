//! The converged reference image, cached in the output directory.
//!
//! `DIR/reference.exr` is reused when `DIR/reference.key` equals the key of the current request: the
//! reference scene (every setting, as text) plus each volume file's size and modification time, so
//! that editing the scene or a `.vdb` makes the next run render a new reference.

use super::TradeoffError;
use crate::render::Image;
use crate::scene::SceneSpec;
use std::path::{Path, PathBuf};

/// Cache key of a reference render of `spec`.
pub fn key(spec: &SceneSpec) -> String {
    let mut k = format!("nimbus {} tradeoff reference\n{spec:?}\n", env!("CARGO_PKG_VERSION"));
    for f in spec.volumes.iter().filter_map(|v| v.file.as_ref()) {
        let stamp = std::fs::metadata(f).ok().map(|m| {
            let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok());
            (m.len(), t.map(|d| d.as_nanos()))
        });
        k.push_str(&format!("{}: {stamp:?}\n", f.display()));
    }
    k
}

/// Paths of the cached image and its key in `dir`.
pub fn paths(dir: &Path) -> (PathBuf, PathBuf) {
    (dir.join("reference.exr"), dir.join("reference.key"))
}

/// The cached reference in `dir` if its key is `key` and the image reads back, else `None`.
pub fn load(dir: &Path, key: &str) -> Option<Image> {
    let (exr_path, key_path) = paths(dir);
    if std::fs::read_to_string(&key_path).ok()? != key {
        return None;
    }
    read_exr(&exr_path).ok()
}

/// Store `img` as the reference of `key` in `dir` (image first, then key; both atomically).
pub fn store(dir: &Path, key: &str, img: &Image) -> Result<(), TradeoffError> {
    let (exr_path, key_path) = paths(dir);
    img.write_exr(&exr_path)?;
    crate::output::write_text_atomic(&key_path, key)?;
    Ok(())
}

/// Read a linear RGBA EXR (as written by [`Image::write_exr`]).
pub fn read_exr(path: &Path) -> Result<Image, TradeoffError> {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .map_err(|e| TradeoffError::Reference { path: path.to_path_buf(), message: e.to_string() })?;
    let size = img.layer_data.size;
    let pixels = img.layer_data.channel_data.pixels.1;
    Ok(crate::render::Image { width: size.width() as u32, height: size.height() as u32, pixels })
}
