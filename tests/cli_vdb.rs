//! `nimbus info` / `nimbus convert` from the command line: happy paths and every kind of bad input.

mod common;

use common::{int_grid_file, vdb_tool};
use std::path::Path;
use std::process::{Command, Output};

fn nimbus(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn assert_fails_naming(o: &Output, needles: &[&str]) {
    assert!(
        !o.status.success(),
        "expected failure, got success: {}",
        stderr(o)
    );
    let e = stderr(o);
    for n in needles {
        assert!(e.contains(n), "error does not name {n:?}: {e}");
    }
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn convert_keeps_values_and_honours_options() {
    let dir = tempfile::tempdir().unwrap();
    vdb_tool(
        dir.path(),
        &[
            "-quiet", "-sphere", "r=1.0", "d=48", "-ls2fog", "name=fog", "-o", "fog.vdb",
        ],
    );
    let src = dir.path().join("fog.vdb");
    for (extra, tag) in [
        (vec![], "auto"),
        (vec!["--compression", "zip"], "zip"),
        (vec!["--compression", "active"], "active"),
        (vec!["--compression", "none"], "none"),
        (vec!["--compression", "blosc", "--half"], "half"),
    ] {
        let out = dir.path().join(format!("out-{tag}.vdb"));
        let mut args = vec!["convert", p(&src), p(&out)];
        args.extend(extra.iter());
        let o = nimbus(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let a = nimbus::vdb::read_file(&src, None).unwrap();
        let b = nimbus::vdb::read_file(&out, None).unwrap();
        let (fa, fb) = (
            a.grids[0].0.as_float().unwrap(),
            b.grids[0].0.as_float().unwrap(),
        );
        assert_eq!(fa.active_voxel_count(), fb.active_voxel_count());
        for q in fa.data_window().iter().step_by(7) {
            let (va, vb) = (fa.value(q), fb.value(q));
            if tag == "half" {
                assert!(
                    (va - vb).abs() <= 1e-3 * va.abs().max(1e-3),
                    "{q}: {va} vs {vb}"
                );
            } else {
                assert_eq!(va.to_bits(), vb.to_bits(), "{q}");
            }
        }
    }
    // The uncompressed file is larger than the zip one: the option reached OpenVDB.
    let size = |t: &str| {
        std::fs::metadata(dir.path().join(format!("out-{t}.vdb")))
            .unwrap()
            .len()
    };
    assert!(size("none") > size("zip"));
    assert!(size("none") > size("active"));
    // The default is what OpenVDB's own tools write (blosc + active mask for this fog volume),
    // and each codec reached OpenVDB: `vdb_print` reads the file's own record of it.
    let codec = |t: &str| {
        let out = Command::new("vdb_print")
            .args(["-l", p(&dir.path().join(format!("out-{t}.vdb")))])
            .output()
            .expect("vdb_print runs");
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        text.lines()
            .find_map(|l| l.trim().strip_prefix("file_compression: ").map(str::to_owned))
            .unwrap_or_default()
    };
    assert_eq!(codec("auto"), "blosc + active values");
    assert_eq!(codec("active"), "active values");
    // OpenVDB drops zlib for fog volumes and keeps the active mask.
    assert_eq!(codec("zip"), "active values");
    assert_eq!(codec("none"), "none");
}

#[test]
fn convert_skips_unsupported_grids_with_a_warning_and_picks_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let src = int_grid_file(dir.path(), "mixed.vdb");
    let out = dir.path().join("out.vdb");
    let o = nimbus(&["convert", p(&src), p(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("skipped grid 'ints' of type int32"),
        "{}",
        stderr(&o)
    );
    let names: Vec<String> = nimbus::vdb::list_grids(&out)
        .unwrap()
        .into_iter()
        .map(|d| d.name)
        .collect();
    assert_eq!(names, ["density"]);
    // Asking for the int grid by name is an error naming the file and grid, and writes nothing.
    let out2 = dir.path().join("out2.vdb");
    let o = nimbus(&["convert", p(&src), p(&out2), "--grid", "ints"]);
    assert_fails_naming(&o, &["mixed.vdb", "ints", "int32"]);
    assert!(!out2.exists());
    // info lists it as not converted.
    let o = nimbus(&["info", p(&src)]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("ints (int32): not converted"));
}

#[test]
fn bad_inputs_give_clear_errors_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    vdb_tool(
        d,
        &[
            "-quiet",
            "-sphere",
            "r=1.0",
            "d=48",
            "name=sphere",
            "-o",
            "good.vdb",
        ],
    );
    let good = d.join("good.vdb");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(d.join("truncated.vdb"), &bytes[..bytes.len() / 2]).unwrap();
    let mut corrupt = bytes.clone();
    for b in corrupt.iter_mut().skip(bytes.len() / 3).take(4096) {
        *b ^= 0x5a;
    }
    std::fs::write(d.join("corrupt.vdb"), &corrupt).unwrap();
    std::fs::write(d.join("text.vdb"), "this is not a vdb file\n").unwrap();

    let out = d.join("out.vdb");
    for (input, needles) in [
        ("missing.vdb", vec!["missing.vdb", "not found"]),
        ("text.vdb", vec!["text.vdb", "not a VDB"]),
        ("truncated.vdb", vec!["truncated.vdb"]),
        ("corrupt.vdb", vec!["corrupt.vdb"]),
    ] {
        let path = d.join(input);
        let o = nimbus(&["info", p(&path)]);
        assert_fails_naming(&o, &needles);
        let o = nimbus(&["convert", p(&path), p(&out)]);
        assert_fails_naming(&o, &needles);
        assert!(!out.exists(), "partial output after {input}");
    }
    // A grid name that does not exist.
    let o = nimbus(&["convert", p(&good), p(&out), "--grid", "nope"]);
    assert_fails_naming(&o, &["good.vdb", "nope"]);
    assert!(!out.exists());
    // An unwritable destination leaves no temporary file behind.
    let o = nimbus(&["convert", p(&good), p(&d.join("no/such/dir/out.vdb"))]);
    assert!(!o.status.success());
    let leftovers: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}
