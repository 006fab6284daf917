//! Frustum buffers: camera-shaped voxel buffers for modeling (the course notes' *frustum buffer*).
//!
//! A [`FrustumBuffer`] ties a [`FrustumMapping`] to the render camera: voxel columns are the
//! camera's pixels (times `xy_multiplier` per axis) stretched in depth, `z_slices` slices between
//! a near and a far plane (fitted to the primitives' depth range unless given), distributed
//! uniformly in depth (`uniform`, OpenVDB's layout) or uniformly in 1/depth (`depth`: thinner
//! slices near the camera). The frame is padded by `padding` (pixels or percent of the frame) on
//! every side, so that primitives just outside the frame still cast their shadows into it.
//!
//! Local x, y stay the camera's normalised screen coordinates: voxel `(i, j)` with
//! `0 ≤ i < ⌈W·m⌉` covers the screen, padding voxels have negative indices or indices past the
//! frame. Splatting into a frustum buffer ([`splat_mass_frustum`]) transforms each sub-sample to
//! continuous voxel space and spreads it with the uniform splat's footprint, so the *voxel sums*
//! equal the points' mass; the buffer stores density = mass / (world volume of the voxel, `|det J|`
//! at its centre), so `Σ density · volume` over the voxels is the mass that fell inside the buffer.

use super::ModelError;
use super::points::PointCloud;
use super::splat::{SplatFilter, SplatReport, SplatSettings, splat_mass, transfer_average_vec3};
use crate::camera::Camera;
use crate::field::{Block, DenseBlock, SparseField};
use crate::geom::{Box3i, box_corners, disc_to_cont3};
use crate::mapping::{FrustumMapping, Mapping, ZDistribution};
use glam::{DVec3, IVec3};
use serde::Deserialize;

/// Largest XY multiplier (voxels per pixel along x and y).
pub const MAX_XY_MULTIPLIER: f64 = 64.0;
/// Largest number of Z slices.
pub const MAX_Z_SLICES: u32 = 1 << 20;
/// Largest index extent of a frustum buffer axis (keeps block indices inside i32).
const MAX_AXIS: f64 = (1u64 << 28) as f64;

/// Padding of the frame of a frustum buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FramePadding {
    /// Image pixels on every side.
    Pixels(f64),
    /// Percent of the frame width (x) and height (y) on every side.
    Percent(f64),
}

/// A frustum buffer tied to a render camera; see the module docs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrustumBuffer {
    /// Voxels per image pixel along x and y (> 0, at most [`MAX_XY_MULTIPLIER`]).
    pub xy_multiplier: f64,
    /// Voxel slices between near and far (1 to [`MAX_Z_SLICES`]).
    pub z_slices: u32,
    /// Depth distribution of the slices.
    pub distribution: ZDistribution,
    /// Padding beyond the frame.
    pub padding: FramePadding,
    /// Near plane depth (world units along the view axis, > 0); fitted to the primitives when `None`.
    pub near: Option<f64>,
    /// Far plane depth (> near); fitted to the primitives when `None`.
    pub far: Option<f64>,
}

impl Default for FrustumBuffer {
    /// One voxel per pixel, 256 slices in 1/depth, 5 % padding, near/far fitted.
    fn default() -> Self {
        FrustumBuffer { xy_multiplier: 1.0, z_slices: 256, distribution: ZDistribution::Perspective, padding: FramePadding::Percent(5.0), near: None, far: None }
    }
}

/// `[volume.model.frustum]` as the scene file spells it (`docs/SCENE.md`).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FrustumSpec {
    /// Voxels per pixel along x and y (default 1).
    pub xy_multiplier: Option<f64>,
    /// Slices between near and far (default 256).
    pub z_slices: Option<i64>,
    /// `uniform` (linear in depth, writable to .vdb) or `depth` (linear in 1/depth; default).
    pub distribution: Option<String>,
    /// Padding beyond the frame in image pixels (or `padding_percent`).
    pub padding_pixels: Option<f64>,
    /// Padding beyond the frame in percent of the frame (default 5).
    pub padding_percent: Option<f64>,
    /// Near plane depth, world units (default: fitted to the primitives).
    pub near: Option<f64>,
    /// Far plane depth, world units (default: fitted to the primitives).
    pub far: Option<f64>,
}

fn inv(m: String) -> ModelError {
    ModelError::Invalid(format!("frustum buffer: {m}"))
}

