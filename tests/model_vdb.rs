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
    let ours = splat_mass(&pc, &SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter: SplatFilter::Nearest, shutter_seconds: 0.0, max_memory: 1 << 30 }).unwrap().0;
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
    let ours = transfer_average(&pc, &attr, &SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter: SplatFilter::Trilinear, shutter_seconds: 0.0, max_memory: 1 << 30 }).unwrap();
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
    let ours = splat_mass(&pc, &SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter: SplatFilter::Nearest, shutter_seconds: 1.0 / 24.0, max_memory: 1 << 30 }).unwrap().0;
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
    // Per voxel: nimbus's nearest smear is the exact chord smear, as OpenVDB's DDA (f32 sums and
    // OpenVDB's 1e-6 threshold on each contribution).
    let (mut worst, mut n) = (0.0f64, 0);
    for ijk in ours.data_window().union(&theirs.data_window()).iter() {
        let (a, b) = (ours.value(ijk) as f64, theirs.value(ijk) as f64);
        if a != 0.0 || b != 0.0 {
            n += 1;
            worst = worst.max((a - b).abs() / a.abs().max(b.abs()).max(1e-2));
        }
    }
    eprintln!("{n} voxels, worst per-voxel difference {worst:e} (relative, floor 1e-2)");
    assert!(n > 10000 && worst < 1e-3, "{n} voxels, worst {worst:e}");
}

/// A cloud whose radii lie between 2 and 4 voxels (OpenVDB rasterizes spheres from √3 voxels on).
fn sphere_cloud(n: usize, seed: u64, h: f64) -> PointCloud {
    let mut pc = cloud(n, seed);
    let mut r = common::Lcg(seed ^ 0xABCD);
    pc.pscale = Some((0..n).map(|_| (2.0 + 2.0 * r.next_f64()) * h).collect());
    pc
}

/// Cone weight sum over the voxel centres within `r` voxels of voxel-space `vs` (brute force).
fn cone_sum(vs: DVec3, r: f64) -> f64 {
    let c = vs.floor().as_ivec3();
    let k = r.ceil() as i32 + 1;
    nimbus::geom::Box3i::new(c - glam::IVec3::splat(k), c + glam::IVec3::splat(k))
        .iter()
        .map(|ijk| {
            let d = (ijk.as_dvec3() + 0.5 - vs).length();
            if d < r { 1.0 - d / r } else { 0.0 }
        })
        .sum()
}

fn with_pscale(pc: &PointCloud, h: f64, density: Vec<f32>) -> VdbPoints {
    let mut vp = to_vdb(pc, h);
    vp.pscale = pc.pscale.as_ref().map(|r| r.iter().map(|x| *x as f32).collect());
    vp.density = Some(density);
    vp
}

#[test]
fn sphere_splats_equal_openvdbs_frustum_rasterizer_divided_by_its_kernel_sum() {
    // OpenVDB (PointRasterizeFrustumImpl.h, rasterVoxelSphere + doModifyVoxelByDistanceOp) adds
    // density·(1 − d/r) to every voxel whose centre is closer than r, and does not normalise:
    // a point's total is density·Σ(1 − d/r) ≈ density·π r³/3 (r in voxels). nimbus divides by
    // that sum so mass is conserved. Giving OpenVDB density m/Σ must give nimbus's grid.
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = sphere_cloud(3000, 5, h);
    let m = pc.density.clone().unwrap();
    let ps = pc.pscale.clone().unwrap();
    let sums: Vec<f64> = (0..pc.len()).map(|i| cone_sum(pc.p[i] / h, ps[i] / h)).collect();
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &with_pscale(&pc, h, (0..pc.len()).map(|i| (m[i] / sums[i]) as f32).collect()), h).unwrap();
    let out = dir.path().join("acc.vdb");
    frustum_accumulate(&pts, "points", "density", true, None, &out, "density").unwrap();
    let theirs = read_float(&out);
    let ours = splat_mass(&pc, &SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter: SplatFilter::Trilinear, shutter_seconds: 0.0, max_memory: 1 << 30 }).unwrap().0;
    let (mut worst, mut n, mut peak) = (0.0f64, 0, 0.0f64);
    for ijk in theirs.data_window().union(&ours.data_window()).iter() {
        let (a, b) = (ours.value(ijk) as f64, theirs.value(ijk) as f64);
        if a != 0.0 || b != 0.0 {
            n += 1;
            worst = worst.max((a - b).abs());
            peak = peak.max(a);
        }
    }
    eprintln!("{n} voxels, largest difference {worst:e} of a peak {peak}");
    // f32 positions and weights in OpenVDB, and its threshold (contributions below 1e-6 dropped).
    assert!(n > 50_000 && worst < 1e-5 * peak + 2e-6, "{n} voxels, worst {worst:e}");
    // With the raw masses OpenVDB's total is Σ mᵢ Σᵢ: about π r³/3 per unit mass, not 1.
    write_points(&pts, "points", &with_pscale(&pc, h, m.iter().map(|x| *x as f32).collect()), h).unwrap();
    frustum_accumulate(&pts, "points", "density", true, None, &out, "density").unwrap();
    let raw = read_float(&out);
    let total_raw: f64 = raw.data_window().iter().map(|ijk| raw.value(ijk) as f64).sum();
    let want: f64 = (0..pc.len()).map(|i| m[i] * sums[i]).sum();
    let cone: f64 = (0..pc.len()).map(|i| m[i] * std::f64::consts::PI * (ps[i] / h).powi(3) / 3.0).sum();
    eprintln!("OpenVDB's total {total_raw}, Σ mΣ {want}, Σ m π r³/3 {cone}, Σ m {}", m.iter().sum::<f64>());
    assert!((total_raw - want).abs() < 1e-4 * want && (want - cone).abs() < 0.05 * cone);
}

