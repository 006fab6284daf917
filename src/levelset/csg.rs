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
use crate::field::{Block, DenseBlock};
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

/// CSG of two level-set grids that consumes them; the result is named after `a`.
///
/// When both lie on one uniform grid with 8³ blocks (equal transforms), the result is built
/// from the operands' own blocks ([`csg_in_place`]): bit for bit what [`csg_grids`] gives, with
/// no copy of either operand. Otherwise it is [`csg_grids`].
pub fn csg_grids_owned(
    a: crate::grid::Grid,
    b: crate::grid::Grid,
    op: CsgOp,
) -> Result<crate::grid::Grid, LevelSetError> {
    match same_uniform_grid(&a, &b) {
        Some(grid) => {
            for g in [&a, &b] {
                let f = g.as_float().expect("checked by same_uniform_grid");
                let bad = super::non_finite_count(f) + u64::from(!f.background().is_finite());
                if bad > 0 {
                    return Err(LevelSetError::NonFiniteValues { grid: g.name.clone(), count: bad });
                }
            }
            Ok(in_place_checked(a, b, grid, op))
        }
        None => csg_grids(&a, &b, op),
    }
}

/// [`csg_grids_owned`] for operands that [`check_affine_operand`] has accepted (finite values):
/// skips the second scan for non-finite values.
pub(crate) fn csg_grids_owned_checked(
    a: crate::grid::Grid,
    b: crate::grid::Grid,
    op: CsgOp,
) -> Result<crate::grid::Grid, LevelSetError> {
    match same_uniform_grid(&a, &b) {
        Some(grid) => Ok(in_place_checked(a, b, grid, op)),
        None => csg_grids(&a, &b, op),
    }
}

/// The grid both float operands lie on, when it is one uniform grid and both have 8³ blocks.
fn same_uniform_grid(a: &crate::grid::Grid, b: &crate::grid::Grid) -> Option<LevelSetGrid> {
    let (fa, fb) = (a.as_float()?, b.as_float()?);
    if fa.block_size() != BlockSize::B8 || fb.block_size() != BlockSize::B8 {
        return None;
    }
    let ga = LevelSetGrid::from_mapping(fa.mapping()).ok()?;
    let gb = LevelSetGrid::from_mapping(fb.mapping()).ok()?;
    ga.same_as(&gb).then_some(ga)
}

/// [`csg_in_place`] of two grids' fields (finite values, checked by the caller), named after `a`.
fn in_place_checked(
    a: crate::grid::Grid,
    b: crate::grid::Grid,
    grid: LevelSetGrid,
    op: CsgOp,
) -> crate::grid::Grid {
    let name = a.name;
    let (crate::grid::FieldData::Float(fa), crate::grid::FieldData::Float(fb)) = (a.field, b.field) else {
        unreachable!("checked by same_uniform_grid")
    };
    csg_in_place(fa, fb, grid, op).into_grid(name)
}

/// One block coordinate of the merged operands: each operand's stored block there, if any.
struct Pair {
    bc: IVec3,
    a: Option<Block<f32>>,
    b: Option<Block<f32>>,
}

/// CSG of two level-set fields on one uniform grid `grid` (8³ blocks, finite values), consuming
/// both: every result block reuses the storage of an operand's dense block (the first
/// operand's where both have one; the other block is freed as it is consumed), blocks are
/// combined in parallel, and only blocks where neither operand is dense are allocated. The
/// result equals [`csg`] on the same operands bit for bit (same values, active states, block
/// kinds, chunk tiles, window and mapping). Both fields must lie on `grid` (the caller checks,
/// as [`csg_grids_owned`] does); panics unless both have 8³ blocks.
pub fn csg_in_place(a: SparseField<f32>, b: SparseField<f32>, grid: LevelSetGrid, op: CsgOp) -> LevelSet {
    assert!(a.block_size() == BlockSize::B8 && b.block_size() == BlockSize::B8, "csg_in_place needs 8³ blocks");
    let bg = a.background().min(b.background());
    let interior = -bg;
    let window = a.data_window().union(&b.data_window());
    let (bga, bgb) = (a.background(), b.background());
    // Chunk tiles by chunk coordinate (values only: CSG reads values).
    let tiles = |f: &SparseField<f32>| -> rustc_hash::FxHashMap<IVec3, f32> {
        f.chunk_tiles().map(|(bx, v, _)| (bx.min >> (BLOG2 as i32 + 4), v)).collect()
    };
    let (ta, tb) = (tiles(&a), tiles(&b));
    let mut pairs: Vec<Pair> = Vec::new();
    for t in [&ta, &tb] {
        for &cc in t.keys() {
            let c0 = cc << 4;
            for o in Box3i::new(IVec3::ZERO, IVec3::splat(15)).iter() {
                pairs.push(Pair { bc: c0 + o, a: None, b: None });
            }
        }
    }
    let (ca, ba) = a.into_blocks();
    pairs.extend(ca.into_iter().zip(ba).map(|(bc, blk)| Pair { bc, a: Some(blk), b: None }));
    let (cb, bb) = b.into_blocks();
    pairs.extend(cb.into_iter().zip(bb).map(|(bc, blk)| Pair { bc, a: None, b: Some(blk) }));
    {
        use rayon::slice::ParallelSliceMut;
        pairs.par_sort_unstable_by_key(|p| (p.bc.z, p.bc.y, p.bc.x));
    }
    // Merge the entries of one coordinate (at most one block of each operand).
    let mut merged: Vec<Pair> = Vec::with_capacity(pairs.len());
    for p in pairs {
        match merged.last_mut() {
            Some(m) if m.bc == p.bc => {
                if p.a.is_some() {
                    m.a = p.a;
                }
                if p.b.is_some() {
                    m.b = p.b;
                }
            }
            _ => merged.push(p),
        }
    }
    // The one value an operand reads over a block where it stores no dense block.
    let constant = |blk: &Option<Block<f32>>, tiles: &rustc_hash::FxHashMap<IVec3, f32>, bgf: f32, bc: IVec3| -> Option<f32> {
        match blk {
            Some(Block::Dense(_)) => None,
            Some(Block::Uniform { value, .. }) => Some(*value),
            None => Some(tiles.get(&(bc >> 4)).copied().unwrap_or(bgf)),
        }
    };
    use rayon::prelude::*;
    let results: Vec<(IVec3, Block<f32>)> = merged
        .into_par_iter()
        .filter_map(|p| {
            let (xa, xb) = (constant(&p.a, &ta, bga, p.bc), constant(&p.b, &tb, bgb, p.bc));
            let out = match (p.a, p.b, xa, xb) {
                (Some(Block::Dense(d)), Some(Block::Dense(o)), _, _) => {
                    // The second operand's block is freed once consumed.
                    let o: &[f32; BVOX] = (&o.values[..BVOX]).try_into().expect("a dense 8³ block");
                    combine_block(op, d, |n| o[n], true, bg, interior)
                }
                (Some(Block::Dense(d)), _, _, Some(c)) => combine_block(op, d, |_| c, true, bg, interior),
                (_, Some(Block::Dense(d)), Some(c), _) => combine_block(op, d, |_| c, false, bg, interior),
                (_, _, Some(ca), Some(cb)) => combine_constants(op, ca, cb, bg, interior),
                _ => unreachable!("a dense operand has no constant"),
            };
            out.map(|blk| (p.bc, blk))
        })
        .collect();
    super::finish_field(grid, bg, interior, window, results)
}

