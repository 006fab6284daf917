//! Tests of the OpenVDB bridge against real files written by OpenVDB's `vdb_tool`.

mod common;

use std::path::Path;

use glam::{DMat4, DQuat, DVec3, IVec3, Vec3};
use nimbus::geom::Box3i;
use nimbus::vdb::{
    self, Compression, GridClass, LEAF_VOXELS, MetaValue, RawGrid, RawTile, VdbError, VdbGrid,
    VdbTransform, WriteOptions, leaf_offset,
};

use common::*;

fn read_one(path: &Path) -> VdbGrid {
    let mut grids = vdb::read_grids(path, None).expect("read");
    assert_eq!(grids.len(), 1, "expected one grid in {}", path.display());
    grids.remove(0)
}

/// read → to_raw → from_raw → write → read → to_raw, asserting nothing changes.
fn round_trip(src: &Path, dir: &Path, compression: Compression) -> (RawGrid, RawGrid) {
    let grid = read_one(src);
    let raw = grid.to_raw().expect("to_raw");
    let rebuilt = VdbGrid::from_raw(&raw).expect("from_raw");
    assert_raw_identical(&raw, &rebuilt.to_raw().unwrap());
    assert_eq!(
        grid.stats().unwrap(),
        rebuilt.stats().unwrap(),
        "stats after from_raw"
    );

    let out = dir.join(format!("rt_{compression:?}.vdb"));
    vdb::write_grids(
        &out,
        &[&rebuilt],
        WriteOptions {
            compression,
            half: false,
        },
    )
    .expect("write");
    let back = read_one(&out);
    let raw_back = back.to_raw().unwrap();
    assert_raw_identical(&raw, &raw_back);
    let (s0, s1) = (grid.stats().unwrap(), back.stats().unwrap());
    assert_eq!(
        (
            s0.active_voxels,
            s0.leaf_count,
            s0.active_tiles,
            s0.inactive_tiles,
            s0.active_bbox
        ),
        (
            s1.active_voxels,
            s1.leaf_count,
            s1.active_tiles,
            s1.inactive_tiles,
            s1.active_bbox
        )
    );
    (raw, raw_back)
}

/// Every leaf value and mask bit agrees with OpenVDB's own accessor at the same ijk, which pins
/// down the x-fastest layout independently of the transposition code.
fn assert_layout_matches_accessor(grid: &VdbGrid, raw: &RawGrid) {
    let c = raw.components;
    let mut ijk = Vec::new();
    let mut expect_vals = Vec::new();
    let mut expect_on = Vec::new();
    for (n, origin) in raw.leaf_origins.iter().enumerate() {
        for (x, y, z) in [
            (0, 0, 0),
            (1, 0, 0),
            (0, 1, 0),
            (0, 0, 1),
            (7, 3, 5),
            (2, 6, 7),
            (7, 7, 7),
        ] {
            ijk.push(*origin + IVec3::new(x as i32, y as i32, z as i32));
            let off = leaf_offset(x, y, z);
            expect_vals.extend_from_slice(&raw.leaf_values(n)[off * c..(off + 1) * c]);
            expect_on.push(raw.leaf_voxel_active(n, x, y, z));
        }
    }
    let (vals, on) = grid.get_values(&ijk).unwrap();
    assert_eq!(bits(&vals), bits(&expect_vals), "leaf values vs accessor");
    assert_eq!(on, expect_on, "mask bits vs accessor");
    assert!(
        on.iter().any(|&a| a) && on.iter().any(|&a| !a),
        "sample covers active and inactive voxels"
    );
}