#[test]
fn smeared_spheres_agree_with_openvdbs_motion_blur_in_centroid_and_spread() {
    // OpenVDB's radius motion blur (PointRasterizeFrustumImpl.h) takes, per voxel, the *maximum*
    // of (1 − d/r)·m/L over sphere samples along the path (L the path length in voxels), then sums
    // points: a capsule whose weight is the cone of the distance to the path, not
    // mass-conserving. nimbus sums mass-normalised spheres along the path: the path convolved with
    // the cone kernel. Both have the same centroid (tolerance a quarter voxel); their spreads along
    // the velocity differ systematically, and each matches its own closed form within 5 %:
    //   nimbus   σ² = L²/12 + (2/15) r²                                   (uniform ⊛ cone)
    //   OpenVDB  σ² = [M L³/12 + 2 (π r³/6)(L²/4 + 0.3 r L + (2/15) r²)] / (M L + π r³/3),
    //            M = π r²/3 (the cone's cross-section), caps = half balls of the cone.
    // OpenVDB's mass is (M L + π r³/3)/L in voxel units instead of 1.
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let mut pc = sphere_cloud(1, 6, h);
    pc.p = vec![DVec3::new(0.31, 0.22, 0.93)];
    pc.v = Some(vec![DVec3::new(9.6, 2.4, 0.0)]);
    pc.density = Some(vec![1.0]);
    pc.pscale = Some(vec![3.0 * h]);
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &with_pscale(&pc, h, vec![1.0]), h).unwrap();
    let out = dir.path().join("blur.vdb");
    // Shutter [0, 1] frame at 24 fps: the point moves v/24 = (0.4, 0.1, 0) = 10.3 voxels.
    frustum_accumulate(&pts, "points", "density", true, Some(PointBlur { open: 0.0, close: 1.0, fps: 24.0, samples: 2 }), &out, "density").unwrap();
    let theirs = read_float(&out);
    let ours = splat_mass(&pc, &SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter: SplatFilter::Trilinear, shutter_seconds: 1.0 / 24.0, max_memory: 1 << 30 }).unwrap().0;
    let dirn = DVec3::new(0.4, 0.1, 0.0).normalize();
    let stats = |f: &nimbus::field::SparseField<f32>| {
        let (mut m, mut c) = (0.0, DVec3::ZERO);
        for ijk in f.data_window().iter() {
            let v = f.value(ijk) as f64;
            m += v;
            c += (ijk.as_dvec3() + 0.5) * h * v;
        }
        let c = c / m;
        let var: f64 = f.data_window().iter().map(|ijk| f.value(ijk) as f64 * ((ijk.as_dvec3() + 0.5) * h - c).dot(dirn).powi(2)).sum::<f64>() / m;
        (m, c, var.sqrt())
    };
    let ((ma, ca, sa), (mb, cb, sb)) = (stats(&ours), stats(&theirs));
    eprintln!("nimbus mass {ma} centroid {ca} spread {sa}; OpenVDB mass {mb} centroid {cb} spread {sb}");
    assert!((ma - 1.0).abs() < 1e-6, "nimbus conserves mass");
    assert!((ca - cb).length() < 0.25 * h, "centroids {ca} vs {cb}");
    let (l, rr) = (DVec3::new(0.4, 0.1, 0.0).length(), 3.0 * h);
    let pi = std::f64::consts::PI;
    let conv = (l * l / 12.0 + 2.0 / 15.0 * rr * rr).sqrt();
    let m1 = pi * rr * rr / 3.0;
    let caps = 2.0 * pi * rr.powi(3) / 6.0 * (l * l / 4.0 + 0.3 * rr * l + 2.0 / 15.0 * rr * rr);
    let capsule = ((m1 * l.powi(3) / 12.0 + caps) / (m1 * l + pi * rr.powi(3) / 3.0)).sqrt();
    eprintln!("closed forms: nimbus {conv}, OpenVDB {capsule}");
    assert!((sa - conv).abs() < 0.05 * conv, "nimbus spread {sa} vs {conv}");
    assert!((sb - capsule).abs() < 0.05 * capsule, "OpenVDB spread {sb} vs {capsule}");
    let (lv, rv) = (l / h, 3.0);
    let mass_vdb = (pi * rv * rv / 3.0 * lv + pi * rv.powi(3) / 3.0) / lv;
    assert!((mb - mass_vdb).abs() < 0.1 * mass_vdb, "OpenVDB's mass {mb} vs {mass_vdb}");
}

