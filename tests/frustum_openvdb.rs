//! Splats into a frustum buffer cross-checked against OpenVDB's `points::FrustumRasterizer` with
//! the buffer's own frustum transform (issue 11), accumulate mode, with and without velocity
//! motion blur.
//!
//! What OpenVDB accumulates (`points/impl/PointRasterizeFrustumImpl.h`): without `useRadius` each
//! point adds its attribute to the one voxel `Coord::round(worldToIndex(P))` — a *mass per
//! voxel*; with velocity motion blur the index-space path between the motion samples is walked by
//! a DDA and each voxel gets the attribute × (path length in it / whole path length); every
//! contribution ≤ `threshold` (1e-6) is dropped. `scaleByVoxelVolume` divides by
//! `voxelSize(ijk).product()`, the product of the lengths of the three forward index steps from the
//! voxel centre — not the Jacobian determinant. nimbus stores density = mass / `|det J|`, so like
//! is compared with like as mass: nimbus density × `voxel_volume` against OpenVDB's unscaled sum.

mod common;

use glam::{DVec3, IVec3};
use nimbus::camera::{Camera, Projection};
use nimbus::field::{Block, SparseField};
use nimbus::geom::disc_to_cont3;
use nimbus::mapping::{FrustumMapping, ZDistribution};
use nimbus::model::PointCloud;
use nimbus::model::SplatFilter;
use nimbus::model::frustum::{FramePadding, FrustumBuffer, splat_mass_frustum};
use nimbus::vdb::points::{FrustumAccumulate, PointBlur, VdbPoints, frustum_accumulate_into, read_points, write_points};
use std::collections::HashMap;

/// Shutter of the blurred runs: frames [0, 1] at 24 fps.
const FPS: f32 = 24.0;

fn map() -> FrustumMapping {
    let c = Camera::look_at(DVec3::new(0.0, 1.0, 8.0), DVec3::new(0.0, 0.5, 0.0), DVec3::Y, Projection::Perspective { fov_x_deg: 50.0 }, 64.0 / 36.0, 0.1, 100.0).unwrap();
    let b = FrustumBuffer { xy_multiplier: 1.0, z_slices: 48, distribution: ZDistribution::Uniform, padding: FramePadding::Pixels(0.0), near: Some(4.0), far: Some(14.0) };
    b.mapping(&c, [64, 36], None).unwrap()
}

/// Points in and around the frustum (some beyond its sides and depth range), as OpenVDB stores
/// them: written as a PointDataGrid and read back, so both sides see the same f64 positions.
fn points(dir: &std::path::Path, n: usize) -> (std::path::PathBuf, PointCloud) {
    let mut r = common::Lcg(11);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * r.next_f64();
    let mut vp = VdbPoints::default();
    let (mut m, mut v) = (Vec::new(), Vec::new());
    for _ in 0..n {
        vp.p.push([u(-3.5, 3.5), u(-1.5, 3.0), u(-6.5, 4.5)]);
        m.push(u(0.5, 1.5) as f32);
        v.push([u(-8.0, 8.0) as f32, u(-4.0, 4.0) as f32, u(-30.0, 30.0) as f32]);
    }
    vp.density = Some(m);
    vp.v = Some(v);
    let path = dir.join("pts.vdb");
    write_points(&path, "points", &vp, 0.05).unwrap();
    let back = read_points(&path, "points").unwrap();
    let pc = PointCloud {
        p: back.p.iter().map(|p| DVec3::from_array(*p)).collect(),
        v: back.v.as_ref().map(|v| v.iter().map(|x| glam::Vec3::from_array(*x).as_dvec3()).collect()),
        pscale: None,
        density: back.density.as_ref().map(|d| d.iter().map(|x| *x as f64).collect()),
        cd: None,
    };
    (path, pc)
}

/// Stored (nonzero) voxels of a field.
fn voxels(f: &SparseField<f32>) -> HashMap<IVec3, f64> {
    let mut out = HashMap::new();
    for (bc, b) in f.blocks() {
        if let Block::Dense(d) = b {
            for (n, v) in d.values.iter().enumerate() {
                if *v != 0.0 {
                    out.insert((bc << 3) + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32), *v as f64);
                }
            }
        }
    }
    out
}

