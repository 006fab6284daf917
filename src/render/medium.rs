//! Participating media: materials, the `Medium` interface the integrator marches, and
//! `VoxelVolume`, a sparse density grid placed in the world by an affine voxel-to-world matrix.

use super::error::{RenderError, invalid};
use super::occupancy::Occupancy;
use super::phase::PhaseFunction;
use super::rays::Ray;
use crate::field::{Interpolation, Outside, SparseAccessor, SparseField};
use glam::{DMat4, DVec3, DVec4};

/// Optical properties of a medium. Coefficients are RGB, per world unit, at density 1.
///
/// With `ρ = density × density_multiplier`: `σa = absorption·ρ`, `σs = scattering·ρ`,
/// `σt = σa + σs` (all per world unit); emitted radiance per world unit is `emission·ρ`, or
/// `emission·g` where the volume has an emission grid `g`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Absorption coefficient σa at density 1 (RGB, 1/world unit).
    pub absorption: DVec3,
    /// Scattering coefficient σs at density 1 (RGB, 1/world unit).
    pub scattering: DVec3,
    /// Scale applied to the density grid (dimensionless).
    pub density_multiplier: f64,
    /// Emitted radiance per world unit at density (or emission-grid value) 1 (RGB).
    pub emission: DVec3,
    /// Phase function of the scattering.
    pub phase: PhaseFunction,
    /// A holdout (matte) medium attenuates camera and shadow rays but adds no radiance and no alpha.
    pub holdout: bool,
}

impl Default for Material {
    /// Unit isotropic scatterer: σa = 0, σs = 1, no emission, multiplier 1.
    fn default() -> Self {
        Material {
            absorption: DVec3::ZERO,
            scattering: DVec3::ONE,
            density_multiplier: 1.0,
            emission: DVec3::ZERO,
            phase: PhaseFunction::Isotropic,
            holdout: false,
        }
    }
}

impl Material {
    /// Check that every coefficient is finite and non-negative and the phase function is valid.
    pub fn validate(&self) -> Result<(), RenderError> {
        for (name, c) in [("absorption", self.absorption), ("scattering", self.scattering), ("emission", self.emission)] {
            if !(c.is_finite() && c.cmpge(DVec3::ZERO).all()) {
                return Err(invalid(name, format!("{c} must be finite and non-negative")));
            }
        }
        if !(self.density_multiplier.is_finite() && self.density_multiplier >= 0.0) {
            return Err(invalid("density_multiplier", format!("{} must be finite and ≥ 0", self.density_multiplier)));
        }
        self.phase.validate()
    }
    /// Extinction coefficient σt = σa + σs at density 1 (RGB, 1/world unit).
    #[inline]
    pub fn extinction(&self) -> DVec3 {
        self.absorption + self.scattering
    }
}

/// What a medium holds at one point.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MediumSample {
    /// Density ρ (density grid × multiplier), ≥ 0; multiplies σa and σs.
    pub density: f64,
    /// Weight of the material's emission (emission grid value, or ρ), ≥ 0.
    pub emission: f64,
}

/// Per-thread reader of a medium (may cache, hence `&mut`).
pub trait MediumSampler {
    /// Density and emission weight at world-space point `ws_p`.
    fn sample(&mut self, ws_p: DVec3) -> MediumSample;
}

