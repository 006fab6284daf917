//! OBJ loading errors and counts, and the analytic test shapes.

use glam::DVec3;
use nimbus::mesh::shapes::{box_mesh, box_mesh_subdivided, icosphere, icosphere_sagitta};
use nimbus::mesh::{MeshError, ObjOptions, load_obj, load_obj_str};
use std::path::Path;

fn load(text: &str) -> Result<nimbus::mesh::ObjMesh, MeshError> {
    load_obj_str(text, Path::new("test.obj"), &ObjOptions::default())
}

const QUAD_AND_TRI: &str = "\
# two objects
o first
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
f 1 2 3 4
o second
v 0 0 1
v 1 0 1
v 0 1 1
f 5/1 6/1 7/1
";

#[test]
fn quads_are_triangulated_and_objects_kept() {
    let m = load(QUAD_AND_TRI).unwrap();
    assert_eq!(m.face_count, 3);
    assert_eq!(m.vertex_count, 7);
    assert_eq!(m.objects, vec!["first".to_string(), "second".to_string()]);
    assert_eq!(m.degenerate_dropped, 0);
    assert_eq!(m.mesh.face_count(), 3);
}

#[test]
fn objects_are_picked_by_name() {
    let opts = ObjOptions {
        object: Some("second".into()),
    };
    let m = load_obj_str(QUAD_AND_TRI, Path::new("x.obj"), &opts).unwrap();
    assert_eq!(m.face_count, 1);
    assert_eq!(m.vertex_count, 3);
    assert!(m.mesh.positions.iter().all(|p| p.z == 1.0));
    let opts = ObjOptions {
        object: Some("third".into()),
    };
    match load_obj_str(QUAD_AND_TRI, Path::new("x.obj"), &opts) {
        Err(MeshError::NoSuchObject {
            name, available, ..
        }) => {
            assert_eq!(name, "third");
            assert_eq!(available.len(), 2);
        }
        other => panic!("expected NoSuchObject, got {other:?}"),
    }
}

#[test]
fn empty_files_are_rejected() {
    for text in ["", "\n\n   \n", "# only a comment\n\n# another\n"] {
        match load(text) {
            Err(MeshError::Empty { path }) => assert_eq!(path, Path::new("test.obj")),
            other => panic!("expected Empty for {text:?}, got {other:?}"),
        }
    }
}

#[test]
fn points_and_lines_only_have_no_faces() {
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\np 1 2\nl 1 2 3\nf 1 2\n";
    match load(text) {
        Err(MeshError::NoFaces {
            vertices,
            points,
            lines,
            ..
        }) => {
            assert_eq!((vertices, points, lines), (3, 2, 2));
        }
        other => panic!("expected NoFaces, got {other:?}"),
    }
    assert!(matches!(
        load("v 0 0 0\nv 1 1 1\n"),
        Err(MeshError::NoFaces { vertices: 2, .. })
    ));
}

#[test]
fn malformed_lines_are_reported_with_their_line() {
    let cases = [
        ("v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", 2),
        ("v 0 0 0\nv 1 0 0\nv 0 1 x\nf 1 2 3\n", 3),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 three\n", 5),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", 4),
        ("v 0 0 0\nvn 0 0\n", 2),
    ];
    for (text, line) in cases {
        match load(text) {
            Err(e @ MeshError::Malformed { .. }) => {
                let MeshError::Malformed {
                    line: l, ref path, ..
                } = e
                else {
                    unreachable!()
                };
                assert_eq!(l, line, "{text:?}");
                assert_eq!(path, Path::new("test.obj"));
                assert!(
                    e.to_string().starts_with(&format!("test.obj:{line}:")),
                    "{e}"
                );
            }
            other => panic!("expected Malformed at {line} for {text:?}, got {other:?}"),
        }
    }
}

#[test]
fn out_of_range_indices_are_reported() {
    match load("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n") {
        Err(MeshError::IndexOutOfRange {
            line,
            index,
            vertex_count,
            ..
        }) => {
            assert_eq!((line, index, vertex_count), (4, 4, 3));
        }
        other => panic!("expected IndexOutOfRange, got {other:?}"),
    }
    // Relative indices count back from the vertices read so far.
    match load("v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n") {
        Err(MeshError::IndexOutOfRange {
            line,
            index,
            vertex_count,
            ..
        }) => {
            assert_eq!((line, index, vertex_count), (3, -3, 2));
        }
        other => panic!("expected IndexOutOfRange, got {other:?}"),
    }
    // Valid relative indices load.
    assert_eq!(
        load("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n")
            .unwrap()
            .face_count,
        1
    );
}

