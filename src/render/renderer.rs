//! Image rendering: square tiles in parallel (rayon), N×N stratified jittered samples per pixel,
//! into a [`Film`].
//!
//! Every random number of a pixel sample derives from `hash(seed, px, py, sample)` with `px, py` the
//! pixel's frame coordinates, so the image is the same for any number of threads, any tile order
//! and any crop window.
//!
//! Sample times are stratified with the pixel samples: the N² film strata of a pixel take the N²
//! time strata of the shutter in a per-pixel random order (a hashed permutation, [`permute`]), each
//! jittered within its stratum, so every pixel sees the whole shutter evenly whatever N. A
//! zero-length shutter gives every sample exactly the opening time.

use super::error::RenderError;
use super::film::{DEPTH_THRESHOLD, Film, Pass, PassImage, SampleSink};
use super::image::Image;
use super::integrate::{Integrator, RayRecord, RenderSettings, Scene};
use super::lighting::RenderStats;
use super::rays::{CameraSample, RayGenerator};
use super::rng;
use crate::progress::Observer;
use glam::{DVec2, DVec3};
use rayon::prelude::*;

const TAG_SUBPIXEL_X: u64 = 0x5058;
const TAG_SUBPIXEL_Y: u64 = 0x5059;
const TAG_JITTER: u64 = 0x4A49;
const TAG_LENS_X: u64 = 0x4C58;
const TAG_LENS_Y: u64 = 0x4C59;
const TAG_TIME: u64 = 0x544D;
const TAG_TIME_PERM: u64 = 0x5450;

/// Element `i` of a pseudo-random permutation of `0..l` chosen by `p` (Kensler, "Correlated
/// Multi-Jittered Sampling", 2013: a hash that is a bijection on the next power of two, walked
/// until it lands below `l`). `l ≥ 1`.
pub fn permute(mut i: u32, l: u32, p: u32) -> u32 {
    let mut w = l.wrapping_sub(1);
    w |= w >> 1;
    w |= w >> 2;
    w |= w >> 4;
    w |= w >> 8;
    w |= w >> 16;
    loop {
        i ^= p;
        i = i.wrapping_mul(0xe170_893d);
        i ^= p >> 16;
        i ^= (i & w) >> 4;
        i ^= p >> 8;
        i = i.wrapping_mul(0x0929_eb3f);
        i ^= p >> 23;
        i ^= (i & w) >> 1;
        i = i.wrapping_mul(1 | (p >> 27));
        i = i.wrapping_mul(0x6935_fa69);
        i ^= (i & w) >> 11;
        i = i.wrapping_mul(0x74dc_b303);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0x9e50_1cc3);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0xc860_a3df);
        i &= w;
        i ^= i >> 5;
        if i < l {
            break;
        }
    }
    ((i as u64 + p as u64) % l as u64) as u32
}

/// Time (frames) of sample `s` of the `n2` samples of a pixel whose hash is `pixel_key`, with
/// `u ∈ [0,1)` its jitter: stratum `permute(s)` of the shutter `[open, close]`.
pub fn sample_time(open: f64, close: f64, s: u32, n2: u32, pixel_key: u64, u: f64) -> f64 {
    if !(close > open) {
        return open;
    }
    let k = permute(s, n2, (pixel_key ^ (pixel_key >> 32)) as u32);
    let t = open + (close - open) * ((k as f64 + u) / n2 as f64);
    t.min(close)
}

/// Render `scene` through `rays` into a linear premultiplied RGBA image (row 0 at the top) of the
/// settings' crop window (the whole frame without one).
pub fn render(scene: &Scene, rays: &dyn RayGenerator, settings: &RenderSettings) -> Result<Image, RenderError> {
    render_with_progress(scene, rays, settings, &|_, _| {})
}

