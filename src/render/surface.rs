//! Level sets rendered as opaque surfaces: ray intersection by sphere tracing, normals, shaders.
//!
//! # Intersection
//! A [`LevelSetSurface`] holds a narrow-band signed distance field φ (as OpenVDB stores level sets:
//! world-unit distances, negative inside, ±background outside the band) placed in the world by an
//! affine voxel-to-world matrix, and an isovalue. φ is sampled trilinearly (voxel `i` centred at
//! `i + 0.5`, reads outside the data window give the background). A ray is
//! 1. clipped to the continuous bounds of the active voxels (the surface cannot lie outside them);
//! 2. marched over the blocks where φ may reach the other side of the isovalue from the ray's
//!    start: the sign classes of the padded band (`render/surface_band.rs`: every trilinear read is
//!    8 loads from one padded block; a block region whose values all lie strictly on the ray's side
//!    cannot hold a crossing and is skipped whole, exactly). When the padded band is not built (a
//!    huge index or too much memory) the march uses the live pieces of the band's occupancy grid (`render/occupancy.rs`, the same
//!    structure fog volumes skip with), walked lazily by its 3D DDA. A cell is live when a block
//!    overlapping it holds per-voxel values or a uniform value strictly inside the band
//!    (`|φ| < background`); off the live cells and their half-voxel margins (the *dead cores*) every
//!    trilinear read sees only saturated voxels (`|φ| ≥ background`: the background, or the interior
//!    value of uniform blocks and tiles). As the isovalue is strictly inside the band
//!    (`|iso| < background`, checked by [`LevelSetSurface::new`]), `f = φ − iso` has the sign of φ
//!    on a dead core, so in a well-formed level set, where each dead region is on one side of the
//!    isovalue (outside at +background, inside at −background), no crossing lies there. From a sample
//!    in a gap between live pieces the next sample is at the start of the next live piece (or the
//!    end of the ray), however many dead cells lie between. The sign of `f` is checked after the
//!    jump, so a crossing inside a skipped region (only possible in a malformed level set whose
//!    interior touches its exterior without a band) is still found when the gap holds an odd number
//!    of them, bracketed by the jump. Inside live pieces the ray is
//!    sphere-traced: from `t` the next sample is at `t + Δ`, `Δ = 0.9 · |f| / value_voxel · σ_min`,
//!    where `value_voxel` is the length φ counts as one voxel and `σ_min` the smallest singular value
//!    of the linear part of voxel-to-world (the shortest world length of a unit voxel-space step), so
//!    the step is safe for rotated, scaled and sheared placements. Δ is clamped to
//!    `[0.05, background/value_voxel]` voxels (in world units via `σ_min`): never a crawl at grazing
//!    incidence, never more than the narrow band where φ saturates;
//! 3. stopped at the first sample whose `f` has the other sign than the ray's start (or is 0), and
//!    the bracket refined by the Illinois variant of regula falsi until it is shorter than 1e-5
//!    voxel (at most 60 iterations; a small `|f|` is no stop: on grazing rays it says little about `t`).
//!
//! Rays that start inside the solid (`f < 0`) report the first crossing as well, i.e. where they
//! leave it; the hit is shaded like any other (with the outward normal).
//!
//! # Normals
//! `∇φ` by central differences of the trilinear φ in voxel space (half-width 0.5 voxel), mapped to
//! world space with the inverse transpose of the linear part and normalised: the outward normal.
//!
//! # Shaders
//! [`SurfaceShader`] matches OpenVDB's `tools/RayTracer.h` shaders of constant colour
//! (`vdb_render -shader`), plus a Lambertian shader lit by the scene's lights (see the variants).

use super::error::{RenderError, invalid};
use super::medium::slab;
use super::occupancy::{BlockValues, Occupancy};
use super::rays::Ray;
use super::surface_band::{BandWalk, MAY_BE_ABOVE, MAY_BE_BELOW, PaddedBand};
use crate::field::{SparseAccessor, SparseField};
use crate::geom::Box3i;
use glam::{DMat3, DMat4, DVec3, DVec4};
use std::sync::Arc;

