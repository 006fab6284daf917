//! Deep shadow maps: per light, a shadow camera whose pixels store the transmittance along their ray
//! as a compressed piecewise-linear function of depth (Lokovic & Veach, "Deep Shadow Maps", 2000).
//!
//! # Shadow camera
//! * Distant light: orthographic along the light direction, a square frame covering the world
//!   bounding box of all media; depth = distance along the light direction from the frame plane on
//!   the light side, so a point's lookup depth is `h_max − p·d` (exactly the depth its own pixel ray
//!   reaches it at).
//! * Point or spot light outside the media bounds: one square perspective frustum from the light,
//!   aimed at the bounds' centre and just covering their eight corners, or the spot's cone when that
//!   is narrower. A point light inside the bounds (or needing more than ±80°) gets a cube map: six
//!   90° faces of `resolution²` pixels each (bilinear filtering clamps at face edges). Depth = distance
//!   to the light, and a point is looked up at its own distance to the light.
//!
//! # Pixel functions
//! Each pixel's ray starts at its centre (x + 0.5, no jitter: the map is deterministic and filtering
//! does the antialiasing) and is marched away from the light with the same model as a brute-force
//! shadow ray: pieces of at most the scene's shadow step (split at media bounds, empty space skipped)
//! treated as homogeneous at their midpoint. Inside a piece T is exactly exponential; it is recorded
//! at sub-points spaced so that each interval has optical depth ≤ `τ_max = clamp(√(2·tol), 0.01,
//! 0.1)`, so that the chord between records departs from the exponential by at most
//! `τ_max²/8 ≤ tol/4`. The records are compressed greedily within `0.75·tol` (a segment is extended
//! while the window of admissible slopes through its start, built from every skipped record ± the
//! tolerance, still contains the slope to the candidate end; vertices are records). The stored
//! function is therefore within `tol` of the marched transmittance model at every depth along the
//! pixel ray. A ray stops once every channel is below the render cutoff (later depths read the last
//! value, like a brute-force ray that stops).
//!
//! # Lookup and bias
//! A point is projected into the map and the four nearest pixel centres' functions are evaluated at
//! the point's depth (binary search, linear interpolation; before the first vertex T = 1, after the
//! last the last value) and blended bilinearly. Because every neighbour is evaluated at the point's
//! own depth (not the depth where the neighbour's ray passes closest), there is no surface-style
//! self-shadowing acne; the remaining bias is a blur of the transmittance over about one map pixel
//! across the light direction (O(pixel²) where T is smooth), plus the pixel rays' own shadow-step
//! error.

use crate::render::error::{RenderError, invalid};
use crate::render::integrate::{RenderSettings, Scene, merge};
use crate::render::{Light, MediumSampler, Ray};
use glam::DVec3;
use rayon::prelude::*;

/// Largest tangent of a single perspective frustum's half-angle (tan 80°).
const MAX_TAN: f64 = 5.671_281_819_617_709;

/// One perspective face: unit axis, right and up, half-angle tangent.
#[derive(Clone, Copy, Debug)]
struct Face {
    axis: DVec3,
    right: DVec3,
    up: DVec3,
    tan_half: f64,
}

#[derive(Clone, Debug)]
enum Projection {
    /// Frame plane spanned by `u`, `v` at height `h_max` along `d` (toward the light).
    Ortho { u: DVec3, v: DVec3, d: DVec3, u0: f64, v0: f64, size: f64, h_max: f64 },
    /// Faces seen from `pos`; a cube map when `cube` (faces ordered +X, −X, +Y, −Y, +Z, −Z).
    Persp { pos: DVec3, faces: Vec<Face>, cube: bool },
}

/// One built row of a map: per-pixel vertex counts, then the row's depths and RGB values.
type RowOut = (Vec<u32>, Vec<f32>, Vec<[f32; 3]>);

/// A deep shadow map of one light.
pub struct DeepShadowMap {
    res: u32,
    tolerance: f64,
    proj: Projection,
    depth_max: f64,
    /// Time (frames) the map is built at: the shutter's centre (moving media cast the shadow of
    /// their pose at mid-shutter).
    time: f64,
    /// Vertex range of pixel `k` (faces × res × res, row-major per face): `offsets[k]..offsets[k+1]`.
    offsets: Vec<u32>,
    depths: Vec<f32>,
    values: Vec<[f32; 3]>,
}

