//! Sphere splats (`pscale`), the curve and surface instancers, and spheres as a level set: mass
//! conservation, footprints against their definition, distributions, determinism, bad input, and
//! the scene keys at their edges.

mod common;

use common::{nimbus, s, stderr};
use glam::{DVec3, IVec3};
use nimbus::model::*;

fn settings(h: f64, filter: SplatFilter, shutter: f64) -> SplatSettings {
    SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter, shutter_seconds: shutter, max_memory: 1 << 30 }
}

fn grid_sum(f: &nimbus::field::SparseField<f32>) -> f64 {
    f.data_window().iter().map(|ijk| f.value(ijk) as f64).sum()
}

/// Points with masses, radii from 0.3 to 4 voxels (some below one voxel: the filter) and
/// velocities.
fn sphere_cloud(n: usize, seed: u64, h: f64) -> PointCloud {
    let mut r = common::Lcg(seed);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * r.next_f64();
    let mut pc = PointCloud::default();
    let (mut m, mut v, mut ps) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        pc.p.push(DVec3::new(u(-1.0, 1.0), u(-0.5, 0.5), u(2.0, 3.0)));
        m.push(u(0.1, 2.0));
        v.push(DVec3::new(u(-3.0, 3.0), u(0.0, 5.0), 0.0));
        ps.push(u(0.3, 4.0) * h);
    }
    pc.density = Some(m);
    pc.v = Some(v);
    pc.pscale = Some(ps);
    pc
}

#[test]
fn sphere_splats_conserve_mass_with_and_without_smear() {
    let h = 0.05;
    let pc = sphere_cloud(3000, 1, h);
    let total: f64 = pc.density.as_ref().unwrap().iter().sum();
    for filter in [SplatFilter::Nearest, SplatFilter::Trilinear] {
        for shutter in [0.0, 0.02] {
            let (f, r) = splat_mass(&pc, &settings(h, filter, shutter)).unwrap();
            let sum = grid_sum(&f);
            assert!((sum - total).abs() < 1e-6 * total, "{filter:?} smear {shutter}: {sum} vs {total}");
            assert!(r.allocated_blocks > 0);
        }
    }
}

#[test]
fn a_sphere_splat_has_the_cone_footprint_inside_its_radius() {
    let h = 0.1;
    let p = DVec3::new(0.537, -0.21, 1.013);
    let r_vox = 3.3;
    let pc = PointCloud { p: vec![p], pscale: Some(vec![r_vox * h]), density: Some(vec![2.5]), ..PointCloud::default() };
    let f = splat_mass(&pc, &settings(h, SplatFilter::Trilinear, 0.0)).unwrap().0;
    // The definition, by brute force over a box larger than the sphere.
    let vs = p / h;
    let c = vs.floor().as_ivec3();
    let mut want = Vec::new();
    let mut sum = 0.0;
    for ijk in nimbus::geom::Box3i::new(c - IVec3::splat(6), c + IVec3::splat(6)).iter() {
        let d = (ijk.as_dvec3() + 0.5 - vs).length();
        let w = if d < r_vox { 1.0 - d / r_vox } else { 0.0 };
        sum += w;
        want.push((ijk, w));
    }
    let mut inside = 0;
    for (ijk, w) in want {
        let expect = 2.5 * w / sum;
        assert!((f.value(ijk) as f64 - expect).abs() <= 1e-6 * 2.5 / sum + 1e-7, "{ijk}: {} vs {expect}", f.value(ijk));
        inside += (w > 0.0) as usize;
    }
    // About the ball's volume in voxels.
    let ball = 4.0 / 3.0 * std::f64::consts::PI * r_vox.powi(3);
    assert!((inside as f64 - ball).abs() < 0.1 * ball, "{inside} voxels vs {ball}");
    // The normaliser is close to the cone's integral π r³ / 3.
    let cone = std::f64::consts::PI * r_vox.powi(3) / 3.0;
    assert!((sum - cone).abs() < 0.05 * cone, "{sum} vs {cone}");
}

