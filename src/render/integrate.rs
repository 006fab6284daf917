//! Ray integration: uniform raymarching with exact homogeneous segments and single scattering.
//!
//! # Scheme
//! Along a ray (world units, unit direction) the lattice of cell boundaries is
//! `c_k = (k + ξ)·Δ` for integers k, with `ξ ∈ [0,1)` the ray's jitter and `Δ` the step. The cells
//! are split further at every medium's entry and exit parameter, giving *pieces* `[u, v]`. Each piece
//! is treated as homogeneous with the coefficients sampled at its midpoint `m` (summed over all media
//! containing `m`), and integrated exactly:
//!
//! * `T_seg = exp(−σt·δ)` with `δ = v − u` (per RGB channel);
//! * `L += T · S · (1 − T_seg)/σt`, where `S = ε + Σ_lights σs·p(cosθ)·E·T_shadow` is the source term
//!   and `(1 − T_seg)/σt` is evaluated as `δ·(−expm1(−τ)/τ)`, `τ = σt·δ`, which tends to `δ` as
//!   `σt → 0` and to `1/σt` (with `T_seg = 0`) for huge τ, never 0/0;
//! * visible opacity `A += T · σt_visible · (1 − T_seg)/σt` (equal to `1 − T` without holdouts);
//! * `T *= T_seg`.
//!
//! This is a midpoint rule for the optical depth and the source: the error of one piece is O(δ³),
//! so the scheme is second order in Δ for smooth media. The camera transmittance of homogeneous
//! media is exact whatever Δ (pieces never straddle a medium boundary); the shadow transmittance
//! at the midpoint is not, once a piece is optically thick, so:
//!
//! * a piece of optical depth `τ = max(σt)·δ` above [`TAU_THIN`] (0.2) takes each light's shadow
//!   transmittance as the exponential through its values `a`, `b` at the piece's two ends and
//!   integrates it in closed form against the piece's own transmittance: the source uses
//!   `T_shadow = a·φ(τ + ln(a/b))/φ(τ)`, `φ(x) = (1 − e^{−x})/x` ([`exp_shadow_mean`]), exact for a
//!   homogeneous medium lit through a homogeneous medium; ends are shared by consecutive pieces, so
//!   this costs about one shadow ray per piece, as the midpoint does;
//! * a piece above [`TAU_SUB`] (4) is cut into sub-pieces of optical depth ≤ 4 (at most 2²⁰), each
//!   sampled at its own midpoint, until the ray is spent (so the shadow at a far end is never cut off
//!   while the camera still sees it); a cutoff inside a cut piece integrates the rest in one go.
//!
//! Thinner pieces keep the midpoint rule, whose error on a lit slab grows as about 12 %·τ² (0.5 %
//! at 0.2, 1 % at 0.29: the threshold sits where it meets the exponential scheme's). A lit slab seen
//! along the light is within 0.6 % of its closed form at any optical depth per step at the default
//! step (tests/stability.rs: `single_scattering_error_is_bounded_at_every_optical_depth_per_step`),
//! where the midpoint alone was 6 % dark at 1 per voxel and 98 % at 100. Observed (tests/render.rs): a lit
//! homogeneous slab gives orders 1.91–2.00 per halving in the midpoint regime (Δ = 0.1 … 0.0031,
//! relative error 2.7e-3 → 2.7e-6); a C∞ procedural medium 2.00–2.06; a voxel grid, whose
//! trilinear interpolant has slope kinks at voxel-centre planes, fluctuates per halving but its
//! least-squares order over six halvings is 1.9–2.1. Shadow rays toward each light use the same
//! scheme with their own step and jitter, accumulating only transmittance, unless the light's
//! [`LightingStrategy`] looks the transmittance up in a precomputed structure instead
//! (`crate::render::lighting`).
//!
//! Because piece boundaries depend only on the lattice and the media bounds, skipping pieces whose
//! midpoint lies where every medium is provably empty (see `Medium::occupied_intervals`) leaves
//! every other piece — and every random decision, which is a hash of the piece's lattice index —
//! unchanged: the image is the same with and without skipping.
//!
//! # Termination
//! After a piece that changed T, if `max(T) < min_transmittance` the ray stops (bias: the remaining
//! contribution, < `min_transmittance` of the incoming light, is dropped), or with Russian roulette
//! it survives with probability `q` and `T /= q` (unbiased). Shadow rays likewise, a stopped shadow
//! ray returning `T_shadow = 0`.
//!
//! # Surfaces
//! With opaque surfaces in the scene ([`LevelSetSurface`]), a camera ray first finds the nearest
//! surface hit `t_hit`; the media are integrated over `[t_min, t_hit]` as above, then the surface
//! colour `C` is added as `L += T·C` and its opacity as `A += T` (so alpha is 1 without holdouts).
//! Diffuse surfaces are lit through the same shadow rays as the media (starting a tenth of a voxel
//! off the surface). Every shadow ray, from a medium or a surface, is blocked (`T_shadow = 0`) when
//! it meets a surface before the light. Without surfaces none of this runs and images are unchanged.
//!
//! # Output
//! RGB radiance is premultiplied (the medium over black). Transmittance is RGB; alpha is the mean
//! of the three channels of the visible opacity A, i.e. `1 − mean(T)` without holdouts, clamped to
//! [0, 1].

use super::error::{RenderError, invalid};
use super::film::{Pass, PixelWindow};
use super::light::Light;
use super::lighting::{CacheReader, LightCache, LightingStrategy, LightingStats};
use super::medium::{Medium, MediumSampler};
use super::rays::Ray;
use super::rng;
use super::surface::{LevelSetSurface, SurfaceHit, SurfaceSampler, SurfaceShader};
use crate::field::interp::fast_floor;
use glam::DVec3;

/// A set of media and lights, all in world space.
#[derive(Default)]
pub struct Scene {
    /// Media, overlapping freely (coefficients add where they overlap).
    pub media: Vec<Box<dyn Medium>>,
    /// Light sources.
    pub lights: Vec<Light>,
    /// Lighting strategy of each light, parallel to `lights`; missing entries are brute force.
    pub lighting: Vec<LightingStrategy>,
    /// Opaque level-set surfaces (see [`crate::render::surface`]).
    pub surfaces: Vec<LevelSetSurface>,
    /// Per-pixel holdout transmittance of camera rays (see [`crate::render::holdout`]).
    pub holdout: Option<std::sync::Arc<super::holdout::HoldoutMap>>,
    /// Holdout objects that also block shadow rays (geometric ones; deep images are ignored).
    pub shadow_holdouts: Vec<super::holdout::Holdout>,
}

impl Scene {
    /// Empty scene.
    pub fn new() -> Self {
        Self::default()
    }
    /// Add a medium (builder style).
    pub fn with_medium(mut self, m: impl Medium + 'static) -> Self {
        self.media.push(Box::new(m));
        self
    }
    /// Add a light (builder style).
    pub fn with_light(mut self, l: Light) -> Self {
        self.lights.push(l);
        self
    }
    /// Set the lighting strategy of light `light` (index into `lights`; earlier lights without one
    /// stay brute force).
    pub fn set_lighting(&mut self, light: usize, strategy: LightingStrategy) {
        if self.lighting.len() <= light {
            self.lighting.resize(light + 1, LightingStrategy::BruteForce);
        }
        self.lighting[light] = strategy;
    }
    /// Add an opaque surface (builder style).
    pub fn with_surface(mut self, s: LevelSetSurface) -> Self {
        self.surfaces.push(s);
        self
    }
}

/// Largest `samples_per_axis`: N² samples per pixel are counted in 32 bits.
pub const MAX_SAMPLES_PER_AXIS: u32 = 65535;

/// Longest march allowed along one ray, in steps (a medium's diagonal over the step): beyond it
/// lattice indices lose exactness in f64 long before a render could finish.
pub const MAX_STEPS_PER_RAY: f64 = (1u64 << 40) as f64;

