//! Participating media: materials, the `Medium` interface the integrator marches, and
//! `VoxelVolume`, a sparse density grid with optional channels, placed in the world by its
//! `Mapping` (affine or camera frustum) and an optional affine placement on top.
//!
//! A medium answers, at a world point and a time, with RGB extinction σt, scattering σs and emitted
//! radiance ([`MediumSample`]), so colour, albedo and emission may vary in space.

use super::column::{ColumnFrustum, ColumnSampler};
use super::error::{RenderError, invalid};
use super::motion::MotionKeys;
use super::occupancy::{BlockValues, FrustumOccupancy, Occupancy, slab_inv};
use super::phase::PhaseFunction;
use super::rays::Ray;
use super::surface_band::PaddedBand;
use crate::field::{Interpolation, Outside, SparseAccessor, SparseField};
use crate::geom::box_corners;
use crate::mapping::{FrustumMapping, Mapping};
use glam::{DMat3, DMat4, DVec3, DVec4, Vec3};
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
    /// Start the samples of camera ray `ray`, read next by [`MediumSampler::sample_along`];
    /// `column_walk` allows a per-ray fast path (`render::column`). Default: nothing.
    fn begin_ray(&mut self, ray: &Ray, column_walk: bool) {
        let _ = (ray, column_walk);
    }
    /// [`MediumSampler::sample`] at parameter `t` (world units) of the ray given to the last
    /// `begin_ray`, `ws_p` being its point there. Default: `sample(ws_p, time)`.
    #[inline]
    fn sample_along(&mut self, t: f64, ws_p: DVec3, time: f64) -> MediumSample {
        let _ = t;
        self.sample(ws_p, time)
    }
    /// Start the samples of shadow ray `ray`, read next by [`MediumSampler::sigma_t_shadow`]
    /// (camera rays keep theirs: the two interleave). Default: nothing.
    fn begin_shadow(&mut self, ray: &Ray) {
        let _ = ray;
    }
    /// Extinction σt (RGB, 1/world unit) at parameter `t` (world units) of the shadow ray given to
    /// the last `begin_shadow` (the same `ray`), zero where the density is not positive.
    /// Default: from `sample` at the ray's point.
    #[inline]
    fn sigma_t_shadow(&mut self, ray: &Ray, t: f64) -> DVec3 {
        let s = self.sample(ray.at(t), ray.time);
        if s.density > 0.0 { s.sigma_t } else { DVec3::ZERO }
    }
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
    /// Lazily visit, in increasing order, intervals whose union is what
    /// [`Medium::occupied_intervals`] appends (they may touch; the caller merges), stopping as soon
    /// as `f` returns false. `Some(false)` if `f` stopped the walk, `Some(true)` if it ran to the
    /// end, `None` if this medium has no lazy walk (the caller uses `occupied_intervals`).
    fn walk_occupied(&self, ray: &Ray, t0: f64, t1: f64, f: &mut dyn FnMut(f64, f64) -> bool) -> Option<bool> {
        let _ = (ray, t0, t1, f);
        None
    }
    /// This medium as a [`VoxelVolume`], if it is one (the fog fast path looks for them).
    fn voxel_volume(&self) -> Option<&VoxelVolume> {
        None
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
    /// [`Medium::voxel_grid`] with the placement at time `time` (frames) for moving media;
    /// default: the static one.
    fn voxel_grid_at(&self, time: f64) -> Option<(&SparseField<f32>, DMat4)> {
        let _ = time;
        self.voxel_grid()
    }
}

/// Where a velocity grid's vectors sit in their voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VelocityLayout {
    /// All three components at the voxel centre (OpenVDB's default class).
    CellCentred,
    /// OpenVDB/Houdini staggered (MAC) layout: component a of voxel `ijk` sits at the centre of
    /// the voxel's lower face along axis a (grid class `staggered`).
    Staggered,
}

/// Deformation blur of a volume by its velocity grid.
///
/// At time `t` (frames) every channel is read at `p − v(p)·(t − t₀)/fps` (in the grid's own world
/// space, before the volume's placement), with `v(p)` the velocity interpolated trilinearly at the
/// sample point itself (not advected) and `t₀ = 0` the frame the grids describe. Times outside
/// `shutter` are clamped into it, so the dilated bounds and occupancy stay exact for every time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deformation {
    /// Layout of the velocity vectors.
    pub layout: VelocityLayout,
    /// Frame rate, frames per second (velocities are world units per second).
    pub fps: f64,
    /// Times `[open, close]` (frames) the samples are taken in.
    pub shutter: [f64; 2],
}

