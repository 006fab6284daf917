//! Participating media: materials, the `Medium` interface the integrator marches, and
//! `VoxelVolume`, a sparse density grid with optional channels, placed in the world by its
//! `Mapping` (affine or camera frustum) and an optional affine placement on top.
//!
//! A medium answers, at a world point and a time, with RGB extinction σt, scattering σs and emitted
//! radiance ([`MediumSample`]), so colour, albedo and emission may vary in space.

use super::error::{RenderError, invalid};
use super::occupancy::{BlockValues, FrustumOccupancy, Occupancy};
use super::phase::PhaseFunction;
use super::rays::Ray;
use crate::field::{Interpolation, Outside, SparseAccessor, SparseField};
use crate::geom::box_corners;
use crate::mapping::{FrustumMapping, Mapping};
use glam::{DMat4, DVec3, DVec4, Vec3};
use std::sync::Arc;

/// Optical properties of a medium. Coefficients are RGB, per world unit, at density 1.
///
/// With `ρ = density × density_multiplier`: `σa = absorption·ρ`, `σs = scattering·ρ`,
/// `σt = σa + σs` (all per world unit); emitted radiance per world unit is `emission·ρ`, or
/// `emission·g` where the volume has an emission grid `g`. A colour channel `c` (RGB) tints the
/// scattering: `σs = scattering·c·ρ`.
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

/// What a medium holds at one point and time: RGB coefficients per world unit.
///
/// σa is `sigma_t − sigma_s`; the extinction is stored rather than σa so that a medium whose
/// coefficients are `material × ρ` hands the integrator exactly `(σa + σs)·ρ`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MediumSample {
    /// Density ρ (density channel × multiplier), ≥ 0: what masks and diagnostics look at.
    pub density: f64,
    /// Extinction σt = σa + σs (RGB, 1/world unit), ≥ 0.
    pub sigma_t: DVec3,
    /// Scattering σs (RGB, 1/world unit), ≥ 0, ≤ `sigma_t`.
    pub sigma_s: DVec3,
    /// Emitted radiance per world unit (RGB), ≥ 0.
    pub emission: DVec3,
}

impl MediumSample {
    /// The sample of `material` at density `density` with emission weight `emission_weight`
    /// (σt = extinction·ρ, σs = scattering·ρ, emission = emission·weight).
    #[inline]
    pub fn of_material(material: &Material, density: f64, emission_weight: f64) -> Self {
        // Empty space (most samples of a sparse volume): no products to form (materials are
        // finite, so they would all be zero).
        if density == 0.0 && emission_weight == 0.0 {
            return MediumSample::default();
        }
        MediumSample {
            density,
            sigma_t: material.extinction() * density,
            sigma_s: material.scattering * density,
            emission: material.emission * emission_weight,
        }
    }
    /// Absorption σa = σt − σs (RGB, 1/world unit).
    pub fn sigma_a(&self) -> DVec3 {
        self.sigma_t - self.sigma_s
    }
    /// True when the sample neither attenuates nor emits.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.sigma_t == DVec3::ZERO && self.emission == DVec3::ZERO
    }
}

/// Per-thread reader of a medium (may cache, hence `&mut`).
pub trait MediumSampler {
    /// Coefficients and emission at world-space point `ws_p` and time `time` (frames).
    fn sample(&mut self, ws_p: DVec3, time: f64) -> MediumSample;
}

/// A participating medium the integrator can march.
pub trait Medium: Send + Sync {
    /// Optical properties: the phase function and holdout flag apply to every sample; the
    /// coefficients are those at density 1 (the samples carry the local ones).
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
    /// Density ρ at world-space point `ws_p`, time 0 (convenience; use a sampler in loops).
    fn density(&self, ws_p: DVec3) -> f64 {
        self.sampler().sample(ws_p, 0.0).density
    }
    /// World-space axis-aligned box outside which the medium is empty (`None`: unbounded or
    /// unknown). Deep shadow maps frame it.
    fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        None
    }
    /// The density grid and its affine voxel-to-world matrix, for media backed by one on a linear
    /// mapping (voxelized lighting aligns its buffers with it). Default: none.
    fn voxel_grid(&self) -> Option<(&SparseField<f32>, DMat4)> {
        None
    }
}