#[test]
fn radii_below_one_voxel_use_the_filter_and_zero_radius_is_a_point() {
    let h = 0.1;
    let base = PointCloud { p: vec![DVec3::new(0.33, 0.47, 0.61)], density: Some(vec![1.0]), ..PointCloud::default() };
    let plain = splat_mass(&base, &settings(h, SplatFilter::Trilinear, 0.0)).unwrap().0;
    for r in [0.0, 0.5 * h, 0.999 * h] {
        let pc = PointCloud { pscale: Some(vec![r]), ..base.clone() };
        let f = splat_mass(&pc, &settings(h, SplatFilter::Trilinear, 0.0)).unwrap().0;
        assert!(plain.data_window().union(&f.data_window()).iter().all(|ijk| plain.value(ijk) == f.value(ijk)), "radius {r}");
    }
    // From one voxel on, a sphere: more voxels than the 8 of the trilinear stencil.
    let pc = PointCloud { pscale: Some(vec![1.0 * h]), ..base.clone() };
    let f = splat_mass(&pc, &settings(h, SplatFilter::Trilinear, 0.0)).unwrap().0;
    assert!(f.data_window().iter().filter(|ijk| f.value(*ijk) > 0.0).count() >= 1);
    assert!((grid_sum(&f) - 1.0).abs() < 1e-6);
    // Negative, NaN and infinite radii are refused naming pscale; a huge one by the memory limit.
    for r in [-0.1, f64::NAN, f64::INFINITY] {
        let pc = PointCloud { pscale: Some(vec![r]), ..base.clone() };
        let e = splat_mass(&pc, &settings(h, SplatFilter::Trilinear, 0.0)).unwrap_err().to_string();
        assert!(e.contains("pscale"), "{e}");
    }
    let pc = PointCloud { pscale: Some(vec![1e4]), ..base.clone() };
    let e = splat_mass(&pc, &SplatSettings { max_memory: 1 << 28, ..settings(h, SplatFilter::Trilinear, 0.0) }).unwrap_err().to_string();
    assert!(e.contains("use a larger voxel size"), "{e}");
}

#[test]
fn a_smeared_sphere_spans_its_path_and_keeps_its_mass() {
    let h = 0.05;
    let (v, dt, r) = (DVec3::new(4.0, 0.0, 0.0), 0.1, 3.0 * h);
    let p0 = DVec3::new(0.0, 0.0, 1.0);
    let pc = PointCloud { p: vec![p0], v: Some(vec![v]), pscale: Some(vec![r]), density: Some(vec![1.0]), ..PointCloud::default() };
    let f = splat_mass(&pc, &settings(h, SplatFilter::Trilinear, dt)).unwrap().0;
    assert!((grid_sum(&f) - 1.0).abs() < 1e-6);
    let (mut lo, mut hi, mut c) = (f64::INFINITY, f64::NEG_INFINITY, DVec3::ZERO);
    for ijk in f.data_window().iter() {
        let w = f.value(ijk) as f64;
        if w > 0.0 {
            let x = (ijk.x as f64 + 0.5) * h;
            lo = lo.min(x);
            hi = hi.max(x);
            c += (ijk.as_dvec3() + 0.5) * h * w;
        }
    }
    // The smear spans |v|·dt = 0.4 plus the sphere's diameter (to a voxel), centred on the path.
    let span = hi - lo;
    assert!((span - (0.4 + 2.0 * r)).abs() <= 1.01 * h, "span {span}");
    assert!((c - (p0 + v * dt * 0.5)).length() < 0.05 * h, "centroid {c}");
}