/// A participating medium the integrator can march.
pub trait Medium: Send + Sync {
    /// Optical properties.
    fn material(&self) -> &Material;
    /// Parameter interval `[t0, t1]` (world units along the ray) where the ray is inside the
    /// medium's bounds, clipped to `[ray.t_min, ray.t_max]`; `None` if it misses.
    fn clip(&self, ray: &Ray) -> Option<(f64, f64)>;
    /// Append to `out`, in increasing order, intervals within `[t0, t1]` outside which density and
    /// emission are exactly zero along the ray (empty-space skipping; must be conservative, or
    /// skipping changes the image). Default: all of `[t0, t1]`.
    fn occupied_intervals(&self, ray: &Ray, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        let _ = ray;
        out.push((t0, t1));
    }
    /// A reader for one thread.
    fn sampler(&self) -> Box<dyn MediumSampler + '_>;
    /// Density ρ at world-space point `ws_p` (convenience; use a sampler in loops).
    fn density(&self, ws_p: DVec3) -> f64 {
        self.sampler().sample(ws_p).density
    }
    /// World-space axis-aligned box outside which the medium is empty (`None`: unbounded or
    /// unknown). Deep shadow maps frame it.
    fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        None
    }
    /// The density grid and its voxel-to-world matrix, for media backed by one (voxelized lighting
    /// aligns its buffers with it). Default: none.
    fn voxel_grid(&self) -> Option<(&SparseField<f32>, DMat4)> {
        None
    }
}

/// A sparse density grid placed in the world by an affine voxel-to-world matrix (e.g. the one a
/// field's `Mapping` provides).
///
/// The medium occupies the continuous voxel-space box of the grid's data window
/// (`[min, max+1]`, voxel `i` centred at `i + 0.5`) and is zero outside. Inside, the grid is sampled
/// trilinearly (or as set by `with_interpolation`) with reads clamped to the data window, so a
/// constant grid gives a medium that is exactly constant up to the box faces. Negative values read
/// as zero.
pub struct VoxelVolume {
    density: SparseField<f32>,
    emission: Option<SparseField<f32>>,
    material: Material,
    voxel_to_world: DMat4,
    world_to_voxel: DMat4,
    /// Continuous voxel-space bounds (union of the grids' data windows).
    lo: DVec3,
    hi: DVec3,
    occupancy: Option<Occupancy>,
    interpolation: Interpolation,
}

/// Window-restricted sampler of one grid.
struct GridRead<'a> {
    acc: SparseAccessor<'a, f32>,
    interp: Interpolation,
    lo: DVec3,
    hi: DVec3,
    inner_lo: DVec3,
    inner_hi: DVec3,
}

impl<'a> GridRead<'a> {
    fn new(f: &'a SparseField<f32>, interp: Interpolation) -> Self {
        let (lo, hi) = f.data_window().cont_bounds();
        let (lo, hi) = if f.data_window().is_empty() { (DVec3::ONE, DVec3::ZERO) } else { (lo, hi) };
        // Inner window: the whole support (2³ trilinear, 4³ cubic) lies inside the data window.
        // On its upper faces the outermost support voxels get weight exactly 0 (t = 0), so the
        // unclamped read gives the clamped read's value there too.
        let margin = match interp {
            Interpolation::MonotonicCubic => 1.5,
            _ => 0.5,
        };
        GridRead { acc: f.accessor(), interp, lo, hi, inner_lo: lo + margin, inner_hi: hi - margin }
    }
    /// Interpolated value at voxel-space `vs`, clamped reads, zero outside the window, ≥ 0.
    #[inline]
    fn get(&mut self, vs: DVec3) -> f64 {
        if vs.cmplt(self.lo).any() || vs.cmpgt(self.hi).any() {
            return 0.0;
        }
        let inner = vs.cmpge(self.inner_lo).all() && vs.cmple(self.inner_hi).all();
        // Inside, the support needs no clamping (same result, faster).
        let v = match (self.interp, inner) {
            (Interpolation::Trilinear, true) => self.acc.trilinear(vs),
            (Interpolation::MonotonicCubic, true) => self.acc.monotonic_cubic(vs),
            (i, _) => self.acc.sample(vs, i, Outside::Clamp),
        };
        v.max(0.0) as f64
    }
}

struct VoxelSampler<'a> {
    world_to_voxel: DMat4,
    mult: f64,
    density: GridRead<'a>,
    emission: Option<GridRead<'a>>,
}

