//! `DenseField`: a contiguous voxel buffer over its data window.

use crate::error::FieldError;
use crate::field::interp::{Interpolation, Outside, VoxelRead};
use crate::geom::Box3i;
use crate::mapping::Mapping;
use crate::value::Value;
use glam::{DVec3, IVec3};
use rayon::prelude::*;

/// Largest dense field nimbus allocates (voxels); beyond it use `SparseField`.
pub const MAX_DENSE_VOXELS: u64 = 1 << 32;

/// Dense voxel buffer: one value for every voxel of the data window, stored x fastest.
///
/// Reads outside the data window return the field's `outside` value (`Outside::Background`) or,
/// through a sampler, the nearest voxel of the window (`Outside::Clamp`).
#[derive(Clone, Debug)]
pub struct DenseField<T: Value> {
    extents: Box3i,
    data_window: Box3i,
    mapping: Mapping,
    outside: T,
    data: Vec<T>,
    stride: [usize; 3],
}

impl<T: Value> DenseField<T> {
    /// Field over `data_window` filled with `fill`; local space spans `extents`; reads outside the window give `outside`.
    pub fn new(
        extents: Box3i,
        data_window: Box3i,
        fill: T,
        outside: T,
    ) -> Result<Self, FieldError> {
        let n = data_window.volume();
        if n > MAX_DENSE_VOXELS {
            return Err(FieldError::TooLarge(n));
        }
        let s = data_window.size();
        Ok(DenseField {
            extents,
            data_window,
            mapping: Mapping::unit(extents),
            outside,
            data: vec![fill; n as usize],
            stride: [1, s[0] as usize, (s[0] * s[1]) as usize],
        })
    }

    /// Field whose extents equal its data window.
    pub fn with_window(data_window: Box3i, fill: T) -> Result<Self, FieldError> {
        Self::new(data_window, data_window, fill, fill)
    }

    /// Field with every voxel of the window set by `f(ijk)`, evaluated in parallel (deterministic).
    pub fn from_fn_par<F>(
        extents: Box3i,
        data_window: Box3i,
        outside: T,
        f: F,
    ) -> Result<Self, FieldError>
    where
        F: Fn(IVec3) -> T + Sync,
    {
        let mut field = Self::new(extents, data_window, outside, outside)?;
        let (sx, sy) = (field.stride[1], field.stride[2]);
        if sy == 0 {
            return Ok(field);
        }
        let dw = data_window;
        field
            .data
            .par_chunks_mut(sy)
            .enumerate()
            .for_each(|(z, slab)| {
                for (y, row) in slab.chunks_mut(sx).enumerate() {
                    for (x, v) in row.iter_mut().enumerate() {
                        *v = f(dw.min + IVec3::new(x as i32, y as i32, z as i32));
                    }
                }
            });
        Ok(field)
    }

    /// The box that local space `[0,1]³` spans.
    pub fn extents(&self) -> Box3i {
        self.extents
    }
    /// The voxels that hold data.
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
    /// Value returned for voxels outside the data window.
    pub fn outside(&self) -> T {
        self.outside
    }
    /// All voxel values, x fastest, then y, then z.
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }
    /// All voxel values, mutable, x fastest.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Linear index of voxel `ijk` in the buffer (`None` outside the data window).
    #[inline]
    pub fn index(&self, ijk: IVec3) -> Option<usize> {
        if !self.data_window.contains(ijk) {
            return None;
        }
        let d = ijk - self.data_window.min;
        Some(d.x as usize + d.y as usize * self.stride[1] + d.z as usize * self.stride[2])
    }

    /// Value of voxel `ijk`, or the outside value beyond the data window.
    #[inline]
    pub fn value(&self, ijk: IVec3) -> T {
        match self.index(ijk) {
            Some(i) => self.data[i],
            None => self.outside,
        }
    }

    /// Set voxel `ijk`; returns false (and writes nothing) outside the data window.
    #[inline]
    pub fn set(&mut self, ijk: IVec3, v: T) -> bool {
        match self.index(ijk) {
            Some(i) => {
                self.data[i] = v;
                true
            }
            None => false,
        }
    }

    /// Iterate `(ijk, value)` over the data window, x fastest.
    pub fn iter(&self) -> impl Iterator<Item = (IVec3, T)> + '_ {
        self.data_window.iter().zip(self.data.iter().copied())
    }

    /// Sample at continuous voxel-space point `vs_p`.
    pub fn sample(&self, vs_p: DVec3, interp: Interpolation, outside: Outside) -> T {
        let mut r = DenseRead { f: self, outside };
        crate::field::interp::sample(&mut r, vs_p, interp)
    }

    /// Sample at world-space point `ws_p` through the field's mapping.
    pub fn sample_world(&self, ws_p: DVec3, interp: Interpolation, outside: Outside) -> T {
        self.sample(self.mapping.world_to_voxel(ws_p), interp, outside)
    }

    /// Heap bytes used by the voxel buffer.
    pub fn memory_bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<T>()
    }
}

/// Voxel reader over a dense field with an outside policy.
struct DenseRead<'a, T: Value> {
    f: &'a DenseField<T>,
    outside: Outside,
}

impl<T: Value> VoxelRead<T> for DenseRead<'_, T> {
    #[inline]
    fn read(&mut self, ijk: IVec3) -> T {
        match self.outside {
            Outside::Background => self.f.value(ijk),
            Outside::Clamp if !self.f.data_window.is_empty() => {
                self.f.value(self.f.data_window.clamp(ijk))
            }
            Outside::Clamp => self.f.outside,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_layout_is_x_fastest_and_window_offset() {
        let dw = Box3i::new(IVec3::new(-2, 3, 5), IVec3::new(1, 4, 6));
        let f = DenseField::from_fn_par(dw, dw, -1.0f32, |p| (p.x * 100 + p.y * 10 + p.z) as f32)
            .unwrap();
        assert_eq!(f.as_slice().len(), 16);
        assert_eq!(f.as_slice()[0], (-200 + 30 + 5) as f32);
        assert_eq!(f.as_slice()[1], (-100 + 30 + 5) as f32);
        for (ijk, v) in f.iter() {
            assert_eq!(v, (ijk.x * 100 + ijk.y * 10 + ijk.z) as f32);
        }
        assert_eq!(f.value(IVec3::new(9, 9, 9)), -1.0);
    }
}
