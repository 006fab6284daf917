//! CSG of level sets on rotated (and differently rotated) transforms, both engines, against the
//! analytic CSG of two rotated boxes; and through `nimbus csg` on files.

mod common;

use common::{nimbus, s, stderr};
use glam::{DMat4, DVec3, IVec3};
use nimbus::commands::{Engine, csg_grids};
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::grid::{Grid, GridClass};
use nimbus::levelset::CsgOp;
use nimbus::mapping::{Mapping, MatrixMapping};

const H: f64 = 0.05;
const BAND: f64 = 3.0;

/// Signed distance to the box of half sizes `half` centred at the origin of the frame `frame`
/// (frame-to-world rigid transform).
fn box_sdf(frame: DMat4, half: DVec3) -> impl Fn(DVec3) -> f64 {
    let inv = frame.inverse();
    move |ws_p| {
        let q = inv.transform_point3(ws_p).abs() - half;
        q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
    }
}

/// A narrow-band level set (3 + 3 voxels) of `sdf` on voxels of size `h` in frame `frame`,
/// covering frame-space `[-reach, reach]³`; exact distances at voxel centres.
fn level_set(name: &str, frame: DMat4, h: f64, reach: f64, sdf: &impl Fn(DVec3) -> f64) -> Grid {
    let v2w = frame * DMat4::from_scale(DVec3::splat(h)) * DMat4::from_translation(DVec3::splat(-reach / h));
    let n = (2.0 * reach / h).ceil() as i32;
    let window = Box3i::new(IVec3::ZERO, IVec3::splat(n - 1));
    let bg = (BAND * h) as f32;
    let mut f = SparseField::new(window, window, bg);
    f.set_mapping(Mapping::Matrix(MatrixMapping::from_voxel_to_world(v2w, window).unwrap()));
    for ijk in window.iter() {
        let ws = v2w.transform_point3(ijk.as_dvec3() + DVec3::splat(0.5));
        let d = sdf(ws) as f32;
        if d.abs() < bg {
            f.set(ijk, d);
        } else if d < 0.0 {
            f.set_value_only(ijk, -bg);
        }
    }
    Grid::float(name, GridClass::LevelSet, f)
}

/// Largest |result − analytic| (world units) over the result's active voxels whose analytic
/// distance is inside the band by a voxel, and the number of voxels whose sign differs from the
/// analytic sign where that is at least a voxel from the surface.
fn compare(g: &Grid, exact: impl Fn(DVec3) -> f64) -> (f64, u64, u64) {
    let f = g.as_float().unwrap();
    let Mapping::Matrix(m) = f.mapping() else { panic!("matrix mapping expected") };
    let v2w = m.voxel_to_world_matrix();
    let h = m.voxel_size().min_element();
    let bg = f.background() as f64;
    let (mut max_err, mut wrong_sign, mut checked) = (0.0f64, 0u64, 0u64);
    for ijk in f.data_window().iter() {
        let ws = v2w.transform_point3(ijk.as_dvec3() + DVec3::splat(0.5));
        let e = exact(ws);
        let v = f.value(ijk) as f64;
        if e.abs() < bg - h && f.is_active(ijk) {
            max_err = max_err.max((v - e).abs());
            checked += 1;
        }
        if e.abs() > h && (v < 0.0) != (e < 0.0) {
            wrong_sign += 1;
        }
    }
    (max_err, wrong_sign, checked)
}

