//! Voxelized lighting: one light's shadow transmittance sampled into sparse RGB buffers.
//!
//! For every volume with a voxel grid the buffer is aligned with that grid, with voxel edge
//! `scale ×` the density voxel edge (buffer continuous voxel space = density voxel space / scale, so
//! both share the origin and orientation). Only 8³ buffer blocks that a trilinear lookup at a point of
//! non-zero density can touch are allocated: a point where the density is positive lies within one
//! density voxel (per axis) of a positive voxel's centre (per stored block the box of its positive
//! voxels is used), and a trilinear read at buffer coordinate `q`
//! touches buffer voxels `floor(q − 0.5)` and `+1`. Every voxel of an allocated block holds the
//! brute-force shadow transmittance (the integrator's own shadow march, with the scene's shadow step
//! and a per-voxel hashed lattice jitter) from its centre to the light, computed in parallel; the
//! result is deterministic.
//!
//! Lookup: trilinear in the buffer of the first medium that scatters at the point. Bias: the lookup
//! is the transmittance field convolved with the trilinear (tent) kernel of the buffer voxel size,
//! so shadow edges blur over about one buffer voxel and the error is O(h²) where the transmittance
//! is smooth (h = buffer voxel edge); the shadow-step error of each voxel's march comes on top. Media
//! without a voxel grid have no buffer (nor do holdouts and non-scattering media, which are never
//! shaded): points lit through them fall back to a brute-force march.

use super::toward_light;
use crate::field::{Block, DenseBlock, SparseAccessor, SparseField};
use crate::geom::Box3i;
use crate::render::error::{RenderError, invalid};
use crate::render::integrate::Integrator;
use crate::render::rng;
use glam::{DMat4, DVec3, IVec3, Vec3};
use rayon::prelude::*;
use std::collections::BTreeSet;

/// log2 of the buffer block edge.
const LOG2: i32 = 3;
/// Largest number of buffer voxels of one light (about 3 GiB of RGB f32).
const MAX_VOXELS: u64 = 1 << 28;
const TAG_VOXEL_LIGHT: u64 = 0x564F_584C;

struct Buffer {
    field: SparseField<Vec3>,
    buf_to_world: DMat4,
    world_to_buf: DMat4,
}

/// Voxelized transmittance toward one light: one sparse RGB buffer per volume with a voxel grid.
pub struct VoxelLighting {
    buffers: Vec<Option<Buffer>>,
    scale: f64,
}

/// Buffer blocks (block coordinates) needed around the positive density of `g` (per stored block,
/// the box of its positive voxels), buffer voxel edge `scale` density voxels; `None` (before
/// anything large is allocated) when an upper bound of their number exceeds `max_blocks`.
fn needed_blocks(g: &SparseField<f32>, scale: f64, max_blocks: u64) -> Option<BTreeSet<(i32, i32, i32)>> {
    let dw = g.data_window();
    let mut boxes: Vec<Box3i> = Vec::new();
    if g.background() > 0.0 || g.background().is_nan() {
        boxes.push(dw);
    } else {
        for (bc, b) in g.blocks() {
            match b {
                Block::Uniform { value, .. } if *value > 0.0 => boxes.push(g.block_box(bc).intersect(&dw)),
                Block::Uniform { .. } => {}
                Block::Dense(d) => {
                    // Tight box of the block's positive voxels.
                    let mut bx = Box3i::EMPTY;
                    for (n, v) in d.values.iter().enumerate() {
                        if *v > 0.0 {
                            let ijk = g.block_voxel(bc, n);
                            bx = bx.union(&Box3i::new(ijk, ijk));
                        }
                    }
                    boxes.push(bx.intersect(&dw));
                }
            }
        }
        for (bx, v, _) in g.chunk_tiles() {
            if v > 0.0 {
                boxes.push(bx.intersect(&dw));
            }
        }
    }
    // Buffer-block range of each box: the continuous density-space region where the density can
    // be positive, in buffer space. The ranges' summed sizes bound the result (overlaps counted
    // twice), so an absurd scale fails here instead of exhausting memory in the set.
    let ranges: Vec<Box3i> = boxes
        .into_iter()
        .filter(|b| !b.is_empty())
        .map(|b| {
            let lo = (b.min.as_dvec3() - 0.5) / scale;
            let hi = (b.max.as_dvec3() + 1.5) / scale;
            let vlo = (lo - 0.5 - 1e-6).floor().as_ivec3();
            let vhi = (hi - 0.5 + 1e-6).floor().as_ivec3() + IVec3::ONE;
            Box3i::new(vlo >> LOG2, vhi >> LOG2)
        })
        .collect();
    let bound: u64 = ranges
        .iter()
        .map(|r| {
            let d = (r.max - r.min + IVec3::ONE).as_i64vec3();
            (d.x * d.y * d.z) as u64
        })
        .sum();
    if bound > max_blocks {
        return None;
    }
    let mut set = BTreeSet::new();
    for r in ranges {
        for bc in r.iter() {
            set.insert((bc.z, bc.y, bc.x));
        }
    }
    Some(set)
}