/// A volume's deformation blur, ready to sample.
#[derive(Clone, Debug)]
struct Deform {
    grid: Arc<SparseField<Vec3>>,
    layout: VelocityLayout,
    /// Grid-world vector → continuous voxel-space vector.
    to_vs: DMat3,
    /// Seconds per frame.
    spf: f64,
    shutter: [f64; 2],
    /// Largest displacement over the shutter, voxels per axis.
    reach: DVec3,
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

/// Largest absolute value per component over every stored value of a vector grid (blocks, chunk
/// tiles and the background: trilinear reads never leave their range), or an error naming the
/// count of non-finite values (a NaN velocity has no meaningful displacement).
fn max_abs_vec3(f: &SparseField<Vec3>) -> Result<DVec3, RenderError> {
    use crate::field::Block;
    use rayon::prelude::*;
    let bvox = f.block_size().voxels() as u64;
    let fold = |(m, bad): (DVec3, u64), v: &Vec3, n: u64| if v.is_finite() { (m.max(v.abs().as_dvec3()), bad) } else { (m, bad + n) };
    let (mut m, mut bad) = f
        .par_blocks()
        .map(|(_, b)| match b {
            Block::Uniform { value, .. } => fold((DVec3::ZERO, 0), value, bvox),
            Block::Dense(d) => d.values.iter().fold((DVec3::ZERO, 0), |a, v| fold(a, v, 1)),
        })
        .reduce(|| (DVec3::ZERO, 0), |a, b| (a.0.max(b.0), a.1 + b.1));
    for (b, v, _) in f.chunk_tiles() {
        (m, bad) = fold((m, bad), &v, b.volume());
    }
    (m, bad) = fold((m, bad), &f.background(), 1);
    if bad > 0 {
        return Err(invalid(
            "velocity",
            format!("the velocity grid holds {bad} non-finite value(s) (NaN or ±Inf): deformation blur needs finite velocities (fix or zero them)"),
        ));
    }
    Ok(m)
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
    // Always inlined: it is on every sample's path (a call per sample was 5 % of a fog render).
    #[inline(always)]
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
/// The grids are sampled as OpenVDB's samplers do (`tools::BoxSampler` for trilinear): a read at
/// voxel-space `p` interpolates the stored values around it (active or not), and voxels outside the
/// data window read the grid's background. So a constant box of density `d` is `d` up to half a
/// voxel inside its faces and falls linearly to the background over the voxel that straddles
/// each face, exactly like vdb_render's; an axis-aligned ray through it sees the same optical
/// depth as through a sharp box, because the ramp integrates to the half voxel it replaces. The
/// medium occupies the data windows (`[min, max+1]`, voxel `i` centred at `i + 0.5`) grown by
/// [`support_margin`] (where a read still reaches a voxel inside: half a voxel, none for nearest), and is zero outside: a non-zero
/// background does not fill space beyond it. Negative values read as zero.
///
/// Empty-space skipping uses the grids' blocks on affine mappings and on frustum mappings (there
/// in the frustum's projective voxel space, where rays are straight: `render::occupancy`).
pub struct VoxelVolume {
    density: Arc<SparseField<f32>>,
    emission: Option<Arc<SparseField<f32>>>,
    color: Option<Arc<SparseField<Vec3>>>,
    velocity: Option<Arc<SparseField<Vec3>>>,
    deform: Option<Deform>,
    motion: Option<MotionKeys>,
    /// Voxel-to-world matrix of the grid's own world (velocities' space) before any placement:
    /// the mapping's, or the matrix given to [`VoxelVolume::new`]; `None` on a tapered frustum.
    native: Option<DMat4>,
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
    /// The density padded block by block for trilinear reads without a neighbour case or a hash
    /// lookup ([`PaddedBand`]), built on the first `sampler()` call; `None` inside when it would
    /// exceed [`PADDED_DENSITY_BYTES`] beyond the field's own memory.
    padded: std::sync::OnceLock<Option<PaddedBand>>,
}

/// Bytes the padded density copy may take beyond the field's own memory (about 1.4× a dense
/// field for 8³ blocks); above it reads go through the field's accessor (same values).
const PADDED_DENSITY_BYTES: usize = 64 << 20;

/// How far (voxels) beyond its data window a grid's reads still reach a voxel inside it: a
/// trilinear read uses the voxels whose centres are within one voxel, and a monotonic cubic read lies
/// within the range of those same 8 voxels, so half a voxel past the window's faces every read is
/// the background; a nearest read is the background as soon as it leaves the window.
pub fn support_margin(interp: Interpolation) -> f64 {
    match interp {
        Interpolation::Nearest => 0.0,
        _ => 0.5,
    }
}

/// Window-restricted sampler of one grid.
struct GridRead<'a, T: crate::value::Value> {
    acc: SparseAccessor<'a, T>,
    interp: Interpolation,
    lo: DVec3,
    hi: DVec3,
    /// Trilinear reads of a scalar grid through its padded copy (the accessor's values bit for bit).
    padded: Option<&'a PaddedBand>,
}

impl<'a, T: crate::value::Value> GridRead<'a, T> {
    fn new(f: &'a SparseField<T>, interp: Interpolation) -> Self {
        let (lo, hi) = f.data_window().cont_bounds();
        let m = support_margin(interp);
        let (lo, hi) = if f.data_window().is_empty() { (DVec3::ONE, DVec3::ZERO) } else { (lo - m, hi + m) };
        GridRead { acc: f.accessor(), interp, lo, hi, padded: None }
    }
    /// Interpolated value at voxel-space `vs` (voxels outside the data window read the
    /// background, as OpenVDB's samplers read it), `None` beyond the window's support margin.
    #[inline(always)]
    fn read(&mut self, vs: DVec3) -> Option<T> {
        if vs.cmplt(self.lo).any() || vs.cmpgt(self.hi).any() {
            return None;
        }
        Some(match self.interp {
            Interpolation::Trilinear => self.acc.trilinear(vs),
            Interpolation::MonotonicCubic => self.acc.monotonic_cubic(vs),
            i => self.acc.sample(vs, i, Outside::Background),
        })
    }
}

impl<'a> GridRead<'a, f32> {
    /// The same reader taking trilinear reads from `padded` (a padded copy of its field covering
    /// every lower corner its window lets through).
    fn with_padded(mut self, padded: Option<&'a PaddedBand>) -> Self {
        if self.interp == Interpolation::Trilinear {
            self.padded = padded;
        }
        self
    }