/// Refuse a step that would take more than [`MAX_STEPS_PER_RAY`] steps over `length` world units.
fn check_reach(settings: &RenderSettings, length: f64) -> Result<(), RenderError> {
    for (name, s) in [("step", settings.step), ("shadow_step", settings.shadow_step)] {
        if !(length / s <= MAX_STEPS_PER_RAY) {
            return Err(invalid(
                name,
                format!("{s} world units would take {:.3e} steps over {length:.3e} world units of the scene: use at least {:.3e}", length / s, length / MAX_STEPS_PER_RAY),
            ));
        }
    }
    Ok(())
}

/// Integration and image settings.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Pixel samples per axis: N×N stratified jittered samples per pixel.
    pub samples_per_axis: u32,
    /// Camera-ray step length Δ (world units).
    pub step: f64,
    /// Shadow-ray step length (world units).
    pub shadow_step: f64,
    /// Rays stop (or play Russian roulette) once every channel of T is below this.
    pub min_transmittance: f64,
    /// Russian-roulette survival probability q ∈ (0, 1]; `None` stops rays deterministically.
    pub roulette: Option<f64>,
    /// Skip provably empty space using the media's occupancy (does not change the image).
    pub empty_space_skipping: bool,
    /// Seed of every random decision (pixel jitter, lattice jitter, roulette).
    pub seed: u64,
    /// Edge of the square tiles rendered in parallel (pixels).
    pub tile_size: u32,
    /// Render only this window of the `width × height` frame (`None`: the whole frame).
    pub crop: Option<PixelWindow>,
    /// Extra passes to render besides RGBA (see [`crate::render::film`]).
    pub passes: Vec<Pass>,
    /// Camera rays through a frustum buffer's apex read it along voxel columns
    /// (`render::column`; the image agrees with the generic path to rounding). False forces the
    /// generic path everywhere, for comparisons.
    pub column_walk: bool,
    /// Shutter `[open, close]` in frames: each camera sample's time is uniform in it (exactly
    /// `open` when `close == open`).
    pub shutter: [f64; 2],
}

impl Default for RenderSettings {
    /// 256², one sample per pixel, steps 0.05 world units, cutoff 1e-4 without roulette, skipping on.
    fn default() -> Self {
        RenderSettings {
            width: 256,
            height: 256,
            samples_per_axis: 1,
            step: 0.05,
            shadow_step: 0.05,
            min_transmittance: 1e-4,
            roulette: None,
            empty_space_skipping: true,
            seed: 0,
            tile_size: 16,
            crop: None,
            passes: Vec::new(),
            shutter: [0.0, 0.0],
            column_walk: true,
        }
    }
}

impl RenderSettings {
    /// Check every field's range.
    pub fn validate(&self) -> Result<(), RenderError> {
        if self.width == 0 || self.height == 0 {
            return Err(invalid("width/height", "must be positive"));
        }
        if self.samples_per_axis == 0 {
            return Err(invalid("samples_per_axis", "must be positive"));
        }
        if self.samples_per_axis > MAX_SAMPLES_PER_AXIS {
            return Err(invalid(
                "samples_per_axis",
                format!("{} gives {}² samples per pixel, more than a 32-bit count holds: use at most {MAX_SAMPLES_PER_AXIS}", self.samples_per_axis, self.samples_per_axis),
            ));
        }
        if self.tile_size == 0 {
            return Err(invalid("tile_size", "must be positive"));
        }
        for (name, s) in [("step", self.step), ("shadow_step", self.shadow_step)] {
            if !(s > 0.0 && s.is_finite()) {
                return Err(invalid(name, format!("{s} must be positive and finite")));
            }
        }
        if !(0.0..1.0).contains(&self.min_transmittance) {
            return Err(invalid("min_transmittance", format!("{} is not in [0, 1)", self.min_transmittance)));
        }
        if let Some(q) = self.roulette
            && !(q > 0.0 && q <= 1.0)
        {
            return Err(invalid("roulette", format!("survival probability {q} is not in (0, 1]")));
        }
        if let Some(c) = self.crop {
            c.validate(self.width, self.height)?;
        }
        let [open, close] = self.shutter;
        if !(open.is_finite() && close.is_finite() && close >= open) {
            return Err(invalid("shutter", format!("[{open}, {close}] must be finite with close ≥ open")));
        }
        Ok(())
    }

    /// The window of the frame that is rendered: the crop, or the whole frame.
    pub fn window(&self) -> PixelWindow {
        self.crop.unwrap_or(PixelWindow::full(self.width, self.height))
    }
}

/// Result of integrating one ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaySample {
    /// Radiance reaching the ray origin (RGB, premultiplied: over black).
    pub radiance: DVec3,
    /// Transmittance along the ray (RGB; 0 after a roulette kill).
    pub transmittance: DVec3,
    /// Mean over channels of the visible opacity, clamped to [0, 1].
    pub alpha: f64,
    /// Number of camera-ray pieces visited (a work count, for skipping diagnostics).
    pub pieces: u64,
    /// Number of shadow-ray pieces visited.
    pub shadow_pieces: u64,
}

/// One integrated piece of a camera ray, as a deep writer needs it: its own contribution, not
/// attenuated by what lies in front of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start of the piece (ray parameter, world units).
    pub t0: f64,
    /// End of the piece (ray parameter, world units).
    pub t1: f64,
    /// Radiance the piece emits and scatters toward the ray origin, as if nothing were in front
    /// (RGB, premultiplied).
    pub radiance: DVec3,
    /// Visible opacity of the piece alone (RGB; `1 − T_seg` without holdouts).
    pub opacity: DVec3,
    /// Transmittance of the piece alone (RGB).
    pub transmittance: DVec3,
}

/// What a traced ray reports besides its [`RaySample`]; each part is computed only when asked for,
/// and asking changes nothing else (the radiance is the same bit for bit).
#[derive(Clone, Debug, Default)]
pub struct RayRecord {
    /// Ask for the depth where the mean visible opacity first reaches this value.
    pub depth_threshold: Option<f64>,
    /// Ray parameter (world units) where the mean visible opacity first reached the threshold,
    /// interpolated linearly within the piece; `None` if it never did (or was not asked for).
    pub depth: Option<f64>,
    /// Ask for per-light radiance by giving this one entry per light: each gets the single
    /// scattering (from media and diffuse surfaces) lit by that light alone.
    pub per_light: Vec<DVec3>,
    /// Ask for the ray's pieces by setting `Some`: each visited piece that emits or attenuates is
    /// appended, the surface hit (if any) last with transmittance 0.
    pub segments: Option<Vec<Segment>>,
    /// Input, not a result: the holdout transmittance along this ray (the renderer sets it per
    /// camera ray from the scene's holdout map); `None` holds nothing out.
    pub holdout: Option<super::holdout::RayHoldout>,
}

impl RayRecord {
    /// Clear the results, keeping what is asked for.
    pub fn reset(&mut self) {
        self.depth = None;
        self.per_light.iter_mut().for_each(|l| *l = DVec3::ZERO);
        if let Some(s) = &mut self.segments {
            s.clear();
        }
    }
}

/// `(T_seg, (1 − T_seg)/σ)` for a homogeneous segment of length `delta` with coefficient `sigma`.
///
/// Stable for every `σ ≥ 0`: `σ = 0` gives `(1, δ)`, tiny τ uses `expm1`, huge τ gives `(0, 1/σ)`.
#[inline]
pub fn segment_weights(sigma: f64, delta: f64) -> (f64, f64) {
    let tau = sigma * delta;
    if !(tau > 0.0) {
        return (1.0, delta);
    }
    if tau == f64::INFINITY {
        return (0.0, if sigma.is_finite() { 1.0 / sigma } else { 0.0 });
    }
    let one_minus_t = -(-tau).exp_m1();
    ((-tau).exp(), delta * (one_minus_t / tau))
}

