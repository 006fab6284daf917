//! Native level sets: mesh → SDF against exact and analytic distances, signs, CSG, resampling, fog.

use glam::{DVec3, IVec3};
use nimbus::field::Block;
use nimbus::levelset::{
    Bvh, CsgOp, LevelSet, LevelSetGrid, LevelSetParams, csg, csg_grids, csg_grids_owned,
    csg_in_place, difference, intersection,
    mesh_distance_brute_force, mesh_to_level_set, resample, sdf_to_fog, sphere_level_set, union,
    winding_number_brute_force,
};
use nimbus::mesh::shapes::{box_mesh_subdivided, icosphere, icosphere_sagitta};
use nimbus::mesh::{ObjOptions, TriMesh, load_obj};

/// Every voxel of the level set's data window, as (voxel, world centre).
fn window_voxels(ls: &LevelSet) -> Vec<(IVec3, DVec3)> {
    ls.field
        .data_window()
        .iter()
        .map(|ijk| (ijk, ls.grid.voxel_centre(ijk)))
        .collect()
}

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

#[test]
fn grid_matches_openvdb_voxel_centres() {
    let g = LevelSetGrid::openvdb(0.25);
    assert_eq!(g.ws_origin, DVec3::splat(-0.125));
    for i in [-7, 0, 3, 100] {
        let ijk = IVec3::new(i, i + 1, -i);
        assert!((g.voxel_centre(ijk) - ijk.as_dvec3() * 0.25).length() < 1e-12);
        assert_eq!(g.voxel_at(ijk.as_dvec3() * 0.25), ijk);
    }
}

#[test]
fn sphere_mesh_distances_are_exact_and_within_tessellation_of_the_sphere() {
    let (c, r, h) = (DVec3::new(0.3, -0.2, 0.1), 5.0, 0.5);
    let mesh = icosphere(c, r, 5);
    let sag = icosphere_sagitta(&mesh, c, r);
    assert!(sag < 0.01 * r, "sagitta {sag}");
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
    ls.validate().unwrap();
    assert_eq!(ls.background(), 1.5);
    assert_eq!(ls.interior, -1.5);
    assert_eq!(ls.voxel_size(), h);

    // Against the mesh's exact distance (brute force) on a deterministic subset of the window.
    let (mut worst_mesh, mut worst_sphere, mut checked, mut band) = (0.0f64, 0.0f64, 0, 0);
    for (ijk, p) in window_voxels(&ls) {
        if (ijk.x * 7 + ijk.y * 3 + ijk.z).rem_euclid(5) != 0 {
            continue;
        }
        let v = ls.value(ijk) as f64;
        let exact = mesh_distance_brute_force(&mesh, p);
        let analytic = (p - c).length() - r;
        // Sign: the mesh lies inside the sphere, between radius r - sag and r.
        let inside = analytic < -sag || (analytic < 0.0 && (p - c).length() < r - sag);
        let outside = analytic > 0.0;
        let signed = if inside {
            -exact
        } else if outside {
            exact
        } else {
            continue;
        };
        checked += 1;
        if exact < 3.0 * h - 1e-6 {
            band += 1;
            assert!(ls.field.is_active(ijk), "band voxel {ijk} inactive");
            worst_mesh = worst_mesh.max((v - signed).abs());
            worst_sphere = worst_sphere.max((v - analytic).abs());
        } else if exact > 3.0 * h + 1e-6 {
            assert!(
                !ls.field.is_active(ijk),
                "voxel {ijk} beyond the band is active"
            );
            assert_eq!(v, if inside { -1.5 } else { 1.5 }, "voxel {ijk}");
        }
    }
    assert!(
        checked > 1000 && band > 500,
        "checked {checked}, band {band}"
    );
    // Exact to f32 rounding: far below 0.01 voxel.
    assert!(
        worst_mesh / h < 1e-5,
        "error vs mesh distance {} voxels",
        worst_mesh / h
    );
    // Within the tessellation error of the analytic sphere.
    assert!(
        worst_sphere <= sag + 1e-5,
        "error vs sphere {worst_sphere}, sagitta {sag}"
    );
}

