//! Level sets rendered as opaque surfaces: ray intersection by sphere tracing, normals, shaders.
//!
//! # Intersection
//! A [`LevelSetSurface`] holds a narrow-band signed distance field φ (as OpenVDB stores level sets:
//! world-unit distances, negative inside, ±background outside the band) placed in the world by an
//! affine voxel-to-world matrix, and an isovalue. φ is sampled trilinearly (voxel `i` centred at
//! `i + 0.5`, reads outside the data window give the background). A ray is
//! 1. clipped to the continuous bounds of the active voxels (the surface cannot lie outside them);
//! 2. marched: inside the *dead core* of a block that holds no per-voxel data and no uniform value
//!    inside the band (the block shrunk by half a voxel on the sides touching blocks that do, so the
//!    trilinear φ there is the constant background or interior value) the ray jumps to the core's
//!    exit, and on through further dead cores. The sign of `f = φ − iso` is checked after the jump,
//!    so a crossing inside a skipped region (only possible in a malformed level set whose interior
//!    touches its exterior without a band) is still found, at block resolution. Elsewhere the ray is
//!    sphere-traced: from `t` the next sample is at `t + Δ`, `Δ = 0.9 · |f| / value_voxel · σ_min`,
//!    where `value_voxel` is the length φ counts as one voxel and `σ_min` the smallest singular value
//!    of the linear part of voxel-to-world (the shortest world length of a unit voxel-space step), so
//!    the step is safe for rotated, scaled and sheared placements. Δ is clamped to
//!    `[0.05, background/value_voxel]` voxels (in world units via `σ_min`): never a crawl at grazing
//!    incidence, never more than the narrow band where φ saturates;
//! 3. stopped at the first sample whose `f` has the other sign than the ray's start (or is 0), and
//!    the bracket refined by the Illinois variant of regula falsi until it is shorter than 1e-5
//!    voxel (at most 60 iterations).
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
use super::rays::Ray;
use crate::field::{SparseAccessor, SparseField};
use crate::geom::Box3i;
use glam::{DMat3, DMat4, DVec3, DVec4, IVec3};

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
    field: SparseField<f32>,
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
    /// Where φ is provably a saturated constant (empty-space skipping).
    live: BlockMask,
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

/// Per-block skipping flags. A block is *live* when it holds per-voxel values or a uniform value
/// strictly inside the band; elsewhere φ is a saturated constant. A trilinear read at `p` only uses
/// voxels whose centres are less than one voxel from `p` per axis, so in a block that is not live φ
/// is constant on its *dead core*: the block box shrunk by half a voxel on every side that touches a
/// live neighbour (face, edge or corner). Blocks outside the mask have no live neighbour.
#[derive(Clone, Debug)]
struct BlockMask {
    log2: i32,
    bmin: IVec3,
    dims: IVec3,
    /// `LIVE`, or bits 0..3 (shrink the low face of axis a) and 3..6 (the high face).
    flags: Vec<u8>,
}

const LIVE: u8 = 0x80;
/// Margin (voxels) of a dead core: half a voxel plus a little against rounding.
const CORE_MARGIN: f64 = 0.5 + 1e-6;