/// Values the piecewise-linear compressor works on: glam vectors of any width, compared per
/// channel.
pub trait Channels: Copy + std::ops::Add<Output = Self> + std::ops::Sub<Output = Self> + std::ops::Div<f64, Output = Self> {
    /// Every channel `v`.
    fn splat(v: f64) -> Self;
    /// Channel-wise minimum.
    fn min(self, o: Self) -> Self;
    /// Channel-wise maximum.
    fn max(self, o: Self) -> Self;
    /// True when every channel of `self` lies in `[lo, hi]`.
    fn within(self, lo: Self, hi: Self) -> bool;
}

macro_rules! channels {
    ($t:ty) => {
        impl Channels for $t {
            fn splat(v: f64) -> Self {
                <$t>::splat(v)
            }
            fn min(self, o: Self) -> Self {
                <$t>::min(self, o)
            }
            fn max(self, o: Self) -> Self {
                <$t>::max(self, o)
            }
            fn within(self, lo: Self, hi: Self) -> bool {
                self.cmpge(lo).all() && self.cmple(hi).all()
            }
        }
    };
}
channels!(DVec3);
channels!(glam::DVec4);

/// Compress depth-sorted records into piecewise-linear vertices (a subset of the records, first
/// and last kept) whose interpolant is within `tol` of every record, per channel: the greedy
/// slope window (a vertex is dropped while one line through the last kept vertex stays within
/// `tol` of every record since).
pub fn compress_into<V: Channels>(samples: &[(f64, V)], tol: f64, out: &mut Vec<(f64, V)>) {
    let n = samples.len();
    if n <= 2 {
        out.extend_from_slice(samples);
        return;
    }
    out.push(samples[0]);
    let mut s = 0;
    let (mut lo, mut hi) = (V::splat(f64::NEG_INFINITY), V::splat(f64::INFINITY));
    let mut k = 1;
    while k < n {
        let (zs, vs) = samples[s];
        let (zk, vk) = samples[k];
        let dz = zk - zs;
        let slope = (vk - vs) / dz;
        if slope.within(lo, hi) {
            lo = lo.max((vk - V::splat(tol) - vs) / dz);
            hi = hi.min((vk + V::splat(tol) - vs) / dz);
            k += 1;
        } else {
            s = k - 1;
            out.push(samples[s]);
            lo = V::splat(f64::NEG_INFINITY);
            hi = V::splat(f64::INFINITY);
        }
    }
    if s != n - 1 {
        out.push(samples[n - 1]);
    }
}

/// Compress depth-sorted transmittance records into piecewise-linear vertices within `tol` per
/// channel ([`compress_into`]).
pub fn compress(samples: &[(f64, DVec3)], tol: f64) -> Vec<(f64, DVec3)> {
    let mut out = Vec::with_capacity(samples.len().min(64));
    compress_into(samples, tol, &mut out);
    out
}

/// Piecewise-linear function of depth-sorted `vertices` at `depth`: 1 before the first vertex, the
/// last value after the last.
pub fn eval(vertices: &[(f64, DVec3)], depth: f64) -> DVec3 {
    let i = vertices.partition_point(|v| v.0 <= depth);
    if i == 0 {
        return DVec3::ONE;
    }
    if i == vertices.len() {
        return vertices[i - 1].1;
    }
    let (z0, t0) = vertices[i - 1];
    let (z1, t1) = vertices[i];
    let w = if z1 > z0 { (depth - z0) / (z1 - z0) } else { 1.0 };
    t0 + (t1 - t0) * w
}