/// One piece of the lattice: `[t0, t1]` with midpoint `mid`, in lattice cell `cell`, `sub`-th piece
/// of that cell.
#[derive(Clone, Copy, Debug)]
pub(super) struct Piece {
    pub(super) t0: f64,
    pub(super) t1: f64,
    pub(super) mid: f64,
    pub(super) cell: i64,
    pub(super) sub: u64,
}

/// Visit, in order, the pieces whose midpoint lies in one of the sorted disjoint `live` intervals;
/// pieces are lattice cells `(k+jitter)·step` split at the sorted `ends`. `f` returns false to stop.
fn for_each_piece(live: &[(f64, f64)], ends: &[f64], step: f64, jitter: f64, mut f: impl FnMut(&Piece) -> bool) -> bool {
    for &(p, q) in live {
        let k0 = fast_floor(p / step - jitter) as i64 - 1;
        let k1 = fast_floor(q / step - jitter) as i64 + 1;
        // First end after the cell's start, advanced cell by cell (ends are sorted and a cell starts
        // where the previous one ended, bit for bit): what a binary search per cell would find.
        let mut idx = 0;
        for k in k0..=k1 {
            let c0 = (k as f64 + jitter) * step;
            let c1 = ((k + 1) as f64 + jitter) * step;
            while idx < ends.len() && ends[idx] <= c0 {
                idx += 1;
            }
            // Every midpoint of the cell lies in [c0, c1]: cells wholly before or after the
            // interval (the rounding margin of k0 and k1) hold no piece to visit.
            if c1 < p {
                continue;
            }
            if c0 > q {
                break;
            }
            let mut u = c0;
            let mut sub = 0u64;
            loop {
                let v = if idx < ends.len() && ends[idx] < c1 { ends[idx] } else { c1 };
                if v > u {
                    let mid = 0.5 * (u + v);
                    if mid >= p && mid <= q && !f(&Piece { t0: u, t1: v, mid, cell: k, sub }) {
                        return false;
                    }
                }
                sub += 1;
                if v >= c1 {
                    break;
                }
                u = v;
                idx += 1;
            }
        }
    }
    true
}

/// The lattice's pieces in ray order, one at a time: cells `(k+jitter)·step` split at the sorted
/// `ends`, empty pieces left out. The same pieces, with the same bits, as [`for_each_piece`] forms
/// for any interval (a piece depends only on its cell and the ends, never on the interval).
struct PieceCursor<'e> {
    ends: &'e [f64],
    step: f64,
    jitter: f64,
    /// Cell of the next piece, the first end after the cell's start, the next piece's start, the
    /// cell's end and the next piece's index in the cell.
    k: i64,
    idx: usize,
    u: f64,
    c1: f64,
    sub: u64,
}

impl<'e> PieceCursor<'e> {
    /// A cursor at the first cell that can hold a midpoint at or after ray parameter `p`, less the
    /// rounding margin [`for_each_piece`] keeps.
    fn new(ends: &'e [f64], step: f64, jitter: f64, p: f64) -> Self {
        let mut c = PieceCursor { ends, step, jitter, k: 0, idx: 0, u: 0.0, c1: 0.0, sub: 0 };
        c.enter(fast_floor(p / step - jitter) as i64 - 1);
        c
    }

    /// Move to the start of cell `k` (≥ the current cell: `ends` are only read forward).
    #[inline]
    fn enter(&mut self, k: i64) {
        let c0 = (k as f64 + self.jitter) * self.step;
        self.k = k;
        self.c1 = ((k + 1) as f64 + self.jitter) * self.step;
        while self.idx < self.ends.len() && self.ends[self.idx] <= c0 {
            self.idx += 1;
        }
        self.u = c0;
        self.sub = 0;
    }

    /// The next non-empty piece.
    #[inline]
    fn next_piece(&mut self) -> Piece {
        loop {
            let (u, c1) = (self.u, self.c1);
            let v = if self.idx < self.ends.len() && self.ends[self.idx] < c1 { self.ends[self.idx] } else { c1 };
            let pc = Piece { t0: u, t1: v, mid: 0.5 * (u + v), cell: self.k, sub: self.sub };
            self.sub += 1;
            if v >= c1 {
                self.enter(self.k + 1);
            } else {
                self.u = v;
                self.idx += 1;
            }
            if v > u {
                return pc;
            }
        }
    }
}

/// Visit the pieces of `medium`'s live intervals within its clip `[a, b]` along `ray`, walking its
/// occupancy lazily ([`Medium::walk_occupied`]) and merging touching intervals as [`merge`] does,
/// so the pieces are those of [`for_each_piece`] over the merged `occupied_intervals`, in the same
/// order (see [`LazyPieces`]). `Some(false)` when `f` stopped, `Some(true)` at the end, `None` when
/// the medium has no lazy walk (nothing was visited).
fn for_each_piece_lazy(
    medium: &dyn Medium,
    ray: &Ray,
    (a, b): (f64, f64),
    ends: &[f64],
    step: f64,
    jitter: f64,
    f: &mut impl FnMut(&Piece) -> bool,
) -> Option<bool> {
    let mut lp = LazyPieces::new(ends, step, jitter);
    medium.walk_occupied(ray, a, b, &mut |x, y| lp.feed(x, y, f))
}

/// The pieces of a lazily walked stream of live intervals (in increasing order, possibly
/// touching), merged as [`merge`] does: the pieces of [`for_each_piece`] over the merged intervals,
/// in the same order. Pieces are handed out as soon as the intervals fed so far cover their
/// midpoint (not when a merged interval is complete), so a walk that stops with `f` stops one cell
/// after the last piece visited.
pub(super) struct LazyPieces<'e> {
    ends: &'e [f64],
    step: f64,
    jitter: f64,
    /// The merged interval `[p, q]` grown so far, the lattice cursor and the first piece not yet
    /// visited because its midpoint lies beyond `q` (it may be covered once `q` grows).
    p: f64,
    q: f64,
    cur: Option<PieceCursor<'e>>,
    held: Option<Piece>,
}

impl<'e> LazyPieces<'e> {
    /// No interval fed yet; pieces are lattice cells `(k+jitter)·step` split at the sorted `ends`.
    #[inline]
    pub(super) fn new(ends: &'e [f64], step: f64, jitter: f64) -> Self {
        LazyPieces { ends, step, jitter, p: f64::NAN, q: f64::NAN, cur: None, held: None }
    }

    /// Feed the next live interval `[x, y]` and visit the pieces it completes; false when `f`
    /// stopped.
    #[inline]
    pub(super) fn feed(&mut self, x: f64, y: f64, f: &mut impl FnMut(&Piece) -> bool) -> bool {
        if !(y > x) {
            return true;
        }
        let (step, jitter) = (self.step, self.jitter);
        match &mut self.cur {
            Some(_) if x <= self.q => self.q = self.q.max(y),
            Some(c) => {
                // A gap: a new merged interval starts at `x`. Pieces before it are not visited;
                // skip whole cells when the cursor lies more than a cell behind.
                (self.p, self.q) = (x, y);
                let k0 = fast_floor(x / step - jitter) as i64 - 1;
                if k0 > c.k {
                    c.enter(k0);
                    self.held = None;
                }
            }
            None => {
                (self.p, self.q) = (x, y);
                self.cur = Some(PieceCursor::new(self.ends, step, jitter, x));
            }
        }
        let c = self.cur.as_mut().expect("set above");
        loop {
            let pc = self.held.take().unwrap_or_else(|| c.next_piece());
            if pc.mid > self.q {
                self.held = Some(pc);
                return true;
            }
            if pc.mid >= self.p && !f(&pc) {
                return false;
            }
        }
    }
}

