//! The settings a tradeoff sweep renders: the converged reference, the scene's own settings (the
//! baseline) and one-knob-at-a-time variations of the baseline.

use crate::field::Interpolation;
use crate::scene::{LightingKind, LightingSpec, SceneSpec};

/// One render configuration of a sweep: a knob, its value, and the scene it gives.
#[derive(Clone, Debug)]
pub struct Setting {
    /// Knob varied from the baseline (`baseline` for the scene's own settings).
    pub knob: &'static str,
    /// Human-readable value of the knob, e.g. `2 vox` or `dsm 512 tol 0.002`.
    pub value: String,
    /// The scene with this setting applied.
    pub spec: SceneSpec,
}

/// Settings of the converged reference render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSettings {
    /// Camera-ray step, voxels of the finest volume.
    pub step_voxels: f64,
    /// Shadow-ray step, voxels of the finest volume.
    pub shadow_step_voxels: f64,
    /// N for N×N samples per pixel.
    pub samples: u32,
    /// Early-termination transmittance.
    pub cutoff: f64,
}

impl ReferenceSettings {
    /// The full sweep's reference: ¼-voxel steps, ½-voxel shadow steps, 6×6 samples, cutoff 1e-6.
    pub const FULL: ReferenceSettings = ReferenceSettings { step_voxels: 0.25, shadow_step_voxels: 0.5, samples: 6, cutoff: 1e-6 };
    /// The quick sweep's reference: ¼-voxel steps, ½-voxel shadow steps, 4×4 samples, cutoff 1e-6.
    pub const QUICK: ReferenceSettings = ReferenceSettings { step_voxels: 0.25, shadow_step_voxels: 0.5, samples: 4, cutoff: 1e-6 };

    /// `base` with the reference's steps, samples and cutoff, brute-force lighting and no roulette.
    pub fn apply(&self, base: &SceneSpec) -> SceneSpec {
        let mut s = base.clone();
        let r = &mut s.render;
        (r.step, r.step_voxels) = (None, Some(self.step_voxels));
        (r.shadow_step, r.shadow_step_voxels) = (None, Some(self.shadow_step_voxels));
        r.samples = Some(self.samples);
        r.cutoff = Some(self.cutoff);
        r.roulette = None;
        set_lighting(&mut s, LightingKind::Brute, None, None);
        s
    }
}

/// Format a number compactly for labels (`0.25`, `2`, `1e-3`).
pub fn fmt_num(x: f64) -> String {
    if x != 0.0 && (x.abs() < 1e-2 || x.abs() >= 1e5) { format!("{x:e}") } else { format!("{x}") }
}

/// Give every light the lighting strategy `kind` with `res` and `tol` (the lights' own keys cleared).
fn set_lighting(s: &mut SceneSpec, kind: LightingKind, res: Option<f64>, tol: Option<f64>) {
    (s.render.lighting, s.render.lighting_res, s.render.dsm_tolerance) = (Some(kind), res, tol);
    for l in &mut s.lights {
        l.lighting = LightingSpec::default();
    }
}

fn with(base: &SceneSpec, knob: &'static str, value: String, f: impl FnOnce(&mut SceneSpec)) -> Setting {
    let mut spec = base.clone();
    f(&mut spec);
    Setting { knob, value, spec }
}

