//! Data-layer benchmark: nimbus `SparseField` against OpenVDB (`ValueAccessor`, `BoxSampler`) on the
//! same grids in the same run, and nimbus's monotonic cubic against its trilinear. Prints Markdown
//! tables for docs/BENCHMARKS.md.
//!
//! Run: `cargo bench --bench fields` (optionally `NIMBUS_BENCH_DIM=512`, the default).
//! Both sides run single-threaded: nimbus in a Rust loop over an accessor, OpenVDB in a C++ loop
//! inside the shim over one accessor, so neither pays a call per voxel across the FFI boundary.

mod common;

use common::{Lcg, time_best};
use glam::{DVec3, IVec3};
use nimbus::field::SparseField;
use nimbus::grid::FieldData;
use nimbus::vdb;
use std::hint::black_box;
use std::path::Path;
use std::process::Command;



fn vdb_tool(args: &[&str]) {
    let st = Command::new("vdb_tool")
        .args(args)
        .arg("-quiet")
        .status()
        .expect("vdb_tool (libopenvdb-tools) is required");
    assert!(st.success(), "vdb_tool {args:?} failed");
}

/// Monotonic cubic against trilinear (nimbus) and OpenVDB's BoxSampler, samples/s.
struct CubicRow {
    what: String,
    trilinear: f64,
    cubic: f64,
    openvdb_box: f64,
}

struct Row {
    what: String,
    nimbus: f64,
    openvdb: f64,
    unit: &'static str,
}

fn bench_grid(path: &Path, label: &str, rows: &mut Vec<Row>, cubic: &mut Vec<CubicRow>) {
    let file = vdb::read_file(path, None).expect("read native");
    let (grid, stats) = &file.grids[0];
    let field: &SparseField<f32> = match &grid.field {
        FieldData::Float(f) => f,
        FieldData::Vec3(_) => panic!("float grid expected"),
    };
    let handles = vdb::read_grids(path, None).expect("read openvdb");
    let h = &handles[0];
    let bbox = field.active_bbox();
    let (lo, hi) = bbox.cont_bounds();
    let n = 4_000_000usize;
    let mut rng = Lcg(42);

    // Random voxel reads.
    let ijk: Vec<IVec3> = (0..n)
        .map(|_| {
            let c = lo + (hi - lo) * DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64());
            c.floor().as_ivec3()
        })
        .collect();
    let mut out = vec![0f32; n];
    let t_n = time_best(3, || {
        let mut a = field.accessor();
        for (o, p) in out.iter_mut().zip(&ijk) {
            *o = a.value(*p);
        }
        black_box(&out);
    });
    let sum_n: f64 = out.iter().map(|&v| v as f64).sum();
    let t_o = time_best(3, || {
        h.get_values_into(&ijk, &mut out, None).unwrap();
        black_box(&out);
    });
    let sum_o: f64 = out.iter().map(|&v| v as f64).sum();
    assert!(
        (sum_n - sum_o).abs() <= 1e-6 * sum_n.abs().max(1.0),
        "random reads disagree: {sum_n} vs {sum_o}"
    );
    rows.push(Row {
        what: format!("{label}: random voxel reads"),
        nimbus: n as f64 / t_n,
        openvdb: n as f64 / t_o,
        unit: "reads/s",
    });

    // Random trilinear samples (nimbus continuous coords = OpenVDB index + 0.5).
    let idx: Vec<DVec3> = (0..n)
        .map(|_| lo + (hi - lo) * DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()) - DVec3::splat(0.5))
        .collect();
    trilinear_rows(
        field,
        h,
        &idx,
        &format!("{label}: trilinear, random points"),
        rows,
    );
    cubic_row(field, &idx, &format!("{label}: random points"), rows, cubic);

    // Coherent samples along rays through the bounding box, half-voxel steps.
    let mut ray_pts = Vec::with_capacity(n);
    while ray_pts.len() < n {
        let a = lo + (hi - lo) * DVec3::new(rng.next_f64(), rng.next_f64(), 0.0);
        let b = lo + (hi - lo) * DVec3::new(rng.next_f64(), rng.next_f64(), 1.0);
        let len = (b - a).length();
        let steps = (len / 0.5) as usize;
        for k in 0..steps {
            if ray_pts.len() == n {
                break;
            }
            ray_pts.push(a + (b - a) * (k as f64 / steps as f64) - DVec3::splat(0.5));
        }
    }
    trilinear_rows(
        field,
        h,
        &ray_pts,
        &format!("{label}: trilinear, along rays"),
        rows,
    );
    cubic_row(field, &ray_pts, &format!("{label}: along rays"), rows, cubic);

    let active = stats.active_voxels.max(1) as f64;
    rows.push(Row {
        what: format!("{label}: bytes per active voxel"),
        nimbus: field.memory_bytes() as f64 / active,
        openvdb: stats.mem_bytes as f64 / active,
        unit: "bytes",
    });
}

