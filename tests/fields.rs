//! Properties of the native dense and sparse fields.

mod common;

use common::Lcg;
use glam::{DVec3, IVec3, Vec3};
use nimbus::field::{Block, BlockSize, DenseField, Interpolation, Outside, SparseField};
use nimbus::geom::Box3i;

fn cube(lo: i32, hi: i32) -> Box3i {
    Box3i::new(IVec3::splat(lo), IVec3::splat(hi))
}


#[test]
fn sparse_reads_back_what_was_written_for_every_block_size() {
    for bs in [BlockSize::B8, BlockSize::B16, BlockSize::B32] {
        let dw = Box3i::new(IVec3::new(-40, -7, 3), IVec3::new(37, 50, 70));
        let mut f = SparseField::with_block_size(dw, dw, -2.5f32, bs);
        let mut rng = Lcg(7);
        let mut written = std::collections::HashMap::new();
        for _ in 0..3000 {
            let p = IVec3::new(rng.range(-40, 37), rng.range(-7, 50), rng.range(3, 70));
            let v = rng.next_f64() as f32;
            assert!(f.set(p, v));
            written.insert(p, v);
        }
        for (p, v) in &written {
            assert_eq!(f.value(*p), *v, "{bs:?} {p}");
            assert!(f.is_active(*p));
        }
        assert_eq!(f.active_voxel_count(), written.len() as u64);
        // Unwritten voxels keep the background and stay inactive, inside and outside the window.
        let mut acc = f.accessor();
        for p in dw.dilate(3).iter().step_by(97) {
            if !written.contains_key(&p) {
                assert_eq!(f.value(p), -2.5);
                assert_eq!(acc.value(p), -2.5);
                assert!(!f.is_active(p));
            }
        }
        // Writes outside the window are refused and leave nothing behind.
        assert!(!f.set(IVec3::new(38, 0, 10), 1.0));
        assert_eq!(f.value(IVec3::new(38, 0, 10)), -2.5);
    }
}

#[test]
fn value_only_and_active_only_writes_are_independent() {
    let dw = cube(0, 15);
    let mut f = SparseField::new(dw, dw, 0.0f32);
    let p = IVec3::new(3, 4, 5);
    f.set_value_only(p, 9.0);
    assert_eq!(f.value(p), 9.0);
    assert!(!f.is_active(p));
    f.set_active(p, true);
    assert!(f.is_active(p));
    assert_eq!(f.value(p), 9.0);
    f.set_active(p, false);
    assert_eq!(f.value(p), 9.0);
    // Writing the background as an inactive value allocates nothing.
    let mut g = SparseField::new(dw, dw, 1.0f32);
    g.set_value_only(p, 1.0);
    assert_eq!(g.block_counts(), (0, 0));
}

#[test]
fn huge_domain_with_few_blocks_stays_small() {
    let dw = Box3i::new(IVec3::splat(-8192), IVec3::splat(8191)); // 16384³ voxels
    let mut f = SparseField::new(dw, dw, 0.0f32);
    let pts = [
        IVec3::splat(-8192),
        IVec3::splat(8191),
        IVec3::ZERO,
        IVec3::new(-8192, 8191, 17),
    ];
    for (i, p) in pts.iter().enumerate() {
        f.set(*p, i as f32 + 1.0);
    }
    for (i, p) in pts.iter().enumerate() {
        assert_eq!(f.value(*p), i as f32 + 1.0);
    }
    assert_eq!(f.active_voxel_count(), 4);
    assert_eq!(f.active_bbox(), dw);
    // 4 dense blocks of 8³ floats plus 4 chunk tables: well under a megabyte.
    assert!(f.memory_bytes() < 200_000, "{}", f.memory_bytes());
}

#[test]
fn fill_box_uses_tiles_and_uniform_blocks() {
    let dw = cube(-200, 300);
    let mut f = SparseField::new(dw, dw, 3.0f32);
    // A region covering whole 128³ chunks, whole blocks and partial blocks.
    let r = Box3i::new(IVec3::new(-3, 0, 0), IVec3::new(259, 130, 127));
    f.fill_box(r, -3.0, false);
    assert!(f.chunk_tile_count() >= 1);
    let (dense, _uniform) = f.block_counts();
    // Only boundary blocks on the x faces (partial in x) and the y face may be dense.
    assert!(dense > 0 && dense < 2000, "{dense}");
    let mut rng = Lcg(3);
    for _ in 0..20000 {
        let p = IVec3::new(
            rng.range(-200, 300),
            rng.range(-200, 300),
            rng.range(-200, 300),
        );
        let want = if r.contains(p) { -3.0 } else { 3.0 };
        assert_eq!(f.value(p), want, "{p}");
        assert!(!f.is_active(p));
    }
    // Writing into a chunk tile expands it without changing the other voxels.
    f.set(IVec3::new(10, 10, 10), 7.0);
    assert_eq!(f.value(IVec3::new(10, 10, 10)), 7.0);
    assert_eq!(f.value(IVec3::new(11, 10, 10)), -3.0);
    assert_eq!(f.active_voxel_count(), 1);
    // Activating a region counts every voxel once.
    let a = Box3i::new(IVec3::new(0, 0, 0), IVec3::new(127, 127, 127));
    f.fill_box(a, 1.0, true);
    assert_eq!(f.active_voxel_count(), 128 * 128 * 128);
    assert_eq!(f.active_bbox(), a);
}

