//! Helpers shared by the benchmarks.

#![allow(dead_code)]

use std::time::Instant;

#[path = "../../tests/common/rng.rs"]
mod rng;
#[allow(unused_imports)] // not every test binary or benchmark draws random numbers
pub use rng::Lcg;

/// Best of `reps` timings of `f`, seconds.
pub fn time_best(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// RGBA pixels (row 0 at the top, row-major) of an EXR file.
pub fn read_rgba(p: &std::path::Path) -> Vec<[f32; 4]> {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| (res.width(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .expect("read exr");
    img.layer_data.channel_data.pixels.1
}
