//! OBJ files as exporters write them (tests/data/obj/README.md names each source) and the loader's
//! extremes: byte-order marks, Latin-1 bytes, missing or broken material libraries, f64
//! coordinates far from the origin, tiny meshes; every file also goes through `nimbus mesh2ls`.

use glam::DVec3;
use nimbus::levelset::{LevelSetParams, mesh_to_level_set};
use nimbus::mesh::{ObjOptions, load_obj, load_obj_str};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/obj").join(name)
}

const EXPORTERS: [&str; 5] = ["blender_cube.obj", "maya_cube.obj", "max_box_negative.obj", "zbrush_ngon.obj", "latin1_bom.obj"];

#[test]
fn exporter_files_load_as_closed_cubes_of_volume_8() {
    for f in EXPORTERS {
        let m = load_obj(data(f), &ObjOptions::default()).unwrap_or_else(|e| panic!("{f}: {e}"));
        let v = m.mesh.signed_volume();
        assert!((v - 8.0).abs() < 1e-12, "{f}: volume {v}");
        let (lo, hi) = m.mesh.bounds().unwrap();
        assert_eq!((lo, hi), (DVec3::splat(-1.0), DVec3::ONE), "{f}");
        // Only the fans of the n-gons (with collinear corners) leave zero-area slivers.
        if f != "zbrush_ngon.obj" {
            assert_eq!(m.mesh.boundary_edge_count(), 0, "{f}");
            assert_eq!(m.face_count, 12, "{f}: line and point elements are no faces");
        }
    }
}

#[test]
fn materials_are_never_needed_and_problems_are_warnings() {
    let max = load_obj(data("max_box_negative.obj"), &ObjOptions::default()).unwrap();
    assert!(max.warnings.iter().any(|w| w.contains("missing_library.mtl") && w.contains("not found")), "{:?}", max.warnings);
    let latin = load_obj(data("latin1_bom.obj"), &ObjOptions::default()).unwrap();
    assert!(latin.warnings.iter().any(|w| w.contains("not UTF-8")), "{:?}", latin.warnings);
    assert!(latin.warnings.iter().any(|w| w.contains("usemtl")), "{:?}", latin.warnings);
    // The group name with a Latin-1 byte survives as a name with a replacement character.
    assert!(latin.objects.iter().any(|o| o.starts_with('w') && o.contains('\u{fffd}')), "{:?}", latin.objects);
    let blender = load_obj(data("blender_cube.obj"), &ObjOptions::default()).unwrap();
    assert!(blender.warnings.is_empty(), "{:?}", blender.warnings);
}

#[test]
fn byte_order_mark_does_not_hide_the_first_vertex() {
    let text = "\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let m = load_obj_str(text, Path::new("bom.obj"), &ObjOptions::default()).unwrap();
    assert_eq!(m.face_count, 1);
}

/// A unit cube centred at `c` (half-integer offsets, which f32 cannot hold at 1e7).
fn cube_at(c: f64) -> String {
    let mut s = String::new();
    for k in 0..8 {
        let p = [(k & 1) as f64 - 0.5, ((k >> 1) & 1) as f64 - 0.5, ((k >> 2) & 1) as f64 - 0.5];
        s += &format!("v {} {} {}\n", c + p[0], c + p[1], c + p[2]);
    }
    s + "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
}

#[test]
fn coordinates_are_parsed_in_f64_far_from_the_origin() {
    for c in [0.0, 1e7, -3e7] {
        let m = load_obj_str(&cube_at(c), Path::new("far.obj"), &ObjOptions::default()).unwrap();
        assert_eq!(m.face_count, 12, "cube at {c}");
        assert_eq!(m.degenerate_dropped, 0, "cube at {c}");
        let (lo, hi) = m.mesh.bounds().unwrap();
        assert_eq!(hi - lo, DVec3::ONE, "cube at {c}");
        // The level set sees the same cube wherever it is: the surface crosses the x axis through
        // the centre half a unit either side.
        let ls = mesh_to_level_set(&m.mesh, &LevelSetParams::with_voxel_size(0.1)).unwrap();
        for (p, want) in [(DVec3::new(c + 0.45, c, c), -0.05), (DVec3::new(c - 0.55, c, c), 0.05), (DVec3::new(c, c + 0.52, c), 0.02)] {
            let d = ls.sample_world(p) as f64;
            assert!((d - want).abs() < 0.01, "cube at {c}: sdf({p}) = {d}, want {want}");
        }
    }
}