#[test]
fn sphere_interior_is_stored_as_uniform_inactive_blocks() {
    let (c, r) = (DVec3::ZERO, 12.0);
    let ls = mesh_to_level_set(&icosphere(c, r, 4), &LevelSetParams::with_voxel_size(0.5)).unwrap();
    ls.validate().unwrap();
    let centre = ls.grid.voxel_at(c);
    assert_eq!(ls.value(centre), -1.5);
    assert!(!ls.field.is_active(centre));
    let bc = centre >> 3;
    assert!(
        matches!(ls.field.block(bc), Some(Block::Uniform { value, active: false }) if value == -1.5)
    );
    // Blocks wholly deeper than the interior band are uniform interior blocks; every dense block
    // holds band voxels.
    let mut deep = 0;
    for (bc, b) in ls.field.blocks() {
        let bx = ls.field.block_box(bc);
        let far_corner = [bx.min, bx.max]
            .iter()
            .flat_map(|a| [bx.min, bx.max].map(move |b| (*a, b)))
            .flat_map(|(a, b)| [bx.min, bx.max].map(move |c| IVec3::new(a.x, b.y, c.z)))
            .map(|ijk| (ls.grid.voxel_centre(ijk) - c).length())
            .fold(0.0, f64::max);
        match b {
            Block::Dense(d) => {
                assert!(d.active_count() > 0, "dense block {bc} without band voxels")
            }
            Block::Uniform { value, active } => {
                assert!(
                    !active && *value == -1.5,
                    "uniform block {bc}: {value} {active}"
                );
            }
        }
        if far_corner < r - 1.5 - 0.05 {
            deep += 1;
            assert!(
                matches!(b, Block::Uniform { .. }),
                "deep block {bc} is dense"
            );
        }
    }
    assert!(deep > 20, "deep blocks {deep}");
    // A thin shell of active voxels: about area × band width.
    let shell = 4.0 * std::f64::consts::PI * (r / 0.5).powi(2) * 6.0;
    let n = ls.field.active_voxel_count() as f64;
    assert!(
        (n / shell - 1.0).abs() < 0.1,
        "active {n}, expected ~{shell}"
    );
}

#[test]
fn resolution_sets_voxel_size_along_the_longest_axis() {
    let mesh = box_mesh_subdivided(DVec3::new(-1.0, -2.0, 0.0), DVec3::new(1.0, 3.0, 1.0), 1);
    let ls =
        mesh_to_level_set(&mesh, &LevelSetParams::with_resolution(20).bands(2.0, 4.0)).unwrap();
    assert!((ls.voxel_size() - 0.25).abs() < 1e-12);
    assert_eq!(ls.background(), 0.5);
    assert_eq!(ls.interior, -1.0);
    ls.validate().unwrap();
}

#[test]
fn box_mesh_matches_the_analytic_box_distance() {
    let (lo, hi) = (DVec3::new(-3.2, -2.1, -1.7), DVec3::new(2.9, 3.3, 2.2));
    let h = 0.25;
    let ls = mesh_to_level_set(
        &box_mesh_subdivided(lo, hi, 3),
        &LevelSetParams::with_voxel_size(h).bands(3.0, 5.0),
    )
    .unwrap();
    ls.validate().unwrap();
    let sdf = box_sdf(lo, hi);
    let (mut worst, mut n) = (0.0f64, 0);
    for (ijk, p) in window_voxels(&ls) {
        let e = sdf(p);
        let v = ls.value(ijk) as f64;
        if e > -5.0 * h + 1e-9 && e < 3.0 * h - 1e-9 {
            assert!(ls.field.is_active(ijk), "{ijk} e={e}");
            worst = worst.max((v - e).abs());
            n += 1;
        } else if e <= -5.0 * h - 1e-9 {
            assert_eq!(v, -1.25);
            assert!(!ls.field.is_active(ijk));
        } else if e >= 3.0 * h + 1e-9 {
            assert_eq!(v, 0.75);
            assert!(!ls.field.is_active(ijk));
        }
    }
    assert!(n > 10_000, "{n}");
    assert!(worst < 1e-5, "worst {worst}");
}