impl VoxelLighting {
    /// Build the buffers of light `light` of the integrator's scene, buffer voxel edge `scale` ×
    /// each volume's voxel edge.
    pub fn build(integ: &Integrator<'_>, light: usize, scale: f64) -> Result<Self, RenderError> {
        super::LightingStrategy::Voxelized { scale }.validate()?;
        let scene = integ.scene();
        let l = *scene.lights.get(light).ok_or_else(|| invalid("light", format!("no light {light}")))?;
        let seed = integ.settings().seed;
        // Built once, at the shutter's centre: moving media are lit as at mid-shutter.
        let time = 0.5 * (integ.settings().shutter[0] + integ.settings().shutter[1]);
        let mut buffers = Vec::with_capacity(scene.media.len());
        let mut total: u64 = 0;
        let mut plans = Vec::new();
        for m in &scene.media {
            // Only scattering media are ever shaded: holdouts and pure emitters get no buffer.
            let mat = m.material();
            let Some((grid, v2w)) = m.voxel_grid_at(time).filter(|_| !mat.holdout && mat.scattering != DVec3::ZERO) else {
                plans.push(None);
                continue;
            };
            let too_many = || {
                invalid(
                    "lighting scale",
                    format!("{scale} needs more than {MAX_VOXELS} buffer voxels for light {}; use a larger scale", light + 1),
                )
            };
            // The bound counts overlapping ranges more than once: allow 8× before refusing early.
            let max_blocks = (8 * MAX_VOXELS) >> (3 * LOG2);
            let blocks: Vec<IVec3> = needed_blocks(grid, scale, max_blocks)
                .ok_or_else(too_many)?
                .into_iter()
                .map(|(z, y, x)| IVec3::new(x, y, z))
                .collect();
            total += blocks.len() as u64 * (1 << (3 * LOG2));
            if total > MAX_VOXELS {
                return Err(too_many());
            }
            plans.push(Some((blocks, v2w * DMat4::from_scale(DVec3::splat(scale)))));
        }
        let nblocks: u64 = plans.iter().flatten().map(|(b, _)| b.len() as u64).sum();
        let progress = integ.progress();
        progress.start("voxel light", nblocks);
        for (mi, plan) in plans.into_iter().enumerate() {
            let Some((blocks, buf_to_world)) = plan else {
                buffers.push(None);
                continue;
            };
            let world_to_buf = buf_to_world.inverse();
            let window = blocks
                .iter()
                .map(|&bc| Box3i::new(bc << LOG2, (bc << LOG2) + IVec3::splat((1 << LOG2) - 1)))
                .fold(Box3i::EMPTY, |a, b| a.union(&b));
            let mut field = SparseField::new(window, window, Vec3::ONE);
            let n = 1usize << (3 * LOG2);
            let edge = 1 << LOG2;
            let values: Vec<Box<[Vec3]>> = blocks
                .par_iter()
                .map_init(
                    || integ.tracer(),
                    |tr, &bc| {
                        let mut v = vec![Vec3::ONE; n];
                        for (k, out) in v.iter_mut().enumerate() {
                            let o = IVec3::new((k % edge) as i32, ((k / edge) % edge) as i32, (k / (edge * edge)) as i32);
                            let ijk = (bc << LOG2) + o;
                            let ws = buf_to_world.transform_point3(ijk.as_dvec3() + 0.5);
                            if let Some((dir, dist)) = toward_light(&l, ws) {
                                let h = rng::hash(&[ijk.x as u64, ijk.y as u64, ijk.z as u64]);
                                let key = [seed ^ TAG_VOXEL_LIGHT, h, mi as u64, light as u64];
                                *out = tr.shadow(ws, dir, dist, time, key).0.as_vec3();
                            }
                        }
                        progress.advance("voxel light", 1);
                        v.into_boxed_slice()
                    },
                )
                .collect();
            for (bc, values) in blocks.into_iter().zip(values) {
                let active = vec![u64::MAX; n.div_ceil(64)].into_boxed_slice();
                field.set_block(bc, Block::Dense(DenseBlock { values, active }));
            }
            field.shrink_to_fit();
            buffers.push(Some(Buffer { field, buf_to_world, world_to_buf }));
        }
        progress.finish("voxel light");
        Ok(VoxelLighting { buffers, scale })
    }

