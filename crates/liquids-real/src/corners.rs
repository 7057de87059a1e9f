//! Checkerboard inner corners, found the same way in a colour image (black and white
//! squares) and a thermal one (warm and cool squares of a heated board): saddle points of the
//! smoothed image (the Hessian's determinant is negative there), kept when a circle around
//! them crosses its mean exactly four times (an X junction), refined to sub-pixel by the
//! stationary point of a quadratic fitted to the smoothed image, then ordered into the grid by
//! the homography of the four outermost corners.
//!
//! Assumption: the board is seen roughly upright in both images (rotated less than 45
//! degrees), so that its first corner is the top-left one in both.

use crate::homography::{dlt, Point};
use crate::media::Gray;

/// Settings of the detector.
#[derive(Clone, Debug, PartialEq)]
pub struct CornerConfig {
    /// Inner corners along the board's two sides, e.g. `[8, 6]` for 9 x 7 squares.
    pub inner: [usize; 2],
    /// Gaussian smoothing before the derivatives (pixels).
    pub sigma: f64,
    /// Radius of the X-junction test circle (pixels).
    pub ring: f64,
}

impl CornerConfig {
    /// The defaults for a board of `inner` corners.
    pub fn new(inner: [usize; 2]) -> CornerConfig {
        CornerConfig {
            inner,
            sigma: 1.0,
            ring: 3.0,
        }
    }
}

fn smooth(img: &Gray, sigma: f64) -> Gray {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r)
        .map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let s: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / s).collect();
    let (w, h) = (img.width, img.height);
    let mut tmp = Gray {
        width: w,
        height: h,
        data: vec![0.0; w * h],
        full_scale: img.full_scale,
    };
    for y in 0..h {
        for x in 0..w {
            tmp.data[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(i, kv)| kv * img.at(x as i64 + i as i64 - r, y as i64))
                .sum();
        }
    }
    let mut out = tmp.clone();
    for y in 0..h {
        for x in 0..w {
            out.data[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(i, kv)| kv * tmp.at(x as i64, y as i64 + i as i64 - r))
                .sum();
        }
    }
    out
}

/// Scales to [0, 1] between the 1st and 99th percentiles.
fn normalise(img: &Gray) -> Gray {
    let mut v = img.data.clone();
    v.sort_by(f32::total_cmp);
    let lo = v[v.len() / 100];
    let hi = v[(v.len() * 99 / 100).min(v.len() - 1)];
    let span = (hi - lo).max(1e-6);
    Gray {
        data: img
            .data
            .iter()
            .map(|x| ((x - lo) / span).clamp(0.0, 1.0))
            .collect(),
        ..img.clone()
    }
}

/// Whether the circle of radius `r` around `(x, y)` alternates dark, light, dark, light.
fn x_junction(img: &Gray, x: f64, y: f64, r: f64) -> bool {
    const N: usize = 32;
    let v: Vec<f32> = (0..N)
        .filter_map(|k| {
            let a = k as f64 / N as f64 * std::f64::consts::TAU;
            img.bilinear(x + r * a.cos(), y + r * a.sin())
        })
        .collect();
    if v.len() != N {
        return false;
    }
    let (lo, hi) = v
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if hi - lo < 0.25 {
        return false;
    }
    let mid = 0.5 * (lo + hi);
    let crossings = (0..N)
        .filter(|&k| (v[k] > mid) != (v[(k + 1) % N] > mid))
        .count();
    crossings == 4
}

/// The stationary point of a quadratic fitted to the 5 x 5 neighbourhood of `(x, y)`
/// (index coordinates), or `None` when it is not a saddle or lies more than a pixel away.
fn refine_saddle(img: &Gray, x: f64, y: f64) -> Option<(f64, f64)> {
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    // Normal equations of f = a x^2 + b x y + c y^2 + d x + e y + g.
    let mut m = [[0.0f64; 6]; 6];
    let mut rhs = [0.0f64; 6];
    for dy in -2..=2i64 {
        for dx in -2..=2i64 {
            let (u, v) = (dx as f64, dy as f64);
            let f = img.at(cx + dx, cy + dy) as f64;
            let b = [u * u, u * v, v * v, u, v, 1.0];
            for i in 0..6 {
                rhs[i] += b[i] * f;
                for j in 0..6 {
                    m[i][j] += b[i] * b[j];
                }
            }
        }
    }
    // Gaussian elimination.
    for c in 0..6 {
        let p = (c..6).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        m.swap(c, p);
        rhs.swap(c, p);
        if m[c][c].abs() < 1e-12 {
            return None;
        }
        for r in c + 1..6 {
            let f = m[r][c] / m[c][c];
            for k in c..6 {
                m[r][k] -= f * m[c][k];
            }
            rhs[r] -= f * rhs[c];
        }
    }
    let mut s = [0.0; 6];
    for c in (0..6).rev() {
        let t: f64 = (c + 1..6).map(|k| m[c][k] * s[k]).sum();
        s[c] = (rhs[c] - t) / m[c][c];
    }
    let [a, b, c, d, e, _] = s;
    let det = 4.0 * a * c - b * b;
    if det >= 0.0 {
        return None;
    }
    let ox = (-2.0 * c * d + b * e) / det;
    let oy = (b * d - 2.0 * a * e) / det;
    (ox.abs() <= 1.0 && oy.abs() <= 1.0).then_some((cx as f64 + ox, cy as f64 + oy))
}

