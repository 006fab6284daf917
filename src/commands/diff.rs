//! `nimbus diff`: compare two `.vdb` files grid by grid, missing nothing.
//!
//! Every difference falls into one [`Category`], reported separately: grids present in one file
//! only, value type, class, background, transform, grid metadata, file metadata, topology
//! (active masks), active values, inactive values and non-finite values. Grids are paired by
//! name (all of them, or the ones asked for, which must exist in both files). Values are compared
//! voxel by voxel over every stored block of either grid, so tiles, inactive values and NaNs are
//! seen; a per-voxel difference grid can be written for a viewer.

use super::CommandError;
use crate::field::{Block, SparseField};
use crate::geom::Box3i;
use crate::grid::{FieldData, Grid, GridClass, MetaValue};
use crate::info::lossless;
use crate::levelset::{self, LevelSet, LevelSetGrid};
use crate::mapping::Mapping;
use crate::value::Value;
use crate::vdb;
use glam::{DVec3, IVec3};
use rustc_hash::{FxHashMap, FxHashSet};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A kind of difference; each is reported on its own and can be ignored by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Category {
    /// A grid is in one file only.
    Grids,
    /// The value types differ (values are then not compared).
    Type,
    /// The grid classes differ.
    Class,
    /// The backgrounds differ by more than the tolerance.
    Background,
    /// The transforms differ by more than the transform tolerance (world units).
    Transform,
    /// Grid metadata differs.
    Metadata,
    /// File-level metadata differs.
    FileMetadata,
    /// A voxel is active in one grid only.
    Topology,
    /// Values of voxels active in either grid differ by more than the tolerance.
    Values,
    /// Values of voxels inactive in both differ by more than the tolerance.
    Inactive,
    /// A voxel is NaN or infinite in one grid and not bit-identical in the other.
    Nonfinite,
}

impl Category {
    /// Every category, in report order.
    pub const ALL: [Category; 11] = [
        Category::Grids,
        Category::Type,
        Category::Class,
        Category::Background,
        Category::Transform,
        Category::Metadata,
        Category::FileMetadata,
        Category::Topology,
        Category::Values,
        Category::Inactive,
        Category::Nonfinite,
    ];
    /// The name used on the command line and in JSON (`file-metadata`, …).
    pub fn as_str(self) -> &'static str {
        match self {
            Category::Grids => "grids",
            Category::Type => "type",
            Category::Class => "class",
            Category::Background => "background",
            Category::Transform => "transform",
            Category::Metadata => "metadata",
            Category::FileMetadata => "file-metadata",
            Category::Topology => "topology",
            Category::Values => "values",
            Category::Inactive => "inactive",
            Category::Nonfinite => "nonfinite",
        }
    }
    /// The category of a name, as [`Category::as_str`] spells it.
    pub fn parse(s: &str) -> Option<Category> {
        Category::ALL.into_iter().find(|c| c.as_str() == s)
    }
}

/// What `diff` compares and how strictly.
#[derive(Clone, Debug, Default)]
pub struct DiffOptions {
    /// Grids to compare (each must exist in both files); empty: every grid, paired by name.
    pub grids: Vec<String>,
    /// Largest accepted absolute difference of a value (grid units; vector grids: length).
    pub tolerance: f64,
    /// Largest accepted distance (world units) between where the two transforms put any corner
    /// of the grids' data windows.
    pub transform_tolerance: f64,
    /// Resample B onto A's transform when they differ (uniform level sets only); the transform
    /// difference is then reported but not counted.
    pub resample: bool,
    /// Write a float grid per compared grid (B − A, or |B − A| for vectors; active where the
    /// grids differ) to this `.vdb`.
    pub diff_grid: Option<PathBuf>,
}

