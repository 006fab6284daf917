//! The fog fast path: camera and shadow marches through one static affine voxel volume (trilinear
//! density through its padded copy, grey extinction and scattering, occupancy skipping) lit by
//! brute-force lights, without surfaces, holdouts or requested passes.
//!
//! It follows the integrator's scheme exactly (`render::integrate`: the same lattice pieces from
//! the same lazy occupancy walk, the same [`TAU_THIN`] / [`TAU_SUB`] rules through
//! [`visit_piece`], the same hashes for jitter, roulette and thick-piece ends, the same cutoff),
//! and forms every value with the same floating-point operations in the same order, so a ray's
//! [`RaySample`] is the general path's bit for bit (tests/fog_fast.rs). What it saves is the
//! general machinery: per-sample trait-object calls and medium loops, RGB arithmetic on grey
//! values (a grey coefficient keeps every channel's bits equal, so one channel is carried), the
//! clip and voxel-space transform formed three times per shadow ray, and the voxel-space
//! direction of a distant light's shadow rays, formed once per tracer.
//!
//! The integrator chooses it once per tracer ([`FogFast::new`]) and per ray (nothing asked of
//! the ray's [`super::integrate::RayRecord`]); everything else takes the general path.

use super::integrate::{CameraPieces, LazyPieces, RaySample, RenderSettings, TAU_THIN, exp_shadow_mean, segment_weights, visit_piece};
use super::integrate::{TAG_END_SHADOW, TAG_ROULETTE, TAG_SHADOW_JITTER, TAG_SHADOW_ROULETTE};
use super::light::Light;
use super::medium::{FogVoxels, clip_voxel_box};
use super::occupancy::WalkDir;
use super::phase::PhaseFunction;
use super::rays::Ray;
use super::rng;
use glam::DVec3;

/// Per-thread state of the fog fast path.
pub(crate) struct FogFast<'a> {
    vox: FogVoxels<'a>,
    lights: &'a [Light],
    settings: &'a RenderSettings,
    /// Grey extinction and scattering at density 1 (1/world unit), emission at density 1.
    ext: f64,
    scat: f64,
    emission: DVec3,
    phase: PhaseFunction,
    /// Per light: the occupancy walk's direction of its shadow rays, when constant (distant
    /// lights).
    shadow_dir: Vec<Option<WalkDir>>,
    /// Per light: the last thick-piece end (ray parameter) and its shadow transmittance.
    end_shadow: Vec<(f64, f64)>,
}

/// A piece's medium sample: the ray parameter it was taken at, grey σt and σs (1/world unit),
/// emission (RGB).
#[derive(Clone, Copy, Default)]
pub(crate) struct FogMed {
    x: f64,
    sig: f64,
    ss: f64,
    emis: DVec3,
}

impl<'a> FogFast<'a> {
    /// The fast path's state for `vox` lit by `lights` (all brute force) under `settings`.
    pub(crate) fn new(vox: FogVoxels<'a>, lights: &'a [Light], settings: &'a RenderSettings) -> Self {
        let m = vox.material;
        let shadow_dir = lights
            .iter()
            .map(|l| match *l {
                Light::Distant { direction, .. } => Some(vox.occupancy.direction(vox.world_to_voxel.transform_vector3(direction))),
                _ => None,
            })
            .collect();
        FogFast {
            ext: m.extinction().x,
            scat: m.scattering.x,
            emission: m.emission,
            phase: m.phase,
            vox,
            lights,
            settings,
            shadow_dir,
            end_shadow: vec![(f64::NAN, 0.0); lights.len()],
        }
    }

