//! Holdouts: objects of the shot that are not rendered but hide what lies behind them, so that a
//! volume composites with the renders of those objects.
//!
//! # Holdout maps
//! Every holdout becomes, once per render, a per-pixel **holdout transmittance** `H(z)` over
//! camera depth `z` ([`HoldoutMap`]): 1 in front of every holdout, falling to what the holdouts
//! let through behind them. Geometric holdouts (a [`Holdout::Plane`], an opaque level set, a
//! triangle mesh) are ray traced with `M × M` jittered rays per pixel (hashed from the seed and the
//! pixel, like the render's own rays): each ray's first hit at depth `z_i` cuts `1/M²` of the pixel,
//! so `H` is a staircase. A deep image ([`Holdout::Deep`], e.g. a surface renderer's deep EXR of
//! the same camera) gives `H(z) = Π_s (1 − α_s)^{f_s(z)}`, `f_s` the fraction of sample `s` in
//! front of `z` (0 before its `Z`, 1 after its `ZBack`, linear between: OpenEXR's model of a
//! volumetric sample). Several holdouts multiply.
//!
//! # In the integrator
//! A camera ray of pixel `p` gets `p`'s function converted to its own ray parameter
//! ([`RayHoldout`]). What a piece `[t0, t1]` *adds* (radiance and visible opacity) is scaled by
//! `∫ H dG / G(1)` over the piece, where `G(u) = (1 − T_seg^u)/(1 − T_seg)` is how the piece's
//! contribution grows along it (the same homogeneous model as the piece itself, and as OpenEXR's
//! splitting of a deep sample); the ray's own transmittance is unchanged. A surface hit's colour
//! and opacity are scaled by `H(t_hit)`. So a holdout removes colour *and* alpha behind it and adds
//! neither: a holdout with `H = 1` leaves the image bit-identical (every factor is exactly 1), and
//! a plane at the near plane gives alpha 0.
//!
//! Holdouts act on camera rays. As an option ([`crate::render::Scene::shadow_holdouts`], the
//! scene's `[film] holdout_shadows`), the geometric ones also block shadow rays — brute force,
//! voxelized lighting and deep shadow maps alike — so a holdout object casts its shadow on the
//! volume as the real object would; a shadow ray that meets one gets `T_shadow = 0`, like one that
//! meets a surface. A deep-image holdout cannot: it describes the object only as the camera sees
//! it.

use super::deep::DeepImage;
use super::error::{RenderError, invalid};
use super::film::PixelWindow;
use super::integrate::RenderSettings;
use super::rays::{CameraSample, Ray, RayGenerator};
use super::rng;
use super::surface::LevelSetSurface;
use crate::levelset::Bvh;
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use std::sync::Arc;

/// One holdout object.
pub enum Holdout {
    /// The plane through `point` with normal `normal`: every ray that crosses it (from either side)
    /// is held out behind the crossing.
    Plane {
        /// A point of the plane (world).
        point: DVec3,
        /// Its normal (world, non-zero).
        normal: DVec3,
    },
    /// An opaque level set (its surface at the isovalue), sphere traced.
    LevelSet(Box<LevelSetSurface>),
    /// A triangle mesh in world space, ray traced through its BVH.
    Mesh(Arc<Bvh>),
    /// A deep image of the frame: per pixel, held out by its samples' alpha over depth.
    Deep(Arc<DeepImage>),
}

// The renderer's tags of the sub-pixel position and time (renderer.rs).
const TAG_SUBPIXEL_X: u64 = 0x5058;
const TAG_SUBPIXEL_Y: u64 = 0x5059;
const TAG_TIME: u64 = 0x544D;
/// Relative distance within which a holdout step counts as lying on a piece's boundary.
const SNAP: f64 = 1e-9;

/// Per-pixel holdout transmittance functions of a render's window (see the module docs).
#[derive(Clone, Debug)]
pub struct HoldoutMap {
    window: PixelWindow,
    /// Vertices of window pixel `k`: `verts[offsets[k]..offsets[k+1]]`; none means `H = 1`.
    offsets: Vec<u32>,
    /// `(camera depth, H)`, depth non-decreasing; two vertices at one depth are a step.
    verts: Vec<(f64, f32)>,
}

