//! Gradient noise and fractal sums for volume modeling, deterministic from a seed and band-limited
//! to the voxel buffer they are evaluated into.
//!
//! * [`perlin`]: Perlin's improved gradient noise (2002: quintic fade, 12 edge gradients) over a
//!   seeded permutation; values in about `[-1, 1]`, zero at integer lattice points.
//! * [`Fractal::eval`]: fBm, `Σ_k gain^k · noise(p · frequency · lacunarity^k + offset_k)`, or
//!   turbulence (the same sum of `|noise|`), normalised so the sum of the weights is 1, then
//!   times `amplitude`.
//! * [`Fractal::eval_vec`]: three decorrelated fBm channels (vector noise for displacement).
//!
//! # Band limit
//! Octave `k` has frequency `f_k = frequency · lacunarity^k` cycles per noise-space unit. Sampled at
//! spacing `h` (the buffer's voxel size in noise-space units) the Nyquist frequency is `1/(2h)`;
//! an octave whose `f_k` passes `f_N/2` fades out smoothly (smoothstep in log2 frequency) and is
//! gone at `f_N`, so a coarse buffer gets fewer octaves and does not alias, and a fine one gets
//! them all. `h = 0` evaluates every octave. The weights are normalised over all octaves, so
//! fading one out lowers the detail, not the mean amplitude of the remaining ones.

use glam::DVec3;

/// Perlin's improved noise over a permutation of 256 entries made from a seed.
#[derive(Clone, Debug)]
pub struct Perlin {
    perm: [u8; 512],
}

/// SplitMix64 step, for the seeded shuffle.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lerp(t: f64, a: f64, b: f64) -> f64 {
    a + t * (b - a)
}

/// Dot product of the gradient selected by `hash` (one of the 12 cube edges, Perlin 2002) with
/// `(x, y, z)`.
#[inline]
fn grad(hash: u8, x: f64, y: f64, z: f64) -> f64 {
    let h = hash & 15;
    let u = if h < 8 { x } else { y };
    let v = if h < 4 {
        y
    } else if h == 12 || h == 14 {
        x
    } else {
        z
    };
    (if h & 1 == 0 { u } else { -u }) + (if h & 2 == 0 { v } else { -v })
}

impl Perlin {
    /// Noise whose permutation is a Fisher–Yates shuffle driven by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut p: [u8; 256] = std::array::from_fn(|i| i as u8);
        let mut s = seed ^ 0x6E6F_6973_6521;
        for i in (1..256).rev() {
            let j = (splitmix(&mut s) % (i as u64 + 1)) as usize;
            p.swap(i, j);
        }
        let mut perm = [0u8; 512];
        for i in 0..512 {
            perm[i] = p[i & 255];
        }
        Perlin { perm }
    }

    /// Noise value at `p` (noise-space units; period 256), in about `[-1, 1]`.
    #[inline]
    pub fn eval(&self, p: DVec3) -> f64 {
        // floor without a libm call (baseline x86-64 has no rounding instruction); exact for
        // |p| < 2^52, and noise coordinates are far below that.
        #[inline]
        fn floor(x: f64) -> f64 {
            let t = x as i64 as f64;
            if t > x { t - 1.0 } else { t }
        }
        let (fx, fy, fz) = (floor(p.x), floor(p.y), floor(p.z));
        let (x, y, z) = (p.x - fx, p.y - fy, p.z - fz);
        let (xi, yi, zi) = ((fx as i64 & 255) as usize, (fy as i64 & 255) as usize, (fz as i64 & 255) as usize);
        let (u, v, w) = (fade(x), fade(y), fade(z));
        let pm = &self.perm;
        let a = pm[xi] as usize + yi;
        let (aa, ab) = (pm[a] as usize + zi, pm[a + 1] as usize + zi);
        let b = pm[xi + 1] as usize + yi;
        let (ba, bb) = (pm[b] as usize + zi, pm[b + 1] as usize + zi);
        lerp(
            w,
            lerp(
                v,
                lerp(u, grad(pm[aa], x, y, z), grad(pm[ba], x - 1.0, y, z)),
                lerp(u, grad(pm[ab], x, y - 1.0, z), grad(pm[bb], x - 1.0, y - 1.0, z)),
            ),
            lerp(
                v,
                lerp(u, grad(pm[aa + 1], x, y, z - 1.0), grad(pm[ba + 1], x - 1.0, y, z - 1.0)),
                lerp(u, grad(pm[ab + 1], x, y - 1.0, z - 1.0), grad(pm[bb + 1], x - 1.0, y - 1.0, z - 1.0)),
            ),
        )
    }
}