    /// Interpolated value at voxel-space `vs`, zero outside the window, ≥ 0.
    #[inline(always)]
    fn get(&mut self, vs: DVec3) -> f64 {
        if let Some(p) = self.padded
            && vs.cmpge(self.lo).all()
            && vs.cmple(self.hi).all()
            && let Some(v) = p.trilinear(vs)
        {
            return scalar_sample(Some(v));
        }
        scalar_sample(self.read(vs))
    }
}

/// A scalar channel's sample as the integrator uses it: 0 outside the support, negative values
/// clamped to 0.
#[inline(always)]
pub(crate) fn scalar_sample(v: Option<f32>) -> f64 {
    v.map_or(0.0, |v| v.max(0.0) as f64)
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
    /// Object motion and the inverse placement of the last time asked for (rays keep one time).
    motion: Option<(&'a MotionKeys, f64, DMat4)>,
    deform: Option<(GridRead<'a, Vec3>, &'a Deform)>,
    /// Camera rays through a frustum's apex read voxel columns (`render::column`).
    column: Option<ColumnSampler<'a>>,
    /// True when a ray can be stepped in voxel space: an affine space, no motion, no deformation.
    affine: bool,
    /// The current camera ray and shadow ray in continuous voxel space (origin, direction per
    /// world unit of the ray parameter), when `affine`: a sample at `t` reads `o + t·d`.
    vs_camera: Option<(DVec3, DVec3)>,
    vs_shadow: Option<(DVec3, DVec3)>,
    /// A second reader of the density for shadow rays, whose samples interleave with the camera
    /// ray's: each keeps its own cached blocks.
    shadow_density: GridRead<'a, f32>,
}

impl VoxelSampler<'_> {
    /// Continuous voxel-space point whose (undeformed) values the medium shows at `ws_p`, `time`.
    #[inline]
    fn source_point(&mut self, ws_p: DVec3, time: f64) -> DVec3 {
        let mut vs = match &mut self.motion {
            None => self.space.world_to_voxel(ws_p),
            Some((keys, t, inv)) => {
                if t.to_bits() != time.to_bits() {
                    *t = time;
                    *inv = keys.matrix_at(time).inverse();
                }
                self.space.world_to_voxel(inv.transform_point3(ws_p))
            }
        };
        if let Some((vel, d)) = &mut self.deform {
            let dt = time.clamp(d.shutter[0], d.shutter[1]) * d.spf;
            if dt != 0.0 {
                let bg = d.grid.background();
                let v = match d.layout {
                    VelocityLayout::CellCentred => vel.read(vs).unwrap_or(bg),
                    VelocityLayout::Staggered => Vec3::new(
                        vel.read(vs + DVec3::new(0.5, 0.0, 0.0)).unwrap_or(bg).x,
                        vel.read(vs + DVec3::new(0.0, 0.5, 0.0)).unwrap_or(bg).y,
                        vel.read(vs + DVec3::new(0.0, 0.0, 0.5)).unwrap_or(bg).z,
                    ),
                };
                vs -= d.to_vs * (v.as_dvec3() * dt);
            }
        }
        vs
    }
}

impl VoxelSampler<'_> {
    /// `ray` in continuous voxel space (origin, direction), when rays can be stepped there.
    #[inline]
    fn voxel_ray(&self, ray: &Ray) -> Option<(DVec3, DVec3)> {
        match self.space {
            Space::Affine { world_to_voxel, .. } if self.affine => Some(VoxelVolume::to_voxel(world_to_voxel, ray)),
            _ => None,
        }
    }

