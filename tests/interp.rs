//! Properties of the monotonic cubic interpolation (`Interpolation::MonotonicCubic`): exactness on
//! linear fields, accuracy on smooth fields against trilinear, the local-range bound, agreement of
//! the sparse fast path with the generic reader, and its use in the renderer.

mod common;

use common::Lcg;
use glam::{DVec3, IVec3, Vec3};
use nimbus::field::interp::monotonic_cubic_1d;
use nimbus::field::{BlockSize, DenseField, Interpolation, Outside, SparseField};
use nimbus::geom::Box3i;
use nimbus::render::*;

const CUBIC: Interpolation = Interpolation::MonotonicCubic;

fn rand_point(rng: &mut Lcg, lo: f64, hi: f64) -> DVec3 {
    DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()) * (hi - lo) + DVec3::splat(lo)
}

/// Voxel-centre position of voxel `ijk`.
fn centre(ijk: IVec3) -> DVec3 {
    ijk.as_dvec3() + DVec3::splat(0.5)
}

#[test]
fn cubic_reproduces_linear_fields_f32_and_vec3() {
    let dw = Box3i::new(IVec3::splat(-12), IVec3::splat(19));
    let lin = |c: DVec3| 2.0 + 0.25 * c.x - 0.5 * c.y + 0.125 * c.z;
    let linv = |c: DVec3| DVec3::new(lin(c), -0.75 * c.x + 0.1 * c.z, 3.0 - 0.3 * c.y + 0.6 * c.z);
    for bs in [BlockSize::B8, BlockSize::B16] {
        let mut f = SparseField::with_block_size(dw, dw, 0.0f32, bs);
        f.par_fill(dw, |p| Some(lin(centre(p)) as f32));
        let mut g = SparseField::with_block_size(dw, dw, Vec3::ZERO, bs);
        g.par_fill(dw, |p| Some(linv(centre(p)).as_vec3()));
        let dense = DenseField::from_fn_par(dw, dw, 0.0f32, |p| lin(centre(p)) as f32).unwrap();
        let (mut a, mut b) = (f.accessor(), g.accessor());
        let mut rng = Lcg(3);
        let (mut worst, mut worst_v) = (0.0f64, 0.0f64);
        for _ in 0..20_000 {
            // Points whose 4³ support lies inside the window: [-12 + 1.5, 20 - 1.5].
            let p = rand_point(&mut rng, -10.5, 18.5);
            let s = a.sample(p, CUBIC, Outside::Background) as f64;
            let e = (s - lin(p)).abs();
            worst = worst.max(e);
            assert!(e < 2e-5 * lin(p).abs().max(1.0), "f32 {s} vs {} at {p}", lin(p));
            // Clamped reads and the dense field agree inside (no reads leave the window).
            assert_eq!(a.sample(p, CUBIC, Outside::Clamp), s as f32);
            assert_eq!(dense.sample(p, CUBIC, Outside::Background), s as f32);
            let v = b.sample(p, CUBIC, Outside::Background).as_dvec3();
            let ev = (v - linv(p)).abs().max_element();
            worst_v = worst_v.max(ev);
            assert!(ev < 2e-5 * linv(p).abs().max_element().max(1.0), "vec3 {v} vs {} at {p}", linv(p));
        }
        eprintln!("{bs:?}: max |cubic − linear| f32 {worst:.2e}, vec3 {worst_v:.2e}");
    }
}

/// Max and RMS error of `interp` against a smooth field at random points.
fn smooth_errors(interp: Interpolation, period: f64) -> (f64, f64) {
    let k = 2.0 * std::f64::consts::PI / period;
    let field = |c: DVec3| 1.0 + (k * c.x).sin() * (k * c.y + 0.3).cos() * (0.7 * k * c.z + 1.1).sin();
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(47));
    let mut f = SparseField::new(dw, dw, 0.0f32);
    f.par_fill(dw, |p| Some(field(centre(p)) as f32));
    let mut a = f.accessor();
    let mut rng = Lcg(17);
    let (mut max, mut sq, n) = (0.0f64, 0.0f64, 40_000);
    for _ in 0..n {
        let p = rand_point(&mut rng, 2.0, 46.0);
        let e = (a.sample(p, interp, Outside::Background) as f64 - field(p)).abs();
        max = max.max(e);
        sq += e * e;
    }
    (max, (sq / n as f64).sqrt())
}