/// nimbus's frustum splat as mass per voxel (density × world volume at the voxel centre).
fn native_mass(pc: &PointCloud, m: &FrustumMapping, shutter: f64) -> HashMap<IVec3, f64> {
    let (f, _) = splat_mass_frustum(pc, m, SplatFilter::Nearest, shutter, 1 << 30).unwrap();
    voxels(&f).into_iter().map(|(ijk, d)| (ijk, d * m.voxel_volume(m.voxel_to_world(disc_to_cont3(ijk))))).collect()
}

fn openvdb(dir: &std::path::Path, pts: &std::path::Path, m: &FrustumMapping, opts: FrustumAccumulate, name: &str) -> (HashMap<IVec3, f64>, nimbus::mapping::Mapping) {
    let f = nimbus::vdb::frustum_to_vdb(m).unwrap();
    let out = dir.join(format!("{name}.vdb"));
    frustum_accumulate_into(pts, "points", "density", &f, opts, &out, "density").unwrap();
    let g = nimbus::vdb::read_file(&out, None).unwrap();
    let field = g.grids[0].0.as_float().unwrap().clone();
    let mapping = field.mapping().clone();
    (voxels(&field), mapping)
}

/// The voxels the voxel-space segment `a → b` crosses, with the fraction of its length in each
/// (exact: the segment is cut at every integer plane it crosses).
fn segment_shares(a: DVec3, b: DVec3, mut f: impl FnMut(IVec3, f64)) {
    let d = b - a;
    let mut ts = vec![0.0, 1.0];
    for k in 0..3 {
        if d[k] != 0.0 {
            let (lo, hi) = (a[k].min(b[k]), a[k].max(b[k]));
            let mut x = lo.floor() + 1.0;
            while x < hi {
                ts.push((x - a[k]) / d[k]);
                x += 1.0;
            }
        }
    }
    ts.sort_by(f64::total_cmp);
    for w in ts.windows(2) {
        if w[1] > w[0] {
            f((a + d * (0.5 * (w[0] + w[1]))).floor().as_ivec3(), w[1] - w[0]);
        }
    }
}

