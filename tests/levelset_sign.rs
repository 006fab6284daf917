//! `mesh2ls --sign winding|flood` on open meshes (a box missing its top, an open room with a
//! closed crate inside) and on closed ones (both rules agree exactly), and their refusals.

mod common;

use common::{nimbus, s, stderr};
use glam::{DVec3, IVec3};
use nimbus::commands::{Engine, Mesh2LsOptions, mesh_to_level_set_grid};
use nimbus::levelset::{LevelSet, LevelSetParams, Sign, VoxelSizing, mesh_to_level_set};
use nimbus::mesh::TriMesh;
use nimbus::mesh::shapes::box_mesh_subdivided;

/// Voxel size: 0.5 is not a multiple of it, so no voxel centre lies on a wall (where either
/// sign is right).
const H: f64 = 0.047;

/// The unit box [-0.5, 0.5]³ (8 × 8 quads per face) without its top face (z = 0.5).
fn open_box() -> TriMesh {
    let mut m = box_mesh_subdivided(DVec3::splat(-0.5), DVec3::splat(0.5), 8);
    let top = |t: &[u32; 3], m: &TriMesh| t.iter().all(|&v| m.positions[v as usize].z > 0.5 - 1e-12);
    let keep: Vec<[u32; 3]> = m.triangles.iter().filter(|t| !top(t, &m)).copied().collect();
    m.triangles = keep;
    assert!(m.boundary_edge_count() > 0);
    m
}

fn value_at(ls: &LevelSet, ws_p: DVec3) -> f32 {
    ls.field.value(ls.grid.voxel_at(ws_p))
}

fn params(sign: Sign) -> LevelSetParams {
    LevelSetParams::with_voxel_size(H).sign(sign)
}

fn negatives(ls: &LevelSet) -> u64 {
    ls.field.data_window().iter().filter(|&v| ls.field.value(v) < 0.0).count() as u64
}

#[test]
fn open_box_winding_is_inside_and_flood_is_outside() {
    let m = open_box();
    let w = mesh_to_level_set(&m, &params(Sign::Winding)).unwrap();
    let f = mesh_to_level_set(&m, &params(Sign::Flood)).unwrap();
    w.validate().unwrap();
    f.validate().unwrap();
    // Winding: the centre has w = 5/6 (five of six faces): inside, at the interior value; and a
    // voxel just inside the (closed) floor is negative at its distance to the floor.
    assert_eq!(value_at(&w, DVec3::ZERO), w.interior);
    let floor = w.grid.voxel_centre(w.grid.voxel_at(DVec3::new(0.0, 0.0, -0.5 + 2.0 * H)));
    let d_floor = floor.z + 0.5;
    assert!((value_at(&w, floor) as f64 + d_floor).abs() < 1e-6, "{}", value_at(&w, floor));
    // Flood: the room is reached through its open top: no voxel is negative, the centre is
    // outside (background) and the same floor voxel is as far above the floor, positive.
    assert_eq!(negatives(&f), 0, "flood fill left voxels inside an open box");
    assert_eq!(value_at(&f, DVec3::ZERO), f.background());
    assert!((value_at(&f, floor) as f64 - d_floor).abs() < 1e-6, "{}", value_at(&f, floor));
    // Both have the same unsigned distances everywhere.
    for v in w.field.data_window().iter().step_by(7) {
        assert_eq!(w.field.value(v).abs(), f.field.value(v).abs(), "{v}");
    }
    // Outside the box (below the floor) both are positive.
    let below = DVec3::new(0.0, 0.0, -0.5 - 2.0 * H);
    assert!(value_at(&w, below) > 0.0 && value_at(&f, below) > 0.0);
}