    /// Integrate camera ray `ray` with lattice jitter `jitter` and `seed`: the general tracer's
    /// [`RaySample`] bit for bit.
    pub(crate) fn trace(&mut self, ray: &Ray, jitter: f64, seed: u64) -> RaySample {
        let mut out = RaySample { radiance: DVec3::ZERO, transmittance: DVec3::ONE, alpha: 0.0, pieces: 0, shadow_pieces: 0 };
        let w2v = self.vox.world_to_voxel;
        let (o, d) = (w2v.transform_point3(ray.origin), w2v.transform_vector3(ray.dir));
        let Some(clip) = clip_voxel_box(o, d, d.recip(), self.vox.lo, self.vox.hi, ray.t_min, ray.t_max) else {
            return out;
        };
        self.end_shadow.iter_mut().for_each(|e| e.0 = f64::NAN);
        let ends = [clip.0, clip.1];
        let occ = self.vox.occupancy;
        let mut march = FogPieces { ff: self, ray, o, d, clip, seed, t: 1.0, l: DVec3::ZERO, a: 0.0, pieces: 0, shadow_pieces: 0 };
        let mut lp = LazyPieces::new(&ends, march.ff.settings.step, jitter);
        let mut visit = |pc: &super::integrate::Piece| visit_piece(&mut march, pc);
        for (x, y) in occ.walk(o, d, clip.0, clip.1) {
            if !lp.feed(x, y, &mut visit) {
                break;
            }
        }
        let a = DVec3::splat(march.a);
        out.radiance = march.l.max(DVec3::ZERO);
        out.transmittance = DVec3::splat(march.t);
        out.alpha = ((a.x + a.y + a.z) / 3.0).clamp(0.0, 1.0);
        out.pieces = march.pieces;
        out.shadow_pieces = march.shadow_pieces;
        out
    }

    /// Transmittance from world point `ws_p` toward a light `dist` away along unit `dir` (light
    /// `li`), with the shadow ray's hash `key`, and the pieces visited.
    fn shadow(&mut self, li: usize, ws_p: DVec3, dir: DVec3, dist: f64, key: [u64; 4]) -> (f64, u64) {
        let st = self.settings;
        let w2v = self.vox.world_to_voxel;
        let o = w2v.transform_point3(ws_p);
        let occ = self.vox.occupancy;
        let wd = match self.shadow_dir[li] {
            Some(wd) => wd,
            None => occ.direction(w2v.transform_vector3(dir)),
        };
        let (d, inv) = wd.dir_inv();
        let Some((ta, tb)) = clip_voxel_box(o, d, inv, self.vox.lo, self.vox.hi, 0.0, dist) else {
            return (1.0, 0);
        };
        let ends = [ta, tb];
        let jitter = rng::unit(rng::hash(&[key[0], key[1], key[2], key[3], TAG_SHADOW_JITTER]));
        let (ext, min_t) = (self.ext, st.min_transmittance);
        let vox = &mut self.vox;
        let mut t = 1.0f64;
        let mut n = 0u64;
        let mut piece = |pc: &super::integrate::Piece| -> bool {
            n += 1;
            if !(ta <= pc.mid && pc.mid <= tb) {
                return true;
            }
            let density = vox.shadow_density(o + d * pc.mid);
            let sig = if density > 0.0 { ext * density } else { 0.0 };
            if sig == 0.0 {
                return true;
            }
            let tau = sig * (pc.t1 - pc.t0);
            t *= if !(tau > 0.0) {
                1.0
            } else if tau == f64::INFINITY {
                0.0
            } else {
                (-tau).exp()
            };
            if t < min_t {
                let h = rng::hash(&[key[0], key[1], key[2], key[3], pc.cell as u64, pc.sub, TAG_SHADOW_ROULETTE]);
                match st.roulette {
                    Some(q) if rng::unit(h) < q => t /= q,
                    _ => {
                        t = 0.0;
                        return false;
                    }
                }
            }
            true
        };
        let mut lp = LazyPieces::new(&ends, st.shadow_step, jitter);
        for (x, y) in occ.walk_along(o, &wd, ta, tb) {
            if !lp.feed(x, y, &mut piece) {
                break;
            }
        }
        (t, n)
    }
}

/// One camera ray's march through the fast path (see [`CameraPieces`]).
struct FogPieces<'f, 'a> {
    ff: &'f mut FogFast<'a>,
    ray: &'f Ray,
    /// The ray in voxel space and its clip.
    o: DVec3,
    d: DVec3,
    clip: (f64, f64),
    seed: u64,
    /// Grey transmittance, radiance, grey visible opacity, pieces and shadow pieces so far.
    t: f64,
    l: DVec3,
    a: f64,
    pieces: u64,
    shadow_pieces: u64,
}

