//! How long-running library work reports progress and notes: through an [`Observer`] the caller
//! passes in. The library never draws on the terminal; the `nimbus` binary implements `Observer`
//! with progress bars (when stderr is a terminal) and prints notes.

/// Receives progress and notes from long work. Every method has an empty default, and calls may
/// come from any worker thread.
pub trait Observer: Sync {
    /// Work named `stage` (e.g. `render`, `shadow map`) starts with `total` units.
    fn start(&self, stage: &str, total: u64) {
        let _ = (stage, total);
    }
    /// `n` more units of `stage` are done.
    fn advance(&self, stage: &str, n: u64) {
        let _ = (stage, n);
    }
    /// `stage` is finished.
    fn finish(&self, stage: &str) {
        let _ = stage;
    }
    /// A note for the user (how a grid is rendered, an option that has no effect, ...).
    fn note(&self, message: &str) {
        let _ = message;
    }
}

/// An observer that ignores everything.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl Observer for Silent {}

/// An observer that collects the notes it receives and ignores progress.
#[derive(Debug, Default)]
pub struct Notes(pub std::sync::Mutex<Vec<String>>);

impl Observer for Notes {
    fn note(&self, message: &str) {
        if let Ok(mut v) = self.0.lock() {
            v.push(message.to_string());
        }
    }
}

impl Notes {
    /// The notes received so far, in order.
    pub fn take(&self) -> Vec<String> {
        self.0.lock().map(|mut v| std::mem::take(&mut *v)).unwrap_or_default()
    }
}