#[test]
fn level_set_round_trips_bit_exactly_with_every_compression() {
    let dir = tempfile::tempdir().unwrap();
    let src = sphere_file(dir.path(), "sphere.vdb");
    let grid = read_one(&src);
    assert_eq!(grid.name(), "sphere");
    assert_eq!(grid.class(), GridClass::LevelSet);
    assert_eq!(grid.value_type(), "float");
    let stats = grid.stats().unwrap();
    assert!(
        stats.leaf_count > 100 && stats.active_voxels > 10_000,
        "{stats:?}"
    );
    assert_eq!(
        stats.active_bbox,
        Box3i::new(IVec3::splat(-31), IVec3::splat(31))
    );

    let raw = grid.to_raw().unwrap();
    // Background is the narrow-band half width: 3 voxels in world units.
    let VdbTransform::Linear { index_to_world, .. } = &raw.transform else {
        panic!("linear expected")
    };
    let voxel = index_to_world.x_axis.x;
    assert!(
        (raw.background[0] as f64 - 3.0 * voxel).abs() < 1e-6,
        "bg {:?} voxel {voxel}",
        raw.background
    );
    assert_eq!(
        raw.active_leaf_voxels(),
        stats.active_voxels,
        "a level set has no active tiles"
    );
    // The sphere's inside is made of inactive tiles at -background, and they must stay tiles.
    assert!(!raw.tiles.is_empty());
    assert!(
        raw.tiles
            .iter()
            .all(|t| !t.active && t.value[0] == -raw.background[0]),
        "{:?}",
        &raw.tiles[..1]
    );
    assert_layout_matches_accessor(&grid, &raw);

    // The SDF value at the voxel nearest the surface on +x is about zero.
    let r_index = (1.0 / voxel).round() as i32;
    let (v, on) = grid
        .get_values(&[IVec3::new(r_index, 0, 0), IVec3::ZERO])
        .unwrap();
    assert!(
        v[0].abs() <= voxel as f32 && on[0],
        "surface value {}",
        v[0]
    );
    assert_eq!(
        (v[1], on[1]),
        (-raw.background[0], false),
        "deep inside: inactive interior tile"
    );

    for c in [Compression::Zip, Compression::None] {
        round_trip(&src, dir.path(), c);
    }
    if vdb::has_blosc() {
        round_trip(&src, dir.path(), Compression::Blosc);
    } else {
        let err = vdb::write_grids(
            dir.path().join("b.vdb"),
            &[&grid],
            WriteOptions {
                compression: Compression::Blosc,
                half: false,
            },
        )
        .unwrap_err();
        assert!(matches!(err, VdbError::NoBlosc { .. }), "{err}");
    }
}

#[test]
fn fog_volume_keeps_its_active_tiles() {
    let dir = tempfile::tempdir().unwrap();
    let src = fog_file(dir.path(), "fog.vdb");
    let (raw, back) = round_trip(&src, dir.path(), Compression::Zip);
    assert_eq!(raw.class, GridClass::FogVolume);
    assert_eq!(raw.name, "fog");
    assert_eq!(bits(&raw.background), bits(&[0.0]));
    let active: Vec<&RawTile> = raw.tiles.iter().filter(|t| t.active).collect();
    assert!(!active.is_empty(), "ls2fog output has active tiles");
    assert!(
        active
            .iter()
            .all(|t| t.dim == 8 && t.value[0] == 1.0 && t.origin % 8 == IVec3::ZERO)
    );

    let grid = read_one(&src);
    let stats = grid.stats().unwrap();
    assert_eq!(stats.active_tiles, active.len() as u64);
    // Tile voxels are counted by OpenVDB but not voxelized into leaves.
    assert_eq!(
        stats.active_voxels,
        raw.active_leaf_voxels() + 512 * active.len() as u64
    );
    assert_eq!(back.leaf_origins.len() as u64, stats.leaf_count);
    assert_layout_matches_accessor(&grid, &raw);

    // A voxel inside an active tile reads as the tile value through OpenVDB.
    let (v, on) = grid
        .get_values(&[active[0].origin + IVec3::new(3, 4, 5)])
        .unwrap();
    assert_eq!((v[0], on[0]), (1.0, true));
}

#[test]
fn gradient_vec3s_grid_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let src = gradient_file(dir.path(), "grad.vdb");
    let (raw, _) = round_trip(&src, dir.path(), Compression::Zip);
    assert_eq!((raw.value_type.as_str(), raw.components), ("vec3s", 3));
    assert_eq!(raw.vector_type.as_deref(), Some("covariant"));
    assert_eq!(
        raw.leaf_values.len(),
        raw.leaf_origins.len() * LEAF_VOXELS * 3
    );
    assert_layout_matches_accessor(&read_one(&src), &raw);
}

/// Rotated, non-uniformly scaled affine map translated far from the origin.
fn far_affine() -> DMat4 {
    DMat4::from_scale_rotation_translation(
        DVec3::new(0.1, 0.25, 0.4),
        DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7),
        DVec3::new(1.0e5, -2.5e5, 3.0e4),
    )
}