/// Non-finite voxel values of a grid (stored voxels, active or not).
///
/// The renderer's policy (docs/STABILITY.md): `+Inf` reads as the largest finite `f32` (an opaque
/// voxel, whose neighbours interpolate toward it), NaN and `−Inf` read as 0, and the counts are
/// reported so the caller can warn; a non-finite background is refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NonFinite {
    /// NaN voxels.
    pub nan: u64,
    /// `+Inf` voxels.
    pub pos_inf: u64,
    /// `−Inf` voxels.
    pub neg_inf: u64,
}

impl NonFinite {
    /// Total count.
    pub fn total(&self) -> u64 {
        self.nan + self.pos_inf + self.neg_inf
    }
    fn add(&mut self, v: f32, n: u64) {
        if v.is_nan() {
            self.nan += n;
        } else if v == f32::INFINITY {
            self.pos_inf += n;
        } else if v == f32::NEG_INFINITY {
            self.neg_inf += n;
        }
    }
    fn merge(mut self, o: NonFinite) -> Self {
        self.nan += o.nan;
        self.pos_inf += o.pos_inf;
        self.neg_inf += o.neg_inf;
        self
    }
}

/// Count the non-finite values stored in `f` (blocks and chunk tiles).
pub fn count_non_finite(f: &SparseField<f32>) -> NonFinite {
    use crate::field::Block;
    use rayon::prelude::*;
    let bvox = f.block_size().voxels() as u64;
    let mut c = f
        .par_blocks()
        .map(|(_, b)| {
            let mut c = NonFinite::default();
            match b {
                Block::Uniform { value, .. } => c.add(*value, bvox),
                Block::Dense(d) => d.values.iter().filter(|v| !v.is_finite()).for_each(|v| c.add(*v, 1)),
            }
            c
        })
        .reduce(NonFinite::default, NonFinite::merge);
    for (b, v, _) in f.chunk_tiles() {
        c.add(v, b.volume());
    }
    c
}

/// `f` with the renderer's non-finite policy applied (`+Inf` → `f32::MAX`, NaN and `−Inf` → 0),
/// or `None` when `f` has no non-finite value.
fn sanitized(f: &SparseField<f32>, name: &'static str) -> Result<(Option<SparseField<f32>>, NonFinite), RenderError> {
    use crate::field::Block;
    use rayon::prelude::*;
    if !f.background().is_finite() {
        return Err(invalid(name, format!("grid background {} is not finite: use a finite background (e.g. 0)", f.background())));
    }
    let c = count_non_finite(f);
    if c.total() == 0 {
        return Ok((None, c));
    }
    let fix = |v: f32| if v == f32::INFINITY { f32::MAX } else if v.is_finite() { v } else { 0.0 };
    let mut g = f.clone();
    g.par_blocks_mut().for_each(|(_, b)| match b {
        Block::Uniform { value, .. } => *value = fix(*value),
        Block::Dense(d) => d.values.iter_mut().for_each(|v| *v = fix(*v)),
    });
    let tiles: Vec<_> = g.chunk_tiles().filter(|(_, v, _)| !v.is_finite()).collect();
    for (b, v, a) in tiles {
        g.fill_box(b, fix(v), a);
    }
    Ok((Some(g), c))
}

/// How a [`VoxelVolume`]'s continuous voxel space sits in the world.
#[derive(Clone, Debug)]
// The affine variant is the per-sample fast path: kept inline, the rare frustum one boxed.
#[allow(clippy::large_enum_variant)]
enum Space {
    /// Affine: one matrix each way (the fast path).
    Affine { voxel_to_world: DMat4, world_to_voxel: DMat4 },
    /// A camera frustum (projective in x, y) with an affine placement on top; `planes` bound the
    /// frustum's voxel box in world space as half-spaces `n·p ≤ d`.
    Frustum(Box<FrustumSpace>),
}

