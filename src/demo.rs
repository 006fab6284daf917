//! `nimbus demo` / `make demo`: the main job on the bundled default (the Stanford bunny).
//!
//! Loads `data/bunny.obj`, builds a narrow-band level set natively, converts it to a fog volume,
//! writes both grids to a `.vdb` through OpenVDB, reads that file back and describes it, then renders
//! the fog grid of that file with the bundled scene `data/scenes/bunny.toml` (its camera, lights,
//! material and settings) to `bunny.exr` and `bunny.png`, and the level-set grid as a diffuse
//! surface under the same camera and lights to `bunny_surface.exr` and `bunny_surface.png`. The fog
//! render also writes the deep EXR `bunny_deep.exr` (through OpenImageIO), which flattens to
//! `bunny.exr`.

use crate::grid::{Grid, GridClass};
use crate::levelset::{LevelSetParams, mesh_to_level_set, sdf_to_fog};
use crate::mesh::{ObjOptions, load_obj};
use crate::vdb::{self, VdbError, WriteOptions};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Errors of the demo, each from the stage that failed.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// Loading the bundled mesh failed.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// Building the level set failed.
    #[error(transparent)]
    LevelSet(#[from] crate::levelset::LevelSetError),
    /// Writing or reading the `.vdb` failed.
    #[error(transparent)]
    Vdb(#[from] VdbError),
    /// Rendering the fog volume failed.
    #[error(transparent)]
    Render(#[from] crate::scene::SceneError),
    /// The output directory could not be created.
    #[error("cannot create output directory {path}: {source}")]
    OutDir {
        /// The directory.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

/// The bundled bunny mesh: next to the sources, or `data/bunny.obj` under the working directory.
pub fn bundled_bunny() -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny.obj");
    if built.exists() {
        built
    } else {
        PathBuf::from("data/bunny.obj")
    }
}

/// The bundled scene file `data/scenes/bunny.toml` (next to the sources, or under the working
/// directory).
pub fn bundled_scene() -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenes/bunny.toml");
    if built.exists() { built } else { PathBuf::from("data/scenes/bunny.toml") }
}

/// Run the demo into directory `out`; returns a summary of what was written.
pub fn run(out: &Path, observer: &dyn crate::progress::Observer) -> Result<String, DemoError> {
    std::fs::create_dir_all(out).map_err(|source| DemoError::OutDir {
        path: out.to_path_buf(),
        source,
    })?;
    let mesh_path = bundled_bunny();
    let obj = load_obj(&mesh_path, &ObjOptions::default())?;
    let ls = mesh_to_level_set(
        &obj.mesh,
        &LevelSetParams::with_resolution(128).bands(3.0, 3.0),
    )?;
    let sdf = ls.into_field();
    let fog = sdf_to_fog(&sdf, None);
    let grids = [
        Grid::float("surface", GridClass::LevelSet, sdf),
        Grid::float("density", GridClass::FogVolume, fog),
    ];
    let vdb_path = out.join("bunny.vdb");
    vdb::write_file(&vdb_path, &grids, WriteOptions::default())?;
    let report = crate::info::describe(&vdb_path)?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "mesh {}: {} vertices, {} triangles",
        mesh_path.display(),
        obj.vertex_count,
        obj.face_count
    );
    let _ = writeln!(
        s,
        "wrote {} (level set 'surface' and fog volume 'density'), read back through OpenVDB:",
        vdb_path.display()
    );
    s.push_str(&report.to_text());
    let scene_path = bundled_scene();
    let mut spec = crate::scene::SceneSpec::load(&scene_path)?;
    // Render the grids just written straight from memory (the .vdb above shows the bridge; the
    // renders need no round trip through it).
    let [surface, density] = grids;
    let in_memory = |g: Grid| crate::scene::VolumeSpec::from_grids(vec![g], None);
    for v in &mut spec.volumes {
        *v = crate::scene::VolumeSpec { material: v.material.clone(), ..in_memory(density.clone()) };
    }
    // The same scene with the level set as a grey diffuse surface (the lights are bright for fog).
    let mut surface_spec = spec.clone();
    for v in &mut surface_spec.volumes {
        *v = crate::scene::VolumeSpec {
            shader: Some(crate::scene::ShaderKind::Diffuse),
            color: Some(glam::DVec3::splat(0.08)),
            material: v.material.clone(),
            ..in_memory(surface.clone())
        };
    }
    let mut loader = crate::scene::Loader::new();
    spec.film.deep = Some(out.join("bunny_deep.exr"));
    let mut job = crate::scene::RenderJob::new(spec, out.join("bunny.exr"));
    job.png = Some(out.join("bunny.png"));
    let r = job.run(&mut loader, observer)?;
    let _ = writeln!(
        s,
        "rendered fog 'density' (in memory, as written to {}) with the scene {} ({}x{}) to {} and {}",
        vdb_path.display(),
        scene_path.display(),
        r.size.0,
        r.size.1,
        job.output.display(),
        job.png.as_ref().map_or(String::new(), |p| p.display().to_string())
    );
    if let Some(d) = &r.deep {
        let _ = writeln!(
            s,
            "wrote the deep EXR {} ({} deep samples, {:.2} MiB, tolerance {}; `oiiotool {} --flatten` gives {})",
            d.path.display(),
            d.samples,
            d.bytes as f64 / (1024.0 * 1024.0),
            d.tolerance,
            d.path.display(),
            job.output.display()
        );
    }
    let mut job = crate::scene::RenderJob::new(surface_spec, out.join("bunny_surface.exr"));
    job.png = Some(out.join("bunny_surface.png"));
    job.run(&mut loader, observer)?;
    let _ = writeln!(
        s,
        "rendered level set 'surface' as a diffuse surface to {} and {}",
        job.output.display(),
        job.png.as_ref().map_or(String::new(), |p| p.display().to_string())
    );
    // A volume modeled from primitives (no file at all): the pyroclastic cloud scene.
    let cloud_scene = bundled_scene().with_file_name("pyroclastic_cloud.toml");
    let mut job = crate::scene::RenderJob::new(crate::scene::SceneSpec::load(&cloud_scene)?, out.join("cloud.exr"));
    job.png = Some(out.join("cloud.png"));
    job.run(&mut loader, observer)?;
    let _ = writeln!(
        s,
        "rendered the modeled pyroclastic cloud {} to {} and {}",
        cloud_scene.display(),
        job.output.display(),
        job.png.as_ref().map_or(String::new(), |p| p.display().to_string())
    );
    Ok(s)
}
