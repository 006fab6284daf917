//! Integer boxes and the discrete/continuous voxel coordinate conventions.
//!
//! nimbus follows Field3D: voxel `i` covers the continuous interval `[i, i+1)` and has its centre at
//! `i + 0.5`. OpenVDB instead puts the centre of voxel `i` at index coordinate `i`; the OpenVDB bridge
//! (`crate::vdb`) is the only place that converts between the two.

use glam::{DVec3, IVec3};
use serde::Serialize;

/// The axis (0, 1, 2) of the smallest component of `t`, ties to the lower axis: the axis a 3D
/// DDA steps next when `t` holds the ray parameters of the next cell boundary on each axis.
#[inline]
pub fn min_axis(t: DVec3) -> usize {
    if t.x <= t.y && t.x <= t.z {
        0
    } else if t.y <= t.z {
        1
    } else {
        2
    }
}

/// The 8 corners of the box `[lo, hi]`: corner `i` takes `hi` along axis `a` when bit `a` of `i`
/// is set (x is bit 0), `lo` otherwise.
pub fn box_corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|i| {
        DVec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// Continuous coordinate of the centre of discrete voxel `i` (`i + 0.5`).
#[inline]
pub fn disc_to_cont(i: i32) -> f64 {
    i as f64 + 0.5
}

/// Discrete voxel that contains continuous coordinate `c` (`floor(c)`).
#[inline]
pub fn cont_to_disc(c: f64) -> i32 {
    c.floor() as i32
}

/// Continuous coordinates of the centre of voxel `ijk`.
#[inline]
pub fn disc_to_cont3(ijk: IVec3) -> DVec3 {
    ijk.as_dvec3() + DVec3::splat(0.5)
}

/// Discrete voxel containing the continuous voxel-space point `vs_p`.
#[inline]
pub fn cont_to_disc3(vs_p: DVec3) -> IVec3 {
    vs_p.floor().as_ivec3()
}

/// An inclusive box of integer voxel coordinates, `min..=max` on each axis.
///
/// A box with `max < min` on any axis is empty. `Box3i::EMPTY` is the canonical empty box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Box3i {
    /// Smallest voxel coordinate inside the box.
    pub min: IVec3,
    /// Largest voxel coordinate inside the box (inclusive).
    pub max: IVec3,
}

impl Box3i {
    /// The canonical empty box (`min = i32::MAX`, `max = i32::MIN`); the identity of `union`.
    pub const EMPTY: Box3i = Box3i {
        min: IVec3::splat(i32::MAX),
        max: IVec3::splat(i32::MIN),
    };

    /// Box from inclusive corners.
    #[inline]
    pub const fn new(min: IVec3, max: IVec3) -> Self {
        Box3i { min, max }
    }

    /// Box `[0, res-1]` on each axis: `res` voxels along each axis starting at the origin.
    pub fn from_res(res: IVec3) -> Self {
        Box3i {
            min: IVec3::ZERO,
            max: res - IVec3::ONE,
        }
    }