/// March a camera ray's pieces: with `lazy` (one medium, skipping on; `prepare` collected no live
/// intervals) its occupancy is walked lazily, so the walk stops where the ray does, falling back to
/// collecting `occupied_intervals` into `live` when the medium has no lazy walk; otherwise the
/// collected `live` intervals. The same pieces in the same order either way.
#[allow(clippy::too_many_arguments)]
fn march_live(
    scene: &Scene,
    ray: &Ray,
    lazy: bool,
    clips: &[Option<(f64, f64)>],
    live: &mut Vec<(f64, f64)>,
    ends: &[f64],
    step: f64,
    jitter: f64,
    f: &mut impl FnMut(&Piece) -> bool,
) {
    if lazy && let Some(Some(clip)) = clips.first() {
        if for_each_piece_lazy(&*scene.media[0], ray, *clip, ends, step, jitter, f).is_some() {
            return;
        }
        live.clear();
        scene.media[0].occupied_intervals(ray, clip.0, clip.1, live);
        merge(live);
    }
    for_each_piece(live, ends, step, jitter, f);
}

/// Sort intervals by start and merge overlapping or touching ones.
pub(crate) fn merge(v: &mut Vec<(f64, f64)>) {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut w = 0;
    for i in 0..v.len() {
        if w > 0 && v[i].0 <= v[w - 1].1 {
            v[w - 1].1 = v[w - 1].1.max(v[i].1);
        } else {
            v[w] = v[i];
            w += 1;
        }
    }
    v.truncate(w);
}

/// A camera march's work on its pieces, for [`visit_piece`].
pub(super) trait CameraPieces {
    /// What the media hold at one ray parameter.
    type Med: Copy;
    /// The media's coefficients at ray parameter `x` (world units).
    fn sample(&mut self, x: f64) -> Self::Med;
    /// Optical depth (largest channel) of `med` over `delta` world units.
    fn tau(med: &Self::Med, delta: f64) -> f64;
    /// Integrate the homogeneous piece `[u, v]` with coefficients `med`; `key` is its lattice
    /// cell and sub-piece index. False when the ray stops.
    fn piece(&mut self, u: f64, v: f64, med: Self::Med, key: (i64, u64)) -> bool;
    /// True once the camera transmittance is exactly zero (a roulette kill).
    fn spent(&self) -> bool;
    /// Count one visited lattice piece.
    fn count(&mut self);
}

/// Visit lattice piece `pc` of a camera ray: sample it at its midpoint and integrate it, cutting
/// an optically thick piece into sub-pieces of optical depth ≤ [`TAU_SUB`], each sampled at its own
/// midpoint, until the camera ray is spent. False when the ray stops.
#[inline(always)]
pub(super) fn visit_piece<C: CameraPieces>(c: &mut C, pc: &Piece) -> bool {
    c.count();
    let med = c.sample(pc.mid);
    let tau = C::tau(&med, pc.t1 - pc.t0);
    if !(tau > TAU_SUB && tau.is_finite()) {
        return c.piece(pc.t0, pc.t1, med, (pc.cell, pc.sub));
    }
    // At most 2²⁰ sub-pieces (a sub-piece stays longer than the rounding of t), and a sub-piece
    // that rounds to nothing takes the rest of the piece.
    let n = (tau / TAU_SUB).ceil().min(MAX_SUB_PIECES);
    let len = (pc.t1 - pc.t0) / n;
    let mut j = 0.0;
    let mut med = Some(med);
    while j < n {
        let u = pc.t0 + j * len;
        let v = if j + 1.0 >= n { pc.t1 } else { pc.t0 + (j + 1.0) * len };
        let (v, last) = if v > u { (v, j + 1.0 >= n) } else { (pc.t1, true) };
        let m = match med.take() {
            Some(m) => m,
            None => c.sample(0.5 * (u + v)),
        };
        let sub = if j == 0.0 { pc.sub } else { rng::hash(&[pc.sub, j as u64]) };
        if !c.piece(u, v, m, (pc.cell, sub)) {
            // Stopped at the cutoff (not killed by roulette): the rest of the piece is
            // integrated in one go, so a piece that absorbs everything still does.
            if !c.spent() && v < pc.t1 {
                let rest = rng::hash(&[pc.sub, n as u64]);
                c.piece(v, pc.t1, m, (pc.cell, rest));
            }
            return false;
        }
        if c.spent() {
            return false;
        }
        if last {
            break;
        }
        j += 1.0;
    }
    true
}

/// The general camera march's pieces: every medium through its sampler, RGB throughout.
struct GeneralPieces<'x, 'a> {
    tracer: &'x mut Tracer<'a>,
    ctx: &'x PieceCtx<'x>,
    acc: &'x mut Acc,
    rec: &'x mut RayRecord,
    scat: &'x mut Vec<(DVec3, usize)>,
    light_src: &'x mut [DVec3],
}

impl CameraPieces for GeneralPieces<'_, '_> {
    type Med = PieceMedia;
    #[inline]
    fn sample(&mut self, x: f64) -> PieceMedia {
        self.tracer.sample_media(self.ctx, x, self.scat)
    }
    #[inline]
    fn tau(med: &PieceMedia, delta: f64) -> f64 {
        (med.sig_vis + med.sig_hold).max_element() * delta
    }
    #[inline]
    fn piece(&mut self, u: f64, v: f64, med: PieceMedia, key: (i64, u64)) -> bool {
        self.tracer.piece(self.ctx, self.acc, self.rec, self.scat, self.light_src, u, v, med, key)
    }
    #[inline]
    fn spent(&self) -> bool {
        self.acc.t == DVec3::ZERO
    }
    #[inline]
    fn count(&mut self) {
        self.acc.pieces += 1;
    }
}

/// Pieces of optical depth (largest channel) above this take the shadow transmittance toward each
/// light as an exponential through its values at the piece's two ends, integrated in closed form
/// against the piece's own transmittance; thinner pieces take it at the midpoint (second order).
pub const TAU_THIN: f64 = 0.2;
/// Pieces thicker than this optical depth are cut into sub-pieces of at most this depth (each
/// sampled at its own midpoint), so the shadow at a sub-piece's far end is never cut off while the
/// camera ray still sees it.
pub const TAU_SUB: f64 = 4.0;
/// Most sub-pieces one piece is cut into.
const MAX_SUB_PIECES: f64 = (1u64 << 20) as f64;

/// `(1 − e^{−x})/x`, 1 at 0, for any x (negative too).
#[inline]
fn phi(x: f64) -> f64 {
    if x.abs() < 1e-12 { 1.0 - 0.5 * x } else { -(-x).exp_m1() / x }
}

/// Mean of the shadow transmittance over a piece of optical depth `tau`, weighted by the piece's own
/// transmittance `e^{−τ s}` (s ∈ [0, 1] across the piece), for a shadow transmittance that is the
/// exponential through `a` (at the near end) and `b` (at the far end):
/// `a·φ(τ + ln(a/b)) / φ(τ)` with `φ(x) = (1 − e^{−x})/x`; exact for a homogeneous medium lit through
/// a homogeneous medium. An end that is 0 (blocked or cut off) makes the model linear instead. The
/// result always lies between `a` and `b`.
#[inline]
pub fn exp_shadow_mean(a: f64, b: f64, tau: f64) -> f64 {
    let (lo, hi) = (a.min(b), a.max(b));
    if a == b || !(tau >= 0.0) {
        return a;
    }
    if !tau.is_finite() {
        return a;
    }
    let m = if lo > 0.0 {
        a * phi(tau + (a / b).ln()) / phi(tau)
    } else {
        // Mean position under the weight e^{−τ s}: 1/τ − 1/(e^τ − 1) (→ 1/2 as τ → 0).
        let s = if tau < 1e-6 { 0.5 - tau / 12.0 } else { 1.0 / tau - 1.0 / tau.exp_m1() };
        a + (b - a) * s
    };
    if m.is_nan() { a } else { m.clamp(lo, hi) }
}

/// Visible opacity of a piece per channel: `σt_visible · (1 − T_seg)/σt`, and for an infinitely
/// dense channel the visible share of `1 − T_seg` (never Inf·0).
#[inline]
fn visible_opacity(sig_vis: DVec3, sig: DVec3, tseg: DVec3, f: DVec3) -> DVec3 {
    let one = |v: f64, s: f64, t: f64, f: f64| -> f64 {
        if s.is_finite() {
            let o = v * f;
            if o.is_nan() { 0.0 } else { o }
        } else if v.is_infinite() {
            1.0 - t
        } else {
            0.0
        }
    };
    DVec3::new(one(sig_vis.x, sig.x, tseg.x, f.x), one(sig_vis.y, sig.y, tseg.y, f.y), one(sig_vis.z, sig.z, tseg.z, f.z))
}

