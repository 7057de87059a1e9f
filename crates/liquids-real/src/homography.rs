//! Plane homographies: the normalised direct linear transform (Hartley), RANSAC over 4-point
//! samples, and Levenberg-Marquardt refinement of the reprojection error.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A point (pixels).
pub type Point = [f64; 2];

/// A 3 x 3 homography, row-major, mapping `from` points to `to` points.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Homography(pub [f64; 9]);

impl Homography {
    /// The identity.
    pub const IDENTITY: Homography = Homography([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);

    /// The image of `p`; `None` where it maps to infinity.
    pub fn apply(&self, p: Point) -> Option<Point> {
        let h = &self.0;
        let w = h[6] * p[0] + h[7] * p[1] + h[8];
        if w.abs() < 1e-12 {
            return None;
        }
        Some([
            (h[0] * p[0] + h[1] * p[1] + h[2]) / w,
            (h[3] * p[0] + h[4] * p[1] + h[5]) / w,
        ])
    }

    /// The inverse; `None` when singular.
    pub fn inverse(&self) -> Option<Homography> {
        let m = &self.0;
        let c = [
            m[4] * m[8] - m[5] * m[7],
            m[2] * m[7] - m[1] * m[8],
            m[1] * m[5] - m[2] * m[4],
            m[5] * m[6] - m[3] * m[8],
            m[0] * m[8] - m[2] * m[6],
            m[2] * m[3] - m[0] * m[5],
            m[3] * m[7] - m[4] * m[6],
            m[1] * m[6] - m[0] * m[7],
            m[0] * m[4] - m[1] * m[3],
        ];
        let det = m[0] * c[0] + m[1] * c[3] + m[2] * c[6];
        let scale = self.0.iter().map(|v| v * v).sum::<f64>().powf(1.5);
        if !det.is_finite() || det.abs() <= 1e-12 * scale {
            return None;
        }
        Some(Homography(c.map(|v| v / det)).normalised())
    }

    /// Scaled so that its entries have unit norm and `h[8] >= 0`.
    pub fn normalised(&self) -> Homography {
        let n = self.0.iter().map(|v| v * v).sum::<f64>().sqrt();
        let s = if self.0[8] < 0.0 { -n } else { n };
        Homography(self.0.map(|v| v / s))
    }

    /// `self` after `first` (`self * first`).
    pub fn after(&self, first: &Homography) -> Homography {
        let (a, b) = (&self.0, &first.0);
        let mut m = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                m[3 * i + j] = (0..3).map(|k| a[3 * i + k] * b[3 * k + j]).sum();
            }
        }
        Homography(m)
    }
}

/// Translates the centroid to the origin and scales the mean distance to sqrt(2).
fn normaliser(pts: &[Point]) -> Homography {
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
    let d = pts
        .iter()
        .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    let s = if d > 0.0 {
        std::f64::consts::SQRT_2 / d
    } else {
        1.0
    };
    Homography([s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0])
}

