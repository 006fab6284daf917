//! Mesh → level set on inputs that stress the per-block triangle scatter and the sign
//! propagation: a random open triangle soup (every voxel against brute force), overlapping closed
//! shells (winding number 2), a box whose faces, edges and corners pass through voxel centres,
//! and the closed bunny against the winding number on every band voxel.

#[path = "common/rng.rs"]
mod rng;

use glam::{DVec3, IVec3};
use nimbus::levelset::{
    Bvh, LevelSet, LevelSetParams, mesh_distance_brute_force, mesh_to_level_set,
    winding_number_brute_force,
};
use nimbus::mesh::shapes::{box_mesh_subdivided, icosphere, icosphere_sagitta};
use nimbus::mesh::{ObjOptions, TriMesh, load_obj};
use rng::Lcg;

/// Every voxel of the level set's data window, as (voxel, world centre).
fn window_voxels(ls: &LevelSet) -> Vec<(IVec3, DVec3)> {
    ls.field
        .data_window()
        .iter()
        .map(|ijk| (ijk, ls.grid.voxel_centre(ijk)))
        .collect()
}

/// A random point in the cube `[lo, hi]³`.
fn rand_vec(rng: &mut Lcg, lo: f64, hi: f64) -> DVec3 {
    DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()) * (hi - lo) + DVec3::splat(lo)
}

/// Random triangles of all sizes and orientations, plus an axis-aligned one, a sliver and a
/// zero-area (collinear) one.
fn soup() -> TriMesh {
    let mut rng = Lcg(7);
    let mut pos = Vec::new();
    for _ in 0..30 {
        let c = rand_vec(&mut rng, 0.0, 6.0);
        let s = 0.2 + 2.5 * rng.next_f64();
        for _ in 0..3 {
            pos.push(c + rand_vec(&mut rng, -s, s));
        }
    }
    pos.extend([
        DVec3::new(1.0, 1.0, 2.0),
        DVec3::new(4.0, 1.0, 2.0),
        DVec3::new(1.0, 3.0, 2.0),
    ]);
    pos.extend([
        DVec3::new(0.5, 5.0, 0.5),
        DVec3::new(5.5, 5.01, 5.5),
        DVec3::new(3.0, 5.0, 3.0001),
    ]);
    pos.extend([
        DVec3::new(0.3, 0.2, 5.0),
        DVec3::new(2.3, 1.2, 5.0),
        DVec3::new(4.3, 2.2, 5.0),
    ]);
    let tris = (0..pos.len() as u32 / 3)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    TriMesh::new(pos, tris)
}

#[test]
fn triangle_soup_band_matches_brute_force_on_every_voxel() {
    let mesh = soup();
    assert!(mesh.boundary_edge_count() > 0);
    let h = 0.25;
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
    ls.validate().unwrap();
    let band = 3.0 * h;
    let (mut active, mut worst, mut signs) = (0, 0.0f64, 0);
    for (ijk, p) in window_voxels(&ls) {
        let d = mesh_distance_brute_force(&mesh, p);
        let v = ls.value(ijk) as f64;
        if d < band - 1e-6 {
            assert!(ls.field.is_active(ijk), "{ijk}: distance {d} but inactive");
            worst = worst.max((v.abs() - d).abs());
            active += 1;
        } else if d > band + 1e-6 {
            assert!(!ls.field.is_active(ijk), "{ijk}: distance {d} but active");
        }
        // Open mesh: every voxel's sign is its own winding number's.
        if ijk.x % 3 == 0 && d > 1e-6 {
            let w = winding_number_brute_force(&mesh, p);
            if (w - 0.5).abs() > 0.05 {
                assert_eq!(v < 0.0, w > 0.5, "{ijk}: value {v}, winding {w}");
                signs += 1;
            }
        }
    }
    assert!(active > 10_000, "active {active}");
    assert!(signs > 20_000, "signs {signs}");
    assert!(worst < 1e-5 * h, "worst distance error {worst}");
}

