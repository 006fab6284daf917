//! CSG of narrow-band level sets (min / max) and trilinear resampling onto another grid.
//!
//! Operands on the same grid are combined voxel by voxel. Operands on different grids are first
//! resampled (trilinear) onto the **finer** grid (smaller voxel size; the first operand's on a tie),
//! then combined. The result is a valid narrow band: background = the smaller of the two
//! backgrounds, values clamped to ±background, active where |d| < background, interior beyond the
//! band inactive at −background (uniform blocks). As usual for min/max CSG, the result is the exact
//! distance where one operand's surface is nearest, and a distance bound elsewhere (near creases).
//! Operands on any affine mappings (rotated, sheared) go through [`csg_grids`], which samples the
//! one not on the target mapping at the target voxel centres.

use super::{BLOG2, BVOX, BlockSdf, LevelSet, LevelSetError, LevelSetGrid, assemble, block_voxel};
use crate::field::{BlockSize, SparseField};
use crate::geom::Box3i;
use crate::mapping::{Mapping, MatrixMapping};
use glam::{DMat4, DVec3, IVec3};
use rustc_hash::FxHashSet;
use std::borrow::Cow;

/// A boolean operation on level sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CsgOp {
    /// `min(a, b)`: inside either.
    Union,
    /// `max(a, b)`: inside both.
    Intersection,
    /// `max(a, −b)`: inside `a` and outside `b`.
    Difference,
}

impl CsgOp {
    /// Combine two signed distances (world units).
    #[inline]
    pub fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            CsgOp::Union => a.min(b),
            CsgOp::Intersection => a.max(b),
            CsgOp::Difference => a.max(-b),
        }
    }
}

/// `a ∪ b` (see `csg`).
pub fn union(a: &LevelSet, b: &LevelSet) -> LevelSet {
    csg(a, b, CsgOp::Union)
}

/// `a ∩ b` (see `csg`).
pub fn intersection(a: &LevelSet, b: &LevelSet) -> LevelSet {
    csg(a, b, CsgOp::Intersection)
}

/// `a − b` (see `csg`).
pub fn difference(a: &LevelSet, b: &LevelSet) -> LevelSet {
    csg(a, b, CsgOp::Difference)
}

/// Combine two level sets; on different grids both are brought onto the finer grid first.
pub fn csg(a: &LevelSet, b: &LevelSet, op: CsgOp) -> LevelSet {
    let target = if a.grid.same_as(&b.grid) || a.grid.voxel_size <= b.grid.voxel_size {
        a.grid
    } else {
        b.grid
    };
    let (ra, rb) = (on_grid(a, &target), on_grid(b, &target));
    let bg = a.background().min(b.background());
    let window = ra.field.data_window().union(&rb.field.data_window());
    let coords = stored_blocks(&[&ra.field, &rb.field]);
    let whole_blocks = ra.field.block_size() == BlockSize::B8 && rb.field.block_size() == BlockSize::B8;
    assemble(target, bg, -bg, window, &coords, |bc| {
        if whole_blocks {
            // The same values as the accessor reads below, a block at a time.
            let (va, vb) = (ra.field.block_values(bc), rb.field.block_values(bc));
            let at = |v: &Result<&[f32], f32>, n: usize| match v {
                Ok(s) => s[n],
                Err(x) => *x,
            };
            let vals = (0..BVOX).map(|n| op.apply(at(&va, n) as f64, at(&vb, n) as f64)).collect();
            return far_if_uniform(vals, bg, -bg);
        }
        let (mut aa, mut ab) = (ra.field.accessor(), rb.field.accessor());
        let vals: Vec<f64> = (0..BVOX)
            .map(|n| {
                op.apply(
                    aa.value(block_voxel(bc, n)) as f64,
                    ab.value(block_voxel(bc, n)) as f64,
                )
            })
            .collect();
        far_if_uniform(vals, bg, -bg)
    })
}