/// A vec3s grid: three leaves with distinct values per voxel and component, a partly active
/// mask, inactive non-background values, an active 8³ tile and an active 128³ tile.
fn synthetic_vec3(transform: VdbTransform) -> RawGrid {
    let origins = vec![
        IVec3::new(-8, 0, 16),
        IVec3::new(0, 0, 0),
        IVec3::new(1000, -2000, 40),
    ];
    let mut values = Vec::new();
    let mut masks = Vec::new();
    for (n, o) in origins.iter().enumerate() {
        for z in 0..8 {
            for y in 0..8 {
                for x in 0..8 {
                    let p = *o + IVec3::new(x, y, z);
                    values.extend([
                        p.x as f32 * 0.5,
                        p.y as f32 - 0.25,
                        p.z as f32 + n as f32 * 1000.0,
                    ]);
                }
            }
        }
        for z in 0..8u64 {
            masks.push(0x0123_4567_89ab_cdefu64.rotate_left((n as u32) * 7 + z as u32));
        }
    }
    RawGrid {
        name: "velocity".into(),
        value_type: "vec3s".into(),
        components: 3,
        class: GridClass::Unknown,
        vector_type: Some("contravariant relative".into()),
        background: vec![0.5, -1.0, 2.0],
        transform,
        leaf_origins: origins,
        leaf_values: values,
        leaf_masks: masks,
        tiles: vec![
            RawTile {
                origin: IVec3::new(8, 8, 8),
                dim: 8,
                value: [1.0, 2.0, 3.0],
                active: true,
            },
            RawTile {
                origin: IVec3::new(-256, 128, 0),
                dim: 128,
                value: [-4.0, 0.0, 9.5],
                active: true,
            },
            RawTile {
                origin: IVec3::new(16, 0, 0),
                dim: 8,
                value: [7.0, 7.0, 7.0],
                active: false,
            },
        ],
        metadata: vec![
            ("author".into(), MetaValue::String("nimbus tests".into())),
            ("flag".into(), MetaValue::Bool(true)),
            ("frame".into(), MetaValue::Int32(-42)),
            ("big".into(), MetaValue::Int64(1 << 40)),
            ("gain".into(), MetaValue::Float(0.1)),
            ("precise".into(), MetaValue::Double(std::f64::consts::PI)),
            ("cell".into(), MetaValue::Vec3i(IVec3::new(1, -2, 3))),
            ("wind".into(), MetaValue::Vec3s(Vec3::new(0.1, 0.2, 0.3))),
            (
                "pivot".into(),
                MetaValue::Vec3d(DVec3::new(1e5, 1e-5, -3.0)),
            ),
        ],
    }
}

#[test]
fn vec3s_grid_with_far_affine_transform_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let m = far_affine();
    let raw = synthetic_vec3(VdbTransform::Linear {
        map_type: String::new(),
        index_to_world: m,
    });
    let grid = VdbGrid::from_raw(&raw).unwrap();
    let got = grid.to_raw().unwrap();
    // An empty map type asks for the simplest exact map: a rotation needs the full AffineMap.
    let expect = RawGrid {
        transform: VdbTransform::Linear {
            map_type: "AffineMap".into(),
            index_to_world: m,
        },
        ..raw.clone()
    };
    assert_same_grid(&expect, &got);
    let stats = grid.stats().unwrap();
    assert_eq!(stats.leaf_count, 3);
    assert_eq!((stats.active_tiles, stats.inactive_tiles), (2, 1));
    let leaf_on: u64 = raw.leaf_masks.iter().map(|w| w.count_ones() as u64).sum();
    assert_eq!(stats.active_voxels, leaf_on + 512 + 128u64.pow(3));

    let path = dir.path().join("velocity.vdb");
    vdb::write_grids(&path, &[&grid], WriteOptions::default()).unwrap();
    let listed = vdb::list_grids(&path).unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(
        (listed[0].name.as_str(), listed[0].value_type.as_str()),
        ("velocity", "vec3s")
    );
    let back = read_one(&path);
    assert_same_grid(&expect, &back.to_raw().unwrap());

    // OpenVDB's worldToIndex inverts the same matrix glam applies (column-vector convention).
    let index: Vec<DVec3> = [(0.0, 0.0, 0.0), (3.5, -2.25, 7.0), (1000.0, -2000.0, 40.0)]
        .iter()
        .map(|&(x, y, z)| DVec3::new(x, y, z))
        .collect();
    let world: Vec<DVec3> = index.iter().map(|&p| m.transform_point3(p)).collect();
    let vdb_world = back.index_to_world(&index).unwrap();
    let vdb_index = back.world_to_index(&world).unwrap();
    for i in 0..index.len() {
        assert!(
            (vdb_world[i] - world[i]).length() < 1e-9,
            "{:?} vs {:?}",
            vdb_world[i],
            world[i]
        );
        assert!(
            (vdb_index[i] - index[i]).length() < 1e-6,
            "{:?} vs {:?}",
            vdb_index[i],
            index[i]
        );
    }
}

