//! Native fields against OpenVDB: exact round trips, voxel world positions, frustum agreement,
//! and `nimbus info` against `vdb_print -l`.

mod common;

use common::{Lcg, assert_same_grid, sphere_file, vdb_tool};
use glam::{DMat4, DQuat, DVec3, IVec3};
use nimbus::camera::{Camera, Projection};
use nimbus::field::{BlockSize, SparseField};
use nimbus::geom::Box3i;
use nimbus::grid::{Grid, GridClass};
use nimbus::mapping::{FrustumMapping, Mapping, MatrixMapping, ZDistribution};
use nimbus::vdb::{self, Compression, WriteOptions};
use std::path::Path;


fn openvdb_raw(path: &Path) -> Vec<vdb::RawGrid> {
    vdb::read_grids(path, None)
        .unwrap()
        .iter()
        .map(|g| g.to_raw().unwrap())
        .collect()
}

/// vdb_tool file → nimbus native fields → .vdb → OpenVDB is identical to the original, for every
/// compression: same active voxels, bit-identical values, same transform.
#[test]
fn vdb_tool_files_round_trip_exactly_through_native_fields() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    sphere_file(d, "sphere.vdb");
    vdb_tool(
        d,
        &[
            "-quiet",
            "-platonic",
            "f=12",
            "s=1.5",
            "d=64",
            "name=dodec",
            "-o",
            "platonic.vdb",
        ],
    );
    vdb_tool(
        d,
        &[
            "-quiet", "-sphere", "r=1.0", "d=64", "-ls2fog", "name=fog", "-o", "fog.vdb",
        ],
    );
    vdb_tool(
        d,
        &[
            "-quiet",
            "-platonic",
            "f=8",
            "d=48",
            "-ls2fog",
            "name=octfog",
            "-o",
            "octfog.vdb",
        ],
    );
    vdb_tool(
        d,
        &[
            "-quiet", "-sphere", "r=1.0", "d=32", "-grad", "-o", "grad.vdb",
        ],
    );
    for name in [
        "sphere.vdb",
        "platonic.vdb",
        "fog.vdb",
        "octfog.vdb",
        "grad.vdb",
    ] {
        let src = d.join(name);
        let original = openvdb_raw(&src);
        let file = vdb::read_file(&src, None).unwrap();
        assert_eq!(file.grids.len(), original.len());
        for (compression, tag) in [
            (Compression::Zip, "zip"),
            (Compression::None, "none"),
            (Compression::Blosc, "blosc"),
        ] {
            let out = d.join(format!("{name}.{tag}.vdb"));
            let grids: Vec<Grid> = file.grids.iter().map(|(g, _)| g.clone()).collect();
            vdb::write_file(
                &out,
                &grids,
                WriteOptions {
                    compression,
                    half: false,
                },
            )
            .unwrap();
            let back = openvdb_raw(&out);
            for (a, b) in original.iter().zip(&back) {
                assert_same_grid(a, b);
            }
        }
        // Active voxel counts agree with OpenVDB's own statistics.
        for (g, s) in &file.grids {
            assert_eq!(g.active_voxel_count(), s.active_voxels, "{name}");
        }
    }
}

/// Reading with 16³ or 32³ blocks and writing again keeps every voxel (the tree is re-cut into leaves).
#[test]
fn larger_blocks_round_trip_voxel_for_voxel() {
    let dir = tempfile::tempdir().unwrap();
    vdb_tool(
        dir.path(),
        &[
            "-quiet", "-sphere", "r=1.0", "d=48", "-ls2fog", "name=fog", "-o", "fog.vdb",
        ],
    );
    let src = dir.path().join("fog.vdb");
    let original = vdb::read_file(&src, None).unwrap();
    let og = original.grids[0].0.as_float().unwrap();
    for bs in [BlockSize::B16, BlockSize::B32] {
        let raw = vdb::read_grids(&src, None).unwrap()[0].to_raw().unwrap();
        let g = vdb::grid_from_raw(&raw, bs).unwrap();
        let out = dir.path().join("big.vdb");
        vdb::write_file(&out, &[g], WriteOptions::default()).unwrap();
        let back = vdb::read_file(&out, None).unwrap();
        let bf = back.grids[0].0.as_float().unwrap();
        assert_eq!(bf.active_voxel_count(), og.active_voxel_count());
        for p in og.data_window().dilate(2).iter() {
            assert_eq!(bf.value(p).to_bits(), og.value(p).to_bits(), "{bs:?} {p}");
            assert_eq!(bf.is_active(p), og.is_active(p), "{bs:?} {p}");
        }
    }
}

