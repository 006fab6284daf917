//! Compare two RGBA EXR images of the same size the way `nimbus tradeoff` does (RGB RMSE over every
//! pixel, premultiplied; largest difference; relative alpha error), plus the surface agreement
//! figures of docs/BENCHMARKS.md: covered pixels of each, pixels covered by only one, and the RGB
//! RMSE over pixels both cover. A pixel is covered when its alpha is at least 1/2, except in an
//! image whose alpha is 1 everywhere (vdb_render writes that, even on misses): there it is covered
//! when it has any colour (as in `tests/render_surface.rs`).
//!
//! ```text
//! cargo run --release --example exr_compare -- REFERENCE.exr IMAGE.exr
//! ```
//! Prints one line: `rmse R max_abs M alpha_rel A covered_ref C1 covered C2 differ D rmse_both_hit B`.
//! Exits 2 on unreadable files or different sizes.

use nimbus::tradeoff::metrics::image_error;
use nimbus::tradeoff::reference::read_exr;
use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 2 {
        eprintln!("usage: exr_compare REFERENCE.exr IMAGE.exr");
        return ExitCode::from(2);
    }
    let read = |p: &str| read_exr(Path::new(p)).map_err(|e| eprintln!("{p}: {e}")).ok();
    let (Some(r), Some(i)) = (read(&args[0]), read(&args[1])) else {
        return ExitCode::from(2);
    };
    let Some(e) = image_error(&i, &r) else {
        eprintln!("{}: {}x{}, but {}: {}x{} (give images of one size)", args[0], r.width, r.height, args[1], i.width, i.height);
        return ExitCode::from(2);
    };
    let opaque = |img: &nimbus::render::Image| img.pixels.iter().all(|p| p[3] == 1.0);
    let covered = |p: &[f32; 4], opaque: bool| if opaque { p[0] + p[1] + p[2] > 0.0 } else { p[3] >= 0.5 };
    let (oi, or) = (opaque(&i), opaque(&r));
    let (mut cr, mut ci, mut differ, mut both, mut se) = (0u64, 0u64, 0u64, 0u64, 0.0f64);
    for (p, q) in i.pixels.iter().zip(&r.pixels) {
        let (hp, hq) = (covered(p, oi), covered(q, or));
        cr += hq as u64;
        ci += hp as u64;
        differ += (hp != hq) as u64;
        if hp && hq {
            both += 1;
            se += (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>();
        }
    }
    let rmse_both = if both > 0 { (se / (3 * both) as f64).sqrt() } else { 0.0 };
    println!(
        "rmse {:.4e} max_abs {:.4e} alpha_rel {:.4e} covered_ref {cr} covered {ci} differ {differ} rmse_both_hit {rmse_both:.4e}",
        e.rmse, e.max_abs, e.alpha_rel
    );
    ExitCode::SUCCESS
}
