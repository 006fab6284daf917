//! CSG of narrow-band level sets (min / max) and trilinear resampling onto another grid.
//!
//! Operands on the same grid are combined voxel by voxel. Operands on different grids are first
//! resampled (trilinear) onto the **finer** grid (smaller voxel size; the first operand's on a tie),
//! then combined. The result is a valid narrow band: background = the smaller of the two
//! backgrounds, values clamped to ±background, active where |d| < background, interior beyond the
//! band inactive at −background (uniform blocks). As usual for min/max CSG, the result is the exact
//! distance where one operand's surface is nearest, and a distance bound elsewhere (near creases).

use super::{BLOG2, BVOX, BlockSdf, LevelSet, LevelSetGrid, assemble, block_voxel};
use crate::field::SparseField;
use crate::geom::Box3i;
use glam::{DVec3, IVec3};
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
    assemble(target, bg, -bg, window, &coords, |bc| {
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
