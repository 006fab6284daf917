//! Deep images: per pixel, depth-ordered samples (`Z`, `ZBack`, premultiplied RGBA) that composite
//! with other deep images by depth, built from the pieces every camera ray reports.
//!
//! # From rays to a deep pixel
//! A pixel's N² camera rays each report their pieces ([`Segment`]: own radiance, visible opacity,
//! transmittance, ray parameters; a surface hit last, with transmittance 0). For each ray `i` two
//! functions of camera depth `z` are built: the visible opacity `A_i(z)` (mean over RGB) and the
//! radiance `L_i(z)` (RGB) accumulated in front of `z`, sampled at the pieces' ends (a surface hit
//! is a step: two records at one depth). Inside a piece both grow as `g(u) = (1 − T_seg^u)/(1 −
//! T_seg)` of its contribution; dense pieces get sub-records so that the chord stays within the
//! tolerance. Each ray's records are compressed within `tol/2` (the deep-shadow-map compressor's
//! algorithm, on four channels), the pixel's functions are the weighted means `Ā`, `L̄` (evaluated
//! on the union of the rays' vertices) compressed again within `tol/2`, and consecutive vertices
//! `a < b` become one deep sample:
//!
//! `Z = z_a, ZBack = z_b, α = 1 − (1 − Ā_b)/(1 − Ā_a), C = (L̄_b − L̄_a)/(1 − Ā_a)`,
//!
//! empty intervals (α = 0, C = 0) left out. Compositing the samples front to back telescopes to
//! `C = L̄(∞)`, `α = Ā(∞)`: **flattening a deep pixel gives the flat pixel exactly** (up to f32
//! rounding), whatever the tolerance, because vertices are records and the last one is kept. The
//! tolerance bounds how far `Ā`, `L̄` are from the marched model *between* vertices, which is what
//! a deep merge with another image at another depth sees.
//!
//! # Alpha: grey or per channel
//! By default ([`DeepAlpha::Grey`]) alpha is one channel, the mean over RGB as in the flat image:
//! colour and alpha flatten exactly for any medium, but a deep merge treats a chromatic medium's
//! opacity as grey, so a surface behind a red-absorbing medium comes through with the mean
//! transmittance in every channel. [`DeepAlpha::Rgb`] also carries the visible opacity per channel
//! `A_c(z)` and writes OpenEXR's per-channel alphas `AR`, `AG`, `AB` beside `A`:
//!
//! `α_c = 1 − (1 − A_c,b)/(1 − A_c,a), C_c = (L_c,b − L_c,a)/(1 − A_c,a)`,
//!
//! so compositing channel `c` with its own alpha telescopes to `L_c(∞)` (the flat pixel again)
//! and a deep merge attenuates each channel by the medium's own transmittance. `A` stays the grey
//! alpha of the mean. The records always carry the three channel opacities; in grey mode they are
//! set to the mean, which the compressor already follows, so grey images are unchanged by it.
//!
//! Russian roulette reweights surviving rays in a way pieces do not carry, so deep output refuses
//! it (see [`DeepSink::new`]).

use super::error::{RenderError, invalid};
use super::film::{PixelWindow, SampleSink};
use super::image::Image;
use super::integrate::Segment;
use super::rays::{Ray, RayGenerator};
use glam::{DVec3, DVec4};
use std::sync::Mutex;

/// How deep samples carry alpha (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeepAlpha {
    /// One alpha, the mean over RGB (channel `A`).
    #[default]
    Grey,
    /// `A` plus one alpha per colour channel (`AR`, `AG`, `AB`).
    Rgb,
}

impl std::str::FromStr for DeepAlpha {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "grey" | "gray" => Ok(DeepAlpha::Grey),
            "rgb" => Ok(DeepAlpha::Rgb),
            _ => Err(format!("deep alpha '{s}': expected grey or rgb")),
        }
    }
}

/// One sample of a deep pixel: the depth interval `[z, z_back]` (camera depth, world units;
/// `z == z_back` for a surface) and its premultiplied RGBA.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeepSample {
    /// Front depth.
    pub z: f32,
    /// Back depth (≥ `z`).
    pub z_back: f32,
    /// Premultiplied colour and alpha.
    pub rgba: [f32; 4],
}

