//! `SparseField`: a tiled (block-based) sparse voxel buffer in the style of Field3D.
//!
//! Voxel space is cut into cubic blocks of 8³ (default, the size of an OpenVDB leaf), 16³ or 32³
//! voxels, aligned to voxel 0 so that 8³ blocks coincide with OpenVDB leaves. A block is either
//! uniform (one value and one active state for all its voxels) or dense (an array of values, x
//! fastest, plus an active bit per voxel). Blocks are grouped 16³ to a *chunk*; a hash map keyed by
//! chunk coordinate holds either a per-chunk table of block slots or a single uniform chunk tile
//! (for very large constant regions, e.g. OpenVDB's 128³ tiles). Memory is therefore the allocated
//! blocks plus 16 KiB of index per touched chunk, whatever the size of the domain.
//!
//! Invariant: every voxel outside the data window reads the background and is inactive; writes
//! outside the data window are refused (they return `false`).

use crate::error::FieldError;
use crate::field::interp::{Interpolation, Outside, VoxelRead, blend8, blend64, trilinear_corner};
use crate::geom::Box3i;
use crate::mapping::Mapping;
use crate::value::Value;
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// log2 of the number of blocks along each axis of a chunk.
const CHUNK_LOG2: u32 = 4;
/// Blocks per chunk.
const CHUNK_LEN: usize = 1 << (3 * CHUNK_LOG2);
/// Marker for an unused block slot in a chunk table.
const NO_BLOCK: u32 = u32::MAX;

/// Edge length of a block in voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
pub enum BlockSize {
    /// 8³ voxels, aligned with OpenVDB leaf nodes.
    #[default]
    B8,
    /// 16³ voxels.
    B16,
    /// 32³ voxels.
    B32,
}

impl BlockSize {
    /// Block size from its edge length in voxels (8, 16 or 32).
    pub fn from_edge(edge: usize) -> Result<Self, FieldError> {
        match edge {
            8 => Ok(BlockSize::B8),
            16 => Ok(BlockSize::B16),
            32 => Ok(BlockSize::B32),
            e => Err(FieldError::BlockSize(e)),
        }
    }
    /// log2 of the edge length.
    pub const fn log2(self) -> u32 {
        match self {
            BlockSize::B8 => 3,
            BlockSize::B16 => 4,
            BlockSize::B32 => 5,
        }
    }
    /// Edge length in voxels.
    pub const fn edge(self) -> i32 {
        1 << self.log2()
    }
    /// Voxels per block.
    pub const fn voxels(self) -> usize {
        1 << (3 * self.log2())
    }
}

/// A block's voxel storage: an array of values (x fastest) and one active bit per voxel.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseBlock<T> {
    /// Values, x fastest, then y, then z.
    pub values: Box<[T]>,
    /// Active bits: voxel `n` is active when bit `n % 64` of word `n / 64` is set.
    pub active: Box<[u64]>,
}

impl<T: Value> DenseBlock<T> {
    fn filled(n: usize, value: T, active: bool) -> Self {
        DenseBlock {
            values: vec![value; n].into_boxed_slice(),
            active: vec![if active { u64::MAX } else { 0 }; n.div_ceil(64)].into_boxed_slice(),
        }
    }
    /// Active state of voxel offset `n`.
    #[inline]
    pub fn is_active(&self, n: usize) -> bool {
        (self.active[n >> 6] >> (n & 63)) & 1 != 0
    }
    /// Set the active state of voxel offset `n`.
    #[inline]
    pub fn set_active(&mut self, n: usize, on: bool) {
        let bit = 1u64 << (n & 63);
        if on {
            self.active[n >> 6] |= bit;
        } else {
            self.active[n >> 6] &= !bit;
        }
    }
    /// Number of active voxels in the block.
    pub fn active_count(&self) -> u64 {
        self.active.iter().map(|w| w.count_ones() as u64).sum()
    }
    /// The single (value, active) of the block if all voxels agree bit for bit.
    pub fn as_uniform(&self) -> Option<(T, bool)> {
        let v0 = self.values[0];
        let a0 = self.active[0] & 1 != 0;
        let word = if a0 { u64::MAX } else { 0 };
        if self.active.iter().all(|&w| w == word) && self.values.iter().all(|v| v.bits_eq(v0)) {
            Some((v0, a0))
        } else {
            None
        }
    }
}

/// One block of a sparse field.
#[derive(Clone, Debug, PartialEq)]
pub enum Block<T> {
    /// Every voxel of the block has `value` and active state `active`.
    Uniform {
        /// The value of every voxel.
        value: T,
        /// The active state of every voxel.
        active: bool,
    },
    /// Per-voxel storage.
    Dense(DenseBlock<T>),
}

impl<T: Value> Block<T> {
    /// Value at voxel offset `n` inside the block.
    #[inline]
    pub fn value(&self, n: usize) -> T {
        match self {
            Block::Uniform { value, .. } => *value,
            Block::Dense(d) => d.values[n],
        }
    }
    /// Active state at voxel offset `n` inside the block.
    #[inline]
    pub fn is_active(&self, n: usize) -> bool {
        match self {
            Block::Uniform { active, .. } => *active,
            Block::Dense(d) => d.is_active(n),
        }
    }
}

/// An entry of the chunk map.
#[derive(Clone, Debug)]
enum Chunk<T> {
    /// All voxels of the chunk share one value and active state.
    Tile { value: T, active: bool },
    /// Block slots (`NO_BLOCK` = background, inactive).
    Table(Box<[u32]>),
}