/// The frustum case of [`Space`] (boxed: it is large and off the fast path).
#[derive(Clone, Debug)]
struct FrustumSpace {
    map: FrustumMapping,
    placement: DMat4,
    placement_inv: DMat4,
    planes: [(DVec3, f64); 6],
}

impl Space {
    #[inline]
    fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        match self {
            Space::Affine { world_to_voxel, .. } => world_to_voxel.transform_point3(ws_p),
            Space::Frustum(f) => f.map.world_to_voxel(f.placement_inv.transform_point3(ws_p)),
        }
    }
    fn voxel_to_world(&self, vs_p: DVec3) -> DVec3 {
        match self {
            Space::Affine { voxel_to_world, .. } => voxel_to_world.transform_point3(vs_p),
            Space::Frustum(f) => f.placement.transform_point3(f.map.voxel_to_world(vs_p)),
        }
    }
}

/// World-space half-spaces `n·p ≤ d` bounding the image of the voxel box `[lo, hi]` under
/// `to_world`, for maps that send the box's faces to planes (affine maps and frustum maps: a face
/// of constant x or y goes through the lines of sight, a face of constant z is a depth plane). Each
/// plane's offset is the largest over its four corners plus a relative margin, so the region is
/// never smaller than the true one.
fn face_planes(lo: DVec3, hi: DVec3, to_world: impl Fn(DVec3) -> DVec3) -> [(DVec3, f64); 6] {
    let c = box_corners(lo, hi).map(&to_world);
    let centre = c.iter().fold(DVec3::ZERO, |a, p| a + *p) / 8.0;
    let scale = c.iter().fold(0.0f64, |a, p| a.max((*p - centre).abs().max_element())).max(centre.abs().max_element());
    let mut out = [(DVec3::ZERO, 0.0); 6];
    for (k, o) in out.iter_mut().enumerate() {
        let (axis, high) = (k / 2, k % 2 == 1);
        // Corner `i` takes hi along axis `a` when bit `a` of `i` is set (see `geom::box_corners`);
        // the face's corners, in a loop, from its first corner and the other two axes' bits.
        let bit = 1usize << axis;
        let (u, v) = (1usize << ((axis + 1) % 3), 1usize << ((axis + 2) % 3));
        let base = if high { bit } else { 0 };
        let quad = [base, base | u, base | u | v, base | v];
        // Newell's normal of the quad.
        let mut n = DVec3::ZERO;
        for i in 0..4 {
            let (p, q) = (c[quad[i]], c[quad[(i + 1) % 4]]);
            n += DVec3::new((p.y - q.y) * (p.z + q.z), (p.z - q.z) * (p.x + q.x), (p.x - q.x) * (p.y + q.y));
        }
        let n = n.normalize_or_zero();
        let n = if n.dot(c[base] - centre) < 0.0 { -n } else { n };
        let d = quad.iter().map(|&i| n.dot(c[i])).fold(f64::NEG_INFINITY, f64::max);
        *o = (n, d + 1e-9 * scale.max(1e-300));
    }
    out
}

/// Parameter interval of `ray`'s line inside the convex region `∩ {n·p ≤ d}`, or `None`.
fn clip_planes(ray: &Ray, planes: &[(DVec3, f64); 6]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for &(n, d) in planes {
        let (dn, on) = (n.dot(ray.dir), d - n.dot(ray.origin));
        if dn == 0.0 {
            if on < 0.0 {
                return None;
            }
        } else if dn > 0.0 {
            t1 = t1.min(on / dn);
        } else {
            t0 = t0.max(on / dn);
        }
    }
    if t0 <= t1 { Some((t0, t1)) } else { None }
}

