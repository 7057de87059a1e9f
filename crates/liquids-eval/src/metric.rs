//! Pixel precision and recall at slack, for all thresholds in one pass per frame.
//!
//! For a threshold `t`, `P = {p >= t}` and `G` the ground truth: a predicted pixel is correct
//! when its Euclidean distance to the nearest pixel of `G` is at most the slack `n`; a truth
//! pixel is found when its distance to the nearest pixel of `P` is at most `n`. Counts are
//! summed over frames before dividing (micro-average). Thresholds are `k / 100`, `k = 0..=100`.
//!
//! One pass per frame: probabilities are binned (bin `b` = the largest `k` with `k/100 <= p`);
//! `correct` counts the bins of pixels within `n` of `G` (one distance transform of `G` per
//! frame, shared by all slack levels); a truth pixel is found at every `k` up to the largest
//! bin within `n` of it, so `found` counts those maxima. Cumulative sums give every threshold.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::edt::squared_distance;

/// Number of thresholds (0.00 to 1.00 in steps of 0.01).
pub const THRESHOLDS: usize = 101;

/// The default slack levels (pixels).
pub const DEFAULT_SLACKS: [f64; 5] = [0.0, 1.0, 2.0, 4.0, 8.0];

/// The threshold of index `k`.
pub fn threshold(k: usize) -> f64 {
    k as f64 / 100.0
}

/// Bin of a probability: the largest `k` with `k / 100 <= p` (0 for p <= 0, 100 for p >= 1).
pub fn bin(p: f64) -> usize {
    if p.is_nan() || p <= 0.0 {
        return 0;
    }
    let mut k = ((p * 100.0).floor() as usize).min(100);
    while k < 100 && threshold(k + 1) <= p {
        k += 1;
    }
    while k > 0 && threshold(k) > p {
        k -= 1;
    }
    k
}

/// Counts at one slack level, per threshold index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// Slack (pixels).
    pub slack: f64,
    /// Predicted pixels within the slack of the truth, per threshold.
    pub correct: Vec<u64>,
    /// Predicted pixels, per threshold.
    pub predicted: Vec<u64>,
    /// Truth pixels within the slack of a prediction, per threshold.
    pub found: Vec<u64>,
    /// Truth pixels.
    pub truth: u64,
}

impl Counts {
    fn new(slack: f64) -> Counts {
        Counts {
            slack,
            correct: vec![0; THRESHOLDS],
            predicted: vec![0; THRESHOLDS],
            found: vec![0; THRESHOLDS],
            truth: 0,
        }
    }

    fn add(&mut self, o: &Counts) {
        for k in 0..THRESHOLDS {
            self.correct[k] += o.correct[k];
            self.predicted[k] += o.predicted[k];
            self.found[k] += o.found[k];
        }
        self.truth += o.truth;
    }

    /// Precision at threshold `k`; `None` when nothing is predicted.
    pub fn precision(&self, k: usize) -> Option<f64> {
        (self.predicted[k] > 0).then(|| self.correct[k] as f64 / self.predicted[k] as f64)
    }

    /// Recall at threshold `k`; `None` when there is no truth.
    pub fn recall(&self, k: usize) -> Option<f64> {
        (self.truth > 0).then(|| self.found[k] as f64 / self.truth as f64)
    }

    /// F1 at threshold `k` when both are defined.
    pub fn f1(&self, k: usize) -> Option<f64> {
        let (p, r) = (self.precision(k)?, self.recall(k)?);
        Some(if p + r > 0.0 {
            2.0 * p * r / (p + r)
        } else {
            0.0
        })
    }
}