impl MediumSampler for VoxelSampler<'_> {
    #[inline]
    fn sample(&mut self, ws_p: DVec3) -> MediumSample {
        let vs = self.world_to_voxel.transform_point3(ws_p);
        let density = self.density.get(vs) * self.mult;
        let emission = match &mut self.emission {
            Some(e) => e.get(vs),
            None => density,
        };
        MediumSample { density, emission }
    }
}

/// Inverse of a finite affine matrix, or `BadTransform`.
fn affine_inverse(m: DMat4) -> Result<DMat4, RenderError> {
    let row3 = m.row(3);
    let det = m.determinant();
    if !m.is_finite() || row3 != DVec4::new(0.0, 0.0, 0.0, 1.0) || !(det.abs() > 1e-300) {
        return Err(RenderError::BadTransform);
    }
    let inv = m.inverse();
    if !inv.is_finite() {
        return Err(RenderError::BadTransform);
    }
    Ok(inv)
}

impl VoxelVolume {
    /// Volume from a density grid, its voxel-to-world affine matrix (continuous voxel coordinates →
    /// world) and a material.
    pub fn new(density: SparseField<f32>, voxel_to_world: DMat4, material: Material) -> Result<Self, RenderError> {
        material.validate()?;
        let world_to_voxel = affine_inverse(voxel_to_world)?;
        let mut v = VoxelVolume {
            density,
            emission: None,
            material,
            voxel_to_world,
            world_to_voxel,
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
            occupancy: None,
            interpolation: Interpolation::Trilinear,
        };
        v.rebuild();
        Ok(v)
    }

    /// Volume with cubic voxels of `voxel_size` world units and voxel-space origin at world `ws_origin`.
    pub fn with_voxel_size(
        density: SparseField<f32>,
        voxel_size: f64,
        ws_origin: DVec3,
        material: Material,
    ) -> Result<Self, RenderError> {
        if !(voxel_size > 0.0 && voxel_size.is_finite()) {
            return Err(invalid("voxel_size", format!("{voxel_size} must be positive and finite")));
        }
        let m = DMat4::from_translation(ws_origin) * DMat4::from_scale(DVec3::splat(voxel_size));
        Self::new(density, m, material)
    }

    /// Use `grid` (same voxel space as the density) as the emission weight instead of the density.
    pub fn with_emission_grid(mut self, grid: SparseField<f32>) -> Self {
        self.emission = Some(grid);
        self.rebuild();
        self
    }

    /// Sample the grids with `interp` (default trilinear). Empty-space skipping stays exact for
    /// every choice: each reads within the range of the 8 voxels nearest the point.
    pub fn with_interpolation(mut self, interp: Interpolation) -> Self {
        self.interpolation = interp;
        self
    }

    /// How the grids are sampled.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// The density grid.
    pub fn density_grid(&self) -> &SparseField<f32> {
        &self.density
    }
    /// The voxel-to-world matrix (continuous voxel space → world space).
    pub fn voxel_to_world(&self) -> DMat4 {
        self.voxel_to_world
    }
    /// The world-to-voxel matrix (inverse of `voxel_to_world`).
    pub fn world_to_voxel(&self) -> DMat4 {
        self.world_to_voxel
    }
    /// True when empty-space skipping has an occupancy grid (false if a background is positive).
    pub fn has_occupancy(&self) -> bool {
        self.occupancy.is_some()
    }

    /// Recompute bounds and occupancy after a grid changed.
    fn rebuild(&mut self) {
        let mut window = self.density.data_window();
        if let Some(e) = &self.emission {
            window = window.union(&e.data_window());
        }
        if window.is_empty() {
            self.lo = DVec3::ONE;
            self.hi = DVec3::ZERO;
            self.occupancy = None;
            return;
        }
        (self.lo, self.hi) = window.cont_bounds();
        let grids: Vec<&SparseField<f32>> = std::iter::once(&self.density).chain(self.emission.as_ref()).collect();
        // Unallocated blocks read the background: with a positive one nothing is provably empty.
        if grids.iter().any(|g| g.background() > 0.0 || g.background().is_nan()) {
            self.occupancy = None;
            return;
        }
        let log2 = grids.iter().map(|g| g.block_size().log2()).max().unwrap_or(3) as i32;
        let mut occ = Occupancy::new(window, log2);
        for g in grids {
            mark_nonzero(&mut occ, g);
        }
        occ.finish();
        self.occupancy = Some(occ);
    }