/// The level set itself when already on `target`, else its resampling.
fn on_grid<'a>(ls: &'a LevelSet, target: &LevelSetGrid) -> Cow<'a, LevelSet> {
    if ls.grid.same_as(target) {
        Cow::Borrowed(ls)
    } else {
        Cow::Owned(resample(ls, target))
    }
}

/// Resample a level set onto `target` by trilinear interpolation at the target voxel centres.
///
/// Keeps the source's background and interior values (world units): samples are clamped into
/// `(interior, background)`, band voxels active. Accurate to the trilinear interpolation error where
/// the source is at least one source voxel inside its band.
pub fn resample(src: &LevelSet, target: &LevelSetGrid) -> LevelSet {
    if src.grid.same_as(target) {
        return src.clone();
    }
    // Target voxels whose centres fall within the source's stored region (plus one source voxel).
    let (clo, chi) = src.field.data_window().cont_bounds();
    let a = target.world_to_voxel(src.grid.voxel_to_world(clo - DVec3::ONE));
    let b = target.world_to_voxel(src.grid.voxel_to_world(chi + DVec3::ONE));
    let (lo, hi) = (a.min(b), a.max(b));
    let vb = Box3i::new(
        (lo - DVec3::splat(0.5)).floor().as_ivec3(),
        (hi - DVec3::splat(0.5)).ceil().as_ivec3(),
    );
    let blocks = Box3i::new(vb.min >> BLOG2 as i32, vb.max >> BLOG2 as i32);
    let window = Box3i::new(
        blocks.min << BLOG2 as i32,
        (blocks.max << BLOG2 as i32) + IVec3::splat(7),
    );
    // Only target blocks that overlap a stored source block can differ from the background.
    let src_blocks = stored_blocks(&[&src.field]);
    let mut touched: FxHashSet<IVec3> = FxHashSet::default();
    for sb in src_blocks {
        let (slo, shi) = src.field.block_box(sb).cont_bounds();
        let p = target.world_to_voxel(src.grid.voxel_to_world(slo - DVec3::ONE));
        let q = target.world_to_voxel(src.grid.voxel_to_world(shi + DVec3::ONE));
        let (p, q) = (p.min(q), p.max(q));
        let tb = Box3i::new(
            (p - DVec3::splat(0.5)).floor().as_ivec3(),
            (q - DVec3::splat(0.5)).ceil().as_ivec3(),
        );
        for bc in Box3i::new(tb.min >> BLOG2 as i32, tb.max >> BLOG2 as i32).iter() {
            touched.insert(bc);
        }
    }
    let mut coords: Vec<IVec3> = touched.into_iter().collect();
    coords.sort_by_key(|c| (c.z, c.y, c.x));
    let (bg, interior) = (src.background(), src.interior);
    assemble(*target, bg, interior, window, &coords, |bc| {
        let mut acc = src.field.accessor();
        let vals: Vec<f64> = (0..BVOX)
            .map(|n| {
                let ws = target.voxel_centre(block_voxel(bc, n));
                acc.trilinear(src.grid.world_to_voxel(ws)) as f64
            })
            .collect();
        far_if_uniform(vals, bg, interior)
    })
}

/// A block whose values are all beyond the band on one side becomes `Far`.
fn far_if_uniform(vals: Vec<f64>, bg: f32, interior: f32) -> BlockSdf {
    let (bg, interior) = (bg as f64, interior as f64);
    if vals.iter().all(|&v| v >= bg) {
        BlockSdf::Far { inside: false }
    } else if vals.iter().all(|&v| v <= interior) {
        BlockSdf::Far { inside: true }
    } else {
        BlockSdf::Values(vals)
    }
}

/// 8³ block coordinates covering every stored block and chunk tile of the fields, sorted z, y, x.
fn stored_blocks(fields: &[&SparseField<f32>]) -> Vec<IVec3> {
    let mut set: FxHashSet<IVec3> = FxHashSet::default();
    let mut add_box = |b: Box3i| {
        for bc in Box3i::new(b.min >> BLOG2 as i32, b.max >> BLOG2 as i32).iter() {
            set.insert(bc);
        }
    };
    for f in fields {
        for (bc, _) in f.blocks() {
            add_box(f.block_box(bc));
        }
        for (bx, _, _) in f.chunk_tiles() {
            add_box(bx);
        }
    }
    let mut v: Vec<IVec3> = set.into_iter().collect();
    v.sort_by_key(|c| (c.z, c.y, c.x));
    v
}

