//! Shared by the frustum examples: render a scene with the column walk and with the generic path
//! forced, interleaved, and print the times (docs/BENCHMARKS.md, issue 11).

use nimbus::scene::{Loader, SceneSpec, prepare};
use std::time::Instant;

/// Render `spec` `rounds` times with the column walk and with the generic path, interleaved;
/// print the times, the best of each and generic / column.
pub fn time_column_walk(spec: &SceneSpec, rounds: usize) {
    let mut loader = Loader::new();
    let p = prepare(spec, &mut loader, &nimbus::progress::Silent).expect("prepare");
    let (mut best, mut images) = ([f64::INFINITY; 2], [None, None]);
    for r in 0..rounds {
        for (k, walk) in [true, false].into_iter().enumerate() {
            let settings = nimbus::render::RenderSettings { column_walk: walk, ..p.settings.clone() };
            let t = Instant::now();
            let img = nimbus::render::render(&p.scene, &p.camera, &settings).expect("render");
            let s = t.elapsed().as_secs_f64();
            best[k] = best[k].min(s);
            println!("round {r}: {} {s:.3} s", if walk { "column walk " } else { "generic path" });
            images[k] = Some(img.pixels);
        }
    }
    let same = images[0] == images[1];
    println!("best: column walk {:.3} s, generic path {:.3} s, generic / column {:.2}; images bit-identical: {same}", best[0], best[1], best[1] / best[0]);
}