    /// The medium's sample at continuous voxel-space point `vs` (already through motion and
    /// deformation).
    #[inline(always)]
    fn sample_vs(&mut self, vs: DVec3) -> MediumSample {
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

impl MediumSampler for VoxelSampler<'_> {
    fn begin_ray(&mut self, ray: &Ray, column_walk: bool) {
        if let Some(c) = &mut self.column {
            c.begin_ray(ray, column_walk);
        }
        self.vs_camera = self.voxel_ray(ray);
    }

    #[inline]
    fn sample_along(&mut self, t: f64, ws_p: DVec3, time: f64) -> MediumSample {
        if let Some(c) = &mut self.column
            && let Some(s) = c.sample(t)
        {
            return s;
        }
        match self.vs_camera {
            // Stepped in voxel space: no matrix per sample (positions move in the last bits).
            Some((o, d)) => self.sample_vs(o + d * t),
            None => self.sample(ws_p, time),
        }
    }

    #[inline]
    fn sample(&mut self, ws_p: DVec3, time: f64) -> MediumSample {
        let vs = if self.motion.is_none() && self.deform.is_none() { self.space.world_to_voxel(ws_p) } else { self.source_point(ws_p, time) };
        self.sample_vs(vs)
    }

    fn begin_shadow(&mut self, ray: &Ray) {
        self.vs_shadow = self.voxel_ray(ray);
    }

    #[inline]
    fn sigma_t_shadow(&mut self, ray: &Ray, t: f64) -> DVec3 {
        let Some((o, d)) = self.vs_shadow else {
            let s = self.sample(ray.at(t), ray.time);
            return if s.density > 0.0 { s.sigma_t } else { DVec3::ZERO };
        };
        let vs = o + d * t;
        if self.color.is_some() {
            let s = self.sample_vs(vs);
            return if s.density > 0.0 { s.sigma_t } else { DVec3::ZERO };
        }
        // Density only, through the shadow rays' own accessor (so the camera ray's cached block
        // survives its shadow rays): σt = extinction·ρ as `MediumSample::of_material` forms it.
        let density = self.shadow_density.get(vs) * self.material.density_multiplier;
        if density > 0.0 { self.material.extinction() * density } else { DVec3::ZERO }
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
        let mut v = Self::with_space(density.into(), Space::Affine { voxel_to_world, world_to_voxel }, material)?;
        v.native = Some(voxel_to_world);
        Ok(v)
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
        let native = density.mapping().voxel_to_world_matrix();
        let mut v = Self::with_space(density, space, material)?;
        v.native = native;
        Ok(v)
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
            deform: None,
            motion: None,
            native: None,
            material,
            space,
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
            occupancy: None,
            frustum_occupancy: None,
            interpolation: Interpolation::Trilinear,
            non_finite,
            padded: std::sync::OnceLock::new(),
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

    /// Attach a velocity grid (world units per second, same voxel space as the density) without
    /// deforming anything (an instantaneous shutter); see [`VoxelVolume::with_deformation`].
    pub fn with_velocity_grid(mut self, grid: impl Into<Arc<SparseField<Vec3>>>) -> Result<Self, RenderError> {
        let grid = grid.into();
        same_space("velocity", &grid, &self.density)?;
        self.velocity = Some(grid);
        Ok(self)
    }

    /// Deformation blur by velocity grid `grid` (world units per second of the grid's own world
    /// space — its mapping's, or the matrix given to [`VoxelVolume::new`] — same voxel space as
    /// the density): see [`Deformation`]. The bounds and the
    /// empty-space occupancy grow by the largest displacement over the shutter, so skipping stays
    /// exact. Errors: another voxel space, non-finite velocities, a bad frame rate or shutter, or
    /// a non-linear frustum mapping.
    pub fn with_deformation(mut self, grid: impl Into<Arc<SparseField<Vec3>>>, d: Deformation) -> Result<Self, RenderError> {
        let grid = grid.into();
        same_space("velocity", &grid, &self.density)?;
        if !(d.fps > 0.0 && d.fps.is_finite() && d.fps <= 1e9) {
            return Err(invalid("fps", format!("{} frames per second must be positive, finite and at most 1e9 (e.g. 24)", d.fps)));
        }
        let [open, close] = d.shutter;
        if !(open.is_finite() && close.is_finite() && close >= open) {
            return Err(invalid("shutter", format!("[{open}, {close}] must be finite with close ≥ open")));
        }
        let m = self.native.ok_or_else(|| {
            invalid("velocity", "deformation blur needs a linear density transform (not a tapered frustum)")
        })?;
        let to_vs = DMat3::from_mat4(m).inverse();
        let vmax = max_abs_vec3(&grid)?;
        let abs = DMat3::from_cols(to_vs.x_axis.abs(), to_vs.y_axis.abs(), to_vs.z_axis.abs());
        let spf = 1.0 / d.fps;
        let reach = abs * vmax * (open.abs().max(close.abs()) * spf);
        if !reach.is_finite() || reach.max_element() > 1e9 {
            return Err(invalid(
                "velocity",
                format!("velocities up to {vmax} world units per second move the density {reach} voxels over the shutter: more than 1e9 voxels (check units and fps)"),
            ));
        }
        self.deform = Some(Deform { grid: grid.clone(), layout: d.layout, to_vs, spf, shutter: d.shutter, reach });
        self.velocity = Some(grid);
        self.rebuild();
        Ok(self)
    }

    /// Object motion: the volume's placement (applied after the grid's own mapping, replacing the
    /// `placement` it was built with) follows `keys` over time.
    pub fn with_motion(mut self, keys: MotionKeys) -> Self {
        self.motion = Some(keys);
        self
    }

    /// The object motion, if any.
    pub fn motion(&self) -> Option<&MotionKeys> {
        self.motion.as_ref()
    }

    /// Largest displacement of the deformation blur over the shutter (voxels per axis; zero
    /// without one).
    pub fn deformation_reach(&self) -> DVec3 {
        self.deform.as_ref().map_or(DVec3::ZERO, |d| d.reach)
    }

    /// The ray in the volume's unmoved frame (same parameter t) at the ray's time.
    #[inline]
    fn local_ray(&self, ray: &Ray) -> Ray {
        match &self.motion {
            None => *ray,
            Some(k) => {
                let inv = k.matrix_at(ray.time).inverse();
                Ray { origin: inv.transform_point3(ray.origin), dir: inv.transform_vector3(ray.dir), ..*ray }
            }
        }
    }

    /// Sample the grids with `interp` (default trilinear). Empty-space skipping stays exact for
    /// every choice: each reads within the range of the 8 voxels nearest the point.
    pub fn with_interpolation(mut self, interp: Interpolation) -> Self {
        self.interpolation = interp;
        self.rebuild();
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
        let (lo, hi) = window.cont_bounds();
        let m = support_margin(self.interpolation);
        let reach = self.deformation_reach();
        (self.lo, self.hi) = (lo - m - reach, hi + m + reach);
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
        // Deformation reads the grids up to `reach` voxels away: the domain grows to hold the
        // dilated cells.
        let grow = if reach == DVec3::ZERO { 0 } else { reach.max_element().ceil() as i64 + 1 };
        let fits = |c: i32, d: i64| (i32::MIN as i64 / 2..=i32::MAX as i64 / 2).contains(&(c as i64 + d));
        if !(fits(window.min.min_element(), -grow) && fits(window.max.max_element(), grow)) {
            // Beyond the index range the cells cannot hold the reach: march everything (exact).
            self.occupancy = None;
            return;
        }
        let grow = grow as i32;
        // One cell more on every side, so the cells holding the support margin exist (they are
        // dead but for the half voxel facing live cells).
        let mut occ = Occupancy::with_border(window.dilate(grow), log2, 1);
        for g in grids {
            occ.mark_field(g, |v| match v {
                BlockValues::Uniform(x) => x > 0.0,
                BlockValues::Voxels(xs) => xs.iter().any(|x| *x > 0.0),
            });
        }
        occ.dilate(reach);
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
    slab_inv(o, d, d.recip(), lo, hi)
}

/// Parameter interval of the voxel-space ray `o + t·d` (`inv` = `1/d` per axis) inside the box
/// `[lo, hi]`, clipped to `[t_min, t_max]`; `None` when empty. What [`Medium::clip`] gives on an
/// affine volume, bit for bit.
#[inline]
pub(crate) fn clip_voxel_box(o: DVec3, d: DVec3, inv: DVec3, lo: DVec3, hi: DVec3, t_min: f64, t_max: f64) -> Option<(f64, f64)> {
    if lo.cmpgt(hi).any() {
        return None;
    }
    let (t0, t1) = slab_inv(o, d, inv, lo, hi)?;
    let (t0, t1) = (t0.max(t_min), t1.min(t_max));
    if t0 < t1 { Some((t0, t1)) } else { None }
}

/// What the fog fast path (`render::fog_fast`) reads of a static affine volume with one trilinear
/// density grid through its padded copy, a grey material and an occupancy grid: the same reads,
/// bit for bit, as the volume's [`MediumSampler`].
pub(crate) struct FogVoxels<'a> {
    /// World → continuous voxel space.
    pub(crate) world_to_voxel: DMat4,
    /// Continuous voxel-space bounds (what [`Medium::clip`] clips to).
    pub(crate) lo: DVec3,
    pub(crate) hi: DVec3,
    /// The empty-space cells.
    pub(crate) occupancy: &'a Occupancy,
    /// The material (grey extinction and scattering).
    pub(crate) material: &'a Material,
    camera: GridRead<'a, f32>,
    shadow: GridRead<'a, f32>,
}

impl FogVoxels<'_> {
    /// Density ρ (× multiplier, ≥ 0) at voxel-space `vs_p` for a camera ray, as the sampler reads it.
    #[inline(always)]
    pub(crate) fn camera_density(&mut self, vs_p: DVec3) -> f64 {
        self.camera.get(vs_p) * self.material.density_multiplier
    }
    /// [`FogVoxels::camera_density`] through the shadow rays' own reader.
    #[inline(always)]
    pub(crate) fn shadow_density(&mut self, vs_p: DVec3) -> f64 {
        self.shadow.get(vs_p) * self.material.density_multiplier
    }
}

impl VoxelVolume {
    /// The fog fast path's reader of this volume, or `None` when the volume needs the general
    /// path (a frustum, motion, deformation, emission or colour grid, other than trilinear
    /// reads, no padded copy or occupancy, a holdout, a non-grey extinction or scattering).
    pub(crate) fn fog_voxels(&self) -> Option<FogVoxels<'_>> {
        let Space::Affine { world_to_voxel, .. } = &self.space else { return None };
        let m = &self.material;
        let grey = |v: DVec3| v.x.to_bits() == v.y.to_bits() && v.y.to_bits() == v.z.to_bits();
        if self.motion.is_some() || self.deform.is_some() || self.color.is_some() || self.emission.is_some() || m.holdout {
            return None;
        }
        if !(grey(m.extinction()) && grey(m.scattering)) {
            return None;
        }
        let occupancy = self.occupancy.as_ref()?;
        let padded = Some(self.padded_density()?);
        Some(FogVoxels {
            world_to_voxel: *world_to_voxel,
            lo: self.lo,
            hi: self.hi,
            occupancy,
            material: m,
            camera: GridRead::new(&self.density, self.interpolation).with_padded(padded),
            shadow: GridRead::new(&self.density, self.interpolation).with_padded(padded),
        })
    }
}

