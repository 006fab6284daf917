//! The sweep's tables: CSV for tools, Markdown for people.

use super::{Row, TradeoffReport};
use std::fmt::Write;

fn mib(b: Option<usize>) -> String {
    b.map_or_else(|| "".to_string(), |b| format!("{:.2}", b as f64 / (1024.0 * 1024.0)))
}

/// Speed-up of `row` over the baseline (first row): baseline time / row time.
fn speedup(rep: &TradeoffReport, row: &Row) -> f64 {
    rep.rows.first().map_or(f64::NAN, |b| b.seconds / row.seconds)
}

/// CSV with one line per setting: knob, value, seconds, speed-up over the baseline, peak and extra
/// heap (MiB), RGB RMSE, max abs error, alpha relative error, Pareto flag.
pub fn csv(rep: &TradeoffReport) -> String {
    let mut s = String::from("knob,value,seconds,speedup,peak_heap_mib,extra_heap_mib,rmse,max_abs,alpha_rel,rmse_vs_baseline,pareto,precompute_s,precompute_mib\n");
    for r in &rep.rows {
        let _ = writeln!(
            s,
            "{},\"{}\",{:.6},{:.4},{},{},{:.6e},{:.6e},{:.6e},{:.6e},{},{:.6},{}",
            r.knob,
            r.value.replace('"', "'"),
            r.seconds,
            speedup(rep, r),
            mib(r.peak_heap),
            mib(r.extra_heap),
            r.error.rmse,
            r.error.max_abs,
            r.error.alpha_rel,
            r.rmse_vs_baseline,
            r.pareto,
            r.precompute_seconds,
            mib(Some(r.precompute_bytes))
        );
    }
    s
}

/// A one-line description of the reference settings.
pub fn reference_line(rep: &TradeoffReport) -> String {
    let r = rep.reference;
    let when = match rep.reference_seconds {
        Some(t) => format!("rendered in {t:.1} s"),
        None => "cached".to_string(),
    };
    format!(
        "step {} vox, shadow step {} vox, {n}x{n} samples, cutoff {}, brute-force shadows ({when}); peak RGB value {:.3}",
        super::sweep::fmt_num(r.step_voxels),
        super::sweep::fmt_num(r.shadow_step_voxels),
        super::sweep::fmt_num(r.cutoff),
        rep.reference_peak,
        n = r.samples,
    )
}

/// The fastest-within-target sentence (or why there is none).
pub fn target_line(rep: &TradeoffReport) -> Option<String> {
    let t = rep.target_rmse?;
    Some(match rep.fastest_within_target {
        Some(i) => {
            let r = &rep.rows[i];
            format!(
                "fastest setting with RMSE ≤ {}: {} = {} ({:.3} s, {:.2}× the baseline's speed, RMSE {:.3e})",
                super::sweep::fmt_num(t),
                r.knob,
                r.value,
                r.seconds,
                speedup(rep, r),
                r.error.rmse
            )
        }
        None => format!("no setting reaches RMSE ≤ {}", super::sweep::fmt_num(t)),
    })
}

/// Markdown report: what was run, then the table (Pareto settings in bold).
pub fn markdown(rep: &TradeoffReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Tradeoff: {}\n", rep.scene.display());
    let _ = writeln!(s, "- image {}×{}, {} threads", rep.res[0], rep.res[1], rep.threads);
    let _ = writeln!(s, "- reference: {}", reference_line(rep));
    let _ = writeln!(s, "- each row varies one knob from the baseline (the scene's own settings); time is the render alone");
    let _ = writeln!(s, "- RMSE and max are over premultiplied RGB; alpha rel = ‖α − α_ref‖₂ / ‖α_ref‖₂; RMSE vs baseline isolates the knob's own effect; ★ = on the Pareto front of (time, RMSE)");
    if let Some(t) = target_line(rep) {
        let _ = writeln!(s, "- {t}");
    }
    let _ = writeln!(s, "\n| knob | value | time s | speed-up | peak heap MiB | extra heap MiB | RMSE | max | alpha rel | RMSE vs baseline | lighting build s / MiB | |");
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|");
    for r in &rep.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {:.2} | {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {} | {} |",
            r.knob,
            r.value,
            r.seconds,
            speedup(rep, r),
            mib(r.peak_heap),
            mib(r.extra_heap),
            r.error.rmse,
            r.error.max_abs,
            r.error.alpha_rel,
            r.rmse_vs_baseline,
            if r.precompute_bytes > 0 {
                format!("{:.3} / {}", r.precompute_seconds, mib(Some(r.precompute_bytes)))
            } else {
                String::new()
            },
            if r.pareto { "★" } else { "" }
        );
    }
    s
}

/// What `nimbus tradeoff` prints at the end: the files, the Pareto settings, the target result.
pub fn summary(rep: &TradeoffReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "reference: {}", reference_line(rep));
    let _ = writeln!(s, "grid reads from .vdb files: {} for {} renders", rep.grid_reads, rep.rows.len() + 2);
    if let Some(b) = rep.rows.first() {
        let _ = writeln!(s, "baseline (scene settings): {:.3} s, RMSE {:.3e}", b.seconds, b.error.rmse);
    }
    let _ = writeln!(s, "Pareto front (time, RMSE):");
    let mut front: Vec<&Row> = rep.rows.iter().filter(|r| r.pareto).collect();
    front.sort_by(|a, b| a.seconds.total_cmp(&b.seconds));
    for r in front {
        let _ = writeln!(s, "  {:<12} {:<22} {:>8.3} s  RMSE {:.3e}", r.knob, r.value, r.seconds, r.error.rmse);
    }
    if let Some(t) = target_line(rep) {
        let _ = writeln!(s, "{t}");
    }
    let files: Vec<String> = rep.written.iter().map(|p| p.display().to_string()).collect();
    let _ = writeln!(s, "wrote {}", files.join(", "));
    s
}
