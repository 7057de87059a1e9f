//! Hot-pixel masks: Otsu's threshold of a histogram, morphological opening, removal of small
//! blobs, and the intersection-over-union of two masks.

/// A histogram of values in `[lo, hi]` in `bins` equal bins.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    /// Lowest value (the left edge of bin 0).
    pub lo: f64,
    /// Highest value (the right edge of the last bin).
    pub hi: f64,
    /// Counts.
    pub counts: Vec<u64>,
}

impl Histogram {
    /// An empty histogram.
    pub fn new(lo: f64, hi: f64, bins: usize) -> Histogram {
        Histogram {
            lo,
            hi: if hi > lo { hi } else { lo + 1.0 },
            counts: vec![0; bins.max(2)],
        }
    }

    fn bin(&self, v: f64) -> usize {
        let n = self.counts.len();
        (((v - self.lo) / (self.hi - self.lo) * n as f64)
            .floor()
            .max(0.0) as usize)
            .min(n - 1)
    }

    /// Counts `values` (NaN skipped).
    pub fn add(&mut self, values: &[f32]) {
        for &v in values {
            if !v.is_nan() {
                let b = self.bin(v as f64);
                self.counts[b] += 1;
            }
        }
    }

    /// Adds another histogram of the same bins.
    pub fn merge(&mut self, o: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(&o.counts) {
            *a += b;
        }
    }

    fn centre(&self, b: usize) -> f64 {
        self.lo + (b as f64 + 0.5) / self.counts.len() as f64 * (self.hi - self.lo)
    }

    /// Otsu's threshold (maximum between-class variance) and the two class means: values
    /// `>= threshold` are the hot class. `None` for an empty or one-valued histogram.
    pub fn otsu(&self) -> Option<Otsu> {
        let total: u64 = self.counts.iter().sum();
        if total == 0 {
            return None;
        }
        let sum: f64 = (0..self.counts.len())
            .map(|b| self.counts[b] as f64 * self.centre(b))
            .sum();
        let (mut w0, mut s0) = (0u64, 0.0f64);
        let mut vars = vec![f64::NEG_INFINITY; self.counts.len()];
        for b in 0..self.counts.len() - 1 {
            w0 += self.counts[b];
            s0 += self.counts[b] as f64 * self.centre(b);
            let w1 = total - w0;
            if w0 == 0 || w1 == 0 {
                continue;
            }
            let (m0, m1) = (s0 / w0 as f64, (sum - s0) / w1 as f64);
            vars[b] = w0 as f64 * w1 as f64 * (m0 - m1).powi(2);
        }
        let top = vars.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return None;
        }
        // Splits in an empty gap between the classes tie: take the middle of the tied run.
        let first = vars.iter().position(|&v| v >= top * (1.0 - 1e-12))?;
        let last = first
            + vars[first..]
                .iter()
                .take_while(|&&v| v >= top * (1.0 - 1e-12))
                .count()
            - 1;
        let b = (first + last) / 2;
        let cold: u64 = self.counts[..=b].iter().sum();
        let s_cold: f64 = (0..=b)
            .map(|k| self.counts[k] as f64 * self.centre(k))
            .sum();
        Some(Otsu {
            threshold: self.lo + (b + 1) as f64 / self.counts.len() as f64 * (self.hi - self.lo),
            cold_mean: s_cold / cold as f64,
            hot_mean: (sum - s_cold) / (total - cold) as f64,
            hot_fraction: (total - cold) as f64 / total as f64,
        })
    }
}

/// Otsu's split.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Otsu {
    /// Values at or above are hot.
    pub threshold: f64,
    /// Mean of the cold class.
    pub cold_mean: f64,
    /// Mean of the hot class.
    pub hot_mean: f64,
    /// Share of values in the hot class.
    pub hot_fraction: f64,
}

/// Offsets of a disk of radius `r` pixels.
fn disk(r: usize) -> Vec<(i64, i64)> {
    let r = r as i64;
    let mut v = Vec::new();
    for dy in -r..=r {
        for dx in -r..=r {
            if dx * dx + dy * dy <= r * r {
                v.push((dx, dy));
            }
        }
    }
    v
}

