//! Build a volume in memory, place a camera and a light in code, and render it: no file is read.
//!
//! Run with `cargo run --release --example render_in_memory -- OUT.exr`.

use glam::{DVec3, IVec3};
use nimbus::camera::{Camera, Projection};
use nimbus::field::SparseField;
use nimbus::geom::{Box3i, disc_to_cont3};
use nimbus::render::{Light, Material, PhaseFunction, RenderSettings, Scene, VoxelVolume, render};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "in_memory.exr".into());
    // A 64³ puff of density: a smooth ball with a ripple, voxels of 1/32 world unit.
    let res = IVec3::splat(64);
    let window = Box3i::from_res(res);
    let mut density = SparseField::new(window, window, 0.0f32);
    for ijk in window.iter() {
        let vs_p = disc_to_cont3(ijk) / 64.0 - 0.5; // voxel centre in [−0.5, 0.5]³
        let r = vs_p.length();
        let ripple = 1.0 + 0.3 * (12.0 * vs_p.x).sin() * (9.0 * vs_p.y).cos();
        density.set(ijk, ((0.42 - r) * 20.0 * ripple).clamp(0.0, 1.0) as f32);
    }
    // Coefficients are per world unit: σs = 40, σa = 4 over a 2-unit-wide volume.
    let material = Material {
        absorption: DVec3::splat(4.0),
        scattering: DVec3::new(40.0, 36.0, 30.0),
        phase: PhaseFunction::henyey_greenstein(0.4)?,
        ..Material::default()
    };
    let volume = VoxelVolume::with_voxel_size(density, 2.0 / 64.0, DVec3::splat(-1.0), material)?;
    let scene = Scene::new()
        .with_medium(volume)
        .with_light(Light::distant(DVec3::new(0.5, 0.8, 0.3), DVec3::new(6.0, 5.5, 5.0))?);
    // A perspective camera 5 units away looking at the origin (horizontal field of view in degrees).
    let camera = Camera::look_at(DVec3::new(0.0, 0.5, 5.0), DVec3::ZERO, DVec3::Y, Projection::Perspective { fov_x_deg: 35.0 }, 4.0 / 3.0, 0.1, 100.0)?;
    let settings = RenderSettings { width: 320, height: 240, samples_per_axis: 2, step: 0.01, shadow_step: 0.03, ..RenderSettings::default() };
    let image = render(&scene, &camera, &settings)?;
    image.write_exr(&out)?;
    println!("wrote {out} ({}x{}, linear premultiplied RGBA)", image.width, image.height);
    Ok(())
}