#[test]
fn tiny_meshes_load_exactly() {
    let s = 1e-12;
    let text = format!("v 0 0 0\nv {s} 0 0\nv 0 {s} 0\nv 0 0 {s}\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n");
    let m = load_obj_str(&text, Path::new("tiny.obj"), &ObjOptions::default()).unwrap();
    assert_eq!(m.face_count, 4);
    assert!((m.mesh.signed_volume() - s * s * s / 6.0).abs() < 1e-6 * s * s * s);
}

#[test]
fn mesh2ls_converts_every_exporter_file() {
    let dir = tempfile::tempdir().unwrap();
    for f in EXPORTERS {
        let out = dir.path().join(f.replace(".obj", ".vdb"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
            .args(["mesh2ls", data(f).to_str().unwrap(), "--dim", "16", "-o", out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{f}: {}", String::from_utf8_lossy(&o.stderr));
        let file = nimbus::vdb::read_file(&out, None).unwrap();
        let g = &file.grids[0].0;
        // The cube's centre is one unit (8 voxels of 1/8) inside.
        let d = g.as_float().unwrap().sample_world(DVec3::ZERO, nimbus::field::Interpolation::Trilinear, nimbus::field::Outside::Background);
        assert!(d < 0.0, "{f}: centre reads {d}");
    }
}

#[test]
fn mesh2ls_prints_the_loaders_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("max.vdb");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(["mesh2ls", data("max_box_negative.obj").to_str().unwrap(), "--dim", "16", "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{e}");
    // Its material library does not exist: the geometry loads, the user is told.
    assert!(e.contains("nimbus: warning:") && e.contains("missing_library.mtl"), "{e}");
}

/// Real exports, kept as they were written (tests/data/obj/README.md names their source and
/// licence): a Blender 2.79 box and an assimp 3.0 STL→OBJ collision mesh (unwelded corners), both
/// with a missing material library. They load with a warning, are closed, and their level sets
/// enclose the mesh's own volume (divergence theorem) within 2 % at 40 voxels across.
#[test]
fn real_exporter_files_convert_to_level_sets_of_their_volume() {
    for (f, want_volume) in [("blender_domino.obj", Some(0.0254 * 0.00635 * 0.0508)), ("assimp_panda_finger.obj", None)] {
        let m = load_obj(data(f), &ObjOptions::default()).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(m.warnings.iter().any(|w| w.contains("not found")), "{f}: missing .mtl must warn: {:?}", m.warnings);
        assert_eq!(m.mesh.boundary_edge_count(), 0, "{f}: closed after welding");
        let v = m.mesh.signed_volume();
        if let Some(w) = want_volume {
            assert!((v - w).abs() < 1e-9 * w, "{f}: volume {v} vs {w}");
        }
        assert!(v > 0.0, "{f}: outward faces");
        let (lo, hi) = m.mesh.bounds().unwrap();
        let h = (hi - lo).max_element() / 40.0;
        let ls = mesh_to_level_set(&m.mesh, &LevelSetParams::with_voxel_size(h)).unwrap();
        let w = ls.field.data_window();
        // Each voxel counts the share of it inside, clamp(1/2 − φ/h, 0, 1): exact for a plane
        // through the voxel along an axis, so faces cost no half-voxel rounding.
        let inside: f64 = w.iter().map(|ijk| (0.5 - ls.field.value(ijk) as f64 / h).clamp(0.0, 1.0)).sum();
        let got = inside * h * h * h;
        eprintln!("{f}: level-set interior {got:.4e}, mesh volume {v:.4e}");
        assert!((got - v).abs() < 0.02 * v, "{f}: level-set interior {got} vs mesh volume {v}");
    }
}