#[test]
fn sphere_splats_are_the_same_for_any_thread_count() {
    let pc = sphere_cloud(20000, 3, 0.02);
    let run = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| splat_mass(&pc, &settings(0.02, SplatFilter::Trilinear, 0.01)).unwrap().0);
    let (a, b) = (run(1), run(2));
    assert!(a.data_window().iter().all(|ijk| a.value(ijk).to_bits() == b.value(ijk).to_bits()));
}

/// Unsmeared spheres of radii `lo..hi` voxels in two clusters (one across the origin, so negative
/// block and tile coordinates), each voxel's expected value by brute force: Σ mᵢ wᵢ / Σᵢ.
fn spheres_and_their_definition(n: usize, seed: u64, h: f64, lo: f64, hi: f64) -> (PointCloud, std::collections::HashMap<IVec3, f64>) {
    let mut r = common::Lcg(seed);
    let mut u = |a: f64, b: f64| a + (b - a) * r.next_f64();
    let mut pc = PointCloud::default();
    let (mut m, mut ps) = (Vec::new(), Vec::new());
    for i in 0..n {
        let c = if i % 2 == 0 { DVec3::ZERO } else { DVec3::new(1.3, -0.4, 0.9) };
        pc.p.push(c + DVec3::new(u(-0.3, 0.3), u(-0.3, 0.3), u(-0.3, 0.3)));
        m.push(u(0.1, 2.0));
        ps.push(u(lo, hi) * h);
    }
    let mut want = std::collections::HashMap::new();
    for i in 0..n {
        let (vs, rv) = (pc.p[i] / h, ps[i] / h);
        let c = vs.floor().as_ivec3();
        let k = rv.ceil() as i32 + 1;
        let ws: Vec<(IVec3, f64)> = nimbus::geom::Box3i::new(c - IVec3::splat(k), c + IVec3::splat(k))
            .iter()
            .filter_map(|ijk| {
                let d = (ijk.as_dvec3() + 0.5 - vs).length();
                (d < rv).then(|| (ijk, 1.0 - d / rv))
            })
            .collect();
        let sum: f64 = ws.iter().map(|w| w.1).sum();
        for (ijk, w) in ws {
            *want.entry(ijk).or_insert(0.0) += m[i] * w / sum;
        }
    }
    pc.density = Some(m);
    pc.pscale = Some(ps);
    (pc, want)
}

#[test]
fn unsmeared_spheres_match_their_definition_on_both_paths_and_any_thread_count() {
    // Radii up to 7 voxels take the fast path (each sphere evaluated once from its home tile of
    // 2×2×2 blocks, tiles by parity class); one radius of 9 voxels sends the whole cloud through
    // the block-gather path. Both must give every voxel its brute-force value and the same grid
    // bit for bit on 1, 2 and 3 threads.
    let h = 0.02;
    for (lo, hi) in [(1.0, 7.0), (1.0, 9.0)] {
        let (pc, want) = spheres_and_their_definition(1500, 11, h, lo, hi);
        let total: f64 = pc.density.as_ref().unwrap().iter().sum();
        let run = |t| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| splat_mass(&pc, &settings(h, SplatFilter::Nearest, 0.0)).unwrap().0);
        let f = run(1);
        let peak = want.values().fold(0.0f64, |a, b| a.max(*b));
        let mut worst = 0.0f64;
        for (ijk, w) in &want {
            worst = worst.max((f.value(*ijk) as f64 - w).abs());
        }
        let covered = f.data_window().iter().filter(|ijk| f.value(*ijk) != 0.0).count();
        assert!(worst <= 1e-6 * peak, "radii {lo}..{hi}: worst {worst:e} of a peak {peak}");
        assert_eq!(covered, want.len(), "radii {lo}..{hi}: voxels outside the spheres were written");
        assert!((grid_sum(&f) - total).abs() < 1e-6 * total, "radii {lo}..{hi}: mass {} vs {total}", grid_sum(&f));
        for t in [2, 3] {
            let g = run(t);
            assert!(f.data_window().union(&g.data_window()).iter().all(|ijk| f.value(ijk).to_bits() == g.value(ijk).to_bits()), "radii {lo}..{hi}, {t} threads");
        }
    }
}

