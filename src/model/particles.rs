//! Spheres instanced as a narrow-band level set: the union (minimum) of the spheres' signed
//! distances `h·(|c − P| − R)` (voxel-space centre `c`, position `P`, radius `R` in voxels) over
//! the voxels within `R + w` of a sphere, `w` the half width in voxels. Voxels closer to the
//! surface than `w·h` are active; deeper ones are inactive at `−w·h`, outer ones at `+w·h` (the
//! background) — the same rule, voxel for voxel, as OpenVDB's `tools::ParticlesToLevelSet`
//! (`makeSphere`), which `tests/model_vdb.rs` compares against.
//!
//! Spheres are binned to the 8³ blocks their `R + w` boxes touch and each block takes the
//! minimum over its list, so the result never depends on scheduling; the bins' and blocks'
//! memory is estimated first and refused over the limit.

use super::ModelError;
use crate::field::{Block, DenseBlock, SparseField};
use crate::geom::Box3i;
use crate::mapping::{Mapping, MatrixMapping};
use glam::{DVec3, IVec3};
use rayon::prelude::*;

/// Bytes of a dense f32 block.
const BLOCK_BYTES: u64 = super::modeler::BLOCK_BYTES;

/// The union of spheres (world centres `centres`, world radii `radii`) as a narrow-band level set
/// of voxel size `voxel_size` (voxel-space origin at the world origin) and half width
/// `half_width` voxels; see the module doc. Refuses more than `max_memory` bytes.
pub fn spheres_to_level_set(centres: &[DVec3], radii: &[f64], voxel_size: f64, half_width: f64, max_memory: u64) -> Result<crate::levelset::LevelSet, ModelError> {
    let inv = |m: String| ModelError::Invalid(format!("spheres to level set: {m}"));
    if centres.is_empty() {
        return Err(inv("no spheres".into()));
    }
    if radii.len() != centres.len() {
        return Err(inv(format!("{} radii for {} centres", radii.len(), centres.len())));
    }
    if !(voxel_size > 0.0 && voxel_size.is_finite()) {
        return Err(inv(format!("voxel size {voxel_size} must be positive and finite (e.g. 0.05)")));
    }
    if !(1.0..=64.0).contains(&half_width) {
        return Err(inv(format!("half width {half_width} voxels must be 1 to 64 (OpenVDB's default is 3)")));
    }
    if centres.len() > u32::MAX as usize {
        return Err(inv(format!("{} spheres: at most {}", centres.len(), u32::MAX)));
    }
    let inv_h = 1.0 / voxel_size;
    for (k, (c, r)) in centres.iter().zip(radii).enumerate() {
        if !c.is_finite() {
            return Err(inv(format!("sphere {} has a non-finite centre {c}", k + 1)));
        }
        if !(*r >= 0.0 && r.is_finite()) {
            return Err(inv(format!("sphere {} has radius {r} (must be finite and ≥ 0)", k + 1)));
        }
        if (c.abs().max_element() + r) * inv_h + half_width > (1u64 << 29) as f64 {
            return Err(inv(format!("sphere {} reaches beyond 2^29 voxels at voxel size {voxel_size}: use a larger voxel size", k + 1)));
        }
    }
    let reach = |k: usize| radii[k] * inv_h + half_width;
    let vbox = |k: usize| {
        let (p, m) = (centres[k] * inv_h, reach(k));
        Box3i::new((p - m - 0.5).floor().as_ivec3(), (p + m - 0.5).ceil().as_ivec3())
    };
    let entries = (0..centres.len()).fold(0u64, |a, k| {
        let b = vbox(k);
        a.saturating_add(Box3i::new(b.min >> 3, b.max >> 3).volume())
    });
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    if entries.saturating_mul(16) > max_memory {
        return Err(inv(format!(
            "binning needs {:.0} MiB at voxel size {voxel_size}, above the limit of {:.0} MiB: use a larger voxel size",
            mib(entries.saturating_mul(16)),
            mib(max_memory)
        )));
    }
    let mut pairs: Vec<(i32, i32, i32, u32)> = (0..centres.len())
        .into_par_iter()
        .flat_map_iter(|k| {
            let b = vbox(k);
            Box3i::new(b.min >> 3, b.max >> 3).iter().map(move |bc| (bc.z, bc.y, bc.x, k as u32))
        })
        .collect();
    pairs.par_sort_unstable();
    let mut bins: Vec<(IVec3, Vec<u32>)> = Vec::new();
    for (z, y, x, k) in pairs {
        let bc = IVec3::new(x, y, z);
        match bins.last_mut() {
            Some((last, list)) if *last == bc => list.push(k),
            _ => bins.push((bc, vec![k])),
        }
    }
    if bins.len() as u64 * BLOCK_BYTES > max_memory {
        return Err(inv(format!(
            "{:.0} MiB of blocks at voxel size {voxel_size}, above the limit of {:.0} MiB: use a larger voxel size",
            mib(bins.len() as u64 * BLOCK_BYTES),
            mib(max_memory)
        )));
    }
    let (w, h) = (half_width, voxel_size);
    let bg = (w * h) as f32;
    let blocks: Vec<(IVec3, Block<f32>)> = bins
        .par_iter()
        .map(|(bc, list)| {
            // Distances in voxels, the minimum over the block's spheres (their order does not
            // matter for a minimum).
            let mut d = [f64::INFINITY; 512];
            let base = *bc << 3i32;
            for &k in list {
                let k = k as usize;
                let (p, r, m) = (centres[k] * inv_h, radii[k] * inv_h, reach(k));
                let m2 = m * m;
                for (n, dn) in d.iter_mut().enumerate() {
                    let c = (base + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32)).as_dvec3() + 0.5;
                    let q2 = (c - p).length_squared();
                    if q2 < m2 {
                        *dn = dn.min(q2.sqrt() - r);
                    }
                }
            }
            let mut values = vec![bg; 512];
            let mut active = vec![0u64; 8];
            for n in 0..512 {
                if d[n] <= -w {
                    values[n] = -bg;
                } else if d[n] < w {
                    values[n] = (h * d[n]) as f32;
                    active[n / 64] |= 1 << (n % 64);
                }
            }
            let block = if active.iter().all(|a| *a == 0) && values.iter().all(|v| *v == values[0]) {
                Block::Uniform { value: values[0], active: false }
            } else {
                Block::Dense(DenseBlock { values: values.into_boxed_slice(), active: active.into_boxed_slice() })
            };
            (*bc, block)
        })
        .collect();
    let dom = (0..centres.len()).fold(Box3i::EMPTY, |a, k| a.union(&vbox(k)));
    let mut field = SparseField::new(dom, dom, bg);
    field.set_mapping(Mapping::Matrix(MatrixMapping::uniform(h, DVec3::ZERO, dom)));
    for (bc, b) in blocks {
        if !matches!(b, Block::Uniform { value, .. } if value == bg) {
            field.set_block(bc, b);
        }
    }
    crate::levelset::LevelSet::from_field(field).map_err(|e| inv(e.to_string()))
}
