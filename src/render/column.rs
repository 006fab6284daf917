//! The column walk: camera rays through a frustum buffer's apex read it along one voxel column.
//!
//! A line through the apex of a [`FrustumMapping`] has constant continuous voxel x, y (the lines
//! of sight are the lines of constant local x, y). So a ray starting at the apex — a primary ray
//! of the buffer's own camera, whatever its sub-pixel jitter, if the camera has no depth of field
//! and no motion — needs its voxel x, y and the bilinear x, y weights once, then per sample only
//! voxel z from the ray parameter (`t → depth fraction`, affine, then the z distribution) and a
//! 1D walk along z: the two planes of the trilinear stencil are bilinear blends of a 2×2 column
//! pair, kept while the samples stay between the same two slices (far slices hold many samples).
//! Nearest reads one column.
//!
//! Same arithmetic as the generic read (`SparseAccessor::trilinear`: the same corner voxels, f32
//! weights and blend order), so a sample differs from the generic path's only where the generic
//! path's own rounding of `world → voxel` at that sample moves an f32 weight by one unit in the
//! last place (the fast path takes x, y from one point of the ray and z from the ray parameter).
//! `tests/frustum_buffer.rs` bounds the difference per pixel.
//!
//! Everything else — shadow rays, rays of another camera or from a lens point, moving or deformed
//! volumes, colour grids, cubic interpolation — takes the generic path through the mapping.

use super::medium::{Material, MediumSample, scalar_sample};
use super::rays::Ray;
use crate::field::interp::fast_floor;
use crate::field::{Interpolation, SparseAccessor, SparseField};
use crate::mapping::{FrustumMapping, ZDistribution};
use crate::value::Value;
use glam::{DMat4, DVec2, DVec3, IVec3};

/// Largest distance of a ray origin from the apex, relative to the frustum's world size, at which
/// the ray counts as through the apex. At 1e-12 the x, y a ray would drift by over the buffer are
/// below 1e-9 voxels (far under an f32 weight's resolution) for any frustum whose near plane is
/// more than a millionth of its size from the apex.
const APEX_TOLERANCE: f64 = 1e-12;

/// The frustum geometry a column walk needs (placement folded in).
#[derive(Clone, Debug)]
pub(crate) struct ColumnFrustum<'a> {
    map: &'a FrustumMapping,
    placement_inv: DMat4,
    /// The apex in world space (after the placement).
    ws_apex: DVec3,
    /// Origins within this distance (world units) of the apex start a column walk.
    tol: f64,
    k: f64,
    lo_z: f64,
    size_z: f64,
}

/// One ray's column: voxel x, y and the affine map from ray parameter to depth fraction.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ColumnRay {
    vs_xy: DVec2,
    /// Depth fraction `a + b·t` at ray parameter t.
    a: f64,
    b: f64,
}

impl<'a> ColumnFrustum<'a> {
    /// The column geometry of `map` placed by `placement` (inverse `placement_inv`), `None` for a
    /// box-shaped frustum (taper 1: no apex) or a non-finite apex.
    pub(crate) fn new(map: &'a FrustumMapping, placement: DMat4, placement_inv: DMat4) -> Option<Self> {
        let ws_apex = placement.transform_point3(map.apex()?);
        let far = placement.transform_point3(map.local_to_world(DVec3::new(0.5, 0.5, 1.0)));
        let size = (far - ws_apex).length();
        if !(ws_apex.is_finite() && size.is_finite() && size > 0.0) {
            return None;
        }
        let (lo, hi) = map.vs_box();
        Some(ColumnFrustum {
            map,
            placement_inv,
            ws_apex,
            tol: APEX_TOLERANCE * (size + ws_apex.abs().max_element()),
            // As `FrustumMapping` computes it from the taper (same bits).
            k: 1.0 / map.taper() - 1.0,
            lo_z: lo.z,
            size_z: hi.z - lo.z,
        })
    }