#[test]
fn linear_map_types_are_chosen_exactly_and_reproduced() {
    // Scale and translation chosen so that OpenVDB's own simplify() (which recovers the scale
    // as map(1,1,1) - map(0,0,0)) would not reproduce them exactly.
    let scale_translate = DMat4::from_scale_rotation_translation(
        DVec3::splat(0.0345),
        DQuat::IDENTITY,
        DVec3::new(1e5 + 0.3, 0.1, -3.7),
    );
    assert_ne!(
        (1e5 + 0.3 + 0.0345) - (1e5 + 0.3),
        0.0345,
        "the inexact case this test guards"
    );
    let cases = [
        (DMat4::from_scale(DVec3::splat(0.03)), "", "UniformScaleMap"),
        (DMat4::from_scale(DVec3::new(0.1, 0.2, 0.3)), "", "ScaleMap"),
        (
            DMat4::from_translation(DVec3::new(1.0, 2.0, 3.0)),
            "",
            "TranslationMap",
        ),
        (scale_translate, "", "UniformScaleTranslateMap"),
        (scale_translate, "ScaleTranslateMap", "ScaleTranslateMap"),
        (scale_translate, "AffineMap", "AffineMap"),
        (
            DMat4::from_quat(DQuat::from_rotation_z(0.5)),
            "UnitaryMap",
            "UnitaryMap",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("maps.vdb");
    let mut raw = synthetic_vec3(VdbTransform::uniform(1.0));
    for (m, asked, expect) in cases {
        raw.transform = VdbTransform::Linear {
            map_type: asked.into(),
            index_to_world: m,
        };
        let grid = VdbGrid::from_raw(&raw).unwrap();
        let want = VdbTransform::Linear {
            map_type: expect.into(),
            index_to_world: m,
        };
        assert_transform_eq(&grid.transform().unwrap(), &want);
        // Half-float writes go through a grid copy; the map must survive that bit for bit too.
        vdb::write_grids(
            &path,
            &[&grid],
            WriteOptions {
                compression: Compression::Zip,
                half: true,
            },
        )
        .unwrap();
        assert_transform_eq(&read_one(&path).transform().unwrap(), &want);
    }
    // A map type that cannot hold the matrix is refused, not silently approximated.
    raw.transform = VdbTransform::Linear {
        map_type: "UniformScaleMap".into(),
        index_to_world: far_affine(),
    };
    let err = VdbGrid::from_raw(&raw).unwrap_err();
    assert!(matches!(err, VdbError::InvalidArgument { .. }), "{err}");
}

#[test]
fn frustum_transform_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let second = DMat4::from_scale_rotation_translation(
        DVec3::splat(2.0),
        DQuat::from_rotation_y(0.3),
        DVec3::new(10.0, -5.0, 1e4),
    );
    let frustum = VdbTransform::Frustum(nimbus::vdb::VdbFrustum {
        bbox_min: DVec3::new(-8.0, -8.0, 0.0),
        bbox_max: DVec3::new(63.5, 31.0, 127.0),
        taper: 0.5,
        depth: 12.25,
        second_map: second,
    });
    let mut raw = synthetic_vec3(frustum.clone());
    raw.value_type = "float".into();
    raw.components = 1;
    raw.vector_type = None;
    raw.background = vec![0.0];
    raw.leaf_values = raw.leaf_values.iter().step_by(3).copied().collect();
    raw.tiles
        .iter_mut()
        .for_each(|t| t.value = [t.value[0], 0.0, 0.0]);
    let grid = VdbGrid::from_raw(&raw).unwrap();
    assert_eq!(grid.transform().unwrap(), frustum);
    let path = dir.path().join("frustum.vdb");
    vdb::write_grids(&path, &[&grid], WriteOptions::default()).unwrap();
    let back = read_one(&path);
    assert_same_grid(&raw, &back.to_raw().unwrap());

    // The frustum maps index → world non-linearly; OpenVDB inverts it consistently.
    let index = vec![
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(30.0, 10.0, 100.0),
        DVec3::new(63.0, 31.0, 5.0),
    ];
    let world = back.index_to_world(&index).unwrap();
    let again = back.world_to_index(&world).unwrap();
    for (a, b) in index.iter().zip(&again) {
        assert!((*a - *b).length() < 1e-6, "{a:?} → {b:?}");
    }
    // Near plane (z=0) is smaller than far plane (z=127) by the taper: x extent ratio is 0.5.
    let ends = back
        .index_to_world(&[
            DVec3::new(-8.0, 0.0, 0.0),
            DVec3::new(63.5, 0.0, 0.0),
            DVec3::new(-8.0, 0.0, 127.0),
            DVec3::new(63.5, 0.0, 127.0),
        ])
        .unwrap();
    let ratio = (ends[1] - ends[0]).length() / (ends[3] - ends[2]).length();
    assert!((ratio - 0.5).abs() < 1e-9, "taper ratio {ratio}");
}

#[test]
fn half_float_storage_rounds_values_to_half() {
    let dir = tempfile::tempdir().unwrap();
    let src = sphere_file(dir.path(), "sphere.vdb");
    let grid = read_one(&src);
    let raw = grid.to_raw().unwrap();
    let path = dir.path().join("half.vdb");
    vdb::write_grids(
        &path,
        &[&grid],
        WriteOptions {
            compression: Compression::Zip,
            half: true,
        },
    )
    .unwrap();
    let back = read_one(&path).to_raw().unwrap();
    assert_eq!(back.leaf_origins, raw.leaf_origins);
    assert_eq!(back.leaf_masks, raw.leaf_masks);
    let expect: Vec<f32> = raw.leaf_values.iter().map(|&v| half_round(v)).collect();
    assert_eq!(
        bits(&back.leaf_values),
        bits(&expect),
        "leaf values are the half-rounded originals"
    );
    // OpenVDB also stores the background and internal-node tiles as half, root tiles in full.
    assert_eq!(
        bits(&back.background),
        bits(&[half_round(raw.background[0])])
    );
    assert_ne!(
        back.background, raw.background,
        "the background is rounded too"
    );
    assert_eq!(back.tiles.len(), raw.tiles.len());
    for (t0, t1) in raw.tiles.iter().zip(&back.tiles) {
        let expect = if t0.dim < 4096 {
            half_round(t0.value[0])
        } else {
            t0.value[0]
        };
        assert_eq!(
            (t1.origin, t1.dim, t1.value[0].to_bits()),
            (t0.origin, t0.dim, expect.to_bits())
        );
    }
    let changed = raw
        .leaf_values
        .iter()
        .zip(&back.leaf_values)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > raw.leaf_values.len() / 2,
        "half storage must actually round ({changed} changed)"
    );
    // The flag lives on a copy: the in-memory grid still writes full floats.
    let full = dir.path().join("full.vdb");
    vdb::write_grids(&full, &[&grid], WriteOptions::default()).unwrap();
    assert_raw_identical(&raw, &read_one(&full).to_raw().unwrap());
    assert!(
        back.metadata
            .iter()
            .all(|(k, _)| k != "is_saved_as_half_float")
    );
}

