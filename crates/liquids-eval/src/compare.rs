//! A/B comparison of two evaluations: the best F1 of each and the 95 % bootstrap interval of
//! the difference, resampling test sequences (paired when both scored the same sequences).
//!
//! Reads the `sequences.json` that `liquids eval --run/--checkpoint` and every experiment
//! stage (`DIR/eval/NAME/`) write, so any two runs can be told apart, tied or not, from the
//! same numbers their reports give.

use std::path::Path;

use serde::Serialize;

use crate::evaluation::read_sequences;
use crate::metric::{bootstrap_difference, Accumulator};
use crate::{Error, Result};

/// What the 95 % interval of `B - A` says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The whole interval is above 0: B beats A.
    Held,
    /// The whole interval is below 0.
    DidNotHold,
    /// The interval holds 0.
    Tied,
}

impl Verdict {
    /// The verdict of the interval `[lo, hi]`.
    pub fn of(lo: f64, hi: f64) -> Verdict {
        if lo > 0.0 {
            Verdict::Held
        } else if hi < 0.0 {
            Verdict::DidNotHold
        } else {
            Verdict::Tied
        }
    }

    /// As the reports word it.
    pub fn words(self) -> &'static str {
        match self {
            Verdict::Held => "held",
            Verdict::DidNotHold => "did not hold",
            Verdict::Tied => "cannot be told apart",
        }
    }
}

/// Two evaluations compared at one slack.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// Slack (pixels).
    pub slack: f64,
    /// Best F1 of A and of B over all their test sequences (`None`: undefined).
    pub best_f1: [Option<f64>; 2],
    /// Test sequences of A and of B.
    pub sequences: [usize; 2],
    /// Whether both scored the same sequences, resampled together.
    pub paired: bool,
    /// Resamples drawn.
    pub resamples: usize,
    /// 95 % interval of `F1(B) - F1(A)`; `None` when F1 is undefined in every resample.
    pub difference_ci95: Option<[f64; 2]>,
    /// What the interval says; `None` with it.
    pub verdict: Option<Verdict>,
}

/// Compares the evaluations in directories `a` and `b` at `slack` (pixels, one of the levels
/// both were scored at), from `resamples` seeded resamples of the test sequences.
pub fn compare(a: &Path, b: &Path, slack: f64, resamples: usize, seed: u64) -> Result<Comparison> {
    let read = |dir: &Path| {
        read_sequences(dir).ok_or_else(|| Error::File {
            path: dir.join(crate::evaluation::SEQUENCES),
            what: "missing or unreadable: evaluate with `liquids eval --run` or \
                   `--checkpoint`, which writes the per-sequence counts"
                .into(),
        })
    };
    let (sa, mut sb) = (read(a)?, read(b)?);
    let level = |dir: &Path, s: &[(String, Accumulator)]| {
        let levels: Vec<f64> = s
            .first()
            .map(|(_, acc)| acc.counts.iter().map(|c| c.slack).collect())
            .unwrap_or_default();
        levels
            .iter()
            .position(|&l| l == slack)
            .ok_or_else(|| Error::File {
                path: dir.join(crate::evaluation::SEQUENCES),
                what: format!("no sequence scored at slack {slack} (levels {levels:?})"),
            })
    };
    let (ka, kb) = (level(a, &sa)?, level(b, &sb)?);
    // The same test sequences in any order are paired, B put in A's order.
    let mut ids_a: Vec<&String> = sa.iter().map(|(id, _)| id).collect();
    let mut ids_b: Vec<&String> = sb.iter().map(|(id, _)| id).collect();
    ids_a.sort();
    ids_b.sort();
    let paired = ids_a == ids_b;
    if paired {
        let order: std::collections::HashMap<&String, usize> =
            sa.iter().enumerate().map(|(i, (id, _))| (id, i)).collect();
        sb.sort_by_key(|(id, _)| order[id]);
    }
    // One slack level per side, so the two index alike.
    let only = |s: &[(String, Accumulator)], k: usize| -> Vec<Accumulator> {
        s.iter()
            .map(|(_, acc)| Accumulator {
                counts: vec![acc.counts[k].clone()],
                frames: acc.frames,
            })
            .collect()
    };
    let (ga, gb) = (only(&sa, ka), only(&sb, kb));
    let best = |g: &[Accumulator]| {
        let mut total = Accumulator::new(&[slack]);
        for x in g {
            total.merge(x);
        }
        total.counts[0].summary().best_f1
    };
    let difference_ci95 = bootstrap_difference(&gb, &ga, 0, paired, resamples, seed);
    Ok(Comparison {
        slack,
        best_f1: [best(&ga), best(&gb)],
        sequences: [ga.len(), gb.len()],
        paired,
        resamples,
        difference_ci95,
        verdict: difference_ci95.map(|[lo, hi]| Verdict::of(lo, hi)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::write_sequences;
    use crate::metric::tests::scored_sequence as sequence;

    #[test]
    fn a_better_run_holds_a_worse_one_does_not_and_a_run_ties_itself() {
        let dir = tempfile::tempdir().unwrap();
        let (good, bad) = (dir.path().join("good"), dir.path().join("bad"));
        let ids = |k: usize| format!("s{k:06}");
        std::fs::create_dir_all(&good).unwrap();
        std::fs::create_dir_all(&bad).unwrap();
        write_sequences(
            &good,
            &(0..8)
                .map(|k| (ids(k), sequence(true, k)))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        // The same sequences in another order are still paired.
        write_sequences(
            &bad,
            &(0..8)
                .rev()
                .map(|k| (ids(k), sequence(false, k)))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let c = compare(&bad, &good, 0.0, 200, 0).unwrap();
        assert!(c.paired);
        assert_eq!(c.sequences, [8, 8]);
        assert_eq!(c.verdict, Some(Verdict::Held), "{c:?}");
        assert!(c.best_f1[1] > c.best_f1[0]);
        let c = compare(&good, &bad, 0.0, 200, 0).unwrap();
        assert_eq!(c.verdict, Some(Verdict::DidNotHold), "{c:?}");
        let c = compare(&good, &good, 2.0, 50, 1).unwrap();
        assert_eq!(c.difference_ci95, Some([0.0, 0.0]));
        assert_eq!(c.verdict, Some(Verdict::Tied));
        // A slack neither was scored at, and a directory without counts, are named.
        let e = compare(&good, &bad, 3.0, 10, 0).unwrap_err().to_string();
        assert!(e.contains("slack 3") && e.contains("sequences.json"), "{e}");
        let e = compare(&good, dir.path(), 2.0, 10, 0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sequences.json"), "{e}");
    }

    #[test]
    fn different_test_sequences_are_compared_unpaired() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::create_dir_all(&a).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        write_sequences(
            &a,
            &(0..6)
                .map(|k| (format!("a{k}"), sequence(true, k)))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        write_sequences(
            &b,
            &(0..5)
                .map(|k| (format!("b{k}"), sequence(false, k)))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let c = compare(&a, &b, 0.0, 200, 0).unwrap();
        assert!(!c.paired);
        assert_eq!(c.sequences, [6, 5]);
        assert_eq!(c.verdict, Some(Verdict::DidNotHold), "{c:?}");
    }
}