/// Tiled sparse voxel field with per-voxel active state, O(1) reads and writes.
#[derive(Clone, Debug)]
pub struct SparseField<T: Value> {
    extents: Box3i,
    data_window: Box3i,
    mapping: Mapping,
    background: T,
    bsize: BlockSize,
    chunks: FxHashMap<IVec3, Chunk<T>>,
    blocks: Vec<Block<T>>,
    block_coords: Vec<IVec3>,
}

impl<T: Value> SparseField<T> {
    /// Empty field (all background, inactive) with 8³ blocks; local space spans `extents`.
    pub fn new(extents: Box3i, data_window: Box3i, background: T) -> Self {
        Self::with_block_size(extents, data_window, background, BlockSize::B8)
    }

    /// Empty field with the given block size.
    pub fn with_block_size(
        extents: Box3i,
        data_window: Box3i,
        background: T,
        bsize: BlockSize,
    ) -> Self {
        SparseField {
            extents,
            data_window,
            mapping: Mapping::unit(extents),
            background,
            bsize,
            chunks: FxHashMap::default(),
            blocks: Vec::new(),
            block_coords: Vec::new(),
        }
    }

    /// An empty field with the same extents, window, mapping and block size and a new background.
    pub fn empty_like<U: Value>(&self, background: U) -> SparseField<U> {
        let mut f =
            SparseField::with_block_size(self.extents, self.data_window, background, self.bsize);
        f.mapping = self.mapping.clone();
        f
    }

    /// The box that local space `[0,1]³` spans.
    pub fn extents(&self) -> Box3i {
        self.extents
    }
    /// The voxels that may hold data; everything outside reads the background.
    pub fn data_window(&self) -> Box3i {
        self.data_window
    }
    /// Mapping from this field's voxel space to world space.
    pub fn mapping(&self) -> &Mapping {
        &self.mapping
    }
    /// Replace the mapping (its extents are set to the field's extents).
    pub fn set_mapping(&mut self, mut mapping: Mapping) {
        mapping.set_extents(self.extents);
        self.mapping = mapping;
    }
    /// Replace the mapping exactly as given (its own local box is kept; used by the OpenVDB bridge).
    pub fn set_mapping_exact(&mut self, mapping: Mapping) {
        self.mapping = mapping;
    }
    /// Value of unallocated voxels and of everything outside the data window.
    pub fn background(&self) -> T {
        self.background
    }
    /// Edge length of the blocks.
    pub fn block_size(&self) -> BlockSize {
        self.bsize
    }

    #[inline]
    fn block_coord(&self, ijk: IVec3) -> IVec3 {
        ijk >> self.bsize.log2() as i32
    }

    #[inline]
    fn voxel_offset(&self, ijk: IVec3) -> usize {
        offset_in_block(self.bsize.log2(), ijk)
    }

    #[inline]
    fn chunk_slot(bc: IVec3) -> (IVec3, usize) {
        let cc = bc >> CHUNK_LOG2 as i32;
        let m = (1 << CHUNK_LOG2) - 1;
        let o = bc & IVec3::splat(m);
        (
            cc,
            o.x as usize | (o.y as usize) << CHUNK_LOG2 | (o.z as usize) << (2 * CHUNK_LOG2),
        )
    }