/// How a surface hit is coloured (RGB, linear; `color` multiplies every shader's result).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfaceShader {
    /// Lambert lit by the scene's lights: `color · Σ_lights E · max(0, n·l) · T_shadow`, with E the
    /// light's irradiance and `T_shadow` the transmittance toward it through the scene's volumes
    /// (0 when another surface, or this one, blocks it). `color` is thus the BRDF times π.
    Diffuse {
        /// Reflectance colour.
        color: DVec3,
    },
    /// vdb_render's `diffuse`: a headlight, two-sided, `color · |n·d|` (d the ray direction).
    Headlight {
        /// Reflectance colour.
        color: DVec3,
    },
    /// vdb_render's `matte`: the flat colour.
    Matte {
        /// The colour.
        color: DVec3,
    },
    /// vdb_render's `normal`: `color · (n + 1)/2` per channel (world-space unit normal n).
    Normal {
        /// Colour multiplier.
        color: DVec3,
    },
    /// vdb_render's `position`: `color · (p − lo)/(hi − lo)` per channel, `[lo, hi]` the world box
    /// of the active voxels' centres ([`LevelSetSurface::position_box`]).
    Position {
        /// Colour multiplier.
        color: DVec3,
    },
}

impl SurfaceShader {
    /// Shader by name (`diffuse`, `headlight`, `matte`, `normal`, `position`) with colour `color`.
    pub fn from_name(name: &str, color: DVec3) -> Result<Self, String> {
        Ok(match name {
            "diffuse" => SurfaceShader::Diffuse { color },
            "headlight" => SurfaceShader::Headlight { color },
            "matte" => SurfaceShader::Matte { color },
            "normal" => SurfaceShader::Normal { color },
            "position" => SurfaceShader::Position { color },
            _ => return Err(format!("'{name}': expected diffuse, headlight, matte, normal or position")),
        })
    }
    /// The colour multiplier.
    pub fn color(&self) -> DVec3 {
        match *self {
            SurfaceShader::Diffuse { color }
            | SurfaceShader::Headlight { color }
            | SurfaceShader::Matte { color }
            | SurfaceShader::Normal { color }
            | SurfaceShader::Position { color } => color,
        }
    }
}

/// A ray's intersection with a surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceHit {
    /// Ray parameter of the hit (world units along the unit direction).
    pub t: f64,
    /// World-space hit point.
    pub ws_p: DVec3,
    /// Unit outward world-space normal (direction of ∇φ).
    pub ws_n: DVec3,
}

/// A level set rendered as an opaque surface (world space; see the module docs).
#[derive(Clone, Debug)]
pub struct LevelSetSurface {
    /// Shared with the scene's loader: no copy of the grid is made for the surface.
    field: Arc<SparseField<f32>>,
    voxel_to_world: DMat4,
    world_to_voxel: DMat4,
    /// Inverse transpose of the linear part: voxel-space gradients → world-space normals.
    normal_to_world: DMat3,
    isovalue: f32,
    shader: SurfaceShader,
    /// Length φ counts as one voxel (world units of the stored values).
    value_voxel: f64,
    /// Smallest singular value of the linear part (world length of the shortest unit voxel step).
    sigma_min: f64,
    /// Continuous voxel-space bounds of the active voxels.
    lo: DVec3,
    hi: DVec3,
    /// World box of the active voxel centres (position shader).
    ws_lo: DVec3,
    ws_hi: DVec3,
    /// Cells where φ may be unsaturated (the band); off their margins φ is saturated and the ray
    /// skips (empty-space skipping, see the module docs).
    live: Occupancy,
    /// The blocks rays read, padded for one-array trilinear reads (see `render/surface_band.rs`),
    /// each copied on the first read that reaches it; `None` when it would be too large (reads then
    /// go through the field's accessor, same values).
    band: Option<Arc<PaddedBand>>,
}

