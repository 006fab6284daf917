//! The voxel value types a field can hold: `f32` (density, distance) and `Vec3` (velocity, colour).

use glam::Vec3;

/// A value stored in a voxel: plain data that can be blended and moved through the OpenVDB bridge.
pub trait Value: Copy + Send + Sync + PartialEq + std::fmt::Debug + Default + 'static {
    /// Number of `f32` components (1 for `f32`, 3 for `Vec3`).
    const COMPONENTS: usize;
    /// Linear blend `a + (b - a) * t`.
    fn lerp(a: Self, b: Self, t: f32) -> Self;
    /// `self * w`.
    fn scale(self, w: f32) -> Self;
    /// `self + other`.
    fn add(self, other: Self) -> Self;
    /// Component `c` as `f32`.
    fn component(self, c: usize) -> f32;
    /// Value from its components (`c.len() == COMPONENTS`).
    fn from_components(c: &[f32]) -> Self;
    /// Bit pattern equality (distinguishes `-0.0` from `0.0` and compares NaNs by bits).
    fn bits_eq(self, other: Self) -> bool {
        (0..Self::COMPONENTS).all(|c| self.component(c).to_bits() == other.component(c).to_bits())
    }
    /// Scalar used for value ranges: the value itself, or a vector's length.
    fn magnitude(self) -> f32;
}

impl Value for f32 {
    const COMPONENTS: usize = 1;
    #[inline]
    fn lerp(a: f32, b: f32, t: f32) -> f32 {
        a + (b - a) * t
    }
    #[inline]
    fn scale(self, w: f32) -> f32 {
        self * w
    }
    #[inline]
    fn add(self, o: f32) -> f32 {
        self + o
    }
    #[inline]
    fn component(self, _c: usize) -> f32 {
        self
    }
    #[inline]
    fn from_components(c: &[f32]) -> f32 {
        c[0]
    }
    #[inline]
    fn magnitude(self) -> f32 {
        self
    }
}

impl Value for Vec3 {
    const COMPONENTS: usize = 3;
    #[inline]
    fn lerp(a: Vec3, b: Vec3, t: f32) -> Vec3 {
        a + (b - a) * t
    }
    #[inline]
    fn scale(self, w: f32) -> Vec3 {
        self * w
    }
    #[inline]
    fn add(self, o: Vec3) -> Vec3 {
        self + o
    }
    #[inline]
    fn component(self, c: usize) -> f32 {
        self[c]
    }
    #[inline]
    fn from_components(c: &[f32]) -> Vec3 {
        Vec3::new(c[0], c[1], c[2])
    }
    #[inline]
    fn magnitude(self) -> f32 {
        self.length()
    }
}