/// Statistics of value differences over a set of voxels.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ValueStats {
    /// Voxels compared.
    pub compared: u64,
    /// Largest absolute difference over voxels whose values are both finite (grid units).
    #[serde(serialize_with = "lossless::f64")]
    pub max_abs: f64,
    /// Root-mean-square difference over those voxels.
    #[serde(serialize_with = "lossless::f64")]
    pub rms_abs: f64,
    /// Voxel of the largest difference (OpenVDB index coordinates).
    pub max_at: Option<[i32; 3]>,
    /// Voxels whose difference exceeds the tolerance (non-finite mismatches included).
    pub above_tolerance: u64,
    /// Voxels where either value is NaN or infinite and the two are not bit-identical.
    pub nonfinite_mismatch: u64,
    /// The first such voxel met.
    pub nonfinite_at: Option<[i32; 3]>,
    #[serde(skip)]
    sum2: f64,
    #[serde(skip)]
    finite: u64,
}

impl ValueStats {
    fn add(&mut self, d: Option<f64>, w: u64, at: IVec3, tol: f64) {
        self.compared += w;
        match d {
            None => {
                self.nonfinite_mismatch += w;
                self.above_tolerance += w;
                if self.nonfinite_at.is_none() {
                    self.nonfinite_at = Some(at.to_array());
                }
            }
            Some(d) => {
                self.finite += w;
                self.sum2 += d * d * w as f64;
                if d > self.max_abs || self.max_at.is_none() {
                    self.max_abs = self.max_abs.max(d);
                    self.max_at = Some(at.to_array());
                }
                if d > tol {
                    self.above_tolerance += w;
                }
            }
        }
    }
    fn finish(&mut self) {
        self.rms_abs = if self.finite > 0 { (self.sum2 / self.finite as f64).sqrt() } else { 0.0 };
    }
}

/// Non-finite values stored in one grid (active or inactive voxels, tiles counted per voxel).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct NonFinite {
    /// Voxels holding NaN (vectors: any component).
    pub nan: u64,
    /// Voxels holding ±infinity (and no NaN).
    pub inf: u64,
}

impl NonFinite {
    fn add<T: Value>(&mut self, v: T, w: u64) {
        let c = (0..T::COMPONENTS).map(|k| v.component(k));
        if c.clone().any(f32::is_nan) {
            self.nan += w;
        } else if c.into_iter().any(f32::is_infinite) {
            self.inf += w;
        }
    }
}

/// Comparison of grid B against grid A (both called `name`).
#[derive(Clone, Debug, Serialize)]
pub struct GridDiff {
    /// Name of the grids (in both files).
    pub name: String,
    /// Value types of A and B.
    pub value_type: [String; 2],
    /// Classes of A and B.
    pub class: [String; 2],
    /// Backgrounds of A and B (1 or 3 components; NaN and infinities kept).
    #[serde(serialize_with = "lossless::f64_pair_vec")]
    pub background: [Vec<f64>; 2],
    /// Whether both are level sets (voxel and sign figures apply).
    pub level_set: bool,
    /// Voxel size of A (world units); NaN when A's mapping is not uniform.
    #[serde(serialize_with = "lossless::f64")]
    pub voxel_size: f64,
    /// Largest world distance between where A's and B's transforms put a corner of either data
    /// window.
    #[serde(serialize_with = "lossless::f64")]
    pub transform_distance: f64,
    /// Whether B was resampled onto A's transform before values were compared.
    pub resampled: bool,
    /// Whether values were compared (not when types differ, or transforms differ without
    /// `resample`).
    pub values_compared: bool,
    /// Grid metadata keys that differ (`key` changed, `-key` only in A, `+key` only in B).
    pub metadata: Vec<String>,
    /// Voxels active in A only.
    pub only_in_a: u64,
    /// Voxels active in B only.
    pub only_in_b: u64,
    /// Voxels active in either: values (B's or A's stored value where one is inactive).
    pub active: ValueStats,
    /// `active.max_abs` in voxels (level sets: divided by the voxel size).
    #[serde(serialize_with = "lossless::f64")]
    pub max_abs_voxels: f64,
    /// `active.rms_abs` in voxels.
    #[serde(serialize_with = "lossless::f64")]
    pub rms_abs_voxels: f64,
    /// Active voxels whose values have different signs (level sets only).
    pub sign_disagreements: u64,
    /// Voxels stored inactive in both: their values.
    pub inactive: ValueStats,
    /// Non-finite values of A and B.
    pub nonfinite: [NonFinite; 2],
    /// Categories in which the two grids differ (ignored ones included).
    pub differences: Vec<Category>,
}