impl FrustumSpec {
    /// The checked buffer.
    pub fn buffer(&self) -> Result<FrustumBuffer, ModelError> {
        let d = FrustumBuffer::default();
        let distribution = match self.distribution.as_deref().map(str::trim) {
            None | Some("depth") => ZDistribution::Perspective,
            Some("uniform") => ZDistribution::Uniform,
            Some(o) => return Err(inv(format!("distribution '{o}': expected uniform or depth"))),
        };
        let padding = match (self.padding_pixels, self.padding_percent) {
            (Some(_), Some(_)) => return Err(inv("give padding_pixels or padding_percent, not both".into())),
            (Some(p), None) => FramePadding::Pixels(p),
            (None, Some(p)) => FramePadding::Percent(p),
            (None, None) => d.padding,
        };
        let z = self.z_slices.unwrap_or(d.z_slices as i64);
        if !(1..=MAX_Z_SLICES as i64).contains(&z) {
            return Err(inv(format!("z_slices {z}: must be 1 to {MAX_Z_SLICES} (e.g. 256)")));
        }
        let b = FrustumBuffer { xy_multiplier: self.xy_multiplier.unwrap_or(d.xy_multiplier), z_slices: z as u32, distribution, padding, near: self.near, far: self.far };
        b.validate()?;
        Ok(b)
    }
}

impl FrustumBuffer {
    /// Check every setting (near/far against each other; against the camera in `mapping`).
    pub fn validate(&self) -> Result<(), ModelError> {
        let m = self.xy_multiplier;
        if !(m > 0.0 && m <= MAX_XY_MULTIPLIER) {
            return Err(inv(format!("xy_multiplier {m}: must be > 0 and ≤ {MAX_XY_MULTIPLIER} (e.g. 1)")));
        }
        if self.z_slices == 0 || self.z_slices > MAX_Z_SLICES {
            return Err(inv(format!("z_slices {}: must be 1 to {MAX_Z_SLICES} (e.g. 256)", self.z_slices)));
        }
        match self.padding {
            FramePadding::Pixels(p) if !(0.0..=1e6).contains(&p) => return Err(inv(format!("padding_pixels {p}: must be 0 to 1e6 (e.g. 16)"))),
            FramePadding::Percent(p) if !(0.0..=1000.0).contains(&p) => return Err(inv(format!("padding_percent {p}: must be 0 to 1000 (e.g. 5)"))),
            _ => {}
        }
        if let Some(n) = self.near
            && !(n > 0.0 && n.is_finite())
        {
            return Err(inv(format!("near {n}: the near plane must lie in front of the camera (a finite depth > 0, e.g. 0.1)")));
        }
        if let Some(f) = self.far
            && !(f > 0.0 && f.is_finite())
        {
            return Err(inv(format!("far {f}: must be a finite depth > 0")));
        }
        if let (Some(n), Some(f)) = (self.near, self.far)
            && !(f > n)
        {
            return Err(inv(format!("far {f} must be beyond near {n}")));
        }
        Ok(())
    }

    /// Padding voxels on each side along x and y for a `res` image.
    fn pad_voxels(&self, res: [u32; 2]) -> IVec3 {
        let n = self.frame_voxels(res);
        let p = match self.padding {
            FramePadding::Pixels(p) => DVec3::new(p * self.xy_multiplier, p * self.xy_multiplier, 0.0),
            FramePadding::Percent(p) => DVec3::new(n.x as f64 * p / 100.0, n.y as f64 * p / 100.0, 0.0),
        };
        p.ceil().as_ivec3()
    }

    /// Voxels covering the frame (without padding): `⌈W·m⌉ × ⌈H·m⌉ × z_slices`.
    fn frame_voxels(&self, res: [u32; 2]) -> IVec3 {
        IVec3::new((res[0] as f64 * self.xy_multiplier).ceil() as i32, (res[1] as f64 * self.xy_multiplier).ceil() as i32, self.z_slices as i32)
    }