/// Every voxel lands at the same world position in both libraries, for uniform, non-uniform,
/// rotated and translated transforms, far from the origin too.
#[test]
fn voxels_land_at_the_same_world_position_in_both_libraries() {
    let dir = tempfile::tempdir().unwrap();
    let rot = DMat4::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0));
    let cases = [
        ("uniform", DMat4::from_scale(DVec3::splat(0.25))),
        ("nonuniform", DMat4::from_scale(DVec3::new(0.1, 0.4, 2.5))),
        (
            "rotated",
            rot * DMat4::from_scale(DVec3::new(0.5, 0.5, 0.5)),
        ),
        (
            "translated",
            DMat4::from_translation(DVec3::new(3.0, -7.0, 11.0))
                * DMat4::from_scale(DVec3::splat(0.3)),
        ),
        (
            "far",
            DMat4::from_translation(DVec3::new(1.0e6, -2.5e5, 7.0e5))
                * rot
                * DMat4::from_scale(DVec3::new(0.01, 0.02, 0.03)),
        ),
    ];
    for (tag, i2w) in cases {
        let dw = Box3i::new(IVec3::new(-20, 3, 100), IVec3::new(30, 40, 140));
        let mut f = SparseField::new(dw, dw, 0.0f32);
        f.par_fill(dw, |p| Some((p.x + 2 * p.y - p.z) as f32));
        // Build the mapping from nimbus's own voxel-to-world, as a native user would.
        let v2w = i2w * DMat4::from_translation(DVec3::splat(-0.5));
        f.set_mapping_exact(Mapping::Matrix(
            MatrixMapping::from_voxel_to_world(v2w, dw).unwrap(),
        ));
        let out = dir.path().join(format!("{tag}.vdb"));
        vdb::write_file(
            &out,
            &[Grid::float(tag, GridClass::FogVolume, f.clone())],
            WriteOptions::default(),
        )
        .unwrap();
        let h = &vdb::read_grids(&out, None).unwrap()[0];
        let mut rng = Lcg(5);
        let ijk: Vec<IVec3> = (0..200)
            .map(|_| {
                dw.min
                    + (dw.dims().as_dvec3() * DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()))
                        .floor()
                        .as_ivec3()
            })
            .collect();
        let ovdb = h
            .index_to_world(&ijk.iter().map(|p| p.as_dvec3()).collect::<Vec<_>>())
            .unwrap();
        let scale = i2w
            .x_axis
            .length()
            .max(i2w.y_axis.length())
            .max(i2w.z_axis.length());
        let tol = 1e-12 * (1.0 + i2w.w_axis.truncate().length()) + 1e-12 * scale;
        for (p, w) in ijk.iter().zip(&ovdb) {
            let ws_p = f.mapping().voxel_to_world(nimbus::geom::disc_to_cont3(*p));
            assert!(
                (ws_p - *w).length() <= tol * 10.0,
                "{tag}: voxel {p}: nimbus {ws_p} vs OpenVDB {w}"
            );
        }
        // The values OpenVDB reads at those voxels are ours.
        let (vals, _) = h.get_values(&ijk).unwrap();
        for (p, v) in ijk.iter().zip(vals) {
            assert_eq!(v, f.value(*p));
        }
        // Reading back reproduces the mapping exactly.
        let back = vdb::read_file(&out, None).unwrap();
        let bm = back.grids[0].0.mapping();
        for p in &ijk {
            let c = nimbus::geom::disc_to_cont3(*p);
            assert!((bm.voxel_to_world(c) - f.mapping().voxel_to_world(c)).length() <= tol * 10.0);
        }
    }
}