/// The sweep: the baseline first, then each knob's values, skipping a value that leaves the scene
/// unchanged (the baseline's own).
///
/// Knobs: primary step and shadow step (voxels of the finest volume), lighting strategy with its
/// resolution (voxelized lighting scale; deep-shadow-map size and tolerance), interpolation of every
/// volume (nearest, trilinear, monotonic cubic), pixel samples (N×N) and the early-termination
/// cutoff. Interpolation is a model choice rather than a convergence knob: its rows measure the
/// distance from the reference's interpolation (the scene's own). Scenes with modeled volumes
/// also sweep the modeling knobs ([`model_settings`]): buffer voxel size, noise octaves and the
/// splat filter; frustum buffers their XY multiplier, Z slices and padding ([`frustum_settings`]).
pub fn settings(base: &SceneSpec, quick: bool) -> Vec<Setting> {
    let base = &with_defaults(base);
    let mut out = vec![with(base, "baseline", "scene settings".into(), |_| {})];
    let mut push = |s: Setting| {
        if !same_scene(&s.spec, base) {
            out.push(s);
        }
    };
    let steps: &[f64] = if quick { &[0.5, 2.0, 4.0] } else { &[0.25, 0.5, 1.0, 2.0, 4.0, 8.0] };
    for &v in steps {
        push(with(base, "step", format!("{} vox", fmt_num(v)), |s| {
            (s.render.step, s.render.step_voxels) = (None, Some(v));
        }));
    }
    let shadow: &[f64] = if quick { &[1.0, 4.0, 8.0] } else { &[0.5, 1.0, 2.0, 4.0, 8.0, 16.0] };
    for &v in shadow {
        push(with(base, "shadow_step", format!("{} vox", fmt_num(v)), |s| {
            (s.render.shadow_step, s.render.shadow_step_voxels) = (None, Some(v));
        }));
    }
    use LightingKind::{Brute, Dsm, Voxel};
    let lighting: &[(LightingKind, f64, Option<f64>)] = if quick {
        &[(Brute, 0.0, None), (Voxel, 2.0, None), (Voxel, 1.0, None), (Dsm, 256.0, Some(0.002)), (Dsm, 512.0, Some(0.002))]
    } else {
        &[
            (Brute, 0.0, None),
            (Voxel, 4.0, None),
            (Voxel, 2.0, None),
            (Voxel, 1.0, None),
            (Voxel, 0.5, None),
            (Dsm, 128.0, Some(0.002)),
            (Dsm, 256.0, Some(0.002)),
            (Dsm, 512.0, Some(0.002)),
            (Dsm, 1024.0, Some(0.002)),
            (Dsm, 512.0, Some(0.02)),
            (Dsm, 512.0, Some(0.005)),
        ]
    };
    // Brute force only when the scene itself uses something else (its lights may override the
    // [render] strategy, so this is decided on the effective strategies, not the text).
    let base_is_brute = base.render.lighting.unwrap_or(Brute) == Brute
        && base.lights.iter().all(|l| l.lighting.lighting.is_none_or(|k| k == Brute));
    for &(kind, res, tol) in lighting {
        let (value, res) = match kind {
            Brute => ("brute".to_string(), None),
            Voxel => (format!("voxel {}", fmt_num(res)), Some(res)),
            Dsm => (format!("dsm {res} tol {}", fmt_num(tol.unwrap_or(0.0))), Some(res)),
        };
        if kind == Brute && base_is_brute {
            continue;
        }
        push(with(base, "lighting", value, |s| set_lighting(s, kind, res, tol)));
    }
    for interp in [Interpolation::Nearest, Interpolation::Trilinear, Interpolation::MonotonicCubic] {
        push(with(base, "interpolation", interp.name().to_string(), |s| {
            for v in &mut s.volumes {
                v.interpolation = Some(interp);
            }
        }));
    }
    let samples: &[u32] = if quick { &[1, 3] } else { &[1, 2, 3, 4] };
    for &n in samples {
        push(with(base, "samples", format!("{n}x{n}"), |s| s.render.samples = Some(n)));
    }
    let cutoffs: &[f64] = if quick { &[1e-1, 1e-2] } else { &[2e-1, 1e-1, 3e-2, 1e-2, 1e-3] };
    for &c in cutoffs {
        push(with(base, "cutoff", fmt_num(c), |s| {
            s.render.cutoff = Some(c);
            s.render.roulette = None;
        }));
    }
    for s in model_settings(base, quick) {
        push(s);
    }
    for s in frustum_settings(base, quick) {
        push(s);
    }
    out
}

