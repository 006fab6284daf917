//! Overrides of a scene, as the command line gives them: every field is optional, and applying a
//! patch replaces the scene's value wherever the patch has one (`docs/RENDER.md` lists the flags).

use super::SceneError;
use super::error::invalid;
use super::spec::{HoldoutSpec, LightShape, LightSpec, LightingKind, LightingSpec, ProjectionKind, RenderAs, SceneSpec, ShaderKind};
use crate::field::Interpolation;
use crate::render::{ExrCompression, Pass, PhaseFunction};
use std::path::PathBuf;
use glam::DVec3;

/// Values that override a [`SceneSpec`]'s (see [`ScenePatch::apply`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScenePatch {
    /// Image size in pixels.
    pub res: Option<[u32; 2]>,
    /// Camera position.
    pub translate: Option<DVec3>,
    /// Camera rotation in degrees about X, then Y, then Z.
    pub rotate: Option<DVec3>,
    /// Camera target.
    pub lookat: Option<DVec3>,
    /// Up vector for `lookat`.
    pub up: Option<DVec3>,
    /// Horizontal field of view in degrees (replaces focal/aperture).
    pub fov: Option<f64>,
    /// Focal length in mm (replaces fov).
    pub focal: Option<f64>,
    /// Horizontal aperture in mm (replaces fov).
    pub aperture: Option<f64>,
    /// Near clip depth.
    pub near: Option<f64>,
    /// Far clip depth.
    pub far: Option<f64>,
    /// Projection.
    pub projection: Option<ProjectionKind>,
    /// Orthographic frame width.
    pub frame: Option<f64>,
    /// Camera-ray step in world units (replaces the scene's step and step in voxels).
    pub step: Option<f64>,
    /// Camera-ray step in voxels (replaces the scene's step and step in voxels).
    pub step_voxels: Option<f64>,
    /// Shadow-ray step in world units.
    pub shadow_step: Option<f64>,
    /// Shadow-ray step in voxels.
    pub shadow_step_voxels: Option<f64>,
    /// Absorption of every volume.
    pub absorb: Option<DVec3>,
    /// Scattering of every volume.
    pub scatter: Option<DVec3>,
    /// Emission of every volume.
    pub emission: Option<DVec3>,
    /// Density multiplier of every volume.
    pub density_mult: Option<f64>,
    /// Phase function of every volume.
    pub phase: Option<PhaseFunction>,
    /// Interpolation of every volume.
    pub interp: Option<Interpolation>,
    /// Distant lights (direction, colour); with `point_lights`, they replace the scene's lights.
    pub lights: Vec<(DVec3, Option<DVec3>)>,
    /// Point lights (position, colour).
    pub point_lights: Vec<(DVec3, Option<DVec3>)>,
    /// Samples per axis.
    pub samples: Option<u32>,
    /// Lift the work, memory and thread limits (`--no-limits`; false leaves the scene's setting).
    pub no_limits: bool,
    /// Random seed.
    pub seed: Option<u64>,
    /// Cutoff transmittance.
    pub cutoff: Option<f64>,
    /// Roulette survival probability.
    pub roulette: Option<f64>,
    /// Lighting strategy of every light (drops every light's own lighting keys).
    pub lighting: Option<LightingKind>,
    /// Lighting resolution of every light.
    pub lighting_res: Option<f64>,
    /// Deep-shadow-map tolerance of every light.
    pub dsm_tolerance: Option<f64>,
    /// Render every level set as fog.
    pub as_fog: bool,
    /// Shader of every surface.
    pub shader: Option<ShaderKind>,
    /// Isovalue of every surface.
    pub isovalue: Option<f64>,
    /// Colour of every surface.
    pub color: Option<DVec3>,
    /// Crop window `[x0, y0, x1, y1]`.
    pub crop: Option<[u32; 4]>,
    /// Extra passes (replace the scene's when non-empty).
    pub passes: Vec<Pass>,
    /// Shutter `[open, close]` in frames.
    pub shutter: Option<[f64; 2]>,
    /// Centre the shutter on frame 0 (`[shutter] centered = true`).
    pub shutter_centered: bool,
    /// Frame rate, frames per second (`[shutter] fps`).
    pub fps: Option<f64>,
    /// Deep EXR output.
    pub deep: Option<PathBuf>,
    /// Deep merge tolerance.
    pub deep_tolerance: Option<f64>,
    /// EXR compression.
    pub compression: Option<ExrCompression>,
    /// Holdouts added to the scene's.
    pub holdouts: Vec<HoldoutSpec>,
    /// N for the N×N rays per pixel tracing geometric holdouts.
    pub holdout_samples: Option<u32>,
    /// Geometric holdouts block shadow rays too.
    pub holdout_shadows: Option<bool>,
    /// Alpha of the deep EXR.
    pub deep_alpha: Option<crate::render::DeepAlpha>,
}