/// Smallest singular value of `m` (power iteration on `(m⁻¹)ᵀm⁻¹`).
fn smallest_singular_value(m: DMat3) -> f64 {
    let inv = m.inverse();
    let a = inv.transpose() * inv;
    let mut v = DVec3::new(0.577_350_3, 0.577_350_2, 0.577_350_4);
    let mut lambda = 0.0;
    for _ in 0..200 {
        let w = a * v;
        let n = w.length();
        if !(n > 0.0) {
            break;
        }
        lambda = v.dot(w);
        v = w / n;
    }
    // The Rayleigh quotient under-estimates λ_max; the margin keeps σ_min a lower bound.
    1.0 / (lambda * 1.000_001).sqrt()
}

/// The occupancy of a level set's band: a block is live when it holds per-voxel values or a uniform
/// value strictly inside the band (`|φ| < |background|`, or NaN); absent blocks read the background.
/// The grid covers the data window and `active` (the box rays are clipped to).
fn band_occupancy(field: &SparseField<f32>, active: Box3i) -> Occupancy {
    let log2 = field.block_size().log2() as i32;
    let bg = field.background().abs();
    let mut occ = Occupancy::new(field.data_window().union(&active), log2);
    occ.mark_field(field, |v| match v {
        BlockValues::Uniform(value) => !(value.abs() >= bg),
        BlockValues::Voxels(_) => true,
    });
    occ.finish();
    occ
}

/// The pieces of a ray a surface must sphere-trace: the padded band's sign classes where it is
/// built, else the live pieces of the band occupancy.
enum Pieces<'a> {
    Band(BandWalk<'a>),
    Live(super::occupancy::Walk<'a>),
}

impl Iterator for Pieces<'_> {
    type Item = (f64, f64);
    #[inline]
    fn next(&mut self) -> Option<(f64, f64)> {
        match self {
            Pieces::Band(w) => w.next(),
            Pieces::Live(w) => w.next(),
        }
    }
}

/// Per-thread reader of one surface.
pub struct SurfaceSampler<'a> {
    surface: &'a LevelSetSurface,
    acc: SparseAccessor<'a, f32>,
}

const REFINE_TOL_VOXELS: f64 = 1e-5;
const MIN_STEP_VOXELS: f64 = 0.05;
const STEP_SAFETY: f64 = 0.9;
const NORMAL_HALF_WIDTH: f64 = 0.5;