/// Result of comparing file B against file A.
#[derive(Clone, Debug, Serialize)]
pub struct DiffReport {
    /// File A as given.
    pub file_a: String,
    /// File B as given.
    pub file_b: String,
    /// The value tolerance used.
    #[serde(serialize_with = "lossless::f64")]
    pub tolerance: f64,
    /// Grids of A missing from B.
    pub grids_only_in_a: Vec<String>,
    /// Grids of B missing from A.
    pub grids_only_in_b: Vec<String>,
    /// Grids present in both whose values nimbus cannot read (types other than float and
    /// vec3s): only their presence and type are compared. (name, value type).
    pub uncompared: Vec<(String, String)>,
    /// File metadata keys that differ (as in [`GridDiff::metadata`]).
    pub file_metadata: Vec<String>,
    /// Per-grid comparisons, in A's order.
    pub grids: Vec<GridDiff>,
    /// Voxels compared over all grids (active in either).
    pub compared: u64,
    /// Largest active-value difference over all grids.
    #[serde(serialize_with = "lossless::f64")]
    pub max_abs: f64,
    /// The same in voxels (level sets).
    #[serde(serialize_with = "lossless::f64")]
    pub max_abs_voxels: f64,
    /// Sum of the grids' sign disagreements.
    pub sign_disagreements: u64,
    /// Sum of voxels active in A only.
    pub only_in_a: u64,
    /// Sum of voxels active in B only.
    pub only_in_b: u64,
    /// Whether any grid was resampled.
    pub resampled: bool,
    /// Every category with a difference (ignored ones included).
    pub differences: Vec<Category>,
    /// Categories the caller asked to ignore.
    pub ignored: Vec<Category>,
}

impl DiffReport {
    /// Categories that differ and are not ignored: the files are "the same" when it is empty.
    pub fn failing(&self) -> Vec<Category> {
        self.differences.iter().copied().filter(|c| !self.ignored.contains(c)).collect()
    }

