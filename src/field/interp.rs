//! Interpolation of voxel data at continuous voxel-space points.
//!
//! Voxel `i` holds the value at its centre `i + 0.5`, so a sample at `vs_p` blends the voxels around
//! `vs_p - 0.5`. What a read outside the data window returns is chosen with `Outside`:
//! * `Background`: the field's background (sparse) or outside value (dense), so a volume fades to it
//!   over the last half voxel;
//! * `Clamp`: the nearest voxel inside the data window, so edge values extend outward.
//!
//! # Monotonic cubic
//!
//! `Interpolation::MonotonicCubic` is the tensor product of a 1-D monotone cubic Hermite
//! interpolant over the 4×4×4 voxels around the point, applied along x (16 rows), then y (4), then
//! z (1). In 1-D, between samples `f1` (at `t = 0`) and `f2` (at `t = 1`) with neighbours `f0`, `f3`,
//! the slope at each node is chosen from that node's own one-sided differences `dl`, `dr`
//! (Hyman's limiter): `m = 0` when `dl·dr ≤ 0` (a local extremum or plateau), otherwise the central
//! difference `(dl + dr)/2` with its magnitude capped at `3·min(|dl|, |dr|)`.
//!
//! * **Linear data is reproduced exactly:** then `dl = dr = δ`, so `m = δ` is not limited and the
//!   Hermite cubic collapses to `f1 + t·δ`.
//! * **Local range:** with `δ = f2 − f1 ≠ 0` write `α = m1/δ`, `β = m2/δ`; the limiter guarantees
//!   `α, β ∈ [0, 3]` (same sign as `δ`, at most 3·|δ|). The cubic is `f1 + δ·q(t)` with
//!   `q'(t) = α(1−t)² + 2(3−α−β)t(1−t) + βt²`. For fixed `t` this is linear in `(α, β)`, so its
//!   minimum over the square `[0,3]²` is at a corner: `6t(1−t)`, `3(1−t)²`, `3t²` or `3(1−2t)²`, all
//!   ≥ 0. Hence `q` increases from 0 to 1 and the result lies in `[min(f1,f2), max(f1,f2)]`
//!   (with `δ = 0` both slopes are 0 and the result is `f1`). The code also clamps to that interval,
//!   so it holds under f32 rounding too. In 3-D each x-pass value lies in the range of its row's
//!   two middle voxels, each y-pass value in the range of its two middle x-pass values, and the
//!   z-pass result in the range of its two middle y-pass values: **the result lies within
//!   `[min, max]` of the 8 voxels nearest the point** (the same 8 trilinear blends, as read through
//!   the `Outside` policy), so it is never
//!   negative for non-negative data and is exactly 0 where those 8 are 0.
//! * **C1:** a node's slope depends only on the node and its two neighbours, so both segments
//!   meeting at a node use the same value and slope there; the 1-D interpolant is C1 everywhere.
//!   In 3-D the passes are smooth functions of their inputs except where the limiter switches, so
//!   the result is C1 wherever the data is smooth enough that no limiter acts (there it is the
//!   Catmull-Rom tricubic).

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
    /// Monotone cubic Hermite over the 4×4×4 voxels around the point: exact on linear data,
    /// never outside the range of the 8 nearest voxels (see the module doc).
    MonotonicCubic,
}

impl std::str::FromStr for Interpolation {
    type Err = String;
    /// Parse `nearest`, `trilinear` or `cubic`; the error names the choices.
    fn from_str(s: &str) -> Result<Self, String> {
        Interpolation::from_name(s.trim()).ok_or_else(|| format!("interpolation '{s}': expected nearest, trilinear or cubic"))
    }
}

impl<'de> serde::Deserialize<'de> for Interpolation {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}

impl Interpolation {
    /// Interpolation from its scene/CLI name: `nearest`, `trilinear` or `cubic`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "nearest" => Some(Interpolation::Nearest),
            "trilinear" => Some(Interpolation::Trilinear),
            "cubic" => Some(Interpolation::MonotonicCubic),
            _ => None,
        }
    }
    /// The scene/CLI name (`nearest`, `trilinear`, `cubic`).
    pub fn name(self) -> &'static str {
        match self {
            Interpolation::Nearest => "nearest",
            Interpolation::Trilinear => "trilinear",
            Interpolation::MonotonicCubic => "cubic",
        }
    }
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

/// `x.floor()`, bit for bit (sign of zero included), without the library call that `floor` is on
/// the baseline x86-64 target (no SSE4.1 rounding instruction): for |x| < 2³¹ the cast truncates
/// toward zero and one is taken off below zero; anything else (huge, ±∞, NaN) goes to `floor`.
#[inline(always)]
pub fn fast_floor(x: f64) -> f64 {
    if x.abs() < 2_147_483_648.0 {
        let i = x as i32 as f64;
        let f = if i > x { i - 1.0 } else { i };
        f.copysign(x)
    } else {
        x.floor()
    }
}