    /// The buffer's mapping for `camera` rendering a `res` image, near/far fitted to the world
    /// box `bounds` where not given (never nearer than the camera's near plane). Errors name the
    /// setting: a near plane at or behind the camera, primitives wholly behind it, a far plane
    /// not beyond the near one, a buffer too large to index, a camera/image aspect mismatch.
    pub fn mapping(&self, camera: &Camera, res: [u32; 2], bounds: Option<(DVec3, DVec3)>) -> Result<FrustumMapping, ModelError> {
        self.validate()?;
        if res[0] == 0 || res[1] == 0 {
            return Err(inv(format!("image size {}x{}: must be positive", res[0], res[1])));
        }
        let aspect = res[0] as f64 / res[1] as f64;
        if (camera.aspect() / aspect - 1.0).abs() > 1e-9 {
            return Err(inv(format!("the camera's aspect {} is not the image's {aspect}", camera.aspect())));
        }
        let depths: Option<(f64, f64)> = bounds.filter(|(lo, hi)| lo.is_finite() && hi.is_finite() && lo.cmple(*hi).all()).map(|(lo, hi)| {
            box_corners(lo, hi).iter().map(|c| camera.world_to_screen(*c).z).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(z), b.max(z)))
        });
        let floor = if camera.is_perspective() { camera.near() } else { camera.near().max(f64::MIN_POSITIVE) };
        let near = match (self.near, depths) {
            (Some(n), _) => n,
            (None, Some((a, _))) => a.max(floor),
            (None, None) => floor,
        };
        let far = match (self.far, depths) {
            (Some(f), _) => f,
            (None, Some((_, b))) if b > near => b,
            (None, Some((_, b))) => {
                return Err(inv(format!("the primitives lie at depths up to {b}, not beyond the near plane {near}: they are behind the camera or give near/far")));
            }
            (None, None) => camera.far(),
        };
        if !(far > near) {
            return Err(inv(format!("far {far} must be beyond near {near}")));
        }
        let cam = Camera::new(camera.camera_to_world(), camera.projection(), camera.aspect(), near, far).map_err(|e| inv(e.to_string()))?;
        let n = self.frame_voxels(res);
        let pad = self.pad_voxels(res);
        if (n + 2 * pad).as_dvec3().max_element() > MAX_AXIS || (n.x as f64 * n.y as f64 * n.z as f64) > 1e15 {
            return Err(inv(format!("{}x{}x{} voxels plus {} padding: too large to index; use a smaller xy_multiplier, z_slices or padding", n.x, n.y, n.z, pad.x)));
        }
        let extents = Box3i::new(-pad, n + pad - IVec3::ONE);
        let extents = Box3i::new(IVec3::new(extents.min.x, extents.min.y, 0), IVec3::new(extents.max.x, extents.max.y, n.z - 1));
        FrustumMapping::camera_in_box(&cam, extents, self.distribution, (DVec3::ZERO, n.as_dvec3())).map_err(|e| inv(e.to_string()))
    }
}

/// The index box of the voxels whose centres can lie in the world box `[lo, hi]`, clipped to
/// `map`'s extents (empty when the box misses the buffer). A perspective map sends a convex box
/// wholly in front of the apex to the convex hull of its projected corners, so their voxel-space
/// bounding box is exact; a box reaching the apex plane takes the whole x, y range and the z range
/// of its corners (depth is affine in world space).
pub fn frustum_index_box(map: &FrustumMapping, lo: DVec3, hi: DVec3) -> Box3i {
    let e = map.extents();
    if !(lo.is_finite() && hi.is_finite()) {
        return e;
    }
    let corners = box_corners(lo, hi);
    let proj: Vec<(DVec3, f64)> = corners.iter().map(|c| map.world_to_projective(*c)).collect();
    let (mut a, mut b) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    if proj.iter().all(|(_, s)| *s > 1e-12) {
        for c in &corners {
            let v = map.world_to_voxel(*c);
            a = a.min(v);
            b = b.max(v);
        }
    } else {
        let (zlo, zhi) = (map.vs_box().0.z, map.vs_box().1.z);
        // Conservative: every slice the corners' depth range can reach, all columns.
        let tz: Vec<f64> = corners.iter().map(|c| map.depth_fraction_at(*c)).collect();
        let (t0, t1) = tz.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(x, y), t| (x.min(*t), y.max(*t)));
        let w = |t: f64| zlo + (zhi - zlo) * map.local_z_of_depth_fraction(t.clamp(0.0, 1.0));
        a = DVec3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, if t0 > 1.0 { f64::INFINITY } else { w(t0) });
        b = DVec3::new(f64::INFINITY, f64::INFINITY, if t1 < 0.0 { f64::NEG_INFINITY } else { w(t1) });
    }
    let clamp = |x: f64| x.clamp(-4.0 * MAX_AXIS, 4.0 * MAX_AXIS);
    let ia = DVec3::new(clamp(a.x - 0.5), clamp(a.y - 0.5), clamp(a.z - 0.5)).floor().as_ivec3();
    let ib = DVec3::new(clamp(b.x - 0.5), clamp(b.y - 0.5), clamp(b.z - 0.5)).ceil().as_ivec3();
    let r = Box3i::new(ia.max(e.min), ib.min(e.max));
    if r.min.cmpgt(r.max).any() { Box3i::EMPTY } else { r }
}