#[test]
fn open_room_with_a_closed_crate_inside() {
    // A room open on one side (no top) with a closed crate standing inside it: flood fill keeps
    // the crate's interior inside (it is closed), the room's air outside.
    let mut m = open_box();
    let crate_ = box_mesh_subdivided(DVec3::new(-0.2, -0.2, -0.3), DVec3::new(0.2, 0.2, 0.1), 4);
    m.append(&crate_);
    let f = mesh_to_level_set(&m, &params(Sign::Flood)).unwrap();
    let w = mesh_to_level_set(&m, &params(Sign::Winding)).unwrap();
    let in_crate = DVec3::new(0.0, 0.0, -0.1);
    let air = DVec3::new(0.35, 0.35, 0.0);
    assert!(value_at(&f, in_crate) < 0.0, "flood: crate interior");
    assert!(value_at(&f, air) > 0.0, "flood: room air");
    // Winding: the room's air has w ≈ 5/6 (inside) and the crate's interior w ≈ 11/6 (inside).
    assert!(value_at(&w, air) < 0.0, "winding: room air");
    assert!(value_at(&w, in_crate) < 0.0, "winding: crate interior");
    // Flood agrees with the crate alone inside the crate's band (closed there).
    let alone = mesh_to_level_set(&crate_, &params(Sign::Winding)).unwrap();
    let mut compared = 0;
    for v in alone.field.data_window().iter() {
        if alone.field.is_active(v) {
            let p = alone.grid.voxel_centre(v);
            if p.x.abs() < 0.3 && p.y.abs() < 0.3 && p.z < 0.2 && p.z > -0.4 {
                let (a, b) = (alone.field.value(v), f.field.value(f.grid.voxel_at(p)));
                // The room's floor is 0.2 from the crate: only voxels nearer the crate compare.
                // A voxel centre on the surface (distance 0) may take either sign.
                if (a as f64) < 0.09 && a.abs() > 1e-9 {
                    assert_eq!(a, b, "voxel {v}");
                    compared += 1;
                }
            }
        }
    }
    assert!(compared > 500, "{compared}");
}

#[test]
fn closed_meshes_get_identical_level_sets_from_both_rules() {
    let m = box_mesh_subdivided(DVec3::new(-0.4, -0.3, -0.35), DVec3::new(0.45, 0.3, 0.2), 6);
    let w = mesh_to_level_set(&m, &params(Sign::Winding)).unwrap();
    let f = mesh_to_level_set(&m, &params(Sign::Flood)).unwrap();
    assert_eq!(w.field.data_window(), f.field.data_window());
    let mut active = 0;
    for v in w.field.data_window().iter() {
        // Equal values (a voxel centre exactly on the surface may be +0 in one and -0 in the
        // other: both are right).
        let (a, b) = (w.field.value(v), f.field.value(v));
        assert!(a == b || (a.abs() < 1e-9 && b.abs() < 1e-9), "{v}: {a} {b}");
        assert_eq!(w.field.is_active(v), f.field.is_active(v), "{v}");
        active += u64::from(w.field.is_active(v));
    }
    assert!(active > 5_000, "{active}");
    let _ = IVec3::ZERO;
}

#[test]
fn flood_agrees_with_openvdb_on_the_open_box() {
    let m = open_box();
    let opts = |engine, sign| Mesh2LsOptions {
        voxel: VoxelSizing::Size(H),
        ext_band: 3.0,
        int_band: 3.0,
        engine,
        sign,
        name: "ls".into(),
    };
    let nat = mesh_to_level_set_grid(&m, &opts(Engine::Native, Some(Sign::Flood))).unwrap();
    let ovdb = mesh_to_level_set_grid(&m, &opts(Engine::OpenVdb, None)).unwrap();
    let (nat, ovdb) = (LevelSet::from_grid(&nat).unwrap(), LevelSet::from_grid(&ovdb).unwrap());
    // Both rules put the voxels more than a voxel from the walls on the same side.
    let mut compared = 0;
    for v in nat.field.data_window().iter() {
        let (a, b) = (nat.field.value(v), ovdb.field.value(v));
        if (a as f64).abs() > H && (b as f64).abs() > H {
            assert_eq!(a > 0.0, b > 0.0, "voxel {v}: native {a}, OpenVDB {b}");
            compared += 1;
        }
    }
    assert!(compared > 10_000, "{compared}");
    // OpenVDB has no winding rule: asking for it is refused, naming the alternative.
    let e = mesh_to_level_set_grid(&m, &opts(Engine::OpenVdb, Some(Sign::Winding))).unwrap_err();
    assert!(e.to_string().contains("--sign flood"), "{e}");
}