/// A deep image over a window of a `width × height` frame: each pixel's samples, front to back.
#[derive(Clone, Debug, PartialEq)]
pub struct DeepImage {
    /// Frame width (the display window).
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// The data window inside the frame.
    pub window: PixelWindow,
    /// Samples of window pixel `k` (row-major): `samples[offsets[k]..offsets[k + 1]]`.
    pub offsets: Vec<usize>,
    /// All samples.
    pub samples: Vec<DeepSample>,
    /// Per sample, the alpha of R, G and B (OpenEXR's `AR`, `AG`, `AB`), parallel to `samples`,
    /// when the image has them; `None`: every channel uses `rgba[3]`.
    pub channel_alpha: Option<Vec<[f32; 3]>>,
}

impl DeepImage {
    /// Samples of window pixel `(x, y)` (relative to the window's origin).
    pub fn pixel(&self, x: u32, y: u32) -> &[DeepSample] {
        let k = (y * self.window.width() + x) as usize;
        &self.samples[self.offsets[k]..self.offsets[k + 1]]
    }

    /// Total number of samples.
    pub fn sample_count(&self) -> usize {
        self.samples.len()
    }

    /// Composite every pixel's samples front to back (in their stored order, which is depth order
    /// for images nimbus writes): the flat RGBA image of the window.
    pub fn flatten(&self) -> Image {
        let (w, h) = (self.window.width(), self.window.height());
        let mut img = Image::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let k = (y * w + x) as usize;
                // Running opacity of R, G, B and A; each colour channel composites under its own.
                let mut acc = [0.0f64; 4];
                let mut opa = [0.0f64; 4];
                for (i, s) in self.samples[self.offsets[k]..self.offsets[k + 1]].iter().enumerate() {
                    let ca = self.channel_alpha.as_ref().map_or([s.rgba[3]; 3], |c| c[self.offsets[k] + i]);
                    let alphas = [ca[0], ca[1], ca[2], s.rgba[3]];
                    for c in 0..4 {
                        let t = 1.0 - opa[c];
                        acc[c] += t * s.rgba[c] as f64;
                        opa[c] += t * alphas[c] as f64;
                    }
                }
                acc[3] = opa[3];
                img.pixels[k] = acc.map(|v| v as f32);
            }
        }
        img
    }
}

/// Largest number of sub-records a dense piece is split into.
const MAX_SUB: usize = 16;

/// Accumulated functions at one depth: visible opacity `a = [A, A_r, A_g, A_b]` (`A` the mean)
/// and radiance `l = [L_r, L_g, L_b, 0]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Acc {
    a: DVec4,
    l: DVec4,
}

impl Acc {
    const ZERO: Acc = Acc { a: DVec4::ZERO, l: DVec4::ZERO };
    fn is_finite(self) -> bool {
        self.a.is_finite() && self.l.is_finite()
    }
    fn nan_to_zero(self) -> Acc {
        let z = |v: DVec4| DVec4::select(v.is_nan_mask(), DVec4::ZERO, v);
        Acc { a: z(self.a), l: z(self.l) }
    }
}

impl std::ops::Add for Acc {
    type Output = Acc;
    fn add(self, o: Acc) -> Acc {
        Acc { a: self.a + o.a, l: self.l + o.l }
    }
}
impl std::ops::AddAssign for Acc {
    fn add_assign(&mut self, o: Acc) {
        *self = *self + o;
    }
}
impl std::ops::Sub for Acc {
    type Output = Acc;
    fn sub(self, o: Acc) -> Acc {
        Acc { a: self.a - o.a, l: self.l - o.l }
    }
}
impl std::ops::Mul<f64> for Acc {
    type Output = Acc;
    fn mul(self, k: f64) -> Acc {
        Acc { a: self.a * k, l: self.l * k }
    }
}
impl std::ops::Div<f64> for Acc {
    type Output = Acc;
    fn div(self, k: f64) -> Acc {
        Acc { a: self.a / k, l: self.l / k }
    }
}
impl std::iter::Sum for Acc {
    fn sum<I: Iterator<Item = Acc>>(it: I) -> Acc {
        it.fold(Acc::ZERO, |x, y| x + y)
    }
}
impl crate::render::lighting::dsm::Channels for Acc {
    fn splat(v: f64) -> Self {
        Acc { a: DVec4::splat(v), l: DVec4::splat(v) }
    }
    fn min(self, o: Self) -> Self {
        Acc { a: self.a.min(o.a), l: self.l.min(o.l) }
    }
    fn max(self, o: Self) -> Self {
        Acc { a: self.a.max(o.a), l: self.l.max(o.l) }
    }
    fn within(self, lo: Self, hi: Self) -> bool {
        self.a.cmpge(lo.a).all() && self.a.cmple(hi.a).all() && self.l.cmpge(lo.l).all() && self.l.cmple(hi.l).all()
    }
}

