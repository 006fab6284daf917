//! Integration tests of `nimbus::mapping` and `nimbus::camera`, including agreement with an
//! independent Rust transcription of OpenVDB 10's `NonlinearFrustumMap` (math/Maps.h).

// Golden values are OpenVDB output printed with `%.17g`, kept verbatim.
#![allow(clippy::excessive_precision)]

use glam::{DMat4, DVec3, DVec4, IVec3};
use nimbus::camera::{Camera, Projection};
use nimbus::geom::Box3i;
use nimbus::mapping::{FrustumMapping, Mapping, MappingError, MatrixMapping, ZDistribution};
use nimbus::vdb::{UnsupportedForOpenVdb, VdbFrustum, frustum_from_vdb, frustum_to_vdb};

// ---------------------------------------------------------------------------------------------
// Helpers

/// Small deterministic PRNG (xorshift64*), so the tests need no extra crate.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    fn vec(&mut self, lo: DVec3, hi: DVec3) -> DVec3 {
        DVec3::new(
            self.range(lo.x, hi.x),
            self.range(lo.y, hi.y),
            self.range(lo.z, hi.z),
        )
    }
}

fn close(a: DVec3, b: DVec3, tol: f64) -> bool {
    (a - b).abs().max_element() <= tol
}

// ---------------------------------------------------------------------------------------------
// Transcription of OpenVDB's NonlinearFrustumMap, in OpenVDB's own conventions: index space with
// voxel centres at integers, and a row-vector affine second map (`p' = p · M`, translation in
// row 3, `m[row][col]`).

struct OvdbFrustum {
    bbox_min: [f64; 3],
    bbox_max: [f64; 3],
    taper: f64,
    depth: f64,
    /// Row-major, row-vector convention (OpenVDB `Mat4d`).
    second: [[f64; 4]; 4],
}

impl OvdbFrustum {
    /// From nimbus's `VdbFrustum` (glam column-major elements == OpenVDB row-major elements).
    fn from_vdb(f: &VdbFrustum) -> Self {
        let a = f.second_map.to_cols_array();
        let mut second = [[0.0; 4]; 4];
        for r in 0..4 {
            for c in 0..4 {
                second[r][c] = a[4 * r + c];
            }
        }
        OvdbFrustum {
            bbox_min: f.bbox_min.to_array(),
            bbox_max: f.bbox_max.to_array(),
            taper: f.taper,
            depth: f.depth,
            second,
        }
    }

    /// `NonlinearFrustumMap::init()` derived values: (lx, ly, lz, xo, yo, gamma, depth_on_lz).
    fn derived(&self) -> (f64, f64, f64, f64, f64, f64, f64) {
        let lx = self.bbox_max[0] - self.bbox_min[0];
        let ly = self.bbox_max[1] - self.bbox_min[1];
        let lz = self.bbox_max[2] - self.bbox_min[2];
        let gamma = (1.0 / self.taper - 1.0) / self.depth;
        (lx, ly, lz, 0.5 * lx, 0.5 * ly, gamma, self.depth / lz)
    }

    fn apply_frustum_map(&self, i: [f64; 3]) -> [f64; 3] {
        let (lx, _ly, _lz, xo, yo, gamma, depth_on_lz) = self.derived();
        let mut out = [
            i[0] - self.bbox_min[0],
            i[1] - self.bbox_min[1],
            i[2] - self.bbox_min[2],
        ];
        out[0] -= xo;
        out[1] -= yo;
        out[2] *= depth_on_lz;
        let scale = (gamma * out[2] + 1.0) / lx;
        out[0] *= scale;
        out[1] *= scale;
        out
    }

    fn apply_frustum_inverse_map(&self, p: [f64; 3]) -> [f64; 3] {
        let (lx, _ly, _lz, xo, yo, gamma, depth_on_lz) = self.derived();
        let mut out = p;
        let inv_scale = lx / (gamma * out[2] + 1.0);
        out[0] *= inv_scale;
        out[1] *= inv_scale;
        out[0] += xo;
        out[1] += yo;
        out[2] /= depth_on_lz;
        [
            out[0] + self.bbox_min[0],
            out[1] + self.bbox_min[1],
            out[2] + self.bbox_min[2],
        ]
    }

    fn second_apply(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.second;
        let mut o = [0.0; 3];
        for c in 0..3 {
            o[c] = p[0] * m[0][c] + p[1] * m[1][c] + p[2] * m[2][c] + m[3][c];
        }
        o
    }