fn over<T: Clone>(dst: &mut Option<T>, src: &Option<T>) {
    if let Some(v) = src {
        *dst = Some(v.clone());
    }
}

impl ScenePatch {
    /// Apply the overrides to `spec`. Material, interpolation and surface options apply to every
    /// volume; lights given here replace the scene's; `lighting` drops every light's own lighting
    /// keys (its resolution and tolerance belonged to its own strategy).
    pub fn apply(&self, spec: &mut SceneSpec) -> Result<(), SceneError> {
        let a = self;
        let c = &mut spec.camera;
        over(&mut c.projection, &a.projection);
        over(&mut c.translate, &a.translate);
        over(&mut c.rotate, &a.rotate);
        over(&mut c.lookat, &a.lookat);
        over(&mut c.up, &a.up);
        over(&mut c.near, &a.near);
        over(&mut c.far, &a.far);
        over(&mut c.frame, &a.frame);
        if a.fov.is_some() {
            (c.fov, c.focal, c.aperture) = (a.fov, None, None);
        }
        if a.focal.is_some() || a.aperture.is_some() {
            c.fov = None;
            over(&mut c.focal, &a.focal);
            over(&mut c.aperture, &a.aperture);
        }
        let r = &mut spec.render;
        over(&mut r.res, &a.res);
        if a.step.is_some() || a.step_voxels.is_some() {
            (r.step, r.step_voxels) = (a.step, a.step_voxels);
        }
        if a.shadow_step.is_some() || a.shadow_step_voxels.is_some() {
            (r.shadow_step, r.shadow_step_voxels) = (a.shadow_step, a.shadow_step_voxels);
        }
        over(&mut r.samples, &a.samples);
        if a.no_limits {
            r.no_limits = Some(true);
        }
        over(&mut r.seed, &a.seed);
        over(&mut r.cutoff, &a.cutoff);
        over(&mut r.roulette, &a.roulette);
        for v in &mut spec.volumes {
            let m = &mut v.material;
            over(&mut m.absorb, &a.absorb);
            over(&mut m.scatter, &a.scatter);
            over(&mut m.emission, &a.emission);
            over(&mut m.density_mult, &a.density_mult);
            over(&mut m.phase, &a.phase);
            over(&mut v.interpolation, &a.interp);
            if a.as_fog {
                v.render_as = Some(RenderAs::Fog);
            }
            over(&mut v.shader, &a.shader);
            over(&mut v.isovalue, &a.isovalue);
            over(&mut v.color, &a.color);
        }
        if !a.lights.is_empty() || !a.point_lights.is_empty() {
            let light = |shape, color| LightSpec { shape, color, lighting: LightingSpec::default() };
            spec.lights = a
                .lights
                .iter()
                .map(|&(direction, c)| light(LightShape::Distant { direction }, c))
                .chain(a.point_lights.iter().map(|&(position, c)| light(LightShape::Point { position }, c)))
                .collect();
        }
        let r = &mut spec.render;
        if a.lighting.is_some() {
            (r.lighting, r.lighting_res, r.dsm_tolerance) = (a.lighting, None, None);
        }
        over(&mut r.lighting_res, &a.lighting_res);
        over(&mut r.dsm_tolerance, &a.dsm_tolerance);
        for l in &mut spec.lights {
            let k = &mut l.lighting;
            if a.lighting.is_some() {
                *k = LightingSpec::default();
            }
            if a.lighting_res.is_some() {
                k.lighting_res = None;
            }
            if a.dsm_tolerance.is_some() {
                k.dsm_tolerance = None;
            }
        }
        over(&mut spec.film.crop, &a.crop);
        if !a.passes.is_empty() {
            spec.film.passes = a.passes.clone();
        }
        over(&mut spec.film.deep, &a.deep);
        over(&mut spec.film.deep_tolerance, &a.deep_tolerance);
        over(&mut spec.film.compression, &a.compression);
        over(&mut spec.film.holdout_samples, &a.holdout_samples);
        over(&mut spec.film.holdout_shadows, &a.holdout_shadows);
        over(&mut spec.film.deep_alpha, &a.deep_alpha);
        spec.holdouts.extend(a.holdouts.iter().cloned());
        if let Some([open, close]) = a.shutter {
            if !(open.is_finite() && close.is_finite() && close >= open) {
                return Err(invalid(format!("--shutter {open},{close}: need finite times with close ≥ open")));
            }
            (spec.shutter.open, spec.shutter.close) = (Some(open), Some(close));
        }
        if a.shutter_centered {
            spec.shutter.centered = Some(true);
        }
        if let Some(f) = a.fps {
            if !(f > 0.0 && f <= 1e9) {
                return Err(invalid(format!("--fps {f:?}: the frame rate must be positive and at most 1e9 frames per second (e.g. 24)")));
            }
            spec.shutter.fps = Some(f);
        }
        Ok(())
    }
}