/// The frustum-buffer knobs of a scene with a `[volume.model.frustum]`: XY multiplier (×½, ×2),
/// Z slices (÷4, ÷2, ×2) and frame padding (none, half, double; a 5 % default when none is set).
/// Steps stay as the scene gives them (in voxels of the finest voxel, the buffer's near voxels,
/// unless the scene fixes world lengths). Empty for scenes without one.
pub fn frustum_settings(base: &SceneSpec, quick: bool) -> Vec<Setting> {
    let has = |s: &SceneSpec| s.volumes.iter().any(|v| v.model.as_ref().is_some_and(|m| m.frustum.is_some()));
    if !has(base) {
        return Vec::new();
    }
    let each = |s: &mut SceneSpec, f: &dyn Fn(&mut crate::model::FrustumSpec)| {
        for fr in s.volumes.iter_mut().filter_map(|v| v.model.as_mut()?.frustum.as_mut()) {
            f(fr);
        }
    };
    let mut out = Vec::new();
    let xy: &[f64] = if quick { &[0.5] } else { &[0.5, 2.0] };
    for &k in xy {
        out.push(with(base, "frustum xy", format!("×{}", fmt_num(k)), |s| each(s, &|f| f.xy_multiplier = Some(f.xy_multiplier.unwrap_or(1.0) * k))));
    }
    let z: &[f64] = if quick { &[0.5] } else { &[0.25, 0.5, 2.0] };
    for &k in z {
        out.push(with(base, "frustum z slices", format!("×{}", fmt_num(k)), |s| {
            each(s, &|f| f.z_slices = Some(((f.z_slices.unwrap_or(256) as f64 * k).round() as i64).max(1)))
        }));
    }
    let pads: &[f64] = if quick { &[0.0] } else { &[0.0, 0.5, 2.0] };
    for &k in pads {
        out.push(with(base, "frustum padding", format!("×{}", fmt_num(k)), |s| {
            each(s, &|f| {
                match (f.padding_pixels, f.padding_percent) {
                    (Some(p), _) => f.padding_pixels = Some(p * k),
                    (None, p) => f.padding_percent = Some(p.unwrap_or(5.0) * k),
                }
            })
        }));
    }
    out
}

/// The modeling knobs of a scene whose volumes are all modeled with a `voxel_size`: the buffer's
/// voxel size (×2, ×1.5, ×0.75; the render steps stay at the baseline's world lengths, so the
/// rows show what the buffer alone costs and buys), noise octaves (one and two fewer), and the
/// splat filter (nearest instead of trilinear). Empty for other scenes.
pub fn model_settings(base: &SceneSpec, quick: bool) -> Vec<Setting> {
    let voxels: Vec<f64> = base.volumes.iter().filter_map(|v| v.model.as_ref()?.voxel_size).collect();
    if voxels.is_empty() || voxels.len() != base.volumes.len() {
        return Vec::new();
    }
    let finest = voxels.iter().copied().fold(f64::INFINITY, f64::min);
    // The baseline's steps in world units (the defaults are 1 and 3 voxels of the finest volume).
    let mut fixed = base.clone();
    let r = &mut fixed.render;
    if r.step.is_none() {
        (r.step, r.step_voxels) = (Some(r.step_voxels.unwrap_or(1.0) * finest), None);
    }
    if r.shadow_step.is_none() {
        (r.shadow_step, r.shadow_step_voxels) = (Some(r.shadow_step_voxels.unwrap_or(3.0) * finest), None);
    }
    let mut out = Vec::new();
    let factors: &[f64] = if quick { &[2.0] } else { &[2.0, 1.5, 0.75] };
    for &f in factors {
        out.push(with(&fixed, "model voxel", format!("×{}", fmt_num(f)), |s| {
            for m in s.volumes.iter_mut().filter_map(|v| v.model.as_mut()) {
                m.voxel_size = m.voxel_size.map(|h| h * f);
            }
        }));
    }
    let has_noise = base.volumes.iter().flat_map(|v| v.model.iter().flat_map(|m| m.primitives.iter())).any(|p| !p.clone().noises_mut().is_empty());
    if has_noise {
        for fewer in [1u32, 2] {
            out.push(with(base, "noise octaves", format!("−{fewer}"), |s| {
                for p in s.volumes.iter_mut().filter_map(|v| v.model.as_mut()).flat_map(|m| m.primitives.iter_mut()) {
                    for n in p.noises_mut() {
                        n.octaves = n.octaves.saturating_sub(fewer).max(1);
                    }
                }
            }));
        }
    }
    let mut has_points = false;
    let nearest = with(base, "splat filter", "nearest".into(), |s| {
        for p in s.volumes.iter_mut().filter_map(|v| v.model.as_mut()).flat_map(|m| m.primitives.iter_mut()) {
            if let Some(f) = p.filter_mut() {
                *f = Some("nearest".into());
                has_points = true;
            }
        }
    });
    if has_points {
        out.push(nearest);
    }
    out
}

