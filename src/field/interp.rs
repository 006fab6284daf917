//! Interpolation of voxel data at continuous voxel-space points.
//!
//! Voxel `i` holds the value at its centre `i + 0.5`, so a sample at `vs_p` blends the voxels around
//! `vs_p - 0.5`. What a read outside the data window returns is chosen with `Outside`:
//! * `Background`: the field's background (sparse) or outside value (dense), so a volume fades to it
//!   over the last half voxel;
//! * `Clamp`: the nearest voxel inside the data window, so edge values extend outward.

use crate::value::Value;
use glam::{DVec3, IVec3};

/// Interpolation order for sampling a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// Value of the voxel containing the point.
    Nearest,
    /// Trilinear blend of the 8 voxels around the point.
    #[default]
    Trilinear,
}

/// What reads outside the data window return.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Outside {
    /// The field's background (sparse) or outside value (dense).
    #[default]
    Background,
    /// The nearest voxel inside the data window.
    Clamp,
}

/// Something that reads single voxels; `&mut` so implementations can cache (accessors).
pub trait VoxelRead<T: Value> {
    /// Value of voxel `ijk`.
    fn read(&mut self, ijk: IVec3) -> T;
}

/// Split a continuous voxel-space point into the lower corner voxel and the blend weights.
#[inline]
pub fn trilinear_corner(vs_p: DVec3) -> (IVec3, glam::Vec3) {
    let p = vs_p - DVec3::splat(0.5);
    let f = p.floor();
    (f.as_ivec3(), (p - f).as_vec3())
}

/// Trilinear blend of the 8 corner values `c[x + 2y + 4z]` with weights `t`.
#[inline]
pub fn blend8<T: Value>(c: &[T; 8], t: glam::Vec3) -> T {
    let x00 = T::lerp(c[0], c[1], t.x);
    let x10 = T::lerp(c[2], c[3], t.x);
    let x01 = T::lerp(c[4], c[5], t.x);
    let x11 = T::lerp(c[6], c[7], t.x);
    T::lerp(T::lerp(x00, x10, t.y), T::lerp(x01, x11, t.y), t.z)
}

/// Sample a voxel reader at `vs_p` with the given interpolation.
#[inline]
pub fn sample<T: Value, R: VoxelRead<T>>(r: &mut R, vs_p: DVec3, interp: Interpolation) -> T {
    match interp {
        Interpolation::Nearest => r.read(vs_p.floor().as_ivec3()),
        Interpolation::Trilinear => {
            let (i, t) = trilinear_corner(vs_p);
            let c = [
                r.read(i),
                r.read(i + IVec3::new(1, 0, 0)),
                r.read(i + IVec3::new(0, 1, 0)),
                r.read(i + IVec3::new(1, 1, 0)),
                r.read(i + IVec3::new(0, 0, 1)),
                r.read(i + IVec3::new(1, 0, 1)),
                r.read(i + IVec3::new(0, 1, 1)),
                r.read(i + IVec3::new(1, 1, 1)),
            ];
            blend8(&c, t)
        }
    }
}