    /// Human-readable report: one line per category, then per-grid figures.
    pub fn to_text(&self) -> String {
        let mut s = format!("A: {}\nB: {}\n", self.file_a, self.file_b);
        for c in Category::ALL {
            let state = if !self.differences.contains(&c) {
                "same"
            } else if self.ignored.contains(&c) {
                "differs (ignored)"
            } else {
                "DIFFERS"
            };
            let _ = writeln!(s, "{:<14} {state}", c.as_str());
        }
        for n in &self.grids_only_in_a {
            let _ = writeln!(s, "grid {n:?}: only in A");
        }
        for n in &self.grids_only_in_b {
            let _ = writeln!(s, "grid {n:?}: only in B");
        }
        for (n, t) in &self.uncompared {
            let _ = writeln!(s, "grid {n:?} ({t}): present in both, values not compared (nimbus reads float and vec3s)");
        }
        if !self.file_metadata.is_empty() {
            let _ = writeln!(s, "file metadata: {}", self.file_metadata.join(", "));
        }
        for g in &self.grids {
            let _ = writeln!(s, "\ngrid {:?}{}", g.name, if g.resampled { " (B resampled onto A)" } else { "" });
            if g.value_type[0] != g.value_type[1] {
                let _ = writeln!(s, "  value type: {} vs {}", g.value_type[0], g.value_type[1]);
            }
            if g.class[0] != g.class[1] {
                let _ = writeln!(s, "  class: {} vs {}", g.class[0], g.class[1]);
            }
            let _ = writeln!(s, "  background: {:?} vs {:?}", g.background[0], g.background[1]);
            let _ = writeln!(s, "  transform distance: {:.6e} world units", g.transform_distance);
            if !g.metadata.is_empty() {
                let _ = writeln!(s, "  metadata: {}", g.metadata.join(", "));
            }
            if !g.values_compared {
                let _ = writeln!(s, "  values not compared{}", if g.value_type[0] == g.value_type[1] { " (transforms differ; --resample for level sets)" } else { "" });
                continue;
            }
            let a = &g.active;
            let _ = writeln!(s, "  compared voxels: {}", a.compared);
            let _ = writeln!(
                s,
                "  max |A-B|: {:.6e} ({:.6e} voxels){}",
                a.max_abs,
                g.max_abs_voxels,
                a.max_at.map(|p| format!(" at {p:?}")).unwrap_or_default()
            );
            let _ = writeln!(s, "  rms |A-B|: {:.6e} ({:.6e} voxels)", a.rms_abs, g.rms_abs_voxels);
            let _ = writeln!(s, "  above tolerance: {}", a.above_tolerance);
            let _ = writeln!(s, "  active only in A: {}\n  active only in B: {}", g.only_in_a, g.only_in_b);
            if g.level_set {
                let _ = writeln!(s, "  sign disagreements: {}", g.sign_disagreements);
            }
            let i = &g.inactive;
            let _ = writeln!(
                s,
                "  inactive voxels: {} compared, max |A-B| {:.6e}, {} above tolerance",
                i.compared, i.max_abs, i.above_tolerance
            );
            let [na, nb] = g.nonfinite;
            let _ = writeln!(
                s,
                "  NaN: {} in A, {} in B; Inf: {} in A, {} in B; mismatched: {}",
                na.nan,
                nb.nan,
                na.inf,
                nb.inf,
                a.nonfinite_mismatch + i.nonfinite_mismatch
            );
        }
        let f = self.failing();
        if f.is_empty() {
            s.push_str("\nno difference\n");
        } else {
            let names: Vec<&str> = f.iter().map(|c| c.as_str()).collect();
            let _ = writeln!(s, "\ndifferent: {}", names.join(", "));
        }
        s
    }
}

/// Keys that differ between two metadata lists: `key` (changed), `-key` (A only), `+key` (B only).
fn meta_diff(a: &[(String, MetaValue)], b: &[(String, MetaValue)]) -> Vec<String> {
    let same = |x: &MetaValue, y: &MetaValue| match (x, y) {
        // Bit equality, so that NaN equals NaN and -0 differs from 0.
        (MetaValue::Float(p), MetaValue::Float(q)) => p.to_bits() == q.to_bits(),
        (MetaValue::Double(p), MetaValue::Double(q)) => p.to_bits() == q.to_bits(),
        _ => x == y,
    };
    let mut out = Vec::new();
    for (k, v) in a {
        match b.iter().find(|(kb, _)| kb == k) {
            None => out.push(format!("-{k}")),
            Some((_, vb)) if !same(v, vb) => out.push(k.clone()),
            _ => {}
        }
    }
    for (k, _) in b {
        if !a.iter().any(|(ka, _)| ka == k) {
            out.push(format!("+{k}"));
        }
    }
    out
}

/// Largest world distance between where two mappings put the corners of either data window.
fn transform_distance(a: &Mapping, b: &Mapping, wa: Box3i, wb: Box3i) -> f64 {
    let mut d: f64 = 0.0;
    for w in [wa, wb] {
        if w.is_empty() {
            continue;
        }
        let (lo, hi) = w.cont_bounds();
        for p in crate::geom::box_corners(lo, hi) {
            let e = (a.voxel_to_world(p) - b.voxel_to_world(p)).length();
            d = if e.is_nan() { f64::INFINITY } else { d.max(e) };
        }
    }
    if wa.is_empty() && wb.is_empty() {
        let p = DVec3::splat(0.5);
        d = (a.voxel_to_world(p) - b.voxel_to_world(p)).length();
    }
    d
}

/// Distance of two values: `None` when either is non-finite and they are not bit-identical.
fn distance<T: Value>(a: T, b: T) -> Option<f64> {
    if a.bits_eq(b) {
        return Some(0.0);
    }
    let mut s = 0.0f64;
    for k in 0..T::COMPONENTS {
        let (x, y) = (a.component(k), b.component(k));
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let d = x as f64 - y as f64;
        s += d * d;
    }
    Some(s.sqrt())
}