/// The eigenvector of the smallest eigenvalue of a symmetric 9 x 9 matrix (cyclic Jacobi).
fn smallest_eigenvector(mut a: [[f64; 9]; 9]) -> [f64; 9] {
    let mut v = [[0.0; 9]; 9];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..60 {
        let off: f64 = (0..9)
            .flat_map(|i| (0..9).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let diag: f64 = (0..9).map(|i| a[i][i] * a[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..9 {
            for q in p + 1..9 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..9 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..9 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let k = (0..9)
        .min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .unwrap_or(8);
    std::array::from_fn(|i| v[i][k])
}

/// The least-squares homography of 4 or more pairs by the normalised DLT; `None` when the
/// points are degenerate.
pub fn dlt(from: &[Point], to: &[Point]) -> Option<Homography> {
    if from.len() < 4 || from.len() != to.len() || !spread(from) || !spread(to) {
        return None;
    }
    let (tf, tt) = (normaliser(from), normaliser(to));
    let mut m = [[0.0; 9]; 9];
    for (p, q) in from.iter().zip(to) {
        let p = tf.apply(*p)?;
        let q = tt.apply(*q)?;
        let rows = [
            [
                -p[0],
                -p[1],
                -1.0,
                0.0,
                0.0,
                0.0,
                q[0] * p[0],
                q[0] * p[1],
                q[0],
            ],
            [
                0.0,
                0.0,
                0.0,
                -p[0],
                -p[1],
                -1.0,
                q[1] * p[0],
                q[1] * p[1],
                q[1],
            ],
        ];
        for r in &rows {
            for i in 0..9 {
                for j in 0..9 {
                    m[i][j] += r[i] * r[j];
                }
            }
        }
    }
    let h = Homography(smallest_eigenvector(m));
    let h = tt.inverse()?.after(&h).after(&tf).normalised();
    h.inverse()?;
    Some(h)
}

/// Whether the points span the plane (are not all on one line).
fn spread(p: &[Point]) -> bool {
    let n = p.len() as f64;
    let (mx, my) = (
        p.iter().map(|q| q[0]).sum::<f64>() / n,
        p.iter().map(|q| q[1]).sum::<f64>() / n,
    );
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for q in p {
        let (x, y) = (q[0] - mx, q[1] - my);
        a += x * x;
        b += x * y;
        c += y * y;
    }
    let tr = a + c;
    let det = a * c - b * b;
    // Smallest over largest eigenvalue of the scatter matrix.
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (hi, lo) = (tr / 2.0 + disc, tr / 2.0 - disc);
    hi > 0.0 && lo > 1e-6 * hi
}

/// Whether three points are (nearly) on a line, relative to their spread.
fn collinear(a: Point, b: Point, c: Point) -> bool {
    let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2))
        .max((c[0] - a[0]).powi(2) + (c[1] - a[1]).powi(2));
    cross.abs() <= 1e-3 * l
}

/// Whether no three of the points are collinear.
pub fn general_position(p: &[Point]) -> bool {
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            for k in j + 1..p.len() {
                if collinear(p[i], p[j], p[k]) {
                    return false;
                }
            }
        }
    }
    true
}

/// Reprojection error of each pair (pixels in the `to` image); infinite where a point maps to
/// infinity.
pub fn errors(h: &Homography, from: &[Point], to: &[Point]) -> Vec<f64> {
    from.iter()
        .zip(to)
        .map(|(p, q)| {
            h.apply(*p).map_or(f64::INFINITY, |m| {
                ((m[0] - q[0]).powi(2) + (m[1] - q[1]).powi(2)).sqrt()
            })
        })
        .collect()
}

/// Solves the `n x n` system `a x = b` by Gaussian elimination with partial pivoting.
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..n {
            let f = a[r][c] / a[c][c];
            for k in c..n {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| a[c][k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c][c];
    }
    Some(x)
}

/// Minimises the sum of squared reprojection errors in the `to` image over the homography
/// (Levenberg-Marquardt, the 8 entries other than the largest-magnitude one fixed at its value).
pub fn refine(h: &Homography, from: &[Point], to: &[Point]) -> Homography {
    let (tf, tt) = (normaliser(from), normaliser(to));
    let (Some(tt_inv), Some(tf_inv)) = (tt.inverse(), tf.inverse()) else {
        return *h;
    };
    // Work in normalised coordinates for conditioning.
    let from_n: Vec<Point> = from.iter().filter_map(|p| tf.apply(*p)).collect();
    let to_n: Vec<Point> = to.iter().filter_map(|p| tt.apply(*p)).collect();
    if from_n.len() != from.len() || to_n.len() != to.len() {
        return *h;
    }
    let mut g = tt.after(h).after(&tf_inv).normalised();
    let fixed = (0..9)
        .max_by(|&i, &j| g.0[i].abs().total_cmp(&g.0[j].abs()))
        .unwrap_or(8);
    let free: Vec<usize> = (0..9).filter(|&i| i != fixed).collect();
    let cost = |g: &Homography| -> f64 { errors(g, &from_n, &to_n).iter().map(|e| e * e).sum() };
    let mut c = cost(&g);
    let mut lambda = 1e-3;
    for _ in 0..100 {
        let mut jtj = vec![vec![0.0; 8]; 8];
        let mut jtr = vec![0.0; 8];
        for (p, q) in from_n.iter().zip(&to_n) {
            let m = &g.0;
            let w = m[6] * p[0] + m[7] * p[1] + m[8];
            let u = (m[0] * p[0] + m[1] * p[1] + m[2]) / w;
            let v = (m[3] * p[0] + m[4] * p[1] + m[5]) / w;
            let ju = [
                p[0] / w,
                p[1] / w,
                1.0 / w,
                0.0,
                0.0,
                0.0,
                -u * p[0] / w,
                -u * p[1] / w,
                -u / w,
            ];
            let jv = [
                0.0,
                0.0,
                0.0,
                p[0] / w,
                p[1] / w,
                1.0 / w,
                -v * p[0] / w,
                -v * p[1] / w,
                -v / w,
            ];
            for (jrow, r) in [(ju, u - q[0]), (jv, v - q[1])] {
                for (a, &i) in free.iter().enumerate() {
                    jtr[a] += jrow[i] * r;
                    for (b, &k) in free.iter().enumerate() {
                        jtj[a][b] += jrow[i] * jrow[k];
                    }
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for (i, row) in a.iter_mut().enumerate() {
                row[i] += lambda * (1.0 + jtj[i][i]);
            }
            let Some(step) = solve(a, jtr.iter().map(|v| -v).collect()) else {
                lambda *= 10.0;
                continue;
            };
            let mut n = g;
            for (a, &i) in free.iter().enumerate() {
                n.0[i] += step[a];
            }
            let nc = cost(&n);
            if nc < c {
                let rel = (c - nc) / c.max(1e-300);
                g = n;
                c = nc;
                lambda = (lambda / 10.0).max(1e-12);
                improved = rel > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    tt_inv.after(&g).after(&tf).normalised()
}

/// The result of [`ransac`].
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// The homography, refined on the inliers.
    pub h: Homography,
    /// Which pairs are inliers.
    pub inliers: Vec<bool>,
    /// Reprojection error of every pair (pixels).
    pub errors: Vec<f64>,
}

/// RANSAC over 4-point samples (in general position) with inlier threshold `tol` pixels, at
/// most `iterations` samples (fewer once 99.9 % confident), seeded by `seed`; then the DLT and
/// Levenberg-Marquardt on the inliers, and the inliers again. `None` when no sample gives a
/// usable homography.
pub fn ransac(from: &[Point], to: &[Point], tol: f64, iterations: usize, seed: u64) -> Option<Fit> {
    let n = from.len();
    if n < 4 || n != to.len() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(usize, f64, Homography)> = None;
    let mut needed = iterations;
    let mut it = 0;
    while it < needed.min(iterations) {
        it += 1;
        let mut idx = [0usize; 4];
        let mut k = 0;
        while k < 4 {
            let c = rng.random_range(0..n);
            if !idx[..k].contains(&c) {
                idx[k] = c;
                k += 1;
            }
        }
        let (f, t): (Vec<Point>, Vec<Point>) = idx.iter().map(|&i| (from[i], to[i])).unzip();
        if !general_position(&f) || !general_position(&t) {
            continue;
        }
        let Some(h) = dlt(&f, &t) else { continue };
        let e = errors(&h, from, to);
        let count = e.iter().filter(|&&x| x <= tol).count();
        let score: f64 = e.iter().map(|&x| x.min(tol).powi(2)).sum();
        if best
            .as_ref()
            .is_none_or(|(c, s, _)| count > *c || (count == *c && score < *s))
        {
            best = Some((count, score, h));
            let w = count as f64 / n as f64;
            let p_fail = 1.0 - w.powi(4);
            needed = if p_fail <= 1e-12 {
                it
            } else {
                ((1e-3f64).ln() / p_fail.ln()).ceil().max(1.0) as usize
            };
        }
    }
    let (_, _, mut h) = best?;
    let mut inliers: Vec<bool> = errors(&h, from, to).iter().map(|&e| e <= tol).collect();
    for _ in 0..3 {
        let (f, t): (Vec<Point>, Vec<Point>) = from
            .iter()
            .zip(to)
            .zip(&inliers)
            .filter(|(_, &i)| i)
            .map(|((p, q), _)| (*p, *q))
            .unzip();
        if f.len() < 4 {
            break;
        }
        if let Some(d) = dlt(&f, &t) {
            h = refine(&d, &f, &t);
        }
        let next: Vec<bool> = errors(&h, from, to).iter().map(|&e| e <= tol).collect();
        if next == inliers {
            break;
        }
        inliers = next;
    }
    let errors = errors(&h, from, to);
    Some(Fit { h, inliers, errors })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Homography {
        Homography([1.1, 0.05, 12.0, -0.03, 0.95, -7.0, 2e-4, -1e-4, 1.0])
    }

    fn grid() -> Vec<Point> {
        (0..6)
            .flat_map(|j| (0..8).map(move |i| [30.0 + 40.0 * i as f64, 20.0 + 45.0 * j as f64]))
            .collect()
    }

    #[test]
    fn dlt_recovers_an_exact_homography() {
        let h = truth();
        let from = grid();
        let to: Vec<Point> = from.iter().map(|p| h.apply(*p).unwrap()).collect();
        let e = dlt(&from, &to).unwrap();
        assert!(errors(&e, &from, &to).iter().all(|&x| x < 1e-8));
    }

    #[test]
    fn inverse_undoes_the_mapping() {
        let h = truth();
        let inv = h.inverse().unwrap();
        let p = [100.0, 50.0];
        let q = inv.apply(h.apply(p).unwrap()).unwrap();
        assert!((q[0] - p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9);
        assert!(Homography([1.0, 2.0, 0.0, 2.0, 4.0, 0.0, 0.0, 0.0, 0.0])
            .inverse()
            .is_none());
    }

    #[test]
    fn ransac_rejects_outliers_and_least_squares_fits_the_noisy_inliers() {
        let h = truth();
        let from = grid();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut to: Vec<Point> = from
            .iter()
            .map(|p| {
                let q = h.apply(*p).unwrap();
                [
                    q[0] + rng.random_range(-0.3..0.3),
                    q[1] + rng.random_range(-0.3..0.3),
                ]
            })
            .collect();
        for k in [3, 17, 30, 41] {
            to[k][0] += 25.0;
        }
        let fit = ransac(&from, &to, 2.0, 1000, 1).unwrap();
        for k in 0..from.len() {
            assert_eq!(fit.inliers[k], ![3, 17, 30, 41].contains(&k), "pair {k}");
        }
        // The fit is closer to the truth than the noise.
        let clean: Vec<Point> = from.iter().map(|p| h.apply(*p).unwrap()).collect();
        let e = errors(&fit.h, &from, &clean);
        assert!(e.iter().cloned().fold(0.0, f64::max) < 0.3, "{e:?}");
    }

    #[test]
    fn refinement_does_not_increase_the_reprojection_error() {
        let h = truth();
        let from = grid();
        let to: Vec<Point> = from
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let q = h.apply(*p).unwrap();
                [
                    q[0] + 0.4 * ((i * 7 % 5) as f64 - 2.0),
                    q[1] - 0.3 * ((i * 3 % 4) as f64 - 1.5),
                ]
            })
            .collect();
        let d = dlt(&from, &to).unwrap();
        let r = refine(&d, &from, &to);
        let ss = |h: &Homography| errors(h, &from, &to).iter().map(|e| e * e).sum::<f64>();
        assert!(ss(&r) <= ss(&d) + 1e-9, "{} > {}", ss(&r), ss(&d));
    }

    #[test]
    fn collinear_points_are_not_in_general_position() {
        assert!(!general_position(&[
            [0.0, 0.0],
            [1.0, 1.0],
            [2.0, 2.0],
            [0.0, 5.0]
        ]));
        assert!(general_position(&[
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0]
        ]));
        assert!(dlt(
            &[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]],
            &[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]
        )
        .is_none());
    }
}