fn erode_or_dilate(m: &[bool], w: usize, h: usize, r: usize, erode: bool) -> Vec<bool> {
    let d = disk(r);
    let mut out = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut any = false;
            let mut all = true;
            for &(dx, dy) in &d {
                let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                // Outside the image counts as background.
                let v = xx >= 0
                    && yy >= 0
                    && (xx as usize) < w
                    && (yy as usize) < h
                    && m[yy as usize * w + xx as usize];
                any |= v;
                all &= v;
            }
            out[y * w + x] = if erode { all } else { any };
        }
    }
    out
}

/// Morphological opening (erosion then dilation) by a disk of radius `r` pixels: removes
/// specks and slivers thinner than `2 r + 1`.
pub fn open(m: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return m.to_vec();
    }
    let e = erode_or_dilate(m, w, h, r, true);
    erode_or_dilate(&e, w, h, r, false)
}

/// Removes 8-connected blobs of fewer than `min_px` pixels.
pub fn remove_small_blobs(m: &[bool], w: usize, h: usize, min_px: usize) -> Vec<bool> {
    let mut out = m.to_vec();
    if min_px <= 1 {
        return out;
    }
    let mut seen = vec![false; w * h];
    let mut stack = Vec::new();
    let mut blob = Vec::new();
    for start in 0..w * h {
        if !m[start] || seen[start] {
            continue;
        }
        blob.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(i) = stack.pop() {
            blob.push(i);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if m[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if blob.len() < min_px {
            for &i in &blob {
                out[i] = false;
            }
        }
    }
    out
}

/// Intersection and union pixel counts of two masks.
pub fn intersection_union(a: &[bool], b: &[bool]) -> (u64, u64) {
    a.iter().zip(b).fold((0, 0), |(i, u), (&x, &y)| {
        (i + (x && y) as u64, u + (x || y) as u64)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_well_separated_modes_between_them() {
        let mut h = Histogram::new(290.0, 330.0, 400);
        let cold: Vec<f32> = (0..900).map(|i| 295.0 + (i % 10) as f32 * 0.1).collect();
        let hot: Vec<f32> = (0..100).map(|i| 318.0 + (i % 10) as f32 * 0.1).collect();
        h.add(&cold);
        h.add(&hot);
        let o = h.otsu().unwrap();
        assert!(o.threshold > 296.0 && o.threshold <= 318.0, "{o:?}");
        assert!((o.hot_fraction - 0.1).abs() < 1e-9);
        assert!((o.hot_mean - 318.45).abs() < 0.1 && (o.cold_mean - 295.45).abs() < 0.1);
        assert!(Histogram::new(0.0, 1.0, 10).otsu().is_none());
    }

    #[test]
    fn opening_removes_a_speck_and_keeps_a_square() {
        let (w, h) = (12, 10);
        let mut m = vec![false; w * h];
        for y in 2..8 {
            for x in 2..8 {
                m[y * w + x] = true;
            }
        }
        m[w + 10] = true;
        let o = open(&m, w, h, 1);
        assert!(!o[w + 10]);
        assert!(o[4 * w + 4] && o[2 * w + 3]);
    }

    #[test]
    fn small_blobs_go_and_large_ones_stay() {
        let (w, h) = (10, 4);
        let mut m = vec![false; w * h];
        for x in 0..5 {
            m[w + x] = true;
        }
        m[3 * w + 8] = true;
        m[2 * w + 9] = true; // diagonal neighbour: one blob of 2
        let r = remove_small_blobs(&m, w, h, 3);
        assert_eq!(r.iter().filter(|&&v| v).count(), 5);
        assert_eq!(
            remove_small_blobs(&m, w, h, 2)
                .iter()
                .filter(|&&v| v)
                .count(),
            7
        );
    }

    #[test]
    fn iou_counts() {
        assert_eq!(
            intersection_union(&[true, true, false, false], &[true, false, true, false]),
            (1, 3)
        );
    }
}