/// Copy the uniform-voxel (voxel size 1) field `src` into a field on `map` with the same indices,
/// each voxel multiplied by `scale(ws_p)` at its centre, clipped to `map`'s extents.
fn onto_frustum<T: crate::value::Value>(src: &SparseField<T>, map: &FrustumMapping, zero: T, scale: impl Fn(DVec3, T) -> T) -> SparseField<T> {
    let e = map.extents();
    let mut f = SparseField::new(e, e, zero);
    f.set_mapping_exact(Mapping::Frustum(map.clone()));
    for (bc, b) in src.blocks() {
        let Block::Dense(d) = b else { continue };
        let mut values = vec![zero; 512];
        let mut active = vec![0u64; 8];
        let mut any = false;
        for n in 0..512 {
            if d.active[n / 64] >> (n % 64) & 1 == 0 {
                continue;
            }
            let ijk = (bc << 3) + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32);
            if !e.contains(ijk) {
                continue;
            }
            values[n] = scale(map.voxel_to_world(disc_to_cont3(ijk)), d.values[n]);
            active[n / 64] |= 1 << (n % 64);
            any = true;
        }
        if any {
            f.set_block(bc, Block::Dense(DenseBlock { values: values.into_boxed_slice(), active: active.into_boxed_slice() }));
        }
    }
    f
}

/// The points in `map`'s continuous voxel space (velocities become the voxel-space chord of the
/// smear, `(vs(p + v·dt) − vs(p)) / dt`); points whose path is not wholly in front of the apex,
/// or whose path's voxel box misses the extents (dilated by one voxel), are dropped.
fn to_voxel_space(pc: &PointCloud, map: &FrustumMapping, shutter: f64) -> PointCloud {
    let e = map.extents();
    let (elo, ehi) = (e.min.as_dvec3() - 1.0, e.max.as_dvec3() + 2.0);
    let mut out = PointCloud { p: Vec::new(), v: pc.v.as_ref().map(|_| Vec::new()), density: pc.density.as_ref().map(|_| Vec::new()), pscale: None, cd: pc.cd.as_ref().map(|_| Vec::new()) };
    for i in 0..pc.len() {
        let p = pc.p[i];
        let d = match &pc.v {
            Some(v) if shutter > 0.0 => v[i] * shutter,
            _ => DVec3::ZERO,
        };
        let (a, b) = (map.world_to_projective(p).1, map.world_to_projective(p + d).1);
        if !(a > 1e-12 && b > 1e-12) {
            continue;
        }
        let (va, vb) = (map.world_to_voxel(p), map.world_to_voxel(p + d));
        if !(va.is_finite() && vb.is_finite()) || va.max(vb).cmplt(elo).any() || va.min(vb).cmpgt(ehi).any() {
            continue;
        }
        out.p.push(va);
        if let (Some(o), Some(v)) = (out.v.as_mut(), pc.v.as_ref()) {
            o.push(if shutter > 0.0 { (vb - va) / shutter } else { v[i] });
        }
        if let (Some(o), Some(m)) = (out.density.as_mut(), pc.density.as_ref()) {
            o.push(m[i]);
        }
        if let (Some(o), Some(c)) = (out.cd.as_mut(), pc.cd.as_ref()) {
            o.push(c[i]);
        }
    }
    out
}

/// Splat the points' mass into a frustum buffer on `map` (see the module docs): density per
/// world unit³, `filter` footprint and `shutter_seconds` smear in voxel space.
pub fn splat_mass_frustum(pc: &PointCloud, map: &FrustumMapping, filter: SplatFilter, shutter_seconds: f64, max_memory: u64) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    pc.validate("points").map_err(ModelError::Invalid)?;
    if !(shutter_seconds >= 0.0 && shutter_seconds.is_finite()) {
        return Err(ModelError::Invalid(format!("shutter {shutter_seconds} s: must be finite and ≥ 0")));
    }
    let vs = to_voxel_space(pc, map, shutter_seconds);
    let s = SplatSettings { voxel_size: 1.0, origin: DVec3::ZERO, filter, shutter_seconds, max_memory };
    if vs.is_empty() {
        let e = map.extents();
        let mut f = SparseField::new(e, e, 0.0f32);
        f.set_mapping_exact(Mapping::Frustum(map.clone()));
        return Ok((f, SplatReport { points: 0, samples: 0, domain: Box3i::EMPTY, allocated_blocks: 0, allocated_bytes: 0, leaf_runs: false, in_place: false }));
    }
    let (g, mut report) = splat_mass(&vs, &s)?;
    let f = onto_frustum(&g, map, 0.0f32, |ws, m| (m as f64 / map.voxel_volume(ws)) as f32);
    report.allocated_blocks = f.blocks().count();
    report.allocated_bytes = report.allocated_blocks as u64 * super::modeler::BLOCK_BYTES;
    Ok((f, report))
}