    /// True when the box holds no voxel.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.max.x < self.min.x || self.max.y < self.min.y || self.max.z < self.min.z
    }

    /// Number of voxels along each axis (zero for an empty box), as i64 to avoid overflow.
    pub fn size(&self) -> [i64; 3] {
        if self.is_empty() {
            return [0; 3];
        }
        [
            self.max.x as i64 - self.min.x as i64 + 1,
            self.max.y as i64 - self.min.y as i64 + 1,
            self.max.z as i64 - self.min.z as i64 + 1,
        ]
    }

    /// Number of voxels along each axis as an `IVec3` (saturating for huge boxes).
    pub fn dims(&self) -> IVec3 {
        let s = self.size();
        IVec3::new(
            s[0].min(i32::MAX as i64) as i32,
            s[1].min(i32::MAX as i64) as i32,
            s[2].min(i32::MAX as i64) as i32,
        )
    }

    /// Total number of voxels in the box.
    pub fn volume(&self) -> u64 {
        let s = self.size();
        (s[0] as u64) * (s[1] as u64) * (s[2] as u64)
    }

    /// True when voxel `ijk` lies inside the box.
    #[inline]
    pub fn contains(&self, ijk: IVec3) -> bool {
        ijk.cmpge(self.min).all() && ijk.cmple(self.max).all()
    }

    /// True when `other` lies entirely inside `self` (an empty `other` always does).
    pub fn contains_box(&self, other: &Box3i) -> bool {
        other.is_empty() || (self.contains(other.min) && self.contains(other.max))
    }

    /// Smallest box holding both boxes.
    pub fn union(&self, other: &Box3i) -> Box3i {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        Box3i {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// Grow the box to hold voxel `ijk`.
    pub fn expand_to(&mut self, ijk: IVec3) {
        self.min = self.min.min(ijk);
        self.max = self.max.max(ijk);
    }

    /// Voxels in both boxes (possibly empty).
    pub fn intersect(&self, other: &Box3i) -> Box3i {
        Box3i {
            min: self.min.max(other.min),
            max: self.max.min(other.max),
        }
    }

    /// The box grown by `n` voxels on every side.
    pub fn dilate(&self, n: i32) -> Box3i {
        if self.is_empty() {
            return *self;
        }
        Box3i {
            min: self.min - IVec3::splat(n),
            max: self.max + IVec3::splat(n),
        }
    }

    /// Continuous voxel-space corners `[min, max+1]` of the box.
    pub fn cont_bounds(&self) -> (DVec3, DVec3) {
        (self.min.as_dvec3(), self.max.as_dvec3() + DVec3::ONE)
    }

    /// Clamp a voxel coordinate into the box (the box must not be empty).
    #[inline]
    pub fn clamp(&self, ijk: IVec3) -> IVec3 {
        ijk.clamp(self.min, self.max)
    }

    /// Iterate the voxels of the box, x fastest, then y, then z.
    pub fn iter(&self) -> BoxIter {
        BoxIter {
            b: *self,
            next: if self.is_empty() {
                None
            } else {
                Some(self.min)
            },
        }
    }
}

/// Iterator over the voxels of a `Box3i`, x fastest.
#[derive(Clone, Debug)]
pub struct BoxIter {
    b: Box3i,
    next: Option<IVec3>,
}

impl Iterator for BoxIter {
    type Item = IVec3;
    fn next(&mut self) -> Option<IVec3> {
        let cur = self.next?;
        let mut n = cur;
        n.x += 1;
        if n.x > self.b.max.x {
            n.x = self.b.min.x;
            n.y += 1;
            if n.y > self.b.max.y {
                n.y = self.b.min.y;
                n.z += 1;
            }
        }
        self.next = if n.z > self.b.max.z { None } else { Some(n) };
        Some(cur)
    }
}


/// Closest point to `p` on segment `ab`.
#[inline]
fn seg(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let d = b - a;
    let l2 = d.length_squared();
    if l2 == 0.0 {
        return a;
    }
    a + d * ((p - a).dot(d) / l2).clamp(0.0, 1.0)
}

/// Closest point to `p` on triangle `abc` (Ericson, Real-Time Collision Detection §5.1.5).
#[inline]
pub fn closest_point_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    if !denom.is_finite() {
        // Degenerate (zero-area) triangle: closest of its three edges.
        let e = [seg(p, a, b), seg(p, b, c), seg(p, c, a)];
        return *e
            .iter()
            .min_by(|x, y| {
                (p - **x)
                    .length_squared()
                    .total_cmp(&(p - **y).length_squared())
            })
            .unwrap();
    }
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Unsigned distance (world units) from `p` to triangle `abc`.
pub fn point_triangle_distance(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> f64 {
    (p - closest_point_on_triangle(p, a, b, c)).length()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_convention_round_trips() {
        for i in [-3, -1, 0, 1, 7, 1 << 20] {
            assert_eq!(disc_to_cont(i), i as f64 + 0.5);
            assert_eq!(cont_to_disc(disc_to_cont(i)), i);
            // Both ends of the voxel's half-open interval.
            assert_eq!(cont_to_disc(i as f64), i);
            assert_eq!(cont_to_disc(i as f64 + 0.999_999), i);
        }
    }

    #[test]
    fn box_iterates_x_fastest() {
        let b = Box3i::new(IVec3::new(-1, 0, 2), IVec3::new(0, 1, 2));
        let v: Vec<IVec3> = b.iter().collect();
        assert_eq!(v.len() as u64, b.volume());
        assert_eq!(v[0], IVec3::new(-1, 0, 2));
        assert_eq!(v[1], IVec3::new(0, 0, 2));
        assert_eq!(v[2], IVec3::new(-1, 1, 2));
        assert!(Box3i::EMPTY.iter().next().is_none());
        assert_eq!(Box3i::EMPTY.union(&b), b);
        assert!(
            b.intersect(&Box3i::new(IVec3::splat(5), IVec3::splat(6)))
                .is_empty()
        );
    }
}