impl Medium for VoxelVolume {
    fn material(&self) -> &Material {
        &self.material
    }

    fn clip(&self, ray: &Ray) -> Option<(f64, f64)> {
        if self.lo.cmpgt(self.hi).any() {
            return None;
        }
        let local = self.local_ray(ray);
        let ray = &local;
        let (t0, t1) = match &self.space {
            Space::Affine { world_to_voxel, .. } => {
                let (o, d) = Self::to_voxel(world_to_voxel, ray);
                return clip_voxel_box(o, d, d.recip(), self.lo, self.hi, ray.t_min, ray.t_max);
            }
            Space::Frustum(f) => clip_planes(ray, &f.planes)?,
        };
        let (t0, t1) = (t0.max(ray.t_min), t1.min(ray.t_max));
        if t0 < t1 { Some((t0, t1)) } else { None }
    }

    fn voxel_volume(&self) -> Option<&VoxelVolume> {
        Some(self)
    }

    fn occupied_intervals(&self, ray: &Ray, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        let local = self.local_ray(ray);
        let ray = &local;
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

    fn walk_occupied(&self, ray: &Ray, t0: f64, t1: f64, f: &mut dyn FnMut(f64, f64) -> bool) -> Option<bool> {
        let local = self.local_ray(ray);
        match (&self.occupancy, &self.space) {
            (Some(occ), Space::Affine { world_to_voxel, .. }) => {
                let (o, d) = Self::to_voxel(world_to_voxel, &local);
                Some(occ.walk(o, d, t0, t1).all(|(a, b)| f(a, b)))
            }
            _ => None,
        }
    }

    fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        if self.lo.cmpgt(self.hi).any() {
            return Some((DVec3::ONE, DVec3::ZERO));
        }
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        let corners = box_corners(self.lo, self.hi).map(|c| self.space.voxel_to_world(c));
        let Some(k) = &self.motion else {
            for w in corners {
                lo = lo.min(w);
                hi = hi.max(w);
            }
            return Some((lo, hi));
        };
        // The swept box: the corners at 32 times per key segment, padded by the largest move of a
        // corner between consecutive times (the path between them stays within that of either).
        let (first, last) = (k.keys()[0].0, k.keys()[k.keys().len() - 1].0);
        let mut pad = 0.0f64;
        let mut prev: Option<[DVec3; 8]> = None;
        for t in k.sweep_times(first, last, 32) {
            let m = k.matrix_at(t);
            let cs = corners.map(|c| m.transform_point3(c));
            for (i, w) in cs.iter().enumerate() {
                lo = lo.min(*w);
                hi = hi.max(*w);
                if let Some(p) = &prev {
                    pad = pad.max((*w - p[i]).length());
                }
            }
            prev = Some(cs);
        }
        Some((lo - DVec3::splat(pad), hi + DVec3::splat(pad)))
    }