    /// The column of `ray`, or `None` when it does not start at the apex (within the tolerance)
    /// or does not move forward in depth.
    pub(crate) fn ray(&self, ray: &Ray) -> Option<ColumnRay> {
        if !((ray.origin - self.ws_apex).length() <= self.tol) {
            return None;
        }
        let o = self.placement_inv.transform_point3(ray.origin);
        let d = self.placement_inv.transform_vector3(ray.dir);
        let a = self.map.depth_fraction_at(o);
        let b = self.map.depth_fraction_at(o + d) - a;
        if !(b > 0.0 && a.is_finite() && b.is_finite()) {
            return None;
        }
        // x, y from the ray's point at the middle of the frustum's depth.
        let vs = self.map.world_to_voxel(o + d * ((0.5 - a) / b));
        if !vs.is_finite() {
            return None;
        }
        Some(ColumnRay { vs_xy: vs.truncate(), a, b })
    }

    /// Continuous voxel z of the point at parameter `t` of the column's ray.
    #[inline]
    fn vs_z(&self, c: &ColumnRay, t: f64) -> f64 {
        let tf = c.a + c.b * t;
        let w = match self.map.z_distribution() {
            ZDistribution::Uniform => tf,
            ZDistribution::Perspective => tf * (1.0 + self.k) / (1.0 + self.k * tf),
        };
        self.lo_z + w * self.size_z
    }
}

/// A grid read along one voxel column: the window test of the generic read (x, y once per ray),
/// and the trilinear (or nearest) stencil with its two z planes cached.
pub(crate) struct ColumnRead<'a, T: Value> {
    acc: SparseAccessor<'a, T>,
    nearest: bool,
    lo: DVec3,
    hi: DVec3,
    /// The ray's x, y lie within the window's support.
    inside_xy: bool,
    /// Lower stencil corner in x, y (nearest: the column).
    ij: (i32, i32),
    tx: f32,
    ty: f32,
    /// z index of `planes[0]` (`i32::MIN`: none cached); `planes[1]` is the plane above it.
    pz: i32,
    planes: [T; 2],
}

impl<'a, T: Value> ColumnRead<'a, T> {
    /// A column reader of `f` for `interp` (trilinear or nearest; `None` for others), with the
    /// data window grown by `margin` voxels as the generic read grows it.
    pub(crate) fn new(f: &'a SparseField<T>, interp: Interpolation, margin: f64) -> Option<Self> {
        let nearest = match interp {
            Interpolation::Trilinear => false,
            Interpolation::Nearest => true,
            Interpolation::MonotonicCubic => return None,
        };
        let (lo, hi) = f.data_window().cont_bounds();
        let (lo, hi) = if f.data_window().is_empty() { (DVec3::ONE, DVec3::ZERO) } else { (lo - margin, hi + margin) };
        Some(ColumnRead {
            acc: f.accessor(),
            nearest,
            lo,
            hi,
            inside_xy: false,
            ij: (0, 0),
            tx: 0.0,
            ty: 0.0,
            pz: i32::MIN,
            planes: [T::default(); 2],
        })
    }

    /// Start a column at voxel x, y `vs_xy`.
    fn begin(&mut self, vs_xy: DVec2) {
        self.inside_xy = !(vs_xy.x < self.lo.x || vs_xy.y < self.lo.y || vs_xy.x > self.hi.x || vs_xy.y > self.hi.y);
        self.pz = i32::MIN;
        if self.nearest {
            self.ij = (vs_xy.x.floor() as i32, vs_xy.y.floor() as i32);
            return;
        }
        // As `interp::trilinear_corner`.
        let (px, py) = (vs_xy.x - 0.5, vs_xy.y - 0.5);
        let (fx, fy) = (fast_floor(px), fast_floor(py));
        self.ij = (fx as i32, fy as i32);
        self.tx = (px - fx) as f32;
        self.ty = (py - fy) as f32;
    }