/// OpenVDB-style weighted average of a vector attribute (velocity, colour) into a frustum buffer
/// on `map`: trilinear weights in voxel space, no smear.
pub fn transfer_average_vec3_frustum(pc: &PointCloud, attr: &[DVec3], map: &FrustumMapping, max_memory: u64) -> Result<SparseField<glam::Vec3>, ModelError> {
    if attr.len() != pc.len() {
        return Err(ModelError::Invalid(format!("attribute has {} values for {} points", attr.len(), pc.len())));
    }
    let mut with = pc.clone();
    with.cd = Some(attr.to_vec());
    // The attribute rides along as `cd` through the transform only: a velocity is no colour
    // (negative components), so it leaves the cloud before the transfer validates it.
    let mut vs = to_voxel_space(&with, map, 0.0);
    let attr_vs = vs.cd.take().unwrap_or_default();
    let e = map.extents();
    if vs.is_empty() {
        let mut f = SparseField::new(e, e, glam::Vec3::ZERO);
        f.set_mapping_exact(Mapping::Frustum(map.clone()));
        return Ok(f);
    }
    let s = SplatSettings { voxel_size: 1.0, origin: DVec3::ZERO, filter: SplatFilter::Trilinear, shutter_seconds: 0.0, max_memory };
    let g = transfer_average_vec3(&vs, &attr_vs, &s)?;
    Ok(onto_frustum(&g, map, glam::Vec3::ZERO, |_, v| v))
}

/// The points (world space, all attributes kept) whose smear path reaches `map`'s buffer, by the
/// test [`splat_mass_frustum`] applies: wholly in front of the apex, voxel box within the
/// extents dilated by one voxel.
pub fn points_reaching(pc: &PointCloud, map: &FrustumMapping, shutter: f64) -> PointCloud {
    let e = map.extents();
    let (elo, ehi) = (e.min.as_dvec3() - 1.0, e.max.as_dvec3() + 2.0);
    let keep: Vec<usize> = (0..pc.len())
        .filter(|&i| {
            let p = pc.p[i];
            let d = match &pc.v {
                Some(v) if shutter > 0.0 => v[i] * shutter,
                _ => DVec3::ZERO,
            };
            if !(map.world_to_projective(p).1 > 1e-12 && map.world_to_projective(p + d).1 > 1e-12) {
                return false;
            }
            let (va, vb) = (map.world_to_voxel(p), map.world_to_voxel(p + d));
            va.is_finite() && vb.is_finite() && !va.max(vb).cmplt(elo).any() && !va.min(vb).cmpgt(ehi).any()
        })
        .collect();
    let pick = |a: &Option<Vec<DVec3>>| a.as_ref().map(|v| keep.iter().map(|&i| v[i]).collect());
    PointCloud {
        p: keep.iter().map(|&i| pc.p[i]).collect(),
        v: pick(&pc.v),
        density: pc.density.as_ref().map(|m| keep.iter().map(|&i| m[i]).collect()),
        pscale: pc.pscale.as_ref().map(|m| keep.iter().map(|&i| m[i]).collect()),
        cd: pick(&pc.cd),
    }
}

/// A field of mass per voxel with `map`'s indices (OpenVDB's `FrustumRasterizer` output) as a
/// frustum buffer: density = mass / world volume of the voxel, clipped to `map`'s extents. Dense
/// and uniform blocks are both read (a rasterizer's output has no larger tiles).
pub fn mass_to_density_frustum(src: &SparseField<f32>, map: &FrustumMapping) -> SparseField<f32> {
    let mut dense = SparseField::new(src.extents(), src.data_window(), 0.0f32);
    for (bc, b) in src.blocks() {
        if let Block::Uniform { value, active: true } = b
            && *value != 0.0
        {
            dense.set_block(bc, Block::Dense(DenseBlock { values: vec![*value; 512].into_boxed_slice(), active: vec![u64::MAX; 8].into_boxed_slice() }));
        } else if let Block::Dense(_) = b {
            dense.set_block(bc, b.clone());
        }
    }
    onto_frustum(&dense, map, 0.0f32, |ws, m| (m as f64 / map.voxel_volume(ws)) as f32)
}