#[test]
fn cubic_beats_trilinear_on_smooth_fields() {
    for period in [6.0, 10.0, 16.0] {
        let (lmax, lrms) = smooth_errors(Interpolation::Trilinear, period);
        let (cmax, crms) = smooth_errors(CUBIC, period);
        eprintln!(
            "period {period} voxels: trilinear max {lmax:.3e} rms {lrms:.3e}; cubic max {cmax:.3e} rms {crms:.3e}; \
             ratio max {:.3} rms {:.3}",
            cmax / lmax,
            crms / lrms
        );
        assert!(crms <= 0.5 * lrms, "period {period}: rms cubic {crms} vs trilinear {lrms}");
        // Near extrema between samples any interpolant bounded by its 8 nearest voxels clips the
        // peak, as trilinear does, so the max error gains less than the RMS.
        assert!(cmax <= 0.9 * lmax, "period {period}: max cubic {cmax} vs trilinear {lmax}");
    }
}

/// Density-like random data: zeros, plateaus, steps, isolated spikes and smooth noise.
fn rough_field(dw: Box3i, seed: u64, signed: bool) -> SparseField<f32> {
    let mut f = SparseField::new(dw, dw, 0.0f32);
    let mut rng = Lcg(seed);
    for p in dw.iter() {
        let r = rng.next_f64();
        let v = match (r * 6.0) as u32 {
            0 | 1 => 0.0,
            2 => 1000.0 * rng.next_f64(),
            3 => 1.0,
            4 => 1e-3 * rng.next_f64(),
            _ => if p.x > 4 { 7.5 } else { 0.25 },
        };
        let v = if signed && rng.next_f64() < 0.3 { -v } else { v };
        f.set(p, v as f32);
    }
    f
}

#[test]
fn cubic_never_leaves_the_local_range() {
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(11));
    for (seed, signed) in [(5, false), (6, false), (7, true)] {
        let f = rough_field(dw, seed, signed);
        let mut a = f.accessor();
        let mut rng = Lcg(seed * 31);
        let mut hit_hi = 0;
        for k in 0..40_000 {
            // Whole domain and beyond: the background (0) and clamped reads take part too.
            let p = rand_point(&mut rng, -1.0, 13.0);
            let outside = if k % 2 == 0 { Outside::Background } else { Outside::Clamp };
            let v = a.sample(p, CUBIC, outside);
            let i = (p - DVec3::splat(0.5)).floor().as_ivec3();
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for c in Box3i::new(i, i + IVec3::ONE).iter() {
                let c = if outside == Outside::Clamp { dw.clamp(c) } else { c };
                let x = f.value(c);
                lo = lo.min(x);
                hi = hi.max(x);
            }
            assert!(v >= lo && v <= hi, "{v} outside [{lo}, {hi}] at {p} ({outside:?})");
            if !signed {
                assert!(v >= 0.0, "negative {v} at {p}");
            }
            if hi > lo && v > lo + 0.9 * (hi - lo) {
                hit_hi += 1;
            }
        }
        // Not trivially satisfied by a flat result: values reach the top of the range often.
        assert!(hit_hi > 400, "seed {seed}: only {hit_hi} samples near the top of their range");
    }
    // 1-D: a step next to a spike stays within the middle pair, exact at the nodes.
    for t in [0.0f32, 0.1, 0.5, 0.9, 1.0] {
        let v = monotonic_cubic_1d([0.0, 0.0, 1000.0, 0.0], t);
        assert!((0.0..=1000.0).contains(&v), "{v}");
        let w = monotonic_cubic_1d([1000.0, 0.0, 0.0, 1000.0], t);
        assert_eq!(w, 0.0, "flat middle pair must stay flat at t={t}");
    }
    assert_eq!(monotonic_cubic_1d([3.0, 1.0, 2.0, 7.0], 0.0), 1.0);
    assert_eq!(monotonic_cubic_1d([3.0, 1.0, 2.0, 7.0], 1.0), 2.0);
}