#[test]
fn non_finite_coordinates_are_reported() {
    for (text, line) in [
        ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", 2),
        ("v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n", 3),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1e999 0 0\nf 1 2 3\n", 4),
    ] {
        match load(text) {
            Err(MeshError::NonFinite { line: l, .. }) => assert_eq!(l, line),
            other => panic!("expected NonFinite for {text:?}, got {other:?}"),
        }
    }
}

#[test]
fn degenerate_triangles_are_dropped_and_duplicates_welded() {
    // A quad written with duplicated corner vertices, plus two zero-area triangles.
    let text = "\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 0 0
v 1 1 0
v 0 1 0
v 2 0 0
f 1 2 3
f 4 5 6
f 1 2 7
f 1 4 2
";
    let m = load(text).unwrap();
    assert_eq!(m.face_count, 2);
    assert_eq!(m.degenerate_dropped, 2); // collinear (1 2 7) and repeated corner (1 4 2)
    assert_eq!(m.vertices_welded, 2);
    assert_eq!(m.vertex_count, 4); // vertex 7 is used only by the dropped triangle
    // Only degenerate faces: a typed error.
    assert!(matches!(
        load("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"),
        Err(MeshError::AllDegenerate { dropped: 1, .. })
    ));
}

#[test]
fn missing_file_names_the_file() {
    let err = load_obj("/nonexistent/dir/mesh.obj", &ObjOptions::default()).unwrap_err();
    assert!(matches!(err, MeshError::Io { .. }));
    assert!(err.to_string().contains("/nonexistent/dir/mesh.obj"));
}

#[test]
fn bunny_loads_with_its_counts() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny.obj");
    let m = load_obj(path, &ObjOptions::default()).unwrap();
    assert_eq!(m.vertex_count, 1839);
    assert_eq!(m.face_count, 3674);
    assert_eq!(m.degenerate_dropped, 0);
    let (lo, hi) = m.mesh.bounds().unwrap();
    let size = hi - lo;
    assert!(
        size.min_element() > 5.0 && size.max_element() < 30.0,
        "{size}"
    );
    assert!(
        m.mesh.signed_volume() > 0.0,
        "bunny should be outward oriented"
    );
    // This version of the bunny is closed (its base holes were filled).
    assert_eq!(m.mesh.boundary_edge_count(), 0);
}

#[test]
fn icosphere_counts_closure_and_volume() {
    for s in 0..5 {
        let m = icosphere(DVec3::new(1.0, 2.0, 3.0), 2.0, s);
        assert_eq!(m.face_count(), 20 * 4usize.pow(s));
        assert_eq!(m.vertex_count(), 10 * 4usize.pow(s) + 2);
        assert_eq!(m.boundary_edge_count(), 0);
        for p in &m.positions {
            assert!(((*p - DVec3::new(1.0, 2.0, 3.0)).length() - 2.0).abs() < 1e-12);
        }
        // Volume between the inscribed sphere (radius − sagitta) and the sphere.
        let sag = icosphere_sagitta(&m, DVec3::new(1.0, 2.0, 3.0), 2.0);
        let v = m.signed_volume();
        let ball = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        assert!(
            v < ball(2.0) && v > ball(2.0 - sag),
            "s={s} v={v} sag={sag}"
        );
    }
}

#[test]
fn box_counts_closure_and_volume() {
    let lo = DVec3::new(-1.0, 0.0, 2.0);
    let hi = DVec3::new(2.0, 1.0, 4.0);
    for n in [1u32, 2, 5] {
        let m = box_mesh_subdivided(lo, hi, n);
        assert_eq!(m.face_count(), 12 * (n * n) as usize);
        assert_eq!(m.vertex_count(), ((n + 1).pow(3) - (n - 1).pow(3)) as usize);
        assert_eq!(m.boundary_edge_count(), 0);
        assert!((m.signed_volume() - 6.0).abs() < 1e-12);
        assert_eq!(m.bounds().unwrap(), (lo, hi));
    }
    assert_eq!(box_mesh(lo, hi).face_count(), 12);
    assert!((box_mesh(lo, hi).flipped().signed_volume() + 6.0).abs() < 1e-12);
}
