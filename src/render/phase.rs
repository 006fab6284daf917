//! Phase functions: the angular distribution of scattered light, normalised over the sphere
//! (∫ p dω = 1, units 1/sr).
//!
//! All functions take `cos_theta`, the cosine of the angle between the direction the light travels
//! before scattering and the direction it travels after; `cos_theta = 1` is forward scattering.

use super::error::{RenderError, invalid};
use std::f64::consts::PI;

/// A phase function (rotationally invariant, reciprocal, normalised; units 1/sr).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PhaseFunction {
    /// Uniform scattering, `1/(4π)`.
    Isotropic,
    /// Henyey–Greenstein with mean cosine `g` ∈ (−1, 1).
    HenyeyGreenstein {
        /// Asymmetry (mean cosine); > 0 forward, < 0 backward.
        g: f64,
    },
    /// Mix `w·HG(g1) + (1−w)·HG(g2)`.
    DoubleHenyeyGreenstein {
        /// Asymmetry of the first lobe, in (−1, 1).
        g1: f64,
        /// Asymmetry of the second lobe, in (−1, 1).
        g2: f64,
        /// Weight of the first lobe, in [0, 1].
        weight: f64,
    },
    /// Schlick's approximation `(1−k²)/(4π(1−k·cosθ)²)` with `k` ∈ (−1, 1).
    Schlick {
        /// Asymmetry parameter; > 0 forward.
        k: f64,
    },
}

fn check_g(name: &'static str, g: f64) -> Result<(), RenderError> {
    if g.is_finite() && g.abs() < 1.0 { Ok(()) } else { Err(invalid(name, format!("{g} is not in (-1, 1)"))) }
}

impl PhaseFunction {
    /// Henyey–Greenstein, checking `g` ∈ (−1, 1).
    pub fn henyey_greenstein(g: f64) -> Result<Self, RenderError> {
        check_g("g", g)?;
        Ok(PhaseFunction::HenyeyGreenstein { g })
    }

    /// Double Henyey–Greenstein, checking `g1`, `g2` ∈ (−1, 1) and `weight` ∈ [0, 1].
    pub fn double_henyey_greenstein(g1: f64, g2: f64, weight: f64) -> Result<Self, RenderError> {
        check_g("g1", g1)?;
        check_g("g2", g2)?;
        if !(0.0..=1.0).contains(&weight) {
            return Err(invalid("weight", format!("{weight} is not in [0, 1]")));
        }
        Ok(PhaseFunction::DoubleHenyeyGreenstein { g1, g2, weight })
    }

    /// Schlick, checking `k` ∈ (−1, 1).
    pub fn schlick(k: f64) -> Result<Self, RenderError> {
        check_g("k", k)?;
        Ok(PhaseFunction::Schlick { k })
    }

    /// Check the parameters of a phase function built directly from the enum.
    pub fn validate(&self) -> Result<(), RenderError> {
        match *self {
            PhaseFunction::Isotropic => Ok(()),
            PhaseFunction::HenyeyGreenstein { g } => Self::henyey_greenstein(g).map(|_| ()),
            PhaseFunction::DoubleHenyeyGreenstein { g1, g2, weight } => {
                Self::double_henyey_greenstein(g1, g2, weight).map(|_| ())
            }
            PhaseFunction::Schlick { k } => Self::schlick(k).map(|_| ()),
        }
    }

    /// Phase function value (1/sr) for the cosine of the scattering angle (1 = forward).
    #[inline]
    pub fn eval(&self, cos_theta: f64) -> f64 {
        let c = cos_theta.clamp(-1.0, 1.0);
        match *self {
            PhaseFunction::Isotropic => 1.0 / (4.0 * PI),
            PhaseFunction::HenyeyGreenstein { g } => hg(g, c),
            PhaseFunction::DoubleHenyeyGreenstein { g1, g2, weight } => {
                weight * hg(g1, c) + (1.0 - weight) * hg(g2, c)
            }
            PhaseFunction::Schlick { k } => {
                let d = 1.0 - k * c;
                (1.0 - k * k) / (4.0 * PI * d * d)
            }
        }
    }
}

/// Henyey–Greenstein `(1−g²) / (4π (1 + g² − 2g·cosθ)^{3/2})`.
#[inline]
fn hg(g: f64, c: f64) -> f64 {
    let d = 1.0 + g * g - 2.0 * g * c;
    (1.0 - g * g) / (4.0 * PI * d * d.sqrt())
}

impl std::str::FromStr for PhaseFunction {
    type Err = String;
    /// Parse `iso`, `hg:G`, `dhg:G1,G2,W` or `schlick:K`; the error names the forms.
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, rest) = s.split_once(':').unwrap_or((s, ""));
        let nums = |n: usize| -> Result<Vec<f64>, String> {
            let v: Result<Vec<f64>, _> = rest.split(',').map(|t| t.trim().parse::<f64>()).collect();
            match v {
                Ok(v) if v.len() == n => Ok(v),
                _ => Err(format!("phase '{s}': expected {n} comma-separated number(s) after ':'")),
            }
        };
        let r = match name.trim() {
            "iso" | "isotropic" if rest.is_empty() => Ok(PhaseFunction::Isotropic),
            "hg" => PhaseFunction::henyey_greenstein(nums(1)?[0]),
            "dhg" => {
                let v = nums(3)?;
                PhaseFunction::double_henyey_greenstein(v[0], v[1], v[2])
            }
            "schlick" => PhaseFunction::schlick(nums(1)?[0]),
            _ => return Err(format!("phase '{s}': expected iso, hg:G, dhg:G1,G2,W or schlick:K")),
        };
        r.map_err(|e| format!("phase '{s}': {e}"))
    }
}

impl std::fmt::Display for PhaseFunction {
    /// The name `FromStr` reads back: `iso`, `hg:G`, `dhg:G1,G2,W`, `schlick:K`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            PhaseFunction::Isotropic => write!(f, "iso"),
            PhaseFunction::HenyeyGreenstein { g } => write!(f, "hg:{g}"),
            PhaseFunction::DoubleHenyeyGreenstein { g1, g2, weight } => write!(f, "dhg:{g1},{g2},{weight}"),
            PhaseFunction::Schlick { k } => write!(f, "schlick:{k}"),
        }
    }
}

impl<'de> serde::Deserialize<'de> for PhaseFunction {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}