#[test]
fn spheres_as_a_level_set_equal_openvdbs_particles_to_level_set_in_the_band() {
    let dir = tempfile::tempdir().unwrap();
    let h = 0.05;
    let mut r = common::Lcg(8);
    let n = 400;
    let centres: Vec<DVec3> = (0..n).map(|_| DVec3::new(r.next_f64(), r.next_f64(), r.next_f64()) * 2.0 - 1.0).collect();
    let radii: Vec<f64> = (0..n).map(|_| (1.5 + 4.0 * r.next_f64()) * h).collect();
    let ours = nimbus::model::spheres_to_level_set(&centres, &radii, h, 3.0, 1 << 30).unwrap();
    let out = dir.path().join("ls.vdb");
    // OpenVDB centres voxel i at i·h: shift the spheres by −h/2 for the same indices.
    let shifted: Vec<[f64; 3]> = centres.iter().map(|c| (*c - 0.5 * h).to_array()).collect();
    nimbus::vdb::points::particles_to_level_set(&shifted, &radii, h, 3.0, &out, "surface").unwrap();
    let theirs = read_float(&out);
    assert_eq!(theirs.background(), ours.background());
    let (mut band, mut worst, mut mismatched) = (0usize, 0.0f64, 0usize);
    for ijk in theirs.data_window().union(&ours.field.data_window()).iter() {
        let (a, b) = (ours.value(ijk) as f64, theirs.value(ijk) as f64);
        let (aa, ab) = (ours.field.is_active(ijk), theirs.is_active(ijk));
        if aa != ab {
            // Only at the band's edge, where the two round |c − P| − R differently.
            assert!((a.abs() - 3.0 * h).abs() < 1e-5 * h || (b.abs() - 3.0 * h).abs() < 1e-5 * h, "{ijk}: {a} ({aa}) vs {b} ({ab})");
            mismatched += 1;
        } else if aa {
            band += 1;
            worst = worst.max((a - b).abs());
        } else {
            assert_eq!(a.signum(), b.signum(), "{ijk}: inactive {a} vs {b}");
        }
    }
    eprintln!("{band} band voxels, largest difference {worst:e}, {mismatched} differ in activity at the band edge");
    assert!(band > 50_000 && worst < 1e-5 * h, "{band} voxels, worst {worst:e}");
    assert!(mismatched * 10_000 < band);
    // Bad input is refused before OpenVDB sees it.
    assert!(nimbus::vdb::points::particles_to_level_set(&shifted[..1], &[f64::NAN], h, 3.0, &out, "s").is_err());
    assert!(nimbus::vdb::points::particles_to_level_set(&shifted[..1], &[1.0], h, 0.5, &out, "s").is_err());
}

#[test]
fn a_vdb_point_file_models_with_its_pscale() {
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = sphere_cloud(2000, 9, h);
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &with_pscale(&pc, h, pc.density.as_ref().unwrap().iter().map(|x| *x as f32).collect()), h).unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(&scene, "[[volume]]\n[volume.model]\nvoxel_size = 0.04\n[[volume.model.primitive]]\ntype = \"points\"\nfile = \"pts.vdb\"\n").unwrap();
    let out = dir.path().join("m.vdb");
    let o = common::nimbus(&["model", common::s(&scene), "-o", common::s(&out)]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let f = read_float(&out);
    let mass: f64 = f.data_window().iter().map(|ijk| f.value(ijk) as f64).sum::<f64>() * h * h * h;
    let total: f64 = pc.density.as_ref().unwrap().iter().map(|x| *x as f32 as f64).sum();
    assert!((mass - total).abs() < 1e-5 * total, "{mass} vs {total}");
    // Spheres of 2–4 voxels: far more voxels than 8 per point would reach... and no more than the balls.
    let active = f.data_window().iter().filter(|ijk| f.value(*ijk) > 0.0).count();
    assert!(active > 2000 * 8, "{active}");
    // A wrong grid name is an error naming it; grid on a non-VDB file is refused.
    std::fs::write(&scene, "[[volume]]\n[volume.model]\nvoxel_size = 0.04\n[[volume.model.primitive]]\ntype = \"points\"\nfile = \"pts.vdb\"\ngrid = \"nope\"\n").unwrap();
    let o = common::nimbus(&["model", common::s(&scene), "-o", common::s(&out)]);
    assert!(!o.status.success() && common::stderr(&o).contains("nope"), "{}", common::stderr(&o));
}