#[test]
fn overlapping_closed_spheres_are_inside_where_the_winding_number_is_two() {
    let (ca, cb, r) = (DVec3::ZERO, DVec3::new(3.0, 0.5, 0.0), 4.0);
    let a = icosphere(ca, r, 4);
    let sag = icosphere_sagitta(&a, ca, r);
    let mut mesh = a;
    mesh.append(&icosphere(cb, r, 4));
    assert_eq!(mesh.boundary_edge_count(), 0);
    let h = 0.25;
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
    ls.validate().unwrap();
    // Overlap centre, more than the band from both surfaces: interior value.
    assert_eq!(
        ls.value(ls.grid.voxel_at(DVec3::new(1.5, 0.25, 0.0))),
        -0.75
    );
    let (mut overlap, mut n) = (0, 0);
    for (ijk, p) in window_voxels(&ls) {
        let (sa, sb) = ((p - ca).length() - r, (p - cb).length() - r);
        if sa.abs() <= sag + 1e-9 || sb.abs() <= sag + 1e-9 {
            continue;
        }
        let v = ls.value(ijk) as f64;
        let inside = sa < 0.0 || sb < 0.0;
        assert_eq!(v < 0.0, inside, "{ijk}: value {v}, sa {sa}, sb {sb}");
        // Distance to the nearest triangle of either shell, inner parts included.
        let e = sa.abs().min(sb.abs());
        if e < 3.0 * h - sag {
            assert!((v.abs() - e).abs() <= sag + 1e-5, "{ijk}: {v} vs {e}");
            n += 1;
            overlap += (sa < 0.0 && sb < 0.0) as usize;
        }
    }
    assert!(n > 20_000 && overlap > 3_000, "band {n}, overlap {overlap}");
}

#[test]
fn box_with_faces_edges_and_corners_on_voxel_centres_keeps_exact_signs() {
    // Vertices, edges, face diagonals and faces all pass through voxel centres (world i·h).
    for (h, n) in [(1.0, 2), (0.5, 4)] {
        let (lo, hi) = (DVec3::splat(-4.0), DVec3::splat(4.0));
        let ls = mesh_to_level_set(
            &box_mesh_subdivided(lo, hi, n),
            &LevelSetParams::with_voxel_size(h),
        )
        .unwrap();
        ls.validate().unwrap();
        let (mut on, mut checked) = (0, 0);
        for (ijk, p) in window_voxels(&ls) {
            let q = p.abs() - hi;
            let e = q.max(DVec3::ZERO).length() + q.max_element().min(0.0);
            let v = ls.value(ijk) as f64;
            if e.abs() < 1e-9 {
                assert!(v.abs() < 1e-6, "{ijk}: on the surface, value {v}");
                on += 1;
            } else if e.abs() < 3.0 * h - 1e-9 {
                assert!((v - e).abs() < 1e-5, "h {h} {ijk}: value {v}, exact {e}");
                checked += 1;
            } else {
                assert_eq!(v, 3.0 * h * e.signum(), "h {h} {ijk}: exact {e}");
            }
        }
        assert!(
            on > 300 && checked > 1000,
            "h {h}: on {on}, checked {checked}"
        );
    }
}

#[test]
fn closed_bunny_signs_follow_the_winding_number_on_every_band_voxel() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny.obj");
    let mesh = load_obj(path, &ObjOptions::default()).unwrap().mesh;
    assert_eq!(mesh.boundary_edge_count(), 0);
    let ls = mesh_to_level_set(&mesh, &LevelSetParams::with_resolution(40)).unwrap();
    ls.validate().unwrap();
    let bvh = Bvh::new((0..mesh.face_count()).map(|t| mesh.triangle(t)).collect());
    let mut n = 0;
    for (ijk, p) in window_voxels(&ls) {
        if !ls.field.is_active(ijk) {
            continue;
        }
        let v = ls.value(ijk) as f64;
        let w = bvh.winding_number(p);
        if (w - 0.5).abs() > 0.1 {
            assert_eq!(v < 0.0, w > 0.5, "{ijk}: value {v}, winding {w}");
            n += 1;
        }
    }
    assert!(n > 10_000, "{n}");
}
