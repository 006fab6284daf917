//! `nimbus diff` misses nothing: every kind of difference is reported in its own category and
//! makes the command exit 1 (unless ignored); a missing grid asked for by name is an error.

mod common;

use common::{nimbus, s, stderr};
use glam::{DMat4, DVec3, IVec3, Vec3};
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::grid::{Grid, GridClass, MetaValue};
use nimbus::mapping::{Mapping, MatrixMapping};
use nimbus::vdb::{self, FileMetadata, WriteOptions};
use std::path::{Path, PathBuf};

/// A fog grid: a ramp of active voxels in [0, 7]³, an inactive non-background voxel, and an
/// active uniform 8³ block at [8, 15]³ (written as an OpenVDB tile).
fn base_field() -> SparseField<f32> {
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(15));
    let mut f = SparseField::new(dw, dw, 0.0f32);
    for p in Box3i::new(IVec3::ZERO, IVec3::splat(7)).iter() {
        f.set(p, 0.1 + (p.x + 2 * p.y + 3 * p.z) as f32 * 0.01);
    }
    f.set_value_only(IVec3::new(3, 3, 3), 0.5);
    f.set_active(IVec3::new(3, 3, 3), false);
    f.fill_box(Box3i::new(IVec3::splat(8), IVec3::splat(15)), 2.0, true);
    f.set_mapping_exact(Mapping::Matrix(MatrixMapping::from_voxel_to_world(DMat4::from_scale(DVec3::splat(0.5)), dw).unwrap()));
    f
}

fn grid(f: SparseField<f32>) -> Grid {
    let mut g = Grid::float("density", GridClass::FogVolume, f);
    g.metadata.push(("units".into(), MetaValue::String("kg/m3".into())));
    g
}

fn write(dir: &Path, name: &str, grids: &[Grid]) -> PathBuf {
    let p = dir.join(name);
    vdb::write_file(&p, grids, WriteOptions::default()).unwrap();
    p
}

fn diff(a: &Path, b: &Path, extra: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let mut args = vec!["diff", s(a), s(b), "--json"];
    args.extend_from_slice(extra);
    let o = nimbus(&args);
    let v = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.code(), v, stderr(&o))
}

fn differences(r: &serde_json::Value) -> Vec<String> {
    r["differences"].as_array().unwrap().iter().map(|c| c.as_str().unwrap().to_string()).collect()
}

/// `b` differs from `a` in exactly `cats`, and the command exits 1.
fn assert_differs(a: &Path, b: &Path, cats: &[&str]) -> serde_json::Value {
    let (code, r, err) = diff(a, b, &[]);
    assert_eq!(code, Some(1), "{}: {err}\n{r}", b.display());
    assert_eq!(differences(&r), cats, "{}", b.display());
    r
}

#[test]
fn identical_files_are_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.vdb", &[grid(base_field())]);
    let b = write(dir.path(), "b.vdb", &[grid(base_field())]);
    let (code, r, err) = diff(&a, &b, &[]);
    assert_eq!(code, Some(0), "{err}\n{r}");
    assert!(differences(&r).is_empty());
    let g = &r["grids"][0];
    assert_eq!(g["active"]["compared"].as_u64(), Some(511 + 512), "the leaf's and the tile's");
    assert_eq!(g["inactive"]["compared"].as_u64(), Some(1), "the one stored inactive voxel");
    let o = nimbus(&["diff", s(&a), s(&b)]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("no difference"));
}