impl LevelSetSurface {
    /// Surface of the narrow-band level set `field` (signed distances in world units, negative
    /// inside; an `Arc` is shared, not copied) placed by `voxel_to_world` (continuous voxel space →
    /// world), at `isovalue` (same units as the field), coloured by `shader`. φ counts the smallest column length of the linear
    /// part as one voxel; see [`LevelSetSurface::with_value_voxel`] for placements that rescale.
    ///
    /// Errors: a non-invertible or non-affine matrix, an isovalue outside the narrow band
    /// `(−background, background)` (as OpenVDB), a field without active voxels, a negative or
    /// non-finite colour.
    pub fn new(
        field: impl Into<Arc<SparseField<f32>>>,
        voxel_to_world: DMat4,
        isovalue: f64,
        shader: SurfaceShader,
    ) -> Result<Self, RenderError> {
        let field: Arc<SparseField<f32>> = field.into();
        let det = voxel_to_world.determinant();
        if !voxel_to_world.is_finite()
            || voxel_to_world.row(3) != DVec4::new(0.0, 0.0, 0.0, 1.0)
            || !(det.abs() > 1e-300)
        {
            return Err(RenderError::BadTransform);
        }
        let world_to_voxel = voxel_to_world.inverse();
        if !world_to_voxel.is_finite() {
            return Err(RenderError::BadTransform);
        }
        let bg = field.background().abs();
        // Strictly inside the band also after rounding to f32 (the type f is computed in), so that
        // f = φ − iso is non-zero with the sign of φ wherever φ is saturated (see the module docs).
        if !(isovalue.is_finite() && isovalue.abs() < bg as f64 && (isovalue as f32).abs() < bg) {
            return Err(invalid("isovalue", format!("{isovalue} is not inside the narrow band (−{bg}, {bg})")));
        }
        let c = shader.color();
        if !(c.is_finite() && c.cmpge(DVec3::ZERO).all()) {
            return Err(invalid("color", format!("{c} must be finite and non-negative")));
        }
        let bbox = field.active_bbox();
        if bbox.is_empty() {
            return Err(invalid("level set", "has no active voxels"));
        }
        // NaN or ±Inf distances have no surface meaning: refused (docs/STABILITY.md).
        let nf = super::medium::count_non_finite(&field);
        if nf.total() > 0 {
            return Err(invalid(
                "level set",
                format!(
                    "holds {} NaN, {} +Inf and {} −Inf values: a signed distance must be finite (rebuild it, e.g. vdb_tool -read in.vdb -ls2fog or nimbus mesh2ls)",
                    nf.nan, nf.pos_inf, nf.neg_inf
                ),
            ));
        }
        let lin = DMat3::from_mat4(voxel_to_world);
        let (lo, hi) = bbox.cont_bounds();
        let (mut ws_lo, mut ws_hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        let (clo, chi) = (lo + 0.5, hi - 0.5);
        for i in 0..8 {
            let c = DVec3::new(
                if i & 1 == 0 { clo.x } else { chi.x },
                if i & 2 == 0 { clo.y } else { chi.y },
                if i & 4 == 0 { clo.z } else { chi.z },
            );
            let w = voxel_to_world.transform_point3(c);
            ws_lo = ws_lo.min(w);
            ws_hi = ws_hi.max(w);
        }
        let value_voxel = lin.x_axis.length().min(lin.y_axis.length()).min(lin.z_axis.length());
        let live = band_occupancy(&field, bbox);
        // Reads stay within the active box (ray clip) plus the normals' half-voxel reach and the
        // trilinear corner: 2 voxels of margin. At most twice the field's memory and 64 MiB more.
        // Blocks are copied as rays first reach them: a frame that sees little of the band copies
        // little of it.
        let band = PaddedBand::new_lazy(&field, bbox.dilate(2), isovalue as f32, 2 * field.memory_bytes() + (64 << 20)).map(Arc::new);
        Ok(LevelSetSurface {
            field,
            voxel_to_world,
            world_to_voxel,
            normal_to_world: lin.inverse().transpose(),
            isovalue: isovalue as f32,
            shader,
            value_voxel,
            sigma_min: smallest_singular_value(lin),
            lo,
            hi,
            ws_lo,
            ws_hi,
            live,
            band,
        })
    }

    /// Declare that φ counts `len` (its own units) as one voxel, e.g. the grid's native voxel size
    /// when a scene transform rescales the grid (φ keeps its stored values).
    pub fn with_value_voxel(mut self, len: f64) -> Result<Self, RenderError> {
        if !(len > 0.0 && len.is_finite()) {
            return Err(invalid("voxel size", format!("{len} must be positive and finite")));
        }
        self.value_voxel = len;
        Ok(self)
    }

    /// The level set's field (signed distances).
    pub fn field(&self) -> &SparseField<f32> {
        &self.field
    }
    /// The surface's shader.
    pub fn shader(&self) -> &SurfaceShader {
        &self.shader
    }
    /// The isovalue (units of the field).
    pub fn isovalue(&self) -> f64 {
        self.isovalue as f64
    }
    /// The voxel-to-world matrix (continuous voxel space → world).
    pub fn voxel_to_world(&self) -> DMat4 {
        self.voxel_to_world
    }
    /// World-space box `(lo, hi)` of the active voxels' centres, the position shader's unit cube.
    pub fn position_box(&self) -> (DVec3, DVec3) {
        (self.ws_lo, self.ws_hi)
    }
    /// Shortest world length of a one-voxel step (smallest singular value of the linear part).
    pub fn min_voxel_length(&self) -> f64 {
        self.sigma_min
    }
    /// Bytes held besides the field: the padded band rays read from (0 when it is not built).
    pub fn band_memory_bytes(&self) -> usize {
        self.band.as_ref().map_or(0, |b| b.memory_bytes())
    }
    /// A reader for one thread.
    pub fn sampler(&self) -> SurfaceSampler<'_> {
        SurfaceSampler { surface: self, acc: self.field.accessor() }
    }