/// Perlin noise of seed `seed` at `p` (a convenience; build a [`Perlin`] once in loops).
pub fn perlin(seed: u64, p: DVec3) -> f64 {
    Perlin::new(seed).eval(p)
}

/// Parameters of a fractal sum of noise octaves.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FractalParams {
    /// Number of octaves (≥ 1, ≤ 32).
    pub octaves: u32,
    /// Frequency of the first octave, cycles per noise-space unit (> 0).
    pub frequency: f64,
    /// Frequency ratio of successive octaves (> 1).
    pub lacunarity: f64,
    /// Weight ratio of successive octaves (in (0, 1]).
    pub gain: f64,
    /// Scale of the normalised sum (noise-space units when used as displacement), ≥ 0.
    pub amplitude: f64,
    /// Sum `|noise|` (turbulence) instead of `noise` (fBm).
    pub turbulence: bool,
    /// Seed of the permutation.
    pub seed: u64,
}

impl Default for FractalParams {
    /// 5 octaves from frequency 1, lacunarity 2, gain 0.5, amplitude 1, fBm, seed 0.
    fn default() -> Self {
        FractalParams { octaves: 5, frequency: 1.0, lacunarity: 2.0, gain: 0.5, amplitude: 1.0, turbulence: false, seed: 0 }
    }
}

impl FractalParams {
    /// Check every parameter's range; the error names the key and a value that works.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=32).contains(&self.octaves) {
            return Err(format!("noise octaves {}: must be 1 to 32", self.octaves));
        }
        if !(self.frequency > 0.0 && self.frequency.is_finite()) {
            return Err(format!("noise frequency {}: must be positive and finite (e.g. 1)", self.frequency));
        }
        if !(self.lacunarity > 1.0 && self.lacunarity.is_finite()) {
            return Err(format!("noise lacunarity {}: must be finite and > 1 (e.g. 2)", self.lacunarity));
        }
        if !(self.gain > 0.0 && self.gain <= 1.0) {
            return Err(format!("noise gain {}: must be in (0, 1] (e.g. 0.5)", self.gain));
        }
        if !(self.amplitude >= 0.0 && self.amplitude.is_finite()) {
            return Err(format!("noise amplitude {}: must be finite and ≥ 0", self.amplitude));
        }
        Ok(())
    }
}

/// A fractal sum of Perlin octaves (fBm or turbulence), ready to evaluate.
#[derive(Clone, Debug)]
pub struct Fractal {
    params: FractalParams,
    noise: Perlin,
    /// Normalised weight of each octave (sum 1).
    weights: Vec<f64>,
    /// Lattice offset of each octave and channel (decorrelates octaves and vector channels).
    offsets: Vec<[DVec3; 3]>,
}

/// Weight (0..1) of an octave of frequency `f` under the band limit of Nyquist frequency `f_n`:
/// 1 up to `f_n/2`, smoothstep in log2 f down to 0 at `f_n`.
#[inline]
pub fn band_weight(f: f64, f_n: f64) -> f64 {
    if !(f_n > 0.0) || f_n.is_infinite() {
        return 1.0;
    }
    let x = ((f_n / f).log2()).clamp(0.0, 1.0); // 0 at f = f_n, 1 at f = f_n / 2
    x * x * (3.0 - 2.0 * x)
}

impl Fractal {
    /// The fractal sum of `params` (validated).
    pub fn new(params: FractalParams) -> Result<Self, String> {
        params.validate()?;
        let mut w = Vec::with_capacity(params.octaves as usize);
        let mut a = 1.0;
        for _ in 0..params.octaves {
            w.push(a);
            a *= params.gain;
        }
        let sum: f64 = w.iter().sum();
        let weights = w.into_iter().map(|x| x / sum).collect();
        let mut s = params.seed ^ 0x000F_F5E7;
        let mut off = || (splitmix(&mut s) >> 11) as f64 / (1u64 << 53) as f64 * 256.0;
        let offsets = (0..params.octaves).map(|_| std::array::from_fn(|_| DVec3::new(off(), off(), off()))).collect();
        Ok(Fractal { params, noise: Perlin::new(params.seed), weights, offsets })
    }