/// Signed difference B − A for the difference grid (vectors: length).
fn signed<T: Value>(a: T, b: T) -> f32 {
    if T::COMPONENTS == 1 {
        b.component(0) - a.component(0)
    } else {
        (0..T::COMPONENTS).map(|k| (b.component(k) - a.component(k)).powi(2)).sum::<f32>().sqrt()
    }
}

/// Voxel-level comparison of two fields on the same voxel space.
struct Walk {
    tol: f64,
    level_set: bool,
    active: ValueStats,
    inactive: ValueStats,
    only_a: u64,
    only_b: u64,
    signs: u64,
    nf: [NonFinite; 2],
    out: Option<SparseField<f32>>,
}

impl Walk {
    /// One voxel pair (or `w` identical ones starting at `at`, covering `bx` when uniform).
    fn pair<T: Value>(&mut self, (va, aa): (T, bool), (vb, ab): (T, bool), w: u64, at: IVec3, bx: Option<Box3i>) {
        self.nf[0].add(va, w);
        self.nf[1].add(vb, w);
        let d = distance(va, vb);
        let differs = d.is_none_or(|d| d > self.tol);
        if aa || ab {
            if aa && !ab {
                self.only_a += w;
            } else if ab && !aa {
                self.only_b += w;
            }
            self.active.add(d, w, at, self.tol);
            if self.level_set && ((va.component(0) < 0.0) != (vb.component(0) < 0.0)) {
                self.signs += w;
            }
        } else {
            self.inactive.add(d, w, at, self.tol);
        }
        if let Some(out) = self.out.as_mut()
            && (differs || aa != ab)
        {
            let v = signed(va, vb);
            match bx {
                Some(bx) => out.fill_box(bx, v, true),
                None => {
                    out.set(at, v);
                }
            }
        }
    }
}

fn compare_fields<T: Value>(fa: &SparseField<T>, fb: &SparseField<T>, walk: &mut Walk) -> Result<(), CommandError> {
    if fa.block_size() != fb.block_size() {
        return Err(CommandError::Incompatible(format!(
            "fields with different block sizes ({} and {})",
            fa.block_size().edge(),
            fb.block_size().edge()
        )));
    }
    let n = fa.block_size().edge().pow(3) as usize;
    let (bga, bgb) = ((fa.background(), false), (fb.background(), false));
    let tiles_b: FxHashMap<IVec3, (T, bool)> = fb.chunk_tiles().map(|(b, v, a)| (b.min, (v, a))).collect();
    let mut done_chunks: FxHashSet<IVec3> = FxHashSet::default();
    let mut done: FxHashSet<IVec3> = FxHashSet::default();
    let log2 = fa.block_size().log2() as i32;
    let block_pair = |bc: IVec3, walk: &mut Walk| {
        let ba = fa.block(bc);
        let bb = fb.block(bc);
        let bx = fa.block_box(bc);
        let uni = |b: &Option<Block<T>>, bg: (T, bool)| match b {
            None => Some(bg),
            Some(Block::Uniform { value, active }) => Some((*value, *active)),
            Some(Block::Dense(_)) => None,
        };
        match (uni(&ba, bga), uni(&bb, bgb)) {
            (Some(a), Some(b)) => walk.pair(a, b, n as u64, bx.min, Some(bx)),
            _ => {
                let get = |b: &Option<Block<T>>, bg: (T, bool), i: usize| match b {
                    None => bg,
                    Some(b) => (b.value(i), b.is_active(i)),
                };
                for i in 0..n {
                    walk.pair(get(&ba, bga, i), get(&bb, bgb, i), 1, fa.block_voxel(bc, i), None);
                }
            }
        }
    };
    // Chunk tiles of A: compared whole against an identical chunk tile of B, else block by block.
    for (cbox, va, aa) in fa.chunk_tiles() {
        done_chunks.insert(cbox.min);
        if let Some(&(vb, ab)) = tiles_b.get(&cbox.min) {
            walk.pair((va, aa), (vb, ab), cbox.volume(), cbox.min, Some(cbox));
        } else {
            for bc in Box3i::new(cbox.min >> log2, cbox.max >> log2).iter() {
                if done.insert(bc) {
                    block_pair(bc, walk);
                }
            }
        }
    }
    for (cbox, _, _) in fb.chunk_tiles() {
        if done_chunks.contains(&cbox.min) {
            continue;
        }
        for bc in Box3i::new(cbox.min >> log2, cbox.max >> log2).iter() {
            if done.insert(bc) {
                block_pair(bc, walk);
            }
        }
    }
    for (bc, _) in fa.blocks().chain(fb.blocks()) {
        if done.insert(bc) {
            block_pair(bc, walk);
        }
    }
    Ok(())
}

