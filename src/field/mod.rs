//! Voxel containers: dense and tiled sparse fields, and interpolation.