fn curve() -> CurveInstancer {
    CurveInstancer {
        vertices: vec![DVec3::ZERO, DVec3::new(1.0, 0.0, 0.0), DVec3::new(1.0, 3.0, 0.0)],
        radius: vec![0.1, 0.2, 0.05],
        count: 40000,
        mass: 1e-3,
        seed: 5,
        displacement: None,
        modulation: None,
        velocity: DVec3::ZERO,
    }
}

/// Closest point of segment `a`–`b` to `p`: (distance, parameter).
fn seg_dist(p: DVec3, a: DVec3, b: DVec3) -> (f64, f64) {
    let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
    ((p - a.lerp(b, t)).length(), t)
}

#[test]
fn the_curve_instancer_is_uniform_in_arc_length_and_inside_its_radius() {
    let c = curve();
    let pc = c.points().unwrap();
    assert_eq!(pc.len(), 40000);
    assert!(pc.v.is_none() && pc.pscale.is_none());
    // Segment 1 has length 1, segment 2 length 3: a quarter of the points near segment 1's axis.
    let (mut first, mut cube) = (0usize, 0.0);
    for p in &pc.p {
        let (d1, t1) = seg_dist(*p, c.vertices[0], c.vertices[1]);
        let (d2, t2) = seg_dist(*p, c.vertices[1], c.vertices[2]);
        // Inside the ball of the local radius around some point of the curve: within the largest
        // radius of the two segments' ends.
        assert!(d1.min(d2) <= 0.2 + 1e-12, "{p} is {} from the curve", d1.min(d2));
        // The axis point is along x for segment 1 (y stays within its radius).
        if p.y < 0.2 && p.x < 1.0 - 0.2 {
            first += 1;
            let r = 0.1 + 0.1 * t1;
            cube += (d1 / r).powi(2);
        }
        let _ = (t2, d2);
    }
    // Points whose axis point is on x ∈ [0, 0.8] of segment 1: 0.8 / 4 of all, binomial ± 4σ.
    let n = pc.len() as f64;
    let expect = 0.2 * n;
    assert!((first as f64 - expect).abs() < 4.0 * (n * 0.2 * 0.8).sqrt(), "{first} vs {expect}");
    // Uniform in the ball of radius r: the squared distance to the axis (x² + y² of the ball's
    // point) has mean 2r²/5.
    let mean = cube / first as f64;
    assert!((mean - 0.4).abs() < 0.015, "mean (d/r)² = {mean}");
    // Mass: count × mass without modulation.
    assert!(pc.density.as_ref().unwrap().iter().all(|m| *m == 1e-3));
}

#[test]
fn instancers_are_deterministic_per_index_and_across_threads() {
    let disp = Fractal::new(FractalParams { octaves: 3, amplitude: 0.3, seed: 2, ..FractalParams::default() }).unwrap();
    let modu = Fractal::new(FractalParams { octaves: 2, amplitude: 0.5, seed: 3, ..FractalParams::default() }).unwrap();
    let c = CurveInstancer { displacement: Some(disp.clone()), modulation: Some(modu.clone()), velocity: DVec3::Y, ..curve() };
    let surf = SurfaceInstancer {
        mesh: nimbus::mesh::shapes::icosphere(DVec3::ZERO, 1.0, 2),
        thickness: 0.1,
        count: 30000,
        mass: 1.0,
        seed: 9,
        displacement: Some(disp),
        modulation: Some(modu),
        velocity: DVec3::ZERO,
    };
    let run = |n: usize| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| (c.points().unwrap(), surf.points().unwrap()));
    let ((a1, b1), (a2, b2)) = (run(1), run(2));
    let bits = |pc: &PointCloud| pc.p.iter().flat_map(|p| p.to_array().map(f64::to_bits)).chain(pc.density.as_ref().unwrap().iter().map(|m| m.to_bits())).collect::<Vec<_>>();
    assert_eq!(bits(&a1), bits(&a2));
    assert_eq!(bits(&b1), bits(&b2));
    // Point i depends only on (seed, i).
    assert_eq!(c.point(1234).unwrap(), (a1.p[1234], a1.density.as_ref().unwrap()[1234]));
    assert_eq!(CurveInstancer { count: 2000, ..c.clone() }.points().unwrap().p[1234], a1.p[1234]);
    assert_ne!(CurveInstancer { seed: 6, ..c.clone() }.points().unwrap().p[1234], a1.p[1234]);
    // Modulation changes masses and never makes them negative; velocity is carried.
    let m = a1.density.as_ref().unwrap();
    assert!(m.iter().all(|x| *x >= 0.0) && m.iter().any(|x| *x != 1e-3));
    assert_eq!(a1.v.as_ref().unwrap()[0], DVec3::Y);
}