    /// Colour of a hit for every shader except [`SurfaceShader::Diffuse`] (which needs the lights;
    /// it returns its colour here). `dir` is the unit world ray direction.
    pub fn shade_unlit(&self, hit: &SurfaceHit, dir: DVec3) -> DVec3 {
        match self.shader {
            SurfaceShader::Diffuse { color } | SurfaceShader::Matte { color } => color,
            SurfaceShader::Headlight { color } => color * hit.ws_n.dot(dir).abs(),
            SurfaceShader::Normal { color } => color * 0.5 * (hit.ws_n + DVec3::ONE),
            SurfaceShader::Position { color } => {
                let ext = self.ws_hi - self.ws_lo;
                let inv = DVec3::select(ext.cmpgt(DVec3::ZERO), DVec3::ONE / ext, DVec3::ZERO);
                color * (hit.ws_p - self.ws_lo) * inv
            }
        }
    }
}

impl SurfaceSampler<'_> {
    /// Trilinear φ (units of the field) at voxel-space point `vs_p`: from the padded band where it
    /// covers the point, else through the accessor (the same value, bit for bit).
    #[inline]
    fn phi(&mut self, vs_p: DVec3) -> f32 {
        let s = self.surface;
        if let Some(v) = s.band.as_ref().and_then(|b| b.trilinear_or_copy(&s.field, vs_p)) {
            return v;
        }
        self.acc.trilinear(vs_p)
    }

    /// `φ − iso` (units of the field) at voxel-space point `vs_p`.
    #[inline]
    fn f(&mut self, vs_p: DVec3) -> f64 {
        (self.phi(vs_p) - self.surface.isovalue) as f64
    }

    /// Trilinear φ (units of the field) at world-space point `ws_p`.
    pub fn value(&mut self, ws_p: DVec3) -> f64 {
        self.phi(self.surface.world_to_voxel.transform_point3(ws_p)) as f64
    }

    /// Unit outward world-space normal at world-space point `ws_p` (see the module docs).
    pub fn normal(&mut self, ws_p: DVec3) -> DVec3 {
        let s = self.surface;
        let v = s.world_to_voxel.transform_point3(ws_p);
        let h = NORMAL_HALF_WIDTH;
        let mut g = DVec3::ZERO;
        for a in 0..3 {
            let mut e = DVec3::ZERO;
            e[a] = h;
            g[a] = (self.f(v + e) - self.f(v - e)) / (2.0 * h);
        }
        (s.normal_to_world * g).normalize_or_zero()
    }

    /// First crossing of the isosurface along `ray` within `[ray.t_min, ray.t_max]`, if any.
    pub fn intersect(&mut self, ray: &Ray) -> Option<SurfaceHit> {
        let t = self.intersect_t(ray)?;
        let ws_p = ray.at(t);
        Some(SurfaceHit { t, ws_p, ws_n: self.normal(ws_p) })
    }

    /// Ray parameter of the first crossing (no normal); see [`SurfaceSampler::intersect`].
    pub fn intersect_t(&mut self, ray: &Ray) -> Option<f64> {
        let s = self.surface;
        let o = s.world_to_voxel.transform_point3(ray.origin);
        let d = s.world_to_voxel.transform_vector3(ray.dir);
        let (t0, t1) = slab(o, d, s.lo, s.hi)?;
        let (t0, t1) = (t0.max(ray.t_min), t1.min(ray.t_max));
        if !(t0 <= t1) {
            return None;
        }
        let vox = s.sigma_min; // world length of one voxel (lower bound along any direction)
        let to_world = vox / s.value_voxel; // φ units → world distance, safely
        let min_step = MIN_STEP_VOXELS * vox;
        let max_step = (s.field.background().abs() as f64 * to_world).max(min_step);
        let mut ta = t0;
        let mut fa = self.f(o + d * ta);
        if fa == 0.0 {
            return Some(ta);
        }
        let inside = fa < 0.0;
        let crossed = |f: f64| f == 0.0 || (f < 0.0) != inside;
        // Pieces of the ray to trace, walked lazily: a ray that hits stops the DDA there. With the
        // padded band only blocks where φ may reach the other side of the isovalue are traced.
        let mut live = match &s.band {
            Some(b) => Pieces::Band(b.walk(o, d, t0, t1, if inside { MAY_BE_ABOVE } else { MAY_BE_BELOW })),
            None => Pieces::Live(s.live.walk(o, d, t0, t1)),
        };
        let mut piece = live.next();
        while ta < t1 {
            while let Some((_, b)) = piece {
                if b > ta {
                    break;
                }
                piece = live.next();
            }
            let tb = match piece {
                // Dead up to the next live piece (or to the end): φ is saturated there, jump.
                None => t1,
                Some((a, _)) if a > ta => a.min(t1),
                // Live: sphere-trace (a step may end past the piece; it is safe on its own).
                Some(_) => (ta + (STEP_SAFETY * fa.abs() * to_world).clamp(min_step, max_step)).min(t1),
            };
            let fb = self.f(o + d * tb);
            if crossed(fb) {
                return Some(self.refine(o, d, ta, fa, tb, fb, vox));
            }
            (ta, fa) = (tb, fb);
        }
        None
    }

    /// Root of `f` in the bracket `[ta, tb]` (signs of `fa`, `fb` differ or `fb = 0`): Illinois.
    #[allow(clippy::too_many_arguments)]
    fn refine(&mut self, o: DVec3, d: DVec3, mut ta: f64, mut fa: f64, mut tb: f64, mut fb: f64, vox: f64) -> f64 {
        let tol = REFINE_TOL_VOXELS * vox;
        let mut side = 0i8;
        for _ in 0..60 {
            if fb == 0.0 {
                return tb;
            }
            if tb - ta <= tol {
                break;
            }
            let mut t = (ta * fb - tb * fa) / (fb - fa);
            if !(t > ta && t < tb) {
                t = 0.5 * (ta + tb);
            }
            let f = self.f(o + d * t);
            if f == 0.0 {
                return t;
            }
            if (f < 0.0) == (fa < 0.0) {
                (ta, fa) = (t, f);
                if side == -1 {
                    fb *= 0.5;
                }
                side = -1;
            } else {
                (tb, fb) = (t, f);
                if side == 1 {
                    fa *= 0.5;
                }
                side = 1;
            }
        }
        // Linear estimate inside the final bracket.
        let t = (ta * fb - tb * fa) / (fb - fa);
        if t > ta && t < tb { t } else { 0.5 * (ta + tb) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::rng::test_uniform as next;
    use crate::field::SparseField;
    use crate::levelset::{LevelSetGrid, sphere_level_set, union};
    use glam::IVec3;

    /// The same surface with every cell live: plain sphere tracing from the ray's entry, no skips.
    fn brute_force(s: &LevelSetSurface) -> LevelSetSurface {
        let mut b = s.clone();
        let dom = b.field.data_window().union(&b.field.active_bbox());
        let mut occ = Occupancy::new(dom, b.field.block_size().log2() as i32);
        occ.mark_box(dom);
        occ.finish();
        b.live = occ;
        b.band = None;
        b
    }

    const H: f64 = 0.05;
    const CENTRES: [DVec3; 4] = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(6.0, 0.3, -0.2),
        DVec3::new(0.5, 6.0, 1.0),
        DVec3::new(5.0, 5.5, 5.0),
    ];
    const RADII: [f64; 4] = [1.0, 0.8, 1.2, 0.6];

    /// Four spheres (radius 12–24 voxels) with gaps of 3–5 world units (7–12 blocks) between them.
    fn spheres() -> (SparseField<f32>, DMat4) {
        let grid = LevelSetGrid::openvdb(H);
        let mut ls = sphere_level_set(grid, CENTRES[0], RADII[0], 3.0, 3.0).unwrap();
        for (c, r) in CENTRES.iter().zip(RADII).skip(1) {
            ls = union(&ls, &sphere_level_set(grid, *c, r, 3.0, 3.0).unwrap());
        }
        let m = ls.field.mapping().voxel_to_world_matrix().unwrap();
        (ls.field, m)
    }

    #[test]
    fn skipping_finds_the_same_hits_as_brute_force_sphere_tracing_on_separated_spheres() {
        let (field, m) = spheres();
        let bg = field.background() as f64;
        let shader = SurfaceShader::Matte { color: DVec3::ONE };
        let mut seed = 11u64;
        let (mut long_gaps, mut hits, mut analytic) = (0, 0, 0);
        for iso in [0.0, 0.5 * bg, 0.9 * bg, 0.97 * bg, -0.9 * bg] {
            let surf = LevelSetSurface::new(field.clone(), m, iso, shader).unwrap();
            let brute = brute_force(&surf);
            let (mut s, mut b) = (surf.sampler(), brute.sampler());
            let cell = (surf.field.block_size().edge() as f64) * H;
            for k in 0..3000 {
                // From outside the spheres' hull toward a point near one sphere, or between two.
                let i = k % 4;
                let j = (k / 4) % 4;
                let o = DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) * 20.0 - 7.0;
                let jitter = (DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) - 0.5) * 2.6;
                let target = if k % 3 == 0 { (CENTRES[i] + CENTRES[j]) * 0.5 } else { CENTRES[i] } + jitter * RADII[i];
                let ray = Ray::new(o, target - o);
                let (hs, hb) = (s.intersect_t(&ray), b.intersect_t(&ray));
                match (hs, hb) {
                    (Some(ts), Some(tb)) => {
                        hits += 1;
                        assert!((ts - tb).abs() <= 2.0 * REFINE_TOL_VOXELS * H, "iso {iso}, ray {ray:?}: {ts} vs {tb}");
                    }
                    (None, None) => {}
                    _ => panic!("iso {iso}, ray {ray:?}: skipping {hs:?}, brute force {hb:?}"),
                }
                // Against the spheres themselves (trilinear error ≪ 0.05 voxel), off the silhouettes.
                let r_iso = |r: f64| r + iso;
                let first = CENTRES
                    .iter()
                    .zip(RADII)
                    .filter_map(|(c, r)| {
                        let oc = ray.origin - *c;
                        let bq = oc.dot(ray.dir);
                        let disc = bq * bq - (oc.length_squared() - r_iso(r).powi(2));
                        (disc > 0.0).then(|| (-bq - disc.sqrt(), disc.sqrt()))
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                // (Near the band's edge the clamped voxels bend the trilinear surface: no check.)
                if let Some((t, half_chord)) = first
                    && iso.abs() <= 0.5 * bg
                    && half_chord > 5.0 * H
                    && t > 0.0
                {
                    analytic += 1;
                    let ts = hs.unwrap_or_else(|| panic!("iso {iso}: ray {ray:?} misses the sphere hit at {t}"));
                    assert!((ts - t).abs() < 0.5 * H, "iso {iso}: hit at {ts}, sphere at {t}");
                }
                // The ray must cross long runs of dead cells for the test to mean anything.
                let (oo, dd) = (surf.world_to_voxel.transform_point3(o), surf.world_to_voxel.transform_vector3(ray.dir));
                if let Some((t0, t1)) = slab(oo, dd, surf.lo, surf.hi) {
                    let mut prev = t0.max(0.0);
                    for (a, bb) in surf.live.walk(oo, dd, t0.max(0.0), t1) {
                        long_gaps += usize::from(a - prev > 4.0 * cell);
                        prev = bb;
                    }
                }
            }
        }
        eprintln!("{hits} hits equal to brute force, {analytic} on the analytic spheres, {long_gaps} gaps > 4 cells");
        assert!(hits > 5000 && analytic > 1000 && long_gaps > 5000, "{hits} {analytic} {long_gaps}");
    }

    /// One live block `[0, 8)³` of φ = −3 (background +3), isovalue 2.5: near the block's corner
    /// (8, 8, 8) the isosurface bulges into the half-voxel margin of the diagonal (corner) neighbour
    /// cell only. A ray grazing that bulge crosses the surface twice inside that cell; a skip that
    /// ignored corner neighbours would miss it.
    #[test]
    fn a_ray_grazing_a_band_corner_is_not_skipped() {
        let dw = Box3i::new(IVec3::splat(-32), IVec3::splat(39));
        let mut f = SparseField::new(dw, dw, 3.0f32);
        f.fill_box(Box3i::new(IVec3::ZERO, IVec3::splat(7)), -3.0, true);
        f.set(IVec3::new(3, 4, 5), -2.9); // per-voxel values: live
        // Saturated, active far blocks so that the active box (the ray clip) holds the corner.
        f.fill_box(Box3i::new(IVec3::splat(-16), IVec3::splat(-9)), 3.0, true);
        f.fill_box(Box3i::new(IVec3::splat(16), IVec3::splat(23)), 3.0, true);
        // |∇φ| ≤ 6√3 per voxel: count 12 as one voxel so that sphere tracing stays safe.
        let surf = LevelSetSurface::new(f, DMat4::IDENTITY, 2.5, SurfaceShader::Matte { color: DVec3::ONE })
            .unwrap()
            .with_value_voxel(12.0)
            .unwrap();
        let brute = brute_force(&surf);
        let (mut s, mut b) = (surf.sampler(), brute.sampler());
        // (8.0622, 8.0622, 8.0622) is just inside; along (1, −1, 0) f < 0 only for |Δx| < 0.036.
        let q = DVec3::splat(8.0 + 0.0622);
        assert!(s.f(q) < 0.0 && s.f(q + DVec3::new(0.062, -0.062, 0.0)) > 0.0);
        let dir = DVec3::new(1.0, -1.0, 0.0).normalize();
        let ray = Ray::new(q - dir * 40.0, dir);
        let t = s.intersect_t(&ray).expect("the corner graze must be hit");
        let tb = b.intersect_t(&ray).expect("brute force hits");
        assert!((t - tb).abs() < 2e-5 && t > 40.0 - 0.08 && t < 40.0, "{t} vs brute force {tb}");
        let p = ray.at(t);
        assert!(p.cmpgt(DVec3::splat(8.0)).all() && p.cmplt(DVec3::splat(8.5)).all(), "hit {p} in the corner cell's margin");
        // The same graze from every corner of the block (mirror images), and off-axis variants.
        let mut seed = 5u64;
        for k in 0..64 {
            let sign = DVec3::new(
                if k & 1 == 0 { 1.0 } else { -1.0 },
                if k & 2 == 0 { 1.0 } else { -1.0 },
                if k & 4 == 0 { 1.0 } else { -1.0 },
            );
            let centre = DVec3::splat(4.0);
            let q = centre + sign * (DVec3::splat(4.0 + 0.0622 - 0.01 * next(&mut seed)));
            let a = (k >> 3) % 3;
            let mut d = DVec3::ZERO;
            d[a] = 1.0;
            d[(a + 1) % 3] = -1.0 + 0.2 * (next(&mut seed) - 0.5);
            let d = (d * sign).normalize();
            let ray = Ray::new(q - d * 40.0, d);
            let (ts, tb) = (s.intersect_t(&ray), b.intersect_t(&ray));
            assert!(s.f(q) < 0.0, "{q}");
            let (ts, tb) = (ts.expect("skipping hits"), tb.expect("brute force hits"));
            assert!((ts - tb).abs() < 2e-5 && ts < 40.0, "corner {sign}: {ts} vs {tb}");
        }
        // Grazes along a face (through the face neighbour's margin) and an edge (the edge
        // neighbour's), through points just inside the surface.
        for (q, d) in [(DVec3::new(4.0, 4.3, 8.05), DVec3::new(1.0, 0.01, 0.0)), (DVec3::new(8.05, 8.05, 4.0), DVec3::new(0.01, 0.0, 1.0))] {
            assert!(s.f(q) < 0.0, "{q}");
            let d = d.normalize();
            let ray = Ray::new(q - d * 40.0, d);
            let (ts, tb) = (s.intersect_t(&ray).expect("skipping hits"), b.intersect_t(&ray).expect("brute force hits"));
            assert!((ts - tb).abs() < 2e-5 && ts < 40.0, "graze through {q}: {ts} vs {tb}");
        }
    }
}