#[test]
fn grids_are_selected_by_name_in_request_order() {
    let dir = tempfile::tempdir().unwrap();
    vdb_tool(
        dir.path(),
        &[
            "-quiet",
            "-sphere",
            "r=1.0",
            "d=32",
            "name=big",
            "-sphere",
            "r=0.5",
            "d=16",
            "name=small",
            "-o",
            "two.vdb",
        ],
    );
    let path = dir.path().join("two.vdb");
    let mut names: Vec<String> = vdb::list_grids(&path)
        .unwrap()
        .into_iter()
        .map(|d| d.name)
        .collect();
    names.sort();
    assert_eq!(names, ["big", "small"]);
    let want = vec!["small".to_string(), "big".to_string()];
    let got = vdb::read_grids(&path, Some(&want)).unwrap();
    assert_eq!(
        got.iter().map(|g| g.name()).collect::<Vec<_>>(),
        ["small", "big"]
    );
    assert!(got[0].stats().unwrap().active_voxels < got[1].stats().unwrap().active_voxels);

    let missing = vec!["small".to_string(), "nope".to_string()];
    match vdb::read_grids(&path, Some(&missing)).unwrap_err() {
        VdbError::NoSuchGrid { file, grid } => {
            assert_eq!((file.as_path(), grid.as_str()), (path.as_path(), "nope"));
        }
        e => panic!("expected NoSuchGrid, got {e}"),
    }
}

/// A file holding a large level set `big`, its fog volume `fog` and a small level set `small`.
fn multi_grid_file(dir: &Path) -> std::path::PathBuf {
    vdb_tool(
        dir,
        &[
            "-quiet", "-sphere", "r=1.0", "d=96", "name=big", "-ls2fog", "keep=1", "name=fog",
            "-sphere", "r=0.3", "d=12", "name=small", "-o", "multi.vdb",
        ],
    );
    dir.join("multi.vdb")
}

