//! Exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012): squared distances
//! by two passes of the 1-D lower envelope of parabolas.

/// Squared Euclidean distance from every pixel of a `width x height` mask to the nearest
/// `true` pixel; `f64::INFINITY` everywhere when the mask is empty.
pub fn squared_distance(mask: &[bool], width: usize, height: usize) -> Vec<f64> {
    let inf = f64::INFINITY;
    let mut d: Vec<f64> = mask.iter().map(|&m| if m { 0.0 } else { inf }).collect();
    if !mask.iter().any(|&m| m) {
        return d;
    }
    let n = width.max(height);
    let (mut f, mut out, mut v, mut z) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![0usize; n],
        vec![0.0; n + 1],
    );
    // Columns, then rows.
    for x in 0..width {
        for y in 0..height {
            f[y] = d[y * width + x];
        }
        dt_1d(&f[..height], &mut out[..height], &mut v, &mut z);
        for y in 0..height {
            d[y * width + x] = out[y];
        }
    }
    for y in 0..height {
        f[..width].copy_from_slice(&d[y * width..(y + 1) * width]);
        dt_1d(&f[..width], &mut out[..width], &mut v, &mut z);
        d[y * width..(y + 1) * width].copy_from_slice(&out[..width]);
    }
    d
}

/// 1-D squared distance transform of the sampled function `f` (infinite where no site).
fn dt_1d(f: &[f64], out: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    // Lower envelope over the finite samples only.
    let mut k: isize = -1;
    for q in 0..n {
        if f[q].is_infinite() {
            continue;
        }
        if k < 0 {
            k = 0;
            v[0] = q;
            z[0] = f64::NEG_INFINITY;
            z[1] = f64::INFINITY;
            continue;
        }
        loop {
            let p = v[k as usize];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64))
                / (2.0 * q as f64 - 2.0 * p as f64);
            if s <= z[k as usize] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k as usize] {
                // k == 0: q replaces the only parabola.
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k as usize] = q;
            z[k as usize] = s;
            z[k as usize + 1] = f64::INFINITY;
            break;
        }
    }
    if k < 0 {
        out.iter_mut().for_each(|o| *o = f64::INFINITY);
        return;
    }
    let mut j = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        while z[j + 1] < q as f64 {
            j += 1;
        }
        let p = v[j];
        let dq = q as f64 - p as f64;
        *o = dq * dq + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(mask: &[bool], w: usize, h: usize) -> Vec<f64> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                mask.iter()
                    .enumerate()
                    .filter(|(_, &m)| m)
                    .map(|(j, _)| {
                        let (u, v) = ((j % w) as f64, (j / w) as f64);
                        (x - u).powi(2) + (y - v).powi(2)
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    #[test]
    fn the_distance_transform_equals_brute_force_on_random_masks() {
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as f64 / (1u64 << 31) as f64
        };
        for (w, h, density) in [
            (17, 11, 0.05),
            (30, 20, 0.01),
            (8, 40, 0.3),
            (25, 25, 0.002),
            (5, 1, 0.4),
            (1, 7, 0.3),
        ] {
            for _ in 0..5 {
                let mask: Vec<bool> = (0..w * h).map(|_| rnd() < density).collect();
                assert_eq!(squared_distance(&mask, w, h), brute(&mask, w, h), "{w}x{h}");
            }
        }
        assert!(squared_distance(&[false; 12], 4, 3)
            .iter()
            .all(|d| d.is_infinite()));
    }
}