/// World bounds of all media, or an error naming what is unbounded.
fn media_bounds(scene: &Scene) -> Result<Option<(DVec3, DVec3)>, RenderError> {
    let mut b: Option<(DVec3, DVec3)> = None;
    for (i, m) in scene.media.iter().enumerate() {
        let Some((lo, hi)) = m.world_bounds() else {
            return Err(invalid("lighting", format!("medium {} has no bounds: deep shadow maps need bounded media", i + 1)));
        };
        if lo.cmpgt(hi).any() {
            continue;
        }
        b = Some(match b {
            None => (lo, hi),
            Some((a, c)) => (a.min(lo), c.max(hi)),
        });
    }
    Ok(b)
}

fn corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|i| {
        DVec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

fn face(axis: DVec3, tan_half: f64) -> Face {
    let (right, up) = axis.any_orthonormal_pair();
    Face { axis, right, up, tan_half }
}

/// Scratch and samplers of one building thread.
struct Marcher<'a> {
    scene: &'a Scene,
    samplers: Vec<Box<dyn MediumSampler + 'a>>,
    surfaces: Vec<crate::render::surface::SurfaceSampler<'a>>,
    /// Holdouts that block shadow rays (opaque like surfaces).
    holdouts: crate::render::holdout::HoldoutTracer<'a>,
    clips: Vec<Option<(f64, f64)>>,
    ends: Vec<f64>,
    live: Vec<(f64, f64)>,
    step: f64,
    cutoff: f64,
    tau_max: f64,
}

impl<'a> Marcher<'a> {
    fn new(scene: &'a Scene, settings: &RenderSettings, tolerance: f64) -> Self {
        Marcher {
            scene,
            samplers: scene.media.iter().map(|m| m.sampler()).collect(),
            surfaces: scene.surfaces.iter().map(|s| s.sampler()).collect(),
            holdouts: crate::render::holdout::HoldoutTracer::new(&scene.shadow_holdouts),
            clips: Vec::new(),
            ends: Vec::new(),
            live: Vec::new(),
            step: settings.shadow_step,
            cutoff: settings.min_transmittance,
            tau_max: (2.0 * tolerance).sqrt().clamp(0.01, 0.1),
        }
    }

    /// Uncompressed `(depth, T)` records along `ray` (depth = ray parameter), with opaque surfaces:
    /// T drops to 0 at the first surface hit, and is 0 everywhere when `behind` (the ray starts
    /// away from the light: an orthographic map) and a surface lies between the light and the origin.
    fn march(&mut self, ray: &Ray, behind: bool, out: &mut Vec<(f64, DVec3)>) {
        self.march_media(ray, out);
        if self.surfaces.is_empty() && self.holdouts.is_empty() {
            return;
        }
        if behind {
            let back = Ray { origin: ray.origin, dir: -ray.dir, t_min: 0.0, t_max: f64::INFINITY, time: ray.time };
            if self.opaque_hit(&back).is_some() {
                out.clear();
                out.push((0.0, DVec3::ZERO));
                return;
            }
        }
        let hit = self.opaque_hit(ray);
        if let Some(ts) = hit {
            let t_at = eval(out, ts);
            out.retain(|r| r.0 < ts);
            out.push((ts, t_at));
            out.push((ts + 1e-9 * (1.0 + ts.abs()), DVec3::ZERO));
        }
    }

