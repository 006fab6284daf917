//! `nimbus tradeoff` end to end on the bundled bunny fog at a tiny resolution: the tables, the
//! Pareto flags, the cached reference, the target search, the plot and the bad-input errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn nimbus(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nimbus")).args(args).output().expect("run nimbus")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A scene of the bundled bunny fog written into `dir` (`absorb` varies the material).
fn scene(dir: &Path, absorb: f64) -> PathBuf {
    let vdb = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny_fog.vdb");
    let p = dir.join("scene.toml");
    let body = format!(
        "[camera]\nfov = 40.0\n\n[[light]]\ntype = \"distant\"\ndirection = [0.3, 0.6, 0.5]\ncolor = [9.0, 8.0, 6.5]\n\n\
         [[volume]]\nfile = {vdb:?}\nmaterial = {{ scatter = [12.0, 12.0, 12.0], absorb = [{absorb}, {absorb}, {absorb}] }}\n\n\
         [render]\nres = [48, 36]\nstep_voxels = 0.5\nshadow_step_voxels = 1.0\nsamples = 2\n"
    );
    std::fs::write(&p, body).unwrap();
    p
}

/// One CSV row of tradeoff.csv.
#[derive(Debug)]
struct Row {
    knob: String,
    value: String,
    seconds: f64,
    extra_heap: Option<f64>,
    rmse: f64,
    rmse_vs_baseline: f64,
    pareto: bool,
    precompute_mib: f64,
}

fn read_csv(p: &Path) -> Vec<Row> {
    let t = std::fs::read_to_string(p).unwrap();
    let mut lines = t.lines();
    assert_eq!(
        lines.next().unwrap(),
        "knob,value,seconds,speedup,peak_heap_mib,extra_heap_mib,rmse,max_abs,alpha_rel,rmse_vs_baseline,pareto,precompute_s,precompute_mib"
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 13, "{l}");
            Row {
                knob: f[0].to_string(),
                value: f[1].trim_matches('"').to_string(),
                seconds: f[2].parse().unwrap(),
                extra_heap: f[5].parse().ok(),
                rmse: f[6].parse().unwrap(),
                rmse_vs_baseline: f[9].parse().unwrap(),
                pareto: f[10].parse().unwrap(),
                precompute_mib: f[12].parse().unwrap(),
            }
        })
        .collect()
}

fn row<'a>(rows: &'a [Row], knob: &str, value: &str) -> &'a Row {
    rows.iter().find(|r| r.knob == knob && r.value == value).unwrap_or_else(|| panic!("no row {knob} {value}"))
}

#[test]
fn quick_sweep_tables_pareto_cache_and_target() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene(dir.path(), 0.6);
    let out = dir.path().join("out");
    let (sc_s, out_s) = (sc.to_str().unwrap(), out.to_str().unwrap());
    let o = nimbus(&["tradeoff", sc_s, "-o", out_s, "--quick", "--res", "48x36", "--target-rmse", "1e9"]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("rendered in"), "first run renders the reference: {t}");

    let rows = read_csv(&out.join("tradeoff.csv"));
    assert_eq!(rows[0].knob, "baseline");
    assert_eq!(rows[0].rmse_vs_baseline, 0.0);
    // The scene's own step (0.5 voxel) and shadow step (1 voxel) are not rendered twice.
    assert!(!rows.iter().any(|r| (r.knob == "step" && r.value == "0.5 vox") || (r.knob == "shadow_step" && r.value == "1 vox")));
    for k in ["step", "shadow_step", "samples", "cutoff", "lighting", "interpolation"] {
        assert!(rows.iter().any(|r| r.knob == k), "knob {k} swept");
    }
    // The scene is brute force and trilinear: those rows would repeat the baseline.
    assert!(!rows.iter().any(|r| r.value == "brute" || r.value == "trilinear"), "{rows:?}");
    for r in &rows {
        let precomputed = r.value.starts_with("voxel") || r.value.starts_with("dsm");
        assert_eq!(r.precompute_mib > 0.0, precomputed, "{r:?}");
    }
    row(&rows, "interpolation", "cubic");
    row(&rows, "lighting", "dsm 256 tol 2e-3");
    // Coarser marching is further from the converged reference than the baseline.
    let base = &rows[0];
    assert!(row(&rows, "step", "4 vox").rmse > 1.5 * base.rmse, "{rows:?}");
    assert!(row(&rows, "shadow_step", "8 vox").rmse > 1.5 * base.rmse, "{rows:?}");
    assert!(row(&rows, "step", "4 vox").rmse_vs_baseline > 0.0);
    // The binary counts heap: every render needs at least its image.
    for r in &rows {
        let extra = r.extra_heap.expect("heap measured by the binary");
        assert!(extra * 1024.0 * 1024.0 >= (48 * 36 * 16) as f64, "{r:?}");
    }
    // Pareto flags: flagged rows are dominated by none, unflagged rows by some.
    let dominated = |i: usize| {
        rows.iter().enumerate().any(|(j, q)| {
            j != i
                && q.seconds <= rows[i].seconds
                && q.rmse <= rows[i].rmse
                && (q.seconds < rows[i].seconds || q.rmse < rows[i].rmse)
        })
    };
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.pareto, !dominated(i), "{r:?}");
    }
    // A target every setting meets picks the fastest setting.
    let fastest = rows.iter().min_by(|a, b| a.seconds.total_cmp(&b.seconds)).unwrap();
    assert!(t.contains(&format!("{} = {}", fastest.knob, fastest.value)), "{t}");

    let md = std::fs::read_to_string(out.join("tradeoff.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| knob")).count(), rows.len());
    let png = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(out.join("tradeoff.png")).unwrap()));
    let info = png.read_info().unwrap();
    assert!(info.info().width >= 640 && info.info().height >= 400);

    // Second run: the reference is reused untouched; an impossible target is reported.
    let ref_exr = out.join("reference.exr");
    let before = std::fs::metadata(&ref_exr).unwrap().modified().unwrap();
    let o = nimbus(&["tradeoff", sc_s, "-o", out_s, "--quick", "--res", "48x36", "--target-rmse", "1e-12"]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("(cached)"), "{t}");
    assert!(t.contains("no setting reaches RMSE"), "{t}");
    assert_eq!(std::fs::metadata(&ref_exr).unwrap().modified().unwrap(), before);

    // Editing the scene invalidates the cached reference.
    scene(dir.path(), 0.9);
    let o = nimbus(&["tradeoff", sc_s, "-o", out_s, "--quick", "--res", "48x36"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("rendered in"), "{}", text(&o));
}

#[test]
fn bad_input_names_the_problem_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("nope.toml");
    let o = nimbus(&["tradeoff", missing.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("nope.toml"), "{}", text(&o));
    assert!(!out.exists());

    let sc = scene(dir.path(), 0.6);
    for (flag, val, want) in [("--target-rmse", "0", "--target-rmse"), ("--repeat", "0", "--repeat"), ("--res", "0x10", "--res")] {
        let o = nimbus(&["tradeoff", sc.to_str().unwrap(), "-o", out.to_str().unwrap(), flag, val]);
        assert_eq!(o.status.code(), Some(2), "{flag} {val}");
        assert!(text(&o).contains(want), "{}", text(&o));
        assert!(!out.exists(), "{flag} {val} created the output directory");
    }

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[render]\nres = [10, 10]\nstep_voxels = -1.0\n[[volume]]\nfile = \"x.vdb\"\n").unwrap();
    let o = nimbus(&["tradeoff", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("x.vdb"), "{}", text(&o));
    assert!(!out.exists());
}
