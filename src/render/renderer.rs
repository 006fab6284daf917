//! Image rendering: square tiles in parallel (rayon), N×N stratified jittered samples per pixel.
//!
//! Every random number of a pixel sample derives from `hash(seed, px, py, sample)`, so the image is
//! the same for any number of threads and any tile order.

use super::error::RenderError;
use super::image::Image;
use super::integrate::{Integrator, Scene, RenderSettings};
use super::lighting::RenderStats;
use super::rays::RayGenerator;
use super::rng;
use rayon::prelude::*;

const TAG_SUBPIXEL_X: u64 = 0x5058;
const TAG_SUBPIXEL_Y: u64 = 0x5059;
const TAG_JITTER: u64 = 0x4A49;

/// Render `scene` through `rays` into a linear premultiplied RGBA image (row 0 at the top).
pub fn render(scene: &Scene, rays: &dyn RayGenerator, settings: &RenderSettings) -> Result<Image, RenderError> {
    render_with_progress(scene, rays, settings, &|_, _| {})
}

/// Number of tiles [`render`] splits a `settings.width × settings.height` image into.
pub fn tile_count(settings: &RenderSettings) -> u64 {
    let ts = settings.tile_size.max(1);
    settings.width.div_ceil(ts) as u64 * settings.height.div_ceil(ts) as u64
}

/// [`render`], calling `on_tile(done, total)` (from any worker thread) after each finished tile;
/// the image is the same as [`render`]'s.
pub fn render_with_progress(
    scene: &Scene,
    rays: &dyn RayGenerator,
    settings: &RenderSettings,
    on_tile: &(dyn Fn(u64, u64) + Sync),
) -> Result<Image, RenderError> {
    render_with_stats(scene, rays, settings, on_tile).map(|(img, _)| img)
}

/// [`render_with_progress`], also returning what the precomputed lighting (built first, inside this
/// call, for every light whose strategy is not brute force) cost.
pub fn render_with_stats(
    scene: &Scene,
    rays: &dyn RayGenerator,
    settings: &RenderSettings,
    on_tile: &(dyn Fn(u64, u64) + Sync),
) -> Result<(Image, RenderStats), RenderError> {
    let mut integ = Integrator::new(scene, settings)?;
    let lighting = integ.precompute_lighting()?;
    let (w, h, ts) = (settings.width, settings.height, settings.tile_size);
    let (tx, ty) = (w.div_ceil(ts), h.div_ceil(ts));
    let n = settings.samples_per_axis;
    let inv_n2 = 1.0 / (n as f64 * n as f64);
    let total = tile_count(settings);
    let done = std::sync::atomic::AtomicU64::new(0);
    let tiles: Vec<(u32, u32, Vec<[f32; 4]>)> = (0..tx * ty)
        .into_par_iter()
        .map(|ti| {
            let (x0, y0) = ((ti % tx) * ts, (ti / tx) * ts);
            let (x1, y1) = ((x0 + ts).min(w), (y0 + ts).min(h));
            let mut tracer = integ.tracer();
            let mut out = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
            for py in y0..y1 {
                for px in x0..x1 {
                    let mut rgb = glam::DVec3::ZERO;
                    let mut alpha = 0.0;
                    for s in 0..n * n {
                        let key = rng::hash(&[settings.seed, px as u64, py as u64, s as u64]);
                        let (i, j) = ((s % n) as f64, (s / n) as f64);
                        let ux = rng::unit(rng::mix64(key ^ TAG_SUBPIXEL_X));
                        let uy = rng::unit(rng::mix64(key ^ TAG_SUBPIXEL_Y));
                        let sx = (px as f64 + (i + ux) / n as f64) / w as f64;
                        let sy = 1.0 - (py as f64 + (j + uy) / n as f64) / h as f64;
                        let jitter = rng::unit(rng::mix64(key ^ TAG_JITTER));
                        let r = tracer.trace(&rays.ray(sx, sy), jitter, key);
                        rgb += r.radiance;
                        alpha += r.alpha;
                    }
                    let c = rgb * inv_n2;
                    out.push([c.x as f32, c.y as f32, c.z as f32, (alpha * inv_n2).clamp(0.0, 1.0) as f32]);
                }
            }
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            on_tile(d, total);
            (x0, y0, out)
        })
        .collect();
    let mut img = Image::new(w, h);
    for (x0, y0, px) in tiles {
        let tw = (x0 + ts).min(w) - x0;
        for (k, p) in px.into_iter().enumerate() {
            let (x, y) = (x0 + k as u32 % tw, y0 + k as u32 / tw);
            img.pixels[(y * w + x) as usize] = p;
        }
    }
    Ok((img, RenderStats { lighting }))
}