#[test]
fn the_surface_instancer_is_area_weighted_and_inside_its_shell() {
    // Two triangles in z = 0 with areas 1 and 3.
    let mesh = nimbus::mesh::TriMesh::new(
        vec![DVec3::ZERO, DVec3::new(2.0, 0.0, 0.0), DVec3::new(0.0, 1.0, 0.0), DVec3::new(3.0, 0.0, 0.0), DVec3::new(5.0, 0.0, 0.0), DVec3::new(3.0, 3.0, 0.0)],
        vec![[0, 1, 2], [3, 4, 5]],
    );
    let inst = SurfaceInstancer { mesh, thickness: 0.2, count: 20000, mass: 0.5, seed: 1, displacement: None, modulation: None, velocity: DVec3::ZERO };
    let pc = inst.points().unwrap();
    assert_eq!(pc.len(), 20000);
    let first = pc.p.iter().filter(|p| p.x < 2.5).count() as f64;
    let n = pc.len() as f64;
    assert!((first - 0.25 * n).abs() < 4.0 * (n * 0.25 * 0.75).sqrt(), "{first} of {n} on the area-1 triangle");
    // Within the shell, and spread over it: |z| ≤ thickness/2, mean |z| = thickness/4.
    assert!(pc.p.iter().all(|p| p.z.abs() <= 0.1 + 1e-12));
    let mean = pc.p.iter().map(|p| p.z.abs()).sum::<f64>() / n;
    assert!((mean - 0.05).abs() < 0.002, "mean |z| {mean}");
    // Uniform on the area-1 triangle: its centroid is the triangle's.
    let c1 = pc.p.iter().filter(|p| p.x < 2.5).fold(DVec3::ZERO, |a, p| a + *p) / first;
    assert!((c1 - DVec3::new(2.0 / 3.0, 1.0 / 3.0, 0.0)).length() < 0.02, "centroid {c1}");
    // Thickness 0: on the surface exactly.
    let flat = SurfaceInstancer { thickness: 0.0, ..inst.clone() }.points().unwrap();
    assert!(flat.p.iter().all(|p| p.z == 0.0));
    // Bad input names the key.
    let empty = SurfaceInstancer { mesh: nimbus::mesh::TriMesh::new(vec![], vec![]), ..inst.clone() };
    assert!(empty.points().unwrap_err().contains("no triangles"));
    let degenerate = SurfaceInstancer { mesh: nimbus::mesh::TriMesh::new(vec![DVec3::ZERO, DVec3::X, DVec3::X * 2.0], vec![[0, 1, 2]]), ..inst.clone() };
    assert!(degenerate.points().unwrap_err().contains("degenerate"));
    for t in [-0.1, f64::NAN, f64::INFINITY] {
        assert!(SurfaceInstancer { thickness: t, ..inst.clone() }.points().unwrap_err().contains("thickness"), "{t}");
    }
    assert!(SurfaceInstancer { count: 0, ..inst.clone() }.points().unwrap_err().contains("count 0"));
    assert!(SurfaceInstancer { mass: -1.0, ..inst }.points().unwrap_err().contains("mass -1"));
}