    /// First opaque thing along `ray`: a surface, or a holdout that blocks shadow rays.
    fn opaque_hit(&mut self, ray: &Ray) -> Option<f64> {
        let s = self.surfaces.iter_mut().filter_map(|s| s.intersect_t(ray)).min_by(f64::total_cmp);
        let h = if self.holdouts.is_empty() { None } else { self.holdouts.first_hit(ray) };
        match (s, h) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Uncompressed `(depth, T)` records of the media alone along `ray`.
    fn march_media(&mut self, ray: &Ray, out: &mut Vec<(f64, DVec3)>) {
        out.clear();
        self.clips.clear();
        self.ends.clear();
        self.live.clear();
        for m in &self.scene.media {
            let c = m.clip(ray);
            if let Some((a, b)) = c {
                self.ends.push(a);
                self.ends.push(b);
                m.occupied_intervals(ray, a, b, &mut self.live);
            }
            self.clips.push(c);
        }
        self.ends.sort_by(f64::total_cmp);
        merge(&mut self.live);
        let mut t = DVec3::ONE;
        let push = |out: &mut Vec<(f64, DVec3)>, z: f64, t: DVec3| match out.last_mut() {
            Some(last) if z <= last.0 => last.1 = t,
            _ => out.push((z, t)),
        };
        for li in 0..self.live.len() {
            let (a, b) = self.live[li];
            push(out, a, t);
            // Sub-intervals between media boundaries, each cut into equal pieces ≤ the step.
            let mut u = a;
            let mut idx = self.ends.partition_point(|&e| e <= a);
            while u < b {
                let v = if idx < self.ends.len() && self.ends[idx] < b { self.ends[idx] } else { b };
                idx += 1;
                if v <= u {
                    continue;
                }
                let n = ((v - u) / self.step).ceil().max(1.0) as usize;
                let h = (v - u) / n as f64;
                for k in 0..n {
                    let t0 = u + h * k as f64;
                    let mid = t0 + 0.5 * h;
                    let x = ray.at(mid);
                    let mut sig = DVec3::ZERO;
                    for i in 0..self.scene.media.len() {
                        match self.clips[i] {
                            Some((ta, tb)) if ta <= mid && mid <= tb => {}
                            _ => continue,
                        }
                        let s = self.samplers[i].sample(x, ray.time);
                        if s.density > 0.0 {
                            sig += s.sigma_t;
                        }
                    }
                    if sig == DVec3::ZERO {
                        continue;
                    }
                    let tau = sig.max_element() * h;
                    let subs = if tau.is_finite() { (tau / self.tau_max).ceil().clamp(1.0, 4096.0) as usize } else { 1 };
                    let hs = h / subs as f64;
                    let t_start = t;
                    for j in 1..=subs {
                        let d = hs * j as f64;
                        t = t_start * DVec3::new((-sig.x * d).exp(), (-sig.y * d).exp(), (-sig.z * d).exp());
                        push(out, t0 + d, t);
                    }
                    if t.max_element() < self.cutoff {
                        return;
                    }
                }
                u = v;
            }
        }
    }
}

impl DeepShadowMap {
    /// Build the map of light `light` of `scene` with `resolution²` pixels per face and compression
    /// tolerance `tolerance` (absolute transmittance, per channel), marching with `settings`'
    /// shadow step and cutoff.
    pub fn build(
        scene: &Scene,
        settings: &RenderSettings,
        light: usize,
        resolution: u32,
        tolerance: f64,
    ) -> Result<Self, RenderError> {
        Self::build_observed(scene, settings, light, resolution, tolerance, &crate::progress::Silent)
    }