/// A record of one ray's (or a pixel's) accumulated functions at depth `z`.
type Rec = (f64, Acc);

/// Compress depth-ordered records within `tol` per channel: runs of strictly increasing depth are
/// compressed greedily (the slope-window algorithm of `lighting::dsm::compress`, on four
/// channels); steps (two records at one depth) are always kept.
fn compress(recs: &[Rec], tol: f64) -> Vec<Rec> {
    let mut out = Vec::with_capacity(recs.len().min(64));
    let mut start = 0;
    for i in 1..=recs.len() {
        if i == recs.len() || recs[i].0 <= recs[i - 1].0 {
            compress_run(&recs[start..i], tol, &mut out);
            start = i;
        }
    }
    out
}

fn compress_run(run: &[Rec], tol: f64, out: &mut Vec<Rec>) {
    crate::render::lighting::dsm::compress_into(run, tol, out);
}

/// `g(u) = (1 − T^u)/(1 − T)` per channel (`u` for T = 1, 1 for T = 0 and u > 0).
fn growth(tseg: DVec3, u: f64) -> DVec3 {
    let g = |t: f64| {
        if t >= 1.0 {
            u
        } else if t <= 0.0 {
            if u > 0.0 { 1.0 } else { 0.0 }
        } else {
            -(u * t.ln()).exp_m1() / -(t.ln()).exp_m1()
        }
    };
    DVec3::new(g(tseg.x), g(tseg.y), g(tseg.z))
}

/// The records of one ray: accumulated `[A, L]` at every piece end (and inside dense pieces).
fn ray_records(ray: &Ray, rays: &dyn RayGenerator, segments: &[Segment], tol: f64, alpha: DeepAlpha, out: &mut Vec<Rec>) {
    out.clear();
    let mut t = DVec3::ONE;
    let mut acc = Acc::ZERO;
    let depth = |p: f64| rays.depth(ray, p);
    for s in segments {
        let (z0, z1) = (depth(s.t0), depth(s.t1));
        let add = |g: DVec3| {
            let ac = t * s.opacity * g;
            let a = ac.element_sum() / 3.0;
            let l = t * s.radiance * g;
            let ac = if alpha == DeepAlpha::Rgb { ac } else { DVec3::splat(a) };
            Acc { a: DVec4::new(a, ac.x, ac.y, ac.z), l: DVec4::new(l.x, l.y, l.z, 0.0) }
        };
        if out.last().is_none_or(|r| r.0 < z0 || (r.0 == z0 && r.1 != acc)) {
            out.push((z0, acc));
        }
        if s.t1 > s.t0 {
            // Sub-records so that the chord of g stays within tol: its bow is about a·τ/8.
            let tau = -(s.transmittance.max(DVec3::splat(1e-300))).element_sum().ln() / 3.0;
            let a = (t * s.opacity).element_sum() / 3.0;
            let m = if tol > 0.0 { ((a * tau / (8.0 * tol)).sqrt().ceil() as usize).clamp(1, MAX_SUB) } else { MAX_SUB };
            for j in 1..m {
                let u = j as f64 / m as f64;
                out.push((z0 + u * (z1 - z0), acc + add(growth(s.transmittance, u))));
            }
        }
        acc += add(DVec3::ONE);
        if !acc.is_finite() {
            acc = acc.nan_to_zero();
        }
        out.push((z1, acc));
        t *= s.transmittance;
    }
}

/// Value of piecewise-linear records at depth `z`: the left limit (`right = false`) or right limit.
/// Before the first record 0; after the last, the last.
fn eval(recs: &[Rec], z: f64, right: bool) -> Acc {
    let i = if right { recs.partition_point(|r| r.0 <= z) } else { recs.partition_point(|r| r.0 < z) };
    if i == 0 {
        return Acc::ZERO;
    }
    if i == recs.len() {
        return recs[i - 1].1;
    }
    let (za, va) = recs[i - 1];
    let (zb, vb) = recs[i];
    if right && za == z {
        return va;
    }
    if zb > za { va + (vb - va) * ((z - za) / (zb - za)) } else { vb }
}