/// A frustum-mapped native field written to .vdb and read back by OpenVDB maps random world points
/// to the same voxel coordinates as nimbus, within 1e-4 voxel.
#[test]
fn frustum_fields_map_world_points_like_openvdb() {
    let dir = tempfile::tempdir().unwrap();
    let cams = [
        Camera::look_at(
            DVec3::new(0.0, 1.0, 10.0),
            DVec3::ZERO,
            DVec3::Y,
            Projection::Perspective { fov_x_deg: 40.0 },
            16.0 / 9.0,
            1.0,
            30.0,
        )
        .unwrap(),
        Camera::look_at(
            DVec3::new(1.0e5, 2.0e3, -4.0e4),
            DVec3::new(1.0e5 + 3.0, 2.0e3, -4.0e4 + 1.0),
            DVec3::Y,
            Projection::Perspective { fov_x_deg: 65.0 },
            1.0,
            0.5,
            50.0,
        )
        .unwrap(),
        Camera::look_at(
            DVec3::new(5.0, 5.0, 5.0),
            DVec3::ZERO,
            DVec3::Z,
            Projection::Orthographic { frame_width: 8.0 },
            0.75,
            0.1,
            20.0,
        )
        .unwrap(),
    ];
    for (k, cam) in cams.iter().enumerate() {
        let ext = Box3i::new(IVec3::ZERO, IVec3::new(95, 53, 63));
        let mut f = SparseField::new(ext, ext, 0.0f32);
        f.fill_box(Box3i::new(IVec3::splat(8), IVec3::splat(23)), 1.0, true);
        f.set_mapping(Mapping::Frustum(
            FrustumMapping::new(cam, ext, ZDistribution::Uniform).unwrap(),
        ));
        let out = dir.path().join(format!("frustum{k}.vdb"));
        vdb::write_file(
            &out,
            &[Grid::float("density", GridClass::FogVolume, f.clone())],
            WriteOptions::default(),
        )
        .unwrap();
        let h = &vdb::read_grids(&out, None).unwrap()[0];
        let mut rng = Lcg(9 + k as u64);
        let m = f.mapping();
        // Random points inside the frustum (and a little outside it).
        let ws: Vec<DVec3> = (0..500)
            .map(|_| {
                m.local_to_world(DVec3::new(
                    rng.next_f64() * 1.2 - 0.1,
                    rng.next_f64() * 1.2 - 0.1,
                    rng.next_f64(),
                ))
            })
            .collect();
        let idx = h.world_to_index(&ws).unwrap();
        for (w, i) in ws.iter().zip(&idx) {
            let ours = m.world_to_voxel(*w) - DVec3::splat(0.5);
            assert!(
                (ours - *i).abs().max_element() < 1e-4,
                "camera {k}: {w}: nimbus {ours} vs OpenVDB {i}"
            );
        }
        // Read back into nimbus: the same mapping, point for point.
        let back = vdb::read_file(&out, None).unwrap();
        let bm = back.grids[0].0.mapping();
        for w in &ws {
            assert!(
                (bm.world_to_voxel(*w) - m.world_to_voxel(*w))
                    .abs()
                    .max_element()
                    < 1e-6
            );
        }
    }
}

fn vdb_print_field<'a>(text: &'a str, key: &str) -> &'a str {
    text.lines()
        .find_map(|l| l.trim().strip_prefix(key))
        .unwrap_or_else(|| panic!("no '{key}' in vdb_print output"))
        .trim()
}