/// The ray and per-ray constants a piece needs.
struct PieceCtx<'r> {
    ray: &'r Ray,
    clips: &'r [Option<(f64, f64)>],
    seed: u64,
    want_lights: bool,
}

/// Summed coefficients of every medium at a piece's midpoint `x`.
#[derive(Clone, Copy)]
struct PieceMedia {
    x: f64,
    sig_vis: DVec3,
    sig_hold: DVec3,
    emis: DVec3,
}

/// What a camera ray has accumulated so far.
struct Acc {
    t: DVec3,
    l: DVec3,
    a: DVec3,
    pieces: u64,
    shadow_pieces: u64,
}

pub(super) const TAG_SHADOW_JITTER: u64 = 0x5348_4144;
pub(super) const TAG_ROULETTE: u64 = 0x5252_0001;
pub(super) const TAG_SHADOW_ROULETTE: u64 = 0x5252_0002;
const TAG_SURFACE_SHADOW: u64 = 0x5355_5246;
pub(super) const TAG_END_SHADOW: u64 = 0x454E_4453;

/// Checked scene plus settings; hands out per-thread tracers.
pub struct Integrator<'s> {
    scene: &'s Scene,
    settings: RenderSettings,
    lighting: Vec<Option<LightCache>>,
    progress: &'s dyn crate::progress::Observer,
    /// Tracers may take the fog fast path (`render::fog_fast`) where it applies.
    fast_fog: bool,
}

impl<'s> Integrator<'s> {
    /// Validate `settings` and the scene's lights and materials.
    pub fn new(scene: &'s Scene, settings: &RenderSettings) -> Result<Self, RenderError> {
        settings.validate()?;
        for l in &scene.lights {
            l.validate()?;
        }
        for m in &scene.media {
            m.material().validate()?;
        }
        if scene.lighting.len() > scene.lights.len() {
            return Err(invalid(
                "lighting",
                format!("{} strategies for {} lights", scene.lighting.len(), scene.lights.len()),
            ));
        }
        for s in &scene.lighting {
            s.validate()?;
        }
        for p in &settings.passes {
            if let Pass::Light(k) = p
                && *k >= scene.lights.len()
            {
                return Err(invalid(
                    "pass",
                    format!("{} names light {} but the scene has {} light(s)", p.name(), k + 1, scene.lights.len()),
                ));
            }
        }
        for m in &scene.media {
            if let Some((lo, hi)) = m.world_bounds()
                && lo.cmple(hi).all()
            {
                check_reach(settings, (hi - lo).length())?;
            }
        }
        Ok(Integrator { scene, settings: settings.clone(), lighting: Vec::new(), progress: &crate::progress::Silent, fast_fog: true })
    }

    /// Check that rays starting at `ws_origin` can reach every medium in at most
    /// [`MAX_STEPS_PER_RAY`] steps (camera and shadow), so lattice indices stay exact.
    pub fn check_origin(&self, ws_origin: DVec3) -> Result<(), RenderError> {
        for m in &self.scene.media {
            if let Some((lo, hi)) = m.world_bounds()
                && lo.cmple(hi).all()
            {
                let far = crate::geom::box_corners(lo, hi).iter().map(|c| (*c - ws_origin).length()).fold(0.0, f64::max);
                check_reach(&self.settings, far)?;
            }
        }
        Ok(())
    }
    /// The scene.
    pub fn scene(&self) -> &'s Scene {
        self.scene
    }
    /// Report the precomputed lighting's progress to `progress` (default: nowhere).
    pub fn with_progress(mut self, progress: &'s dyn crate::progress::Observer) -> Self {
        self.progress = progress;
        self
    }
    /// Where progress goes.
    pub fn progress(&self) -> &'s dyn crate::progress::Observer {
        self.progress
    }
    /// Build the precomputed lighting of every light whose strategy is not brute force (tracers
    /// handed out afterwards use it); returns what each cost.
    pub fn precompute_lighting(&mut self) -> Result<Vec<LightingStats>, RenderError> {
        self.lighting.clear();
        let (caches, stats) = super::lighting::build_all(self)?;
        self.lighting = caches;
        Ok(stats)
    }
    /// The settings in use.
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }
    /// Let tracers handed out afterwards take the fog fast path where it applies (the default; its
    /// samples equal the general path's bit for bit), or force the general path (`false`), for
    /// comparisons.
    pub fn set_fast_fog(&mut self, on: bool) {
        self.fast_fog = on;
    }

    /// The fog fast path's state for a tracer, when the scene is one static affine fog volume it
    /// reads (see `render::fog_fast`), with skipping on, brute-force lights only and no surfaces
    /// or holdouts.
    fn fog_fast(&self) -> Option<super::fog_fast::FogFast<'_>> {
        let sc = self.scene;
        let brute = (0..sc.lights.len()).all(|i| self.lighting.get(i).is_none_or(Option::is_none));
        if !(self.fast_fog && self.settings.empty_space_skipping && brute && sc.media.len() == 1) {
            return None;
        }
        if !(sc.surfaces.is_empty() && sc.holdout.is_none() && sc.shadow_holdouts.is_empty()) {
            return None;
        }
        let vox = sc.media[0].voxel_volume()?.fog_voxels()?;
        Some(super::fog_fast::FogFast::new(vox, &sc.lights, &self.settings))
    }

    /// A tracer (owns per-thread samplers and scratch buffers).
    pub fn tracer(&self) -> Tracer<'_> {
        Tracer {
            fast: self.fog_fast(),
            scene: self.scene,
            settings: &self.settings,
            samplers: self.scene.media.iter().map(|m| m.sampler()).collect(),
            surfaces: self.scene.surfaces.iter().map(|s| s.sampler()).collect(),
            holdouts: super::holdout::HoldoutTracer::new(&self.scene.shadow_holdouts),
            clips: Vec::new(),
            ends: Vec::new(),
            live: Vec::new(),
            s_clips: Vec::new(),
            s_ends: Vec::new(),
            s_live: Vec::new(),
            scat: Vec::new(),
            light_src: vec![DVec3::ZERO; self.scene.lights.len()],
            light_reads: (0..self.scene.lights.len())
                .map(|i| CacheReader::new(self.lighting.get(i).and_then(|c| c.as_ref())))
                .collect(),
            end_shadow: vec![(f64::NAN, DVec3::ZERO); self.scene.lights.len()],
        }
    }
}

/// Per-thread ray integrator.
pub struct Tracer<'a> {
    /// The fog fast path, when it applies to the scene.
    fast: Option<super::fog_fast::FogFast<'a>>,
    scene: &'a Scene,
    settings: &'a RenderSettings,
    samplers: Vec<Box<dyn MediumSampler + 'a>>,
    surfaces: Vec<SurfaceSampler<'a>>,
    holdouts: super::holdout::HoldoutTracer<'a>,
    clips: Vec<Option<(f64, f64)>>,
    ends: Vec<f64>,
    live: Vec<(f64, f64)>,
    s_clips: Vec<Option<(f64, f64)>>,
    s_ends: Vec<f64>,
    s_live: Vec<(f64, f64)>,
    scat: Vec<(DVec3, usize)>,
    light_src: Vec<DVec3>,
    light_reads: Vec<CacheReader<'a>>,
    /// Per light, the last thick-piece end (ray parameter) and its shadow transmittance.
    end_shadow: Vec<(f64, DVec3)>,
}