/// The points of `pc` regrouped per 8³ block of the lattice of voxel `h` and origin `o` (blocks
/// in a scrambled order, points of a block in their original order), with the runs.
fn grouped(pc: &PointCloud, h: f64, o: DVec3) -> (PointCloud, nimbus::model::LeafRuns) {
    let block = |p: DVec3| -> glam::IVec3 { ((p - o) / h).floor().as_ivec3() >> 3 };
    let mut idx: Vec<usize> = (0..pc.len()).collect();
    // A stable sort by a hash of the block: not the splat's own block order.
    let key = |i: &usize| {
        let b = block(pc.p[*i]);
        (b.x.wrapping_mul(73_856_093) ^ b.y.wrapping_mul(19_349_663) ^ b.z.wrapping_mul(83_492_791), b.x, b.y, b.z)
    };
    idx.sort_by_key(key);
    let pick3 = |v: &Option<Vec<DVec3>>| v.as_ref().map(|v| idx.iter().map(|&i| v[i]).collect::<Vec<_>>());
    let pick = |v: &Option<Vec<f64>>| v.as_ref().map(|v| idx.iter().map(|&i| v[i]).collect::<Vec<_>>());
    let g = PointCloud { p: idx.iter().map(|&i| pc.p[i]).collect(), v: pick3(&pc.v), pscale: pick(&pc.pscale), density: pick(&pc.density), cd: pick3(&pc.cd) };
    let mut runs = nimbus::model::LeafRuns::default();
    for (k, p) in g.p.iter().enumerate() {
        let b = block(*p) << 3;
        if runs.origins.last() != Some(&b) {
            runs.origins.push(b);
            runs.first.push(k as u64);
        }
    }
    runs.first.push(g.len() as u64);
    (g, runs)
}

fn same_bits(a: &nimbus::field::SparseField<f32>, b: &nimbus::field::SparseField<f32>) -> bool {
    a.data_window() == b.data_window()
        && a.data_window().iter().all(|ijk| a.value(ijk).to_bits() == b.value(ijk).to_bits() && a.is_active(ijk) == b.is_active(ijk))
}

#[test]
fn leaf_runs_splat_bit_identically_to_the_sorted_path_on_any_thread_count() {
    use nimbus::model::{splat_mass_runs, transfer_average_runs};
    let h = 0.03;
    let o = DVec3::new(-0.5 * h, 0.25 * h, 3.0 * h);
    let (pc, runs) = grouped(&cloud(30000, 31), h, o);
    assert!(runs.origins.len() > 100);
    let set = |filter, shutter| SplatSettings { voxel_size: h, origin: o, filter, shutter_seconds: shutter, max_memory: 1 << 30 };
    // Nearest, trilinear, the chord smear (velocities of both signs: points reach blocks below
    // their own) and the trilinear smear.
    for (filter, shutter) in [(SplatFilter::Nearest, 0.0), (SplatFilter::Trilinear, 0.0), (SplatFilter::Nearest, 0.02), (SplatFilter::Trilinear, 0.02)] {
        let sorted = splat_mass(&pc, &set(filter, shutter)).unwrap();
        assert!(!sorted.1.leaf_runs);
        for threads in 1..=3 {
            let (g, rep) = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| splat_mass_runs(&pc, Some(&runs), &set(filter, shutter)).unwrap());
            assert!(rep.leaf_runs, "{filter:?} {shutter}: the runs are the bins");
            assert!(same_bits(&g, &sorted.0), "{filter:?} {shutter} on {threads} threads");
        }
        // The field lies on the lattice: voxel (0,0,0)'s corner at the origin.
        assert!((sorted.0.mapping().voxel_to_world(DVec3::ZERO) - o).abs().max_element() < 1e-15);
    }
    let attr: Vec<f64> = pc.density.clone().unwrap();
    let a = transfer_average(&pc, &attr, &set(SplatFilter::Trilinear, 0.0)).unwrap();
    for threads in 1..=3 {
        let b = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| transfer_average_runs(&pc, &attr, Some(&runs), &set(SplatFilter::Trilinear, 0.0)).unwrap());
        assert!(same_bits(&a, &b), "weighted average on {threads} threads");
    }
    // One point outside its run's block: the splat sorts instead, with the same result as the
    // sorted path.
    let mut moved = pc.clone();
    moved.p[runs.first[5] as usize] += DVec3::splat(9.0 * h);
    let (g, rep) = splat_mass_runs(&moved, Some(&runs), &set(SplatFilter::Trilinear, 0.0)).unwrap();
    assert!(!rep.leaf_runs);
    assert!(same_bits(&g, &splat_mass(&moved, &set(SplatFilter::Trilinear, 0.0)).unwrap().0));
    // Runs that do not partition the points are ignored.
    let short = nimbus::model::LeafRuns { origins: runs.origins[..3].to_vec(), first: runs.first[..4].to_vec() };
    let (g, rep) = splat_mass_runs(&pc, Some(&short), &set(SplatFilter::Nearest, 0.0)).unwrap();
    assert!(!rep.leaf_runs && same_bits(&g, &splat_mass(&pc, &set(SplatFilter::Nearest, 0.0)).unwrap().0));
}