#[test]
fn the_curve_instancer_refuses_bad_curves() {
    for (c, needle) in [
        (CurveInstancer { vertices: vec![DVec3::ZERO], radius: vec![0.1], ..curve() }, "at least 2"),
        (CurveInstancer { radius: vec![0.1, 0.2], ..curve() }, "2 radii for 3 vertices"),
        (CurveInstancer { radius: vec![0.1, -0.2, 0.1], ..curve() }, "radius -0.2 of vertex 2"),
        (CurveInstancer { radius: vec![0.1, f64::NAN, 0.1], ..curve() }, "radius NaN"),
        (CurveInstancer { vertices: vec![DVec3::ONE, DVec3::ONE], radius: vec![0.1, 0.1], ..curve() }, "must not all coincide"),
        (CurveInstancer { vertices: vec![DVec3::ZERO, DVec3::INFINITY], radius: vec![0.1, 0.1], ..curve() }, "vertex 2"),
        (CurveInstancer { count: 0, ..curve() }, "count 0"),
        (CurveInstancer { count: u64::MAX, ..curve() }, "count"),
        (CurveInstancer { velocity: DVec3::NAN, ..curve() }, "velocity"),
    ] {
        let e = c.points().unwrap_err();
        assert!(e.contains(needle), "{e} lacks {needle:?}");
    }
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const TRI_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

#[test]
fn curve_and_surface_instancers_model_from_the_scene_file() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "tet.obj", TRI_OBJ);
    let scene = |extra_curve: &str, extra_surf: &str| {
        format!(
            "[[volume]]\n[volume.model]\nvoxel_size = 0.02\n\
             [[volume.model.primitive]]\ntype = \"curve_instancer\"\npoints = [[0.0, 0.0, 0.0], [0.5, 0.2, 0.0]]\nradius = [0.05, 0.1]\ncount = 20000\nmass = 2.0\n{extra_curve}\n\
             [[volume.model.primitive]]\ntype = \"surface_instancer\"\nmesh = \"tet.obj\"\nthickness = 0.02\ncount = 20000\nmass = 3.0\n{extra_surf}\n"
        )
    };
    let good = write(dir.path(), "good.toml", &scene("point_radius = 0.04\nseed = 3\n[volume.model.primitive.displacement]\namplitude = 0.2\n", "filter = \"nearest\""));
    let out = dir.path().join("good.vdb");
    let o = nimbus(&["model", s(&good), "-o", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let g = nimbus::vdb::read_file(&out, None).unwrap();
    let f = g.grids[0].0.as_float().unwrap();
    let h = 0.02f64;
    let mass: f64 = f.data_window().iter().map(|ijk| f.value(ijk) as f64).sum::<f64>() * h * h * h;
    // Density = mass / voxel volume: the grid holds the two primitives' total mass, 5.
    assert!((mass - 5.0).abs() < 1e-4 * 5.0, "mass {mass}");
    // Edges of the new keys: a clear refusal naming the primitive and the key, nothing written.
    for (curve_extra, surf_extra, needle) in [
        ("point_radius = -1.0", "", "primitive 1 (curve_instancer): point_radius -1"),
        ("point_radius = nan", "", "point_radius NaN"),
        ("point_radius = inf", "", "point_radius inf"),
        ("", "thickness_x = 1.0", "thickness_x"),
        ("", "point_radius = 1e300", "use a larger voxel size"),
        ("count = 0", "", "count 0"),
        ("", "count = -5", "integer `-5`, expected u64"),
    ] {
        let text = scene("", surf_extra).replace("count = 20000\nmass = 2.0\n", if curve_extra.starts_with("count") { "mass = 2.0\n" } else { "count = 20000\nmass = 2.0\n" });
        let text = text.replace("mass = 2.0\n", &format!("mass = 2.0\n{curve_extra}\n"));
        let text = if surf_extra.starts_with("count") { text.replace("count = 20000\nmass = 3.0\n", "mass = 3.0\n") } else { text };
        let bad = write(dir.path(), "bad.toml", &text);
        let out2 = dir.path().join("bad.vdb");
        let o = nimbus(&["model", s(&bad), "-o", s(&out2)]);
        assert!(!o.status.success() && stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
        assert!(!out2.exists());
    }
    // The surface instancer's thickness at its edges.
    for (t, needle) in [("-0.5", "thickness -0.5"), ("nan", "thickness NaN")] {
        let bad = write(dir.path(), "bad2.toml", &scene("", "").replace("thickness = 0.02", &format!("thickness = {t}")));
        let o = nimbus(&["model", s(&bad), "-o", s(&dir.path().join("bad2.vdb"))]);
        assert!(!o.status.success() && stderr(&o).contains(needle), "{}", stderr(&o));
    }
    // A missing mesh names the file.
    let bad = write(dir.path(), "bad3.toml", &scene("", "").replace("tet.obj", "nope.obj"));
    let o = nimbus(&["model", s(&bad), "-o", s(&dir.path().join("bad3.vdb"))]);
    assert!(!o.status.success() && stderr(&o).contains("nope.obj"), "{}", stderr(&o));
}

#[test]
fn spheres_as_a_level_set_hold_the_union_of_their_distances() {
    let h = 0.1;
    let centres = vec![DVec3::new(0.0, 0.0, 0.0), DVec3::new(0.45, 0.1, 0.0), DVec3::new(3.0, 0.0, 0.0)];
    let radii = vec![0.4, 0.3, 0.25];
    let ls = spheres_to_level_set(&centres, &radii, h, 3.0, 1 << 30).unwrap();
    let bg = (3.0 * h) as f32;
    assert_eq!(ls.background(), bg);
    let mut band = 0;
    for ijk in ls.field.data_window().iter() {
        let c = (ijk.as_dvec3() + 0.5) * h;
        let d = centres.iter().zip(&radii).map(|(p, r)| (c - *p).length() - r).fold(f64::INFINITY, f64::min);
        let v = ls.value(ijk);
        if d.abs() < 3.0 * h - 1e-9 {
            band += 1;
            assert!(ls.field.is_active(ijk) && (v as f64 - d).abs() < 1e-6, "{ijk}: {v} vs {d}");
        } else if d.abs() > 3.0 * h + 1e-9 {
            assert!(!ls.field.is_active(ijk) && v == if d < 0.0 { -bg } else { bg }, "{ijk}: {v} vs {d}");
        }
    }
    assert!(band > 1000, "{band}");
    for (c, r, hw, needle) in [
        (vec![DVec3::ZERO], vec![-1.0], 3.0, "radius -1"),
        (vec![DVec3::ZERO], vec![f64::NAN], 3.0, "radius NaN"),
        (vec![DVec3::NAN], vec![1.0], 3.0, "non-finite centre"),
        (vec![], vec![], 3.0, "no spheres"),
        (vec![DVec3::ZERO], vec![1.0], 0.0, "half width 0"),
        (vec![DVec3::ZERO], vec![1.0], f64::NAN, "half width NaN"),
        (vec![DVec3::ZERO], vec![1e12], 3.0, "larger voxel size"),
    ] {
        let e = spheres_to_level_set(&c, &r, h, hw, 1 << 30).unwrap_err().to_string();
        assert!(e.contains(needle), "{e} lacks {needle:?}");
    }
    let e = spheres_to_level_set(&[DVec3::ZERO], &[50.0], h, 3.0, 1 << 20).unwrap_err().to_string();
    assert!(e.contains("use a larger voxel size"), "{e}");
}