#[test]
fn nested_shells_of_opposite_orientation_make_a_hollow_shell() {
    let h = 0.5;
    let outer = icosphere(DVec3::ZERO, 8.0, 4);
    let inner = icosphere(DVec3::ZERO, 4.0, 4).flipped();
    let sag = icosphere_sagitta(&outer, DVec3::ZERO, 8.0);
    let mut mesh = outer.clone();
    mesh.append(&inner);
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
    ls.validate().unwrap();
    // Cavity centre: outside (distance 4 > band) → background; middle of the wall: interior tile.
    assert_eq!(ls.value(ls.grid.voxel_at(DVec3::ZERO)), 1.5);
    assert_eq!(ls.value(ls.grid.voxel_at(DVec3::new(6.0, 0.0, 0.0))), -1.5);
    assert_eq!(ls.value(ls.grid.voxel_at(DVec3::new(0.0, -6.0, 0.0))), -1.5);
    let shell = |p: DVec3| (p.length() - 8.0).max(4.0 - p.length());
    let mut n = 0;
    for (ijk, p) in window_voxels(&ls) {
        let e = shell(p);
        if e.abs() > sag + 1e-9 {
            let v = ls.value(ijk) as f64;
            assert_eq!(v < 0.0, e < 0.0, "{ijk} value {v} analytic {e}");
            if e.abs() < 1.4 {
                assert!((v - e).abs() <= sag + 1e-5, "{ijk} value {v} analytic {e}");
                n += 1;
            }
        }
    }
    assert!(n > 5000, "{n}");
}

#[test]
fn boxes_one_and_a_half_voxels_apart_stay_separate() {
    let h = 1.0;
    let a = box_mesh_subdivided(DVec3::new(-6.0, -5.3, -5.3), DVec3::new(10.25, 5.3, 5.3), 2);
    let b = box_mesh_subdivided(DVec3::new(11.75, -5.3, -5.3), DVec3::new(20.0, 5.3, 5.3), 2);
    let mut mesh = a;
    mesh.append(&b);
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
    ls.validate().unwrap();
    for y in -4..=4 {
        for z in -4..=4 {
            let at = |x: i32| ls.value(IVec3::new(x, y, z));
            assert!(
                (at(11) - 0.75).abs() < 1e-6,
                "gap voxel ({y},{z}): {}",
                at(11)
            );
            assert!((at(10) + 0.25).abs() < 1e-6, "{}", at(10));
            assert!((at(12) + 0.25).abs() < 1e-6, "{}", at(12));
            assert!(at(9) < -1.0 + 1e-6 && at(13) < -1.0 + 1e-6);
        }
    }
}

/// Box [-4, 4]³ without its +z face.
fn open_box() -> TriMesh {
    let full = box_mesh_subdivided(DVec3::splat(-4.0), DVec3::splat(4.0), 2);
    let tris = full
        .triangles
        .iter()
        .copied()
        .filter(|t| !t.iter().all(|&i| full.positions[i as usize].z == 4.0))
        .collect();
    TriMesh::new(full.positions, tris)
}