    fn second_apply_inverse(&self, w: [f64; 3]) -> [f64; 3] {
        // Solve p · A = w − t with the 3×3 A by Cramer's rule.
        let m = &self.second;
        let b = [w[0] - m[3][0], w[1] - m[3][1], w[2] - m[3][2]];
        // p · A = b  ⇔  Aᵀ pᵀ = bᵀ; column j of Aᵀ is row j of A.
        let det3 = |c0: [f64; 3], c1: [f64; 3], c2: [f64; 3]| {
            c0[0] * (c1[1] * c2[2] - c1[2] * c2[1]) - c1[0] * (c0[1] * c2[2] - c0[2] * c2[1])
                + c2[0] * (c0[1] * c1[2] - c0[2] * c1[1])
        };
        let r = |j: usize| [m[j][0], m[j][1], m[j][2]];
        let d = det3(r(0), r(1), r(2));
        [
            det3(b, r(1), r(2)) / d,
            det3(r(0), b, r(2)) / d,
            det3(r(0), r(1), b) / d,
        ]
    }

    /// `NonlinearFrustumMap::applyMap`: index → world.
    fn index_to_world(&self, i: DVec3) -> DVec3 {
        DVec3::from_array(self.second_apply(self.apply_frustum_map(i.to_array())))
    }

    /// `NonlinearFrustumMap::applyInverseMap`: world → index.
    fn world_to_index(&self, w: DVec3) -> DVec3 {
        DVec3::from_array(self.apply_frustum_inverse_map(self.second_apply_inverse(w.to_array())))
    }
}

/// Check that nimbus `m` and OpenVDB frustum `o` agree: world → index to 1e-4 voxel on world points
/// from `ws_points`, and index → world on the same points' indices.
fn assert_agrees(m: &FrustumMapping, o: &OvdbFrustum, ws_points: &[DVec3], label: &str) {
    for &ws in ws_points {
        let nimbus_index = m.world_to_voxel(ws) - DVec3::splat(0.5);
        let vdb_index = o.world_to_index(ws);
        assert!(
            close(nimbus_index, vdb_index, 1e-4),
            "{label}: world {ws} → nimbus index {nimbus_index}, OpenVDB index {vdb_index}"
        );
        let back = o.index_to_world(vdb_index);
        let scale = ws.abs().max_element().max(1.0);
        assert!(
            close(back, ws, 1e-9 * scale),
            "{label}: transcription round trip {ws} → {back}"
        );
        let nimbus_ws = m.voxel_to_world(vdb_index + DVec3::splat(0.5));
        assert!(
            close(nimbus_ws, ws, 1e-9 * scale),
            "{label}: {ws} vs {nimbus_ws}"
        );
    }
}

/// Random world points in and around the camera's view volume (screen [-0.2,1.2]², depth
/// [0.8·near, 1.2·far]) generated through the camera alone.
fn camera_points(cam: &Camera, rng: &mut Rng, n: usize) -> Vec<DVec3> {
    let (near, far) = (cam.near(), cam.far());
    let d_lo = if cam.is_perspective() {
        0.8 * near
    } else {
        near - 0.2 * (far - near)
    };
    (0..n)
        .map(|_| {
            let sx = rng.range(-0.2, 1.2);
            let sy = rng.range(-0.2, 1.2);
            let d = rng.range(d_lo, 1.2 * far);
            cam.screen_to_world(sx, sy, d)
        })
        .collect()
}

fn test_cameras() -> Vec<(&'static str, Camera, Box3i)> {
    vec![
        (
            "perspective square at origin",
            Camera::new(
                DMat4::IDENTITY,
                Projection::Perspective { fov_x_deg: 60.0 },
                1.0,
                1.0,
                10.0,
            )
            .unwrap(),
            Box3i::from_res(IVec3::splat(32)),
        ),
        (
            "perspective rotated far from origin, 16:9, mismatched extents",
            Camera::from_translate_rotate(
                DVec3::new(1.0e6, -2.0e6, 5.0e5),
                DVec3::new(30.0, -45.0, 10.0),
                Projection::from_focal_length(35.0, 36.0).unwrap(),
                16.0 / 9.0,
                0.5,
                80.0,
            )
            .unwrap(),
            Box3i::new(IVec3::new(-10, 5, 0), IVec3::new(53, 40, 99)),
        ),
        (
            "orthographic rotated far from origin, tall",
            Camera::from_translate_rotate(
                DVec3::new(-3.0e5, 4.0e5, 1.0e6),
                DVec3::new(-70.0, 120.0, 33.0),
                Projection::Orthographic { frame_width: 7.0 },
                0.5,
                0.0,
                30.0,
            )
            .unwrap(),
            Box3i::new(IVec3::new(3, -7, -2), IVec3::new(20, 60, 47)),
        ),
        (
            "narrow look-at perspective, deep",
            Camera::look_at(
                DVec3::new(50.0, 20.0, -30.0),
                DVec3::new(0.0, 0.0, 0.0),
                DVec3::new(0.1, 1.0, 0.0),
                Projection::Perspective { fov_x_deg: 10.0 },
                2.0,
                1.0,
                1000.0,
            )
            .unwrap(),
            Box3i::from_res(IVec3::new(200, 100, 50)),
        ),
    ]
}

