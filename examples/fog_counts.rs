//! Work counts of a fog frame: camera rays, camera pieces (samples) and shadow-ray pieces of
//! `nimbus render SCENE --res WxH` at one sample per pixel, through the tracer the renderer uses
//! (docs/BENCHMARKS.md, "Fog fast path").
//!
//!   cargo run --release --example fog_counts -- data/scenes/bunny_vdb_render.toml 640x480 [step-voxels]

use nimbus::render::{CameraSample, Integrator, RayGenerator, RenderSettings};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scene = args.get(1).map_or("data/scenes/bunny_vdb_render.toml", String::as_str);
    let res = args.get(2).map_or("640x480", String::as_str);
    let scale: f64 = args.get(3).map_or(Ok(1.0), |s| s.parse())?;
    let (w, h) = res.split_once('x').ok_or("resolution must be WxH, e.g. 640x480")?;
    let (w, h): (u32, u32) = (w.parse()?, h.parse()?);
    let spec = nimbus::scene::SceneSpec::from_input(Path::new(scene), None)?;
    let p = nimbus::scene::prepare(&spec, &mut nimbus::scene::Loader::new(), &nimbus::progress::Silent)?;
    let st = RenderSettings { step: p.settings.step * scale, ..p.settings.clone() };
    let integ = Integrator::new(&p.scene, &st)?;
    let mut tr = integ.tracer();
    let (mut hit, mut pieces, mut shadow) = (0u64, 0u64, 0u64);
    for y in 0..h {
        for x in 0..w {
            let s = CameraSample::at_screen((x as f64 + 0.5) / w as f64, 1.0 - (y as f64 + 0.5) / h as f64);
            let r = tr.trace(&RayGenerator::ray(&p.camera, &s), 0.5, (y as u64) << 32 | x as u64);
            hit += (r.pieces > 0) as u64;
            pieces += r.pieces;
            shadow += r.shadow_pieces;
        }
    }
    println!(
        "{res} step ×{scale}: fast path {}, {} rays, {hit} with pieces, {pieces} camera pieces ({:.1} per ray with pieces), {shadow} shadow pieces ({:.2} per camera piece)",
        tr.uses_fast_fog(),
        w as u64 * h as u64,
        pieces as f64 / hit.max(1) as f64,
        shadow as f64 / pieces.max(1) as f64
    );
    Ok(())
}