/// Why a grid cannot be a CSG operand on an arbitrary affine mapping: not a float grid, a
/// frustum mapping, or NaN/infinite values.
pub fn check_affine_operand(g: &crate::grid::Grid) -> Result<(), LevelSetError> {
    let f = g.as_float().ok_or_else(|| LevelSetError::NotScalar { grid: g.name.clone() })?;
    if !matches!(f.mapping(), Mapping::Matrix(_)) {
        return Err(LevelSetError::UnsupportedMapping {
            grid: g.name.clone(),
            reason: "frustum mappings are not supported (need an affine transform)".into(),
        });
    }
    let bad = super::non_finite_count(f) + u64::from(!f.background().is_finite());
    if bad > 0 {
        return Err(LevelSetError::NonFiniteValues { grid: g.name.clone(), count: bad });
    }
    Ok(())
}

/// The voxel-to-world matrix of a matrix mapping.
fn v2w(f: &SparseField<f32>) -> DMat4 {
    match f.mapping() {
        Mapping::Matrix(m) => m.voxel_to_world_matrix(),
        Mapping::Frustum(_) => unreachable!("checked by check_affine_operand"),
    }
}

/// Shortest column (voxel edge) of the linear part of `m` (world units).
fn min_edge(m: &DMat4) -> f64 {
    m.x_axis.truncate().length().min(m.y_axis.truncate().length()).min(m.z_axis.truncate().length())
}

/// True when the linear part of `m` is a rotation (or reflection) times a uniform scale.
fn is_similarity(m: &DMat4) -> bool {
    let c = [m.x_axis.truncate(), m.y_axis.truncate(), m.z_axis.truncate()];
    let h2 = c[0].length_squared();
    let tol = 1e-9 * h2;
    (c[1].length_squared() - h2).abs() <= tol
        && (c[2].length_squared() - h2).abs() <= tol
        && c[0].dot(c[1]).abs() <= tol
        && c[0].dot(c[2]).abs() <= tol
        && c[1].dot(c[2]).abs() <= tol
}