#[test]
fn one_named_grid_of_a_multi_grid_file_reads_as_in_a_whole_file_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = multi_grid_file(dir.path());
    let all = vdb::read_grids(&path, None).unwrap();
    let mut names: Vec<&str> = all.iter().map(|g| g.name()).collect();
    names.sort();
    assert_eq!(names, ["big", "fog", "small"]);
    for name in ["small", "fog", "big"] {
        let got = vdb::read_grids(&path, Some(&[name.to_string()])).unwrap();
        assert_eq!(got.len(), 1, "{name}");
        assert_eq!(got[0].name(), name);
        let whole = all.iter().find(|g| g.name() == name).unwrap();
        assert_raw_identical(&got[0].to_raw().unwrap(), &whole.to_raw().unwrap());
        assert_eq!(got[0].stats().unwrap(), whole.stats().unwrap(), "{name}");
    }
    // The same through the native reader.
    let native = vdb::read_file(&path, Some(&["small".to_string()])).unwrap();
    assert_eq!(native.grids.len(), 1);
    assert_eq!(native.grids[0].0.name, "small");
    let small = all.iter().find(|g| g.name() == "small").unwrap();
    assert_eq!(native.grids[0].1, small.stats().unwrap());

    // An unknown name, alone or after a good one, names the file and the grid.
    for wanted in [vec!["nope"], vec!["small", "nope"]] {
        let wanted: Vec<String> = wanted.into_iter().map(String::from).collect();
        let err = vdb::read_grids(&path, Some(&wanted)).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("multi.vdb") && text.contains("nope"), "{text}");
        match err {
            VdbError::NoSuchGrid { file, grid } => {
                assert_eq!((file.as_path(), grid.as_str()), (path.as_path(), "nope"));
            }
            e => panic!("expected NoSuchGrid, got {e}"),
        }
        let err = vdb::read_file(&path, Some(&wanted)).unwrap_err();
        assert!(matches!(&err, VdbError::NoSuchGrid { grid, .. } if grid == "nope"), "{err}");
    }
}

#[test]
fn named_reads_of_damaged_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = multi_grid_file(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    // Cut anywhere, even inside a grid that is not asked for: still Corrupt, naming the file.
    for keep in [200, bytes.len() / 2, bytes.len() - 1] {
        let cut = dir.path().join(format!("cut_{keep}.vdb"));
        std::fs::write(&cut, &bytes[..keep]).unwrap();
        for name in ["small", "big", "fog"] {
            let err = vdb::read_grids(&cut, Some(&[name.to_string()])).unwrap_err();
            assert!(
                matches!(&err, VdbError::Corrupt { file, .. } if *file == cut),
                "cut at {keep}, {name}: {err}"
            );
        }
    }
    // Damaged voxel data: a quarter into the file lies in `fog` (the first grid `vdb_tool`
    // writes here, about half the file). Reading `fog` is an error; the grids after it are
    // read intact, since only the named grid's data is parsed.
    assert!(bytes.len() > 100_000, "{}", bytes.len());
    let mut garbled = bytes.clone();
    let at = bytes.len() / 4;
    for b in &mut garbled[at..at + 4096] {
        *b ^= 0x5a;
    }
    let bad = dir.path().join("garbled.vdb");
    std::fs::write(&bad, &garbled).unwrap();
    let err = vdb::read_grids(&bad, Some(&["fog".to_string()])).unwrap_err();
    assert!(matches!(&err, VdbError::Corrupt { file, .. } if *file == bad), "{err}");
    assert!(err.to_string().contains("garbled.vdb"), "{err}");
    for name in ["big", "small"] {
        let want = vec![name.to_string()];
        let good = vdb::read_grids(&path, Some(&want)).unwrap();
        let from_bad = vdb::read_grids(&bad, Some(&want)).unwrap();
        assert_raw_identical(&from_bad[0].to_raw().unwrap(), &good[0].to_raw().unwrap());
    }
}