    /// The bilinear blend of the stencil's four voxels in plane `z` (the x, then y, lerps of
    /// `interp::blend8`).
    #[inline]
    fn plane(&mut self, z: i32) -> T {
        let (i, j) = self.ij;
        let c0 = self.acc.value(IVec3::new(i, j, z));
        let c1 = self.acc.value(IVec3::new(i + 1, j, z));
        let c2 = self.acc.value(IVec3::new(i, j + 1, z));
        let c3 = self.acc.value(IVec3::new(i + 1, j + 1, z));
        T::lerp(T::lerp(c0, c1, self.tx), T::lerp(c2, c3, self.tx), self.ty)
    }

    /// The value at voxel z `vs_z` of the column, `None` outside the window's support (as the
    /// generic read).
    #[inline]
    fn read(&mut self, vs_z: f64) -> Option<T> {
        if !self.inside_xy || vs_z < self.lo.z || vs_z > self.hi.z {
            return None;
        }
        if self.nearest {
            let (i, j) = self.ij;
            return Some(self.acc.value(IVec3::new(i, j, vs_z.floor() as i32)));
        }
        let pz = vs_z - 0.5;
        let fz = fast_floor(pz);
        let (z, tz) = (fz as i32, (pz - fz) as f32);
        if z != self.pz {
            if self.pz != i32::MIN && z == self.pz + 1 {
                self.planes[0] = self.planes[1];
            } else {
                self.planes[0] = self.plane(z);
            }
            self.planes[1] = self.plane(z + 1);
            self.pz = z;
        }
        Some(T::lerp(self.planes[0], self.planes[1], tz))
    }
}

/// A volume's column-walk reader for one thread: the frustum, the density (and emission) columns,
/// and the current camera ray's column when it has one.
pub(crate) struct ColumnSampler<'a> {
    frustum: ColumnFrustum<'a>,
    material: &'a Material,
    density: ColumnRead<'a, f32>,
    emission: Option<ColumnRead<'a, f32>>,
    ray: Option<ColumnRay>,
}

impl<'a> ColumnSampler<'a> {
    /// A column reader of a frustum-mapped volume, `None` when `interp` has no column walk.
    pub(crate) fn new(
        frustum: ColumnFrustum<'a>,
        material: &'a Material,
        density: &'a SparseField<f32>,
        emission: Option<&'a SparseField<f32>>,
        interp: Interpolation,
        margin: f64,
    ) -> Option<Self> {
        let emission = match emission {
            Some(e) => Some(ColumnRead::new(e, interp, margin)?),
            None => None,
        };
        Some(ColumnSampler { density: ColumnRead::new(density, interp, margin)?, frustum, material, emission, ray: None })
    }

    /// Take `ray` as the current camera ray: its column when it starts at the apex (`walk` true),
    /// else none (its samples take the generic path).
    pub(crate) fn begin_ray(&mut self, ray: &Ray, walk: bool) {
        self.ray = if walk { self.frustum.ray(ray) } else { None };
        if let Some(c) = self.ray {
            self.density.begin(c.vs_xy);
            if let Some(e) = &mut self.emission {
                e.begin(c.vs_xy);
            }
        }
    }

    /// True when `ray` would take the column walk.
    pub(crate) fn applies(&self, ray: &Ray) -> bool {
        self.frustum.ray(ray).is_some()
    }

    /// The sample at parameter `t` of the current camera ray, `None` when it has no column.
    #[inline]
    pub(crate) fn sample(&mut self, t: f64) -> Option<MediumSample> {
        let c = self.ray?;
        let vs_z = self.frustum.vs_z(&c, t);
        let mat = self.material;
        // As `GridRead::get` and `VoxelSampler::sample` without a colour grid.
        let density = scalar_sample(self.density.read(vs_z)) * mat.density_multiplier;
        let weight = match &mut self.emission {
            Some(e) => scalar_sample(e.read(vs_z)),
            None => density,
        };
        Some(MediumSample::of_material(mat, density, weight))
    }
}