    fn voxel_grid(&self) -> Option<(&SparseField<f32>, DMat4)> {
        self.voxel_grid_at(0.0)
    }

    fn voxel_grid_at(&self, time: f64) -> Option<(&SparseField<f32>, DMat4)> {
        // Voxelized lighting tints nothing: a colour channel falls back to brute force.
        if self.color.is_some() {
            return None;
        }
        let placed = |m: DMat4| match &self.motion {
            None => m,
            Some(k) => k.matrix_at(time) * m,
        };
        self.voxel_to_world().map(|m| (&*self.density, placed(m)))
    }

    fn sampler(&self) -> Box<dyn MediumSampler + '_> {
        let padded = self.padded_density();
        Box::new(VoxelSampler {
            space: &self.space,
            material: &self.material,
            density: GridRead::new(&self.density, self.interpolation).with_padded(padded),
            emission: self.emission.as_ref().map(|e| GridRead::new(e, self.interpolation)),
            color: self.color.as_ref().map(|c| (GridRead::new(c, self.interpolation), c.background())),
            motion: self.motion.as_ref().map(|k| (k, f64::NAN, DMat4::IDENTITY)),
            deform: self.deform.as_ref().map(|d| (GridRead::new(&d.grid, Interpolation::Trilinear), d)),
            column: self.column_sampler(),
            affine: matches!(self.space, Space::Affine { .. }) && self.motion.is_none() && self.deform.is_none(),
            vs_camera: None,
            vs_shadow: None,
            shadow_density: GridRead::new(&self.density, self.interpolation).with_padded(padded),
        })
    }
}