    /// Where block `bc` lives: a block index, a uniform chunk tile, or nothing (background).
    #[inline]
    fn lookup(&self, bc: IVec3) -> Lookup<'_, T> {
        let (cc, slot) = Self::chunk_slot(bc);
        match self.chunks.get(&cc) {
            None => Lookup::Background,
            Some(Chunk::Tile { value, active }) => Lookup::Tile(*value, *active),
            Some(Chunk::Table(t)) => match t[slot] {
                NO_BLOCK => Lookup::Background,
                b => Lookup::Block(&self.blocks[b as usize]),
            },
        }
    }

    /// Value of voxel `ijk` (background where nothing is stored).
    #[inline]
    pub fn value(&self, ijk: IVec3) -> T {
        match self.lookup(self.block_coord(ijk)) {
            Lookup::Background => self.background,
            Lookup::Tile(v, _) => v,
            Lookup::Block(b) => b.value(self.voxel_offset(ijk)),
        }
    }

    /// Active state of voxel `ijk`.
    #[inline]
    pub fn is_active(&self, ijk: IVec3) -> bool {
        match self.lookup(self.block_coord(ijk)) {
            Lookup::Background => false,
            Lookup::Tile(_, a) => a,
            Lookup::Block(b) => b.is_active(self.voxel_offset(ijk)),
        }
    }

    /// The voxel values of block `bc` without a copy: `Ok` with the dense block's values (x
    /// fastest), or `Err` with the one value every voxel of the block reads (uniform block,
    /// chunk tile or background).
    #[inline]
    pub fn block_values(&self, bc: IVec3) -> Result<&[T], T> {
        match self.lookup(bc) {
            Lookup::Background => Err(self.background),
            Lookup::Tile(v, _) => Err(v),
            Lookup::Block(Block::Uniform { value, .. }) => Err(*value),
            Lookup::Block(Block::Dense(d)) => Ok(&d.values),
        }
    }

    /// The block `bc` (block coordinates = voxel >> log2(edge)), if one is stored.
    pub fn block(&self, bc: IVec3) -> Option<Block<T>> {
        match self.lookup(bc) {
            Lookup::Background => None,
            Lookup::Tile(value, active) => Some(Block::Uniform { value, active }),
            Lookup::Block(b) => Some(b.clone()),
        }
    }

    /// Index of block `bc` in `blocks`, allocating an entry (background, inactive) if needed.
    fn block_index_mut(&mut self, bc: IVec3) -> usize {
        let (cc, slot) = Self::chunk_slot(bc);
        let bg = self.background;
        // Expand a chunk tile into uniform blocks on first write.
        if let Some(Chunk::Tile { value, active }) = self.chunks.get(&cc) {
            let (value, active) = (*value, *active);
            let mut table = vec![NO_BLOCK; CHUNK_LEN].into_boxed_slice();
            let base = cc << CHUNK_LOG2 as i32;
            for (s, entry) in table.iter_mut().enumerate() {
                let o = IVec3::new(
                    (s & 15) as i32,
                    ((s >> CHUNK_LOG2) & 15) as i32,
                    (s >> (2 * CHUNK_LOG2)) as i32,
                );
                *entry = self.blocks.len() as u32;
                self.blocks.push(Block::Uniform { value, active });
                self.block_coords.push(base + o);
            }
            self.chunks.insert(cc, Chunk::Table(table));
        }
        let table = match self
            .chunks
            .entry(cc)
            .or_insert_with(|| Chunk::Table(vec![NO_BLOCK; CHUNK_LEN].into_boxed_slice()))
        {
            Chunk::Table(t) => t,
            Chunk::Tile { .. } => unreachable!("chunk tiles were expanded above"),
        };
        if table[slot] == NO_BLOCK {
            table[slot] = self.blocks.len() as u32;
            self.blocks.push(Block::Uniform {
                value: bg,
                active: false,
            });
            self.block_coords.push(bc);
        }
        table[slot] as usize
    }

    /// Dense storage of block `bc`, expanding a uniform block or allocating a new one.
    fn dense_block_mut(&mut self, bc: IVec3) -> &mut DenseBlock<T> {
        let bi = self.block_index_mut(bc);
        let n = self.bsize.voxels();
        let b = &mut self.blocks[bi];
        if let Block::Uniform { value, active } = *b {
            *b = Block::Dense(DenseBlock::filled(n, value, active));
        }
        match b {
            Block::Dense(d) => d,
            Block::Uniform { .. } => unreachable!(),
        }
    }

    /// Set voxel `ijk` to `v` and mark it active (OpenVDB's `setValueOn`); false outside the window.
    #[inline]
    pub fn set(&mut self, ijk: IVec3, v: T) -> bool {
        self.write(ijk, Some(v), Some(true))
    }

    /// Set voxel `ijk`'s value, keeping its active state; false outside the window.
    pub fn set_value_only(&mut self, ijk: IVec3, v: T) -> bool {
        self.write(ijk, Some(v), None)
    }

    /// Set voxel `ijk`'s active state, keeping its value; false outside the window.
    pub fn set_active(&mut self, ijk: IVec3, on: bool) -> bool {
        self.write(ijk, None, Some(on))
    }

    /// Write value and/or active state of one voxel.
    fn write(&mut self, ijk: IVec3, v: Option<T>, on: Option<bool>) -> bool {
        if !self.data_window.contains(ijk) {
            return false;
        }
        let bc = self.block_coord(ijk);
        let off = self.voxel_offset(ijk);
        // Writing what a uniform region already holds allocates nothing.
        let uniform = match self.lookup(bc) {
            Lookup::Background => Some((self.background, false)),
            Lookup::Tile(cv, ca) | Lookup::Block(&Block::Uniform { value: cv, active: ca }) => Some((cv, ca)),
            Lookup::Block(Block::Dense(_)) => None,
        };
        if let Some((cur_v, cur_a)) = uniform
            && v.is_none_or(|v| v.bits_eq(cur_v)) && on.is_none_or(|a| a == cur_a) {
                return true;
            }
        let d = self.dense_block_mut(bc);
        if let Some(v) = v {
            d.values[off] = v;
        }
        if let Some(a) = on {
            d.set_active(off, a);
        }
        true
    }

    /// Fill every voxel of `region ∩ data window` with `value` and active state `active`.
    ///
    /// Whole chunks become chunk tiles, whole blocks uniform blocks; only partly covered blocks are
    /// stored densely, so large constant regions cost almost nothing.
    pub fn fill_box(&mut self, region: Box3i, value: T, active: bool) {
        let r = region.intersect(&self.data_window);
        if r.is_empty() {
            return;
        }
        let l = self.bsize.log2() as i32;
        let edge = self.bsize.edge();
        let chunk_vox = edge << CHUNK_LOG2;
        let bmin = r.min >> l;
        let bmax = r.max >> l;
        for bc in Box3i::new(bmin, bmax).iter() {
            let blk = Box3i::new(bc << l, (bc << l) + IVec3::splat(edge - 1));
            let cover = blk.intersect(&r);
            if cover == blk {
                // A whole chunk covered becomes one chunk tile. Blocks are visited x fastest over
                // a box that contains the chunk, so its first block (slot 0) comes first.
                let (cc, slot) = Self::chunk_slot(bc);
                let chunk =
                    Box3i::new(cc * chunk_vox, cc * chunk_vox + IVec3::splat(chunk_vox - 1));
                if r.contains_box(&chunk) {
                    if slot == 0 {
                        self.set_chunk_tile(cc, value, active);
                    }
                    continue;
                }
                let bi = self.block_index_mut(bc);
                self.blocks[bi] = Block::Uniform { value, active };
            } else {
                let log2 = self.bsize.log2();
                let d = self.dense_block_mut(bc);
                for ijk in cover.iter() {
                    let off = offset_in_block(log2, ijk);
                    d.values[off] = value;
                    d.set_active(off, active);
                }
            }
        }
    }

    /// Make chunk `cc` one uniform tile, dropping any blocks it held.
    fn set_chunk_tile(&mut self, cc: IVec3, value: T, active: bool) {
        if let Some(Chunk::Table(t)) = self.chunks.get(&cc) {
            let dead: Vec<u32> = t.iter().copied().filter(|&b| b != NO_BLOCK).collect();
            self.remove_blocks(&dead);
        }
        self.chunks.insert(cc, Chunk::Tile { value, active });
    }

    /// Remove the given block indices, keeping `blocks` compact and the tables consistent.
    fn remove_blocks(&mut self, dead: &[u32]) {
        if dead.is_empty() {
            return;
        }
        let mut is_dead = vec![false; self.blocks.len()];
        for &d in dead {
            is_dead[d as usize] = true;
        }
        let mut remap = vec![NO_BLOCK; self.blocks.len()];
        let mut keep_b = Vec::with_capacity(self.blocks.len() - dead.len());
        let mut keep_c = Vec::with_capacity(self.blocks.len() - dead.len());
        for (i, (b, c)) in self
            .blocks
            .drain(..)
            .zip(self.block_coords.drain(..))
            .enumerate()
        {
            if !is_dead[i] {
                remap[i] = keep_b.len() as u32;
                keep_b.push(b);
                keep_c.push(c);
            }
        }
        self.blocks = keep_b;
        self.block_coords = keep_c;
        for ch in self.chunks.values_mut() {
            if let Chunk::Table(t) = ch {
                for e in t.iter_mut() {
                    if *e != NO_BLOCK {
                        *e = remap[*e as usize];
                    }
                }
            }
        }
    }

    /// Store a whole block at once (block coordinates `bc`); voxels outside the data window are reset
    /// to background and inactive so that the window invariant holds.
    pub fn set_block(&mut self, bc: IVec3, block: Block<T>) {
        let l = self.bsize.log2() as i32;
        let edge = self.bsize.edge();
        let blk = Box3i::new(bc << l, (bc << l) + IVec3::splat(edge - 1));
        let inside = blk.intersect(&self.data_window);
        if inside.is_empty() {
            return;
        }
        let block = if inside == blk {
            block
        } else {
            let mut d = match block {
                Block::Dense(d) => d,
                Block::Uniform { value, active } => {
                    DenseBlock::filled(self.bsize.voxels(), value, active)
                }
            };
            for ijk in blk.iter().filter(|p| !inside.contains(*p)) {
                let off = self.voxel_offset(ijk);
                d.values[off] = self.background;
                d.set_active(off, false);
            }
            Block::Dense(d)
        };
        let bi = self.block_index_mut(bc);
        self.blocks[bi] = block;
    }

    /// Evaluate `f` on the voxels of `region ∩ data window` in parallel, block by block.
    ///
    /// Where `f` returns `Some(v)` the voxel is set to `v` and activated; `None` leaves it as it was.
    /// Blocks that receive no value are not allocated. The result does not depend on the number of
    /// threads: blocks are computed independently and inserted in block-coordinate order.
    pub fn par_fill<F>(&mut self, region: Box3i, f: F)
    where
        F: Fn(IVec3) -> Option<T> + Sync,
    {
        let r = region.intersect(&self.data_window);
        if r.is_empty() {
            return;
        }
        let l = self.bsize.log2() as i32;
        let coords: Vec<IVec3> = Box3i::new(r.min >> l, r.max >> l).iter().collect();
        self.par_fill_blocks(&coords, |ijk| if r.contains(ijk) { f(ijk) } else { None });
    }

    /// Like `par_fill`, over the listed blocks only (block coordinates), e.g. a narrow band.
    pub fn par_fill_blocks<F>(&mut self, block_coords: &[IVec3], f: F)
    where
        F: Fn(IVec3) -> Option<T> + Sync,
    {
        let l = self.bsize.log2() as i32;
        let edge = self.bsize.edge();
        let dw = self.data_window;
        let this = &*self;
        let results: Vec<(IVec3, Option<DenseBlock<T>>)> = block_coords
            .par_iter()
            .map(|&bc| {
                let blk = Box3i::new(bc << l, (bc << l) + IVec3::splat(edge - 1)).intersect(&dw);
                let mut d: Option<DenseBlock<T>> = None;
                for ijk in blk.iter() {
                    if let Some(v) = f(ijk) {
                        let d = d.get_or_insert_with(|| match this.lookup(bc) {
                            Lookup::Background => {
                                DenseBlock::filled(this.bsize.voxels(), this.background, false)
                            }
                            Lookup::Tile(v, a) => DenseBlock::filled(this.bsize.voxels(), v, a),
                            Lookup::Block(Block::Uniform { value, active }) => {
                                DenseBlock::filled(this.bsize.voxels(), *value, *active)
                            }
                            Lookup::Block(Block::Dense(d)) => d.clone(),
                        });
                        let off = this.voxel_offset(ijk);
                        d.values[off] = v;
                        d.set_active(off, true);
                    }
                }
                (bc, d)
            })
            .collect();
        let mut results: Vec<(IVec3, DenseBlock<T>)> = results
            .into_iter()
            .filter_map(|(bc, d)| d.map(|d| (bc, d)))
            .collect();
        results.sort_by_key(|(bc, _)| (bc.z, bc.y, bc.x));
        for (bc, d) in results {
            let bi = self.block_index_mut(bc);
            self.blocks[bi] = Block::Dense(d);
        }
        self.shrink_to_fit();
    }

    /// Release spare capacity of the block list (call after bulk construction).
    pub fn shrink_to_fit(&mut self) {
        self.blocks.shrink_to_fit();
        self.block_coords.shrink_to_fit();
        self.chunks.shrink_to_fit();
    }

    /// Replace dense blocks whose voxels all agree by uniform blocks; returns how many were compacted.
    pub fn compact(&mut self) -> usize {
        
        self
            .blocks
            .par_iter_mut()
            .map(|b| {
                if let Block::Dense(d) = b
                    && let Some((value, active)) = d.as_uniform() {
                        *b = Block::Uniform { value, active };
                        return 1;
                    }
                0
            })
            .sum()
    }

    /// Give up the stored blocks: their block coordinates and the blocks, in storage order
    /// (chunk tiles are dropped: read them with [`SparseField::chunk_tiles`] first).
    pub fn into_blocks(self) -> (Vec<IVec3>, Vec<Block<T>>) {
        (self.block_coords, self.blocks)
    }

    /// Stored blocks with their block coordinates, in storage order (deterministic).
    pub fn blocks(&self) -> impl Iterator<Item = (IVec3, &Block<T>)> + '_ {
        self.block_coords.iter().copied().zip(self.blocks.iter())
    }

    /// Stored blocks in parallel (rayon), with their block coordinates.
    pub fn par_blocks(&self) -> impl IndexedParallelIterator<Item = (IVec3, &Block<T>)> + '_ {
        self.block_coords
            .par_iter()
            .copied()
            .zip(self.blocks.par_iter())
    }

    /// Stored blocks, mutable, in parallel (rayon). Writes must respect the data window.
    pub fn par_blocks_mut(
        &mut self,
    ) -> impl IndexedParallelIterator<Item = (IVec3, &mut Block<T>)> + '_ {
        self.block_coords
            .par_iter()
            .copied()
            .zip(self.blocks.par_iter_mut())
    }

    /// Uniform chunk tiles: (voxel box, value, active).
    pub fn chunk_tiles(&self) -> impl Iterator<Item = (Box3i, T, bool)> + '_ {
        let cv = self.bsize.edge() << CHUNK_LOG2;
        self.chunks.iter().filter_map(move |(cc, ch)| match ch {
            Chunk::Tile { value, active } => Some((
                Box3i::new(*cc * cv, *cc * cv + IVec3::splat(cv - 1)),
                *value,
                *active,
            )),
            Chunk::Table(_) => None,
        })
    }

    /// Voxel box covered by block `bc`.
    pub fn block_box(&self, bc: IVec3) -> Box3i {
        let l = self.bsize.log2() as i32;
        Box3i::new(bc << l, (bc << l) + IVec3::splat(self.bsize.edge() - 1))
    }

    /// Voxel coordinate of offset `n` inside block `bc` (inverse of the x-fastest layout).
    #[inline]
    pub fn block_voxel(&self, bc: IVec3, n: usize) -> IVec3 {
        let l = self.bsize.log2();
        let m = (1usize << l) - 1;
        (bc << l as i32) + IVec3::new((n & m) as i32, ((n >> l) & m) as i32, (n >> (2 * l)) as i32)
    }

    /// Visit every voxel that is stored (in blocks or tiles) and active, in storage order.
    pub fn for_each_active(&self, mut f: impl FnMut(IVec3, T)) {
        for (bc, b) in self.blocks() {
            match b {
                Block::Uniform {
                    value,
                    active: true,
                } => self.block_box(bc).iter().for_each(|p| f(p, *value)),
                Block::Uniform { .. } => {}
                Block::Dense(d) => {
                    for n in 0..d.values.len() {
                        if d.is_active(n) {
                            f(self.block_voxel(bc, n), d.values[n]);
                        }
                    }
                }
            }
        }
        for (bx, v, a) in self.chunk_tiles() {
            if a {
                bx.iter().for_each(|p| f(p, v));
            }
        }
    }

    /// Number of active voxels.
    pub fn active_voxel_count(&self) -> u64 {
        let nb = self.bsize.voxels() as u64;
        let in_blocks: u64 = self
            .par_blocks()
            .map(|(_, b)| match b {
                Block::Uniform { active, .. } => {
                    if *active {
                        nb
                    } else {
                        0
                    }
                }
                Block::Dense(d) => d.active_count(),
            })
            .sum();
        in_blocks
            + self
                .chunk_tiles()
                .filter(|t| t.2)
                .map(|t| t.0.volume())
                .sum::<u64>()
    }

    /// Bounding box of the active voxels (empty when none is active).
    pub fn active_bbox(&self) -> Box3i {
        let per_block = self
            .par_blocks()
            .map(|(bc, b)| match b {
                Block::Uniform { active: true, .. } => self.block_box(bc),
                Block::Uniform { .. } => Box3i::EMPTY,
                Block::Dense(d) => {
                    // The x, y and z present, as bit masks: an x-row of the block is `edge` bits
                    // of one mask word (edge ≤ 64), its index giving y and z.
                    let l = self.bsize.log2() as usize;
                    let (e, rows_per_word) = (1usize << l, (64usize >> l).max(1));
                    let row_mask = if e >= 64 { u64::MAX } else { (1u64 << e) - 1 };
                    let (mut xm, mut ym, mut zm) = (0u64, 0u64, 0u64);
                    for (w, &word) in d.active.iter().enumerate() {
                        for r in 0..rows_per_word {
                            let bits = (word >> (r * e)) & row_mask;
                            if bits != 0 {
                                let row = w * rows_per_word + r;
                                xm |= bits;
                                ym |= 1 << (row & (e - 1));
                                zm |= 1 << (row >> l);
                            }
                        }
                    }
                    if xm == 0 {
                        return Box3i::EMPTY;
                    }
                    let lo = IVec3::new(xm.trailing_zeros() as i32, ym.trailing_zeros() as i32, zm.trailing_zeros() as i32);
                    let hi = IVec3::new(63 - xm.leading_zeros() as i32, 63 - ym.leading_zeros() as i32, 63 - zm.leading_zeros() as i32);
                    let o = bc << l as i32;
                    Box3i::new(o + lo, o + hi)
                }
            })
            .reduce(|| Box3i::EMPTY, |a, b| a.union(&b));
        self.chunk_tiles()
            .filter(|t| t.2)
            .fold(per_block, |acc, t| acc.union(&t.0))
    }

    /// Number of stored blocks: (dense, uniform).
    pub fn block_counts(&self) -> (usize, usize) {
        let dense = self
            .blocks
            .iter()
            .filter(|b| matches!(b, Block::Dense(_)))
            .count();
        (dense, self.blocks.len() - dense)
    }

    /// Number of uniform chunk tiles.
    pub fn chunk_tile_count(&self) -> usize {
        self.chunks
            .values()
            .filter(|c| matches!(c, Chunk::Tile { .. }))
            .count()
    }

    /// Heap bytes used: dense block storage plus the block and chunk index.
    pub fn memory_bytes(&self) -> usize {
        let (dense, _) = self.block_counts();
        let tables = self
            .chunks
            .values()
            .filter(|c| matches!(c, Chunk::Table(_)))
            .count();
        Self::memory_formula(
            self.bsize,
            dense,
            self.blocks.capacity(),
            self.block_coords.capacity(),
            tables,
            self.chunks.capacity(),
        )
    }

    /// What [`SparseField::memory_bytes`] reports for a field of `bsize` blocks that holds
    /// `dense` dense and `uniform` uniform blocks, `tables` chunk tables and `tiles` chunk tiles,
    /// once shrunk to fit (`shrink_to_fit`): its size known without building it.
    pub fn memory_bytes_of_layout(bsize: BlockSize, dense: usize, uniform: usize, tables: usize, tiles: usize) -> usize {
        let map: FxHashMap<IVec3, Chunk<T>> =
            FxHashMap::with_capacity_and_hasher(tables + tiles, Default::default());
        Self::memory_formula(bsize, dense, dense + uniform, dense + uniform, tables, map.capacity())
    }

    /// Heap bytes from the counts and capacities that make them up.
    fn memory_formula(bsize: BlockSize, dense: usize, blocks_cap: usize, coords_cap: usize, tables: usize, chunks_cap: usize) -> usize {
        let nv = bsize.voxels();
        let dense_bytes = nv * std::mem::size_of::<T>() + nv.div_ceil(64) * 8;
        dense * dense_bytes
            + blocks_cap * std::mem::size_of::<Block<T>>()
            + coords_cap * std::mem::size_of::<IVec3>()
            + tables * CHUNK_LEN * std::mem::size_of::<u32>()
            + chunks_cap * (std::mem::size_of::<IVec3>() + std::mem::size_of::<Chunk<T>>() + 1)
    }

    /// Range (min, max) of the values of all active voxels, by `Value::magnitude`; `None` if none is active.
    pub fn active_value_range(&self) -> Option<(f32, f32)> {
        let mut r: Option<(f32, f32)> = None;
        let mut add = |m: f32| {
            r = Some(match r {
                None => (m, m),
                Some((lo, hi)) => (lo.min(m), hi.max(m)),
            })
        };
        for (_, b) in self.blocks() {
            match b {
                Block::Uniform {
                    value,
                    active: true,
                } => add(value.magnitude()),
                Block::Uniform { .. } => {}
                Block::Dense(d) => (0..d.values.len())
                    .filter(|&n| d.is_active(n))
                    .for_each(|n| add(d.values[n].magnitude())),
            }
        }
        for (_, v, a) in self.chunk_tiles() {
            if a {
                add(v.magnitude());
            }
        }
        r
    }

    /// A caching reader for fast coherent access (one per thread).
    pub fn accessor(&self) -> SparseAccessor<'_, T> {
        SparseAccessor::new(self)
    }

    /// Sample at continuous voxel-space point `vs_p` (convenience; use an accessor in loops).
    pub fn sample(&self, vs_p: DVec3, interp: Interpolation, outside: Outside) -> T {
        self.accessor().sample(vs_p, interp, outside)
    }

    /// Sample at world-space point `ws_p` through the field's mapping.
    pub fn sample_world(&self, ws_p: DVec3, interp: Interpolation, outside: Outside) -> T {
        self.sample(self.mapping.world_to_voxel(ws_p), interp, outside)
    }
}