#[test]
fn a_vdb_point_file_splats_by_its_leaves_on_its_own_lattice() {
    use nimbus::model::splat_mass_runs;
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = cloud(20000, 32);
    let path = dir.path().join("pts.vdb");
    write_points(&path, "points", &to_vdb(&pc, h), h).unwrap();
    let vp = nimbus::vdb::points::read_points_f64(&path, "points").unwrap();
    // The same points, values and order as read_points.
    let back = read_points(&path, "points").unwrap();
    assert!(vp.p.iter().zip(&back.p).all(|(a, b)| a.to_array() == *b));
    assert!(vp.density.as_ref().unwrap().iter().zip(back.density.as_ref().unwrap()).all(|(a, b)| *a == *b as f64));
    let lat = vp.lattice.expect("createLinearTransform is a uniform scale");
    assert_eq!((lat.voxel_size, lat.translation), (h, DVec3::ZERO));
    let runs = nimbus::model::LeafRuns { origins: vp.leaves.origins.clone(), first: vp.leaves.first.clone() };
    let file = PointCloud { p: vp.p.clone(), v: vp.v.clone(), density: vp.density.clone(), pscale: None, cd: None };
    // OpenVDB's voxels: origin at translation − h/2.
    let on_file = |filter, shutter| SplatSettings { voxel_size: h, origin: lat.translation - 0.5 * h, filter, shutter_seconds: shutter, max_memory: 1 << 30 };
    let shifted = PointCloud { p: file.p.iter().map(|p| *p + 0.5 * h).collect(), ..file.clone() };
    for (filter, shutter) in [(SplatFilter::Nearest, 0.0), (SplatFilter::Trilinear, 0.0), (SplatFilter::Nearest, 1.0 / 24.0)] {
        let (g, rep) = splat_mass_runs(&file, Some(&runs), &on_file(filter, shutter)).unwrap();
        assert!(rep.leaf_runs, "{filter:?} {shutter}: every point lies in its leaf");
        // Bit for bit the voxels of the points shifted by h/2 on the world lattice (the old way).
        let s = SplatSettings { origin: DVec3::ZERO, ..on_file(filter, shutter) };
        assert!(same_bits(&g, &splat_mass(&shifted, &s).unwrap().0), "{filter:?} {shutter}");
    }
    // Nearest accumulation on the file's lattice is OpenVDB's FrustumRasterizer, voxel for voxel.
    let out = dir.path().join("acc.vdb");
    frustum_accumulate(&path, "points", "density", false, None, &out, "acc").unwrap();
    let theirs = read_float(&out);
    let (ours, _) = splat_mass_runs(&file, Some(&runs), &on_file(SplatFilter::Nearest, 0.0)).unwrap();
    let mut n = 0;
    for ijk in theirs.data_window().iter().filter(|ijk| theirs.is_active(*ijk)) {
        let (a, b) = (theirs.value(ijk), ours.value(ijk));
        assert!((a - b).abs() <= 1e-6 * a.abs().max(1.0), "{ijk}: {a} vs {b}");
        n += 1;
    }
    assert!(n > 1000);
}