/// The deep samples of one pixel from its rays' compressed records and weights.
fn pixel_samples(rays: &[(f64, Vec<Rec>)], tol: f64, alpha: DeepAlpha, out: &mut Vec<DeepSample>, out_alpha: &mut Vec<[f32; 3]>) {
    let mut zs: Vec<f64> = rays.iter().flat_map(|(_, r)| r.iter().map(|v| v.0)).collect();
    zs.sort_by(f64::total_cmp);
    zs.dedup();
    let mut mean: Vec<Rec> = Vec::with_capacity(zs.len() + 8);
    for &z in &zs {
        let left: Acc = rays.iter().map(|(w, r)| eval(r, z, false) * *w).sum();
        let right: Acc = rays.iter().map(|(w, r)| eval(r, z, true) * *w).sum();
        mean.push((z, left));
        if right != left {
            mean.push((z, right));
        }
    }
    let v = compress(&mean, 0.5 * tol);
    for pair in v.windows(2) {
        let ((za, va), (zb, vb)) = (pair[0], pair[1]);
        let ta = 1.0 - va.a.x;
        if !(ta > 1e-12) {
            break;
        }
        let grey = (1.0 - (1.0 - vb.a.x) / ta).clamp(0.0, 1.0);
        let dl = vb.l - va.l;
        let (c, ca) = match alpha {
            DeepAlpha::Grey => (dl / ta, [grey; 3]),
            DeepAlpha::Rgb => {
                // Each channel under its own transmittance; a channel already opaque adds nothing.
                let mut c = DVec4::ZERO;
                let mut ca = [0.0; 3];
                for k in 0..3 {
                    let tk = 1.0 - va.a[k + 1];
                    if tk > 1e-12 {
                        c[k] = dl[k] / tk;
                        ca[k] = (1.0 - (1.0 - vb.a[k + 1]) / tk).clamp(0.0, 1.0);
                    }
                }
                (c, ca)
            }
        };
        if grey == 0.0 && ca == [0.0; 3] && c.x == 0.0 && c.y == 0.0 && c.z == 0.0 {
            continue;
        }
        out.push(DeepSample { z: za as f32, z_back: zb as f32, rgba: [c.x as f32, c.y as f32, c.z as f32, grey as f32] });
        out_alpha.push(ca.map(|v| v as f32));
    }
}

/// Pixels in flight (rays received so far) and finished pixels, per shard.
#[derive(Default)]
struct Shard {
    pending: rustc_hash::FxHashMap<u32, Vec<(f64, Vec<Rec>)>>,
    done: Vec<(u32, Vec<DeepSample>, Vec<[f32; 3]>)>,
}

const SHARDS: usize = 64;

/// A [`SampleSink`] that builds a [`DeepImage`] of the render's window; pass it to
/// `render_film` and call [`DeepSink::finish`] afterwards.
pub struct DeepSink<'a> {
    rays: &'a dyn RayGenerator,
    window: PixelWindow,
    width: u32,
    height: u32,
    per_pixel: u32,
    tolerance: f64,
    alpha: DeepAlpha,
    shards: Vec<Mutex<Shard>>,
}

impl<'a> DeepSink<'a> {
    /// A sink for the window of `settings`-like values: frame `width × height`, `window`,
    /// `samples_per_axis²` rays per pixel made by `rays` (to convert ray distance to camera depth),
    /// merge tolerance `tolerance` (absolute, on alpha and premultiplied radiance; finite, ≥ 0).
    /// `roulette` must be `None`: the pieces of a ray that survived roulette do not carry its
    /// reweighting, so its deep image would not flatten to the render.
    pub fn new(
        rays: &'a dyn RayGenerator,
        width: u32,
        height: u32,
        window: PixelWindow,
        samples_per_axis: u32,
        tolerance: f64,
        roulette: Option<f64>,
    ) -> Result<Self, RenderError> {
        if !(tolerance >= 0.0 && tolerance.is_finite()) {
            return Err(invalid("deep_tolerance", format!("{tolerance} must be finite and ≥ 0 (e.g. 0.001)")));
        }
        if let Some(q) = roulette {
            return Err(invalid(
                "roulette",
                format!("Russian roulette ({q}) cannot be used with deep output: the deep pieces would not flatten to the image (drop roulette)"),
            ));
        }
        window.validate(width, height)?;
        Ok(DeepSink {
            rays,
            window,
            width,
            height,
            per_pixel: samples_per_axis.max(1).pow(2),
            tolerance,
            alpha: DeepAlpha::Grey,
            shards: (0..SHARDS).map(|_| Mutex::new(Shard::default())).collect(),
        })
    }