/// Saddle-point candidates that pass the X-junction test, strongest first (index coordinates).
fn candidates(s: &Gray, ring: f64) -> Vec<(f64, f64, f32)> {
    let (w, h) = (s.width as i64, s.height as i64);
    let mut resp = vec![0f32; (w * h) as usize];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let c = s.at(x, y);
            let ixx = s.at(x + 1, y) - 2.0 * c + s.at(x - 1, y);
            let iyy = s.at(x, y + 1) - 2.0 * c + s.at(x, y - 1);
            let ixy = 0.25
                * (s.at(x + 1, y + 1) - s.at(x + 1, y - 1) - s.at(x - 1, y + 1)
                    + s.at(x - 1, y - 1));
            resp[(y * w + x) as usize] = (ixy * ixy - ixx * iyy).max(0.0);
        }
    }
    let max = resp.iter().cloned().fold(0.0, f32::max);
    let mut out = Vec::new();
    let r = 3i64;
    let margin = ring.ceil() as i64 + 2;
    for y in margin..h - margin {
        for x in margin..w - margin {
            let v = resp[(y * w + x) as usize];
            if v <= 0.01 * max {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -r..=r {
                for dx in -r..=r {
                    if (dx, dy) == (0, 0) {
                        continue;
                    }
                    let u = resp[((y + dy) * w + x + dx) as usize];
                    // Ties go to the first in scan order.
                    if u > v || (u == v && (dy, dx) < (0, 0)) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if !is_max {
                continue;
            }
            let Some((mut px, mut py)) = refine_saddle(s, x as f64, y as f64) else {
                continue;
            };
            if let Some(q) = refine_saddle(s, px, py) {
                (px, py) = q;
            }
            if x_junction(s, px, py, ring) {
                out.push((px, py, v));
            }
        }
    }
    out.sort_by(|a, b| b.2.total_cmp(&a.2));
    out
}

fn hull(p: &[Point]) -> Vec<Point> {
    let mut v = p.to_vec();
    v.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: Point, a: Point, b: Point| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut lower: Vec<Point> = Vec::new();
    for &q in &v {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<Point> = Vec::new();
    for &q in v.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

fn area(q: &[Point; 4]) -> f64 {
    let mut a = 0.0;
    for i in 0..4 {
        let (p, n) = (q[i], q[(i + 1) % 4]);
        a += p[0] * n[1] - n[0] * p[1];
    }
    0.5 * a.abs()
}

/// Orders `pts` (exactly `nx * ny`) into the grid; rows along the side that leaves the
/// top-left corner clockwise. Returns the points row by row and the row length.
fn order(pts: &[Point], inner: [usize; 2]) -> Option<(Vec<Point>, usize)> {
    let h = hull(pts);
    if h.len() < 4 {
        return None;
    }
    let mut best = ([[0.0; 2]; 4], 0.0);
    let n = h.len();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                for d in c + 1..n {
                    let q = [h[a], h[b], h[c], h[d]];
                    let s = area(&q);
                    if s > best.1 {
                        best = (q, s);
                    }
                }
            }
        }
    }
    let mut q = best.0;
    let (mx, my) = (
        q.iter().map(|p| p[0]).sum::<f64>() / 4.0,
        q.iter().map(|p| p[1]).sum::<f64>() / 4.0,
    );
    q.sort_by(|a, b| {
        (a[1] - my)
            .atan2(a[0] - mx)
            .total_cmp(&(b[1] - my).atan2(b[0] - mx))
    });
    let tl = (0..4)
        .min_by(|&i, &j| (q[i][0] + q[i][1]).total_cmp(&(q[j][0] + q[j][1])))
        .unwrap_or(0);
    q.rotate_left(tl);
    for (nx, ny) in [(inner[0], inner[1]), (inner[1], inner[0])] {
        let g = [
            [0.0, 0.0],
            [(nx - 1) as f64, 0.0],
            [(nx - 1) as f64, (ny - 1) as f64],
            [0.0, (ny - 1) as f64],
        ];
        let Some(hg) = dlt(&g, &q) else { continue };
        let Some(inv) = hg.inverse() else { continue };
        let mut slots: Vec<Option<Point>> = vec![None; nx * ny];
        let mut ok = true;
        for p in pts {
            let Some(u) = inv.apply(*p) else {
                ok = false;
                break;
            };
            let (i, j) = (u[0].round(), u[1].round());
            if (u[0] - i).abs() > 0.3
                || (u[1] - j).abs() > 0.3
                || i < 0.0
                || j < 0.0
                || i as usize >= nx
                || j as usize >= ny
            {
                ok = false;
                break;
            }
            let k = j as usize * nx + i as usize;
            if slots[k].is_some() {
                ok = false;
                break;
            }
            slots[k] = Some(*p);
        }
        if ok {
            let v: Option<Vec<Point>> = slots.into_iter().collect();
            if let Some(v) = v {
                return Some((v, nx));
            }
        }
    }
    None
}

/// The board's inner corners in `img` (continuous pixel coordinates, the image's top-left
/// corner at (0, 0)), row by row from the top-left corner; the row length is returned too.
pub fn find_board(
    img: &Gray,
    cfg: &CornerConfig,
) -> std::result::Result<(Vec<Point>, usize), String> {
    let want = cfg.inner[0] * cfg.inner[1];
    if cfg.inner[0] < 2 || cfg.inner[1] < 2 {
        return Err(format!(
            "a board needs at least 2 x 2 inner corners, not {:?}",
            cfg.inner
        ));
    }
    let s = smooth(&normalise(img), cfg.sigma);
    let c = candidates(&s, cfg.ring);
    if c.len() < want {
        return Err(format!(
            "found {} checkerboard corners, the {} x {} board has {want}",
            c.len(),
            cfg.inner[0],
            cfg.inner[1]
        ));
    }
    let pts: Vec<Point> = c[..want]
        .iter()
        .map(|&(x, y, _)| [x + 0.5, y + 0.5])
        .collect();
    order(&pts, cfg.inner).ok_or_else(|| {
        format!(
            "{want} corners found, but they do not form a {} x {} grid",
            cfg.inner[0], cfg.inner[1]
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A board of `sq`-pixel squares, rotated by `angle`, anti-aliased by 4 x 4 supersampling.
    fn board(w: usize, h: usize, sq: f64, angle: f64, origin: Point) -> Gray {
        let (c, s) = (angle.cos(), angle.sin());
        let mut data = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = x as f64 + (sx as f64 + 0.5) / 4.0 - origin[0];
                        let py = y as f64 + (sy as f64 + 0.5) / 4.0 - origin[1];
                        let (u, v) = ((c * px + s * py) / sq, (-s * px + c * py) / sq);
                        let inside = (0.0..9.0).contains(&u) && (0.0..7.0).contains(&v);
                        let dark = inside && (u.floor() as i64 + v.floor() as i64) % 2 == 0;
                        acc += if dark { 20.0 } else { 220.0 };
                    }
                }
                data[y * w + x] = acc / 16.0;
            }
        }
        Gray {
            width: w,
            height: h,
            data,
            full_scale: 255.0,
        }
    }

    #[test]
    fn finds_all_inner_corners_of_a_rotated_board_within_0_15_px() {
        let (angle, origin, sq) = (0.2f64, [40.0, 20.0], 14.0);
        let img = board(200, 160, sq, angle, origin);
        let (pts, row) = find_board(&img, &CornerConfig::new([8, 6])).unwrap();
        assert_eq!((pts.len(), row), (48, 8));
        let (c, s) = (angle.cos(), angle.sin());
        let mut worst = 0.0f64;
        for j in 0..6 {
            for i in 0..8 {
                let (u, v) = ((i + 1) as f64 * sq, (j + 1) as f64 * sq);
                let truth = [origin[0] + c * u - s * v, origin[1] + s * u + c * v];
                let p = pts[j * 8 + i];
                let e = ((p[0] - truth[0]).powi(2) + (p[1] - truth[1]).powi(2)).sqrt();
                worst = worst.max(e);
                assert!(e < 0.15, "corner ({i}, {j}) at {p:?}, truth {truth:?}");
            }
        }
        eprintln!("worst corner error {worst:.3} px");
    }

    #[test]
    fn an_image_without_a_board_says_how_many_corners_it_found() {
        let img = Gray {
            width: 64,
            height: 48,
            data: (0..64 * 48).map(|i| (i % 64) as f32).collect(),
            full_scale: 255.0,
        };
        let e = find_board(&img, &CornerConfig::new([8, 6])).unwrap_err();
        assert!(e.contains("found 0 checkerboard corners"), "{e}");
    }
}