    /// [`DeepShadowMap::build`], reporting its rows to `progress` as stage `shadow map`.
    pub fn build_observed(
        scene: &Scene,
        settings: &RenderSettings,
        light: usize,
        resolution: u32,
        tolerance: f64,
        progress: &dyn crate::progress::Observer,
    ) -> Result<Self, RenderError> {
        super::LightingStrategy::DeepShadowMap { resolution, tolerance }.validate()?;
        let l = *scene.lights.get(light).ok_or_else(|| invalid("light", format!("no light {light}")))?;
        let Some((lo, hi)) = media_bounds(scene)? else {
            // No media: nothing casts a shadow; an empty map reads 1 everywhere.
            let proj = Projection::Persp { pos: DVec3::ZERO, faces: vec![face(DVec3::Z, 1.0)], cube: false };
            let n = resolution as usize * resolution as usize;
            return Ok(DeepShadowMap {
                res: resolution,
                tolerance,
                proj,
                depth_max: 0.0,
                time: 0.5 * (settings.shutter[0] + settings.shutter[1]),
                offsets: vec![0; n + 1],
                depths: Vec::new(),
                values: Vec::new(),
            });
        };
        let cs = corners(lo, hi);
        let extent = (hi - lo).length().max(1e-12);
        let (proj, depth_max) = match l {
            Light::Distant { direction: d, .. } => {
                let (u, v) = d.any_orthonormal_pair();
                let (mut umin, mut umax, mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
                let (mut hmin, mut hmax) = (f64::INFINITY, f64::NEG_INFINITY);
                for c in cs {
                    (umin, umax) = (umin.min(c.dot(u)), umax.max(c.dot(u)));
                    (vmin, vmax) = (vmin.min(c.dot(v)), vmax.max(c.dot(v)));
                    (hmin, hmax) = (hmin.min(c.dot(d)), hmax.max(c.dot(d)));
                }
                let margin = 1e-6 * extent;
                let size = (umax - umin).max(vmax - vmin) + 2.0 * margin;
                let (cu, cv) = (0.5 * (umin + umax), 0.5 * (vmin + vmax));
                let h_max = hmax + margin;
                (
                    Projection::Ortho { u, v, d, u0: cu - 0.5 * size, v0: cv - 0.5 * size, size, h_max },
                    h_max - hmin + margin,
                )
            }
            Light::Point { position, .. } | Light::Spot { position, .. } => {
                let depth_max = cs.iter().map(|c| (*c - position).length()).fold(0.0, f64::max) * (1.0 + 1e-6) + 1e-9;
                let centre = 0.5 * (lo + hi);
                // Frustum aimed at the bounds' centre covering the corners, if the light is outside.
                let inside = position.cmpge(lo).all() && position.cmple(hi).all();
                let bbox_face = (!inside && (centre - position).length() > 0.0).then(|| {
                    let f = face((centre - position).normalize(), 0.0);
                    let mut t = 0.0f64;
                    for c in cs {
                        let q = c - position;
                        let z = q.dot(f.axis);
                        if !(z > 0.0) {
                            return None;
                        }
                        t = t.max(q.dot(f.right).abs() / z).max(q.dot(f.up).abs() / z);
                    }
                    let t = t * (1.0 + 1e-6);
                    (t <= MAX_TAN).then_some(Face { tan_half: t, ..f })
                });
                let cone_face = match l {
                    Light::Spot { axis, cone_angle, .. } if cone_angle.tan() * (1.0 + 1e-6) <= MAX_TAN && cone_angle < 1.5 => {
                        Some(face(axis, cone_angle.tan() * (1.0 + 1e-6)))
                    }
                    _ => None,
                };
                let pick = match (bbox_face.flatten(), cone_face) {
                    (Some(b), Some(c)) => Some(if c.tan_half < b.tan_half { c } else { b }),
                    (b, c) => b.or(c),
                };
                let proj = match pick {
                    Some(f) => Projection::Persp { pos: position, faces: vec![f], cube: false },
                    None => {
                        let axes = [DVec3::X, DVec3::NEG_X, DVec3::Y, DVec3::NEG_Y, DVec3::Z, DVec3::NEG_Z];
                        Projection::Persp { pos: position, faces: axes.map(|a| face(a, 1.0)).to_vec(), cube: true }
                    }
                };
                (proj, depth_max)
            }
        };
        let mut map = DeepShadowMap {
            res: resolution,
            tolerance,
            proj,
            depth_max,
            time: 0.5 * (settings.shutter[0] + settings.shutter[1]),
            offsets: Vec::new(),
            depths: Vec::new(),
            values: Vec::new(),
        };
        let rows = map.faces() * resolution as usize;
        progress.start("shadow map", rows as u64);
        let compress_tol = 0.75 * tolerance;
        let map_ref = &map;
        let per_row: Vec<RowOut> = (0..rows)
            .into_par_iter()
            .map_init(
                || (Marcher::new(scene, settings, tolerance), Vec::new()),
                |(m, buf), row| {
                    let (f, py) = (row / resolution as usize, (row % resolution as usize) as u32);
                    let mut counts = Vec::with_capacity(resolution as usize);
                    let mut depths = Vec::new();
                    let mut values = Vec::new();
                    for px in 0..resolution {
                        m.march(&map_ref.pixel_ray(f, px, py), map_ref.ortho(), buf);
                        // A pixel that never enters density stores nothing (reads 1).
                        let vs = if buf.iter().all(|s| s.1 == DVec3::ONE) { Vec::new() } else { compress(buf, compress_tol) };
                        counts.push(vs.len() as u32);
                        for (z, t) in vs {
                            depths.push(z as f32);
                            values.push([t.x as f32, t.y as f32, t.z as f32]);
                        }
                    }
                    progress.advance("shadow map", 1);
                    (counts, depths, values)
                },
            )
            .collect();
        progress.finish("shadow map");
        let total: usize = per_row.iter().map(|r| r.1.len()).sum();
        if total > u32::MAX as usize {
            return Err(invalid("deep shadow map", format!("{total} vertices exceed the 32-bit index; lower the resolution")));
        }
        let mut offsets = Vec::with_capacity(rows * resolution as usize + 1);
        let mut depths = Vec::with_capacity(total);
        let mut values = Vec::with_capacity(total);
        offsets.push(0u32);
        for (counts, d, v) in per_row {
            for c in counts {
                let last = *offsets.last().expect("non-empty");
                offsets.push(last + c);
            }
            depths.extend_from_slice(&d);
            values.extend_from_slice(&v);
        }
        map.offsets = offsets;
        map.depths = depths;
        map.values = values;
        Ok(map)
    }

    /// Map edge in pixels (per face).
    pub fn resolution(&self) -> u32 {
        self.res
    }
    /// Compression tolerance (absolute transmittance per channel).
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
    /// Number of faces: 6 for a cube map, else 1.
    pub fn faces(&self) -> usize {
        match &self.proj {
            Projection::Ortho { .. } => 1,
            Projection::Persp { faces, .. } => faces.len(),
        }
    }
    /// `ortho`, `persp` or `cube`.
    pub fn projection_name(&self) -> &'static str {
        match &self.proj {
            Projection::Ortho { .. } => "ortho",
            Projection::Persp { cube: true, .. } => "cube",
            Projection::Persp { .. } => "persp",
        }
    }
    /// Total number of stored depth/transmittance vertices.
    pub fn vertex_count(&self) -> usize {
        self.depths.len()
    }
    /// Heap bytes of the map (vertex arrays and per-pixel offsets).
    pub fn bytes(&self) -> usize {
        self.offsets.capacity() * 4
            + self.depths.capacity() * 4
            + self.values.capacity() * 12
            + match &self.proj {
                Projection::Persp { faces, .. } => faces.capacity() * std::mem::size_of::<Face>(),
                Projection::Ortho { .. } => 0,
            }
    }