#[test]
fn static_points_accumulate_into_the_same_frustum_voxels_as_openvdb() {
    let dir = tempfile::tempdir().unwrap();
    let m = map();
    let (pts, pc) = points(dir.path(), 30000);
    let ours = native_mass(&pc, &m, 0.0);
    let (theirs, their_map) = openvdb(dir.path(), &pts, &m, FrustumAccumulate::default(), "acc");
    // OpenVDB's grid comes back on the same frustum.
    let probe = m.voxel_to_world(DVec3::new(20.3, 11.7, 30.2));
    assert!((their_map.world_to_voxel(probe) - DVec3::new(20.3, 11.7, 30.2)).length() < 1e-9);
    let e = m.extents();
    let (mut worst, mut inside, mut outside) = (0.0f64, 0, 0);
    for (ijk, b) in &theirs {
        if !e.contains(*ijk) {
            // OpenVDB does not clip unless asked; nimbus's buffer stops at its extents.
            outside += 1;
            assert!(!ours.contains_key(ijk));
            continue;
        }
        inside += 1;
        let a = ours.get(ijk).copied().unwrap_or(0.0);
        worst = worst.max((a - b).abs() / b.abs());
    }
    assert!(ours.keys().all(|k| theirs.contains_key(k)), "every nimbus voxel is an OpenVDB voxel");
    eprintln!("{inside} voxels inside the buffer, {outside} outside, largest relative mass difference {worst:e}");
    // The same voxels get the same masses; only f32 storage (density × volume) and summation order differ.
    assert!(inside > 10000 && outside > 100 && worst < 1e-5, "{inside} / {outside} voxels, worst {worst:e}");

    // scaleByVoxelVolume divides by OpenVDB's voxelSize(ijk).product() — forward index steps from
    // the centre — which exceeds |det J| off the view axis (slanted columns): the systematic
    // difference between OpenVDB's and nimbus's densities is exactly |det J| / Π|steps| ≤ 1.
    let (scaled, _) = openvdb(dir.path(), &pts, &m, FrustumAccumulate { scale_by_voxel_volume: true, ..Default::default() }, "scaled");
    let (mut worst, mut lo_ratio) = (0.0f64, 1.0f64);
    for (ijk, d) in scaled.iter().filter(|(k, _)| e.contains(**k)) {
        let c = disc_to_cont3(*ijk);
        let w = m.voxel_to_world(c);
        let prod: f64 = (0..3).map(|k| (m.voxel_to_world(c + DVec3::AXES[k]) - w).length()).product();
        let det = m.voxel_volume(w);
        let native_density = ours[ijk] / det;
        lo_ratio = lo_ratio.min(det / prod);
        worst = worst.max((native_density * det / prod - d).abs() / d);
    }
    eprintln!("OpenVDB density = nimbus density × |det J| / Π|steps| to {worst:e}; that ratio reaches {lo_ratio:.4}");
    assert!(worst < 1e-5 && lo_ratio < 0.95 && lo_ratio > 0.8, "worst {worst:e}, ratio {lo_ratio}");

    // clip_to_frustum drops everything outside the frustum's bbox, and nothing inside it.
    let (clipped, _) = openvdb(dir.path(), &pts, &m, FrustumAccumulate { clip_to_frustum: true, ..Default::default() }, "clip");
    let f = nimbus::vdb::frustum_to_vdb(&m).unwrap();
    let (lo, hi) = (f.bbox_min.floor().as_ivec3(), f.bbox_max.ceil().as_ivec3());
    assert!(clipped.keys().all(|k| k.cmpge(lo).all() && k.cmple(hi).all()));
    let kept = theirs.iter().filter(|(k, _)| k.cmpge(lo).all() && k.cmple(hi).all());
    let (mut n, mut worst) = (0, 0.0f64);
    for (k, v) in kept {
        n += 1;
        worst = worst.max(clipped.get(k).map_or(f64::INFINITY, |c| (c - v).abs() / v));
    }
    eprintln!("clipped: {} voxels of {n} inside the clip box, worst {worst:e}", clipped.len());
    assert!(n == clipped.len() && worst < 1e-5, "{n} vs {}, worst {worst:e}", clipped.len());
}