#[test]
fn open_box_sign_follows_the_winding_number() {
    let mesh = open_box();
    assert_eq!(mesh.face_count(), 40);
    assert!(mesh.boundary_edge_count() > 0);
    let h = 0.5;
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
    ls.validate().unwrap();
    let at = |p: DVec3| ls.value(ls.grid.voxel_at(p));
    // Centre: w = 5/6 → inside, beyond the band → interior tile.
    assert!((winding_number_brute_force(&mesh, DVec3::ZERO) - 5.0 / 6.0).abs() < 1e-9);
    assert_eq!(at(DVec3::ZERO), -1.5);
    // One unit below the opening w ≈ 0.61 (inside), one unit above w ≈ 0.39 (outside): the hole is
    // closed by the w = 1/2 surface, and the value jumps from interior to background across it.
    assert!(winding_number_brute_force(&mesh, DVec3::new(0.0, 0.0, 3.0)) > 0.55);
    assert!(winding_number_brute_force(&mesh, DVec3::new(0.0, 0.0, 5.0)) < 0.45);
    assert_eq!(at(DVec3::new(0.0, 0.0, 3.0)), -1.5);
    assert_eq!(at(DVec3::new(0.0, 0.0, 5.0)), 1.5);
    // Walls keep an ordinary zero crossing: 0.5 inside and outside the x = 4 wall.
    assert!((at(DVec3::new(3.5, 0.0, 0.0)) + 0.5).abs() < 1e-6);
    assert!((at(DVec3::new(4.5, 0.0, 0.0)) - 0.5).abs() < 1e-6);
    // Below the bottom and far away: outside.
    assert!((at(DVec3::new(0.0, 0.0, -4.5)) - 0.5).abs() < 1e-6);
    assert_eq!(at(DVec3::new(0.0, 0.0, 9.0)), 1.5);
}

#[test]
fn hierarchical_winding_number_agrees_with_the_exact_sum() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny.obj");
    let mesh = load_obj(path, &ObjOptions::default()).unwrap().mesh;
    let bvh = Bvh::new((0..mesh.face_count()).map(|t| mesh.triangle(t)).collect());
    let (lo, hi) = mesh.bounds().unwrap();
    let mut worst = 0.0f64;
    for i in 0..300 {
        let t = DVec3::new(
            (i as f64 * 0.618).fract(),
            (i as f64 * 0.414).fract(),
            (i as f64 * 0.732).fract(),
        );
        let p = lo - (hi - lo) * 0.1 + (hi - lo) * 1.2 * t;
        let exact = winding_number_brute_force(&mesh, p);
        worst = worst.max((bvh.winding_number(p) - exact).abs());
    }
    assert!(worst < 0.05, "worst winding error {worst}");
}

#[test]
fn bunny_converts_to_a_plausible_level_set() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny.obj");
    let mesh = load_obj(path, &ObjOptions::default()).unwrap().mesh;
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_resolution(48)).unwrap();
    ls.validate().unwrap();
    let (lo, hi) = mesh.bounds().unwrap();
    assert!((ls.voxel_size() - (hi - lo).max_element() / 48.0).abs() < 1e-12);
    let h = ls.voxel_size();
    // Active band ≈ surface area × 6 voxels.
    let area: f64 = (0..mesh.face_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle(t);
            0.5 * (b - a).cross(c - a).length()
        })
        .sum();
    let n = ls.field.active_voxel_count() as f64;
    let expect = area / (h * h) * 6.0;
    assert!(
        n > 0.7 * expect && n < 1.3 * expect,
        "active {n}, expected ~{expect}"
    );
    // Magnitudes are the exact distances, signs agree with the exact winding number.
    let mut checked = 0;
    let mut interior = 0;
    for (ijk, p) in window_voxels(&ls).into_iter().step_by(37) {
        let v = ls.value(ijk) as f64;
        if v == ls.interior as f64 {
            interior += 1;
        }
        if !ls.field.is_active(ijk) {
            continue;
        }
        let d = mesh_distance_brute_force(&mesh, p);
        assert!((v.abs() - d).abs() < 1e-5 * h.max(1.0), "{ijk}: {v} vs {d}");
        let w = winding_number_brute_force(&mesh, p);
        if (w - 0.5).abs() > 0.05 {
            assert_eq!(v < 0.0, w > 0.5, "{ijk}: value {v}, winding {w}");
        }
        checked += 1;
    }
    assert!(
        checked > 200 && interior > 50,
        "checked {checked}, interior {interior}"
    );
}