// ---------------------------------------------------------------------------------------------
// The transcription against the real library: values printed by a throwaway C++ program linked
// against OpenVDB 10.0.1 (NonlinearFrustumMap::applyMap / applyInverseMap, createFrustumTransform).

fn golden_second_map() -> DMat4 {
    // OpenVDB Mat4d rows (row-vector convention) == glam columns.
    DMat4::from_cols_array(&[
        0.9, 0.2, -0.1, 0.0, //
        -0.3, 1.1, 0.25, 0.0, //
        0.05, -0.4, 2.0, 0.0, //
        1000.0, -2000.0, 500.0, 1.0,
    ])
}

fn golden_vdb() -> VdbFrustum {
    VdbFrustum {
        bbox_min: DVec3::new(-3.0, 2.0, 1.0),
        bbox_max: DVec3::new(40.0, 25.0, 30.0),
        taper: 0.3,
        depth: 1.7,
        second_map: golden_second_map(),
    }
}

const GOLDEN_FWD: [([f64; 3], [f64; 3]); 5] = [
    (
        [-3.0, 2.0, 1.0],
        [999.63023255813948, -2000.3941860465115, 499.98313953488372],
    ),
    (
        [40.0, 25.0, 30.0],
        [1001.3175581395349, -1999.3660465116279, 503.45620155038762],
    ),
    (
        [10.25, 7.5, 13.0],
        [999.77805533279877, -2000.6584843624698, 501.37604250200479],
    ),
    (
        [-10.0, 40.0, -5.0],
        [999.57824378508417, -1999.5772333600642, 499.41052526062549],
    ),
    (
        [18.5, 13.5, 15.5],
        [1000.0425, -2000.3399999999999, 501.69999999999999],
    ),
];

const GOLDEN_INV: [([f64; 3], [f64; 3]); 3] = [
    ([1000.0, -2000.0, 500.0], [18.5, 13.5, 1.0]),
    (
        [1003.5, -1998.2, 504.1],
        [66.821660670088221, 31.486595425132919, 36.225768257896732],
    ),
    (
        [999.2, -2001.0, 502.0],
        [-0.85299001428725774, 7.0253936529222232, 17.910553791506217],
    ),
];

#[test]
fn transcription_matches_openvdb_library_values() {
    let o = OvdbFrustum::from_vdb(&golden_vdb());
    for (i, w) in GOLDEN_FWD {
        let got = o.index_to_world(DVec3::from_array(i));
        assert!(
            close(got, DVec3::from_array(w), 1e-9),
            "fwd {i:?}: {got} vs {w:?}"
        );
    }
    for (w, i) in GOLDEN_INV {
        let got = o.world_to_index(DVec3::from_array(w));
        assert!(
            close(got, DVec3::from_array(i), 1e-9),
            "inv {w:?}: {got} vs {i:?}"
        );
    }
}

#[test]
fn from_openvdb_matches_openvdb_library_values() {
    let m = frustum_from_vdb(&golden_vdb(), Box3i::from_res(IVec3::splat(40))).unwrap();
    for (i, w) in GOLDEN_FWD {
        let got = m.voxel_to_world(DVec3::from_array(i) + DVec3::splat(0.5));
        assert!(
            close(got, DVec3::from_array(w), 1e-9),
            "fwd {i:?}: {got} vs {w:?}"
        );
    }
    for (w, i) in GOLDEN_INV {
        let got = m.world_to_voxel(DVec3::from_array(w)) - DVec3::splat(0.5);
        assert!(
            close(got, DVec3::from_array(i), 1e-9),
            "inv {w:?}: {got} vs {i:?}"
        );
    }
}

