//! Image error against a reference and the Pareto front of (time, error) points.

use crate::render::Image;

/// How far an image is from the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageError {
    /// Root mean square difference over every pixel and RGB channel (premultiplied radiance).
    pub rmse: f64,
    /// Largest absolute RGB difference of any pixel and channel.
    pub max_abs: f64,
    /// Relative RMS alpha error: `‖α − α_ref‖₂ / ‖α_ref‖₂` (0 when both are empty).
    pub alpha_rel: f64,
}

/// Errors of `img` against `reference`; `None` if the sizes differ.
pub fn image_error(img: &Image, reference: &Image) -> Option<ImageError> {
    if (img.width, img.height) != (reference.width, reference.height) {
        return None;
    }
    let (mut se, mut max_abs, mut sa, mut sr) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (p, q) in img.pixels.iter().zip(&reference.pixels) {
        for c in 0..3 {
            let d = (p[c] as f64 - q[c] as f64).abs();
            se += d * d;
            max_abs = max_abs.max(d);
        }
        let da = p[3] as f64 - q[3] as f64;
        sa += da * da;
        sr += q[3] as f64 * q[3] as f64;
    }
    let n = (img.pixels.len() * 3).max(1) as f64;
    let alpha_rel = if sr > 0.0 { (sa / sr).sqrt() } else if sa > 0.0 { f64::INFINITY } else { 0.0 };
    Some(ImageError { rmse: (se / n).sqrt(), max_abs, alpha_rel })
}

/// Indices of the points on the Pareto front of (time, error), both minimised, sorted by time.
///
/// A point is on the front when no other point is at least as fast and at least as accurate and
/// strictly better in one of the two. Points with a NaN coordinate are never on it.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len()).filter(|&i| !points[i].0.is_nan() && !points[i].1.is_nan()).collect();
    idx.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0).then(points[a].1.total_cmp(&points[b].1)));
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in idx {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn front_keeps_only_undominated_points() {
        // (time, error): 1 dominates 3; 0, 1, 2 trade off; 4 ties 1 in time but is worse.
        let pts = [(1.0, 5.0), (2.0, 2.0), (4.0, 1.0), (3.0, 3.0), (2.0, 2.5), (5.0, f64::NAN)];
        assert_eq!(pareto_front(&pts), vec![0, 1, 2]);
    }

    #[test]
    fn image_error_of_known_difference() {
        let mut a = Image::new(2, 1);
        let mut b = Image::new(2, 1);
        a.pixels[0] = [0.5, 0.0, 0.0, 1.0];
        b.pixels[0] = [0.0, 0.0, 0.0, 0.5];
        b.pixels[1] = [0.0, 0.0, 0.0, 0.5];
        let e = image_error(&a, &b).unwrap();
        assert!((e.rmse - (0.25f64 / 6.0).sqrt()).abs() < 1e-12);
        assert_eq!(e.max_abs, 0.5);
        // ‖(0.5, −0.5)‖ / ‖(0.5, 0.5)‖ = 1.
        assert!((e.alpha_rel - 1.0).abs() < 1e-12);
        assert!(image_error(&a, &Image::new(1, 2)).is_none());
    }
}