/// Compare grid B against grid A (same name or not) on their own: type, class, background,
/// transform, metadata, topology, active and inactive values, non-finite values.
pub fn diff_grids(a: &Grid, b: &Grid) -> Result<GridDiff, CommandError> {
    diff_grid_pair(a, b, &DiffOptions::default(), None)
}

fn diff_grid_pair(a: &Grid, b: &Grid, opts: &DiffOptions, out: Option<&mut Vec<Grid>>) -> Result<GridDiff, CommandError> {
    let mut differences = Vec::new();
    let level_set = a.class == GridClass::LevelSet && b.class == GridClass::LevelSet;
    let ga = LevelSetGrid::from_mapping(a.mapping()).ok();
    let h = ga.map_or(f64::NAN, |g| g.voxel_size);
    let (bga, bgb) = (a.background3(), b.background3());
    let bg_vec = |g: &Grid, v: DVec3| if g.value_type() == "float" { vec![v.x] } else { v.to_array().to_vec() };
    if a.value_type() != b.value_type() {
        differences.push(Category::Type);
    }
    if a.class != b.class {
        differences.push(Category::Class);
    }
    let bg_differs = if a.value_type() == b.value_type() {
        let (x, y) = (bg_vec(a, bga), bg_vec(b, bgb));
        x.iter().zip(&y).any(|(p, q)| {
            let bits = (*p as f32).to_bits() == (*q as f32).to_bits();
            let d = (p - q).abs();
            !bits && (d.is_nan() || d > opts.tolerance)
        })
    } else {
        true
    };
    if bg_differs {
        differences.push(Category::Background);
    }
    let metadata = meta_diff(&a.metadata, &b.metadata);
    if !metadata.is_empty() {
        differences.push(Category::Metadata);
    }
    let window = |g: &Grid| match &g.field {
        FieldData::Float(f) => f.data_window(),
        FieldData::Vec3(f) => f.data_window(),
    };
    let td = transform_distance(a.mapping(), b.mapping(), window(a), window(b));
    let transform_ok = td <= opts.transform_tolerance;
    let mut report = GridDiff {
        name: a.name.clone(),
        value_type: [a.value_type().into(), b.value_type().into()],
        class: [a.class.as_str().into(), b.class.as_str().into()],
        background: [bg_vec(a, bga), bg_vec(b, bgb)],
        level_set,
        voxel_size: h,
        transform_distance: td,
        resampled: false,
        values_compared: false,
        metadata,
        only_in_a: 0,
        only_in_b: 0,
        active: ValueStats::default(),
        max_abs_voxels: f64::NAN,
        rms_abs_voxels: f64::NAN,
        sign_disagreements: 0,
        inactive: ValueStats::default(),
        nonfinite: [NonFinite::default(); 2],
        differences: Vec::new(),
    };
    if !transform_ok && !opts.resample {
        differences.push(Category::Transform);
    }
    if a.value_type() != b.value_type() || (!transform_ok && !opts.resample) {
        report.differences = differences;
        return Ok(report);
    }
    // Resample B onto A when asked and the transforms differ.
    let resampled: Option<SparseField<f32>> = if !transform_ok {
        let (Some(ga), true, Some(_)) = (ga, level_set, b.as_float()) else {
            return Err(CommandError::Incompatible(format!(
                "grids {:?} have different transforms; --resample supports uniform level sets only",
                a.name
            )));
        };
        let lb = LevelSet::from_grid(b).map_err(|error| CommandError::LevelSet { what: format!("grid {:?}", b.name), error })?;
        Some(levelset::resample(&lb, &ga).into_field())
    } else {
        None
    };
    report.resampled = resampled.is_some();
    let union_window = window(a).union(&window(b));
    let mut walk = Walk {
        tol: opts.tolerance,
        level_set,
        active: ValueStats::default(),
        inactive: ValueStats::default(),
        only_a: 0,
        only_b: 0,
        signs: 0,
        nf: [NonFinite::default(); 2],
        out: out.as_ref().map(|_| {
            let mut f = SparseField::new(union_window, union_window, 0.0f32);
            f.set_mapping_exact(a.mapping().clone());
            f
        }),
    };
    match (&a.field, &b.field) {
        (FieldData::Float(fa), FieldData::Float(fb)) => compare_fields(fa, resampled.as_ref().unwrap_or(fb), &mut walk)?,
        (FieldData::Vec3(fa), FieldData::Vec3(fb)) => compare_fields(fa, fb, &mut walk)?,
        _ => unreachable!("value types checked above"),
    }
    walk.active.finish();
    walk.inactive.finish();
    report.values_compared = true;
    report.only_in_a = walk.only_a;
    report.only_in_b = walk.only_b;
    report.sign_disagreements = walk.signs;
    report.max_abs_voxels = walk.active.max_abs / h;
    report.rms_abs_voxels = walk.active.rms_abs / h;
    report.nonfinite = walk.nf;
    if walk.only_a + walk.only_b > 0 {
        differences.push(Category::Topology);
    }
    if walk.active.above_tolerance > walk.active.nonfinite_mismatch {
        differences.push(Category::Values);
    }
    if walk.inactive.above_tolerance > walk.inactive.nonfinite_mismatch {
        differences.push(Category::Inactive);
    }
    if walk.active.nonfinite_mismatch + walk.inactive.nonfinite_mismatch > 0 {
        differences.push(Category::Nonfinite);
    }
    report.active = walk.active;
    report.inactive = walk.inactive;
    if let (Some(out), Some(mut f)) = (out, walk.out) {
        f.shrink_to_fit();
        let mut g = Grid::float(a.name.clone(), GridClass::Unknown, f);
        g.metadata.push(("nimbus_diff".into(), MetaValue::String("B - A where the grids differ (vectors: |B - A|)".into())));
        out.push(g);
    }
    report.differences = differences;
    Ok(report)
}

