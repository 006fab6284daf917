//! Lighting strategies: how the shadow transmittance toward each light is found at a shading point.
//!
//! * [`LightingStrategy::BruteForce`]: a shadow raymarch per camera-ray sample (the reference; see
//!   [`crate::render::integrate`]).
//! * [`LightingStrategy::Voxelized`]: per light, the brute-force transmittance sampled once at the
//!   centres of a sparse RGB buffer aligned with each volume's grid ([`VoxelLighting`]), looked up
//!   trilinearly.
//! * [`LightingStrategy::DeepShadowMap`]: per light, a shadow camera whose pixels store the
//!   transmittance along their ray as a compressed piecewise-linear function of depth
//!   ([`DeepShadowMap`]), looked up with bilinear filtering.
//!
//! The precomputed structures are built inside the render call (see
//! [`crate::render::render_with_stats`]), so a timed render includes them; their heap size and build
//! time are reported as [`LightingStats`]. Precomputed strategies only change the shadow
//! transmittance; the light's unshadowed irradiance and the phase function are evaluated exactly at
//! every sample.
//!
//! Motion blur: both precomputed structures are built once, at the shutter's centre (voxelized
//! buffers aligned with each volume's pose at that time, shadow-map rays at that time), and looked
//! up at the shading point's world position whatever its time; brute force marches each shadow
//! ray at its camera ray's time. The error this costs against brute force is measured in
//! `tests/motion.rs` and docs/BENCHMARKS.md.

pub mod dsm;
pub mod voxelized;

pub use dsm::DeepShadowMap;
pub use voxelized::VoxelLighting;

use super::error::{RenderError, invalid};
use super::integrate::Integrator;
use glam::DVec3;
use std::time::Instant;

/// How the shadow transmittance toward one light is computed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum LightingStrategy {
    /// A shadow raymarch per sample (exact up to the shadow step; the reference).
    #[default]
    BruteForce,
    /// Transmittance voxelized into a sparse buffer around each volume's density, trilinear lookup.
    Voxelized {
        /// Buffer voxel edge as a multiple of the density grid's voxel edge (1 = same resolution,
        /// 0.5 = twice as fine).
        scale: f64,
    },
    /// Deep shadow map: per-pixel piecewise-linear transmittance functions seen from the light.
    DeepShadowMap {
        /// Map edge in pixels (square map; a cube map of six such faces for a point light inside the
        /// media's bounds).
        resolution: u32,
        /// Largest absolute transmittance error of the compressed functions, per channel.
        tolerance: f64,
    },
}

/// Largest deep-shadow-map edge accepted, pixels.
pub const MAX_DSM_RESOLUTION: u32 = 16384;

impl LightingStrategy {
    /// Check the parameters' ranges.
    pub fn validate(&self) -> Result<(), RenderError> {
        match *self {
            LightingStrategy::BruteForce => Ok(()),
            LightingStrategy::Voxelized { scale } => {
                if scale > 0.0 && scale.is_finite() {
                    Ok(())
                } else {
                    Err(invalid("lighting scale", format!("{scale} must be positive and finite")))
                }
            }
            LightingStrategy::DeepShadowMap { resolution, tolerance } => {
                if !(1..=MAX_DSM_RESOLUTION).contains(&resolution) {
                    return Err(invalid(
                        "deep shadow map resolution",
                        format!("{resolution} is not in [1, {MAX_DSM_RESOLUTION}]"),
                    ));
                }
                if !(0.0..1.0).contains(&tolerance) {
                    return Err(invalid("deep shadow map tolerance", format!("{tolerance} is not in [0, 1)")));
                }
                Ok(())
            }
        }
    }

    /// Short human-readable description, e.g. `voxel scale 0.5` or `dsm 512² tol 0.002`.
    pub fn describe(&self) -> String {
        match *self {
            LightingStrategy::BruteForce => "brute".into(),
            LightingStrategy::Voxelized { scale } => format!("voxel scale {scale}"),
            LightingStrategy::DeepShadowMap { resolution, tolerance } => format!("dsm {resolution}² tol {tolerance}"),
        }
    }
}