/// `base` with the defaults of the knobs the sweep sets written out (1-voxel step, 1×1 samples,
/// trilinear interpolation, as `scene::build` applies them), so that a swept value equal to the
/// scene's own, given or defaulted, yields the same scene and is skipped. Renders the same.
fn with_defaults(base: &SceneSpec) -> SceneSpec {
    let mut s = base.clone();
    if s.render.step.is_none() {
        s.render.step_voxels.get_or_insert(1.0);
    }
    s.render.samples.get_or_insert(1);
    for v in &mut s.volumes {
        v.interpolation.get_or_insert(Interpolation::Trilinear);
    }
    s
}

/// Whether two scenes describe the same render (compared through their full debug text).
fn same_scene(a: &SceneSpec, b: &SceneSpec) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::VolumeSpec;

    fn labels(spec: &SceneSpec) -> Vec<String> {
        settings(spec, false).iter().map(|s| format!("{} {}", s.knob, s.value)).collect()
    }

    #[test]
    fn frustum_buffers_sweep_xy_multiplier_z_slices_and_padding() {
        let text = "[camera]\ntranslate = [0.0, 0.0, 5.0]\n[[volume]]\n[volume.model]\n[volume.model.frustum]\nz_slices = 100\npadding_pixels = 8\n\
                    [[volume.model.primitive]]\ntype = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0\n";
        let spec = SceneSpec::parse(text, std::path::Path::new("f.toml")).unwrap();
        let rows = frustum_settings(&spec, false);
        let labels: Vec<String> = rows.iter().map(|s| format!("{} {}", s.knob, s.value)).collect();
        assert_eq!(labels, ["frustum xy ×0.5", "frustum xy ×2", "frustum z slices ×0.25", "frustum z slices ×0.5", "frustum z slices ×2", "frustum padding ×0", "frustum padding ×0.5", "frustum padding ×2"]);
        let f = |k: usize| rows[k].spec.volumes[0].model.as_ref().unwrap().frustum.clone().unwrap();
        assert_eq!((f(1).xy_multiplier, f(2).z_slices, f(7).padding_pixels, f(7).padding_percent), (Some(2.0), Some(25), Some(16.0), None));
        // Every row is a valid buffer, and the whole sweep lists them.
        assert!((0..rows.len()).all(|k| f(k).buffer().is_ok()));
        assert!(labels.iter().all(|l| super::settings(&spec, false).iter().any(|s| &format!("{} {}", s.knob, s.value) == l)));
        // A scene without a frustum buffer gets none.
        assert!(frustum_settings(&SceneSpec::parse("[[volume]]\nfile = \"x.vdb\"\n", std::path::Path::new("x.toml")).unwrap(), false).is_empty());
    }

    #[test]
    fn modeled_scenes_sweep_the_buffer_octaves_and_filter() {
        let text = "[[volume]]\n[volume.model]\nvoxel_size = 0.04\n[[volume.model.primitive]]\ntype = \"pyroclastic\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0\n\
                    [[volume.model.primitive]]\ntype = \"sphere_instancer\"\ncenter = [0.0, 0.0, 0.0]\nradius = 1.0\ncount = 10\n\
                    displacement = { octaves = 1 }\n";
        let spec = SceneSpec::parse(text, std::path::Path::new("m.toml")).unwrap();
        let rows = model_settings(&spec, false);
        let labels: Vec<String> = rows.iter().map(|s| format!("{} {}", s.knob, s.value)).collect();
        assert_eq!(labels, ["model voxel ×2", "model voxel ×1.5", "model voxel ×0.75", "noise octaves −1", "noise octaves −2", "splat filter nearest"]);
        let m = rows[0].spec.volumes[0].model.as_ref().unwrap();
        assert_eq!(m.voxel_size, Some(0.08));
        // The render steps stay at the baseline's world lengths (1 and 3 voxels of 0.04).
        assert_eq!((rows[0].spec.render.step, rows[0].spec.render.shadow_step), (Some(0.04), Some(0.04 * 3.0)));
        // Octaves never drop below 1.
        let mut p = rows[4].spec.volumes[0].model.as_ref().unwrap().primitives[1].clone();
        assert_eq!(p.noises_mut()[0].octaves, 1);
        // A scene with a file-backed volume gets none of these knobs.
        let mut mixed = spec.clone();
        mixed.volumes.push(VolumeSpec::from_file("x.vdb", None));
        assert!(model_settings(&mixed, false).is_empty());
    }

    #[test]
    fn no_setting_repeats_the_baseline_whether_values_are_set_or_defaulted() {
        let mut spec = SceneSpec { volumes: vec![VolumeSpec::from_file("x.vdb", None)], ..SceneSpec::default() };
        // Defaults: 1-voxel step, 1×1 samples, trilinear, brute force.
        let l = labels(&spec);
        for gone in ["step 1 vox", "samples 1x1", "interpolation trilinear", "lighting brute"] {
            assert!(!l.iter().any(|x| x == gone), "{gone} repeats the default baseline: {l:?}");
        }
        assert!(l.iter().any(|x| x == "step 0.5 vox") && l.iter().any(|x| x == "samples 2x2"));
        // Explicit values.
        spec.render.step_voxels = Some(0.5);
        spec.render.samples = Some(2);
        spec.volumes[0].interpolation = Some(Interpolation::MonotonicCubic);
        spec.render.lighting = Some(LightingKind::Dsm);
        let l = labels(&spec);
        for gone in ["step 0.5 vox", "samples 2x2", "interpolation cubic"] {
            assert!(!l.iter().any(|x| x == gone), "{gone} repeats the baseline: {l:?}");
        }
        for kept in ["step 1 vox", "samples 1x1", "interpolation trilinear", "lighting brute"] {
            assert!(l.iter().any(|x| x == kept), "{kept} missing: {l:?}");
        }
        // Every swept scene differs from the baseline's.
        let all = settings(&spec, false);
        assert!(all[1..].iter().all(|s| !same_scene(&s.spec, &spec)));
    }

    #[test]
    fn reference_is_brute_force_with_its_own_steps() {
        let mut spec = SceneSpec::default();
        spec.render.lighting = Some(LightingKind::Voxel);
        spec.render.step = Some(0.3);
        let r = ReferenceSettings::FULL.apply(&spec);
        assert_eq!(r.render.lighting, Some(LightingKind::Brute));
        assert_eq!((r.render.step, r.render.step_voxels), (None, Some(0.25)));
        assert_eq!(r.render.samples, Some(6));
    }
}