/// A pixel's holdout function on one camera ray's parameter: vertices `(t, H)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RayHoldout {
    verts: Vec<(f64, f64)>,
}

/// `(1 − T^u)/(1 − T)` per channel (`u` when T = 1; 1 when T = 0 and u > 0).
fn growth(tseg: DVec3, u: f64) -> DVec3 {
    let g = |t: f64| {
        if u >= 1.0 {
            1.0
        } else if u <= 0.0 {
            0.0
        } else if t >= 1.0 {
            u
        } else if t <= 0.0 {
            1.0
        } else {
            -(u * t.ln()).exp_m1() / -(t.ln()).exp_m1()
        }
    };
    DVec3::new(g(tseg.x), g(tseg.y), g(tseg.z))
}

impl RayHoldout {
    /// `H` just after parameter `t` (steps at `t`, or within a billionth of it, count as passed).
    pub fn at(&self, t: f64) -> f64 {
        let t = t + SNAP * t.abs().max(1.0);
        let v = &self.verts;
        let i = v.partition_point(|p| p.0 <= t);
        if i == 0 {
            return 1.0;
        }
        if i == v.len() {
            return v[i - 1].1;
        }
        let ((ta, ha), (tb, hb)) = (v[i - 1], v[i]);
        if tb > ta { ha + (hb - ha) * ((t - ta) / (tb - ta)) } else { hb }
    }

    /// The factor on what piece `[t0, t1]` with transmittance `tseg` adds: `∫ H dG / G(1)`.
    pub fn piece(&self, t0: f64, t1: f64, tseg: DVec3) -> DVec3 {
        let v = &self.verts;
        if v.is_empty() {
            return DVec3::ONE;
        }
        let eps = SNAP * t1.abs().max(1.0);
        let (lo, hi) = (t0 + eps, t1 - eps);
        if !(t1 - t0 > 2.0 * eps) {
            return DVec3::splat(self.at(t0));
        }
        // Breakpoints strictly inside the piece.
        let a = v.partition_point(|p| p.0 <= lo);
        let b = v.partition_point(|p| p.0 < hi);
        if a >= b {
            return DVec3::splat(self.at(0.5 * (t0 + t1)));
        }
        let mut out = DVec3::ZERO;
        let mut ua = 0.0;
        let mut ga = DVec3::ZERO;
        let len = t1 - t0;
        for tb in v[a..b].iter().map(|p| p.0).chain([t1]) {
            let ub = ((tb - t0) / len).clamp(0.0, 1.0);
            if ub > ua {
                let gb = growth(tseg, ub);
                out += self.at(t0 + 0.5 * (ua + ub) * len) * (gb - ga);
                ua = ub;
                ga = gb;
            }
        }
        out
    }
}

/// Value of right-continuous vertices `(z, h)` at `z` (`right`: after a step at `z`).
fn eval(v: &[(f64, f64)], z: f64, right: bool) -> f64 {
    let i = if right { v.partition_point(|p| p.0 <= z) } else { v.partition_point(|p| p.0 < z) };
    if i == 0 {
        return 1.0;
    }
    if i == v.len() {
        return v[i - 1].1;
    }
    let ((za, ha), (zb, hb)) = (v[i - 1], v[i]);
    if right && za == z {
        return ha;
    }
    if zb > za { ha + (hb - ha) * ((z - za) / (zb - za)) } else { hb }
}

