//! nimbus's splats cross-checked against OpenVDB's point rasterizers on the same points, and
//! point clouds through OpenVDB's PointDataGrid files.

mod common;

use glam::DVec3;
use nimbus::model::{PointCloud, SplatFilter, SplatSettings, splat_mass, transfer_average};
use nimbus::vdb::points::{PointBlur, VdbPoints, frustum_accumulate, rasterize_trilinear, read_points, write_points};

fn cloud(n: usize, seed: u64) -> PointCloud {
    let mut r = common::Lcg(seed);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * r.next_f64();
    let mut pc = PointCloud::default();
    let (mut m, mut v) = (Vec::new(), Vec::new());
    for _ in 0..n {
        pc.p.push(DVec3::new(u(-1.0, 1.0), u(-0.6, 0.6), u(0.2, 1.4)));
        m.push(u(0.2, 2.0));
        v.push(DVec3::new(u(-3.0, 3.0), u(1.0, 6.0), u(-1.0, 1.0)));
    }
    pc.density = Some(m);
    pc.v = Some(v);
    pc
}

/// The cloud as OpenVDB points, shifted by half a voxel: OpenVDB centres voxel `i` at `i·h`
/// (it covers `[(i − ½)h, (i + ½)h)`), nimbus at `(i + ½)·h`, so moving the points by −h/2 puts
/// each in the voxel of the same index on both sides.
fn to_vdb(pc: &PointCloud, h: f64) -> VdbPoints {
    VdbPoints {
        p: pc.p.iter().map(|p| (*p - 0.5 * h).to_array()).collect(),
        density: pc.density.as_ref().map(|d| d.iter().map(|x| *x as f32).collect()),
        v: pc.v.as_ref().map(|v| v.iter().map(|x| x.as_vec3().to_array()).collect()),
        pscale: None,
        cd: None,
    }
}

fn read_float(path: &std::path::Path) -> nimbus::field::SparseField<f32> {
    let f = nimbus::vdb::read_file(path, None).unwrap();
    f.grids[0].0.as_float().unwrap().clone()
}

#[test]
fn point_files_round_trip_through_openvdb() {
    let dir = tempfile::tempdir().unwrap();
    let pc = cloud(5000, 1);
    let path = dir.path().join("pts.vdb");
    let h = 0.05;
    let vp = to_vdb(&pc, h);
    write_points(&path, "points", &vp, h).unwrap();
    let back = read_points(&path, "points").unwrap();
    assert_eq!(back.p.len(), 5000);
    // OpenVDB stores positions as f32 offsets within a voxel: compare sorted, to 1e-6 voxel.
    let key = |p: &[f64; 3]| ((p[0] * 1e4) as i64, (p[1] * 1e4) as i64, (p[2] * 1e4) as i64);
    let mut a: Vec<([f64; 3], f32, [f32; 3])> = vp.p.iter().zip(vp.density.as_ref().unwrap()).zip(vp.v.as_ref().unwrap()).map(|((p, d), v)| (*p, *d, *v)).collect();
    let mut b: Vec<([f64; 3], f32, [f32; 3])> = back.p.iter().zip(back.density.as_ref().unwrap()).zip(back.v.as_ref().unwrap()).map(|((p, d), v)| (*p, *d, *v)).collect();
    a.sort_by_key(|x| key(&x.0));
    b.sort_by_key(|x| key(&x.0));
    for (x, y) in a.iter().zip(&b) {
        for c in 0..3 {
            assert!((x.0[c] - y.0[c]).abs() < 1e-6 * h, "{x:?} vs {y:?}");
        }
        assert_eq!((x.1, x.2), (y.1, y.2), "attributes are identical");
    }
    assert!(back.pscale.is_none() && back.cd.is_none());
    // vdb_print reads it as a point grid (its count is OpenVDB's pointCount, checked above).
    let o = std::process::Command::new("vdb_print").args(["-l", path.to_str().unwrap()]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.contains("Name: points") && text.contains("ptdataidx"), "{text}");
    // A missing grid is an error naming it.
    let e = read_points(&path, "nope").unwrap_err().to_string();
    assert!(e.contains("nope"), "{e}");
}