/// Compare a CSG result against `op` applied to the analytic SDFs, on every voxel of its window.
fn check_csg(res: &LevelSet, expected: impl Fn(DVec3) -> f64, tol: f64) -> usize {
    res.validate().unwrap();
    let bg = res.background() as f64;
    assert_eq!(res.interior as f64, -bg);
    let mut n = 0;
    for (ijk, p) in window_voxels(res) {
        let e = expected(p);
        let v = res.value(ijk) as f64;
        if e.abs() < bg - tol {
            assert!(res.field.is_active(ijk), "{ijk}: e={e} v={v}");
            assert!((v - e).abs() <= tol, "{ijk}: e={e} v={v} tol={tol}");
            n += 1;
        } else if e > bg + tol {
            assert_eq!(v, bg, "{ijk}: e={e}");
            assert!(!res.field.is_active(ijk));
        } else if e < -bg - tol {
            assert_eq!(v, -bg, "{ijk}: e={e}");
            assert!(!res.field.is_active(ijk));
        }
    }
    n
}

const CA: DVec3 = DVec3::new(0.0, 0.0, 0.0);
const CB: DVec3 = DVec3::new(3.7, 0.4, -0.3);

/// The reference combination of two signed distances.
type Combine = fn(f64, f64) -> f64;

fn ops() -> [(CsgOp, Combine); 3] {
    [
        (CsgOp::Union, |a, b| a.min(b)),
        (CsgOp::Intersection, |a, b| a.max(b)),
        (CsgOp::Difference, |a, b| a.max(-b)),
    ]
}

#[test]
fn csg_of_analytic_spheres_on_one_grid_is_exact() {
    let g = LevelSetGrid::openvdb(0.5);
    let a = sphere_level_set(g, CA, 5.0, 3.0, 3.0).unwrap();
    let b = sphere_level_set(g, CB, 4.0, 3.0, 3.0).unwrap();
    for (op, f) in ops() {
        let (sa, sb) = (sphere_sdf(CA, 5.0), sphere_sdf(CB, 4.0));
        let res = csg(&a, &b, op);
        assert!(res.grid.same_as(&g));
        let n = check_csg(&res, |p| f(sa(p), sb(p)), 1e-5);
        assert!(n > 3000, "{op:?}: {n}");
    }
    // Deep interior of the union is an inactive interior tile; the lens of the difference is empty.
    let u = union(&a, &b);
    assert_eq!(u.value(g.voxel_at(CA)), -1.5);
    assert!(!u.field.is_active(g.voxel_at(CA)));
    let d = difference(&a, &b);
    assert_eq!(d.value(g.voxel_at(CB)), 1.5);
    assert_eq!(
        intersection(&a, &b).value(g.voxel_at(DVec3::new(-4.0, 0.0, 0.0))),
        1.5
    );
}

/// Panics unless two fields are the same bit for bit: window, background, mapping, the stored
/// blocks in storage order (kind, value bits, active words) and the chunk tiles.
fn assert_fields_identical(x: &nimbus::field::SparseField<f32>, y: &nimbus::field::SparseField<f32>, what: &str) {
    assert_eq!(x.data_window(), y.data_window(), "{what}: window");
    assert_eq!(x.extents(), y.extents(), "{what}: extents");
    assert_eq!(x.background().to_bits(), y.background().to_bits(), "{what}: background");
    assert_eq!(x.mapping(), y.mapping(), "{what}: mapping");
    let key = |b: &Block<f32>| match b {
        Block::Uniform { value, active } => (0, vec![value.to_bits()], vec![*active as u64]),
        Block::Dense(d) => (1, d.values.iter().map(|v| v.to_bits()).collect(), d.active.to_vec()),
    };
    let (bx, by): (Vec<_>, Vec<_>) = (x.blocks().collect(), y.blocks().collect());
    assert_eq!(bx.len(), by.len(), "{what}: block count");
    for ((ca, a), (cb, b)) in bx.iter().zip(&by) {
        assert_eq!(ca, cb, "{what}: block order");
        assert!(key(a) == key(b), "{what}: block {ca} differs");
    }
    let tiles = |f: &nimbus::field::SparseField<f32>| {
        let mut t: Vec<_> = f.chunk_tiles().map(|(b, v, a)| (b.min.to_array(), v.to_bits(), a)).collect();
        t.sort();
        t
    };
    assert_eq!(tiles(x), tiles(y), "{what}: chunk tiles");
}