    /// Carry alpha as `alpha` (default grey; see the module docs).
    pub fn with_alpha(mut self, alpha: DeepAlpha) -> Self {
        self.alpha = alpha;
        self
    }

    /// The deep image of every pixel received (pixels that got no sample are empty).
    pub fn finish(self) -> DeepImage {
        let n = (self.window.width() * self.window.height()) as usize;
        let mut per: Vec<(Vec<DeepSample>, Vec<[f32; 3]>)> = vec![Default::default(); n];
        for s in self.shards {
            let s = s.into_inner().unwrap_or_else(|e| e.into_inner());
            for (k, v, a) in s.done {
                per[k as usize] = (v, a);
            }
        }
        let total = per.iter().map(|p| p.0.len()).sum();
        let mut offsets = Vec::with_capacity(n + 1);
        let mut samples = Vec::with_capacity(total);
        let mut alphas = Vec::with_capacity(if self.alpha == DeepAlpha::Rgb { total } else { 0 });
        offsets.push(0);
        for (v, a) in per {
            samples.extend(v);
            if self.alpha == DeepAlpha::Rgb {
                alphas.extend(a);
            }
            offsets.push(samples.len());
        }
        let channel_alpha = (self.alpha == DeepAlpha::Rgb).then_some(alphas);
        DeepImage { width: self.width, height: self.height, window: self.window, offsets, samples, channel_alpha }
    }
}

impl SampleSink for DeepSink<'_> {
    fn sample(&self, px: u32, py: u32, _index: u32, weight: f64, ray: &Ray, segments: &[Segment]) {
        let w = &self.window;
        if px < w.x0 || px >= w.x1 || py < w.y0 || py >= w.y1 {
            return;
        }
        let k = (py - w.y0) * w.width() + (px - w.x0);
        let mut recs = Vec::new();
        ray_records(ray, self.rays, segments, 0.5 * self.tolerance, self.alpha, &mut recs);
        let recs = compress(&recs, 0.5 * self.tolerance);
        let mut shard = self.shards[k as usize % SHARDS].lock().unwrap_or_else(|e| e.into_inner());
        let list = shard.pending.entry(k).or_default();
        list.push((weight, recs));
        if list.len() as u32 >= self.per_pixel {
            let list = shard.pending.remove(&k).unwrap_or_default();
            drop(shard);
            let (mut out, mut alpha) = (Vec::new(), Vec::new());
            pixel_samples(&list, self.tolerance, self.alpha, &mut out, &mut alpha);
            self.shards[k as usize % SHARDS].lock().unwrap_or_else(|e| e.into_inner()).done.push((k, out, alpha));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compress_keeps_steps_and_ends_and_stays_within_tolerance() {
        let recs: Vec<Rec> = (0..50)
            .map(|i| {
                let z = i as f64 * 0.1;
                let v = DVec4::splat(1.0 - (-z).exp());
                (z, Acc { a: v, l: v })
            })
            .chain([(4.9, Acc { a: DVec4::ONE, l: DVec4::ONE }), (6.0, Acc { a: DVec4::ONE, l: DVec4::ONE })])
            .collect();
        let v = compress(&recs, 1e-3);
        assert!(v.len() < recs.len() * 2 / 3, "{} of {}", v.len(), recs.len());
        assert!(compress(&recs, 1e-2).len() < v.len(), "a larger tolerance keeps fewer vertices");
        assert_eq!(v.first(), recs.first());
        assert_eq!(v.last(), recs.last());
        assert!(v.windows(2).any(|p| p[0].0 == 4.9 && p[1].0 == 4.9), "the step is kept");
        for r in &recs[..50] {
            let d = eval(&v, r.0, false) - r.1;
            let e = d.a.abs().max_element().max(d.l.abs().max_element());
            assert!(e <= 1e-3 + 1e-12, "z {}: {e}", r.0);
        }
    }

    #[test]
    fn growth_is_the_exponential_profile() {
        let t = DVec3::new(0.5, 1.0, 0.0);
        let g = growth(t, 0.5);
        assert!((g.x - (1.0 - 0.5f64.sqrt()) / 0.5).abs() < 1e-12);
        assert_eq!(g.y, 0.5);
        assert_eq!(g.z, 1.0);
        assert_eq!(growth(t, 1.0), DVec3::ONE);
    }
}
