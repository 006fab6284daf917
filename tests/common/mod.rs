//! Helpers for the OpenVDB bridge tests: generating files with `vdb_tool`, bit-exact grid
//! comparison and half-float rounding.

#![allow(dead_code)]

mod rng;
#[allow(unused_imports)] // not every test binary or benchmark draws random numbers
pub use rng::Lcg;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nimbus::vdb::{MetaValue, RawGrid, VdbTransform};

/// Run the `nimbus` binary under test with `args`.
pub fn nimbus(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nimbus")).args(args).output().expect("run nimbus")
}

/// A finished command's stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A path as `&str` (test paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Run `vdb_tool` with `args` inside `dir`; panics with its output when it fails.
pub fn vdb_tool(dir: &Path, args: &[&str]) {
    let out = Command::new("vdb_tool")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("vdb_tool must be installed (Debian package openvdb-tools)");
    assert!(
        out.status.success(),
        "vdb_tool {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A narrow-band level set sphere of radius 1 on a 64³ index box, file `name` in `dir`.
pub fn sphere_file(dir: &Path, name: &str) -> PathBuf {
    vdb_tool(
        dir,
        &[
            "-quiet",
            "-sphere",
            "r=1.0",
            "d=64",
            "name=sphere",
            "-o",
            name,
        ],
    );
    dir.join(name)
}

/// A copy, as `dir/name`, of the fixture `tests/data/ints.vdb`: an int32 grid `ints` (7 at
/// (1,2,3), -3 at (-20,0,5)) and a float fog volume `density` (0.5 at the origin); see
/// `tests/data/README.md`.
pub fn int_grid_file(dir: &Path, name: &str) -> PathBuf {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/ints.vdb");
    let path = dir.join(name);
    std::fs::copy(&fixture, &path).expect("copy tests/data/ints.vdb");
    path
}

/// The same sphere converted to a fog volume (has active tiles), file `name` in `dir`.
pub fn fog_file(dir: &Path, name: &str) -> PathBuf {
    vdb_tool(
        dir,
        &[
            "-quiet", "-sphere", "r=1.0", "d=64", "-ls2fog", "name=fog", "-o", name,
        ],
    );
    dir.join(name)
}

/// The gradient of a sphere level set: a vec3s grid with covariant vector type.
pub fn gradient_file(dir: &Path, name: &str) -> PathBuf {
    vdb_tool(
        dir,
        &["-quiet", "-sphere", "r=1.0", "d=32", "-grad", "-o", name],
    );
    dir.join(name)
}

/// Bit patterns of a float slice.
pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Metadata sorted by key (OpenVDB keeps metadata in a sorted map).
pub fn sorted_meta(m: &[(String, MetaValue)]) -> Vec<(String, MetaValue)> {
    let mut m = m.to_vec();
    m.sort_by(|a, b| a.0.cmp(&b.0));
    m
}

/// Assert two raw grids are identical: description, transform, leaf layout, every leaf value
/// and mask bit for bit, every tile, and metadata.
pub fn assert_raw_identical(a: &RawGrid, b: &RawGrid) {
    assert_eq!(a.name, b.name, "name");
    assert_eq!(a.value_type, b.value_type, "value type");
    assert_eq!(a.components, b.components, "components");
    assert_eq!(a.class, b.class, "class");
    assert_eq!(a.vector_type, b.vector_type, "vector type");
    assert_eq!(bits(&a.background), bits(&b.background), "background");
    assert_transform_eq(&a.transform, &b.transform);
    assert_eq!(a.leaf_origins, b.leaf_origins, "leaf origins");
    assert_eq!(a.leaf_masks, b.leaf_masks, "active masks");
    assert!(
        bits(&a.leaf_values) == bits(&b.leaf_values),
        "leaf values differ in bits"
    );
    assert_eq!(a.tiles.len(), b.tiles.len(), "tile count");
    for (ta, tb) in a.tiles.iter().zip(&b.tiles) {
        assert_eq!(
            (ta.origin, ta.dim, ta.active),
            (tb.origin, tb.dim, tb.active),
            "tile"
        );
        assert_eq!(
            bits(&ta.value),
            bits(&tb.value),
            "tile value at {:?}",
            ta.origin
        );
    }
    assert_eq!(
        sorted_meta(&a.metadata),
        sorted_meta(&b.metadata),
        "metadata"
    );
}

/// Exact equality of transforms, including the OpenVDB map type name of linear maps.
pub fn assert_transform_eq(a: &VdbTransform, b: &VdbTransform) {
    match (a, b) {
        (
            VdbTransform::Linear {
                map_type: ta,
                index_to_world: ma,
            },
            VdbTransform::Linear {
                map_type: tb,
                index_to_world: mb,
            },
        ) => {
            assert_eq!(ta, tb, "map type");
            assert_eq!(
                ma.to_cols_array(),
                mb.to_cols_array(),
                "index-to-world matrix"
            );
        }
        _ => assert_eq!(a, b, "transform"),
    }
}

/// `f` rounded to the nearest IEEE half float (ties to even), widened back to `f32`.
pub fn half_round(f: f32) -> f32 {
    if !f.is_finite() {
        return f;
    }
    let a = f.abs();
    if a >= 65520.0 {
        return f32::INFINITY.copysign(f);
    }
    let exp = ((a.to_bits() >> 23) & 0xff) as i32 - 127;
    // Spacing of half floats around `a`: 2^(e-10) for normals, 2^-24 for subnormals.
    let quantum = if exp >= -14 {
        2f32.powi(exp - 10)
    } else {
        2f32.powi(-24)
    };
    ((a / quantum).round_ties_even() * quantum).copysign(f)
}

/// `raw` with leaves sorted by origin and tiles by (origin, dim), for comparing grids whose
/// leaves were listed in a different order than OpenVDB's tree order.
pub fn canonical(raw: &RawGrid) -> RawGrid {
    let c = raw.components;
    let mut order: Vec<usize> = (0..raw.leaf_origins.len()).collect();
    order.sort_by_key(|&n| raw.leaf_origins[n].to_array());
    let mut out = raw.clone();
    out.leaf_origins = order.iter().map(|&n| raw.leaf_origins[n]).collect();
    out.leaf_values = order
        .iter()
        .flat_map(|&n| raw.leaf_values(n).to_vec())
        .collect();
    out.leaf_masks = order
        .iter()
        .flat_map(|&n| raw.leaf_mask(n).to_vec())
        .collect();
    out.tiles.sort_by_key(|t| (t.origin.to_array(), t.dim));
    assert_eq!(
        out.leaf_values.len(),
        raw.leaf_values.len(),
        "{c} components"
    );
    out
}

/// `assert_raw_identical` up to the order in which leaves and tiles are listed.
pub fn assert_same_grid(a: &RawGrid, b: &RawGrid) {
    assert_raw_identical(&canonical(a), &canonical(b));
}

/// The RGBA pixels of an EXR's first layer, row-major.
pub fn read_rgba(p: &Path) -> Vec<[f32; 4]> {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| (res.width(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .expect("read exr");
    img.layer_data.channel_data.pixels.1
}