#[test]
fn flood_needs_a_band_above_one_voxel_and_the_cli_takes_both_names() {
    let m = open_box();
    for band in [1.0, 0.5] {
        let e = mesh_to_level_set(&m, &params(Sign::Flood).bands(band, band)).unwrap_err();
        assert!(e.to_string().contains("above one voxel"), "{e}");
    }
    assert!(mesh_to_level_set(&m, &params(Sign::Flood).bands(1.5, 1.0)).is_ok());
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("open.obj");
    let mut text = String::new();
    for p in &m.positions {
        text += &format!("v {} {} {}\n", p.x, p.y, p.z);
    }
    for t in &m.triangles {
        text += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    std::fs::write(&obj, text).unwrap();
    let out = dir.path().join("o.vdb");
    for sign in ["winding", "flood"] {
        let o = nimbus(&["mesh2ls", s(&obj), "-o", s(&out), "--voxel-size", "0.047", "--sign", sign]);
        assert!(o.status.success(), "{sign}: {}", stderr(&o));
    }
    let o = nimbus(&["mesh2ls", s(&obj), "-o", s(&out), "--voxel-size", "0.05", "--sign", "even-odd"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("winding") && stderr(&o).contains("flood"), "{}", stderr(&o));
    let o = nimbus(&["mesh2ls", s(&obj), "-o", s(&out), "--voxel-size", "0.05", "--sign", "flood", "--ext-band", "1", "--int-band", "1"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// The unit box (12 × 12 quads per face) without its top and with every 23rd triangle
/// removed: one big opening plus holes everywhere.
fn holey_box() -> TriMesh {
    let mut m = open_box_n(12);
    m.triangles = m.triangles.iter().enumerate().filter(|(i, _)| i % 23 != 7).map(|(_, t)| *t).collect();
    m
}

fn open_box_n(n: u32) -> TriMesh {
    let mut m = box_mesh_subdivided(DVec3::splat(-0.5), DVec3::splat(0.5), n);
    let top = |t: &[u32; 3], m: &TriMesh| t.iter().all(|&v| m.positions[v as usize].z > 0.5 - 1e-12);
    m.triangles = m.triangles.iter().filter(|t| !top(t, &m)).copied().collect();
    m
}

#[test]
fn open_mesh_signs_are_the_exact_winding_number_signs_on_every_band_voxel() {
    // Signs on open meshes come from the closed mesh's integer winding number minus the hole
    // patches' (bounded, or summed exactly near 1/2): they must be the sign of the exact
    // winding number (all triangles' solid angles summed) at every band voxel, except within
    // 1e-9 of w = 1/2 where rounding decides.
    let bunny = nimbus::mesh::load_obj(concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny.obj"), &Default::default()).unwrap().mesh;
    let mut holey_bunny = bunny.clone();
    holey_bunny.triangles = bunny.triangles.iter().enumerate().filter(|(i, _)| i % 20 != 3).map(|(_, t)| *t).collect();
    // The open box on the voxel lattice (voxel size 1/16): a layer of voxel centres lies in the
    // opening's plane, where w = 1/2 exactly (1 − 1/2 from below); either sign is right there.
    let lattice = LevelSetParams::with_voxel_size(0.0625).sign(Sign::Winding);
    for (name, m, p, max_half) in [
        ("holey box", holey_box(), params(Sign::Winding), 10),
        ("bunny with 5% holes", holey_bunny, LevelSetParams::with_resolution(40), 10),
        ("open box on the lattice", open_box_n(8), lattice, 16 * 16),
    ] {
        assert!(m.boundary_edge_count() > 30, "{name}");
        let ls = mesh_to_level_set(&m, &p).unwrap();
        ls.validate().unwrap();
        let (mut checked, mut inside, mut near_half) = (0u64, 0u64, 0u64);
        for v in ls.field.data_window().iter() {
            if !ls.field.is_active(v) {
                continue;
            }
            let ws_p = ls.grid.voxel_centre(v);
            let w = nimbus::levelset::winding_number_brute_force(&m, ws_p);
            if (w - 0.5).abs() < 1e-9 {
                near_half += 1;
                continue;
            }
            let got = ls.field.value(v);
            assert_eq!(got < 0.0, w > 0.5, "{name}: voxel {v}: value {got}, winding number {w}");
            checked += 1;
            inside += u64::from(w > 0.5);
        }
        assert!(checked > 3_000 && inside > 1_000 && checked - inside > 1_000, "{name}: {checked} checked, {inside} inside");
        assert!(near_half < max_half, "{name}: {near_half}");
    }
}