    /// World-space ray of pixel `(px, py)` of face `f` through its centre, over the map's depths.
    pub fn pixel_ray(&self, f: usize, px: u32, py: u32) -> Ray {
        let n = self.res as f64;
        let (x, y) = ((px as f64 + 0.5) / n, (py as f64 + 0.5) / n);
        match &self.proj {
            Projection::Ortho { u, v, d, u0, v0, size, h_max } => Ray {
                origin: *u * (u0 + x * size) + *v * (v0 + y * size) + *d * *h_max,
                dir: -*d,
                t_min: 0.0,
                t_max: self.depth_max,
                time: self.time,
            },
            Projection::Persp { pos, faces, .. } => {
                let fc = faces[f];
                let dir = (fc.axis + fc.right * (fc.tan_half * (2.0 * x - 1.0)) + fc.up * (fc.tan_half * (2.0 * y - 1.0)))
                    .normalize();
                Ray { origin: *pos, dir, t_min: 0.0, t_max: self.depth_max, time: self.time }
            }
        }
    }

    /// The stored (compressed) function of pixel `(px, py)` of face `f`, as depth/T vertices.
    pub fn pixel_function(&self, f: usize, px: u32, py: u32) -> Vec<(f64, DVec3)> {
        let k = self.pixel_index(f, px, py);
        let (a, b) = (self.offsets[k] as usize, self.offsets[k + 1] as usize);
        (a..b)
            .map(|i| (self.depths[i] as f64, DVec3::new(self.values[i][0] as f64, self.values[i][1] as f64, self.values[i][2] as f64)))
            .collect()
    }

    /// The uncompressed records of pixel `(px, py)` of face `f`, re-marched (`scene` and `settings`
    /// must be the ones the map was built from).
    pub fn pixel_samples(&self, scene: &Scene, settings: &RenderSettings, f: usize, px: u32, py: u32) -> Vec<(f64, DVec3)> {
        let mut out = Vec::new();
        Marcher::new(scene, settings, self.tolerance).march(&self.pixel_ray(f, px, py), self.ortho(), &mut out);
        out
    }