/// `H(z)` of one pixel of a deep image: vertices at every sample's `Z` and `ZBack`.
fn deep_pixel(samples: &[super::deep::DeepSample]) -> Vec<(f64, f64)> {
    if samples.iter().all(|s| !(s.rgba[3] > 0.0)) {
        return Vec::new();
    }
    let mut zs: Vec<f64> = samples.iter().flat_map(|s| [s.z as f64, s.z_back as f64]).collect();
    zs.sort_by(f64::total_cmp);
    zs.dedup();
    let h = |z: f64, right: bool| -> f64 {
        samples
            .iter()
            .map(|s| {
                let a = (s.rgba[3] as f64).clamp(0.0, 1.0);
                let (z0, z1) = (s.z as f64, s.z_back as f64);
                let f = if z < z0 || (!right && z == z0) {
                    0.0
                } else if z > z1 || (right && z == z1) || z1 <= z0 {
                    1.0
                } else {
                    (z - z0) / (z1 - z0)
                };
                if f == 0.0 { 1.0 } else if a >= 1.0 { 0.0 } else { (1.0 - a).powf(f) }
            })
            .product()
    };
    let mut out = Vec::with_capacity(zs.len() + 4);
    for z in zs {
        let (l, r) = (h(z, false), h(z, true));
        out.push((z, l));
        if r != l {
            out.push((z, r));
        }
    }
    out
}

impl Holdout {
    /// Check the holdout's parameters.
    pub fn validate(&self) -> Result<(), RenderError> {
        if let Holdout::Plane { point, normal } = self
            && !(point.is_finite() && normal.is_finite() && normal.length_squared() > 0.0)
        {
            return Err(invalid("holdout plane", format!("point {point} and normal {normal} must be finite, the normal non-zero")));
        }
        Ok(())
    }
}

/// Ray tests against geometric holdouts, with per-thread level-set samplers.
pub(crate) struct HoldoutTracer<'a> {
    geo: Vec<&'a Holdout>,
    surfaces: Vec<super::surface::SurfaceSampler<'a>>,
}

impl<'a> HoldoutTracer<'a> {
    /// A tracer of the geometric holdouts among `holdouts` (deep images are skipped).
    pub(crate) fn new(holdouts: impl IntoIterator<Item = &'a Holdout>) -> Self {
        let geo: Vec<&Holdout> = holdouts.into_iter().filter(|h| !matches!(h, Holdout::Deep(_))).collect();
        let surfaces = geo.iter().filter_map(|h| if let Holdout::LevelSet(s) = h { Some(s.sampler()) } else { None }).collect();
        HoldoutTracer { geo, surfaces }
    }

    /// No geometric holdout to test.
    pub(crate) fn is_empty(&self) -> bool {
        self.geo.is_empty()
    }

    /// First hit along `ray` in `[t_min, t_max]` (ray parameter), if any.
    pub(crate) fn first_hit(&mut self, ray: &Ray) -> Option<f64> {
        let mut best: Option<f64> = None;
        let mut si = 0;
        // A hit a hair in front of t_min (the near plane itself, after rounding) counts as at t_min.
        let t_lo = ray.t_min - SNAP * ray.t_min.abs().max(1.0);
        for h in &self.geo {
            let t_max = best.unwrap_or(ray.t_max);
            let t = match h {
                Holdout::Plane { point, normal } => {
                    let den = normal.dot(ray.dir);
                    let t = normal.dot(*point - ray.origin) / den;
                    (den != 0.0 && t >= t_lo && t <= t_max).then_some(t.max(ray.t_min))
                }
                Holdout::Mesh(bvh) => bvh.ray_hit(ray.origin, ray.dir, t_lo, t_max).map(|t| t.max(ray.t_min)),
                Holdout::LevelSet(_) => {
                    let s = &mut self.surfaces[si];
                    si += 1;
                    s.intersect_t(&Ray { t_max, ..*ray })
                }
                Holdout::Deep(_) => None,
            };
            if let Some(t) = t {
                best = Some(best.map_or(t, |b| b.min(t)));
            }
        }
        best
    }
}