#[test]
fn every_kind_of_voxel_difference_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.vdb", &[grid(base_field())]);

    // A NaN voxel: not "max |A-B| 0".
    let mut f = base_field();
    f.set(IVec3::new(1, 2, 3), f32::NAN);
    let r = assert_differs(&a, &write(dir.path(), "nan.vdb", &[grid(f)]), &["nonfinite"]);
    assert_eq!(r["grids"][0]["nonfinite"][1]["nan"].as_u64(), Some(1));
    assert_eq!(r["grids"][0]["active"]["nonfinite_mismatch"].as_u64(), Some(1));
    assert_eq!(r["grids"][0]["active"]["nonfinite_at"], serde_json::json!([1, 2, 3]));

    // An infinite voxel.
    let mut f = base_field();
    f.set(IVec3::new(1, 2, 3), f32::INFINITY);
    let r = assert_differs(&a, &write(dir.path(), "inf.vdb", &[grid(f)]), &["nonfinite"]);
    assert_eq!(r["grids"][0]["nonfinite"][1]["inf"].as_u64(), Some(1));

    // A voxel deactivated (value kept).
    let mut f = base_field();
    f.set_active(IVec3::new(2, 2, 2), false);
    let r = assert_differs(&a, &write(dir.path(), "off.vdb", &[grid(f)]), &["topology"]);
    assert_eq!(r["grids"][0]["only_in_a"].as_u64(), Some(1));

    // A changed inactive value.
    let mut f = base_field();
    f.set_value_only(IVec3::new(3, 3, 3), 0.25);
    let r = assert_differs(&a, &write(dir.path(), "inactive.vdb", &[grid(f)]), &["inactive"]);
    assert_eq!(r["grids"][0]["inactive"]["above_tolerance"].as_u64(), Some(1));
    assert!((r["grids"][0]["inactive"]["max_abs"].as_f64().unwrap() - 0.25).abs() < 1e-7);

    // A changed active value, and the tile's value (counted per voxel).
    let mut f = base_field();
    f.set(IVec3::new(4, 4, 4), 0.9);
    f.fill_box(Box3i::new(IVec3::splat(8), IVec3::splat(15)), 2.5, true);
    let b = write(dir.path(), "values.vdb", &[grid(f)]);
    let r = assert_differs(&a, &b, &["values"]);
    assert_eq!(r["grids"][0]["active"]["above_tolerance"].as_u64(), Some(513));
    assert!((r["max_abs"].as_f64().unwrap() - 0.56).abs() < 1e-6, "0.9 - 0.34 at (4, 4, 4)");
    assert_eq!(r["grids"][0]["active"]["max_at"], serde_json::json!([4, 4, 4]));
    // Within tolerance: the same.
    let (code, _, err) = diff(&a, &b, &["--tolerance", "0.7"]);
    assert_eq!(code, Some(0), "{err}");
    // Ignored by name.
    let (code, r, _) = diff(&a, &b, &["--ignore", "values"]);
    assert_eq!(code, Some(0));
    assert_eq!(r["ignored"], serde_json::json!(["values"]));

    // The per-voxel difference grid marks exactly the differing voxels with B - A.
    let d = dir.path().join("d.vdb");
    let (code, _, err) = diff(&a, &b, &["--diff-grid", s(&d)]);
    assert_eq!(code, Some(1), "{err}");
    let dg = vdb::read_file(&d, None).unwrap();
    let f = dg.grids[0].0.as_float().unwrap();
    assert_eq!(f.active_voxel_count(), 513);
    let p = IVec3::new(4, 4, 4);
    assert!((f.value(p) - (0.9 - (0.1 + 24.0 * 0.01))).abs() < 1e-6);
    assert!((f.value(IVec3::splat(12)) - 0.5).abs() < 1e-6);
    assert!(!f.is_active(IVec3::new(1, 1, 1)));
}

#[test]
fn grid_level_differences_are_caught() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.vdb", &[grid(base_field())]);

    // Background (the inactive voxels far away read it).
    let mut f = base_field();
    let dw = f.data_window();
    let mut g = SparseField::new(dw, dw, 0.125f32);
    for p in dw.iter() {
        g.set_value_only(p, f.value(p));
        g.set_active(p, f.is_active(p));
    }
    g.set_mapping_exact(f.mapping().clone());
    f = g;
    let r = assert_differs(&a, &write(dir.path(), "bg.vdb", &[grid(f)]), &["background"]);
    assert_eq!(r["grids"][0]["background"], serde_json::json!([[0.0], [0.125]]));

    // Class.
    let mut g = grid(base_field());
    g.class = GridClass::Unknown;
    assert_differs(&a, &write(dir.path(), "class.vdb", &[g]), &["class"]);

    // Transform: moved by 0.01 world units.
    let mut f = base_field();
    let dw = f.data_window();
    let m = DMat4::from_translation(DVec3::splat(0.01)) * DMat4::from_scale(DVec3::splat(0.5));
    f.set_mapping_exact(Mapping::Matrix(MatrixMapping::from_voxel_to_world(m, dw).unwrap()));
    let b = write(dir.path(), "moved.vdb", &[grid(f)]);
    let r = assert_differs(&a, &b, &["transform"]);
    assert!((r["grids"][0]["transform_distance"].as_f64().unwrap() - 0.01 * 3f64.sqrt()).abs() < 1e-9);
    assert_eq!(r["grids"][0]["values_compared"].as_bool(), Some(false));
    let (code, r, err) = diff(&a, &b, &["--transform-tolerance", "0.02"]);
    assert_eq!(code, Some(0), "{err}\n{r}");

    // Grid metadata.
    let mut g = grid(base_field());
    g.metadata[0].1 = MetaValue::String("g/cm3".into());
    g.metadata.push(("extra".into(), MetaValue::Int32(1)));
    let r = assert_differs(&a, &write(dir.path(), "meta.vdb", &[g]), &["metadata"]);
    assert_eq!(r["grids"][0]["metadata"], serde_json::json!(["units", "+extra"]));

    // Value type: a vec3s grid of the same name.
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(15));
    let mut v = SparseField::new(dw, dw, Vec3::ZERO);
    v.set(IVec3::ONE, Vec3::X);
    v.set_mapping_exact(base_field().mapping().clone());
    let mut g = Grid::vec3("density", GridClass::FogVolume, v);
    g.metadata.push(("units".into(), MetaValue::String("kg/m3".into())));
    assert_differs(&a, &write(dir.path(), "vec.vdb", &[g]), &["type", "background"]);
}