#[test]
fn blurred_points_agree_with_openvdbs_velocity_motion_blur_per_voxel() {
    let dir = tempfile::tempdir().unwrap();
    let m = map();
    let (pts, pc) = points(dir.path(), 4000);
    let shutter = 1.0 / FPS as f64;
    let ours = native_mass(&pc, &m, shutter);
    // Two motion samples: OpenVDB walks the straight index-space chord, as nimbus smears.
    let blur = PointBlur { open: 0.0, close: 1.0, fps: FPS, samples: 2 };
    let (theirs, _) = openvdb(dir.path(), &pts, &m, FrustumAccumulate { blur: Some(blur), ..Default::default() }, "blur");
    // The exact smear: each point's mass shared by the length of its voxel-space chord in each
    // voxel, which nimbus's nearest smear (a DDA) now is too, to f32 rounding. `tol` is the old
    // sub-sampling bound (1/N of the point's mass per voxel, N = ⌈chord / ½ voxel⌉), kept to show
    // the count of smeared points.
    let e = m.extents();
    let (mut exact, mut tol) = (HashMap::<IVec3, f64>::new(), HashMap::<IVec3, f64>::new());
    let (v, mass) = (pc.v.as_ref().unwrap(), pc.density.as_ref().unwrap());
    let mut blurred = 0;
    for i in 0..pc.len() {
        let (p0, p1) = (pc.p[i], pc.p[i] + v[i] * shutter);
        if m.world_to_projective(p0).1 <= 1e-12 || m.world_to_projective(p1).1 <= 1e-12 {
            continue;
        }
        let (a, b) = (m.world_to_voxel(p0), m.world_to_voxel(p1));
        let n = ((b - a).length() / 0.5).ceil().max(1.0);
        blurred += (n > 4.0) as usize;
        segment_shares(a, b, |ijk, share| {
            if e.contains(ijk) {
                *exact.entry(ijk).or_default() += mass[i] * share;
                *tol.entry(ijk).or_default() += mass[i] / n;
            }
        });
    }
    let (mut vdb_worst, mut ours_worst, mut pair_worst, mut l1, mut total) = (0.0f64, 0.0f64, 0.0f64, 0.0, 0.0);
    for (ijk, x) in &exact {
        let (a, b) = (ours.get(ijk).copied().unwrap_or(0.0), theirs.get(ijk).copied().unwrap_or(0.0));
        // OpenVDB is the exact smear to f32 and its 1e-6 threshold on each contribution.
        vdb_worst = vdb_worst.max((b - x).abs() / x.max(1e-2));
        ours_worst = ours_worst.max((a - x).abs() / x.max(1e-2));
        pair_worst = pair_worst.max((a - b).abs() / x.max(1e-2));
        l1 += (a - b).abs();
        total += b;
    }
    // No voxel of either side lies outside the exact smear.
    assert!(ours.keys().all(|k| exact.contains_key(k)));
    assert!(theirs.iter().filter(|(k, _)| e.contains(**k)).all(|(k, v)| exact.contains_key(k) || *v < 1e-5));
    eprintln!(
        "{} voxels, {blurred} points smeared over > 2 voxels; OpenVDB vs exact {vdb_worst:e}, nimbus vs exact {ours_worst:e}, nimbus vs OpenVDB {pair_worst:e} (relative, floor 1e-2), L1 difference {:.4} of the mass",
        exact.len(),
        l1 / total
    );
    assert!(exact.len() > 10000 && blurred > 2000, "{} voxels, {blurred} smeared", exact.len());
    assert!(vdb_worst < 1e-3, "OpenVDB's blur is the exact chord smear: {vdb_worst:e}");
    assert!(ours_worst < 1e-5 && pair_worst < 1e-3 && l1 / total < 1e-3, "nimbus is the exact chord smear: {ours_worst:e}, {pair_worst:e}, L1 {:e}", l1 / total);
    assert!(tol.len() == exact.len());
}

fn model_scene(frustum: &str, filter: &str, shutter: f64) -> String {
    format!(
        "[camera]\ntranslate = [0.0, 1.0, 8.0]\nlookat = [0.0, 0.5, 0.0]\nfov = 50.0\n\
         [[volume]]\n[volume.model]\n{frustum}\n\
         [[volume.model.primitive]]\ntype = \"sphere_instancer\"\ncenter = [0.3, 0.6, -1.0]\nradius = 2.0\ncount = 20000\nmass = 50.0\nseed = 3\n\
         filter = \"{filter}\"\nvelocity = [4.0, 1.0, -12.0]\nshutter_seconds = {shutter}\n\
         [render]\nres = [64, 36]\n"
    )
}

/// Density per stored voxel and the world mass of a `nimbus model` output.
fn modeled(path: &std::path::Path) -> (HashMap<IVec3, f64>, f64) {
    let f = nimbus::vdb::read_file(path, None).unwrap();
    let g = f.grids[0].0.as_float().unwrap();
    let nimbus::mapping::Mapping::Frustum(m) = g.mapping() else { panic!("not a frustum") };
    let v = voxels(g);
    let mass = v.iter().map(|(ijk, d)| d * m.voxel_volume(m.voxel_to_world(disc_to_cont3(*ijk)))).sum();
    (v, mass)
}

