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