#[test]
fn missing_grids_and_file_metadata_are_caught() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.vdb", &[grid(base_field())]);
    // B lacks the grid (it has another one): never compared against the other grid.
    let mut other = grid(base_field());
    other.name = "temperature".into();
    let b = write(dir.path(), "b.vdb", &[other]);
    let r = assert_differs(&a, &b, &["grids"]);
    assert_eq!(r["grids_only_in_a"], serde_json::json!(["density"]));
    assert_eq!(r["grids_only_in_b"], serde_json::json!(["temperature"]));
    assert!(r["grids"].as_array().unwrap().is_empty());
    // Asked for by name: an error (exit 2) naming the grid and file.
    let (code, _, err) = diff(&a, &b, &["--grid", "density"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("\"density\"") && err.contains("b.vdb"), "{err}");

    // File metadata.
    let handles = vdb::read_grids(&a, None).unwrap();
    let meta = FileMetadata::new(&[("creator".into(), MetaValue::String("nimbus test".into()))]).unwrap();
    let c = dir.path().join("c.vdb");
    vdb::write_grids_with(&c, &[&handles[0]], Some(&meta), WriteOptions::default()).unwrap();
    let r = assert_differs(&a, &c, &["file-metadata"]);
    assert_eq!(r["file_metadata"], serde_json::json!(["+creator"]));
}

#[test]
fn options_are_checked_at_their_edges_and_json_is_lossless() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.vdb", &[grid(base_field())]);
    for bad in ["-1", "NaN", "inf", "-0.5"] {
        for opt in ["--tolerance", "--transform-tolerance"] {
            let arg = format!("{opt}={bad}");
            let (code, _, err) = diff(&a, &a, &[&arg]);
            assert_eq!(code, Some(2), "{opt} {bad}: {err}");
            assert!(err.contains(opt) && err.contains(">= 0"), "{err}");
        }
    }
    // 0 and huge values are accepted.
    for ok in ["0", "1e300"] {
        let (code, _, err) = diff(&a, &a, &["--tolerance", ok, "--transform-tolerance", ok]);
        assert_eq!(code, Some(0), "{ok}: {err}");
    }
    let (code, _, err) = diff(&a, &a, &["--ignore", "colour"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("colour") && err.contains("topology"), "{err}");
    // The difference grid may not be one of the inputs.
    let (code, _, err) = diff(&a, &a, &["--diff-grid", s(&a)]);
    assert_eq!(code, Some(2), "{err}");
    // A NaN background is "NaN" in JSON, not null.
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(7));
    let mut f = SparseField::new(dw, dw, f32::NAN);
    f.set(IVec3::ONE, 1.0);
    let n = write(dir.path(), "n.vdb", &[Grid::float("density", GridClass::FogVolume, f)]);
    let (code, r, _) = diff(&n, &n, &[]);
    assert_eq!(code, Some(0), "NaN background equals itself bit for bit");
    assert_eq!(r["grids"][0]["background"], serde_json::json!([["NaN"], ["NaN"]]));
}