impl FogPieces<'_, '_> {
    /// Shadow transmittance toward light `li` from ray parameter `x` (an end of a thick piece),
    /// cached so the next piece, which starts there, reuses it.
    fn end_shadow(&mut self, li: usize, x: f64) -> f64 {
        if self.ff.end_shadow[li].0 == x {
            return self.ff.end_shadow[li].1;
        }
        let p = self.ray.at(x);
        let tl = match self.ff.lights[li].sample(p) {
            None => 0.0,
            Some(ls) => {
                let key = [self.seed, x.to_bits(), TAG_END_SHADOW, li as u64];
                let (t, k) = self.ff.shadow(li, p, ls.to_light, ls.distance, key);
                self.shadow_pieces += k;
                t
            }
        };
        self.ff.end_shadow[li] = (x, tl);
        tl
    }
}

impl CameraPieces for FogPieces<'_, '_> {
    type Med = FogMed;

    #[inline(always)]
    fn sample(&mut self, x: f64) -> FogMed {
        let none = FogMed { x, ..FogMed::default() };
        if !(self.clip.0 <= x && x <= self.clip.1) {
            return none;
        }
        let density = self.ff.vox.camera_density(self.o + self.d * x);
        if density == 0.0 {
            return none;
        }
        let (sig, emis) = (self.ff.ext * density, self.ff.emission * density);
        if sig == 0.0 && emis == DVec3::ZERO {
            return none;
        }
        FogMed { x, sig, ss: self.ff.scat * density, emis }
    }

    #[inline(always)]
    fn tau(med: &FogMed, delta: f64) -> f64 {
        med.sig * delta
    }

    #[inline(always)]
    fn piece(&mut self, u: f64, v: f64, med: FogMed, key: (i64, u64)) -> bool {
        let st = self.ff.settings;
        let FogMed { x: mid, sig, ss, emis } = med;
        if sig == 0.0 && emis == DVec3::ZERO {
            return true;
        }
        let delta = v - u;
        let (tseg, f) = segment_weights(sig, delta);
        let thick = sig * delta > TAU_THIN;
        let mut src = emis;
        if ss > 0.0 {
            let p = self.ray.at(mid);
            for li in 0..self.ff.lights.len() {
                let Some(ls) = self.ff.lights[li].sample(p) else { continue };
                let tl = if thick {
                    let a = self.end_shadow(li, u);
                    let b = self.end_shadow(li, v);
                    exp_shadow_mean(a, b, sig * delta)
                } else {
                    let k = [self.seed, key.0 as u64, key.1, li as u64];
                    let (t, n) = self.ff.shadow(li, p, ls.to_light, ls.distance, k);
                    self.shadow_pieces += n;
                    t
                };
                if tl == 0.0 {
                    continue;
                }
                let cos = ls.to_light.dot(self.ray.dir);
                src += ls.irradiance * tl * (ss * self.ff.phase.eval(cos));
            }
        }
        let t = self.t;
        // An infinite source over an infinitely dense piece (inf · 0) contributes nothing.
        let dl = src * t * f;
        self.l += DVec3::select(dl.is_nan_mask(), DVec3::ZERO, dl);
        let op = if sig.is_finite() {
            let o = sig * f;
            if o.is_nan() { 0.0 } else { o }
        } else {
            1.0 - tseg
        };
        self.a += t * op;
        if sig == 0.0 {
            return true;
        }
        self.t *= tseg;
        if self.t < st.min_transmittance {
            match st.roulette {
                Some(q) if rng::unit(rng::hash(&[self.seed, key.0 as u64, key.1, TAG_ROULETTE])) < q => self.t /= q,
                Some(_) => {
                    self.t = 0.0;
                    return false;
                }
                None => return false,
            }
        }
        true
    }

    #[inline(always)]
    fn spent(&self) -> bool {
        self.t == 0.0
    }

    #[inline(always)]
    fn count(&mut self) {
        self.pieces += 1;
    }
}