fn trilinear_rows(
    field: &SparseField<f32>,
    h: &vdb::VdbGrid,
    idx: &[DVec3],
    what: &str,
    rows: &mut Vec<Row>,
) {
    let n = idx.len();
    let mut out = vec![0f32; n];
    let t_n = time_best(3, || {
        let mut a = field.accessor();
        for (o, p) in out.iter_mut().zip(idx) {
            *o = a.trilinear(*p + DVec3::splat(0.5));
        }
        black_box(&out);
    });
    let nat = out.clone();
    let t_o = time_best(3, || {
        h.sample_box_into(idx, &mut out).unwrap();
        black_box(&out);
    });
    let max_diff = nat
        .iter()
        .zip(&out)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(
        max_diff < 1e-5,
        "{what}: nimbus and OpenVDB samples differ by {max_diff}"
    );
    rows.push(Row {
        what: what.to_string(),
        nimbus: n as f64 / t_n,
        openvdb: n as f64 / t_o,
        unit: "samples/s",
    });
}

/// Time nimbus's monotonic cubic and trilinear on the same OpenVDB index points; the OpenVDB figure
/// is the BoxSampler row just measured.
fn cubic_row(field: &SparseField<f32>, idx: &[DVec3], what: &str, rows: &[Row], out_rows: &mut Vec<CubicRow>) {
    let n = idx.len();
    let mut out = vec![0f32; n];
    let t_l = time_best(3, || {
        let mut a = field.accessor();
        for (o, p) in out.iter_mut().zip(idx) {
            *o = a.trilinear(*p + DVec3::splat(0.5));
        }
        black_box(&out);
    });
    let lin = out.clone();
    let t_c = time_best(3, || {
        let mut a = field.accessor();
        for (o, p) in out.iter_mut().zip(idx) {
            *o = a.monotonic_cubic(*p + DVec3::splat(0.5));
        }
        black_box(&out);
    });
    // Sanity: same data range, and close to trilinear on these smooth grids.
    let (lo, hi) = lin.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(out.iter().all(|&v| v >= lo && v <= hi), "{what}: cubic leaves the data range");
    let mean_diff = lin.iter().zip(&out).map(|(a, b)| (a - b).abs() as f64).sum::<f64>() / n as f64;
    assert!(mean_diff < 1e-2 * (hi - lo) as f64, "{what}: cubic far from trilinear ({mean_diff})");
    out_rows.push(CubicRow {
        what: what.to_string(),
        trilinear: n as f64 / t_l,
        cubic: n as f64 / t_c,
        openvdb_box: rows.last().expect("BoxSampler row").openvdb,
    });
}

fn main() {
    let dim: u32 = std::env::var("NIMBUS_BENCH_DIM")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(512);
    let dir = tempfile::tempdir().unwrap();
    let ls = dir.path().join("ls.vdb");
    let fog = dir.path().join("fog.vdb");
    let d = format!("d={dim}");
    vdb_tool(&["-sphere", "r=1", &d, "-write", ls.to_str().unwrap()]);
    vdb_tool(&[
        "-sphere",
        "r=1",
        &d,
        "-ls2fog",
        "-write",
        fog.to_str().unwrap(),
    ]);
    let mut rows = Vec::new();
    let mut cubic = Vec::new();
    bench_grid(&ls, &format!("level-set sphere d={dim}"), &mut rows, &mut cubic);
    bench_grid(&fog, &format!("fog sphere d={dim}"), &mut rows, &mut cubic);
    println!("| measurement | nimbus | OpenVDB | nimbus / OpenVDB |");
    println!("|---|---:|---:|---:|");
    for r in rows {
        let ratio = r.nimbus / r.openvdb;
        let f = |v: f64| {
            if r.unit == "bytes" {
                format!("{v:.1} {}", r.unit)
            } else {
                format!("{:.1} M{}", v / 1e6, r.unit)
            }
        };
        println!(
            "| {} | {} | {} | {ratio:.2} |",
            r.what,
            f(r.nimbus),
            f(r.openvdb)
        );
    }
    println!();
    println!("| sampling (nimbus) | trilinear | monotonic cubic | cubic / trilinear | OpenVDB BoxSampler |");
    println!("|---|---:|---:|---:|---:|");
    for r in cubic {
        println!(
            "| {} | {:.1} Msamples/s | {:.1} Msamples/s | {:.2} | {:.1} Msamples/s |",
            r.what,
            r.trilinear / 1e6,
            r.cubic / 1e6,
            r.cubic / r.trilinear,
            r.openvdb_box / 1e6
        );
    }
}