#[test]
fn cubic_sparse_fast_path_matches_generic_reads_across_blocks() {
    // Rough data over several blocks, sampled by the block-gathering fast path and by the dense
    // field's generic voxel-by-voxel reader: bit-identical, including outside the window.
    let dw = Box3i::new(IVec3::new(-9, -3, 2), IVec3::new(22, 18, 29));
    for bs in [BlockSize::B8, BlockSize::B16] {
        let rough = rough_field(dw, 9, true);
        let mut f = SparseField::with_block_size(dw, dw, 0.0f32, bs);
        rough.for_each_active(|p, v| {
            f.set(p, v);
        });
        // A uniform block and a chunk-free region exercise the constant branches.
        f.fill_box(Box3i::new(IVec3::new(0, 0, 8), IVec3::new(7, 7, 15)), 2.0, true);
        let dense = DenseField::from_fn_par(dw, dw, 0.0f32, |p| f.value(p)).unwrap();
        let mut a = f.accessor();
        let mut rng = Lcg(23);
        for _ in 0..30_000 {
            let p = DVec3::new(-11.0, -5.0, 0.0)
                + DVec3::new(rng.next_f64() * 36.0, rng.next_f64() * 26.0, rng.next_f64() * 32.0);
            for outside in [Outside::Background, Outside::Clamp] {
                let s = a.sample(p, CUBIC, outside);
                let d = dense.sample(p, CUBIC, outside);
                assert_eq!(s.to_bits(), d.to_bits(), "{bs:?} {outside:?} at {p}: {s} vs {d}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Renderer

/// A sparse density with steps, spikes, negative lobes and empty blocks (exercises skipping).
fn rough_volume(interp: Interpolation) -> VoxelVolume {
    let dw = Box3i::new(IVec3::splat(-8), IVec3::splat(39));
    let mut f = SparseField::new(dw, dw, 0.0f32);
    let mut rng = Lcg(77);
    // Blobs of noisy density with gaps between them, a lone spike at a block corner, and negative
    // values in otherwise empty blocks (a kernel reading beyond the local range would turn them
    // into positive density that skipping misses).
    for c in [IVec3::splat(4), IVec3::new(26, 20, 30)] {
        f.par_fill(Box3i::new(c - IVec3::splat(5), c + IVec3::splat(5)), |p| {
            let d = (p - c).as_dvec3().length();
            let u = p.as_uvec3();
            let h = (u.x.wrapping_mul(73856093) ^ u.y.wrapping_mul(19349663) ^ u.z.wrapping_mul(83492791)) % 100;
            Some(if d > 5.0 || h < 20 { 0.0 } else { (h as f32) * 0.03 })
        });
    }
    f.set(IVec3::new(23, 7, 15), 9.0);
    for _ in 0..200 {
        let p = IVec3::new(rng.range(16, 31), rng.range(24, 39), rng.range(0, 15));
        f.set(p, -(rng.next_f64() as f32) * 5.0);
    }
    let mat = Material {
        absorption: DVec3::new(2.0, 3.0, 4.0),
        scattering: DVec3::new(6.0, 5.0, 4.0),
        emission: DVec3::new(0.5, 0.2, 0.0),
        ..Material::default()
    };
    let v = VoxelVolume::with_voxel_size(f, 0.05, DVec3::splat(-0.4), mat).unwrap().with_interpolation(interp);
    assert!(v.has_occupancy());
    v
}

fn rough_render(interp: Interpolation, skip: bool) -> Image {
    let scene = Scene::new()
        .with_medium(rough_volume(interp))
        .with_light(Light::distant(DVec3::new(-0.3, 1.0, 0.4), DVec3::new(1.0, 0.9, 0.8)).unwrap());
    let view = nimbus::camera::Camera::perspective(DVec3::new(3.0, 2.2, 3.5), DVec3::splat(0.8), DVec3::Y, 0.7f64.to_degrees(), 1.0).unwrap();
    let settings = RenderSettings {
        width: 24,
        height: 24,
        samples_per_axis: 1,
        step: 0.02,
        shadow_step: 0.04,
        min_transmittance: 1e-4,
        empty_space_skipping: skip,
        seed: 5,
        tile_size: 8,
        ..RenderSettings::default()
    };
    render(&scene, &view, &settings).unwrap()
}

fn max_diff(a: &Image, b: &Image) -> f32 {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .flat_map(|(p, q)| (0..4).map(move |c| (p[c] - q[c]).abs()))
        .fold(0.0, f32::max)
}

#[test]
fn cubic_volume_renders_identically_with_and_without_skipping() {
    let with = rough_render(CUBIC, true);
    let without = rough_render(CUBIC, false);
    let bit_identical = with.pixels.iter().zip(&without.pixels).all(|(p, q)| (0..4).all(|c| p[c].to_bits() == q[c].to_bits()));
    assert!(bit_identical, "skipping changed the cubic image by up to {}", max_diff(&with, &without));
    assert!(with.pixels.iter().any(|p| p[3] > 0.2), "scene should be visible");
    // The setting reaches the sampler: cubic, trilinear and nearest give different images.
    let tri = rough_render(Interpolation::Trilinear, true);
    let near = rough_render(Interpolation::Nearest, true);
    let (dc, dn) = (max_diff(&with, &tri), max_diff(&near, &tri));
    eprintln!("max |cubic − trilinear| {dc}, |nearest − trilinear| {dn}");
    assert!(dc > 1e-3 && dn > 1e-3);
}

#[test]
fn cubic_constant_box_is_constant_inside_and_stays_in_range_at_the_faces() {
    // Reads outside the window are the background (as OpenVDB's samplers read them): a constant
    // grid is exactly constant where the whole 4³ support lies inside (1.5 voxels from the faces),
    // and near the faces stays within the local range [0, 0.8], reaching 0 half a voxel beyond.
    let b = Box3i::from_res(IVec3::splat(10));
    let mut f = SparseField::new(b, b, 0.0f32);
    f.fill_box(b, 0.8, true);
    let mat = Material { absorption: DVec3::splat(3.0), scattering: DVec3::ZERO, ..Material::default() };
    let v = VoxelVolume::with_voxel_size(f, 0.1, DVec3::ZERO, mat).unwrap().with_interpolation(CUBIC);
    let mut s = v.sampler();
    let mut rng = Lcg(1);
    for _ in 0..2000 {
        let p = rand_point(&mut rng, 0.15, 0.85);
        assert_eq!(s.sample(p, 0.0).density, 0.800000011920929, "at {p}");
    }
    for _ in 0..2000 {
        let p = rand_point(&mut rng, -0.1, 1.1);
        let d = s.sample(p, 0.0).density;
        assert!((0.0..=0.800000011920929).contains(&d), "at {p}: {d}");
        if p.min_element() < -0.05 || p.max_element() > 1.05 {
            assert_eq!(d, 0.0, "half a voxel beyond the faces, at {p}");
        }
    }
}

#[test]
fn trilinear_fast_paths_match_generic_reads_across_blocks() {
    // The accessor's trilinear (one-block fast path, block-face corners through the neighbourhood
    // cache) against the dense field's generic voxel-by-voxel reader: bit-identical, for random
    // points and for marches along rays (consecutive reads crossing faces, edges and corners).
    let dw = Box3i::new(IVec3::new(-9, -3, 2), IVec3::new(22, 18, 29));
    for bs in [BlockSize::B8, BlockSize::B16] {
        let rough = rough_field(dw, 9, true);
        let mut f = SparseField::with_block_size(dw, dw, 0.0f32, bs);
        rough.for_each_active(|p, v| {
            f.set(p, v);
        });
        f.fill_box(Box3i::new(IVec3::new(0, 0, 8), IVec3::new(7, 7, 15)), 2.0, true);
        let dense = DenseField::from_fn_par(dw, dw, 0.0f32, |p| f.value(p)).unwrap();
        let mut a = f.accessor();
        let mut rng = Lcg(29);
        let mut straddling = 0;
        for r in 0..600 {
            let o = DVec3::new(-11.0, -5.0, 0.0)
                + DVec3::new(rng.next_f64() * 36.0, rng.next_f64() * 26.0, rng.next_f64() * 32.0);
            let d = rand_point(&mut rng, -1.0, 1.0);
            // Steps below one voxel along a ray, and one random point in between.
            let pts: Vec<DVec3> = if r % 2 == 0 { (0..60).map(|k| o + d * (0.37 * k as f64)).collect() } else { vec![o] };
            for p in pts {
                let s = a.trilinear(p);
                let g = a.sample(p, Interpolation::Trilinear, Outside::Background);
                let e = dense.sample(p, Interpolation::Trilinear, Outside::Background);
                assert_eq!(s.to_bits(), e.to_bits(), "{bs:?} at {p}: {s} vs {e}");
                assert_eq!(g.to_bits(), e.to_bits(), "{bs:?} at {p}: {g} vs {e}");
                let i = (p - DVec3::splat(0.5)).floor().as_ivec3() & IVec3::splat(bs.edge() - 1);
                straddling += usize::from(i.cmpeq(IVec3::splat(bs.edge() - 1)).any());
            }
        }
        assert!(straddling > 1000, "{bs:?}: reads across block faces must be exercised: {straddling}");
    }
}

#[test]
fn fast_floor_is_floor_bit_for_bit() {
    use nimbus::field::interp::fast_floor;
    let mut xs = vec![
        0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 0.999_999_999_999, -0.999_999_999_999, 1e-300, -1e-300,
        2_147_483_647.5, -2_147_483_647.5, 2_147_483_648.0, -2_147_483_648.0, -2_147_483_649.5,
        1e300, -1e300, f64::MAX, f64::MIN, f64::INFINITY, f64::NEG_INFINITY, f64::MIN_POSITIVE,
        4503599627370495.5, -4503599627370495.5,
    ];
    let mut rng = Lcg(5);
    for _ in 0..100_000 {
        let e = (rng.next_f64() * 70.0 - 35.0).exp2();
        xs.push((rng.next_f64() - 0.5) * e);
    }
    for x in xs {
        assert_eq!(fast_floor(x).to_bits(), x.floor().to_bits(), "floor({x:e})");
    }
    assert!(fast_floor(f64::NAN).is_nan());
}