impl HoldoutMap {
    /// Build the map of `holdouts` for the window of `settings`, seen through `rays`, tracing
    /// `samples_per_axis²` jittered rays per pixel for the geometric ones.
    pub fn build(holdouts: &[Holdout], rays: &dyn RayGenerator, settings: &RenderSettings, samples_per_axis: u32) -> Result<Self, RenderError> {
        if samples_per_axis == 0 || samples_per_axis > 64 {
            return Err(invalid("holdout samples", format!("{samples_per_axis} per axis: must be in [1, 64] (e.g. 4)")));
        }
        for h in holdouts {
            h.validate()?;
            if let Holdout::Deep(d) = h
                && (d.width != settings.width || d.height != settings.height)
            {
                return Err(invalid(
                    "holdout deep image",
                    format!("its frame is {}x{}, the render's {}x{}: render the holdout at the same resolution", d.width, d.height, settings.width, settings.height),
                ));
            }
        }
        let win = settings.window();
        let any_geo = holdouts.iter().any(|h| !matches!(h, Holdout::Deep(_)));
        let deeps: Vec<&DeepImage> = holdouts.iter().filter_map(|h| if let Holdout::Deep(d) = h { Some(&**d) } else { None }).collect();
        let (w, h) = (settings.width as f64, settings.height as f64);
        let n = samples_per_axis;
        let m2 = (n * n) as f64;
        let [open, close] = settings.shutter;
        let rows: Vec<Vec<Vec<(f64, f64)>>> = (win.y0..win.y1)
            .into_par_iter()
            .map(|py| {
                let mut tracer = HoldoutTracer::new(holdouts);
                let mut hits = Vec::new();
                (win.x0..win.x1)
                    .map(|px| {
                        let mut verts = Vec::new();
                        if any_geo {
                            hits.clear();
                            for s in 0..n * n {
                                // The render's own sample pattern (renderer.rs): with as many
                                // holdout rays as camera rays, they are the camera rays' positions.
                                let key = rng::hash(&[settings.seed, px as u64, py as u64, s as u64]);
                                let (i, j) = ((s % n) as f64, (s / n) as f64);
                                let ux = rng::unit(rng::mix64(key ^ TAG_SUBPIXEL_X));
                                let uy = rng::unit(rng::mix64(key ^ TAG_SUBPIXEL_Y));
                                let time = if close > open { open + (close - open) * rng::unit(rng::mix64(key ^ TAG_TIME)) } else { open };
                                let cs = CameraSample {
                                    film: DVec2::new((px as f64 + (i + ux) / n as f64) / w, 1.0 - (py as f64 + (j + uy) / n as f64) / h),
                                    lens: DVec2::splat(0.5),
                                    time,
                                };
                                let ray = rays.ray(&cs);
                                if let Some(t) = tracer.first_hit(&ray) {
                                    hits.push(rays.depth(&ray, t));
                                }
                            }
                            hits.sort_by(f64::total_cmp);
                            let mut k = 0;
                            while k < hits.len() {
                                let z = hits[k];
                                let before = 1.0 - k as f64 / m2;
                                while k < hits.len() && hits[k] == z {
                                    k += 1;
                                }
                                verts.push((z, before));
                                verts.push((z, 1.0 - k as f64 / m2));
                            }
                        }
                        for d in &deeps {
                            let dw = d.window;
                            if px < dw.x0 || px >= dw.x1 || py < dw.y0 || py >= dw.y1 {
                                continue;
                            }
                            let dv = deep_pixel(d.pixel(px - dw.x0, py - dw.y0));
                            verts = multiply(&verts, &dv);
                        }
                        verts
                    })
                    .collect()
            })
            .collect();
        let mut offsets = vec![0u32];
        let mut all = Vec::new();
        for v in rows.into_iter().flatten() {
            all.extend(v.into_iter().map(|(z, h)| (z, h as f32)));
            let len = u32::try_from(all.len()).map_err(|_| invalid("holdout", "more than 4 billion holdout vertices"))?;
            offsets.push(len);
        }
        Ok(HoldoutMap { window: win, offsets, verts: all })
    }

    /// Number of stored vertices (a size measure).
    pub fn vertex_count(&self) -> usize {
        self.verts.len()
    }