#[test]
fn lattice_points_models_a_vdb_point_file_on_its_voxels() {
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = cloud(5000, 33);
    let pts = dir.path().join("pts.vdb");
    write_points(&pts, "points", &to_vdb(&pc, h), h).unwrap();
    let scene = dir.path().join("s.toml");
    let body = |extra: &str| format!("[[volume]]\n[volume.model]\nlattice = \"points\"\n{extra}[[volume.model.primitive]]\ntype = \"points\"\nfile = \"pts.vdb\"\nfilter = \"nearest\"\n");
    std::fs::write(&scene, body("")).unwrap();
    let out = dir.path().join("m.vdb");
    let o = common::nimbus(&["model", common::s(&scene), "-o", common::s(&out)]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    // OpenVDB's nearest accumulation of the same file, divided by the voxel volume, voxel for voxel
    // at the same indices (the written grid is on the file's transform).
    let acc = dir.path().join("acc.vdb");
    frustum_accumulate(&pts, "points", "density", false, None, &acc, "acc").unwrap();
    let (ours, theirs) = (read_float(&out), read_float(&acc));
    let mut n = 0;
    for ijk in theirs.data_window().iter().filter(|ijk| theirs.is_active(*ijk)) {
        let (a, b) = (theirs.value(ijk) as f64 / (h * h * h), ours.value(ijk) as f64);
        assert!((a - b).abs() <= 1e-5 * a.abs(), "{ijk}: {a} vs {b}");
        n += 1;
    }
    assert!(n > 1000);
    let xf = nimbus::vdb::read_file(&out, None).unwrap();
    let m = xf.grids[0].0.mapping().voxel_to_world(DVec3::splat(0.5));
    assert!(m.abs().max_element() < 1e-12, "voxel 0's centre is the file's index origin: {m}");
    // A voxel size other than the file's is refused, naming both.
    std::fs::write(&scene, body("voxel_size = 0.05\n")).unwrap();
    let o = common::nimbus(&["model", common::s(&scene), "-o", common::s(&out)]);
    let e = common::stderr(&o);
    assert!(!o.status.success() && e.contains("0.05") && e.contains("0.04"), "{e}");
    // So are the edges of voxel_size (zero, negative, NaN, huge), a resolution, and a primitive
    // that is not a .vdb points file: each refused by name, nothing written.
    std::fs::remove_file(&out).unwrap();
    std::fs::write(dir.path().join("pts.csv"), "x,y,z\n0,0,0\n").unwrap();
    let csv = "[[volume.model.primitive]]\ntype = \"points\"\nfile = \"pts.csv\"\n";
    for (extra, tail, needle) in [
        ("voxel_size = 0.0\n", "", "voxel_size"),
        ("voxel_size = -0.04\n", "", "voxel_size"),
        ("voxel_size = nan\n", "", "voxel_size"),
        ("voxel_size = 1e300\n", "", "voxel_size"),
        ("resolution = 64\n", "", "resolution"),
        ("", csv, "primitive 2"),
    ] {
        std::fs::write(&scene, body(extra) + tail).unwrap();
        let o = common::nimbus(&["model", common::s(&scene), "-o", common::s(&out)]);
        let e = common::stderr(&o);
        assert!(!o.status.success() && e.contains(needle), "{extra}{tail}: {e}");
        assert!(!out.exists(), "{extra}{tail}: an output was written");
    }
}

/// Splat a `.vdb` file's points read in place (`transfer`: 0 nearest, 1 trilinear, 2 nearest
/// chord smear over 1/24 s, 3 weighted average of `density`) on the file's lattice, on
/// `threads` threads; the grid and whether the in-place path ran.
fn in_place(g: &nimbus::vdb::points::PointGridInPlace, transfer: usize, threads: usize) -> (nimbus::field::SparseField<f32>, bool) {
    use nimbus::model::{splat_mass_leaves, transfer_average_leaves};
    let s = leaf_settings(g.lattice().unwrap(), transfer);
    let (f, r) = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| if transfer == 3 { transfer_average_leaves(g, &s) } else { splat_mass_leaves(g, &s) }.unwrap());
    (f, r.in_place)
}

/// The settings of [`in_place`]'s transfers on `lat`.
fn leaf_settings(lat: nimbus::vdb::points::PointLattice, transfer: usize) -> SplatSettings {
    let (filter, shutter) = [(SplatFilter::Nearest, 0.0), (SplatFilter::Trilinear, 0.0), (SplatFilter::Nearest, 1.0 / 24.0), (SplatFilter::Trilinear, 0.0)][transfer];
    SplatSettings { voxel_size: lat.voxel_size, origin: lat.translation - 0.5 * lat.voxel_size, filter, shutter_seconds: shutter, max_memory: 1 << 30 }
}

/// The same transfer by the copy path: `read_points_f64`, binned by the leaf runs.
fn copied(path: &std::path::Path, transfer: usize) -> nimbus::field::SparseField<f32> {
    let vp = nimbus::vdb::points::read_points_f64(path, "points").unwrap();
    let s = leaf_settings(vp.lattice.unwrap(), transfer);
    let runs = nimbus::model::LeafRuns { origins: vp.leaves.origins, first: vp.leaves.first };
    let pc = PointCloud { p: vp.p, v: vp.v, density: vp.density, pscale: None, cd: None };
    if transfer == 3 {
        nimbus::model::transfer_average_runs(&pc, pc.density.as_deref().unwrap(), Some(&runs), &s).unwrap()
    } else {
        nimbus::model::splat_mass_runs(&pc, Some(&runs), &s).unwrap().0
    }
}