#[test]
fn nimbus_model_engine_openvdb_splats_points_like_the_native_engine() {
    let dir = tempfile::tempdir().unwrap();
    let fr = "[volume.model.frustum]\nz_slices = 64\ndistribution = \"uniform\"\npadding_pixels = 2";
    for shutter in [0.0, 0.05] {
        let scene = dir.path().join("s.toml");
        std::fs::write(&scene, model_scene(fr, "nearest", shutter)).unwrap();
        let mut out = Vec::new();
        for engine in ["native", "openvdb"] {
            let o = dir.path().join(format!("{engine}.vdb"));
            let r = common::nimbus(&["model", common::s(&scene), "-o", common::s(&o), "--engine", engine]);
            assert!(r.status.success(), "{engine}: {}", common::stderr(&r));
            out.push(modeled(&o));
        }
        // The points' velocity (negative components) becomes the buffer's `v` channel.
        let names: Vec<String> = nimbus::vdb::read_file(&dir.path().join("native.vdb"), None).unwrap().grids.iter().map(|(g, _)| g.name.clone()).collect();
        assert!(names.contains(&"v".to_string()), "{names:?}");
        let ((a, ma), (b, mb)) = (&out[0], &out[1]);
        let (mut worst, mut l1) = (0.0f64, 0.0);
        for k in a.keys().chain(b.keys()) {
            let (x, y) = (a.get(k).copied().unwrap_or(0.0), b.get(k).copied().unwrap_or(0.0));
            worst = worst.max((x - y).abs() / x.abs().max(y.abs()));
            l1 += (x - y).abs();
        }
        let l1 = l1 / a.values().sum::<f64>();
        eprintln!("shutter {shutter}: {} / {} voxels, mass {ma} vs {mb}, worst relative {worst:e}, L1 {l1:.4}", a.len(), b.len());
        assert!(a.len() > 2000 && (ma / mb - 1.0).abs() < 1e-3, "mass {ma} vs {mb}");
        if shutter == 0.0 {
            // Same voxels, same densities (f32 sums in a different order).
            assert!(a.len() == b.len() && worst < 1e-5, "worst {worst:e}");
        } else {
            // The smear: both engines are the exact chord smear (per voxel in
            // blurred_points_agree_with_openvdbs_velocity_motion_blur_per_voxel).
            assert!(l1 < 1e-3, "L1 {l1}");
        }
    }
    // Points that all miss the buffer (far beside the frame, a sphere sets near/far) splat nothing
    // on either engine.
    let side = model_scene(fr, "nearest", 0.0).replace("center = [0.3, 0.6, -1.0]", "center = [60.0, 0.6, -1.0]")
        + "[[volume.model.primitive]]\ntype = \"sphere\"\ncenter = [0.0, 0.5, 0.0]\nradius = 1.0\n";
    let scene = dir.path().join("side.toml");
    std::fs::write(&scene, side).unwrap();
    let mut masses = Vec::new();
    for engine in ["native", "openvdb"] {
        let o = dir.path().join(format!("side_{engine}.vdb"));
        let r = common::nimbus(&["model", common::s(&scene), "-o", common::s(&o), "--engine", engine]);
        assert!(r.status.success(), "{engine}: {}", common::stderr(&r));
        masses.push(modeled(&o).1);
    }
    assert!(masses[0] > 1.0 && (masses[0] / masses[1] - 1.0).abs() < 1e-9, "{masses:?}");
    // What the OpenVDB engine cannot do is refused, naming the setting to change.
    for (frustum, filter, want) in [
        (fr, "trilinear", "filter = \"nearest\""),
        ("[volume.model.frustum]\nz_slices = 64\ndistribution = \"depth\"", "nearest", "distribution = \"uniform\""),
        ("voxel_size = 0.1", "nearest", "frustum buffers only"),
    ] {
        let scene = dir.path().join("bad.toml");
        std::fs::write(&scene, model_scene(frustum, filter, 0.0)).unwrap();
        let r = common::nimbus(&["model", common::s(&scene), "-o", common::s(&dir.path().join("bad.vdb")), "--engine", "openvdb"]);
        let e = common::stderr(&r);
        assert!(r.status.code() == Some(2) && e.contains(want) && e.contains("primitive 1"), "{e}");
        assert!(!dir.path().join("bad.vdb").exists());
    }
}
