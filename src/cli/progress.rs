//! Progress bars on stderr (binary side): an `Observer` that draws one bar per stage of work when
//! stderr is a terminal, and prints the library's notes.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nimbus::progress::Observer;
use std::io::IsTerminal;
use std::sync::Mutex;

/// Draws a bar per stage (hidden when stderr is not a terminal) and prints notes as
/// `nimbus: note: …`.
#[derive(Default)]
pub struct Bars {
    bars: Mutex<Vec<(String, ProgressBar)>>,
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let target = if std::io::stderr().is_terminal() { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
    let pb = ProgressBar::with_draw_target(Some(len), target);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

impl Bars {
    fn with(&self, stage: &str, f: impl FnOnce(&ProgressBar)) {
        if let Ok(v) = self.bars.lock()
            && let Some((_, pb)) = v.iter().find(|(s, _)| s == stage)
        {
            f(pb);
        }
    }
}

impl Observer for Bars {
    fn start(&self, stage: &str, total: u64) {
        if let Ok(mut v) = self.bars.lock() {
            v.retain(|(s, _)| s != stage);
            v.push((stage.to_string(), bar(total, stage)));
        }
    }
    fn advance(&self, stage: &str, n: u64) {
        self.with(stage, |pb| pb.inc(n));
    }
    fn finish(&self, stage: &str) {
        self.with(stage, |pb| pb.finish_and_clear());
    }
    fn note(&self, message: &str) {
        eprintln!("nimbus: note: {message}");
    }
}