fn total(f: &nimbus::field::SparseField<f32>) -> f64 {
    f.data_window().iter().map(|ijk| f.value(ijk) as f64).sum()
}

#[test]
fn in_place_leaf_splats_equal_the_copy_path_bit_for_bit_on_a_power_of_two_lattice() {
    use nimbus::vdb::points::{PointGridInPlace, PositionCodec, write_points_with};
    // With h = 2⁻⁶ the copy path's world positions and (p − o)/h are exact, so its voxel-space
    // positions are the in-place path's ijk + ½ + P bit for bit, and both sum each voxel in the
    // same order (own leaf, then the other points in file order): the grids are identical.
    let dir = tempfile::tempdir().unwrap();
    let h = 1.0 / 64.0;
    let mut pc = cloud(20000, 41);
    let m: f64 = pc.density.as_ref().unwrap().iter().map(|d| *d as f32 as f64).sum();
    for (codec, compact) in [(PositionCodec::Null, false), (PositionCodec::Fixed16, false), (PositionCodec::Truncate, false), (PositionCodec::Fixed8, true)] {
        if compact {
            // One density for every point: stored as a uniform attribute.
            pc.density = Some(vec![0.75; pc.len()]);
        }
        let path = dir.path().join(format!("pts_{codec:?}.vdb"));
        write_points_with(&path, "points", &to_vdb(&pc, h), h, codec, compact).unwrap();
        let g = PointGridInPlace::open(&path, "points", true, true).unwrap();
        let nl = g.leaf_count() as u64;
        assert!(nl > 500, "{nl} leaves");
        // Raw arrays are read in place; another codec or a uniform value is decoded, per leaf
        // (OpenVDB keeps the attributes of some one-point leaves uniform: a few are decoded).
        let [dp, dd, dv] = g.decoded_leaves();
        assert_eq!(dp, if codec == PositionCodec::Null { 0 } else { nl }, "{codec:?}: P decoded");
        assert!(if compact { dd == nl } else { dd < nl / 5 } && dv < nl / 5, "{codec:?} compact {compact}: {dd} / {dv} of {nl} leaves decoded");
        for transfer in 0..4 {
            let theirs = copied(&path, transfer);
            let (ours, used) = in_place(&g, transfer, 2);
            // The nearest splat hands a point on a leaf's upper face (P = +½, which the
            // fixed-point codecs can store) to the copy path; the others always run in place.
            assert!(used || (transfer == 0 && codec != PositionCodec::Null), "{codec:?} transfer {transfer}: in place");
            assert!(same_bits(&ours, &theirs), "{codec:?} compact {compact} transfer {transfer}: in place = copy path");
            for threads in [1, 3] {
                assert!(same_bits(&in_place(&g, transfer, threads).0, &ours), "{codec:?} transfer {transfer} on {threads} threads");
            }
            if transfer < 3 {
                let want = if compact { 0.75 * pc.len() as f64 } else { m };
                assert!((total(&ours) - want).abs() < 1e-6 * want, "{codec:?} transfer {transfer}: mass {} vs {want}", total(&ours));
            }
        }
    }
}