/// Bounds, breakpoints and live intervals of a ray against every medium.
fn prepare(
    scene: &Scene,
    ray: &Ray,
    skipping: bool,
    clips: &mut Vec<Option<(f64, f64)>>,
    ends: &mut Vec<f64>,
    live: &mut Vec<(f64, f64)>,
) {
    clips.clear();
    ends.clear();
    live.clear();
    for m in &scene.media {
        let c = m.clip(ray);
        if let Some((a, b)) = c {
            ends.push(a);
            ends.push(b);
            if skipping {
                m.occupied_intervals(ray, a, b, live);
            } else {
                live.push((a, b));
            }
        }
        clips.push(c);
    }
    ends.sort_by(f64::total_cmp);
    merge(live);
}

impl Tracer<'_> {
    /// True when this tracer takes the fog fast path for rays that ask for nothing else
    /// (`render::fog_fast`).
    pub fn uses_fast_fog(&self) -> bool {
        self.fast.is_some()
    }

    /// Integrate `ray` with lattice jitter `jitter` ∈ [0,1) and `seed` for the shadow jitter and
    /// roulette decisions.
    pub fn trace(&mut self, ray: &Ray, jitter: f64, seed: u64) -> RaySample {
        self.trace_into(ray, jitter, seed, &mut RayRecord::default())
    }

    /// [`Tracer::trace`], also filling what `rec` asks for (depth, per-light radiance, pieces);
    /// `rec` is reset first.
    pub fn trace_into(&mut self, ray: &Ray, jitter: f64, seed: u64, rec: &mut RayRecord) -> RaySample {
        let st = self.settings;
        rec.reset();
        // Nothing asked besides the sample: the fog fast path, where it applies (the same bits).
        if let Some(ff) = &mut self.fast
            && rec.depth_threshold.is_none()
            && rec.per_light.is_empty()
            && rec.segments.is_none()
            && rec.holdout.is_none()
        {
            return ff.trace(ray, jitter, seed);
        }
        let want_lights = rec.per_light.len() == self.scene.lights.len() && !rec.per_light.is_empty();
        // Opaque surfaces end the ray at the nearest hit; the volumes in front are integrated.
        let hit = self.nearest_surface(ray);
        // Surfaces only, none hit: nothing to march or shade (what the full path gives then).
        if hit.is_none() && self.scene.media.is_empty() {
            return RaySample { radiance: DVec3::ZERO, transmittance: DVec3::ONE, alpha: 0.0, pieces: 0, shadow_pieces: 0 };
        }
        let mut light_src = std::mem::take(&mut self.light_src);
        let clipped;
        let ray = match &hit {
            Some((_, h)) => {
                clipped = Ray { t_max: h.t, ..*ray };
                &clipped
            }
            None => ray,
        };
        for s in self.samplers.iter_mut() {
            s.begin_ray(ray, st.column_walk);
        }
        let mut clips = std::mem::take(&mut self.clips);
        let mut ends = std::mem::take(&mut self.ends);
        let mut live = std::mem::take(&mut self.live);
        let mut scat = std::mem::take(&mut self.scat);
        // One medium with skipping: its occupancy is walked lazily (`march_live`), not collected here.
        let lazy = st.empty_space_skipping && self.scene.media.len() == 1;
        prepare(self.scene, ray, st.empty_space_skipping && !lazy, &mut clips, &mut ends, &mut live);
        let scene = self.scene;

        let mut acc = Acc { t: DVec3::ONE, l: DVec3::ZERO, a: DVec3::ZERO, pieces: 0, shadow_pieces: 0 };
        self.end_shadow.iter_mut().for_each(|e| e.0 = f64::NAN);
        let ctx = PieceCtx { ray, clips: &clips, seed, want_lights };
        let mut march = GeneralPieces { tracer: &mut *self, ctx: &ctx, acc: &mut acc, rec: &mut *rec, scat: &mut scat, light_src: &mut light_src };
        let mut visit = |pc: &Piece| visit_piece(&mut march, pc);
        march_live(scene, ray, lazy, &clips, &mut live, &ends, st.step, jitter, &mut visit);
        let Acc { t, mut l, mut a, pieces, mut shadow_pieces } = acc;

        self.clips = clips;
        self.ends = ends;
        self.live = live;
        self.scat = scat;
        if let Some((i, h)) = hit
            && t != DVec3::ZERO
        {
            let per_light = if want_lights { Some(&mut light_src[..]) } else { None };
            let (c, n) = self.shade_surface(i, &h, ray, seed, per_light);
            shadow_pieces += n;
            // A holdout in front of the hit scales its colour and opacity (exactly 1 without one).
            let hold = rec.holdout.as_ref().map_or(1.0, |ho| ho.at(h.t));
            let t = t * hold;
            l += t * c;
            let a_before = a;
            a += t; // the surface is opaque: the remaining transmittance becomes opacity
            if want_lights {
                for (acc, c) in rec.per_light.iter_mut().zip(&light_src) {
                    *acc += t * *c;
                }
            }
            if let Some(thr) = rec.depth_threshold
                && rec.depth.is_none()
                && a.element_sum() / 3.0 >= thr.min(a_before.element_sum() / 3.0 + 1e-12)
            {
                rec.depth = Some(h.t);
            }
            if let Some(segs) = &mut rec.segments {
                segs.push(Segment { t0: h.t, t1: h.t, radiance: c * hold, opacity: DVec3::splat(hold), transmittance: DVec3::ZERO });
            }
        }
        self.light_src = light_src;
        let l = l.max(DVec3::ZERO);
        RaySample {
            radiance: l,
            transmittance: t,
            alpha: ((a.x + a.y + a.z) / 3.0).clamp(0.0, 1.0),
            pieces,
            shadow_pieces,
        }
    }

    /// Coefficients of every medium at ray parameter `x`: visible σt, holdout σt, emission; the
    /// scattering media are listed in `scat`.
    fn sample_media(&mut self, ctx: &PieceCtx<'_>, x: f64, scat: &mut Vec<(DVec3, usize)>) -> PieceMedia {
        let p = ctx.ray.at(x);
        let mut m = PieceMedia { x, sig_vis: DVec3::ZERO, sig_hold: DVec3::ZERO, emis: DVec3::ZERO };
        scat.clear();
        for (i, medium) in self.scene.media.iter().enumerate() {
            match ctx.clips[i] {
                Some((ta, tb)) if ta <= x && x <= tb => {}
                _ => continue,
            }
            let s = self.samplers[i].sample_along(x, p, ctx.ray.time);
            if s.is_empty() {
                continue;
            }
            if medium.material().holdout {
                m.sig_hold += s.sigma_t;
            } else {
                m.sig_vis += s.sigma_t;
                m.emis += s.emission;
                if s.sigma_s.cmpgt(DVec3::ZERO).any() {
                    scat.push((s.sigma_s, i));
                }
            }
        }
        m
    }

    /// Shadow transmittance toward light `li` from ray parameter `x` (an end of a thick piece),
    /// cached so that the next piece, which starts there, reuses it.
    fn end_shadow(&mut self, ctx: &PieceCtx<'_>, li: usize, x: f64, scat: &[(DVec3, usize)], n: &mut u64) -> DVec3 {
        if self.end_shadow[li].0 == x {
            return self.end_shadow[li].1;
        }
        let p = ctx.ray.at(x);
        let tl = match self.scene.lights[li].sample(p) {
            None => DVec3::ZERO,
            Some(ls) => match self.light_reads[li].transmittance(p, scat) {
                Some(t) => t,
                None => {
                    let key = [ctx.seed, x.to_bits(), TAG_END_SHADOW, li as u64];
                    let (t, k) = self.shadow(p, ls.to_light, ls.distance, ctx.ray.time, key);
                    *n += k;
                    t
                }
            },
        };
        self.end_shadow[li] = (x, tl);
        tl
    }

    /// Integrate the homogeneous piece `[u, v]` with coefficients `med` (sampled at its midpoint)
    /// into `acc`; `key` is its lattice cell and sub-piece index. Returns false when the ray stops.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    fn piece(
        &mut self,
        ctx: &PieceCtx<'_>,
        acc: &mut Acc,
        rec: &mut RayRecord,
        scat: &[(DVec3, usize)],
        light_src: &mut [DVec3],
        u: f64,
        v: f64,
        med: PieceMedia,
        key: (i64, u64),
    ) -> bool {
        let st = self.settings;
        let PieceMedia { x: mid, sig_vis, sig_hold, emis } = med;
        let sig = sig_vis + sig_hold;
        if sig == DVec3::ZERO && emis == DVec3::ZERO {
            return true;
        }
        let delta = v - u;
        let (tseg, f) = segment_weights_rgb(sig, delta);
        // Holdouts scale what the piece adds (radiance, opacity), never its transmittance.
        let f = match &rec.holdout { Some(h) => f * h.piece(u, v, tseg), None => f };
        // Thick pieces: the shadow transmittance is an exponential through its values at the ends.
        let thick = sig.max_element() * delta > TAU_THIN;
        let mut src = emis;
        if ctx.want_lights {
            light_src.iter_mut().for_each(|l| *l = DVec3::ZERO);
        }
        if !scat.is_empty() {
            let p = ctx.ray.at(mid);
            for li in 0..self.scene.lights.len() {
                let Some(ls) = self.scene.lights[li].sample(p) else { continue };
                let tl = if thick {
                    let mut n = 0;
                    let a = self.end_shadow(ctx, li, u, scat, &mut n);
                    let b = self.end_shadow(ctx, li, v, scat, &mut n);
                    acc.shadow_pieces += n;
                    exp_shadow_mean_rgb(a, b, sig * delta)
                } else {
                    let k = [ctx.seed, key.0 as u64, key.1, li as u64];
                    match self.light_reads[li].transmittance(p, scat) {
                        Some(t) => t,
                        None => {
                            let (t, n) = self.shadow(p, ls.to_light, ls.distance, ctx.ray.time, k);
                            acc.shadow_pieces += n;
                            t
                        }
                    }
                };
                if tl == DVec3::ZERO {
                    continue;
                }
                let cos = ls.to_light.dot(ctx.ray.dir);
                let e = ls.irradiance * tl;
                for &(ss, i) in scat.iter() {
                    let c = ss * self.scene.media[i].material().phase.eval(cos) * e;
                    src += c;
                    if ctx.want_lights {
                        light_src[li] += c;
                    }
                }
            }
        }
        let t = acc.t;
        // An infinite source over an infinitely dense piece (inf · 0) contributes nothing.
        let dl = t * src * f;
        acc.l += DVec3::select(dl.is_nan_mask(), DVec3::ZERO, dl);
        let op = visible_opacity(sig_vis, sig, tseg, f);
        let a_before = acc.a;
        acc.a += t * op;
        if ctx.want_lights {
            for (a, c) in rec.per_light.iter_mut().zip(light_src.iter()) {
                let d = t * *c * f;
                *a += DVec3::select(d.is_nan_mask(), DVec3::ZERO, d);
            }
        }
        if let Some(thr) = rec.depth_threshold
            && rec.depth.is_none()
        {
            let (m0, m1) = (a_before.element_sum() / 3.0, acc.a.element_sum() / 3.0);
            if m1 >= thr && m1 > m0 {
                let w = ((thr - m0) / (m1 - m0)).clamp(0.0, 1.0);
                rec.depth = Some(u + w * delta);
            }
        }
        if let Some(segs) = &mut rec.segments {
            let own = src * f;
            segs.push(Segment {
                t0: u,
                t1: v,
                radiance: DVec3::select(own.is_nan_mask(), DVec3::ZERO, own),
                opacity: op,
                transmittance: tseg,
            });
        }
        if sig == DVec3::ZERO {
            return true;
        }
        acc.t *= tseg;
        if acc.t.max_element() < st.min_transmittance {
            match st.roulette {
                Some(q) if rng::unit(rng::hash(&[ctx.seed, key.0 as u64, key.1, TAG_ROULETTE])) < q => {
                    acc.t /= q;
                }
                Some(_) => {
                    acc.t = DVec3::ZERO;
                    return false;
                }
                None => return false,
            }
        }
        true
    }

    /// Nearest surface hit along `ray` (index of the surface and the hit), if any.
    fn nearest_surface(&mut self, ray: &Ray) -> Option<(usize, SurfaceHit)> {
        if self.surfaces.is_empty() {
            return None;
        }
        let mut best: Option<(usize, f64)> = None;
        let mut r = *ray;
        for (i, s) in self.surfaces.iter_mut().enumerate() {
            if let Some(t) = s.intersect_t(&r) {
                best = Some((i, t));
                r.t_max = t;
            }
        }
        let (i, t) = best?;
        let ws_p = ray.at(t);
        let ws_n = self.surfaces[i].normal(ws_p);
        Some((i, SurfaceHit { t, ws_p, ws_n }))
    }

    /// Colour of hit `h` on surface `i` seen along `ray`, and the shadow pieces its lighting cost;
    /// `per_light`, when given, receives each light's share of a diffuse surface's colour.
    fn shade_surface(&mut self, i: usize, h: &SurfaceHit, ray: &Ray, seed: u64, mut per_light: Option<&mut [DVec3]>) -> (DVec3, u64) {
        let surf = &self.scene.surfaces[i];
        if let Some(pl) = per_light.as_deref_mut() {
            pl.iter_mut().for_each(|l| *l = DVec3::ZERO);
        }
        let SurfaceShader::Diffuse { color } = *surf.shader() else {
            return (surf.shade_unlit(h, ray.dir), 0);
        };
        // Leave the surface by a tenth of a voxel on the lit side so it does not shadow itself.
        let lift = 0.1 * surf.min_voxel_length();
        let mut e = DVec3::ZERO;
        let mut n = 0u64;
        for li in 0..self.scene.lights.len() {
            let Some(ls) = self.scene.lights[li].sample(h.ws_p) else { continue };
            let cos = h.ws_n.dot(ls.to_light);
            if !(cos > 0.0) {
                continue;
            }
            let p = h.ws_p + h.ws_n * lift;
            let key = [seed, TAG_SURFACE_SHADOW, i as u64, li as u64];
            let (tl, k) = self.shadow(p, ls.to_light, ls.distance, ray.time, key);
            n += k;
            e += ls.irradiance * cos * tl;
            if let Some(pl) = per_light.as_deref_mut() {
                pl[li] = color * (ls.irradiance * cos * tl);
            }
        }
        (color * e, n)
    }

    /// Transmittance (RGB) from `p` toward a light `dist` away along unit `dir` at time `time`, and
    /// pieces visited. Zero when a surface, or a holdout of [`Scene::shadow_holdouts`], lies in
    /// between.
    pub(crate) fn shadow(&mut self, p: DVec3, dir: DVec3, dist: f64, time: f64, key: [u64; 4]) -> (DVec3, u64) {
        let st = self.settings;
        let ray = Ray { origin: p, dir, t_min: 0.0, t_max: dist, time };
        if self.surfaces.iter_mut().any(|s| s.intersect_t(&ray).is_some()) {
            return (DVec3::ZERO, 0);
        }
        if !self.holdouts.is_empty() && self.holdouts.first_hit(&ray).is_some() {
            return (DVec3::ZERO, 0);
        }
        let mut clips = std::mem::take(&mut self.s_clips);
        let mut ends = std::mem::take(&mut self.s_ends);
        let mut live = std::mem::take(&mut self.s_live);
        let scene = self.scene;
        // One medium on the ray with empty-space skipping: walk its occupancy lazily, merging
        // touching pieces as `prepare` would, so the march stops at the cutoff without first
        // collecting the live intervals of the whole ray. Same intervals, same pieces.
        clips.clear();
        ends.clear();
        live.clear();
        for (m, s) in scene.media.iter().zip(self.samplers.iter_mut()) {
            let c = m.clip(&ray);
            if let Some((a, b)) = c {
                ends.push(a);
                ends.push(b);
                s.begin_shadow(&ray);
            }
            clips.push(c);
        }
        ends.sort_by(f64::total_cmp);
        let mut only = None;
        if st.empty_space_skipping && clips.iter().filter(|c| c.is_some()).count() == 1 {
            only = clips.iter().position(Option::is_some);
        }
        let jitter = rng::unit(rng::hash(&[key[0], key[1], key[2], key[3], TAG_SHADOW_JITTER]));
        let mut t = DVec3::ONE;
        let mut n = 0u64;
        let samplers = &mut self.samplers;
        let clips_ref = &clips;
        let mut piece = |pc: &Piece| -> bool {
            n += 1;
            let mut sig = DVec3::ZERO;
            for (i, clip) in clips_ref.iter().enumerate() {
                match *clip {
                    Some((ta, tb)) if ta <= pc.mid && pc.mid <= tb => {}
                    _ => continue,
                }
                sig += samplers[i].sigma_t_shadow(&ray, pc.mid);
            }
            if sig == DVec3::ZERO {
                return true;
            }
            let delta = pc.t1 - pc.t0;
            t *= segment_transmittance(sig, delta);
            if t.max_element() < st.min_transmittance {
                let h = rng::hash(&[key[0], key[1], key[2], key[3], pc.cell as u64, pc.sub, TAG_SHADOW_ROULETTE]);
                match st.roulette {
                    Some(q) if rng::unit(h) < q => t /= q,
                    _ => {
                        t = DVec3::ZERO;
                        return false;
                    }
                }
            }
            true
        };
        let lazy = only.and_then(|i| {
            let clip = clips[i].expect("the one clipped medium");
            for_each_piece_lazy(&*scene.media[i], &ray, clip, &ends, st.shadow_step, jitter, &mut piece)
        });
        if lazy.is_none() {
            for (m, c) in scene.media.iter().zip(&clips) {
                if let Some((a, b)) = *c {
                    if st.empty_space_skipping {
                        m.occupied_intervals(&ray, a, b, &mut live);
                    } else {
                        live.push((a, b));
                    }
                }
            }
            merge(&mut live);
            for_each_piece(&live, &ends, st.shadow_step, jitter, &mut piece);
        }
        self.s_clips = clips;
        self.s_ends = ends;
        self.s_live = live;
        (t, n)
    }
}