/// `floor(x)` as an integer without the library call `floor` is on the baseline x86-64 target;
/// exact for `|x| < 2³¹` (callers keep their coordinates within it; NaN gives 0).
#[inline(always)]
pub fn ifloor(x: f64) -> i32 {
    let i = x as i32;
    i - ((i as f64) > x) as i32
}

/// `ceil(x)` as an integer, like [`ifloor`].
#[inline(always)]
pub fn iceil(x: f64) -> i32 {
    let i = x as i32;
    i + ((i as f64) < x) as i32
}

/// Split a continuous voxel-space point into the lower corner voxel and the blend weights.
#[inline]
pub fn trilinear_corner(vs_p: DVec3) -> (IVec3, glam::Vec3) {
    let p = vs_p - DVec3::splat(0.5);
    let f = DVec3::new(fast_floor(p.x), fast_floor(p.y), fast_floor(p.z));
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

/// `min` and `max` as plain selects (single SSE instructions; `f32::min` adds NaN handling that
/// keeps the lane loops from vectorising). With a NaN operand they return `b`.
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}
#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// Slope at a node from its one-sided differences `dl`, `dr` (Hyman's monotone limiter).
#[inline(always)]
fn node_slope(dl: f32, dr: f32) -> f32 {
    // Computed unconditionally and selected, so that lanes vectorise without branches.
    let lim = 3.0 * fmin(dl.abs(), dr.abs());
    let m = fmin(fmax(0.5 * (dl + dr), -lim), lim);
    if dl * dr > 0.0 { m } else { 0.0 }
}

/// 1-D monotone cubic between `f[1]` (t = 0) and `f[2]` (t = 1), `f[0]` and `f[3]` the outer samples;
/// the result lies in `[min(f1, f2), max(f1, f2)]`.
#[inline(always)]
pub fn monotonic_cubic_1d(f: [f32; 4], t: f32) -> f32 {
    let (d0, d1, d2) = (f[1] - f[0], f[2] - f[1], f[3] - f[2]);
    let m1 = node_slope(d0, d1);
    let m2 = node_slope(d1, d2);
    let a2 = 3.0 * d1 - 2.0 * m1 - m2;
    let a3 = m1 + m2 - 2.0 * d1;
    let v = f[1] + t * (m1 + t * (a2 + t * a3));
    fmin(fmax(v, fmin(f[1], f[2])), fmax(f[1], f[2]))
}

/// `monotonic_cubic_1d` on `N` independent lanes (`f[k][lane]` is sample `k`); a straight loop the
/// compiler vectorises.
#[inline(always)]
fn cubic_lanes<const N: usize>(f: &[[f32; N]; 4], t: f32) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (l, o) in out.iter_mut().enumerate() {
        *o = monotonic_cubic_1d([f[0][l], f[1][l], f[2][l], f[3][l]], t);
    }
    out
}

/// Monotonic cubic of one component: `c[x][y + 4z]` over the 4×4×4 support.
#[inline(always)]
fn blend64_f32(c: &[[f32; 16]; 4], t: glam::Vec3) -> f32 {
    // x pass: 16 rows at once.
    let yz = cubic_lanes(c, t.x);
    // y pass: 4 z-levels at once (`g[y][z]`).
    let mut g = [[0.0f32; 4]; 4];
    for (y, gy) in g.iter_mut().enumerate() {
        for (z, v) in gy.iter_mut().enumerate() {
            *v = yz[y + 4 * z];
        }
    }
    let z = cubic_lanes(&g, t.y);
    monotonic_cubic_1d(z, t.z)
}

/// Monotonic cubic of the 4×4×4 support values `c[x][y + 4z]` (x-major: `c[1][5]` is the lower of
/// the point's 8 nearest voxels) at fractional position `t` in `[0, 1]³`: x pass, then y, then z,
/// per component.
#[inline]
pub fn blend64<T: Value>(c: &[[T; 16]; 4], t: glam::Vec3) -> T {
    if T::COMPONENTS == 1 {
        let s: [[f32; 16]; 4] = std::array::from_fn(|x| std::array::from_fn(|r| c[x][r].component(0)));
        return T::from_components(&[blend64_f32(&s, t)]);
    }
    let mut out = [0.0f32; 4];
    for (k, o) in out.iter_mut().enumerate().take(T::COMPONENTS.min(4)) {
        let s: [[f32; 16]; 4] = std::array::from_fn(|x| std::array::from_fn(|r| c[x][r].component(k)));
        *o = blend64_f32(&s, t);
    }
    T::from_components(&out[..T::COMPONENTS])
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
        Interpolation::MonotonicCubic => {
            let (i, t) = trilinear_corner(vs_p);
            let base = i - IVec3::ONE;
            let mut c = [[T::default(); 16]; 4];
            for z in 0..4 {
                for y in 0..4 {
                    for (x, cx) in c.iter_mut().enumerate() {
                        cx[y + 4 * z] = r.read(base + IVec3::new(x as i32, y as i32, z as i32));
                    }
                }
            }
            blend64(&c, t)
        }
    }
}
