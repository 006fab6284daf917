//! Cross-library checks of level sets: nimbus's native engine against OpenVDB's tools (through
//! the shim) for mesh → level set and CSG, both against analytic distances; the `nimbus mesh2ls`,
//! `csg` and `diff` commands end to end.
//!
//! Tolerances reached (printed by each test with `--nocapture`) are recorded in
//! `docs/BENCHMARKS.md` ("Level sets").

use glam::{DVec3, IVec3};
use nimbus::commands::{Engine, Mesh2LsOptions, csg_grids, diff_grids, mesh_to_level_set_grid};
use nimbus::grid::{Grid, GridClass};
use nimbus::levelset::{CsgOp, LevelSet, LevelSetGrid, VoxelSizing, sphere_level_set};
use nimbus::mesh::shapes::{box_mesh_subdivided, icosphere, icosphere_sagitta};
use nimbus::mesh::{ObjOptions, TriMesh, load_obj};
use nimbus::vdb::{self, Compression, WriteOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

fn sphere_sdf(c: DVec3, r: f64) -> impl Fn(DVec3) -> f64 {
    move |p| (p - c).length() - r
}

fn box_sdf(lo: DVec3, hi: DVec3) -> impl Fn(DVec3) -> f64 {
    move |p| {
        let c = (lo + hi) * 0.5;
        let q = (p - c).abs() - (hi - lo) * 0.5;
        q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
    }
}

fn opts(voxel_size: f64, engine: Engine) -> Mesh2LsOptions {
    Mesh2LsOptions {
        voxel: VoxelSizing::Size(voxel_size),
        ext_band: 3.0,
        int_band: 3.0,
        engine,
        sign: None,
        name: "ls".into(),
    }
}

/// Both engines' level sets of `mesh` at voxel size `h`.
fn both(mesh: &TriMesh, h: f64) -> (LevelSet, LevelSet) {
    let n = mesh_to_level_set_grid(mesh, &opts(h, Engine::Native)).unwrap();
    let o = mesh_to_level_set_grid(mesh, &opts(h, Engine::OpenVdb)).unwrap();
    assert_eq!(o.class, GridClass::LevelSet);
    let (n, o) = (
        LevelSet::from_grid(&n).unwrap(),
        LevelSet::from_grid(&o).unwrap(),
    );
    assert!(n.grid.same_as(&o.grid), "same transform");
    assert!((n.background() - o.background()).abs() <= 1e-6 * n.background());
    (n, o)
}

/// Agreement of two level sets on the same grid, in voxels.
#[derive(Debug, Default)]
struct Agreement {
    /// Voxels active in both.
    both: u64,
    /// Voxels active in both with |a| < 1 voxel.
    band1: u64,
    /// Largest |a−b| (voxels) where both are active and |a| < 1 voxel.
    max_band1: f64,
    /// Largest ||a|−|b|| (voxels) where both are active and |a| < 1 voxel.
    max_mag_band1: f64,
    /// Fraction of the 1-voxel band voxels with |a−b| < 0.01 voxel.
    frac_band1: f64,
    /// Largest |a−b| (voxels) where both are active.
    max_all: f64,
    /// Voxels active in both whose signs differ (values of either sign within 1e-6 voxel of 0
    /// are ties on the surface and not counted).
    sign_disagreements: u64,
    /// Largest min(|a|, |b|) (voxels) over the sign disagreements: how far from the surface.
    sign_flip_depth: f64,
    /// Voxels active in only one of them.
    only_one: u64,
}

fn agreement(a: &LevelSet, b: &LevelSet) -> Agreement {
    let h = a.voxel_size();
    let mut r = Agreement::default();
    let mut good = 0u64;
    a.field.for_each_active(|ijk, va| {
        if !b.field.is_active(ijk) {
            r.only_one += 1;
            return;
        }
        let (va, vb) = (va as f64 / h, b.value(ijk) as f64 / h);
        let d = (va - vb).abs();
        r.both += 1;
        r.max_all = r.max_all.max(d);
        if va.abs() < 1.0 {
            r.band1 += 1;
            r.max_band1 = r.max_band1.max(d);
            r.max_mag_band1 = r.max_mag_band1.max((va.abs() - vb.abs()).abs());
            good += (d < 0.01) as u64;
        }
        if (va < 0.0) != (vb < 0.0) && va.abs().min(vb.abs()) > 1e-6 {
            r.sign_disagreements += 1;
            r.sign_flip_depth = r.sign_flip_depth.max(va.abs().min(vb.abs()));
        }
    });
    b.field.for_each_active(|ijk, _| {
        if !a.field.is_active(ijk) {
            r.only_one += 1;
        }
    });
    r.frac_band1 = good as f64 / r.band1.max(1) as f64;
    r
}

/// Largest |ls − sdf| (voxels) over active voxels with |sdf| < `band` voxels, and its count.
fn vs_analytic(ls: &LevelSet, sdf: impl Fn(DVec3) -> f64, band: f64) -> (f64, u64) {
    let h = ls.voxel_size();
    let (mut m, mut n) = (0.0f64, 0u64);
    ls.field.for_each_active(|ijk, v| {
        let e = sdf(ls.grid.voxel_centre(ijk));
        if e.abs() < band * h {
            m = m.max((v as f64 - e).abs() / h);
            n += 1;
        }
    });
    (m, n)
}

#[test]
fn icosphere_native_and_openvdb_agree_and_match_the_sphere() {
    let (c, r) = (DVec3::new(0.3, -0.2, 0.1), 1.0);
    let mesh = icosphere(c, r, 5);
    let sag = icosphere_sagitta(&mesh, c, r);
    for n in [32.0, 64.0, 128.0] {
        let h = 2.0 * r / n;
        let (nat, ovdb) = both(&mesh, h);
        let a = agreement(&nat, &ovdb);
        let (en, cn) = vs_analytic(&nat, sphere_sdf(c, r), 1.0);
        let (eo, co) = vs_analytic(&ovdb, sphere_sdf(c, r), 1.0);
        println!(
            "icosphere {n} voxels/diameter: {a:?}; vs sphere in 1-voxel band: native {en:.4} ({cn}), \
             openvdb {eo:.4} ({co}) voxels; sagitta {:.4} voxels",
            sag / h
        );
        assert!(a.both > 1000);
        // Magnitudes agree to float rounding near the surface; OpenVDB's sign is wrong on a few
        // voxels within a few hundredths of a voxel of the (tessellated) surface.
        assert!(
            a.max_mag_band1 < 0.01,
            "1-voxel band |d| agreement {}",
            a.max_mag_band1
        );
        assert!(a.sign_flip_depth < 0.05, "sign flips only at the surface");
        assert!(a.frac_band1 > 0.995, "{}", a.frac_band1);
        // Native: exact distances to the triangles, so within the sagitta of the sphere; OpenVDB
        // adds its surface sign flips (twice their depth).
        assert!(en <= sag / h + 1e-4, "{en}");
        assert!(eo <= sag / h + 2.0 * a.sign_flip_depth + 1e-3, "{eo}");
    }
}

#[test]
fn box_native_and_openvdb_agree_and_match_the_box() {
    // Faces off the voxel centres (no distance ties at exactly 0).
    let (lo, hi) = (
        DVec3::new(-0.813, -0.5071, -0.3029),
        DVec3::new(0.7093, 0.6117, 0.4531),
    );
    let mesh = box_mesh_subdivided(lo, hi, 4);
    for h in [0.05, 0.025, 0.0125] {
        let (nat, ovdb) = both(&mesh, h);
        let a = agreement(&nat, &ovdb);
        let (en, _) = vs_analytic(&nat, box_sdf(lo, hi), 3.0);
        let (eo1, _) = vs_analytic(&ovdb, box_sdf(lo, hi), 1.0);
        let (eo, _) = vs_analytic(&ovdb, box_sdf(lo, hi), 3.0);
        println!(
            "box h={h}: {a:?}; vs box: native {en:.2e} (3-voxel band), openvdb {eo1:.2e} (1-voxel), {eo:.2e} (3-voxel) voxels"
        );
        assert!(a.both > 1000);
        assert_eq!(a.sign_disagreements, 0);
        assert!(a.max_band1 < 1e-3, "{}", a.max_band1);
        assert!(en < 1e-4, "native is exact: {en}");
        assert!(eo1 < 0.01, "openvdb near the surface: {eo1}");
    }
}

#[test]
fn bunny_native_and_openvdb_agree_near_the_surface() {
    let obj = load_obj(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny.obj"),
        &ObjOptions::default(),
    )
    .unwrap();
    let mesh = obj.mesh;
    let closed = mesh.boundary_edge_count() == 0;
    let (lo, hi) = mesh.bounds().unwrap();
    for n in [64.0, 128.0, 256.0] {
        let h = (hi - lo).max_element() / n;
        let (nat, ovdb) = both(&mesh, h);
        let a = agreement(&nat, &ovdb);
        println!("bunny {n}: closed={closed} {a:?}");
        assert!(a.both > 10_000);
        assert!(closed, "the bundled bunny is closed");
        assert!(a.frac_band1 > 0.8, "{}", a.frac_band1);
        assert!(a.sign_disagreements * 100 < a.band1, "{a:?}");
    }
}

const CA: DVec3 = DVec3::new(0.0, 0.0, 0.0);
const CB: DVec3 = DVec3::new(3.7, 0.4, -0.3);
/// The reference combination of two signed distances.
type Combine = fn(f64, f64) -> f64;

const OPS: [(CsgOp, Combine); 3] = [
    (CsgOp::Union, |a, b| a.min(b)),
    (CsgOp::Intersection, |a, b| a.max(b)),
    (CsgOp::Difference, |a, b| a.max(-b)),
];

fn sphere_grid(g: LevelSetGrid, c: DVec3, r: f64, band: f64, name: &str) -> Grid {
    sphere_level_set(g, c, r, band, band)
        .unwrap()
        .into_grid(name)
}

/// Largest |v − expected| (world units) over the voxels whose expected value is inside `band`
/// (world units; the smaller operand background) by more than `margin`, which must be active, and
/// how many there are; also checks that voxels whose expected value is beyond the result's
/// background by `margin` are inactive with the right sign.
fn vs_analytic_csg(
    g: &Grid,
    expected: impl Fn(DVec3) -> f64,
    band: f64,
    margin: f64,
) -> (f64, u64) {
    let ls = LevelSet::from_grid(g).unwrap();
    let bg = ls.background() as f64;
    let (mut m, mut n) = (0.0f64, 0u64);
    for ijk in ls.field.data_window().iter() {
        let e = expected(ls.grid.voxel_centre(ijk));
        let v = ls.value(ijk) as f64;
        if e.abs() < band.min(bg) - margin {
            assert!(ls.field.is_active(ijk), "{ijk}: expected {e}, inactive {v}");
            m = m.max((v - e).abs());
            n += 1;
        } else if e.abs() > bg + margin {
            assert!(!ls.field.is_active(ijk), "{ijk}: expected {e}, active {v}");
            assert_eq!(v < 0.0, e < 0.0, "{ijk}: expected {e}, got {v}");
        }
    }
    (m, n)
}

#[test]
fn csg_native_and_openvdb_are_identical_on_one_transform() {
    let g = LevelSetGrid::openvdb(0.5);
    let a = sphere_grid(g, CA, 5.0, 3.0, "a");
    let b = sphere_grid(g, CB, 4.0, 3.0, "b");
    for (op, f) in OPS {
        let n = LevelSet::from_grid(&csg_grids(&a, &b, op, Engine::Native).unwrap()).unwrap();
        let og = csg_grids(&a, &b, op, Engine::OpenVdb).unwrap();
        assert_eq!(og.name, "a");
        let o = LevelSet::from_grid(&og).unwrap();
        assert!(n.grid.same_as(&o.grid));
        let ag = agreement(&n, &o);
        println!("CSG {op:?} equal transforms: {ag:?}");
        assert!(ag.both > 3000);
        assert!(
            ag.max_all * 0.5 <= 1e-6,
            "identical within float rounding: {}",
            ag.max_all
        );
        assert_eq!(ag.sign_disagreements, 0);
        let (sa, sb) = (sphere_sdf(CA, 5.0), sphere_sdf(CB, 4.0));
        let (en, _) = vs_analytic_csg(&n.clone().into_grid("n"), |p| f(sa(p), sb(p)), 1.5, 1e-4);
        let (eo, cnt) = vs_analytic_csg(&og, |p| f(sa(p), sb(p)), 1.5, 1e-4);
        println!("  vs analytic: native {en:.2e}, openvdb {eo:.2e} world ({cnt} voxels)");
        assert!(en < 1e-5 && eo < 1e-5);
    }
}

#[test]
fn csg_on_unequal_voxel_sizes_matches_the_analytic_csg_in_both_orders() {
    let coarse = LevelSetGrid::openvdb(0.5);
    let fine = LevelSetGrid {
        voxel_size: 0.35,
        ws_origin: DVec3::new(0.1, -0.07, 0.05),
    };
    // The coarse operand gets a wider band (in voxels) so that it covers the fine band in world units.
    let a = sphere_grid(coarse, CA, 5.0, 5.0, "a");
    let b = sphere_grid(fine, CB, 4.0, 3.0, "b");
    let (sa, sb) = (sphere_sdf(CA, 5.0), sphere_sdf(CB, 4.0));
    for (op, f) in OPS {
        for engine in [Engine::Native, Engine::OpenVdb] {
            // Coarser first, then finer first: the result is on the fine grid either way.
            for (x, y, swapped) in [(&a, &b, false), (&b, &a, true)] {
                let r = csg_grids(x, y, op, engine).unwrap();
                let ls = LevelSet::from_grid(&r).unwrap();
                assert!(
                    ls.grid.same_as(&fine),
                    "{op:?} {engine:?}: target is the finer grid"
                );
                let exp = |p: DVec3| {
                    if swapped {
                        f(sb(p), sa(p))
                    } else {
                        f(sa(p), sb(p))
                    }
                };
                let (e, n) = vs_analytic_csg(&r, exp, 1.05, 0.06);
                let (e1, _) = vs_analytic_csg(&r, exp, fine.voxel_size + 0.06, 0.06);
                println!(
                    "CSG {op:?} {engine:?} {}: max |v − analytic| {e1:.4} world ({:.3} fine voxels) \
                     within 1 voxel of the surface, {e:.4} ({:.3}) in the band, {n} voxels",
                    if swapped {
                        "finer first"
                    } else {
                        "coarser first"
                    },
                    e1 / fine.voxel_size,
                    e / fine.voxel_size
                );
                assert!(n > 5000, "both operands present: {n}");
                match engine {
                    // Trilinear resampling of the coarse sphere: ≈ h²/8 · 3/r.
                    Engine::Native => assert!(e < 0.03, "{e}"),
                    // levelSetRebuild (mesh extraction + meshToVolume) of the coarse sphere.
                    Engine::OpenVdb => assert!(e1 < 0.08 && e < 0.15, "{e1} {e}"),
                }
            }
        }
    }
}

fn nimbus(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(args)
        .output()
        .expect("run nimbus")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn write(path: &Path, grids: &[Grid]) {
    vdb::write_file(
        path,
        grids,
        WriteOptions {
            compression: Compression::Zip,
            half: false,
        },
    )
    .unwrap();
}

fn bunny_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny.obj")
}

#[test]
fn mesh2ls_writes_a_standard_level_set_with_both_engines() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for engine in ["native", "openvdb"] {
        let out = dir.path().join(format!("{engine}.vdb"));
        let o = nimbus(&[
            "mesh2ls",
            s(&bunny_path()),
            "-o",
            s(&out),
            "--dim",
            "64",
            "--ext-band",
            "4",
            "--int-band",
            "2",
            "--engine",
            engine,
            "--name",
            "bunny",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let p = Command::new("vdb_print")
            .arg(&out)
            .output()
            .expect("vdb_print");
        assert!(p.status.success());
        let text = String::from_utf8_lossy(&p.stdout);
        assert!(text.contains("bunny") && text.contains("float"), "{text}");
        let f = vdb::read_file(&out, None).unwrap();
        let (g, _) = &f.grids[0];
        assert_eq!(g.name, "bunny");
        assert_eq!(g.class, GridClass::LevelSet);
        let ls = LevelSet::from_grid(g).unwrap();
        assert!((ls.background() as f64 - 4.0 * ls.voxel_size()).abs() < 1e-6);
        files.push(out);
    }
    // The two engines agree near the surface (the whole band differs by OpenVDB's far values).
    let o = nimbus(&[
        "diff",
        s(&files[0]),
        s(&files[1]),
        "--json",
        "--tolerance",
        "1",
        // The engines' bands have different shapes; this compares values where either is active.
        "--ignore",
        "topology,inactive",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(r["compared"].as_u64().unwrap() > 10_000);
    assert!(r["max_abs_voxels"].as_f64().unwrap() < 1.0, "{r}");
}

#[test]
fn csg_command_combines_two_files_with_both_engines() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.vdb"), dir.path().join("b.vdb"));
    write(
        &a,
        &[sphere_grid(LevelSetGrid::openvdb(0.5), CA, 5.0, 5.0, "ls")],
    );
    write(
        &b,
        &[sphere_grid(LevelSetGrid::openvdb(0.35), CB, 4.0, 3.0, "ls")],
    );
    let mut outs = Vec::new();
    for engine in ["native", "openvdb"] {
        let out = dir.path().join(format!("u_{engine}.vdb"));
        let o = nimbus(&[
            "csg",
            "union",
            s(&a),
            s(&b),
            "-o",
            s(&out),
            "--engine",
            engine,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let f = vdb::read_file(&out, None).unwrap();
        let ls = LevelSet::from_grid(&f.grids[0].0).unwrap();
        assert!((ls.voxel_size() - 0.35).abs() < 1e-12, "finer grid");
        // Deep inside B only (outside A): must be inside the union.
        assert!(ls.sample_world(CB + DVec3::new(3.5, 0.0, 0.0)) < 0.0);
        assert!(ls.sample_world(CA - DVec3::new(4.5, 0.0, 0.0)) < 0.0);
        outs.push(out);
    }
    let o = nimbus(&["diff", s(&outs[0]), s(&outs[1]), "--tolerance", "0.2", "--ignore", "topology,inactive"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn diff_reports_and_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    let g = LevelSetGrid::openvdb(0.1);
    let (a, a2, p, coarse) = (
        dir.path().join("a.vdb"),
        dir.path().join("a2.vdb"),
        dir.path().join("p.vdb"),
        dir.path().join("c.vdb"),
    );
    write(&a, &[sphere_grid(g, CA, 1.0, 3.0, "ls")]);
    write(&a2, &[sphere_grid(g, CA, 1.0, 3.0, "ls")]);
    // Radius perturbed by 0.01 world (0.1 voxel).
    write(&p, &[sphere_grid(g, CA, 1.01, 3.0, "ls")]);
    // Same band in world units (0.3) on a coarser grid.
    write(
        &coarse,
        &[sphere_grid(
            LevelSetGrid::openvdb(0.13),
            CA,
            1.0,
            0.3 / 0.13,
            "ls",
        )],
    );

    let o = nimbus(&["diff", s(&a), s(&a2), "--json"]);
    assert_eq!(o.status.code(), Some(0), "identical files");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["max_abs"].as_f64(), Some(0.0));
    assert_eq!(r["sign_disagreements"].as_u64(), Some(0));
    assert_eq!(r["only_in_a"].as_u64(), Some(0));

    let o = nimbus(&["diff", s(&a), s(&p), "--json", "--tolerance", "0.001"]);
    assert_eq!(o.status.code(), Some(1), "perturbed beyond tolerance");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let max = r["max_abs"].as_f64().unwrap();
    assert!((max - 0.01).abs() < 1e-5, "{max}");
    assert!((r["max_abs_voxels"].as_f64().unwrap() - 0.1).abs() < 1e-4);
    assert!(
        r["sign_disagreements"].as_u64().unwrap() > 0,
        "shell between r=1 and 1.01"
    );
    assert!(r["only_in_a"].as_u64().unwrap() + r["only_in_b"].as_u64().unwrap() > 0);
    // (The perturbed band covers other voxels: topology differs, asserted above.)
    let o = nimbus(&["diff", s(&a), s(&p), "--tolerance", "0.0101", "--ignore", "topology"]);
    assert_eq!(o.status.code(), Some(0), "within tolerance");
    assert!(String::from_utf8_lossy(&o.stdout).contains("max |A-B|"));

    // Different transforms: B is resampled onto A.
    let o = nimbus(&["diff", s(&a), s(&coarse), "--json", "--tolerance", "0.05", "--resample", "--ignore", "topology"]);
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["resampled"].as_bool(), Some(true));
    assert_eq!(o.status.code(), Some(0), "{r}");

    // Missing grid name: an error (exit 2) naming it.
    let o = nimbus(&["diff", s(&a), s(&a2), "--grid", "nope"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"));
}

#[test]
fn mesh2ls_bad_input_is_reported_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.vdb");
    let missing = dir.path().join("missing.obj");
    let o = nimbus(&["mesh2ls", s(&missing), "-o", s(&out), "--dim", "16"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("missing.obj"), "{err}");

    let bad = dir.path().join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 x\nf 1 2 3\n").unwrap();
    let o = nimbus(&["mesh2ls", s(&bad), "-o", s(&out), "--dim", "16"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.obj:4"), "line named: {err}");

    let empty = dir.path().join("empty.obj");
    std::fs::write(&empty, "# nothing\n\n").unwrap();
    let o = nimbus(&[
        "mesh2ls",
        s(&empty),
        "-o",
        s(&out),
        "--dim",
        "16",
        "--engine",
        "openvdb",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("empty.obj"));

    let pts = dir.path().join("points.obj");
    std::fs::write(&pts, "v 0 0 0\nv 1 0 0\n").unwrap();
    let o = nimbus(&["mesh2ls", s(&pts), "-o", s(&out), "--dim", "16"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no faces"));

    // Neither --dim nor --voxel-size: clap refuses.
    let o = nimbus(&["mesh2ls", s(&bunny_path()), "-o", s(&out)]);
    assert!(!o.status.success());
    assert!(!out.exists(), "nothing written on failure");
}

#[test]
fn level_sets_refuse_rotated_and_non_uniform_mappings() {
    use nimbus::mapping::{Mapping, MatrixMapping};
    let g = sphere_grid(LevelSetGrid::openvdb(0.5), CA, 2.0, 3.0, "rot");
    let mut f = g.as_float().unwrap().clone();
    let ext = f.extents();
    let rot = glam::DMat4::from_rotation_z(0.3) * glam::DMat4::from_scale(DVec3::splat(0.5));
    f.set_mapping(Mapping::Matrix(
        MatrixMapping::from_voxel_to_world(rot, ext).unwrap(),
    ));
    let e = LevelSet::from_grid(&Grid::float("rot", GridClass::LevelSet, f.clone())).unwrap_err();
    assert!(
        e.to_string().contains("\"rot\"") && e.to_string().contains("rotated"),
        "{e}"
    );
    let ns = glam::DMat4::from_scale(DVec3::new(0.5, 0.5, 0.6));
    f.set_mapping(Mapping::Matrix(
        MatrixMapping::from_voxel_to_world(ns, ext).unwrap(),
    ));
    let e = LevelSet::from_field(f).unwrap_err();
    assert!(e.to_string().contains("not uniform"), "{e}");
    // A uniform mapping read back from a file round-trips voxel size and origin.
    let ls = LevelSet::from_grid(&g).unwrap();
    assert!(ls.grid.same_as(&LevelSetGrid::openvdb(0.5)));
    assert_eq!(ls.interior, -1.5);
    let _ = IVec3::ZERO;
    let _ = diff_grids(&g, &g).unwrap();
}
