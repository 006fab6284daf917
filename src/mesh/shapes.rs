//! Analytic test meshes generated in code: icospheres and (subdivided) boxes, outward oriented.

use super::TriMesh;
use glam::DVec3;
use rustc_hash::FxHashMap;

/// Icosphere of `radius` around `centre` (world units): an icosahedron split `subdivisions` times,
/// every vertex on the sphere; `20·4^s` triangles and `10·4^s + 2` vertices.
pub fn icosphere(centre: DVec3, radius: f64, subdivisions: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut pos: Vec<DVec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut mid: FxHashMap<(u32, u32), u32> = FxHashMap::default();
        let mut midpoint = |a: u32, b: u32, pos: &mut Vec<DVec3>| -> u32 {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                pos.push(((pos[a as usize] + pos[b as usize]) * 0.5).normalize());
                pos.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(tris.len() * 4);
        for [a, b, c] in tris {
            let ab = midpoint(a, b, &mut pos);
            let bc = midpoint(b, c, &mut pos);
            let ca = midpoint(c, a, &mut pos);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    TriMesh::new(pos.into_iter().map(|p| centre + p * radius).collect(), tris)
}

/// Axis-aligned box `[min, max]` (world units) with 12 triangles.
pub fn box_mesh(min: DVec3, max: DVec3) -> TriMesh {
    box_mesh_subdivided(min, max, 1)
}

/// Axis-aligned box `[min, max]` (world units), each face split into `n × n` quads (`12·n²`
/// triangles); vertices shared along edges so the mesh is closed.
pub fn box_mesh_subdivided(min: DVec3, max: DVec3, n: u32) -> TriMesh {
    let n = n.max(1);
    let mut pos: Vec<DVec3> = Vec::new();
    let mut ids: FxHashMap<[u32; 3], u32> = FxHashMap::default();
    let mut tris = Vec::new();
    // Lattice vertex (i, j, k) in 0..=n, created once so that faces share their edges.
    let mut vid = |g: [u32; 3], pos: &mut Vec<DVec3>| -> u32 {
        *ids.entry(g).or_insert_with(|| {
            let f = DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64) / n as f64;
            pos.push(min + (max - min) * f);
            pos.len() as u32 - 1
        })
    };
    for axis in 0..3 {
        for side in 0..2u32 {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            for a in 0..n {
                for b in 0..n {
                    let corner = |da: u32, db: u32| {
                        let mut g = [0u32; 3];
                        g[axis] = side * n;
                        g[u] = a + da;
                        g[v] = b + db;
                        g
                    };
                    let q = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
                    let q = q.map(|g| vid(g, &mut pos));
                    // (u, v, axis) is right-handed: counter-clockwise in (u, v) faces +axis.
                    if side == 1 {
                        tris.push([q[0], q[1], q[2]]);
                        tris.push([q[0], q[2], q[3]]);
                    } else {
                        tris.push([q[0], q[2], q[1]]);
                        tris.push([q[0], q[3], q[2]]);
                    }
                }
            }
        }
    }
    TriMesh::new(pos, tris)
}

/// Largest distance (world units) between an icosphere's triangles and its sphere: `radius` minus
/// the smallest distance from `centre` to any triangle (the tessellation error).
pub fn icosphere_sagitta(mesh: &TriMesh, centre: DVec3, radius: f64) -> f64 {
    (0..mesh.face_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle(t);
            radius - crate::geom::point_triangle_distance(centre, a, b, c)
        })
        .fold(0.0, f64::max)
}