#[test]
fn csg_in_place_equals_csg_bit_for_bit() {
    let g = LevelSetGrid::openvdb(0.5);
    let h = 0.5;
    let (ma, mb) = (icosphere(CA, 5.0, 4), icosphere(CB, 4.0, 4));
    let mesh_a = mesh_to_level_set(&ma, &LevelSetParams::with_voxel_size(h)).unwrap();
    let mesh_b = mesh_to_level_set(&mb, &LevelSetParams::with_voxel_size(h)).unwrap();
    // Narrower bands on b: unequal backgrounds, the smaller one wins.
    let sa = sphere_level_set(g, CA, 5.0, 3.0, 3.0).unwrap();
    let sb = sphere_level_set(g, CB, 4.0, 2.0, 2.0).unwrap();
    // Big spheres (160 voxels) with interior chunk tiles (128³ voxels) in both operands.
    let gf = LevelSetGrid::openvdb(0.01);
    // Each centred on a chunk: the chunk's half diagonal (111 voxels) lies inside.
    let big_a = sphere_level_set(gf, DVec3::splat(0.64), 1.6, 3.0, 3.0).unwrap();
    let big_b = sphere_level_set(gf, DVec3::new(1.92, 0.64, 0.64), 1.5, 3.0, 3.0).unwrap();
    assert!(big_a.field.chunk_tile_count() > 0 && big_b.field.chunk_tile_count() > 0);
    let pairs = [
        ("spheres", &sa, &sb),
        ("spheres swapped", &sb, &sa),
        ("meshes", &mesh_a, &mesh_b),
        ("mesh and sphere", &mesh_a, &sb),
        ("itself", &sa, &sa),
        ("big spheres", &big_a, &big_b),
    ];
    for (what, a, b) in pairs {
        for (op, _) in ops() {
            let reference = csg(a, b, op);
            let got = csg_in_place(a.field.clone(), b.field.clone(), a.grid, op);
            let what = format!("{what} {op:?}");
            assert_fields_identical(&got.field, &reference.field, &what);
            assert_eq!(got.interior, reference.interior, "{what}: interior");
            assert!(got.grid.same_as(&reference.grid), "{what}: grid");
            // The owned grid entry point takes the same path and names the result after `a`.
            let (ga, gb) = (a.clone().into_grid("a"), b.clone().into_grid("b"));
            let owned = csg_grids_owned(ga.clone(), gb.clone(), op).unwrap();
            let borrowed = csg_grids(&ga, &gb, op).unwrap();
            assert_eq!(owned.name, "a");
            assert_fields_identical(owned.as_float().unwrap(), borrowed.as_float().unwrap(), &what);
        }
    }
    // Unequal grids fall back to resampling, as `csg_grids` does.
    let coarse = mesh_to_level_set(&ma, &LevelSetParams::with_voxel_size(0.7)).unwrap();
    let (gc, gb) = (coarse.into_grid("c"), mesh_b.into_grid("b"));
    let owned = csg_grids_owned(gc.clone(), gb.clone(), CsgOp::Union).unwrap();
    let borrowed = csg_grids(&gc, &gb, CsgOp::Union).unwrap();
    assert_fields_identical(owned.as_float().unwrap(), borrowed.as_float().unwrap(), "unequal grids");
    // A NaN in an operand is refused by name, not combined.
    let mut bad = sa.field.clone();
    let ijk = g.voxel_at(CA + DVec3::new(5.0, 0.0, 0.0));
    bad.set(ijk, f32::NAN);
    let bad = nimbus::grid::Grid::float("bad", nimbus::grid::GridClass::LevelSet, bad);
    let e = csg_grids_owned(bad, gb, CsgOp::Union).unwrap_err();
    assert!(
        matches!(&e, nimbus::levelset::LevelSetError::NonFiniteValues { grid, count: 1 } if grid == "bad"),
        "{e}"
    );
}