/// Compare file `b` against file `a`: every grid (paired by name) or `opts.grids`, each of
/// which must exist in both files.
pub fn diff_files(a: &Path, b: &Path, opts: &DiffOptions) -> Result<DiffReport, CommandError> {
    if let Some(out) = &opts.diff_grid {
        super::refuse_same_file(&[a, b], out)?;
    }
    for (i, n) in opts.grids.iter().enumerate() {
        if opts.grids[..i].contains(n) {
            return Err(CommandError::Incompatible(format!("grid {n:?} is asked for more than once")));
        }
    }
    let pick = (!opts.grids.is_empty()).then_some(&opts.grids[..]);
    let fa = vdb::read_file(a, pick)?;
    let fb = vdb::read_file(b, pick)?;
    let (ma, mb) = (vdb::read_file_metadata(a)?, vdb::read_file_metadata(b)?);
    let mut file_metadata = meta_diff(ma.entries(), mb.entries());
    if ma.unlisted() != mb.unlisted() {
        file_metadata.push(format!("{} vs {} entries of other kinds", ma.unlisted(), mb.unlisted()));
    }
    // Unique names, as read_file's `name[N]` convention gives the N-th further grid of a name.
    let unique = |grids: &[(Grid, vdb::GridStats)]| -> Vec<String> {
        let mut seen: FxHashMap<&str, usize> = FxHashMap::default();
        grids
            .iter()
            .map(|(g, _)| {
                let k = seen.entry(g.name.as_str()).or_insert(0);
                *k += 1;
                if *k == 1 { g.name.clone() } else { format!("{}[{}]", g.name, *k - 1) }
            })
            .collect()
    };
    let (ua, ub) = (unique(&fa.grids), unique(&fb.grids));
    let all_a: Vec<String> = ua.iter().cloned().chain(fa.skipped.iter().map(|d| d.name.clone())).collect();
    let all_b: Vec<String> = ub.iter().cloned().chain(fb.skipped.iter().map(|d| d.name.clone())).collect();
    let grids_only_in_a: Vec<String> = all_a.iter().filter(|n| !all_b.contains(n)).cloned().collect();
    let grids_only_in_b: Vec<String> = all_b.iter().filter(|n| !all_a.contains(n)).cloned().collect();
    let mut uncompared = Vec::new();
    let mut grids = Vec::new();
    let mut out_grids: Vec<Grid> = Vec::new();
    let mut differences: FxHashSet<Category> = FxHashSet::default();
    for (i, (ga, _)) in fa.grids.iter().enumerate() {
        let name = &ua[i];
        if let Some(j) = ub.iter().position(|n| n == name) {
            let d = diff_grid_pair(ga, &fb.grids[j].0, opts, opts.diff_grid.as_ref().map(|_| &mut out_grids))?;
            differences.extend(d.differences.iter().copied());
            grids.push(d);
        } else if let Some(s) = fb.skipped.iter().find(|s| &s.name == name) {
            // Same name, a type nimbus does not read in B.
            differences.insert(Category::Type);
            uncompared.push((name.clone(), format!("{} vs {}", ga.value_type(), s.value_type)));
        }
    }
    for s in &fa.skipped {
        if let Some(t) = fb.skipped.iter().find(|t| t.name == s.name) {
            if t.value_type != s.value_type {
                differences.insert(Category::Type);
            }
            uncompared.push((s.name.clone(), if t.value_type == s.value_type { s.value_type.clone() } else { format!("{} vs {}", s.value_type, t.value_type) }));
        } else if ub.contains(&s.name) {
            differences.insert(Category::Type);
            uncompared.push((s.name.clone(), format!("{} vs a float/vec3s grid", s.value_type)));
        }
    }
    if !grids_only_in_a.is_empty() || !grids_only_in_b.is_empty() {
        differences.insert(Category::Grids);
    }
    if !file_metadata.is_empty() {
        differences.insert(Category::FileMetadata);
    }
    if let Some(out) = &opts.diff_grid {
        vdb::write_file(out, &out_grids, vdb::WriteOptions { compression: vdb::Compression::Zip, half: false })?;
    }
    let mut differences: Vec<Category> = differences.into_iter().collect();
    differences.sort();
    let max_of = |f: fn(&GridDiff) -> f64| grids.iter().map(f).filter(|x| !x.is_nan()).fold(0.0, f64::max);
    Ok(DiffReport {
        file_a: a.display().to_string(),
        file_b: b.display().to_string(),
        tolerance: opts.tolerance,
        grids_only_in_a,
        grids_only_in_b,
        uncompared,
        file_metadata,
        compared: grids.iter().map(|g| g.active.compared).sum(),
        max_abs: max_of(|g| g.active.max_abs),
        max_abs_voxels: if grids.iter().any(|g| !g.max_abs_voxels.is_nan()) { max_of(|g| g.max_abs_voxels) } else { f64::NAN },
        sign_disagreements: grids.iter().map(|g| g.sign_disagreements).sum(),
        only_in_a: grids.iter().map(|g| g.only_in_a).sum(),
        only_in_b: grids.iter().map(|g| g.only_in_b).sum(),
        resampled: grids.iter().any(|g| g.resampled),
        grids,
        differences,
        ignored: Vec::new(),
    })
}