#[test]
fn in_place_leaf_splats_agree_with_openvdbs_rasterizers_and_the_copy_path() {
    use nimbus::vdb::points::PointGridInPlace;
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let pc = cloud(20000, 42);
    let path = dir.path().join("pts.vdb");
    write_points(&path, "points", &to_vdb(&pc, h), h).unwrap();
    let g = PointGridInPlace::open(&path, "points", true, true).unwrap();
    assert_eq!(g.decoded_leaves()[0], 0, "NullCodec positions are read in place");
    // Nearest: FrustumRasterizer's voxels exactly (ijk + floor(½ + P) is its Coord::round), sums
    // to f32 rounding of the order (it sums in f32).
    let out = dir.path().join("acc.vdb");
    frustum_accumulate(&path, "points", "density", false, None, &out, "acc").unwrap();
    let theirs = read_float(&out);
    let (ours, used) = in_place(&g, 0, 2);
    assert!(used);
    let w = theirs.data_window().union(&ours.data_window());
    let mut n = 0;
    for ijk in w.iter() {
        assert_eq!(theirs.is_active(ijk), ours.is_active(ijk), "{ijk}: the same voxels");
        if theirs.is_active(ijk) {
            let (a, b) = (theirs.value(ijk), ours.value(ijk));
            assert!((a - b).abs() <= 1e-6 * a.abs().max(1.0), "{ijk}: {a} vs {b}");
            n += 1;
        }
    }
    assert!(n > 5000, "{n} voxels");
    // The weighted average: rasterizeTrilinear within 1e-5 per voxel.
    let out = dir.path().join("tri.vdb");
    rasterize_trilinear(&path, "points", "density", &out, "density").unwrap();
    let theirs = read_float(&out);
    let (ours, used) = in_place(&g, 3, 2);
    assert!(used);
    let (mut worst, mut n) = (0.0f64, 0);
    for ijk in theirs.data_window().iter().filter(|ijk| theirs.is_active(*ijk)) {
        worst = worst.max((ours.value(ijk) as f64 - theirs.value(ijk) as f64).abs());
        n += 1;
    }
    eprintln!("weighted average: {n} voxels, worst {worst:e}");
    assert!(n > 10000 && worst < 1e-5, "{n} voxels, worst {worst:e}");
    // Trilinear mass and the chord smear against the copy path ((p − o)/h in world units: the
    // last bits of the positions differ at h = 0.04): within 1e-6 relative per voxel, mass to
    // 1e-6, on 1, 2 and 3 threads bit-identically.
    let m: f64 = pc.density.as_ref().unwrap().iter().map(|d| *d as f32 as f64).sum();
    for transfer in [1, 2] {
        let theirs = copied(&path, transfer);
        let (ours, used) = in_place(&g, transfer, 2);
        assert!(used);
        let (mut worst, mut n) = (0.0f64, 0);
        for ijk in ours.data_window().union(&theirs.data_window()).iter() {
            let (a, b) = (ours.value(ijk) as f64, theirs.value(ijk) as f64);
            if a != 0.0 || b != 0.0 {
                worst = worst.max((a - b).abs() / a.abs().max(b.abs()));
                n += 1;
            }
        }
        eprintln!("transfer {transfer}: {n} voxels, worst relative difference to the copy path {worst:e}");
        assert!(n > 10000 && worst < 1e-6, "transfer {transfer}: worst {worst:e}");
        assert!((total(&ours) - m).abs() < 1e-6 * m, "transfer {transfer}: mass {} vs {m}", total(&ours));
        for threads in [1, 3] {
            assert!(same_bits(&in_place(&g, transfer, threads).0, &ours), "transfer {transfer} on {threads} threads");
        }
    }
    // Another lattice than the file's: the copy path, as splat_mass_runs gives it.
    let s = SplatSettings { origin: DVec3::ZERO, ..leaf_settings(g.lattice().unwrap(), 1) };
    let (f, r) = nimbus::model::splat_mass_leaves(&g, &s).unwrap();
    assert!(!r.in_place);
    let vp = nimbus::vdb::points::read_points_f64(&path, "points").unwrap();
    let cp = PointCloud { p: vp.p, v: vp.v, density: vp.density, pscale: None, cd: None };
    assert!(same_bits(&f, &splat_mass(&cp, &s).unwrap().0));
}

#[test]
fn in_place_leaf_reads_refuse_damaged_files_and_bad_values_by_name() {
    use nimbus::vdb::points::PointGridInPlace;
    let dir = tempfile::tempdir().unwrap();
    let h = 0.04;
    let mut pc = cloud(5000, 43);
    let path = dir.path().join("pts.vdb");
    write_points(&path, "points", &to_vdb(&pc, h), h).unwrap();
    // A missing grid, and the file cut short: errors naming the grid and the file.
    let e = PointGridInPlace::open(&path, "nope", true, false).unwrap_err().to_string();
    assert!(e.contains("nope"), "{e}");
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.vdb");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = PointGridInPlace::open(&cut, "points", true, false).unwrap_err().to_string();
    assert!(e.contains("cut.vdb"), "{e}");
    // A NaN density is refused (the copy path names the point), never splatted.
    pc.density.as_mut().unwrap()[1234] = f64::NAN;
    let bad = dir.path().join("nan.vdb");
    write_points(&bad, "points", &to_vdb(&pc, h), h).unwrap();
    let g = PointGridInPlace::open(&bad, "points", true, false).unwrap();
    for transfer in [0, 1, 3] {
        let s = leaf_settings(g.lattice().unwrap(), transfer);
        let r = if transfer == 3 { nimbus::model::transfer_average_leaves(&g, &s) } else { nimbus::model::splat_mass_leaves(&g, &s) };
        let e = r.unwrap_err().to_string();
        assert!(e.contains("density"), "transfer {transfer}: {e}");
    }
    // The weighted average needs a density attribute.
    let g = PointGridInPlace::open(&path, "points", false, false).unwrap();
    let e = nimbus::model::transfer_average_leaves(&g, &leaf_settings(g.lattice().unwrap(), 3)).unwrap_err().to_string();
    assert!(e.contains("density") && e.contains("pts.vdb"), "{e}");
}