#[test]
fn csg_on_unequal_grids_resamples_onto_the_finer_grid() {
    let ga = LevelSetGrid::openvdb(0.5);
    let gb = LevelSetGrid {
        voxel_size: 0.35,
        ws_origin: DVec3::new(0.1, -0.07, 0.05),
    };
    let a = sphere_level_set(ga, CA, 5.0, 5.0, 5.0).unwrap();
    let b = sphere_level_set(gb, CB, 4.0, 3.0, 3.0).unwrap();
    for (op, f) in ops() {
        let (sa, sb) = (sphere_sdf(CA, 5.0), sphere_sdf(CB, 4.0));
        // The finer grid is the target whichever operand it belongs to.
        let swapped = csg(&b, &a, op);
        assert!(swapped.grid.same_as(&gb));
        let res = csg(&a, &b, op);
        assert!(res.grid.same_as(&gb), "target is the finer grid");
        assert!((res.background() - 1.05).abs() < 1e-6, "smaller background");
        let n = check_csg(&swapped, |p| f(sb(p), sa(p)), 0.03);
        assert!(n > 5000, "{op:?} swapped: {n}");
        // Trilinear interpolation error of the coarse sphere: ≤ h²/8 · 3/(r − band) ≈ 0.03 world.
        let n = check_csg(&res, |p| f(sa(p), sb(p)), 0.03);
        assert!(n > 5000, "{op:?}: {n}");
    }
}

#[test]
fn csg_of_sphere_meshes_matches_the_analytic_csg() {
    let h = 0.5;
    let (ma, mb) = (icosphere(CA, 5.0, 4), icosphere(CB, 4.0, 4));
    let sag = icosphere_sagitta(&ma, CA, 5.0).max(icosphere_sagitta(&mb, CB, 4.0));
    let a = mesh_to_level_set(&ma, &LevelSetParams::with_voxel_size(h)).unwrap();
    let b = mesh_to_level_set(&mb, &LevelSetParams::with_voxel_size(h)).unwrap();
    let coarse =
        mesh_to_level_set(&ma, &LevelSetParams::with_voxel_size(0.7).bands(4.0, 4.0)).unwrap();
    for (op, f) in ops() {
        let (sa, sb) = (sphere_sdf(CA, 5.0), sphere_sdf(CB, 4.0));
        let n = check_csg(&csg(&a, &b, op), |p| f(sa(p), sb(p)), sag + 1e-5);
        assert!(n > 3000, "{op:?}: {n}");
        // Unequal grids: the 0.7 grid is resampled onto b's 0.5 grid.
        let res = csg(&coarse, &b, op);
        assert!(res.grid.same_as(&b.grid));
        let n = check_csg(&res, |p| f(sa(p), sb(p)), sag + 0.05);
        assert!(n > 3000, "{op:?} unequal: {n}");
    }
}

#[test]
fn resample_onto_the_same_grid_is_identity_and_onto_another_is_accurate() {
    let g = LevelSetGrid::openvdb(0.5);
    let a = sphere_level_set(g, CA, 5.0, 4.0, 4.0).unwrap();
    let same = resample(&a, &g);
    for ijk in a.field.data_window().iter() {
        assert_eq!(same.value(ijk).to_bits(), a.value(ijk).to_bits());
    }
    let g2 = LevelSetGrid {
        voxel_size: 0.3,
        ws_origin: DVec3::new(0.13, 0.05, -0.21),
    };
    let r = resample(&a, &g2);
    r.validate().unwrap();
    assert_eq!(r.background(), 2.0);
    assert_eq!(r.interior, -2.0);
    let s = sphere_sdf(CA, 5.0);
    let mut n = 0;
    for (ijk, p) in window_voxels(&r) {
        let e = s(p);
        // Trilinear corners lie within √3·h of the sample: inside that margin the band is exact input.
        if e.abs() < 2.0 - 0.5 * 3f64.sqrt() {
            assert!(
                (r.value(ijk) as f64 - e).abs() < 0.03,
                "{ijk}: {} vs {e}",
                r.value(ijk)
            );
            n += 1;
        } else if e < -2.0 - 0.5 * 3f64.sqrt() {
            assert_eq!(r.value(ijk), -2.0, "{ijk} {p} e={e}");
            assert!(!r.field.is_active(ijk));
        }
    }
    assert!(n > 10_000, "{n}");
}

