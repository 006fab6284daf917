//! The band limit in a picture: one slice of 8-octave fBm sampled on a coarse buffer without the
//! band limit (aliased), with it, and on a buffer 8× finer (the reference), each upscaled to the
//! same size. Writes `docs/model/noise_band_limit.png`:
//! `cargo run --release --example noise_slices -- docs/model/noise_band_limit.png`.

use glam::DVec3;
use nimbus::model::{Fractal, FractalParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "noise_band_limit.png".into());
    let f = Fractal::new(FractalParams { octaves: 8, frequency: 2.0, gain: 0.7, amplitude: 1.0, seed: 5, ..FractalParams::default() })?;
    let (size, coarse) = (256usize, 32usize); // panel pixels, coarse samples across the unit square
    let h = 1.0 / coarse as f64;
    let panels: [Box<dyn Fn(f64, f64) -> f64>; 3] = [
        // Coarse, unlimited: each coarse cell shows its centre sample of the full sum.
        Box::new(|x, y| {
            let c = |t: f64| ((t / h).floor() + 0.5) * h;
            f.eval(DVec3::new(c(x), c(y), 0.3), 0.0)
        }),
        // Coarse, band-limited to the coarse buffer.
        Box::new(|x, y| {
            let c = |t: f64| ((t / h).floor() + 0.5) * h;
            f.eval(DVec3::new(c(x), c(y), 0.3), h)
        }),
        // Fine buffer (8× finer), band-limited to itself: what the coarse one should approximate.
        Box::new(|x, y| f.eval(DVec3::new(x, y, 0.3), h / 8.0)),
    ];
    let gap = 8;
    let w = 3 * size + 2 * gap;
    let mut rgb = vec![255u8; w * size * 3];
    for (k, panel) in panels.iter().enumerate() {
        for py in 0..size {
            for px in 0..size {
                let (x, y) = ((px as f64 + 0.5) / size as f64, (py as f64 + 0.5) / size as f64);
                let v = ((panel(x, y) * 1.6 + 0.5).clamp(0.0, 1.0) * 255.0) as u8;
                let o = 3 * (py * w + k * (size + gap) + px);
                rgb[o..o + 3].copy_from_slice(&[v, v, v]);
            }
        }
    }
    let file = std::fs::File::create(&out)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, size as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(&rgb)?;
    println!("wrote {out}: coarse unlimited | coarse band-limited | fine reference");
    Ok(())
}