    /// `H` of frame pixel `(px, py)` at camera depth `z` (after any step at `z`); 1 outside the
    /// window.
    pub fn at(&self, px: u32, py: u32, z: f64) -> f64 {
        let v = self.pixel(px, py);
        let v: Vec<(f64, f64)> = v.iter().map(|&(z, h)| (z, h as f64)).collect();
        eval(&v, z, true)
    }

    fn pixel(&self, px: u32, py: u32) -> &[(f64, f32)] {
        let w = &self.window;
        if px < w.x0 || px >= w.x1 || py < w.y0 || py >= w.y1 {
            return &[];
        }
        let k = ((py - w.y0) * w.width() + (px - w.x0)) as usize;
        &self.verts[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }

    /// Set `out` to frame pixel `(px, py)`'s function on `ray`'s parameter (`None` where the pixel
    /// has no holdout). Camera depth must be affine in the ray parameter, as for every camera.
    pub fn fill_ray(&self, px: u32, py: u32, ray: &Ray, rays: &dyn RayGenerator, out: &mut Option<RayHoldout>) {
        let v = self.pixel(px, py);
        if v.is_empty() {
            *out = None;
            return;
        }
        let d0 = rays.depth(ray, 0.0);
        let d1 = rays.depth(ray, 1.0) - d0;
        let r = out.get_or_insert_with(RayHoldout::default);
        r.verts.clear();
        if !(d1 > 0.0) {
            *out = None;
            return;
        }
        r.verts.extend(v.iter().map(|&(z, h)| ((z - d0) / d1, h as f64)));
    }
}

/// Product of two holdout functions (vertices on the union of their depths).
fn multiply(a: &[(f64, f64)], b: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if a.is_empty() {
        return b.to_vec();
    }
    if b.is_empty() {
        return a.to_vec();
    }
    let mut zs: Vec<f64> = a.iter().chain(b).map(|p| p.0).collect();
    zs.sort_by(f64::total_cmp);
    zs.dedup();
    let mut out = Vec::with_capacity(zs.len() * 2);
    for z in zs {
        let l = eval(a, z, false) * eval(b, z, false);
        let r = eval(a, z, true) * eval(b, z, true);
        out.push((z, l));
        if r != l {
            out.push((z, r));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_inside_a_piece_splits_its_contribution_by_the_growth_profile() {
        let h = RayHoldout { verts: vec![(1.5, 1.0), (1.5, 0.0)] };
        let t = DVec3::new(0.25, 1.0, 0.0);
        let f = h.piece(1.0, 2.0, t);
        // Half of the piece in front: G(0.5).
        assert!((f.x - (1.0 - 0.5) / 0.75).abs() < 1e-12, "{f}");
        assert!((f.y - 0.5).abs() < 1e-12);
        assert_eq!(f.z, 1.0, "an opaque piece is all in front");
        assert_eq!(h.piece(0.0, 1.0, t), DVec3::ONE);
        assert_eq!(h.piece(1.5, 2.0, t), DVec3::ZERO, "a step on the piece's start holds it all out");
        assert_eq!(h.at(1.5), 0.0);
        assert_eq!(h.at(1.4), 1.0);
    }

    #[test]
    fn deep_holdout_pixels_follow_openexr_splitting() {
        use super::super::deep::DeepSample;
        let s = [DeepSample { z: 1.0, z_back: 3.0, rgba: [0.0, 0.0, 0.0, 0.75] }, DeepSample { z: 4.0, z_back: 4.0, rgba: [0.0; 4].map(|_| 1.0) }];
        let v = deep_pixel(&s);
        assert_eq!(eval(&v, 0.5, true), 1.0);
        assert!((eval(&v, 3.0, true) - 0.25).abs() < 1e-12);
        assert!((eval(&v, 3.9, true) - 0.25).abs() < 1e-12);
        assert_eq!(eval(&v, 4.0, true), 0.0);
        assert!((eval(&v, 4.0, false) - 0.25).abs() < 1e-12);
        assert!(deep_pixel(&[DeepSample { z: 1.0, z_back: 2.0, rgba: [0.5, 0.0, 0.0, 0.0] }]).is_empty(), "alpha 0 holds nothing out");
    }
}