/// Counts of one frame at each slack, from per-bin histograms.
fn frame_counts(
    prob: &[f32],
    truth: &[bool],
    width: usize,
    height: usize,
    slacks: &[f64],
) -> Vec<Counts> {
    let bins: Vec<u8> = prob.iter().map(|&p| bin(p as f64) as u8).collect();
    let d2 = squared_distance(truth, width, height);
    let mut all = [0u64; THRESHOLDS];
    for &b in &bins {
        all[b as usize] += 1;
    }
    let truth_px: Vec<usize> = truth
        .iter()
        .enumerate()
        .filter(|(_, &t)| t)
        .map(|(i, _)| i)
        .collect();
    slacks
        .iter()
        .map(|&s| {
            let mut c = Counts::new(s);
            let s2 = s * s;
            let mut hc = [0u64; THRESHOLDS];
            for (i, &b) in bins.iter().enumerate() {
                if d2[i] <= s2 {
                    hc[b as usize] += 1;
                }
            }
            // Disk offsets of radius s.
            let r = s.floor() as i64;
            let disk: Vec<(i64, i64)> = (-r..=r)
                .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
                .filter(|(dx, dy)| ((dx * dx + dy * dy) as f64) <= s2)
                .collect();
            let mut hf = [0u64; THRESHOLDS];
            for &i in &truth_px {
                let (x, y) = ((i % width) as i64, (i / width) as i64);
                let mut best: i64 = -1;
                for &(dx, dy) in &disk {
                    let (u, v) = (x + dx, y + dy);
                    if u >= 0 && v >= 0 && (u as usize) < width && (v as usize) < height {
                        best = best.max(bins[v as usize * width + u as usize] as i64);
                    }
                }
                // A truth pixel always has itself in its disk, so `best` is a bin.
                if best >= 0 {
                    hf[best as usize] += 1;
                }
            }
            // Cumulative from the top: a pixel of bin b counts for every k <= b.
            let (mut a, mut cc, mut ff) = (0u64, 0u64, 0u64);
            for k in (0..THRESHOLDS).rev() {
                a += all[k];
                cc += hc[k];
                ff += hf[k];
                c.predicted[k] = a;
                c.correct[k] = cc;
                c.found[k] = ff;
            }
            c.truth = truth_px.len() as u64;
            c
        })
        .collect()
}

/// Counts over many frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Accumulator {
    /// Per slack level.
    pub counts: Vec<Counts>,
    /// Frames added.
    pub frames: usize,
}

impl Accumulator {
    /// Empty counts at `slacks`.
    pub fn new(slacks: &[f64]) -> Accumulator {
        Accumulator {
            counts: slacks.iter().map(|&s| Counts::new(s)).collect(),
            frames: 0,
        }
    }

    /// Adds one frame: probabilities in `[0, 1]` and the truth mask, row-major `width x height`.
    pub fn add(&mut self, prob: &[f32], truth: &[bool], width: usize, height: usize) {
        let slacks: Vec<f64> = self.counts.iter().map(|c| c.slack).collect();
        for (c, f) in self
            .counts
            .iter_mut()
            .zip(frame_counts(prob, truth, width, height, &slacks))
        {
            c.add(&f);
        }
        self.frames += 1;
    }

    /// Adds frames in parallel (sums are integers, so the result does not depend on the order).
    pub fn add_all(&mut self, frames: &[(Vec<f32>, Vec<bool>, usize, usize)]) {
        let slacks: Vec<f64> = self.counts.iter().map(|c| c.slack).collect();
        let per: Vec<Vec<Counts>> = frames
            .par_iter()
            .map(|(p, t, w, h)| frame_counts(p, t, *w, *h, &slacks))
            .collect();
        for f in per {
            for (c, x) in self.counts.iter_mut().zip(&f) {
                c.add(x);
            }
            self.frames += 1;
        }
    }

    /// Merges another accumulator of the same slack levels.
    pub fn merge(&mut self, o: &Accumulator) {
        for (c, x) in self.counts.iter_mut().zip(&o.counts) {
            c.add(x);
        }
        self.frames += o.frames;
    }
}

/// The summary of one slack level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlackSummary {
    /// Slack (pixels).
    pub slack: f64,
    /// Best F1 over the thresholds, and its threshold; `None` when undefined everywhere.
    pub best_f1: Option<f64>,
    /// Threshold of the best F1.
    pub best_threshold: Option<f64>,
    /// Average precision: sum over thresholds of precision x the recall gained.
    pub average_precision: Option<f64>,
    /// Precision at t = 0.5.
    pub precision_at_half: Option<f64>,
    /// Recall at t = 0.5.
    pub recall_at_half: Option<f64>,
    /// Truth pixels.
    pub truth_pixels: u64,
}