impl BlockMask {
    fn of_band(field: &SparseField<f32>) -> Self {
        use crate::field::Block;
        let log2 = field.block_size().log2() as i32;
        let dw = field.data_window();
        let (bmin, bmax) = ((dw.min >> log2) - IVec3::ONE, (dw.max >> log2) + IVec3::ONE);
        let dims = bmax - bmin + IVec3::ONE;
        let n = dims.x as usize * dims.y as usize * dims.z as usize;
        let mut m = BlockMask { log2, bmin, dims, flags: vec![0; n] };
        let bg = field.background().abs();
        let unsaturated = |v: f32| !(v.abs() >= bg);
        let mut live = Vec::new();
        for (bc, b) in field.blocks() {
            let l = match b {
                Block::Uniform { value, .. } => unsaturated(*value),
                Block::Dense(_) => true,
            };
            if l {
                live.push(bc);
            }
        }
        for (bx, v, _) in field.chunk_tiles() {
            let bx = bx.intersect(&dw);
            if unsaturated(v) && !bx.is_empty() {
                live.extend(Box3i::new(bx.min >> log2, bx.max >> log2).iter());
            }
        }
        for &bc in &live {
            if let Some(i) = m.index(bc) {
                m.flags[i] = LIVE;
            }
        }
        for &bc in &live {
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let off = IVec3::new(dx, dy, dz);
                        let Some(i) = m.index(bc + off) else { continue };
                        if m.flags[i] == LIVE {
                            continue;
                        }
                        // The live block lies at −off from this one: shrink the faces on that side.
                        for a in 0..3 {
                            if off[a] > 0 {
                                m.flags[i] |= 1 << a;
                            } else if off[a] < 0 {
                                m.flags[i] |= 8 << a;
                            }
                        }
                    }
                }
            }
        }
        m
    }

    #[inline]
    fn index(&self, bc: IVec3) -> Option<usize> {
        let l = bc - self.bmin;
        if l.cmplt(IVec3::ZERO).any() || l.cmpge(self.dims).any() {
            return None;
        }
        Some(l.x as usize + self.dims.x as usize * (l.y as usize + self.dims.y as usize * l.z as usize))
    }

    /// The dead core `(lo, hi)` (voxel space) containing `vs_p`, if `vs_p` lies in one.
    #[inline]
    fn dead_core(&self, vs_p: DVec3) -> Option<(DVec3, DVec3)> {
        let bc = floor_i(vs_p) >> self.log2;
        let f = match self.index(bc) {
            None => 0,
            Some(i) if self.flags[i] == LIVE => return None,
            Some(i) => self.flags[i],
        };
        let edge = (1i32 << self.log2) as f64;
        let mut lo = bc.as_dvec3() * edge;
        let mut hi = lo + DVec3::splat(edge);
        for a in 0..3 {
            if f & (1 << a) != 0 {
                lo[a] += CORE_MARGIN;
            }
            if f & (8 << a) != 0 {
                hi[a] -= CORE_MARGIN;
            }
        }
        (vs_p.cmpgt(lo).all() && vs_p.cmplt(hi).all()).then_some((lo, hi))
    }
}

/// `floor` of each coordinate as integers (no libm call; coordinates must fit an `i32`).
#[inline]
fn floor_i(p: DVec3) -> IVec3 {
    let t = p.as_ivec3(); // truncation toward zero
    t - IVec3::new((p.x < t.x as f64) as i32, (p.y < t.y as f64) as i32, (p.z < t.z as f64) as i32)
}

/// Ray parameter where `o + t·d` leaves the box `[lo, hi]` it is inside of.
#[inline]
fn box_exit(lo: DVec3, hi: DVec3, o: DVec3, d: DVec3) -> f64 {
    let mut t = f64::INFINITY;
    for a in 0..3 {
        if d[a] > 0.0 {
            t = t.min((hi[a] - o[a]) / d[a]);
        } else if d[a] < 0.0 {
            t = t.min((lo[a] - o[a]) / d[a]);
        }
    }
    t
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
    /// inside) placed by `voxel_to_world` (continuous voxel space → world), at `isovalue` (same
    /// units as the field), coloured by `shader`. φ counts the smallest column length of the linear
    /// part as one voxel; see [`LevelSetSurface::with_value_voxel`] for placements that rescale.
    ///
    /// Errors: a non-invertible or non-affine matrix, an isovalue outside the narrow band
    /// `(−background, background)` (as OpenVDB), a field without active voxels, a negative or
    /// non-finite colour.
    pub fn new(
        field: SparseField<f32>,
        voxel_to_world: DMat4,
        isovalue: f64,
        shader: SurfaceShader,
    ) -> Result<Self, RenderError> {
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
        if !(isovalue.is_finite() && isovalue.abs() < bg as f64) {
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
        let live = BlockMask::of_band(&field);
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

    /// The shader.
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
    /// `φ − iso` (units of the field) at voxel-space point `vs_p`.
    #[inline]
    fn f(&mut self, vs_p: DVec3) -> f64 {
        (self.acc.trilinear(vs_p) - self.surface.isovalue) as f64
    }

    /// Trilinear φ (units of the field) at world-space point `ws_p`.
    pub fn value(&mut self, ws_p: DVec3) -> f64 {
        self.acc.trilinear(self.surface.world_to_voxel.transform_point3(ws_p)) as f64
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
        let eps = 1e-6 * vox;
        while ta < t1 {
            let mut tb = ta;
            // Dead cores: jump past their exits without sampling, up to where φ may vary.
            while let Some((lo, hi)) = s.live.dead_core(o + d * tb) {
                tb = (box_exit(lo, hi, o, d) + eps).max(tb + eps);
                if tb >= t1 {
                    break;
                }
            }
            let tb = if tb > ta {
                tb.min(t1)
            } else {
                (ta + (STEP_SAFETY * fa.abs() * to_world).clamp(min_step, max_step)).min(t1)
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
