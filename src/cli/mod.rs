//! Binary-side modules of `nimbus`: everything that is user interface rather than library.

pub mod alloc;
pub mod plot;
pub mod progress;
pub mod render;
pub mod tradeoff;