/// Offset of voxel `ijk` inside its block of edge `1 << log2` (x fastest).
#[inline]
pub fn offset_in_block(log2: u32, ijk: IVec3) -> usize {
    let o = ijk & IVec3::splat((1 << log2) - 1);
    o.x as usize | (o.y as usize) << log2 | (o.z as usize) << (2 * log2)
}

/// Result of locating a block.
enum Lookup<'a, T> {
    Background,
    Tile(T, bool),
    Block(&'a Block<T>),
}

/// What an accessor remembers about the last block it visited.
#[derive(Clone, Copy)]
enum Cached<'a, T> {
    Const(T),
    Dense(&'a [T]),
}

/// Caching reader of a `SparseField`: repeated reads inside one block skip the index lookup.
pub struct SparseAccessor<'a, T: Value> {
    field: &'a SparseField<T>,
    log2: i32,
    mask: i32,
    bc: IVec3,
    cached: Cached<'a, T>,
    /// 2×2×2 blocks from `nb_origin` used by the cubic sampler (entry `dx + 2dy + 4dz`), loaded
    /// lazily: bit `k` of `nb_loaded` says entry `k` is valid.
    nb_origin: IVec3,
    nb_loaded: u8,
    nb: [Cached<'a, T>; 8],
    /// The chunk coordinate and chunk-map entry of the last block resolved.
    chunk: Option<(IVec3, Option<&'a Chunk<T>>)>,
}

impl<'a, T: Value> SparseAccessor<'a, T> {
    fn new(field: &'a SparseField<T>) -> Self {
        SparseAccessor {
            field,
            log2: field.bsize.log2() as i32,
            mask: field.bsize.edge() - 1,
            bc: IVec3::splat(i32::MIN),
            cached: Cached::Const(field.background),
            nb_origin: IVec3::splat(i32::MIN),
            nb_loaded: 0,
            nb: [Cached::Const(field.background); 8],
            chunk: None,
        }
    }

    /// The field this accessor reads.
    pub fn field(&self) -> &'a SparseField<T> {
        self.field
    }

    /// What block `bc` reads: the chunk map is searched only when `bc` lies in another chunk than
    /// the last block resolved (the chunk entry is cached, as OpenVDB's accessors cache nodes).
    #[inline]
    fn resolve(&mut self, bc: IVec3) -> Cached<'a, T> {
        let field: &'a SparseField<T> = self.field;
        let (cc, slot) = SparseField::<T>::chunk_slot(bc);
        let chunk = match self.chunk {
            Some((c, entry)) if c == cc => entry,
            _ => {
                let entry = field.chunks.get(&cc);
                self.chunk = Some((cc, entry));
                entry
            }
        };
        match chunk {
            None => Cached::Const(field.background),
            Some(Chunk::Tile { value, .. }) => Cached::Const(*value),
            Some(Chunk::Table(t)) => match t[slot] {
                NO_BLOCK => Cached::Const(field.background),
                b => match &field.blocks[b as usize] {
                    Block::Uniform { value, .. } => Cached::Const(*value),
                    Block::Dense(d) => Cached::Dense(&d.values),
                },
            },
        }
    }

    #[inline]
    fn load(&mut self, bc: IVec3) {
        self.bc = bc;
        self.cached = self.resolve(bc);
    }

    /// Block `nb_origin + d` (`d` in {0,1}³, `k = dx + 2dy + 4dz`) from the neighbourhood cache.
    #[inline(always)]
    fn neighbour(&mut self, k: usize) -> Cached<'a, T> {
        if self.nb_loaded & (1 << k) == 0 {
            let d = IVec3::new((k & 1) as i32, ((k >> 1) & 1) as i32, (k >> 2) as i32);
            self.nb[k] = self.resolve(self.nb_origin + d);
            self.nb_loaded |= 1 << k;
        }
        self.nb[k]
    }

    #[inline]
    fn offset(&self, ijk: IVec3) -> usize {
        let o = ijk & IVec3::splat(self.mask);
        o.x as usize | (o.y as usize) << self.log2 | (o.z as usize) << (2 * self.log2)
    }

    /// Value of voxel `ijk`.
    #[inline]
    pub fn value(&mut self, ijk: IVec3) -> T {
        let bc = ijk >> self.log2;
        if bc != self.bc {
            self.load(bc);
        }
        match self.cached {
            Cached::Const(v) => v,
            Cached::Dense(d) => d[self.offset(ijk)],
        }
    }

    /// Sample at continuous voxel-space point `vs_p`.
    #[inline]
    pub fn sample(&mut self, vs_p: DVec3, interp: Interpolation, outside: Outside) -> T {
        match (interp, outside) {
            (Interpolation::Trilinear, Outside::Background) => self.trilinear(vs_p),
            (Interpolation::MonotonicCubic, Outside::Background) => self.monotonic_cubic(vs_p),
            (_, Outside::Background) => crate::field::interp::sample(self, vs_p, interp),
            (_, Outside::Clamp) => {
                let mut c = ClampedRead { a: self };
                crate::field::interp::sample(&mut c, vs_p, interp)
            }
        }
    }

    /// Trilinear sample at `vs_p`, reading the background outside the data window.
    #[inline]
    pub fn trilinear(&mut self, vs_p: DVec3) -> T {
        let (i, t) = trilinear_corner(vs_p);
        let o = i & IVec3::splat(self.mask);
        let b0 = i >> self.log2;
        // Fast path: all 8 corners inside one block.
        if o.cmplt(IVec3::splat(self.mask)).all() {
            if b0 != self.bc {
                self.load_via_neighbours(b0);
            }
            return match self.cached {
                Cached::Const(v) => v,
                Cached::Dense(d) => {
                    let sy = 1usize << self.log2;
                    let sz = sy << self.log2;
                    let n = self.offset(i);
                    let c = [
                        d[n],
                        d[n + 1],
                        d[n + sy],
                        d[n + sy + 1],
                        d[n + sz],
                        d[n + sz + 1],
                        d[n + sz + sy],
                        d[n + sz + sy + 1],
                    ];
                    blend8(&c, t)
                }
            };
        }
        // The corners straddle a block face: they lie in the 2×2×2 blocks from `b0`, read through
        // the neighbourhood cache (no index lookup while `b0` stays the same). Same corner values,
        // same blend as the fast path.
        if b0 != self.nb_origin {
            self.nb_origin = b0;
            self.nb_loaded = 0;
            if b0 == self.bc {
                self.nb[0] = self.cached;
                self.nb_loaded = 1;
            }
        }
        let e = o.cmpeq(IVec3::splat(self.mask));
        let (ex, ey, ez) = (e.x as usize, e.y as usize, e.z as usize);
        let mut c = [T::default(); 8];
        for (k, ck) in c.iter_mut().enumerate() {
            let (dx, dy, dz) = (k & 1, (k >> 1) & 1, k >> 2);
            let blk = (dx & ex) | (dy & ey) << 1 | (dz & ez) << 2;
            *ck = match self.neighbour(blk) {
                Cached::Const(v) => v,
                Cached::Dense(d) => d[self.offset(i + IVec3::new(dx as i32, dy as i32, dz as i32))],
            };
        }
        blend8(&c, t)
    }

    /// Make `bc` the cached block, taking it from the neighbourhood cache when it holds it.
    #[inline]
    fn load_via_neighbours(&mut self, bc: IVec3) {
        let d = bc.wrapping_sub(self.nb_origin);
        if d.cmpge(IVec3::ZERO).all() && d.cmple(IVec3::ONE).all() {
            let k = (d.x | d.y << 1 | d.z << 2) as usize;
            if self.nb_loaded & (1 << k) != 0 {
                self.bc = bc;
                self.cached = self.nb[k];
                return;
            }
        }
        self.load(bc);
    }

    /// Monotonic cubic sample at `vs_p` (see `field::interp`), reading the background outside the
    /// data window.
    ///
    /// The 4×4×4 support is gathered block by block: along each axis its 4 voxels fall into at most
    /// two blocks (blocks are ≥ 8 wide), so it touches at most the 2×2×2 blocks from the block of
    /// its first voxel. The accessor keeps those 8 block lookups and reuses them while that first
    /// block stays the same (as it does for most steps along a ray).
    #[inline]
    pub fn monotonic_cubic(&mut self, vs_p: DVec3) -> T {
        let (i, t) = trilinear_corner(vs_p);
        let base = i - IVec3::ONE;
        let o = base & IVec3::splat(self.mask);
        let sy = 1usize << self.log2;
        let sz = sy << self.log2;
        // Support values, x-major: c[x][y + 4z].
        let mut c = [[T::default(); 16]; 4];
        let b0 = base >> self.log2;
        if b0 != self.nb_origin {
            self.nb_origin = b0;
            self.nb_loaded = 0;
        }
        if o.cmple(IVec3::splat(self.mask - 3)).all() {
            match self.neighbour(0) {
                Cached::Const(v) => return v,
                Cached::Dense(d) => {
                    let n0 = self.offset(base);
                    for z in 0..4 {
                        for y in 0..4 {
                            let n = n0 + z * sz + y * sy;
                            let row: &[T; 4] = d[n..n + 4].try_into().expect("4 values");
                            for (x, cx) in c.iter_mut().enumerate() {
                                cx[y + 4 * z] = row[x];
                            }
                        }
                    }
                }
            }
        } else {
            // Per axis: [start, end) ranges of the 4 support voxels lying in each touched block.
            let edge = self.mask + 1;
            let split = |a: usize| -> ([(usize, usize); 2], usize) {
                let first = ((edge - o[a]) as usize).min(4);
                if first == 4 { ([(0, 4), (4, 4)], 1) } else { ([(0, first), (first, 4)], 2) }
            };
            let (sx_r, nx) = split(0);
            let (sy_r, ny) = split(1);
            let (sz_r, nz) = split(2);
            for (bz, &(z0, z1)) in sz_r[..nz].iter().enumerate() {
                for (by, &(y0, y1)) in sy_r[..ny].iter().enumerate() {
                    for (bx, &(x0, x1)) in sx_r[..nx].iter().enumerate() {
                        let start = base + IVec3::new(x0 as i32, y0 as i32, z0 as i32);
                        match self.neighbour(bx + 2 * by + 4 * bz) {
                            Cached::Const(v) => {
                                for z in z0..z1 {
                                    for y in y0..y1 {
                                        for cx in &mut c[x0..x1] {
                                            cx[y + 4 * z] = v;
                                        }
                                    }
                                }
                            }
                            Cached::Dense(d) => {
                                let n0 = self.offset(start);
                                for z in z0..z1 {
                                    for y in y0..y1 {
                                        let n = n0 + (z - z0) * sz + (y - y0) * sy;
                                        for (x, cx) in c[x0..x1].iter_mut().enumerate() {
                                            cx[y + 4 * z] = d[n + x];
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        blend64(&c, t)
    }
}

impl<T: Value> VoxelRead<T> for SparseAccessor<'_, T> {
    #[inline]
    fn read(&mut self, ijk: IVec3) -> T {
        self.value(ijk)
    }
}

/// Reader that clamps coordinates into the data window before reading.
struct ClampedRead<'b, 'a, T: Value> {
    a: &'b mut SparseAccessor<'a, T>,
}

impl<T: Value> VoxelRead<T> for ClampedRead<'_, '_, T> {
    #[inline]
    fn read(&mut self, ijk: IVec3) -> T {
        let dw = self.a.field.data_window;
        if dw.is_empty() {
            return self.a.field.background;
        }
        self.a.value(dw.clamp(ijk))
    }
}