impl Counts {
    /// The summary.
    pub fn summary(&self) -> SlackSummary {
        let mut best: Option<(f64, usize)> = None;
        for k in 0..THRESHOLDS {
            if let Some(f) = self.f1(k) {
                if best.is_none_or(|(b, _)| f > b) {
                    best = Some((f, k));
                }
            }
        }
        // Recall falls as the threshold rises; step-integrate precision over recall.
        let ap = (self.truth > 0).then(|| {
            let mut ap = 0.0;
            for k in 0..THRESHOLDS {
                let r = self.recall(k).unwrap_or(0.0);
                let r_next = if k + 1 < THRESHOLDS {
                    self.recall(k + 1).unwrap_or(0.0)
                } else {
                    0.0
                };
                ap += (r - r_next) * self.precision(k).unwrap_or(0.0);
            }
            ap
        });
        SlackSummary {
            slack: self.slack,
            best_f1: best.map(|b| b.0),
            best_threshold: best.map(|b| threshold(b.1)),
            average_precision: ap,
            precision_at_half: self.precision(50),
            recall_at_half: self.recall(50),
            truth_pixels: self.truth,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn mask(w: usize, h: usize, on: &[(usize, usize)]) -> Vec<bool> {
        let mut m = vec![false; w * h];
        for &(x, y) in on {
            m[y * w + x] = true;
        }
        m
    }

    #[test]
    fn bins_are_exact_at_the_thresholds() {
        assert_eq!(bin(0.0), 0);
        assert_eq!(bin(0.5), 50);
        assert_eq!(bin(0.499_999), 49);
        assert_eq!(bin(1.0), 100);
        assert_eq!(bin(0.07), 7);
        for v in 0..=255u32 {
            let p = v as f64 / 255.0;
            let k = bin(p);
            assert!(threshold(k) <= p && (k == 100 || threshold(k + 1) > p));
        }
    }

    #[test]
    fn hand_made_masks_give_the_known_counts() {
        // 10x5 frame; truth: a horizontal segment (2,2)-(4,2). Prediction p = 0.9 at (2,2),
        // (6,2) and (2,4); 0.3 at (4,2); 0 elsewhere.
        let (w, h) = (10, 5);
        let truth = mask(w, h, &[(2, 2), (3, 2), (4, 2)]);
        let mut prob = vec![0f32; w * h];
        prob[2 * w + 2] = 0.9;
        prob[2 * w + 6] = 0.9;
        prob[4 * w + 2] = 0.9;
        prob[2 * w + 4] = 0.3;
        let mut acc = Accumulator::new(&[0.0, 1.0, 2.0]);
        acc.add(&prob, &truth, w, h);
        let [s0, s1, s2] = [&acc.counts[0], &acc.counts[1], &acc.counts[2]];
        let k = 50; // t = 0.5: P = {(2,2), (6,2), (2,4)}
        assert_eq!(
            (s0.predicted[k], s0.correct[k], s0.found[k], s0.truth),
            (3, 1, 1, 3)
        );
        // Slack 1: (6,2) is 2 from (4,2), (2,4) is 2 from (2,2): still 1 correct; found: (2,2)
        // and (3,2) (1 from (2,2)); (4,2) is 2 from the nearest prediction.
        assert_eq!((s1.correct[k], s1.found[k]), (1, 2));
        // Slack 2: all three correct, all three found.
        assert_eq!((s2.correct[k], s2.found[k]), (3, 3));
        // t = 0.3 adds (4,2): at slack 0 two correct of four, two found.
        assert_eq!((s0.predicted[30], s0.correct[30], s0.found[30]), (4, 2, 2));
        // t = 0: every pixel predicted.
        assert_eq!(s0.predicted[0], 50);
        assert_eq!(s0.precision(k), Some(1.0 / 3.0));
        assert_eq!(s2.recall(k), Some(1.0));
    }

    #[test]
    fn empty_prediction_or_truth_are_undefined_not_zero() {
        let (w, h) = (6, 4);
        let mut acc = Accumulator::new(&[0.0, 2.0]);
        acc.add(&vec![0.0; w * h], &mask(w, h, &[(1, 1)]), w, h);
        let c = &acc.counts[1];
        assert_eq!(c.precision(50), None, "nothing predicted at t = 0.5");
        assert_eq!(c.recall(50), Some(0.0));
        let mut acc = Accumulator::new(&[0.0]);
        acc.add(&vec![0.8; w * h], &vec![false; w * h], w, h);
        let c = &acc.counts[0];
        assert_eq!(c.recall(50), None, "no truth");
        assert_eq!(c.precision(50), Some(0.0));
        assert_eq!(c.summary().average_precision, None);
    }

    /// Sequence `k`'s counts at slacks 0 and 2 for a network that finds the truth (`good`)
    /// or predicts a shifted, noisier copy (as good within 2 pixels, worse at 0): a 12x10
    /// frame whose truth is every fifth pixel. Shared with the other modules' tests.
    pub(crate) fn scored_sequence(good: bool, k: usize) -> Accumulator {
        let (w, h) = (12, 10);
        let truth: Vec<bool> = (0..w * h).map(|i| i % 5 == 0).collect();
        let p: Vec<f32> = (0..w * h)
            .map(|i| {
                let hit = if good { truth[i] } else { (i + k) % 3 == 0 };
                if hit {
                    0.9
                } else {
                    0.1
                }
            })
            .collect();
        let mut acc = Accumulator::new(&[0.0, 2.0]);
        acc.add(&p, &truth, w, h);
        acc
    }

    #[test]
    fn the_difference_interval_tells_a_clear_winner_from_a_tie() {
        let seq = scored_sequence;
        let a: Vec<Accumulator> = (0..8).map(|k| seq(true, k)).collect();
        let b: Vec<Accumulator> = (0..8).map(|k| seq(false, k)).collect();
        let [lo, hi] = bootstrap_difference(&a, &b, 0, true, 200, 0).unwrap();
        assert!(lo > 0.0 && hi >= lo, "{lo} {hi}");
        let [lo, hi] = bootstrap_difference(&b, &a, 0, false, 200, 0).unwrap();
        assert!(hi < 0.0, "{lo} {hi}");
        // A network against itself: exactly 0, paired.
        assert_eq!(
            bootstrap_difference(&a, &a, 0, true, 50, 1),
            Some([0.0, 0.0])
        );
        // Paired needs the same sequences.
        assert_eq!(bootstrap_difference(&a, &b[..3], 0, true, 50, 1), None);
    }

    #[test]
    fn parallel_accumulation_equals_sequential() {
        let (w, h) = (20, 15);
        let frames: Vec<(Vec<f32>, Vec<bool>, usize, usize)> = (0..8)
            .map(|f| {
                let p = (0..w * h)
                    .map(|i| ((i * 7 + f * 13) % 101) as f32 / 100.0)
                    .collect();
                let t = (0..w * h).map(|i| (i + f) % 17 == 0).collect();
                (p, t, w, h)
            })
            .collect();
        let mut a = Accumulator::new(&DEFAULT_SLACKS);
        for (p, t, w, h) in &frames {
            a.add(p, t, *w, *h);
        }
        let mut b = Accumulator::new(&DEFAULT_SLACKS);
        b.add_all(&frames);
        assert_eq!(a, b);
    }
}

/// A 95 % bootstrap interval at one slack level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Slack (pixels).
    pub slack: f64,
    /// 2.5 and 97.5 percentiles of the best F1 (over resamples where it is defined).
    pub best_f1: Option<[f64; 2]>,
    /// The same for the average precision.
    pub average_precision: Option<[f64; 2]>,
    /// Resamples.
    pub resamples: usize,
}

fn percentiles(mut v: Vec<f64>) -> Option<[f64; 2]> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    Some([at(0.025), at(0.975)])
}