#[test]
fn nearest_accumulation_equals_openvdbs_frustum_rasterizer() {
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = cloud(20000, 2);
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &to_vdb(&pc, h), h).unwrap();
    let out = dir.path().join("acc.vdb");
    frustum_accumulate(&pts, "points", "density", false, None, &out, "density").unwrap();
    let theirs = read_float(&out);
    let ours = splat_mass(&pc, &SplatSettings { voxel_size: h, filter: SplatFilter::Nearest, shutter_seconds: 0.0, max_memory: 1 << 30 }).unwrap().0;
    let w = theirs.data_window().union(&ours.data_window());
    let (mut worst, mut n) = (0.0f64, 0);
    for ijk in w.iter() {
        let (a, b) = (ours.value(ijk) as f64, theirs.value(ijk) as f64);
        if a != 0.0 || b != 0.0 {
            n += 1;
            worst = worst.max((a - b).abs() / a.abs().max(b.abs()));
        }
    }
    eprintln!("{n} voxels, largest relative difference {worst:e}");
    // The same voxels get the same sums; only the f32 summation order differs.
    assert!(n > 5000 && worst < 1e-6, "{n} voxels, worst {worst:e}");
}

#[test]
fn the_weighted_average_equals_openvdbs_rasterize_trilinear() {
    let dir = tempfile::tempdir().unwrap();
    let h = 0.1;
    let pc = cloud(3000, 3);
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &to_vdb(&pc, h), h).unwrap();
    let out = dir.path().join("tri.vdb");
    rasterize_trilinear(&pts, "points", "density", &out, "density").unwrap();
    let theirs = read_float(&out);
    let attr: Vec<f64> = pc.density.clone().unwrap().iter().map(|d| *d as f32 as f64).collect();
    let ours = transfer_average(&pc, &attr, &SplatSettings { voxel_size: h, filter: SplatFilter::Trilinear, shutter_seconds: 0.0, max_memory: 1 << 30 }).unwrap();
    let (mut worst, mut n) = (0.0f64, 0);
    for ijk in theirs.data_window().iter() {
        if theirs.is_active(ijk) {
            n += 1;
            worst = worst.max((ours.value(ijk) as f64 - theirs.value(ijk) as f64).abs());
        }
    }
    eprintln!("{n} active voxels, largest difference {worst:e}");
    assert!(n > 1000 && worst < 1e-5, "{n} voxels, worst {worst:e}");
}

#[test]
fn velocity_smear_agrees_with_openvdbs_motion_blur_in_mass_and_centroid() {
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = cloud(4000, 4);
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &to_vdb(&pc, h), h).unwrap();
    let out = dir.path().join("blur.vdb");
    // Shutter [0, 1] frame at 24 fps: each point moves v/24 world units.
    frustum_accumulate(&pts, "points", "density", false, Some(PointBlur { open: 0.0, close: 1.0, fps: 24.0, samples: 16 }), &out, "density").unwrap();
    let theirs = read_float(&out);
    let ours = splat_mass(&pc, &SplatSettings { voxel_size: h, filter: SplatFilter::Nearest, shutter_seconds: 1.0 / 24.0, max_memory: 1 << 30 }).unwrap().0;
    let moments = |f: &nimbus::field::SparseField<f32>| {
        let (mut m, mut c) = (0.0, DVec3::ZERO);
        for ijk in f.data_window().iter() {
            let v = f.value(ijk) as f64;
            m += v;
            c += (ijk.as_dvec3() + 0.5) * h * v;
        }
        (m, c / m)
    };
    let ((ma, ca), (mb, cb)) = (moments(&ours), moments(&theirs));
    eprintln!("mass {ma} vs {mb}, centroid {ca} vs {cb}");
    let total: f64 = pc.density.as_ref().unwrap().iter().sum();
    assert!((ma - total).abs() < 1e-6 * total, "nimbus conserves mass");
    assert!((mb - ma).abs() < 1e-3 * total, "OpenVDB's mass {mb} vs {ma}");
    assert!((ca - cb).length() < 0.5 * h, "centroids {ca} vs {cb}");
}