#[test]
fn bad_inputs_give_typed_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.vdb");
    let err = vdb::read_grids(&missing, None).unwrap_err();
    assert!(
        matches!(&err, VdbError::NotFound { file, .. } if *file == missing),
        "{err}"
    );
    assert!(err.to_string().contains("missing.vdb"));
    assert!(matches!(
        vdb::list_grids(&missing).unwrap_err(),
        VdbError::NotFound { .. }
    ));

    let text = dir.path().join("notes.vdb");
    std::fs::write(&text, "this is not a volume\n").unwrap();
    let err = vdb::read_grids(&text, None).unwrap_err();
    assert!(
        matches!(&err, VdbError::NotVdb { file, .. } if *file == text),
        "{err}"
    );
    let err = vdb::list_grids(dir.path()).unwrap_err();
    assert!(matches!(err, VdbError::NotVdb { .. }), "a directory: {err}");

    // Truncated copies of a real file, cut in the header, in the metadata and in the voxel data.
    let src = sphere_file(dir.path(), "sphere.vdb");
    let bytes = std::fs::read(&src).unwrap();
    for keep in [12, 200, bytes.len() / 2, bytes.len() - 16, bytes.len() - 1] {
        let cut = dir.path().join(format!("cut_{keep}.vdb"));
        std::fs::write(&cut, &bytes[..keep]).unwrap();
        let err = vdb::read_grids(&cut, None).unwrap_err();
        assert!(
            matches!(&err, VdbError::Corrupt { file, .. } if *file == cut),
            "cut at {keep}: {err}"
        );
        assert!(
            err.to_string().contains(&format!("cut_{keep}.vdb")),
            "{err}"
        );
        {
            // Listing reads metadata only but still notices the cut.
            let err = vdb::list_grids(&cut).unwrap_err();
            assert!(
                matches!(err, VdbError::Corrupt { .. }),
                "list cut at {keep}: {err}"
            );
        }
    }
    // Corrupted data: garbage over the middle of the voxel data.
    let mut garbled = bytes.clone();
    let mid = bytes.len() / 2;
    garbled[mid..mid + 4096]
        .iter_mut()
        .enumerate()
        .for_each(|(i, b)| *b = (i * 37 % 251) as u8);
    let bad = dir.path().join("garbled.vdb");
    std::fs::write(&bad, &garbled).unwrap();
    let err = vdb::read_grids(&bad, None).unwrap_err();
    assert!(matches!(err, VdbError::Corrupt { .. }), "{err}");

    // A file with an int32 grid: listed, refused when read, the float grid still readable.
    let ints = int_grid_file(dir.path(), "ints.vdb");
    let listed = vdb::list_grids(&ints).unwrap();
    assert_eq!(
        listed
            .iter()
            .map(|d| (d.name.as_str(), d.value_type.as_str()))
            .collect::<Vec<_>>(),
        [("density", "float"), ("ints", "int32")],
        "listed in name order"
    );
    match vdb::read_grids(&ints, None).unwrap_err() {
        VdbError::UnsupportedType {
            file,
            grid,
            value_type,
        } => {
            assert_eq!(
                (file, grid.as_str(), value_type.as_str()),
                (ints.clone(), "ints", "int32")
            );
        }
        e => panic!("expected UnsupportedType, got {e}"),
    }
    let density = vdb::read_grids(&ints, Some(&["density".to_string()])).unwrap();
    assert_eq!(density[0].class(), GridClass::FogVolume);
    assert_eq!(
        density[0].get_values(&[IVec3::ZERO]).unwrap(),
        (vec![0.5], vec![true])
    );
}

#[test]
fn malformed_raw_grids_are_refused() {
    let good = synthetic_vec3(VdbTransform::uniform(0.1));
    let mut misaligned = good.clone();
    misaligned.leaf_origins[1] = IVec3::new(4, 0, 0);
    let mut short = good.clone();
    short.leaf_values.pop();
    let mut bad_tile = good.clone();
    bad_tile.tiles[0].dim = 16;
    let mut int_grid = good.clone();
    int_grid.value_type = "int32".into();
    for (what, raw) in [
        ("misaligned", misaligned),
        ("short", short),
        ("tile dim", bad_tile),
    ] {
        let err = VdbGrid::from_raw(&raw).unwrap_err();
        assert!(
            matches!(err, VdbError::InvalidArgument { .. }),
            "{what}: {err}"
        );
    }
    assert!(matches!(
        VdbGrid::from_raw(&int_grid).unwrap_err(),
        VdbError::UnsupportedType { .. }
    ));
}

#[test]
fn failed_writes_leave_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let grid = VdbGrid::from_raw(&synthetic_vec3(VdbTransform::uniform(0.1))).unwrap();

    let nodir = dir.path().join("no/such/dir/out.vdb");
    let err = vdb::write_grids(&nodir, &[&grid], WriteOptions::default()).unwrap_err();
    assert!(
        matches!(&err, VdbError::Write { file, .. } if *file == nodir),
        "{err}"
    );
    assert!(!nodir.exists());

    // The destination is a non-empty directory: the data is written, the rename fails, and the
    // temporary file must be gone.
    let blocked = dir.path().join("blocked.vdb");
    std::fs::create_dir(&blocked).unwrap();
    std::fs::write(blocked.join("keep"), "x").unwrap();
    let err = vdb::write_grids(&blocked, &[&grid], WriteOptions::default()).unwrap_err();
    assert!(matches!(err, VdbError::Write { .. }), "{err}");
    let entries: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        entries,
        vec![std::ffi::OsString::from("blocked.vdb")],
        "no temporary file left behind"
    );

    // A successful write replaces an existing file atomically and leaves only the file.
    let out = dir.path().join("out.vdb");
    std::fs::write(&out, "old").unwrap();
    vdb::write_grids(&out, &[&grid], WriteOptions::default()).unwrap();
    assert_eq!(read_one(&out).name(), "velocity");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}

