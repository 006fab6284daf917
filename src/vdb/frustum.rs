//! OpenVDB frustum transforms (`NonlinearFrustumMap`) and their nimbus [`FrustumMapping`]s.
//!
//! # OpenVDB `NonlinearFrustumMap`
//! OpenVDB maps an index point `i` (voxel centre at integer index; nimbus voxel-space
//! `vs = i + 0.5`) through `bbox`, `taper` τ, `depth` D and a linear `secondMap` M:
//! with `L = bbox.max − bbox.min`, `l = (i − bbox.min) / L`,
//! `p = ((l.x − ½)·s, (l.y − ½)·(L.y/L.x)·s, l.z·D)`, `s = 1 + (1/τ − 1)·l.z`, `ws = M·p`.
//! Hence, with `ρ = L.y/L.x`: `bbox = vs_box − 0.5`, `taper` equal, `M = A · diag(1, 1/ρ, 1/D)`,
//! where D is free; nimbus picks `D = |A·ẑ| / |A·x̂|` (depth over near-face width, OpenVDB's
//! camera convention). Only `ZDistribution::Uniform` is representable.
//!
//! (`A` is the mapping's frustum-to-world affine, see `crate::mapping::FrustumMapping`.)

use crate::geom::Box3i;
use crate::mapping::{FrustumMapping, MappingError, ZDistribution, is_affine};
use glam::{DMat4, DVec3};

/// OpenVDB `NonlinearFrustumMap` parameters; `second_map` uses glam's column-vector convention.
///
/// OpenVDB's `Mat4d` is row-vector (`p' = p · M`), so its row-major elements equal
/// `second_map.to_cols_array()` in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VdbFrustum {
    /// Index-space bbox minimum (OpenVDB index coordinates, voxel centres at integers).
    pub bbox_min: DVec3,
    /// Index-space bbox maximum (OpenVDB index coordinates).
    pub bbox_max: DVec3,
    /// Near-face width / far-face width (dimensionless).
    pub taper: f64,
    /// Unit-frustum depth in units of the near-face width (dimensionless).
    pub depth: f64,
    /// Linear map from OpenVDB's unit frustum to world space (column-vector convention).
    pub second_map: DMat4,
}

/// The mapping cannot be expressed as an OpenVDB transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not representable in OpenVDB: {0}")]
pub struct UnsupportedForOpenVdb(pub &'static str);

/// Minimum |size| of an OpenVDB frustum bbox axis (OpenVDB rejects approximately zero sizes).
const MIN_BBOX_SIZE: f64 = 1e-8;

/// Frustum reproducing an OpenVDB `NonlinearFrustumMap`; local space spans the frustum's bbox
/// (`vs_box = bbox + 0.5`), `extents` is only recorded. Errors for a degenerate bbox,
/// taper ≤ 0, depth = 0, non-finite values or a singular / projective second map.
pub fn frustum_from_vdb(f: &VdbFrustum, extents: Box3i) -> Result<FrustumMapping, MappingError> {
    if !f.bbox_min.is_finite()
        || !f.bbox_max.is_finite()
        || !f.taper.is_finite()
        || !f.depth.is_finite()
    {
        return Err(MappingError::NonFinite("OpenVDB frustum parameters"));
    }
    let l = f.bbox_max - f.bbox_min;
    if l.abs().min_element() < MIN_BBOX_SIZE {
        return Err(MappingError::BadFrustum(format!(
            "bbox size {l} has a zero axis"
        )));
    }
    if f.depth == 0.0 {
        return Err(MappingError::BadFrustum("depth must be non-zero".into()));
    }
    if !f.second_map.is_finite() {
        return Err(MappingError::NonFinite("second map"));
    }
    if !is_affine(&f.second_map) {
        return Err(MappingError::NotAffine("second map"));
    }
    let rho = l.y / l.x;
    let a = f.second_map * DMat4::from_scale(DVec3::new(1.0, rho, f.depth));
    let half = DVec3::splat(0.5);
    FrustumMapping::from_parts_in_box(
        a,
        f.taper,
        ZDistribution::Uniform,
        extents,
        (f.bbox_min + half, f.bbox_max + half),
    )
}

/// OpenVDB `NonlinearFrustumMap` parameters mapping every world point to OpenVDB index
/// `world_to_voxel(ws_p) − 0.5`. Errors for `ZDistribution::Perspective` unless taper is 1.
pub fn frustum_to_vdb(m: &FrustumMapping) -> Result<VdbFrustum, UnsupportedForOpenVdb> {
    if m.z_distribution() == ZDistribution::Perspective && !m.is_linear() {
        return Err(UnsupportedForOpenVdb(
            "OpenVDB frustums are uniform in depth (ZDistribution::Perspective)",
        ));
    }
    let (vs_box_min, vs_box_max) = m.vs_box();
    let l = vs_box_max - vs_box_min;
    let rho = l.y / l.x;
    let a = m.frustum_to_world_matrix();
    let wx = a.x_axis.truncate().length();
    let wz = a.z_axis.truncate().length();
    let depth = if wx > 0.0 && wz > 0.0 { wz / wx } else { 1.0 };
    let second_map = a * DMat4::from_scale(DVec3::new(1.0, 1.0 / rho, 1.0 / depth));
    let half = DVec3::splat(0.5);
    Ok(VdbFrustum {
        bbox_min: vs_box_min - half,
        bbox_max: vs_box_max - half,
        taper: m.taper(),
        depth,
        second_map,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Projection};
    use glam::IVec3;

    #[test]
    fn perspective_distribution_has_no_openvdb_frustum() {
        let c = Camera::from_translate_rotate(
            DVec3::new(5.0, 1.0, 20.0),
            DVec3::new(-15.0, 30.0, 5.0),
            Projection::Perspective { fov_x_deg: 50.0 },
            16.0 / 9.0,
            2.0,
            40.0,
        )
        .unwrap();
        let m = FrustumMapping::new(
            &c,
            Box3i::from_res(IVec3::splat(8)),
            ZDistribution::Perspective,
        )
        .unwrap();
        assert!(frustum_to_vdb(&m).is_err());
    }

    #[test]
    fn invalid_openvdb_frustums_are_rejected() {
        let e = Box3i::from_res(IVec3::splat(4));
        let good = VdbFrustum {
            bbox_min: DVec3::ZERO,
            bbox_max: DVec3::new(10.0, 5.0, 8.0),
            taper: 0.5,
            depth: 2.0,
            second_map: DMat4::IDENTITY,
        };
        assert!(frustum_from_vdb(&good, e).is_ok());
        assert!(
            frustum_from_vdb(
                &VdbFrustum {
                    bbox_max: DVec3::new(10.0, 0.0, 8.0),
                    ..good
                },
                e
            )
            .is_err()
        );
        assert!(frustum_from_vdb(&VdbFrustum { depth: 0.0, ..good }, e).is_err());
        assert!(
            frustum_from_vdb(
                &VdbFrustum {
                    taper: -1.0,
                    ..good
                },
                e
            )
            .is_err()
        );
        assert!(
            frustum_from_vdb(
                &VdbFrustum {
                    second_map: DMat4::ZERO,
                    ..good
                },
                e
            )
            .is_err()
        );
    }
}