/// True when the three channels hold the same bits (a grey coefficient): per-channel work is then
/// done once and splatted, which gives the same bits as doing it three times.
#[inline(always)]
fn grey(v: DVec3) -> bool {
    v.x.to_bits() == v.y.to_bits() && v.y.to_bits() == v.z.to_bits()
}

/// [`segment_weights`] per RGB channel: `(T_seg, (1 − T_seg)/σ)`, bit for bit, computed once for
/// a grey `sigma` (1/world unit) over `delta` world units.
#[inline]
fn segment_weights_rgb(sigma: DVec3, delta: f64) -> (DVec3, DVec3) {
    if grey(sigma) {
        let (t, f) = segment_weights(sigma.x, delta);
        return (DVec3::splat(t), DVec3::splat(f));
    }
    let (tx, fx) = segment_weights(sigma.x, delta);
    let (ty, fy) = segment_weights(sigma.y, delta);
    let (tz, fz) = segment_weights(sigma.z, delta);
    (DVec3::new(tx, ty, tz), DVec3::new(fx, fy, fz))
}

/// `T_seg = exp(−σ·δ)` per RGB channel, the first half of [`segment_weights`] bit for bit without
/// the `(1 − T_seg)/σ` it also forms (shadow rays need only the transmittance); once for a grey
/// `sigma` (1/world unit) over `delta` world units.
#[inline]
fn segment_transmittance(sigma: DVec3, delta: f64) -> DVec3 {
    let one = |s: f64| {
        let tau = s * delta;
        if !(tau > 0.0) {
            1.0
        } else if tau == f64::INFINITY {
            0.0
        } else {
            (-tau).exp()
        }
    };
    if grey(sigma) { DVec3::splat(one(sigma.x)) } else { DVec3::new(one(sigma.x), one(sigma.y), one(sigma.z)) }
}

