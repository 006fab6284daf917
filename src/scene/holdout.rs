//! The scene's `[[holdout]]`s → the render core's [`HoldoutMap`]: planes as given, level sets read
//! through the [`Loader`], OBJ meshes loaded and put in a BVH, deep EXRs read through OpenImageIO.
//! Built once per render, after [`super::prepare`] and before rendering.

use super::SceneError;
use super::error::invalid;
use super::load::Loader;
use super::spec::{HoldoutSpec, SceneSpec};
use crate::camera::Camera;
use crate::grid::GridClass;
use crate::levelset::Bvh;
use crate::mesh::{ObjOptions, load_obj};
use crate::render::{Holdout, HoldoutMap, LevelSetSurface, RenderSettings, SurfaceShader};
use glam::DVec3;
use std::sync::Arc;

/// Default N for the N×N rays per pixel that trace geometric holdouts.
pub const DEFAULT_HOLDOUT_SAMPLES: u32 = 4;

/// One holdout of the spec as the render core's [`Holdout`].
fn build_one(h: &HoldoutSpec, loader: &mut Loader) -> Result<Holdout, SceneError> {
    Ok(match h {
        HoldoutSpec::Plane { point, normal } => {
            let hp = Holdout::Plane { point: *point, normal: *normal };
            hp.validate().map_err(|e| invalid(format!("[[holdout]] plane: {e} (e.g. normal = [0, 0, 1])")))?;
            hp
        }
        HoldoutSpec::Levelset { file, grid, isovalue } => {
            let name = || format!("[[holdout]] level set {} grid '{}'", file.display(), grid.as_deref().unwrap_or("(first float grid)"));
            let g = loader.grid(file, grid.as_deref())?;
            if g.class != GridClass::LevelSet {
                return Err(invalid(format!("{}: grid '{}' is not a level set (a holdout level set must be one)", name(), g.name)));
            }
            let field = g.as_float().ok_or_else(|| invalid(format!("{}: not a float grid", name())))?;
            let m = field
                .mapping()
                .voxel_to_world_matrix()
                .ok_or_else(|| invalid(format!("{}: a level set on a frustum transform cannot be a holdout", name())))?;
            let iso = isovalue.unwrap_or(0.0);
            if !iso.is_finite() {
                return Err(invalid(format!("{}: isovalue {iso} must be finite", name())));
            }
            let s = LevelSetSurface::new(crate::field::SparseField::clone(field), m, iso, SurfaceShader::Matte { color: DVec3::ZERO })
                .map_err(|e| invalid(format!("{}: {e}", name())))?;
            Holdout::LevelSet(Box::new(s))
        }
        HoldoutSpec::Mesh { file } => {
            let obj = load_obj(file, &ObjOptions::default()).map_err(|e| invalid(format!("[[holdout]] mesh: {e}")))?;
            let tris: Vec<[DVec3; 3]> = (0..obj.mesh.face_count()).map(|t| obj.mesh.triangle(t)).collect();
            if tris.is_empty() {
                return Err(invalid(format!("[[holdout]] mesh {}: no triangles", file.display())));
            }
            if tris.iter().any(|t| t.iter().any(|v| !v.is_finite())) {
                return Err(invalid(format!("[[holdout]] mesh {}: non-finite vertex", file.display())));
            }
            Holdout::Mesh(Arc::new(Bvh::new(tris)))
        }
        HoldoutSpec::Deep { file } => Holdout::Deep(Arc::new(crate::oiio::read_deep(file)?)),
    })
}

/// What the scene's holdouts become: the camera rays' map, and the holdouts that block shadow rays.
#[derive(Default)]
pub struct Holdouts {
    /// Per-pixel holdout transmittance of camera rays; `None` without holdouts.
    pub map: Option<HoldoutMap>,
    /// The geometric holdouts, when `[film] holdout_shadows` is on (else empty).
    pub shadow: Vec<Holdout>,
    /// Notes for the user (e.g. a deep holdout that cannot cast shadows).
    pub notes: Vec<String>,
}

/// The holdout map of `spec`'s holdouts for `camera` and `settings`, and the shadow-casting ones.
pub fn build_holdouts(spec: &SceneSpec, loader: &mut Loader, camera: &Camera, settings: &RenderSettings) -> Result<Holdouts, SceneError> {
    let n = spec.film.holdout_samples.unwrap_or(DEFAULT_HOLDOUT_SAMPLES);
    if n == 0 || n > 64 {
        return Err(invalid(format!("holdout_samples {n}: must be in [1, 64] (default {DEFAULT_HOLDOUT_SAMPLES})")));
    }
    if spec.holdouts.is_empty() {
        return Ok(Holdouts::default());
    }
    let hs: Vec<Holdout> = spec.holdouts.iter().map(|h| build_one(h, loader)).collect::<Result<_, _>>()?;
    let map = Some(HoldoutMap::build(&hs, camera, settings, n)?);
    let mut notes = Vec::new();
    let shadow = if spec.film.holdout_shadows.unwrap_or(false) {
        for h in &spec.holdouts {
            if let HoldoutSpec::Deep { file } = h {
                notes.push(format!("holdout deep image {}: casts no shadows (a deep image holds out camera rays only)", file.display()));
            }
        }
        hs.into_iter().filter(|h| !matches!(h, Holdout::Deep(_))).collect()
    } else {
        Vec::new()
    };
    Ok(Holdouts { map, shadow, notes })
}