impl VoxelVolume {
    /// The padded density copy trilinear reads use (built once, on first use), or `None` when the
    /// volume is not read trilinearly or the copy would be too large.
    fn padded_density(&self) -> Option<&PaddedBand> {
        if self.interpolation != Interpolation::Trilinear {
            return None;
        }
        self.padded
            .get_or_init(|| {
                // Every read the window lets through (half a voxel beyond it) has its lower corner
                // within one voxel of the window.
                let cover = self.density.data_window().dilate(1);
                PaddedBand::new(&self.density, cover, 0.0, self.density.memory_bytes() + PADDED_DENSITY_BYTES)
            })
            .as_ref()
    }

    /// The column-walk reader of a static, undeformed frustum volume without a colour grid,
    /// read trilinearly or nearest (`render::column`); `None` otherwise.
    fn column_sampler(&self) -> Option<ColumnSampler<'_>> {
        let Space::Frustum(f) = &self.space else { return None };
        if self.motion.is_some() || self.deform.is_some() || self.color.is_some() {
            return None;
        }
        let frustum = ColumnFrustum::new(&f.map, f.placement, f.placement_inv)?;
        ColumnSampler::new(frustum, &self.material, &self.density, self.emission.as_deref(), self.interpolation, support_margin(self.interpolation))
    }

    /// True when camera ray `ray` takes the column walk (`render::column`): the volume is a
    /// static frustum buffer read trilinearly or nearest, without a colour grid, and the ray
    /// starts at the frustum's apex (a primary ray of its own camera, without depth of field).
    pub fn column_walk_applies(&self, ray: &Ray) -> bool {
        self.column_sampler().is_some_and(|c| c.applies(ray))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Box3i;
    use crate::render::rng::test_uniform as next;
    use glam::IVec3;

    /// Density reads through the padded copy give the accessor's trilinear value bit for bit
    /// (clamped at 0, zero beyond the window's half-voxel margin) on every block kind: dense,
    /// uniform, a chunk tile, absent, negative values and `f32::MAX` (what +Inf is read as).
    #[test]
    fn padded_density_reads_equal_the_accessor_bit_for_bit() {
        let window = Box3i::new(IVec3::new(-20, -9, -5), IVec3::new(262, 131, 130));
        let mut f = SparseField::new(window, window, 0.0f32);
        let mut s = 11u64;
        // A whole chunk (16³ blocks: a chunk tile), uniform blocks and dense ones beside them.
        f.fill_box(Box3i::new(IVec3::new(128, 0, 0), IVec3::new(255, 127, 127)), 0.7, true);
        f.fill_box(Box3i::new(IVec3::new(-16, -8, -4), IVec3::new(-9, -1, 3)), 1.25, true);
        f.fill_box(Box3i::new(IVec3::new(40, 8, 8), IVec3::new(63, 23, 15)), 2.5, true);
        assert!(f.chunk_tiles().count() > 0);
        for _ in 0..40_000 {
            let ijk = IVec3::new(-20 + (next(&mut s) * 150.0) as i32, -9 + (next(&mut s) * 60.0) as i32, -5 + (next(&mut s) * 40.0) as i32);
            let v = match (next(&mut s) * 10.0) as u32 {
                0 => -0.5,
                1 => f32::MAX,
                _ => (next(&mut s) * 3.0) as f32,
            };
            f.set(ijk, v);
        }
        let vol = VoxelVolume::new(f.clone(), DMat4::IDENTITY, Material::default()).unwrap();
        assert!(vol.padded_density().is_some(), "the padded copy is used on a small grid");
        let mut smp = vol.sampler();
        let mut acc = f.accessor();
        let (lo, hi) = window.cont_bounds();
        let (lo_r, hi_r) = (lo - 0.5, hi + 0.5);
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..300_000 {
            let mut p = DVec3::ZERO;
            for a in 0..3 {
                p[a] = lo[a] - 2.0 + next(&mut s) * (hi[a] - lo[a] + 4.0);
                // Half the coordinates within half a voxel of a block face: the lower corner of
                // the read is then the block's last voxel and its stencil straddles two blocks.
                if next(&mut s) < 0.5 {
                    p[a] = 8.0 * (p[a] / 8.0).floor() + next(&mut s) - 0.5;
                }
            }
            let want = if p.cmpge(lo_r).all() && p.cmple(hi_r).all() {
                inside += 1;
                acc.trilinear(p).max(0.0) as f64
            } else {
                outside += 1;
                0.0
            };
            let got = smp.sample(p, 0.0).density;
            assert_eq!(got.to_bits(), want.to_bits(), "at {p}: {got} vs {want}");
        }
        assert!(inside > 200_000 && outside > 1000, "{inside} {outside}");
    }
}