#[test]
fn csg_of_two_rotated_boxes_matches_the_analytic_csg() {
    // Box A in a frame turned 30° about z and 10° about x; box B in a frame turned 50° about y,
    // shifted, on slightly coarser voxels (so B is resampled onto A's rotated transform).
    let fa = DMat4::from_rotation_z(0.52) * DMat4::from_rotation_x(0.17);
    let fb = DMat4::from_translation(DVec3::new(0.3, 0.1, -0.05)) * DMat4::from_rotation_y(0.87);
    let (ha, hb) = (DVec3::new(0.5, 0.3, 0.4), DVec3::new(0.35, 0.45, 0.3));
    let (sa, sb) = (box_sdf(fa, ha), box_sdf(fb, hb));
    let a = level_set("a", fa, H, 0.8, &sa);
    let b = level_set("b", fb, H * 1.2, 0.8, &sb);
    for engine in [Engine::Native, Engine::OpenVdb] {
        for op in [CsgOp::Union, CsgOp::Intersection, CsgOp::Difference] {
            let r = csg_grids(&a, &b, op, engine).unwrap_or_else(|e| panic!("{engine:?} {op:?}: {e}"));
            assert_eq!(r.class, GridClass::LevelSet);
            // The result keeps A's rotated transform (the finer one).
            let Mapping::Matrix(m) = r.as_float().unwrap().mapping() else { panic!() };
            let rot = m.voxel_to_world_matrix().x_axis.truncate().normalize();
            assert!((rot - fa.x_axis.truncate()).length() < 1e-6, "{engine:?} {op:?}: axis {rot}");
            let exact = |p: DVec3| op.apply(sa(p), sb(p));
            let (err, wrong, checked) = compare(&r, exact);
            assert!(checked > 1000, "{engine:?} {op:?}: only {checked} voxels compared");
            assert_eq!(wrong, 0, "{engine:?} {op:?}: {wrong} voxels on the wrong side");
            // Native: B's exact distances trilinearly interpolated: exact where B's distance is
            // linear (off its edges), at most half of B's voxel at a crease (|x| sampled at ±h/2
            // reads h/2 at 0). OpenVDB rebuilds B (mesh extraction + meshToVolume), which cuts
            // B's corners (1.15 voxels measured at the worst one).
            let tol = match engine {
                Engine::Native => 0.5 * 1.2 * H,
                Engine::OpenVdb => 1.5 * H,
            };
            assert!(err <= tol, "{engine:?} {op:?}: max error {err} > {tol} over {checked} voxels");
        }
    }
    // Equal rotations: voxel by voxel, exact.
    let b2 = level_set("b", fa, H, 1.2, &sb);
    let r = csg_grids(&a, &b2, CsgOp::Union, Engine::Native).unwrap();
    let (err, wrong, _) = compare(&r, |p| sa(p).min(sb(p)));
    assert_eq!(wrong, 0);
    assert!(err < 1e-6, "equal rotations: {err}");
}

#[test]
fn nimbus_csg_combines_rotated_files_and_names_its_errors_once() {
    let dir = tempfile::tempdir().unwrap();
    let fa = DMat4::from_rotation_z(0.52);
    let a = level_set("box", fa, H, 0.8, &box_sdf(fa, DVec3::splat(0.4)));
    let b = level_set("box", DMat4::IDENTITY, H, 0.8, &box_sdf(DMat4::IDENTITY, DVec3::splat(0.3)));
    let (pa, pb, out) = (dir.path().join("a.vdb"), dir.path().join("b.vdb"), dir.path().join("u.vdb"));
    nimbus::vdb::write_file(&pa, &[a], Default::default()).unwrap();
    nimbus::vdb::write_file(&pb, &[b], Default::default()).unwrap();
    for engine in ["native", "openvdb"] {
        let o = nimbus(&["csg", "union", s(&pa), s(&pb), "-o", s(&out), "--engine", engine]);
        assert!(o.status.success(), "{engine}: {}", stderr(&o));
        let r = nimbus::vdb::read_file(&out, None).unwrap();
        assert_eq!(r.grids.len(), 1);
    }
    // A fog volume is refused once, naming the file and the grid.
    let mut fog = level_set("fog", fa, H, 0.8, &box_sdf(fa, DVec3::splat(0.4)));
    fog.class = GridClass::FogVolume;
    let pf = dir.path().join("fog.vdb");
    nimbus::vdb::write_file(&pf, &[fog], Default::default()).unwrap();
    let o = nimbus(&["csg", "union", s(&pf), s(&pb), "-o", s(&dir.path().join("x.vdb"))]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("fog.vdb") && e.contains("\"fog\"") && e.contains("not a level set"), "{e}");
    assert_eq!(e.matches("not a level set").count(), 1, "printed once: {e}");
    assert_eq!(e.matches("\"fog\"").count(), 1, "grid named once: {e}");
}