    /// Voxel-space origin and direction of a world-space ray (same parameter t).
    #[inline]
    fn to_voxel(&self, ray: &Ray) -> (DVec3, DVec3) {
        (self.world_to_voxel.transform_point3(ray.origin), self.world_to_voxel.transform_vector3(ray.dir))
    }
}

/// Mark the cells of every block (and chunk tile) holding a positive value.
fn mark_nonzero(occ: &mut Occupancy, g: &SparseField<f32>) {
    use crate::field::Block;
    let dw = g.data_window();
    for (bc, b) in g.blocks() {
        let nz = match b {
            Block::Uniform { value, .. } => *value > 0.0,
            Block::Dense(d) => d.values.iter().any(|v| *v > 0.0),
        };
        if nz {
            occ.mark_box(g.block_box(bc).intersect(&dw));
        }
    }
    for (bx, v, _) in g.chunk_tiles() {
        if v > 0.0 {
            occ.mark_box(bx.intersect(&dw));
        }
    }
}

/// Parameter interval where `o + t·d` lies in the box `[lo, hi]` (slab test), or `None`.
#[inline]
pub(crate) fn slab(o: DVec3, d: DVec3, lo: DVec3, hi: DVec3) -> Option<(f64, f64)> {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        if d[a] == 0.0 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return None;
            }
        } else {
            let inv = 1.0 / d[a];
            let (mut ta, mut tb) = ((lo[a] - o[a]) * inv, (hi[a] - o[a]) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    if t0 <= t1 { Some((t0, t1)) } else { None }
}

impl Medium for VoxelVolume {
    fn material(&self) -> &Material {
        &self.material
    }

    fn clip(&self, ray: &Ray) -> Option<(f64, f64)> {
        if self.lo.cmpgt(self.hi).any() {
            return None;
        }
        let (o, d) = self.to_voxel(ray);
        let (t0, t1) = slab(o, d, self.lo, self.hi)?;
        let (t0, t1) = (t0.max(ray.t_min), t1.min(ray.t_max));
        if t0 < t1 { Some((t0, t1)) } else { None }
    }

    fn occupied_intervals(&self, ray: &Ray, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        match &self.occupancy {
            None => out.push((t0, t1)),
            Some(occ) => {
                let (o, d) = self.to_voxel(ray);
                occ.live_intervals(o, d, t0, t1, out);
            }
        }
    }

    fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        if self.lo.cmpgt(self.hi).any() {
            return Some((DVec3::ONE, DVec3::ZERO));
        }
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for i in 0..8 {
            let c = DVec3::new(
                if i & 1 == 0 { self.lo.x } else { self.hi.x },
                if i & 2 == 0 { self.lo.y } else { self.hi.y },
                if i & 4 == 0 { self.lo.z } else { self.hi.z },
            );
            let w = self.voxel_to_world.transform_point3(c);
            lo = lo.min(w);
            hi = hi.max(w);
        }
        Some((lo, hi))
    }

    fn voxel_grid(&self) -> Option<(&SparseField<f32>, DMat4)> {
        Some((&self.density, self.voxel_to_world))
    }

    fn sampler(&self) -> Box<dyn MediumSampler + '_> {
        Box::new(VoxelSampler {
            world_to_voxel: self.world_to_voxel,
            mult: self.material.density_multiplier,
            density: GridRead::new(&self.density, self.interpolation),
            emission: self.emission.as_ref().map(|e| GridRead::new(e, self.interpolation)),
        })
    }
}