/// A sparse density grid with optional emission and colour channels, placed in the world by its
/// mapping (see [`VoxelVolume::from_mapping`]) or by an affine voxel-to-world matrix.
///
/// The medium occupies the continuous voxel-space box of the grids' data windows
/// (`[min, max+1]`, voxel `i` centred at `i + 0.5`) and is zero outside. Inside, the grids are
/// sampled trilinearly (or as set by `with_interpolation`) with reads clamped to the data window, so
/// a constant grid gives a medium that is exactly constant up to the box faces. Negative values read
/// as zero.
///
/// Empty-space skipping uses the grids' blocks on affine mappings and on frustum mappings (there
/// in the frustum's projective voxel space, where rays are straight: `render::occupancy`).
pub struct VoxelVolume {
    density: Arc<SparseField<f32>>,
    emission: Option<Arc<SparseField<f32>>>,
    color: Option<Arc<SparseField<Vec3>>>,
    velocity: Option<Arc<SparseField<Vec3>>>,
    material: Material,
    space: Space,
    /// Continuous voxel-space bounds (union of the grids' data windows).
    lo: DVec3,
    hi: DVec3,
    occupancy: Option<Occupancy>,
    /// Empty-space skipping on a frustum mapping (`render::occupancy::FrustumOccupancy`).
    frustum_occupancy: Option<FrustumOccupancy>,
    interpolation: Interpolation,
    non_finite: NonFinite,
}

/// Window-restricted sampler of one grid.
struct GridRead<'a, T: crate::value::Value> {
    acc: SparseAccessor<'a, T>,
    interp: Interpolation,
    lo: DVec3,
    hi: DVec3,
    inner_lo: DVec3,
    inner_hi: DVec3,
}

impl<'a, T: crate::value::Value> GridRead<'a, T> {
    fn new(f: &'a SparseField<T>, interp: Interpolation) -> Self {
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
    /// Interpolated value at voxel-space `vs`, clamped reads, `None` outside the window.
    #[inline]
    fn read(&mut self, vs: DVec3) -> Option<T> {
        if vs.cmplt(self.lo).any() || vs.cmpgt(self.hi).any() {
            return None;
        }
        let inner = vs.cmpge(self.inner_lo).all() && vs.cmple(self.inner_hi).all();
        // Inside, the support needs no clamping (same result, faster).
        Some(match (self.interp, inner) {
            (Interpolation::Trilinear, true) => self.acc.trilinear(vs),
            (Interpolation::MonotonicCubic, true) => self.acc.monotonic_cubic(vs),
            (i, _) => self.acc.sample(vs, i, Outside::Clamp),
        })
    }
}

impl GridRead<'_, f32> {
    /// Interpolated value at voxel-space `vs`, zero outside the window, ≥ 0.
    #[inline]
    fn get(&mut self, vs: DVec3) -> f64 {
        self.read(vs).map_or(0.0, |v| v.max(0.0) as f64)
    }
}

impl GridRead<'_, Vec3> {
    /// Interpolated colour at voxel-space `vs`, the grid's background outside its window; each
    /// channel ≥ 0.
    #[inline]
    fn get_rgb(&mut self, vs: DVec3, background: Vec3) -> DVec3 {
        self.read(vs).unwrap_or(background).as_dvec3().max(DVec3::ZERO)
    }
}

struct VoxelSampler<'a> {
    space: &'a Space,
    material: &'a Material,
    density: GridRead<'a, f32>,
    emission: Option<GridRead<'a, f32>>,
    color: Option<(GridRead<'a, Vec3>, Vec3)>,
}