/// True when two matrices agree to 1e-12 of their largest entry.
fn same_matrix(a: &DMat4, b: &DMat4) -> bool {
    let (x, y) = (a.to_cols_array(), b.to_cols_array());
    let m = x.iter().chain(y.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    x.iter().zip(y.iter()).all(|(p, q)| (p - q).abs() <= 1e-12 * m)
}

/// CSG of two level-set grids on any affine mappings (rotated, sheared, non-uniform, different
/// from each other); the result is named after `a`.
///
/// Grids with uniform axis-aligned mappings go through [`csg`]. Otherwise the result lies on
/// the mapping of the operand with the finer voxels (shortest voxel edge; `a` on a tie) when
/// that mapping is a rotation times a uniform scale, else on an axis-aligned grid with that
/// operand's shortest voxel edge and origin. An operand on another mapping is sampled by
/// trilinear interpolation at the target voxel centres (world distances need no rescaling).
/// Background = the smaller background; the band is clamped and re-activated as in [`csg`].
pub fn csg_grids(
    a: &crate::grid::Grid,
    b: &crate::grid::Grid,
    op: CsgOp,
) -> Result<crate::grid::Grid, LevelSetError> {
    match (LevelSet::from_grid(a), LevelSet::from_grid(b)) {
        (Ok(la), Ok(lb)) => return Ok(csg(&la, &lb, op).into_grid(a.name.clone())),
        (Err(e), _) | (_, Err(e)) if !matches!(e, LevelSetError::UnsupportedMapping { .. }) => {
            return Err(e);
        }
        _ => {}
    }
    check_affine_operand(a)?;
    check_affine_operand(b)?;
    let (fa, fb) = (a.as_float().unwrap(), b.as_float().unwrap());
    let (ma, mb) = (v2w(fa), v2w(fb));
    let src = if min_edge(&ma) <= min_edge(&mb) { ma } else { mb };
    let h = min_edge(&src);
    let target = if is_similarity(&src) {
        src
    } else {
        DMat4::from_translation(src.w_axis.truncate()) * DMat4::from_scale(DVec3::splat(h))
    };
    let to_target = target.inverse();
    let bg = fa.background().min(fb.background());
    // Target blocks that can differ from the background: those covering a stored block or tile
    // of either operand (its box grown by one source voxel for the trilinear stencil).
    let mut touched: FxHashSet<IVec3> = FxHashSet::default();
    for (f, m) in [(fa, ma), (fb, mb)] {
        let to_t = to_target * m;
        let mut add = |b: Box3i| {
            let (lo, hi) = b.cont_bounds();
            let (lo, hi) = (lo - DVec3::ONE, hi + DVec3::ONE);
            let mut tlo = DVec3::splat(f64::INFINITY);
            let mut thi = DVec3::splat(f64::NEG_INFINITY);
            for k in 0..8 {
                let c = DVec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                let t = to_t.transform_point3(c);
                tlo = tlo.min(t);
                thi = thi.max(t);
            }
            let vb = Box3i::new(
                (tlo - DVec3::splat(0.5)).floor().as_ivec3(),
                (thi - DVec3::splat(0.5)).ceil().as_ivec3(),
            );
            for bc in Box3i::new(vb.min >> BLOG2 as i32, vb.max >> BLOG2 as i32).iter() {
                touched.insert(bc);
            }
        };
        for (bc, _) in f.blocks() {
            add(f.block_box(bc));
        }
        for (bx, _, _) in f.chunk_tiles() {
            add(bx);
        }
    }
    let mut coords: Vec<IVec3> = touched.into_iter().collect();
    coords.sort_by_key(|c| (c.z, c.y, c.x));
    let window = coords.iter().fold(Box3i::EMPTY, |w, &bc| {
        w.union(&Box3i::new(bc << BLOG2 as i32, (bc << BLOG2 as i32) + IVec3::splat(7)))
    });
    let blocks = u64::try_from(coords.len()).unwrap_or(u64::MAX);
    if blocks > super::MAX_BLOCKS {
        return Err(LevelSetError::TooLarge(blocks));
    }
    // Per operand: None when it already lies on the target voxels, else target → its voxels.
    let sampler = |m: &DMat4| (!same_matrix(m, &target)).then(|| m.inverse() * target);
    let (sa, sb) = (sampler(&ma), sampler(&mb));
    let dummy = LevelSetGrid { voxel_size: h, ws_origin: DVec3::ZERO };
    let mut ls = assemble(dummy, bg, -bg, window, &coords, |bc| {
        let (mut aa, mut ab) = (fa.accessor(), fb.accessor());
        let vals: Vec<f64> = (0..BVOX)
            .map(|n| {
                let ijk = block_voxel(bc, n);
                let c = ijk.as_dvec3() + DVec3::splat(0.5);
                let va = match &sa {
                    None => aa.value(ijk),
                    Some(t) => aa.trilinear(t.transform_point3(c)),
                };
                let vb = match &sb {
                    None => ab.value(ijk),
                    Some(t) => ab.trilinear(t.transform_point3(c)),
                };
                op.apply(va as f64, vb as f64)
            })
            .collect();
        far_if_uniform(vals, bg, -bg)
    });
    let mapping = MatrixMapping::from_voxel_to_world(target, window).map_err(|e| {
        LevelSetError::InvalidParams(format!("the result's transform is unusable: {e}"))
    })?;
    ls.field.set_mapping(Mapping::Matrix(mapping));
    Ok(crate::grid::Grid::float(a.name.clone(), crate::grid::GridClass::LevelSet, ls.field))
}