#[test]
fn fog_is_zero_outside_one_inside_and_monotonic_along_a_radius() {
    let g = LevelSetGrid::openvdb(0.5);
    let ls = mesh_to_level_set(
        &icosphere(CA, 9.0, 4),
        &LevelSetParams::with_voxel_size(0.5),
    )
    .unwrap();
    let fog = sdf_to_fog(&ls.field, None);
    assert_eq!(fog.background(), 0.0);
    let centre = g.voxel_at(CA);
    assert_eq!(fog.value(centre), 1.0);
    assert!(fog.is_active(centre));
    // The interior beyond the band stays sparse: uniform active blocks of 1.
    assert!(matches!(
        ls.field.block(centre >> 3),
        Some(Block::Uniform { .. })
    ));
    assert!(
        matches!(fog.block(centre >> 3), Some(Block::Uniform { value, active: true }) if value == 1.0)
    );
    let mut prev = f32::INFINITY;
    let mut ramp = 0;
    for x in 0..30 {
        let ijk = centre + IVec3::new(x, 0, 0);
        let (d, f) = (ls.value(ijk), fog.value(ijk));
        assert!(f <= prev, "fog not monotonic at x={x}: {f} > {prev}");
        prev = f;
        if d >= 0.0 {
            assert_eq!(f, 0.0);
            assert!(!fog.is_active(ijk));
        } else {
            // fog = d / cutoff with cutoff = interior value (the whole interior band).
            assert!(
                (f - d / ls.interior).abs() < 1e-6,
                "x={x}: fog {f}, sdf {d}"
            );
            assert!(fog.is_active(ijk));
            if f > 0.0 && f < 1.0 {
                ramp += 1;
            }
        }
    }
    assert!(ramp >= 2, "ramp voxels {ramp}");
    assert_eq!(fog.value(centre + IVec3::new(40, 0, 0)), 0.0);
    // Every active fog voxel is inside the level set and in (0, 1].
    fog.for_each_active(|ijk, f| {
        assert!(f > 0.0 && f <= 1.0, "{ijk}: {f}");
        assert!(ls.value(ijk) < 0.0);
    });
    // A cutoff wider than the band is clamped to it; a narrower one steepens the ramp.
    let wide = sdf_to_fog(&ls.field, Some(100.0));
    let narrow = sdf_to_fog(&ls.field, Some(0.5));
    let band_voxel = centre + IVec3::new(17, 0, 0); // world 8.5: 0.5 inside
    assert!((ls.value(band_voxel) + 0.5).abs() < 0.01);
    assert_eq!(wide.value(band_voxel), fog.value(band_voxel));
    assert!((narrow.value(band_voxel) - ls.value(band_voxel) / -0.5).abs() < 1e-6);
    assert_eq!(narrow.value(centre), 1.0);
}

#[test]
fn conversion_does_not_depend_on_the_thread_count() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny.obj");
    let mut mesh = load_obj(path, &ObjOptions::default()).unwrap().mesh;
    // Open it (drop a few triangles) so that the per-voxel winding path runs too.
    mesh.triangles.truncate(mesh.triangles.len() - 40);
    let params = LevelSetParams::with_resolution(24);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one.install(|| mesh_to_level_set(&mesh, &params).unwrap());
    let b = mesh_to_level_set(&mesh, &params).unwrap();
    assert_eq!(a.field.data_window(), b.field.data_window());
    let mut negative = 0;
    for ijk in a.field.data_window().iter() {
        assert_eq!(a.value(ijk).to_bits(), b.value(ijk).to_bits(), "{ijk}");
        assert_eq!(a.field.is_active(ijk), b.field.is_active(ijk), "{ijk}");
        negative += (a.value(ijk) < 0.0) as usize;
    }
    assert!(negative > 100, "{negative}");
    a.validate().unwrap();
}
