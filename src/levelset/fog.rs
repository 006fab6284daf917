//! Level set → fog volume, matching OpenVDB's `tools::sdfToFogVolume` (OpenVDB 10).
//!
//! With `c = max(−|cutoff|, min SDF value)` (world units, negative; the default cutoff is "no
//! limit", so `c` is the most negative stored value, i.e. the interior band width):
//! * dense blocks (OpenVDB leaves): `fog = 0` where `d > 0`, else `fog = d / c`; a voxel is active iff
//!   `fog > 0`; blocks left without active voxels are dropped. So the interior band ramps linearly
//!   from 0 at the surface to 1 at depth `|c|` (and, as in OpenVDB, beyond 1 for voxels deeper than a
//!   user cutoff narrower than the band; inactive interior voxels inside dense blocks count too);
//! * uniform blocks and chunk tiles (OpenVDB tiles) with a negative value become active `1`;
//!   non-negative ones are dropped;
//! * background 0: the exterior is 0 and inactive.

use crate::field::SparseField;
use crate::field::sparse::{Block, DenseBlock};
use glam::IVec3;
use rayon::prelude::*;

/// Fog volume (0 outside, ramp over the interior band, 1 deep inside) from a signed distance field
/// (world units); `cutoff` = ramp width in world units (clamped to the interior band), `None` = the
/// whole interior band.
pub fn sdf_to_fog(sdf: &SparseField<f32>, cutoff: Option<f32>) -> SparseField<f32> {
    let block_min = sdf
        .par_blocks()
        .map(|(_, b)| match b {
            Block::Uniform { value, .. } => *value,
            Block::Dense(d) => d.values.iter().copied().fold(f32::MAX, f32::min),
        })
        .reduce(|| f32::MAX, f32::min);
    let min_value = sdf.chunk_tiles().map(|t| t.1).fold(block_min, f32::min);
    let mut c = -cutoff.unwrap_or(f32::MAX).abs();
    if min_value > c {
        c = min_value;
    }
    let mut out = sdf.empty_like(0.0f32);
    if c >= 0.0 {
        return out; // nothing inside
    }
    let w = 1.0 / c;
    let mut blocks: Vec<(IVec3, Block<f32>)> = sdf
        .par_blocks()
        .filter_map(|(bc, b)| match b {
            Block::Uniform { value, .. } => (*value < 0.0).then_some((
                bc,
                Block::Uniform {
                    value: 1.0,
                    active: true,
                },
            )),
            Block::Dense(d) => {
                let mut o = DenseBlock {
                    values: d.values.clone(),
                    active: vec![0u64; d.active.len()].into(),
                };
                let mut any = false;
                for (n, v) in o.values.iter_mut().enumerate() {
                    *v = if *v > 0.0 { 0.0 } else { *v * w };
                    if *v > 0.0 {
                        any = true;
                        let bit = 1u64 << (n & 63);
                        o.active[n >> 6] |= bit;
                    }
                }
                any.then_some((bc, Block::Dense(o)))
            }
        })
        .collect();
    blocks.sort_by_key(|(bc, _)| (bc.z, bc.y, bc.x));
    for (bx, v, _) in sdf.chunk_tiles() {
        if v < 0.0 {
            out.fill_box(bx, 1.0, true);
        }
    }
    for (bc, b) in blocks {
        out.set_block(bc, b);
    }
    out
}
