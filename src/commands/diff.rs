//! `nimbus diff`: voxel-by-voxel comparison of two float grids.

use super::{CommandError, pick_grid};
use crate::field::SparseField;
use crate::grid::{Grid, GridClass};
use crate::levelset::{self, LevelSet, LevelSetGrid};
use std::path::Path;

/// Result of comparing grid B against grid A over the union of their active voxels.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DiffReport {
    /// Name of grid A.
    pub grid_a: String,
    /// Name of grid B.
    pub grid_b: String,
    /// Whether both are level sets (voxel and sign figures apply).
    pub level_set: bool,
    /// Voxel size of A (world units); NaN when A's mapping is not uniform.
    pub voxel_size: f64,
    /// Whether B was resampled onto A's transform first.
    pub resampled: bool,
    /// Voxels compared: the union of A's and B's active voxels.
    pub compared: u64,
    /// Largest absolute difference (world units, i.e. the grids' value units).
    pub max_abs: f64,
    /// Root-mean-square absolute difference (world units).
    pub rms_abs: f64,
    /// `max_abs` in voxels (divided by the voxel size).
    pub max_abs_voxels: f64,
    /// `rms_abs` in voxels.
    pub rms_abs_voxels: f64,
    /// Voxel of the largest difference (OpenVDB index coordinates), if any was compared.
    pub max_at: Option<[i32; 3]>,
    /// Voxels whose values have different signs (level sets only; 0 otherwise).
    pub sign_disagreements: u64,
    /// Voxels active in A only.
    pub only_in_a: u64,
    /// Voxels active in B only.
    pub only_in_b: u64,
}

impl DiffReport {
    /// Whether the largest absolute difference (world units) is within `tolerance`.
    pub fn within(&self, tolerance: f64) -> bool {
        self.max_abs <= tolerance
    }
    /// Human-readable multi-line summary.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "A: {:?}  B: {:?}{}\ncompared voxels: {}\nmax |A-B|: {:.6e} ({:.6e} voxels){}\nrms |A-B|: {:.6e} ({:.6e} voxels)\nactive only in A: {}\nactive only in B: {}\n",
            self.grid_a,
            self.grid_b,
            if self.resampled {
                " (B resampled onto A)"
            } else {
                ""
            },
            self.compared,
            self.max_abs,
            self.max_abs_voxels,
            self.max_at
                .map(|p| format!(" at {p:?}"))
                .unwrap_or_default(),
            self.rms_abs,
            self.rms_abs_voxels,
            self.only_in_a,
            self.only_in_b,
        );
        if self.level_set {
            s.push_str(&format!(
                "sign disagreements: {}\n",
                self.sign_disagreements
            ));
        }
        s
    }
}

/// Compare B against A: B is resampled (trilinear, native) onto A's transform when they differ
/// (level sets only). Values are compared over the union of active voxels; where a voxel is
/// inactive in one grid its stored (background/interior) value is used.
pub fn diff_grids(a: &Grid, b: &Grid) -> Result<DiffReport, CommandError> {
    let (Some(fa), Some(fb)) = (a.as_float(), b.as_float()) else {
        return Err(CommandError::Incompatible(format!(
            "grids {:?} and {:?} must both be float grids",
            a.name, b.name
        )));
    };
    let level_set = a.class == GridClass::LevelSet && b.class == GridClass::LevelSet;
    let ga = LevelSetGrid::from_mapping(a.mapping()).ok();
    let gb = LevelSetGrid::from_mapping(b.mapping()).ok();
    let same = match (ga, gb) {
        (Some(x), Some(y)) => x.same_as(&y),
        _ => a.mapping().voxel_to_world_matrix() == b.mapping().voxel_to_world_matrix(),
    };
    let resampled_b: Option<SparseField<f32>> = if same {
        None
    } else {
        let (Some(ga), true) = (ga, level_set) else {
            return Err(CommandError::Incompatible(format!(
                "grids {:?} and {:?} have different transforms; resampling is supported for \
                 uniform level sets only",
                a.name, b.name
            )));
        };
        let lb = LevelSet::from_grid(b).map_err(|source| CommandError::LevelSet {
            what: format!("grid {:?}", b.name),
            source,
        })?;
        Some(levelset::resample(&lb, &ga).into_field())
    };
    let fb = resampled_b.as_ref().unwrap_or(fb);
    let h = ga.map_or(f64::NAN, |g| g.voxel_size);
    let (mut n, mut sum2, mut max, mut max_at) = (0u64, 0.0f64, 0.0f64, None);
    let (mut signs, mut only_a, mut only_b) = (0u64, 0u64, 0u64);
    let mut visit = |ijk: glam::IVec3, va: f32, vb: f32| {
        let d = (va as f64 - vb as f64).abs();
        n += 1;
        sum2 += d * d;
        if d > max || max_at.is_none() {
            max = max.max(d);
            max_at = Some(ijk.to_array());
        }
        if level_set && ((va < 0.0) != (vb < 0.0)) {
            signs += 1;
        }
    };
    let mut acc_b = fb.accessor();
    fa.for_each_active(|ijk, va| {
        if !fb.is_active(ijk) {
            only_a += 1;
        }
        visit(ijk, va, acc_b.value(ijk));
    });
    let mut acc_a = fa.accessor();
    fb.for_each_active(|ijk, vb| {
        if !fa.is_active(ijk) {
            only_b += 1;
            visit(ijk, acc_a.value(ijk), vb);
        }
    });
    let rms = if n > 0 { (sum2 / n as f64).sqrt() } else { 0.0 };
    Ok(DiffReport {
        grid_a: a.name.clone(),
        grid_b: b.name.clone(),
        level_set,
        voxel_size: h,
        resampled: resampled_b.is_some(),
        compared: n,
        max_abs: max,
        rms_abs: rms,
        max_abs_voxels: max / h,
        rms_abs_voxels: rms / h,
        max_at,
        sign_disagreements: signs,
        only_in_a: only_a,
        only_in_b: only_b,
    })
}

/// Compare grid `grid` (or the first level set / float grid) of file `b` against that of `a`.
pub fn diff_files(a: &Path, b: &Path, grid: Option<&str>) -> Result<DiffReport, CommandError> {
    let ga = pick_grid(a, grid)?;
    let gb = pick_grid(b, grid)?;
    diff_grids(&ga, &gb)
}