/// One block of the result, computed in the storage of one operand's dense block `d` (`d_is_a`:
/// it is the first operand; `other(n)` is the other operand's value at voxel `n`), by the rule
/// of [`csg`]: `None` where every value is at or beyond the background, the uniform inactive
/// interior where every value is at or below it, else values clamped to the band (active
/// strictly inside it), uniform when all voxels agree.
fn combine_block(
    op: CsgOp,
    mut d: DenseBlock<f32>,
    other: impl Fn(usize) -> f32,
    d_is_a: bool,
    bg: f32,
    interior: f32,
) -> Option<Block<f32>> {
    let vals: &mut [f32; BVOX] = (&mut d.values[..BVOX]).try_into().expect("a dense 8³ block");
    // Exactly `csg`'s arithmetic: it combines in f64, but min / max / negation of f32 values are
    // exact, so the f32 result and its comparisons with `bg` / `interior` are the same. One
    // loop per operation and argument order, so that each compiles to straight-line vector code.
    let (all_out, all_in) = match op {
        CsgOp::Union => combine_values(vals, other, |p, q| p.min(q), d_is_a, bg, interior),
        CsgOp::Intersection => combine_values(vals, other, |p, q| p.max(q), d_is_a, bg, interior),
        CsgOp::Difference => combine_values(vals, other, |p, q| p.max(-q), d_is_a, bg, interior),
    };
    if all_out {
        return None;
    }
    if all_in {
        return Some(Block::Uniform { value: interior, active: false });
    }
    for (w, word) in d.active.iter_mut().enumerate().take(BVOX / 64) {
        let mut bits = 0u64;
        for (k, x) in vals[w * 64..(w + 1) * 64].iter_mut().enumerate() {
            let v = *x;
            let inside = v < bg && v > interior;
            bits |= u64::from(inside) << k;
            let clamped = if v < 0.0 { interior } else { bg };
            *x = if inside { v } else { clamped };
        }
        *word = bits;
    }
    match d.as_uniform() {
        Some((v, false)) if v == bg => None,
        Some((value, active)) => Some(Block::Uniform { value, active }),
        None => Some(Block::Dense(d)),
    }
}

/// `vals[n] = f(a, b)` over one block, where `vals` holds `a` (`vals_is_a`) or `b` and
/// `other(n)` the other operand; returns whether every result is at or beyond `bg` and whether
/// every result is at or below `interior`.
#[inline(always)]
fn combine_values(
    vals: &mut [f32; BVOX],
    other: impl Fn(usize) -> f32,
    f: impl Fn(f32, f32) -> f32,
    vals_is_a: bool,
    bg: f32,
    interior: f32,
) -> (bool, bool) {
    let (mut all_out, mut all_in) = (true, true);
    if vals_is_a {
        for (n, x) in vals.iter_mut().enumerate() {
            let v = f(*x, other(n));
            all_out &= v >= bg;
            all_in &= v <= interior;
            *x = v;
        }
    } else {
        for (n, x) in vals.iter_mut().enumerate() {
            let v = f(other(n), *x);
            all_out &= v >= bg;
            all_in &= v <= interior;
            *x = v;
        }
    }
    (all_out, all_in)
}

/// [`combine_block`] where both operands are one value over the block.
fn combine_constants(op: CsgOp, a: f32, b: f32, bg: f32, interior: f32) -> Option<Block<f32>> {
    let v = op.apply(a as f64, b as f64);
    if v >= bg as f64 {
        None
    } else if v <= interior as f64 {
        Some(Block::Uniform { value: interior, active: false })
    } else {
        Some(Block::Uniform { value: v as f32, active: true })
    }
}