#[test]
fn par_fill_is_independent_of_thread_count() {
    let dw = cube(-50, 60);
    let sphere = |p: IVec3| {
        let c = p.as_dvec3() + DVec3::splat(0.5);
        let d = c.length() - 40.0;
        if d.abs() < 3.0 { Some(d as f32) } else { None }
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut f = SparseField::new(dw, dw, 3.0f32);
            f.par_fill(dw, sphere);
            f
        })
    };
    let a = run(1);
    let b = run(4);
    assert_eq!(a.blocks().count(), b.blocks().count());
    for ((ca, ba), (cb, bb)) in a.blocks().zip(b.blocks()) {
        assert_eq!(ca, cb);
        assert_eq!(ba, bb);
    }
    // And the values are those of the function, active exactly in the band.
    for p in dw.iter().step_by(13) {
        match sphere(p) {
            Some(v) => {
                assert_eq!(a.value(p), v);
                assert!(a.is_active(p));
            }
            None => assert!(!a.is_active(p)),
        }
    }
    // No block outside the band was allocated.
    for (bc, blk) in a.blocks() {
        if let Block::Dense(d) = blk {
            assert!(d.active_count() > 0, "empty block at {bc}");
        }
    }
}

#[test]
fn trilinear_reproduces_linear_fields_exactly_in_dense_and_sparse() {
    let dw = Box3i::new(IVec3::new(-20, -20, -20), IVec3::new(19, 19, 19));
    let lin = |c: DVec3| (0.25 * c.x - 0.5 * c.y + 0.125 * c.z + 2.0) as f32;
    let dense =
        DenseField::from_fn_par(dw, dw, 0.0f32, |p| lin(p.as_dvec3() + DVec3::splat(0.5))).unwrap();
    let mut sparse = SparseField::new(dw, dw, 0.0f32);
    sparse.par_fill(dw, |p| Some(lin(p.as_dvec3() + DVec3::splat(0.5))));
    let mut acc = sparse.accessor();
    let mut rng = Lcg(11);
    for _ in 0..5000 {
        // Points whose 8 corner voxels are all inside the window.
        let p = DVec3::new(
            -19.5 + 39.0 * rng.next_f64(),
            -19.5 + 39.0 * rng.next_f64(),
            -19.5 + 39.0 * rng.next_f64(),
        );
        let want = lin(p);
        let d = dense.sample(p, Interpolation::Trilinear, Outside::Background);
        let s = acc.sample(p, Interpolation::Trilinear, Outside::Background);
        assert!((d - want).abs() < 1e-4, "dense {d} vs {want} at {p}");
        assert!((s - d).abs() < 1e-5, "sparse {s} vs dense {d} at {p}");
    }
    // At voxel centres trilinear returns the voxel value exactly; nearest picks the containing voxel.
    let p = IVec3::new(3, -4, 5);
    let c = p.as_dvec3() + DVec3::splat(0.5);
    assert_eq!(
        acc.sample(c, Interpolation::Trilinear, Outside::Background),
        sparse.value(p)
    );
    assert_eq!(
        acc.sample(
            c + DVec3::splat(0.49),
            Interpolation::Nearest,
            Outside::Background
        ),
        sparse.value(p)
    );
}

#[test]
fn outside_modes_differ_as_documented() {
    let dw = cube(0, 7);
    let mut f = SparseField::new(dw, dw, 0.0f32);
    f.fill_box(dw, 1.0, true);
    let dense = DenseField::new(dw, dw, 1.0f32, 0.0).unwrap();
    // Half a voxel outside the window: background fades to 0.5, clamp keeps 1.
    let p = DVec3::new(8.0, 4.0, 4.0);
    assert!((f.sample(p, Interpolation::Trilinear, Outside::Background) - 0.5).abs() < 1e-6);
    assert_eq!(f.sample(p, Interpolation::Trilinear, Outside::Clamp), 1.0);
    assert!((dense.sample(p, Interpolation::Trilinear, Outside::Background) - 0.5).abs() < 1e-6);
    assert_eq!(
        dense.sample(
            p + DVec3::X * 10.0,
            Interpolation::Trilinear,
            Outside::Clamp
        ),
        1.0
    );
}