impl MediumSampler for VoxelSampler<'_> {
    #[inline]
    fn sample(&mut self, ws_p: DVec3, _time: f64) -> MediumSample {
        let vs = self.space.world_to_voxel(ws_p);
        let mat = self.material;
        let density = self.density.get(vs) * mat.density_multiplier;
        let weight = match &mut self.emission {
            Some(e) => e.get(vs),
            None => density,
        };
        match &mut self.color {
            None => MediumSample::of_material(mat, density, weight),
            Some((c, bg)) => {
                let sigma_s = mat.scattering * c.get_rgb(vs, *bg) * density;
                MediumSample {
                    density,
                    sigma_t: mat.absorption * density + sigma_s,
                    sigma_s,
                    emission: mat.emission * weight,
                }
            }
        }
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

/// Check that a channel grid puts its voxels where the density grid's are (to 1e-6 voxel).
fn same_space<T: crate::value::Value>(name: &'static str, g: &SparseField<T>, density: &SparseField<f32>) -> Result<(), RenderError> {
    if !g.mapping().same_voxels(density.mapping()) {
        return Err(invalid(name, "grid must have the density grid's transform (same voxel space)"));
    }
    Ok(())
}

impl VoxelVolume {
    /// Volume from a density grid, its voxel-to-world affine matrix (continuous voxel coordinates →
    /// world) and a material. The grid may be shared (`Arc`) with other volumes.
    pub fn new(density: impl Into<Arc<SparseField<f32>>>, voxel_to_world: DMat4, material: Material) -> Result<Self, RenderError> {
        let world_to_voxel = affine_inverse(voxel_to_world)?;
        Self::with_space(density.into(), Space::Affine { voxel_to_world, world_to_voxel }, material)
    }

    /// Volume placed by the density grid's own [`Mapping`] followed by the affine `placement`
    /// (world → world; identity for none). Linear mappings (matrix, or a frustum of taper 1) take
    /// the affine path; frustum mappings are sampled through the mapping at every point.
    pub fn from_mapping(density: impl Into<Arc<SparseField<f32>>>, placement: DMat4, material: Material) -> Result<Self, RenderError> {
        let density = density.into();
        let placement_inv = affine_inverse(placement)?;
        let space = match density.mapping() {
            m @ Mapping::Matrix(_) => {
                let v2w = placement * m.voxel_to_world_matrix().ok_or(RenderError::BadTransform)?;
                Space::Affine { voxel_to_world: v2w, world_to_voxel: affine_inverse(v2w)? }
            }
            Mapping::Frustum(f) if f.is_linear() => {
                let v2w = placement * f.voxel_to_world_matrix().ok_or(RenderError::BadTransform)?;
                Space::Affine { voxel_to_world: v2w, world_to_voxel: affine_inverse(v2w)? }
            }
            Mapping::Frustum(f) => {
                let (lo, hi) = if density.data_window().is_empty() { (DVec3::ZERO, DVec3::ONE) } else { density.data_window().cont_bounds() };
                let planes = face_planes(lo, hi, |vs| placement.transform_point3(f.voxel_to_world(vs)));
                if planes.iter().any(|(n, d)| !n.is_finite() || *n == DVec3::ZERO || !d.is_finite()) {
                    return Err(RenderError::BadTransform);
                }
                Space::Frustum(Box::new(FrustumSpace { map: f.clone(), placement, placement_inv, planes }))
            }
        };
        Self::with_space(density, space, material)
    }

    fn with_space(density: Arc<SparseField<f32>>, space: Space, material: Material) -> Result<Self, RenderError> {
        material.validate()?;
        let (fixed, non_finite) = sanitized(&density, "density")?;
        let density = fixed.map_or(density, Arc::new);
        let mut v = VoxelVolume {
            density,
            emission: None,
            color: None,
            velocity: None,
            material,
            space,
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
            occupancy: None,
            frustum_occupancy: None,
            interpolation: Interpolation::Trilinear,
            non_finite,
        };
        v.rebuild();
        Ok(v)
    }

    /// Volume with cubic voxels of `voxel_size` world units and voxel-space origin at world `ws_origin`.
    pub fn with_voxel_size(
        density: impl Into<Arc<SparseField<f32>>>,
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
    /// Non-finite values (NaN, ±Inf) are read by the density's policy ([`NonFinite`]) and counted;
    /// a non-finite background reads as 0.
    pub fn with_emission_grid(mut self, grid: impl Into<Arc<SparseField<f32>>>) -> Self {
        let grid = grid.into();
        let grid = match sanitized(&grid, "emission") {
            Ok((None, _)) => grid,
            Ok((Some(g), c)) => {
                self.non_finite = self.non_finite.merge(c);
                Arc::new(g)
            }
            // A non-finite background: rebuild the grid around a zero background.
            Err(_) => {
                let mut g = grid.empty_like(0.0f32);
                grid.for_each_active(|ijk, v| {
                    g.set(ijk, v);
                });
                let (fixed, c) = sanitized(&g, "emission").unwrap_or((None, NonFinite::default()));
                self.non_finite = self.non_finite.merge(c);
                Arc::new(fixed.unwrap_or(g))
            }
        };
        self.emission = Some(grid);
        self.rebuild();
        self
    }

    /// Non-finite voxel values found in the density and emission grids (read by the policy of
    /// [`NonFinite`]).
    pub fn non_finite(&self) -> NonFinite {
        self.non_finite
    }

    /// Use `grid` (RGB, same voxel space as the density) to tint the scattering: σs = scattering·c·ρ.
    /// Errors when the grid's mapping differs from the density grid's.
    pub fn with_color_grid(mut self, grid: impl Into<Arc<SparseField<Vec3>>>) -> Result<Self, RenderError> {
        let grid = grid.into();
        same_space("color", &grid, &self.density)?;
        self.color = Some(grid);
        Ok(self)
    }

    /// Attach a velocity grid (world units per second, same voxel space as the density), carried
    /// for motion blur; the samples do not read it yet.
    pub fn with_velocity_grid(mut self, grid: impl Into<Arc<SparseField<Vec3>>>) -> Result<Self, RenderError> {
        let grid = grid.into();
        same_space("velocity", &grid, &self.density)?;
        self.velocity = Some(grid);
        Ok(self)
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
    /// The velocity grid, if one is attached.
    pub fn velocity_grid(&self) -> Option<&SparseField<Vec3>> {
        self.velocity.as_deref()
    }
    /// The affine voxel-to-world matrix (continuous voxel space → world), `None` on a frustum.
    pub fn voxel_to_world(&self) -> Option<DMat4> {
        match &self.space {
            Space::Affine { voxel_to_world, .. } => Some(*voxel_to_world),
            Space::Frustum(_) => None,
        }
    }
    /// World point of continuous voxel-space point `vs_p`.
    pub fn voxel_to_world_point(&self, vs_p: DVec3) -> DVec3 {
        self.space.voxel_to_world(vs_p)
    }
    /// Continuous voxel-space point of world point `ws_p`.
    pub fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        self.space.world_to_voxel(ws_p)
    }
    /// True when empty-space skipping has an occupancy grid (false if a background is positive).
    pub fn has_occupancy(&self) -> bool {
        self.occupancy.is_some() || self.frustum_occupancy.is_some()
    }

    /// Shortest world length of one voxel step anywhere in the volume (world units): the smallest
    /// column length of the linear part, or on a frustum the smallest voxel edge at the corners of
    /// its box (the near corners hold the smallest voxels).
    pub fn min_voxel_size(&self) -> f64 {
        match &self.space {
            Space::Affine { voxel_to_world: m, .. } => {
                [m.x_axis.truncate().length(), m.y_axis.truncate().length(), m.z_axis.truncate().length()]
                    .into_iter()
                    .fold(f64::INFINITY, f64::min)
            }
            Space::Frustum(f) => {
                let (map, lin) = (&f.map, glam::DMat3::from_mat4(f.placement));
                let lin_min = [lin.x_axis.length(), lin.y_axis.length(), lin.z_axis.length()].into_iter().fold(f64::INFINITY, f64::min);
                let (lo, hi) = if self.lo.cmpgt(self.hi).any() { (DVec3::ZERO, DVec3::ONE) } else { (self.lo, self.hi) };
                box_corners(lo, hi)
                    .into_iter()
                    .map(|vs| map.voxel_size(map.voxel_to_world(vs)).min_element() * lin_min)
                    .fold(f64::INFINITY, f64::min)
            }
        }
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
            self.frustum_occupancy = None;
            return;
        }
        (self.lo, self.hi) = window.cont_bounds();
        if let Space::Frustum(f) = &mut self.space {
            let (lo, hi) = (self.lo, self.hi);
            let (m, p) = (f.map.clone(), f.placement);
            f.planes = face_planes(lo, hi, |vs| p.transform_point3(m.voxel_to_world(vs)));
            self.occupancy = None;
            let grids: Vec<&SparseField<f32>> = std::iter::once(&*self.density).chain(self.emission.as_deref()).collect();
            self.frustum_occupancy = FrustumOccupancy::build(&grids, window, &f.map, f.placement_inv);
            return;
        }
        let grids: Vec<&SparseField<f32>> = std::iter::once(&*self.density).chain(self.emission.as_deref()).collect();
        // Unallocated blocks read the background: with a positive one nothing is provably empty.
        if grids.iter().any(|g| g.background() > 0.0 || g.background().is_nan()) {
            self.occupancy = None;
            return;
        }
        let log2 = grids.iter().map(|g| g.block_size().log2()).max().unwrap_or(3) as i32;
        let mut occ = Occupancy::new(window, log2);
        for g in grids {
            occ.mark_field(g, |v| match v {
                BlockValues::Uniform(x) => x > 0.0,
                BlockValues::Voxels(xs) => xs.iter().any(|x| *x > 0.0),
            });
        }
        occ.finish();
        self.occupancy = Some(occ);
    }

    /// Voxel-space origin and direction of a world-space ray on an affine space (same parameter t).
    #[inline]
    fn to_voxel(m: &DMat4, ray: &Ray) -> (DVec3, DVec3) {
        (m.transform_point3(ray.origin), m.transform_vector3(ray.dir))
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
        let (t0, t1) = match &self.space {
            Space::Affine { world_to_voxel, .. } => {
                let (o, d) = Self::to_voxel(world_to_voxel, ray);
                slab(o, d, self.lo, self.hi)?
            }
            Space::Frustum(f) => clip_planes(ray, &f.planes)?,
        };
        let (t0, t1) = (t0.max(ray.t_min), t1.min(ray.t_max));
        if t0 < t1 { Some((t0, t1)) } else { None }
    }

    fn occupied_intervals(&self, ray: &Ray, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        match (&self.occupancy, &self.space) {
            (Some(occ), Space::Affine { world_to_voxel, .. }) => {
                let (o, d) = Self::to_voxel(world_to_voxel, ray);
                occ.live_intervals(o, d, t0, t1, out);
            }
            (_, Space::Frustum(_)) if self.frustum_occupancy.is_some() => {
                self.frustum_occupancy.as_ref().expect("checked").live_intervals(ray.origin, ray.dir, t0, t1, out);
            }
            _ => out.push((t0, t1)),
        }
    }

    fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        if self.lo.cmpgt(self.hi).any() {
            return Some((DVec3::ONE, DVec3::ZERO));
        }
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for c in box_corners(self.lo, self.hi) {
            let w = self.space.voxel_to_world(c);
            lo = lo.min(w);
            hi = hi.max(w);
        }
        Some((lo, hi))
    }

    fn voxel_grid(&self) -> Option<(&SparseField<f32>, DMat4)> {
        // Voxelized lighting tints nothing: a colour channel falls back to brute force.
        if self.color.is_some() {
            return None;
        }
        self.voxel_to_world().map(|m| (&*self.density, m))
    }

    fn sampler(&self) -> Box<dyn MediumSampler + '_> {
        Box::new(VoxelSampler {
            space: &self.space,
            material: &self.material,
            density: GridRead::new(&self.density, self.interpolation),
            emission: self.emission.as_ref().map(|e| GridRead::new(e, self.interpolation)),
            color: self.color.as_ref().map(|c| (GridRead::new(c, self.interpolation), c.background())),
        })
    }
}