#[test]
fn from_openvdb_matches_create_frustum_transform() {
    // Transform::createFrustumTransform(BBoxd((0,0,0),(100,50,80)), taper 0.5, depth 2, voxel 0.25)
    // stores exactly this map (second map = uniform scale 0.25), as printed by OpenVDB 10.0.1.
    let f = VdbFrustum {
        bbox_min: DVec3::ZERO,
        bbox_max: DVec3::new(100.0, 50.0, 80.0),
        taper: 0.5,
        depth: 2.0,
        second_map: DMat4::from_scale(DVec3::splat(0.25)),
    };
    let m = frustum_from_vdb(&f, Box3i::from_res(IVec3::new(100, 50, 80))).unwrap();
    let golden = [
        (
            [0.01, 0.02, 0.1],
            [53.333333333333336, 31.666666666666668, 16.0],
        ),
        ([-0.1, 0.05, 0.3], [25.0, 37.5, 47.999999999999993]),
        (
            [0.2, -0.08, 0.45],
            [92.10526315789474, 8.1578947368421026, 72.0],
        ),
    ];
    for (w, i) in golden {
        let got = m.world_to_voxel(DVec3::from_array(w)) - DVec3::splat(0.5);
        assert!(
            close(got, DVec3::from_array(i), 1e-9),
            "{w:?}: {got} vs {i:?}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// nimbus ↔ OpenVDB frustum agreement

#[test]
fn to_openvdb_agrees_with_openvdb_map_for_cameras() {
    let mut rng = Rng(0x1234_5678_9abc_def0);
    for (label, cam, extents) in test_cameras() {
        let m = FrustumMapping::new(&cam, extents, ZDistribution::Uniform).unwrap();
        let f = frustum_to_vdb(&m).unwrap();
        // bbox is the extents' continuous box shifted by −0.5 into index space.
        assert_eq!(
            f.bbox_min,
            extents.min.as_dvec3() - DVec3::splat(0.5),
            "{label}"
        );
        assert_eq!(
            f.bbox_max,
            extents.max.as_dvec3() + DVec3::splat(0.5),
            "{label}"
        );
        if cam.is_perspective() {
            assert!((f.taper - cam.near() / cam.far()).abs() < 1e-15, "{label}");
        } else {
            assert_eq!(f.taper, 1.0, "{label}");
        }
        let o = OvdbFrustum::from_vdb(&f);
        assert_agrees(&m, &o, &camera_points(&cam, &mut rng, 500), label);
    }
}

#[test]
fn from_openvdb_agrees_with_arbitrary_openvdb_frustums() {
    let mut rng = Rng(0xfeed_beef_cafe_f00d);
    for case in 0..40 {
        let bbox_min = rng.vec(DVec3::splat(-50.0), DVec3::splat(50.0));
        let size = rng.vec(DVec3::splat(2.0), DVec3::splat(120.0));
        let taper = if case % 5 == 0 {
            1.0
        } else {
            rng.range(0.05, 1.6)
        };
        let depth = rng.range(0.1, 5.0);
        // Random affine with shear, non-uniform scale and a translation up to 1e6.
        let mut cols = [DVec4::ZERO; 4];
        for c in cols.iter_mut().take(3) {
            *c = rng.vec(DVec3::splat(-3.0), DVec3::splat(3.0)).extend(0.0);
        }
        cols[3] = rng
            .vec(DVec3::splat(-1.0e6), DVec3::splat(1.0e6))
            .extend(1.0);
        let second_map = DMat4::from_cols(cols[0], cols[1], cols[2], cols[3]);
        if glam::DMat3::from_mat4(second_map).determinant().abs() < 0.5 {
            continue;
        }
        let f = VdbFrustum {
            bbox_min,
            bbox_max: bbox_min + size,
            taper,
            depth,
            second_map,
        };
        let extents = Box3i::new(
            bbox_min.round().as_ivec3(),
            (bbox_min + size).round().as_ivec3(),
        );
        let m = frustum_from_vdb(&f, extents).unwrap();
        let o = OvdbFrustum::from_vdb(&f);
        // World points from random index points in the bbox grown by 10% on each side.
        let pts: Vec<DVec3> = (0..200)
            .map(|_| {
                let l = rng.vec(DVec3::splat(-0.1), DVec3::splat(1.1));
                o.index_to_world(bbox_min + l * size)
            })
            .collect();
        assert_agrees(&m, &o, &pts, &format!("random frustum {case}"));
        // And writing it back out reproduces the same index-to-world map.
        let o2 = OvdbFrustum::from_vdb(&frustum_to_vdb(&m).unwrap());
        for &ws in &pts {
            assert!(
                close(o2.world_to_index(ws), o.world_to_index(ws), 1e-6),
                "case {case}"
            );
        }
    }
}

#[test]
fn openvdb_round_trip_preserves_camera_frustum() {
    let mut rng = Rng(42);
    for (label, cam, extents) in test_cameras() {
        let m = FrustumMapping::new(&cam, extents, ZDistribution::Uniform).unwrap();
        let back = frustum_from_vdb(&frustum_to_vdb(&m).unwrap(), extents).unwrap();
        assert!(back.camera().is_none());
        for ws in camera_points(&cam, &mut rng, 100) {
            assert!(
                close(back.world_to_voxel(ws), m.world_to_voxel(ws), 1e-6),
                "{label}"
            );
        }
    }
}

#[test]
fn perspective_z_distribution_is_not_representable_in_openvdb() {
    let (_, cam, extents) = test_cameras().remove(0);
    let m = FrustumMapping::new(&cam, extents, ZDistribution::Perspective).unwrap();
    assert!(matches!(frustum_to_vdb(&m), Err(UnsupportedForOpenVdb(_))));
}

// ---------------------------------------------------------------------------------------------
// Matrix mappings

fn far_matrix_mapping() -> MatrixMapping {
    let extents = Box3i::new(IVec3::new(-20, 3, 100), IVec3::new(75, 64, 180));
    let l2w = DMat4::from_translation(DVec3::new(1.0e6, -3.0e6, 2.5e6))
        * DMat4::from_rotation_y(0.7)
        * DMat4::from_rotation_x(-0.3)
        * DMat4::from_scale(DVec3::new(12.0, 7.5, 20.0));
    MatrixMapping::new(l2w, extents).unwrap()
}

#[test]
fn matrix_round_trips_far_from_origin() {
    let m = Mapping::Matrix(far_matrix_mapping());
    let mut rng = Rng(7);
    for _ in 0..1000 {
        let vs = rng.vec(
            DVec3::new(-50.0, -10.0, 80.0),
            DVec3::new(100.0, 90.0, 200.0),
        );
        let ws = m.voxel_to_world(vs);
        let back = m.voxel_to_world(m.world_to_voxel(ws));
        assert!((back - ws).length() <= 1e-9 * ws.length(), "{ws} → {back}");
        let vs_back = m.world_to_voxel(ws);
        assert!(
            (vs_back - vs).length() <= 1e-9 * vs.length().max(1.0),
            "{vs} → {vs_back}"
        );
        let ls = m.world_to_local(ws);
        assert!((m.local_to_world(ls) - ws).length() <= 1e-9 * ws.length());
        assert!((m.local_to_voxel(m.voxel_to_local(vs)) - vs).length() <= 1e-12 * vs.length());
    }
}

#[test]
fn local_corners_hit_extents_corners() {
    let m = far_matrix_mapping();
    let e = m.extents();
    let (lo, hi) = e.cont_bounds();
    for c in 0..8 {
        let ls = DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64);
        let want = lo + ls * (hi - lo);
        assert!(close(m.local_to_voxel(ls), want, 1e-12));
        let vs = m.world_to_voxel(m.local_to_world(ls));
        assert!(close(vs, want, 1e-6), "corner {ls}: {vs} vs {want}");
    }
    // Voxel centres sit half a voxel inside the local box.
    let first = m.voxel_to_local(DVec3::new(-19.5, 3.5, 100.5));
    assert!(close(
        first,
        DVec3::new(0.5 / 96.0, 0.5 / 62.0, 0.5 / 81.0),
        1e-12
    ));
}

#[test]
fn set_extents_keeps_local_to_world() {
    for mut m in [Mapping::Matrix(far_matrix_mapping()), {
        let (_, cam, e) = test_cameras().remove(1);
        Mapping::Frustum(FrustumMapping::new(&cam, e, ZDistribution::Perspective).unwrap())
    }] {
        let samples = [
            DVec3::ZERO,
            DVec3::ONE,
            DVec3::new(0.25, 0.5, 0.75),
            DVec3::new(1.2, -0.1, 0.4),
        ];
        let before: Vec<DVec3> = samples.iter().map(|&l| m.local_to_world(l)).collect();
        let vs_before = m.world_to_voxel(before[2]);
        let new_extents = Box3i::new(IVec3::new(0, 0, 0), IVec3::new(9, 19, 29));
        m.set_extents(new_extents);
        assert_eq!(m.extents(), new_extents);
        for (&l, &ws) in samples.iter().zip(&before) {
            assert!((m.local_to_world(l) - ws).length() <= 1e-9 * ws.length().max(1.0));
        }
        // The voxel transform did change: local (0.25, 0.5, 0.75) is now voxel (2.5, 10, 22.5).
        let vs_after = m.world_to_voxel(before[2]);
        assert!(
            close(vs_after, DVec3::new(2.5, 10.0, 22.5), 1e-6),
            "{vs_after}"
        );
        assert!(!close(vs_before, vs_after, 1e-3));
    }
}

#[test]
fn uniform_voxel_size_is_constant() {
    let extents = Box3i::new(IVec3::new(-5, -5, -5), IVec3::new(50, 60, 70));
    let m = Mapping::Matrix(MatrixMapping::uniform(
        0.1,
        DVec3::new(1.0e6, 2.0, -3.0e5),
        extents,
    ));
    let mut rng = Rng(99);
    for _ in 0..100 {
        let ws = rng.vec(DVec3::splat(-1.0e6), DVec3::splat(1.0e6));
        assert!(close(m.voxel_size(ws), DVec3::splat(0.1), 1e-15));
    }
    assert!(m.is_linear());
    // Voxel-space point 0 is the world origin given.
    assert_eq!(
        m.voxel_to_world(DVec3::ZERO),
        DVec3::new(1.0e6, 2.0, -3.0e5)
    );
    // Voxel (0,0,0)'s centre is half a voxel from there.
    assert!(close(
        m.voxel_to_world(DVec3::splat(0.5)),
        DVec3::new(1.0e6 + 0.05, 2.05, -3.0e5 + 0.05),
        1e-9
    ));
}

#[test]
fn from_voxel_to_world_accepts_openvdb_index_to_world_with_half_shift() {
    // OpenVDB: index i ↦ world = 0.5·i + (10, 20, 30). nimbus voxel vs = i + 0.5, so the bridge
    // passes index_to_world · translate(−0.5).
    let index_to_world = DMat4::from_translation(DVec3::new(10.0, 20.0, 30.0))
        * DMat4::from_scale(DVec3::splat(0.5));
    let v2w = index_to_world * DMat4::from_translation(DVec3::splat(-0.5));
    let m = MatrixMapping::from_voxel_to_world(v2w, Box3i::from_res(IVec3::splat(8))).unwrap();
    // OpenVDB voxel (0,0,0) centre at world (10,20,30) == nimbus voxel (0,0,0) centre.
    assert_eq!(
        m.voxel_to_world(DVec3::splat(0.5)),
        DVec3::new(10.0, 20.0, 30.0)
    );
    assert!(close(
        m.world_to_voxel(DVec3::new(10.0, 20.0, 30.0)),
        DVec3::splat(0.5),
        1e-12
    ));
    assert_eq!(m.voxel_to_world_matrix(), v2w);
}

#[test]
fn invalid_matrices_are_errors() {
    let e = Box3i::from_res(IVec3::splat(4));
    let singular = DMat4::from_cols(DVec4::X, DVec4::X, DVec4::Z, DVec4::W);
    assert!(matches!(
        MatrixMapping::new(singular, e),
        Err(MappingError::SingularMatrix(_))
    ));
    let mut nan = DMat4::IDENTITY;
    nan.y_axis.y = f64::NAN;
    assert!(matches!(
        MatrixMapping::new(nan, e),
        Err(MappingError::NonFinite(_))
    ));
    let mut proj = DMat4::IDENTITY;
    proj.z_axis.w = -1.0;
    assert!(matches!(
        MatrixMapping::from_voxel_to_world(proj, e),
        Err(MappingError::NotAffine(_))
    ));
    assert!(matches!(
        MatrixMapping::try_uniform(0.0, DVec3::ZERO, e),
        Err(MappingError::BadVoxelSize(_))
    ));
}

#[test]
fn empty_extents_never_divide_by_zero() {
    let mut m = Mapping::unit(Box3i::EMPTY);
    let p = DVec3::new(0.3, 2.0, -1.0);
    assert!(m.world_to_local(p).is_finite());
    assert_eq!(m.world_to_voxel(p), p);
    let (_, cam, _) = test_cameras().remove(0);
    let mut f =
        Mapping::Frustum(FrustumMapping::new(&cam, Box3i::EMPTY, ZDistribution::Uniform).unwrap());
    let ws = cam.screen_to_world(0.5, 0.5, 5.0);
    assert!(f.world_to_voxel(ws).is_finite() && f.voxel_size(ws).is_finite());
    m.set_extents(Box3i::EMPTY);
    f.set_extents(Box3i::EMPTY);
    assert!(m.voxel_to_local(p).is_finite() && f.voxel_to_local(p).is_finite());
}

// ---------------------------------------------------------------------------------------------
// Frustum mappings

#[test]
fn screen_corners_at_near_and_far_map_to_local_corners() {
    for (label, cam, extents) in test_cameras() {
        for zd in [ZDistribution::Uniform, ZDistribution::Perspective] {
            let m = Mapping::Frustum(FrustumMapping::new(&cam, extents, zd).unwrap());
            let (lo, hi) = extents.cont_bounds();
            for c in 0..8 {
                let l = DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64);
                let depth = if l.z == 0.0 { cam.near() } else { cam.far() };
                let ws = cam.screen_to_world(l.x, l.y, depth);
                let scale = ws.abs().max_element().max(1.0);
                assert!(
                    close(m.world_to_local(ws), l, 1e-9 * scale),
                    "{label} {zd:?} corner {l}"
                );
                assert!(
                    close(m.local_to_world(l), ws, 1e-9 * scale),
                    "{label} {zd:?} corner {l}"
                );
                assert!(
                    close(m.world_to_voxel(ws), lo + l * (hi - lo), 1e-6 * scale),
                    "{label}"
                );
            }
        }
    }
}

#[test]
fn frustum_local_xy_are_screen_coordinates() {
    let mut rng = Rng(5);
    for (label, cam, extents) in test_cameras() {
        let m = FrustumMapping::new(&cam, extents, ZDistribution::Uniform).unwrap();
        for ws in camera_points(&cam, &mut rng, 100) {
            let s = cam.world_to_screen(ws);
            let ls = m.world_to_local(ws);
            let want = DVec3::new(s.x, s.y, (s.z - cam.near()) / (cam.far() - cam.near()));
            let scale = ws.abs().max_element().max(1.0) / cam.frame_width_at(cam.near()).min(1.0);
            assert!(close(ls, want, 1e-12 * scale), "{label}: {ls} vs {want}");
        }
    }
}

#[test]
fn perspective_voxel_sizes_grow_linearly_with_depth() {
    let fov: f64 = 40.0;
    let cam = Camera::from_translate_rotate(
        DVec3::new(100.0, -50.0, 7.0),
        DVec3::new(20.0, 60.0, 0.0),
        Projection::Perspective { fov_x_deg: fov },
        2.0,
        2.0,
        50.0,
    )
    .unwrap();
    let extents = Box3i::from_res(IVec3::new(80, 60, 48));
    let m = Mapping::Frustum(FrustumMapping::new(&cam, extents, ZDistribution::Uniform).unwrap());
    let per_depth_x = 2.0 * (0.5 * fov).to_radians().tan() / 80.0;
    let per_depth_y = per_depth_x * 80.0 / (2.0 * 60.0);
    for d in [2.0, 5.0, 13.0, 31.0, 50.0] {
        let size = m.voxel_size(cam.screen_to_world(0.5, 0.5, d));
        assert!(
            (size.x - per_depth_x * d).abs() < 1e-12 * d,
            "x at {d}: {}",
            size.x
        );
        assert!(
            (size.y - per_depth_y * d).abs() < 1e-12 * d,
            "y at {d}: {}",
            size.y
        );
        assert!((size.z - 48.0 / 48.0).abs() < 1e-12, "z at {d}: {}", size.z);
    }
    assert!(!m.is_linear() && m.voxel_to_world_matrix().is_none());
}

#[test]
fn perspective_z_distribution_maps_near_far_to_0_1_and_is_monotonic() {
    for (label, cam, extents) in test_cameras() {
        let m = FrustumMapping::new(&cam, extents, ZDistribution::Perspective).unwrap();
        let z_at = |d: f64| m.world_to_local(cam.screen_to_world(0.3, 0.8, d)).z;
        let scale = cam.ws_position().abs().max_element().max(1.0);
        assert!(z_at(cam.near()).abs() < 1e-9 * scale, "{label}");
        assert!((z_at(cam.far()) - 1.0).abs() < 1e-9 * scale, "{label}");
        let mut prev = f64::NEG_INFINITY;
        for i in 0..=200 {
            let d = cam.near() + (cam.far() - cam.near()) * i as f64 / 200.0;
            let z = z_at(d);
            assert!(z > prev, "{label}: not increasing at depth {d}");
            prev = z;
            if cam.is_perspective() {
                let (n, f) = (cam.near(), cam.far());
                let want = f * (d - n) / (d * (f - n));
                assert!((z - want).abs() < 1e-9 * scale, "{label}: {z} vs {want}");
            }
        }
        // Perspective spends more voxels near the camera than uniform does (for perspective cameras).
        if cam.is_perspective() {
            let mid = 0.5 * (cam.near() + cam.far());
            assert!(z_at(mid) > 0.5, "{label}");
        }
    }
}

#[test]
fn orthographic_uniform_frustum_is_linear() {
    let (_, cam, extents) = test_cameras().remove(2);
    let m = Mapping::Frustum(FrustumMapping::new(&cam, extents, ZDistribution::Uniform).unwrap());
    assert!(m.is_linear());
    let v2w = m.voxel_to_world_matrix().unwrap();
    let mut rng = Rng(11);
    for _ in 0..50 {
        let vs = rng.vec(DVec3::splat(-5.0), DVec3::splat(60.0));
        let ws = m.voxel_to_world(vs);
        assert!(close(
            v2w.transform_point3(vs),
            ws,
            1e-9 * ws.abs().max_element()
        ));
    }
    let size = m.voxel_size(cam.ws_position());
    let d = extents.dims().as_dvec3();
    let want = DVec3::new(7.0 / d.x, 7.0 / 0.5 / d.y, 30.0 / d.z);
    assert!(close(size, want, 1e-12), "{size} vs {want}");
}

#[test]
fn frustum_world_voxel_round_trips() {
    let mut rng = Rng(3);
    for (label, cam, extents) in test_cameras() {
        for zd in [ZDistribution::Uniform, ZDistribution::Perspective] {
            let m = Mapping::Frustum(FrustumMapping::new(&cam, extents, zd).unwrap());
            for ws in camera_points(&cam, &mut rng, 100) {
                let back = m.voxel_to_world(m.world_to_voxel(ws));
                let scale = ws.abs().max_element().max(1.0);
                assert!(
                    close(back, ws, 1e-9 * scale),
                    "{label} {zd:?}: {ws} → {back}"
                );
            }
        }
    }
}

#[test]
fn invalid_frustum_inputs_are_errors() {
    let e = Box3i::from_res(IVec3::splat(8));
    let ok = VdbFrustum {
        bbox_min: DVec3::ZERO,
        bbox_max: DVec3::splat(8.0),
        taper: 0.5,
        depth: 1.0,
        second_map: DMat4::IDENTITY,
    };
    assert!(frustum_from_vdb(&ok, e).is_ok());
    let bad = [
        VdbFrustum {
            bbox_max: DVec3::new(8.0, 8.0, 0.0),
            ..ok
        },
        VdbFrustum { taper: 0.0, ..ok },
        VdbFrustum {
            taper: f64::NAN,
            ..ok
        },
        VdbFrustum { depth: 0.0, ..ok },
        VdbFrustum {
            second_map: DMat4::from_scale(DVec3::new(1.0, 1.0, 0.0)),
            ..ok
        },
        VdbFrustum {
            bbox_min: DVec3::splat(f64::INFINITY),
            ..ok
        },
    ];
    for f in bad {
        assert!(frustum_from_vdb(&f, e).is_err(), "{f:?}");
    }
    let persp = Projection::Perspective { fov_x_deg: 45.0 };
    assert!(matches!(
        Camera::new(DMat4::IDENTITY, persp, 1.0, -1.0, 5.0),
        Err(MappingError::BadNearFar { .. })
    ));
    assert!(matches!(
        Camera::new(DMat4::IDENTITY, persp, 1.0, 5.0, 5.0),
        Err(MappingError::BadNearFar { .. })
    ));
    assert!(
        Camera::new(
            DMat4::IDENTITY,
            Projection::Perspective { fov_x_deg: 0.0 },
            1.0,
            1.0,
            5.0
        )
        .is_err()
    );
    assert!(Camera::new(DMat4::IDENTITY, persp, f64::NAN, 1.0, 5.0).is_err());
    let sheared = DMat4::from_cols(DVec4::X, DVec4::new(0.3, 1.0, 0.0, 0.0), DVec4::Z, DVec4::W);
    assert!(matches!(
        Camera::new(sheared, persp, 1.0, 1.0, 5.0),
        Err(MappingError::NotRigid)
    ));
    assert!(FrustumMapping::from_parts(DMat4::IDENTITY, -0.5, ZDistribution::Uniform, e).is_err());
}