    /// Whether the map is orthographic (its pixel rays start at the media's bounds, not at the light).
    fn ortho(&self) -> bool {
        matches!(self.proj, Projection::Ortho { .. })
    }

    #[inline]
    fn pixel_index(&self, f: usize, px: u32, py: u32) -> usize {
        let n = self.res as usize;
        (f * n + py as usize) * n + px as usize
    }

    /// Function of pixel `k` at `depth` (see [`eval`]), straight from the flat arrays.
    #[inline]
    fn eval_pixel(&self, k: usize, depth: f64) -> DVec3 {
        let (a, b) = (self.offsets[k] as usize, self.offsets[k + 1] as usize);
        if a == b {
            return DVec3::ONE;
        }
        let d = &self.depths[a..b];
        let z = depth as f32;
        let i = d.partition_point(|&v| v <= z);
        let val = |j: usize| {
            let v = self.values[a + j];
            DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
        };
        if i == 0 {
            return DVec3::ONE;
        }
        if i == d.len() {
            return val(i - 1);
        }
        let (z0, z1) = (d[i - 1] as f64, d[i] as f64);
        let w = if z1 > z0 { ((depth - z0) / (z1 - z0)).clamp(0.0, 1.0) } else { 1.0 };
        let (t0, t1) = (val(i - 1), val(i));
        t0 + (t1 - t0) * w
    }

    /// Face, continuous pixel coordinates and lookup depth of world-space `ws_p`; `None` behind a
    /// single perspective frustum.
    #[inline]
    fn project(&self, ws_p: DVec3) -> Option<(usize, f64, f64, f64)> {
        let n = self.res as f64;
        match &self.proj {
            Projection::Ortho { u, v, d, u0, v0, size, h_max } => {
                Some((0, (ws_p.dot(*u) - u0) / size * n, (ws_p.dot(*v) - v0) / size * n, h_max - ws_p.dot(*d)))
            }
            Projection::Persp { pos, faces, cube } => {
                let q = ws_p - *pos;
                let f = if *cube {
                    let a = q.abs();
                    let axis = if a.x >= a.y && a.x >= a.z { 0 } else if a.y >= a.z { 1 } else { 2 };
                    2 * axis + usize::from(q[axis] < 0.0)
                } else {
                    0
                };
                let fc = &faces[f];
                let z = q.dot(fc.axis);
                if !(z > 0.0) {
                    return None;
                }
                let x = (q.dot(fc.right) / (z * fc.tan_half) + 1.0) * 0.5 * n;
                let y = (q.dot(fc.up) / (z * fc.tan_half) + 1.0) * 0.5 * n;
                Some((f, x, y, q.length()))
            }
        }
    }

    /// Filtered transmittance toward the light at world-space `ws_p` (bilinear over the four nearest
    /// pixel centres, each evaluated at `ws_p`'s depth).
    pub fn transmittance(&self, ws_p: DVec3) -> DVec3 {
        let Some((f, x, y, depth)) = self.project(ws_p) else { return DVec3::ONE };
        if !(x.is_finite() && y.is_finite()) {
            return DVec3::ONE;
        }
        let n = self.res as i64;
        let (fx, fy) = (x - 0.5, y - 0.5);
        let (x0, y0) = (fx.floor(), fy.floor());
        let (wx, wy) = (fx - x0, fy - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let cx = |i: i64| i.clamp(0, n - 1) as u32;
        let k = |i: i64, j: i64| self.pixel_index(f, cx(i), cx(j));
        let t00 = self.eval_pixel(k(x0, y0), depth);
        let t10 = self.eval_pixel(k(x0 + 1, y0), depth);
        let t01 = self.eval_pixel(k(x0, y0 + 1), depth);
        let t11 = self.eval_pixel(k(x0 + 1, y0 + 1), depth);
        (t00 * (1.0 - wx) + t10 * wx) * (1.0 - wy) + (t01 * (1.0 - wx) + t11 * wx) * wy
    }
}