/// `nimbus info --json` agrees with `vdb_print -l` on the same files.
#[test]
fn info_agrees_with_vdb_print() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    sphere_file(d, "sphere.vdb");
    vdb_tool(
        d,
        &[
            "-quiet",
            "-platonic",
            "f=20",
            "d=40",
            "-ls2fog",
            "name=ico",
            "-o",
            "ico.vdb",
        ],
    );
    for name in ["sphere.vdb", "ico.vdb"] {
        let path = d.join(name);
        let vp = std::process::Command::new("vdb_print")
            .arg("-l")
            .arg(&path)
            .output()
            .unwrap();
        let vp = String::from_utf8_lossy(&vp.stdout).to_string();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
            .args(["info", "--json"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(out.status.success());
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let g = &j["grids"][0];
        let active: u64 = vdb_print_field(&vp, "Number of active voxels:")
            .replace(',', "")
            .parse()
            .unwrap();
        assert_eq!(g["active_voxels"].as_u64().unwrap(), active, "{name}");
        let tiles: u64 = vdb_print_field(&vp, "Number of active tiles:")
            .parse()
            .unwrap();
        assert_eq!(g["vdb_active_tiles"].as_u64().unwrap(), tiles);
        // Bounding box "[-31, -31, -31] -> [31, 31, 31]".
        let bb = vdb_print_field(&vp, "Bounding box of active voxels:");
        let nums: Vec<i64> = bb
            .split(|c: char| !(c.is_ascii_digit() || c == '-'))
            .filter(|s| !s.is_empty() && *s != "-")
            .map(|s| s.parse().unwrap())
            .collect();
        let ib: Vec<i64> = g["index_bbox"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|c| c.as_array().unwrap().iter().map(|v| v.as_i64().unwrap()))
            .collect();
        assert_eq!(ib, nums, "{name} bbox");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
        let bg: f64 = vdb_print_field(&vp, "Background value:").parse().unwrap();
        assert!(close(g["background"][0].as_f64().unwrap(), bg));
        let lo: f64 = vdb_print_field(&vp, "Min value:").parse().unwrap();
        let hi: f64 = vdb_print_field(&vp, "Max value:").parse().unwrap();
        assert!(
            close(g["value_range"][0].as_f64().unwrap(), lo),
            "{name} min"
        );
        assert!(
            close(g["value_range"][1].as_f64().unwrap(), hi),
            "{name} max"
        );
        // vdb_print prints the voxel size to 3 significant digits.
        let vs: f64 = vdb_print_field(&vp, "voxel size:").parse().unwrap();
        let ours = g["voxel_size"][0].as_f64().unwrap();
        assert!(
            (ours - vs).abs() <= 5e-3 * vs,
            "{name}: voxel size {ours} vs {vs}"
        );
        let class = vdb_print_field(&vp, "class:");
        assert_eq!(g["class"].as_str().unwrap(), class);
        // The index-to-world rows as printed.
        let i2w = &g["index_to_world"];
        assert_eq!(i2w[0][0].as_f64().unwrap(), ours);
        assert_eq!(i2w[3][3].as_f64().unwrap(), 1.0);
    }
}

/// Grids of several batches of leaves (the bridge moves 8192 at a time) cross between OpenVDB
/// and native fields leaf for leaf: the batched read equals the flat-copy path (`to_raw` then
/// `grid_from_raw`) block for block, and writing, borrowed or consumed, gives OpenVDB's grid
/// back bit for bit (a vdb_tool level set with interior tiles, and a vec3 grid with inactive
/// non-background values and empty leaves that must be left out).
#[test]
fn leaves_move_in_batches_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    vdb_tool(d, &["-quiet", "-sphere", "r=1.0", "d=360", "-o", "big.vdb"]);
    let path = d.join("big.vdb");
    let raw = openvdb_raw(&path).remove(0);
    assert!(raw.leaf_origins.len() > 8192, "{} leaves: not more than one batch", raw.leaf_origins.len());
    assert!(!raw.tiles.is_empty(), "the sphere has interior tiles");
    let flat = vdb::grid_from_raw(&raw, BlockSize::B8).unwrap();
    let moved = vdb::read_file(&path, None).unwrap().grids.remove(0).0;
    common::assert_raw_identical(&vdb::grid_to_raw(&moved).unwrap(), &vdb::grid_to_raw(&flat).unwrap());
    // read_file decodes the leaves from the file straight into native blocks; moving the
    // leaves of a handle that OpenVDB's read decoded gives the same grid.
    let loaded = vdb::grid_from_handle(vdb::read_grids(&path, None).unwrap().remove(0)).unwrap();
    common::assert_raw_identical(&vdb::grid_to_raw(&moved).unwrap(), &vdb::grid_to_raw(&loaded).unwrap());
    assert_same_grid(&raw, &vdb::grid_to_handle(&moved).unwrap().to_raw().unwrap());
    let out = d.join("out.vdb");
    vdb::write_file_owned(&out, vec![moved], &[], None, WriteOptions::default()).unwrap();
    assert_same_grid(&raw, &openvdb_raw(&out)[0]);

    // A vec3 grid: one voxel set in each of 48 × 48 × 8 blocks, every third one inactive with a
    // non-background value, every seventh block only the background (an empty leaf).
    let w = Box3i::new(IVec3::ZERO, IVec3::new(48 * 8 - 1, 48 * 8 - 1, 63));
    let bg = glam::Vec3::new(0.5, -0.0, 2.0);
    let mut f = SparseField::new(w, w, bg);
    let mut rng = Lcg(7);
    for (i, bc) in Box3i::new(IVec3::ZERO, IVec3::new(47, 47, 7)).iter().enumerate() {
        let ijk = bc * 8 + IVec3::new((i % 8) as i32, (i / 8 % 8) as i32, (i / 64 % 8) as i32);
        if i % 7 == 0 {
            f.set(ijk, bg);
            f.set_active(ijk, false);
            continue;
        }
        let v = glam::Vec3::new(rng.next_f64() as f32, rng.next_f64() as f32 - 0.5, i as f32);
        f.set(ijk, v);
        if i % 3 == 0 {
            f.set_active(ijk, false);
        }
    }
    f.set_mapping_exact(Mapping::Matrix(MatrixMapping::from_index_to_world(DMat4::from_scale(DVec3::splat(0.25)), w).unwrap()));
    let mut g = Grid::vec3("vel", GridClass::Unknown, f);
    g.vector_type = Some("invariant".into()); // what OpenVDB reports for the default
    let expect = vdb::VdbGrid::from_raw(&vdb::grid_to_raw(&g).unwrap()).unwrap().to_raw().unwrap();
    assert!(expect.leaf_origins.len() > 8192, "{} leaves", expect.leaf_origins.len());
    common::assert_raw_identical(&expect, &vdb::grid_to_handle(&g).unwrap().to_raw().unwrap());
    let (a, b) = (d.join("vel_borrowed.vdb"), d.join("vel_owned.vdb"));
    vdb::write_file(&a, std::slice::from_ref(&g), WriteOptions::default()).unwrap();
    vdb::write_file_owned(&b, vec![g.clone()], &[], None, WriteOptions::default()).unwrap();
    for p in [&a, &b] {
        common::assert_raw_identical(&expect, &openvdb_raw(p)[0]);
        let back = vdb::read_file(p, None).unwrap().grids.remove(0).0;
        assert_same_grid(&vdb::grid_to_raw(&g).unwrap(), &vdb::grid_to_raw(&back).unwrap());
    }
}