    /// Buffer voxel edge in density voxels.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The transmittance buffer of medium `medium` (`None` for media without a voxel grid).
    pub fn buffer(&self, medium: usize) -> Option<&SparseField<Vec3>> {
        self.buffers.get(medium)?.as_ref().map(|b| &b.field)
    }

    /// Matrix from medium `medium`'s buffer continuous voxel space to world space.
    pub fn buffer_to_world(&self, medium: usize) -> Option<DMat4> {
        self.buffers.get(medium)?.as_ref().map(|b| b.buf_to_world)
    }

    /// Heap bytes of all buffers.
    pub fn bytes(&self) -> usize {
        self.buffers.iter().flatten().map(|b| b.field.memory_bytes()).sum::<usize>()
            + self.buffers.capacity() * std::mem::size_of::<Option<Buffer>>()
    }

    /// Trilinear transmittance at world-space `ws_p` from medium `medium`'s buffer (convenience; the
    /// renderer uses a per-thread reader). Background (1) where nothing is stored.
    pub fn transmittance(&self, medium: usize, ws_p: DVec3) -> Option<DVec3> {
        let b = self.buffers.get(medium)?.as_ref()?;
        Some(b.field.accessor().trilinear(b.world_to_buf.transform_point3(ws_p)).as_dvec3())
    }

    /// A caching reader for one thread.
    pub(crate) fn reader(&self) -> VoxelReader<'_> {
        VoxelReader {
            bufs: self.buffers.iter().map(|b| b.as_ref().map(|b| (b.field.accessor(), b.world_to_buf))).collect(),
        }
    }
}

/// Per-thread reader of a [`VoxelLighting`].
pub(crate) struct VoxelReader<'a> {
    bufs: Vec<Option<(SparseAccessor<'a, Vec3>, DMat4)>>,
}

impl VoxelReader<'_> {
    /// Transmittance at `ws_p` from the buffer of the first listed medium that has one.
    #[inline]
    pub(crate) fn transmittance(&mut self, ws_p: DVec3, media: impl Iterator<Item = usize>) -> Option<DVec3> {
        for i in media {
            if let Some(Some((acc, w2b))) = self.bufs.get_mut(i) {
                return Some(acc.trilinear(w2b.transform_point3(ws_p)).as_dvec3());
            }
        }
        None
    }
}