/// [`exp_shadow_mean`] per RGB channel (ends `a`, `b`, optical depths `tau`), computed once when
/// all three are grey; the same bits either way.
#[inline]
fn exp_shadow_mean_rgb(a: DVec3, b: DVec3, tau: DVec3) -> DVec3 {
    if grey(a) && grey(b) && grey(tau) {
        return DVec3::splat(exp_shadow_mean(a.x, b.x, tau.x));
    }
    DVec3::new(exp_shadow_mean(a.x, b.x, tau.x), exp_shadow_mean(a.y, b.y, tau.y), exp_shadow_mean(a.z, b.z, tau.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::rng::test_uniform as next;
    use crate::render::medium::{Material, MediumSample};

    /// A medium whose lazy walk hands out fixed intervals (touching, overlapping, with gaps).
    struct Intervals {
        material: Material,
        live: Vec<(f64, f64)>,
    }
    struct Empty;
    impl MediumSampler for Empty {
        fn sample(&mut self, _: DVec3, _: f64) -> MediumSample {
            MediumSample::default()
        }
    }
    impl Medium for Intervals {
        fn material(&self) -> &Material {
            &self.material
        }
        fn clip(&self, _: &Ray) -> Option<(f64, f64)> {
            Some((0.0, 100.0))
        }
        fn walk_occupied(&self, _: &Ray, _: f64, _: f64, f: &mut dyn FnMut(f64, f64) -> bool) -> Option<bool> {
            Some(self.live.iter().all(|&(a, b)| f(a, b)))
        }
        fn sampler(&self) -> Box<dyn MediumSampler + '_> {
            Box::new(Empty)
        }
    }

    #[test]
    fn the_streamed_lazy_walk_visits_the_pieces_of_the_merged_intervals_and_stops_with_f() {
        let ray = Ray { origin: DVec3::ZERO, dir: DVec3::X, t_min: 0.0, t_max: 100.0, time: 0.0 };
        let mut s = 7u64;
        for case in 0..300 {
            // Intervals in order: each starts before, at or after the previous end.
            let mut live = Vec::new();
            let mut x = 3.0 * next(&mut s);
            for _ in 0..1 + case % 12 {
                let y = x + 4.0 * next(&mut s) + if case % 5 == 0 { 0.0 } else { 1e-3 };
                live.push((x, y));
                x = match (next(&mut s) * 3.0) as u32 {
                    0 => y,
                    1 => y - 0.3 * (y - x) * next(&mut s),
                    _ => y + 3.0 * next(&mut s),
                };
            }
            let mut ends: Vec<f64> = (0..(case % 6)).map(|_| 40.0 * next(&mut s)).collect();
            ends.sort_by(f64::total_cmp);
            let (step, jitter) = (0.05 + next(&mut s), next(&mut s));
            let mut merged = live.clone();
            merge(&mut merged);
            let mut want = Vec::new();
            for_each_piece(&merged, &ends, step, jitter, |p| {
                want.push((p.t0.to_bits(), p.t1.to_bits(), p.mid.to_bits(), p.cell, p.sub));
                true
            });
            let m = Intervals { material: Material::default(), live };
            let mut got = Vec::new();
            let r = for_each_piece_lazy(&m, &ray, (0.0, 100.0), &ends, step, jitter, &mut |p: &Piece| {
                got.push((p.t0.to_bits(), p.t1.to_bits(), p.mid.to_bits(), p.cell, p.sub));
                true
            });
            assert_eq!(r, Some(true));
            assert_eq!(got, want, "case {case}");
            // Stopping after k pieces visits exactly the first k.
            let k = want.len() / 2;
            let mut got = Vec::new();
            let r = for_each_piece_lazy(&m, &ray, (0.0, 100.0), &ends, step, jitter, &mut |p: &Piece| {
                got.push((p.t0.to_bits(), p.t1.to_bits(), p.mid.to_bits(), p.cell, p.sub));
                got.len() < k.max(1)
            });
            if !want.is_empty() {
                assert_eq!(r, Some(false));
                assert_eq!(got[..], want[..k.max(1)], "case {case}");
            }
        }
    }
}