/// What precomputing the lighting of one light cost.
#[derive(Clone, Debug, PartialEq)]
pub struct LightingStats {
    /// Index of the light in `Scene::lights`.
    pub light: usize,
    /// The strategy, as [`LightingStrategy::describe`] prints it (with the deep shadow map's
    /// projection, e.g. `dsm 512² tol 0.002 ortho`).
    pub strategy: String,
    /// Heap bytes of the precomputed structure.
    pub bytes: usize,
    /// Wall time spent building it, seconds.
    pub build_seconds: f64,
}

/// Statistics of one render besides the image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RenderStats {
    /// One entry per light whose lighting was precomputed (brute-force lights have none).
    pub lighting: Vec<LightingStats>,
}

/// A precomputed lighting structure for one light.
pub(crate) enum LightCache {
    Voxel(VoxelLighting),
    Dsm(DeepShadowMap),
}

/// Per-thread reader of one light's cache (`Brute` when the light has none).
pub(crate) enum CacheReader<'a> {
    Brute,
    Voxel(voxelized::VoxelReader<'a>),
    Dsm(&'a DeepShadowMap),
}

impl<'a> CacheReader<'a> {
    /// Reader of an optional cache.
    pub(crate) fn new(cache: Option<&'a LightCache>) -> Self {
        match cache {
            None => CacheReader::Brute,
            Some(LightCache::Voxel(v)) => CacheReader::Voxel(v.reader()),
            Some(LightCache::Dsm(d)) => CacheReader::Dsm(d),
        }
    }

    /// Precomputed transmittance toward the light at world-space `ws_p`, where the media listed in
    /// `scat` (`(σs, medium index)`) scatter; `None` means "march a shadow ray" (brute force, or no
    /// buffer covers the point).
    #[inline]
    pub(crate) fn transmittance(&mut self, ws_p: DVec3, scat: &[(DVec3, usize)]) -> Option<DVec3> {
        match self {
            CacheReader::Brute => None,
            CacheReader::Voxel(r) => r.transmittance(ws_p, scat.iter().map(|s| s.1)),
            CacheReader::Dsm(d) => Some(d.transmittance(ws_p)),
        }
    }
}

/// Build the caches of every light whose strategy is not brute force, in light order.
pub(crate) fn build_all(integ: &Integrator<'_>) -> Result<(Vec<Option<LightCache>>, Vec<LightingStats>), RenderError> {
    let scene = integ.scene();
    let mut caches = Vec::with_capacity(scene.lights.len());
    let mut stats = Vec::new();
    for li in 0..scene.lights.len() {
        let strategy = scene.lighting.get(li).copied().unwrap_or_default();
        let t0 = Instant::now();
        let (cache, desc, bytes) = match strategy {
            LightingStrategy::BruteForce => {
                caches.push(None);
                continue;
            }
            LightingStrategy::Voxelized { scale } => {
                let v = VoxelLighting::build(integ, li, scale)?;
                let b = v.bytes();
                (LightCache::Voxel(v), strategy.describe(), b)
            }
            LightingStrategy::DeepShadowMap { resolution, tolerance } => {
                let d = DeepShadowMap::build_observed(scene, integ.settings(), li, resolution, tolerance, integ.progress())?;
                let b = d.bytes();
                let desc = format!("{} {}", strategy.describe(), d.projection_name());
                (LightCache::Dsm(d), desc, b)
            }
        };
        stats.push(LightingStats { light: li, strategy: desc, bytes, build_seconds: t0.elapsed().as_secs_f64() });
        caches.push(Some(cache));
    }
    Ok((caches, stats))
}

/// Unit direction toward `light` from world-space `ws_p` and the distance to it (infinite for a
/// distant light), ignoring any spot cone; `None` at a point light's own position.
#[inline]
pub(crate) fn toward_light(light: &super::Light, ws_p: DVec3) -> Option<(DVec3, f64)> {
    use super::Light;
    match *light {
        Light::Distant { direction, .. } => Some((direction, f64::INFINITY)),
        Light::Point { position, .. } | Light::Spot { position, .. } => {
            let d = position - ws_p;
            let r = d.length();
            if r > 0.0 { Some((d / r, r)) } else { None }
        }
    }
}
