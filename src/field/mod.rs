//! Voxel containers: dense and tiled sparse fields, and interpolation.

pub mod dense;
pub mod interp;
pub mod sparse;

pub use dense::DenseField;
pub use interp::{Interpolation, Outside};
pub use sparse::{Block, BlockSize, DenseBlock, SparseAccessor, SparseField};
