//! Volume modeling: noise, rasterization primitives and the modeler that turns them into sparse
//! voxel buffers, allocating only the blocks the primitives touch (PVR's modeling pipeline:
//! primitives → domain → rasterize → voxel buffer).
//!
//! * [`noise`]: seeded, band-limited gradient noise, fBm, turbulence, vector noise;
//! * [`primitive`]: the [`Primitive`] trait and the sphere, solid-noise point, pyroclastic point
//!   (3D or 2D displacement), pyroclastic line and noise-displaced level set (any OBJ mesh);
//! * [`modeler`]: domain, camera culling, memory estimate and refusal, parallel block fill;
//! * [`frustum`]: frustum buffers tied to the render camera (spec, mapping, splats into them);
//! * [`points`]: point clouds from PLY and CSV; [`instance`]: the sphere, curve and surface
//!   instancers that scatter points;
//! * [`splat`]: mass-conserving nearest/trilinear splats with motion smear, and the weighted
//!   average transfer;
//! * [`particles`]: spheres as a narrow-band level set (OpenVDB's `ParticlesToLevelSet` rule);
//! * [`spec`]: primitives as scene data (`[[volume]] model = …`, `docs/SCENE.md`).

// Negated comparisons (`!(x > 0.0)`) are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]

pub mod frustum;
pub mod modeler;
pub mod instance;
pub mod leafsplat;
pub mod noise;
pub mod particles;
pub mod points;
pub mod primitive;
pub mod spec;
pub mod splat;

pub use modeler::{ModelReport, ModelSettings, Resolution, rasterize, rasterize_frustum};
pub use frustum::{FramePadding, FrustumBuffer, FrustumSpec};
pub use noise::{Fractal, FractalParams, Perlin};
pub use primitive::{LevelSetPrimitive, NoisePoint, Primitive, PyroclasticLine, PyroclasticPoint, Sphere};
pub use instance::{CurveInstancer, SphereInstancer, SurfaceInstancer};
pub use particles::spheres_to_level_set;
pub use points::{PointCloud, PointsError, load_points};
pub use spec::{ModelSpec, PrimitiveSpec};
pub use leafsplat::{splat_mass_leaves, transfer_average_leaves};
pub use splat::{LeafRuns, SplatFilter, SplatReport, SplatSettings, splat_mass, splat_mass_runs, transfer_average, transfer_average_runs, transfer_average_vec3, transfer_average_vec3_runs};

/// Errors of modeling, naming the primitive, the key and a value that would work.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A primitive or setting is out of range.
    #[error("{0}")]
    Invalid(String),
    /// The buffer would exceed the memory limit.
    #[error(
        "{primitive}: at voxel size {voxel_size} the model needs {need_mib:.0} MiB of voxel blocks, above the limit of {limit_mib:.0} MiB; use a voxel size of at least {fit:.3e} (or raise --max-memory)"
    )]
    TooMuchMemory {
        /// The primitive that touches the most blocks.
        primitive: String,
        /// The voxel size asked for.
        voxel_size: f64,
        /// Estimated MiB.
        need_mib: f64,
        /// The limit, MiB.
        limit_mib: f64,
        /// A voxel size that would fit.
        fit: f64,
    },
}