/// The splitmix64 stream the bootstraps draw from, seeded.
fn stream(seed: u64) -> impl FnMut() -> u64 {
    let mut state = seed ^ 0x9E37_79B9_7F4A_7C15;
    move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// The best F1 at slack index `k` of the resample `pick` of `groups`.
fn resampled_f1(groups: &[Accumulator], pick: &[usize], k: usize) -> Option<f64> {
    let first = groups.first()?;
    let mut acc = Accumulator::new(&[first.counts[k].slack]);
    for &i in pick {
        acc.counts[0].add(&groups[i].counts[k]);
        acc.frames += groups[i].frames;
    }
    acc.counts[0].summary().best_f1
}

/// A 95 % bootstrap interval of `F1(a) - F1(b)`, the best F1 at slack index `k`, from `n`
/// seeded resamples of the test sequences. `paired`: `a[i]` and `b[i]` are the same sequence
/// (two networks on one test set), resampled together; otherwise each side is resampled on
/// its own (two test sets). `None` when F1 is undefined in every resample.
pub fn bootstrap_difference(
    a: &[Accumulator],
    b: &[Accumulator],
    k: usize,
    paired: bool,
    n: usize,
    seed: u64,
) -> Option<[f64; 2]> {
    if a.is_empty() || b.is_empty() || (paired && a.len() != b.len()) {
        return None;
    }
    let mut next = stream(seed);
    let mut diffs = Vec::with_capacity(n);
    for _ in 0..n {
        let pa: Vec<usize> = (0..a.len())
            .map(|_| (next() % a.len() as u64) as usize)
            .collect();
        let pb: Vec<usize> = if paired {
            pa.clone()
        } else {
            (0..b.len())
                .map(|_| (next() % b.len() as u64) as usize)
                .collect()
        };
        if let (Some(x), Some(y)) = (resampled_f1(a, &pa, k), resampled_f1(b, &pb, k)) {
            diffs.push(x - y);
        }
    }
    percentiles(diffs)
}

/// 95 % intervals of the best F1 and the average precision per slack, by resampling the
/// `groups` (test sequences) with replacement `n` times; seeded, so reproducible.
pub fn bootstrap(groups: &[Accumulator], n: usize, seed: u64) -> Vec<Interval> {
    let Some(first) = groups.first() else {
        return Vec::new();
    };
    let slacks: Vec<f64> = first.counts.iter().map(|c| c.slack).collect();
    let mut next = stream(seed);
    let mut f1s = vec![Vec::new(); slacks.len()];
    let mut aps = vec![Vec::new(); slacks.len()];
    for _ in 0..n {
        let mut acc = Accumulator::new(&slacks);
        for _ in 0..groups.len() {
            acc.merge(&groups[(next() % groups.len() as u64) as usize]);
        }
        for (i, c) in acc.counts.iter().enumerate() {
            let s = c.summary();
            if let Some(f) = s.best_f1 {
                f1s[i].push(f);
            }
            if let Some(a) = s.average_precision {
                aps[i].push(a);
            }
        }
    }
    slacks
        .iter()
        .enumerate()
        .map(|(i, &slack)| Interval {
            slack,
            best_f1: percentiles(std::mem::take(&mut f1s[i])),
            average_precision: percentiles(std::mem::take(&mut aps[i])),
            resamples: n,
        })
        .collect()
}

#[cfg(test)]
mod bootstrap_tests {
    use super::*;

    #[test]
    fn bootstrap_intervals_contain_the_estimate_and_shrink_to_it_for_identical_groups() {
        let (w, h) = (12, 8);
        let group = |shift: usize| {
            let mut a = Accumulator::new(&[0.0, 2.0]);
            let truth: Vec<bool> = (0..w * h).map(|i| i % 7 == 0).collect();
            let prob: Vec<f32> = (0..w * h)
                .map(|i| if (i + shift) % 7 == 0 { 0.9 } else { 0.1 })
                .collect();
            a.add(&prob, &truth, w, h);
            a
        };
        let same = vec![group(0), group(0), group(0)];
        let iv = bootstrap(&same, 200, 1);
        let est = same[0].counts[1].summary().best_f1.unwrap();
        let [lo, hi] = iv[1].best_f1.unwrap();
        assert!((lo - est).abs() < 1e-12 && (hi - est).abs() < 1e-12);
        let mixed = vec![group(0), group(1), group(3), group(0)];
        let iv = bootstrap(&mixed, 500, 7);
        let [lo, hi] = iv[0].best_f1.unwrap();
        assert!(lo < hi, "{lo} {hi}");
        assert_eq!(iv, bootstrap(&mixed, 500, 7), "seeded");
    }
}