/// Number of tiles [`render`] splits the settings' window into.
pub fn tile_count(settings: &RenderSettings) -> u64 {
    let ts = settings.tile_size.max(1);
    let w = settings.window();
    w.width().div_ceil(ts) as u64 * w.height().div_ceil(ts) as u64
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
    struct Tiles<'a>(&'a (dyn Fn(u64, u64) + Sync), std::sync::atomic::AtomicU64, u64);
    impl Observer for Tiles<'_> {
        fn advance(&self, stage: &str, n: u64) {
            if stage == "render" {
                let d = self.1.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n;
                (self.0)(d, self.2);
            }
        }
    }
    let obs = Tiles(on_tile, std::sync::atomic::AtomicU64::new(0), tile_count(settings));
    render_film(scene, rays, settings, None, &obs).map(|(f, s)| (f.image, s))
}

/// A finished tile's pass accumulators: its first frame pixel and one accumulator per pixel, row by
/// row (only when a pass is asked for).
type TileAccs = (u32, u32, Vec<PixelAcc>);

/// Accumulated samples of one pixel.
struct PixelAcc {
    rgb: DVec3,
    alpha: f64,
    depth: f64,
    lights: Vec<DVec3>,
}

/// Render into a [`Film`]: RGBA of the settings' window plus `settings.passes`, handing every
/// camera sample's pieces to `sink` when given. Reports the precomputed lighting's and the tiles'
/// progress (stages `voxel light`, `shadow map`, `render`) to `progress`. The RGBA image is the
/// same, bit for bit, whatever passes or sink are asked for.
pub fn render_film(
    scene: &Scene,
    rays: &dyn RayGenerator,
    settings: &RenderSettings,
    sink: Option<&dyn SampleSink>,
    progress: &dyn Observer,
) -> Result<(Film, RenderStats), RenderError> {
    let mut integ = Integrator::new(scene, settings)?.with_progress(progress);
    let [open, close] = settings.shutter;
    let centre = rays.ray(&CameraSample { film: DVec2::splat(0.5), lens: DVec2::splat(0.5), time: open });
    integ.check_origin(centre.origin)?;
    let lighting = integ.precompute_lighting()?;
    let win = settings.window();
    let (w, h, ts) = (settings.width, settings.height, settings.tile_size);
    let tx = win.width().div_ceil(ts);
    let n = settings.samples_per_axis;
    let inv_n2 = 1.0 / (n as f64 * n as f64);
    let want_depth = settings.passes.contains(&Pass::Depth);
    let light_passes: Vec<usize> = settings.passes.iter().filter_map(|p| if let Pass::Light(k) = p { Some(*k) } else { None }).collect();
    let nl = scene.lights.len();
    // Draws only what the camera and the shutter use: a generator that ignores the lens gets the
    // lens centre, a zero-length shutter gives every sample the opening time (what
    // `sample_time` returns then), so the other draws are the same hashes as always.
    let use_time = close > open;
    let use_lens = rays.uses_lens();
    let (ww, wh) = (win.width() as usize, win.height() as usize);
    // The image is written in place, one band of tile rows per task (tiles of a band in order).
    let mut img = Image::new(ww as u32, wh as u32);
    progress.start("render", tile_count(settings));
    let band_accs: Vec<Vec<TileAccs>> = img
        .pixels
        .par_chunks_mut(ww * ts as usize)
        .enumerate()
        .map(|(band_y, band)| {
            let y0 = win.y0 + band_y as u32 * ts;
            let y1 = (y0 + ts).min(win.y1);
            let mut tracer = integ.tracer();
            let mut rec = RayRecord {
                depth_threshold: want_depth.then_some(DEPTH_THRESHOLD),
                per_light: if light_passes.is_empty() { Vec::new() } else { vec![DVec3::ZERO; nl] },
                segments: sink.map(|_| Vec::new()),
                ..RayRecord::default()
            };
            let extras = want_depth || !light_passes.is_empty() || settings.passes.contains(&Pass::Alpha);
            let mut band_out = Vec::new();
            for tile_x in 0..tx {
                let x0 = win.x0 + tile_x * ts;
                let x1 = (x0 + ts).min(win.x1);
                let mut accs = Vec::new();
                for py in y0..y1 {
                    let row = &mut band[(py - y0) as usize * ww..(py - y0 + 1) as usize * ww];
                    for px in x0..x1 {
                        let mut rgb = DVec3::ZERO;
                        let mut alpha = 0.0;
                        let pixel_key = if use_time { rng::hash(&[settings.seed, px as u64, py as u64, TAG_TIME_PERM]) } else { 0 };
                        let mut acc = PixelAcc { rgb: DVec3::ZERO, alpha: 0.0, depth: f64::INFINITY, lights: vec![DVec3::ZERO; rec.per_light.len()] };
                        // N ≤ MAX_SAMPLES_PER_AXIS, so N² and every index fit in u32.
                        for s in 0..n * n {
                            let key = rng::hash(&[settings.seed, px as u64, py as u64, s as u64]);
                            let (i, j) = ((s % n) as f64, (s / n) as f64);
                            let ux = rng::unit(rng::mix64(key ^ TAG_SUBPIXEL_X));
                            let uy = rng::unit(rng::mix64(key ^ TAG_SUBPIXEL_Y));
                            let sx = (px as f64 + (i + ux) / n as f64) / w as f64;
                            let sy = 1.0 - (py as f64 + (j + uy) / n as f64) / h as f64;
                            let time = if use_time { sample_time(open, close, s, n * n, pixel_key, rng::unit(rng::mix64(key ^ TAG_TIME))) } else { open };
                            let lens = if use_lens {
                                DVec2::new(rng::unit(rng::mix64(key ^ TAG_LENS_X)), rng::unit(rng::mix64(key ^ TAG_LENS_Y)))
                            } else {
                                DVec2::splat(0.5)
                            };
                            let cs = CameraSample { film: DVec2::new(sx, sy), lens, time };
                            let jitter = rng::unit(rng::mix64(key ^ TAG_JITTER));
                            let ray = rays.ray(&cs);
                            if let Some(hm) = &scene.holdout {
                                hm.fill_ray(px, py, &ray, rays, &mut rec.holdout);
                            }
                            let r = tracer.trace_into(&ray, jitter, key, &mut rec);
                            rgb += r.radiance;
                            alpha += r.alpha;
                            if let Some(t) = rec.depth {
                                acc.depth = acc.depth.min(rays.depth(&ray, t));
                            }
                            for (a, l) in acc.lights.iter_mut().zip(&rec.per_light) {
                                *a += *l;
                            }
                            if let (Some(sk), Some(segs)) = (sink, &rec.segments) {
                                sk.sample(px, py, s, inv_n2, &ray, segs);
                            }
                        }
                        let c = rgb * inv_n2;
                        let a = (alpha * inv_n2).clamp(0.0, 1.0);
                        row[(px - win.x0) as usize] = [c.x as f32, c.y as f32, c.z as f32, a as f32];
                        if extras {
                            acc.rgb = c;
                            acc.alpha = a;
                            acc.lights.iter_mut().for_each(|l| *l *= inv_n2);
                            accs.push(acc);
                        }
                    }
                }
                progress.advance("render", 1);
                if extras {
                    band_out.push((x0, y0, accs));
                }
            }
            band_out
        })
        .collect();
    progress.finish("render");
    let mut passes: Vec<PassImage> =
        settings.passes.iter().map(|&p| PassImage { pass: p, data: vec![0.0; ww * wh * p.channels()] }).collect();
    for (x0, y0, accs) in band_accs.into_iter().flatten() {
        let tw = (x0 + ts).min(win.x1) - x0;
        for (k, acc) in accs.iter().enumerate() {
            let (x, y) = (x0 - win.x0 + k as u32 % tw, y0 - win.y0 + k as u32 / tw);
            let idx = y as usize * ww + x as usize;
            for pi in &mut passes {
                let c = pi.pass.channels();
                let dst = &mut pi.data[idx * c..idx * c + c];
                match pi.pass {
                    Pass::Depth => dst[0] = acc.depth as f32,
                    Pass::Alpha => dst[0] = acc.alpha as f32,
                    Pass::Light(l) => {
                        let v = acc.lights.get(l).copied().unwrap_or(DVec3::ZERO);
                        dst.copy_from_slice(&[v.x as f32, v.y as f32, v.z as f32]);
                    }
                }
            }
        }
    }
    Ok((Film { width: w, height: h, window: win, image: img, passes }, RenderStats { lighting }))
}