#[test]
fn vec3_fields_interpolate_componentwise() {
    let dw = cube(0, 15);
    let mut f = SparseField::new(dw, dw, Vec3::ZERO);
    f.par_fill(dw, |p| {
        Some(Vec3::new(p.x as f32, 2.0 * p.y as f32, -(p.z as f32)))
    });
    let v = f.sample(
        DVec3::new(4.0, 6.5, 9.5),
        Interpolation::Trilinear,
        Outside::Background,
    );
    assert!((v - Vec3::new(3.5, 12.0, -9.0)).length() < 1e-5, "{v}");
    assert_eq!(f.active_voxel_count(), 16 * 16 * 16);
}

#[test]
fn compact_turns_constant_dense_blocks_uniform() {
    let dw = cube(0, 31);
    let mut f = SparseField::new(dw, dw, 0.0f32);
    f.par_fill(dw, |p| Some(if p.x < 16 { 1.0 } else { p.y as f32 }));
    let before = f.memory_bytes();
    let n = f.compact();
    assert_eq!(n, 2 * 4 * 4); // the x < 16 half: 2 x 4 x 4 blocks
    assert!(f.memory_bytes() < before);
    assert_eq!(f.value(IVec3::new(3, 9, 9)), 1.0);
    assert_eq!(f.value(IVec3::new(20, 9, 9)), 9.0);
    assert_eq!(f.active_voxel_count(), 32 * 32 * 32);
}

#[test]
fn accessor_reads_match_field_reads_while_hopping_between_chunks() {
    // Blocks in several chunks (16³ blocks each), a uniform chunk tile among them; the accessor
    // caches the last chunk entry, so reads that alternate between chunks must still see each
    // block's own values.
    let dw = Box3i::new(IVec3::new(-300, -140, -20), IVec3::new(299, 139, 150));
    let mut f = SparseField::new(dw, dw, 0.5f32);
    let mut rng = Lcg(23);
    for _ in 0..4000 {
        let p = IVec3::new(rng.range(-300, 299), rng.range(-140, 139), rng.range(-20, 150));
        assert!(f.set(p, rng.next_f64() as f32));
    }
    f.fill_box(Box3i::new(IVec3::new(128, 0, 0), IVec3::new(255, 127, 127)), 3.0, true);
    let mut acc = f.accessor();
    for _ in 0..20000 {
        let p = IVec3::new(rng.range(-300, 299), rng.range(-140, 139), rng.range(-20, 150));
        assert_eq!(acc.value(p), f.value(p), "{p}");
        // A trilinear read next to it, against 8 field reads blended the same way.
        let vs = p.as_dvec3() + DVec3::new(0.9, 0.7, 0.6);
        let i = p;
        let c: [f32; 8] = std::array::from_fn(|k| f.value(i + IVec3::new((k & 1) as i32, ((k >> 1) & 1) as i32, (k >> 2) as i32)));
        let t = (vs - DVec3::splat(0.5) - i.as_dvec3()).as_vec3();
        let (tx, ty, tz) = (t.x, t.y, t.z);
        let l = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let want = l(l(l(c[0], c[1], tx), l(c[2], c[3], tx), ty), l(l(c[4], c[5], tx), l(c[6], c[7], tx), ty), tz);
        let got = acc.sample(vs, Interpolation::Trilinear, Outside::Background);
        assert!((got - want).abs() <= 1e-6 * want.abs().max(1.0), "{got} vs {want} at {vs}");
    }
}

#[test]
fn active_bbox_is_the_box_of_the_active_voxels() {
    // Few active voxels scattered over partial blocks (each block's box from its mask bits), for
    // every block size, against the box grown voxel by voxel.
    for bsize in [BlockSize::B8, BlockSize::B16] {
        let dw = cube(-100, 100);
        let mut rng = Lcg(11);
        for round in 0..20 {
            let mut f = SparseField::with_block_size(dw, dw, 0.0f32, bsize);
            let mut want = Box3i::EMPTY;
            for _ in 0..(1 + round % 7) {
                let p = IVec3::new(rng.range(-100, 100), rng.range(-100, 100), rng.range(-100, 100));
                f.set(p, 1.0);
                want.expand_to(p);
            }
            // Inactive values beside them do not count.
            f.set(IVec3::new(99, 99, 99), 2.0);
            f.set_active(IVec3::new(99, 99, 99), false);
            assert_eq!(f.active_bbox(), want, "{bsize:?} round {round}");
        }
    }
}