    /// The parameters.
    pub fn params(&self) -> &FractalParams {
        &self.params
    }

    /// Largest absolute value `eval` can return: `amplitude` (bounds padding uses it).
    pub fn max_amplitude(&self) -> f64 {
        self.params.amplitude
    }

    #[inline]
    fn octave(&self, k: usize, ch: usize, p: DVec3, f: f64) -> f64 {
        let n = self.noise.eval(p * f + self.offsets[k][ch]);
        if self.params.turbulence { n.abs() } else { n }
    }

    /// The fractal sum at noise-space `ns_p`, band-limited for samples `spacing` noise-space units
    /// apart (0: every octave), times `amplitude`.
    #[inline]
    pub fn eval(&self, ns_p: DVec3, spacing: f64) -> f64 {
        self.eval_channel(0, ns_p, spacing)
    }

    fn eval_channel(&self, ch: usize, ns_p: DVec3, spacing: f64) -> f64 {
        let f_n = if spacing > 0.0 { 0.5 / spacing } else { f64::INFINITY };
        let mut f = self.params.frequency;
        let mut sum = 0.0;
        for k in 0..self.weights.len() {
            let b = band_weight(f, f_n);
            if b <= 0.0 {
                break;
            }
            sum += self.weights[k] * b * self.octave(k, ch, ns_p, f);
            f *= self.params.lacunarity;
        }
        sum * self.params.amplitude
    }

    /// Three decorrelated channels of the fractal sum (vector noise for displacement), each
    /// within `±amplitude`.
    pub fn eval_vec(&self, ns_p: DVec3, spacing: f64) -> DVec3 {
        DVec3::new(self.eval_channel(0, ns_p, spacing), self.eval_channel(1, ns_p, spacing), self.eval_channel(2, ns_p, spacing))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_zero_on_the_lattice_bounded_and_seeded() {
        let n = Perlin::new(7);
        for i in -5..5 {
            assert_eq!(n.eval(DVec3::new(i as f64, 3.0, -2.0)), 0.0);
        }
        let mut maxv = 0.0f64;
        let mut diff = 0;
        let m = Perlin::new(8);
        for k in 0..20000 {
            let p = DVec3::new(k as f64 * 0.1371, k as f64 * 0.0913 - 40.0, (k % 97) as f64 * 0.77);
            let v = n.eval(p);
            maxv = maxv.max(v.abs());
            if (v - m.eval(p)).abs() > 1e-3 {
                diff += 1;
            }
            assert_eq!(v, Perlin::new(7).eval(p), "deterministic");
        }
        assert!(maxv <= 1.1 && maxv > 0.5, "max |noise| {maxv}");
        assert!(diff > 15000, "seeds decorrelate ({diff})");
    }

    #[test]
    fn fractal_amplitude_bound_and_band_limit() {
        let f = Fractal::new(FractalParams { octaves: 8, amplitude: 0.4, ..FractalParams::default() }).unwrap();
        for k in 0..5000 {
            let p = DVec3::new(k as f64 * 0.0711, (k % 13) as f64 * 0.31, k as f64 * -0.017);
            assert!(f.eval(p, 0.0).abs() <= 0.4 * 1.1, "bounded by the amplitude");
        }
        // Spacing 1/8: Nyquist 4 cycles/unit; octaves 1, 2 full, 4 gone, so 3+ octaves vanish.
        assert_eq!(band_weight(2.0, 4.0), 1.0);
        assert_eq!(band_weight(4.0, 4.0), 0.0);
        let coarse = Fractal::new(FractalParams { octaves: 2, amplitude: 0.4, ..FractalParams::default() }).unwrap();
        // With 8 octaves band-limited at f_N = 4, the sum equals the first two octaves weighted by
        // the 8-octave normalisation.
        let p = DVec3::new(0.3, 1.7, -2.2);
        let w8: f64 = (0..8).map(|k| 0.5f64.powi(k)).sum();
        let w2: f64 = 1.5;
        assert!((f.eval(p, 0.125) - coarse.eval(p, 0.0) * w2 / w8).abs() < 1e-12);
        assert!(FractalParams { gain: 0.0, ..FractalParams::default() }.validate().is_err());
        assert!(FractalParams { octaves: 0, ..FractalParams::default() }.validate().is_err());
        assert!(FractalParams { frequency: f64::NAN, ..FractalParams::default() }.validate().is_err());
    }
}