/// A float grid holding f(ijk) = 2i - 3j + 0.5k + 7 on the active box [0,31]³ (64 full leaves).
fn linear_field() -> (RawGrid, impl Fn(DVec3) -> f64) {
    let f = |p: DVec3| 2.0 * p.x - 3.0 * p.y + 0.5 * p.z + 7.0;
    let mut origins = Vec::new();
    let mut values = Vec::new();
    for lz in 0..4 {
        for ly in 0..4 {
            for lx in 0..4 {
                let o = IVec3::new(lx, ly, lz) * 8;
                origins.push(o);
                for z in 0..8 {
                    for y in 0..8 {
                        for x in 0..8 {
                            values.push(f((o + IVec3::new(x, y, z)).as_dvec3()) as f32);
                        }
                    }
                }
            }
        }
    }
    let n = origins.len();
    let raw = RawGrid {
        name: "ramp".into(),
        value_type: "float".into(),
        components: 1,
        class: GridClass::FogVolume,
        vector_type: None,
        background: vec![0.0],
        transform: VdbTransform::Linear {
            map_type: String::new(),
            index_to_world: DMat4::from_scale_rotation_translation(
                DVec3::splat(0.5),
                DQuat::IDENTITY,
                DVec3::new(10.0, 20.0, 30.0),
            ),
        },
        leaf_origins: origins,
        leaf_values: values,
        leaf_masks: vec![u64::MAX; n * 8],
        tiles: Vec::new(),
        metadata: Vec::new(),
    };
    (raw, f)
}

#[test]
fn batched_queries_match_the_known_field() {
    let (raw, f) = linear_field();
    let grid = VdbGrid::from_raw(&raw).unwrap();
    assert_eq!(
        grid.stats().unwrap().active_bbox,
        Box3i::new(IVec3::ZERO, IVec3::splat(31))
    );

    // world → index: world = 0.5 · index + (10, 20, 30).
    let index: Vec<DVec3> = (0..200)
        .map(|i| {
            let t = i as f64;
            DVec3::new(
                1.0 + (t * 0.37) % 29.0,
                1.0 + (t * 0.71) % 29.0,
                1.0 + (t * 1.13) % 29.0,
            )
        })
        .collect();
    let world: Vec<DVec3> = index
        .iter()
        .map(|p| *p * 0.5 + DVec3::new(10.0, 20.0, 30.0))
        .collect();
    let back = grid.world_to_index(&world).unwrap();
    for (a, b) in index.iter().zip(&back) {
        assert!((*a - *b).length() < 1e-12, "{a:?} vs {b:?}");
    }

    // Trilinear interpolation reproduces a linear function exactly (up to f32 rounding).
    let samples = grid.sample_box(&index).unwrap();
    for (p, s) in index.iter().zip(&samples) {
        assert!(
            (*s as f64 - f(*p)).abs() < 1e-3,
            "sample at {p:?}: {s} vs {}",
            f(*p)
        );
    }
    // Halfway between the last active voxel and the background: half the value.
    let edge = grid.sample_box(&[DVec3::new(31.5, 4.0, 4.0)]).unwrap()[0] as f64;
    assert!(
        (edge - 0.5 * f(DVec3::new(31.0, 4.0, 4.0))).abs() < 1e-4,
        "edge sample {edge}"
    );

    // Random access: inside gives f and active, outside the background and inactive.
    let ijk = [
        IVec3::new(0, 0, 0),
        IVec3::new(31, 17, 5),
        IVec3::new(32, 0, 0),
        IVec3::new(-1, -1, -1),
    ];
    let (vals, on) = grid.get_values(&ijk).unwrap();
    assert_eq!(
        vals,
        vec![7.0, f(DVec3::new(31.0, 17.0, 5.0)) as f32, 0.0, 0.0]
    );
    assert_eq!(on, vec![true, true, false, false]);

    // The same calls from several threads at once give the same bits.
    let reference = bits(&samples);
    std::thread::scope(|s| {
        for _ in 0..4 {
            s.spawn(|| {
                for _ in 0..20 {
                    assert_eq!(bits(&grid.sample_box(&index).unwrap()), reference);
                    let (v, _) = grid.get_values(&ijk).unwrap();
                    assert_eq!(v[1], vals[1]);
                }
            });
        }
    });
}
