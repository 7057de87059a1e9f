//! What an experiment records: the rows of its report, `results.json` (for machines) and
//! `stages.json` (each stage's wall time).

use std::collections::BTreeMap;
use std::path::Path;

use liquids_data::Experiment;
use liquids_data::Target;
use liquids_nets::ModelKind;
use serde::{Deserialize, Serialize};

use super::preset::ExperimentPreset;
use crate::metric::Interval;
use crate::score::Summary;
use crate::{write_json, Accumulator, Error, Result};

/// One row of the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Experiment.
    pub experiment: Experiment,
    /// Network.
    pub model: ModelKind,
    /// Target.
    pub task: Target,
    /// The evaluation summary on the test split.
    pub summary: Summary,
    /// Test sequences.
    pub sequences: usize,
    /// Seconds of training and of evaluation in the run that did them (0 when reused).
    pub seconds: [f64; 2],
    /// 95 % intervals per slack from resampling the test sequences ([`BOOTSTRAP_RESAMPLES`]).
    pub ci95: Vec<Interval>,
    /// Each test sequence's counts, in id order.
    #[serde(skip)]
    pub per_sequence: Vec<(String, Accumulator)>,
}

/// Resamples of the test sequences behind every interval an experiment reports.
pub const BOOTSTRAP_RESAMPLES: usize = 1000;

/// `results.json`: an experiment's figures, for machines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// The preset's name.
    pub preset: String,
    /// One row per network evaluated.
    pub rows: Vec<ResultRow>,
}

/// One row of `results.json`. Maps are keyed by the slack in pixels (`"2"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// `e1` .. `e4`.
    pub experiment: Experiment,
    /// `cnn`, `mfcnn` or `lstm`.
    pub model: ModelKind,
    /// `detection`, `tracking` or `both`.
    pub task: Target,
    /// Best F1 over thresholds, per slack (`null`: undefined).
    pub best_f1: BTreeMap<String, Option<f64>>,
    /// Average precision, per slack.
    pub average_precision: BTreeMap<String, Option<f64>>,
    /// 95 % bootstrap interval of the best F1, per slack.
    pub best_f1_ci95: BTreeMap<String, Option<[f64; 2]>>,
    /// Each test sequence's own best F1, per slack (which sequences the network misses).
    pub per_sequence_best_f1: BTreeMap<String, BTreeMap<String, Option<f64>>>,
    /// Test sequences.
    pub test_sequences: usize,
    /// Test frames.
    pub test_frames: usize,
    /// Training iterations.
    pub iterations: usize,
}

/// The key of slack `s` (pixels) in `results.json`: `"2"`, `"0.5"`.
fn slack_key(s: f64) -> String {
    if s.fract() == 0.0 {
        format!("{}", s as i64)
    } else {
        format!("{s}")
    }
}

impl Results {
    /// Reads `results.json` of the experiment in `dir`.
    pub fn read(dir: &Path) -> Result<Results> {
        let p = dir.join(super::dir::ExperimentDir::RESULTS);
        let text = std::fs::read_to_string(&p).map_err(|source| Error::Io {
            path: p.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| Error::File {
            path: p,
            what: e.to_string(),
        })
    }

    /// The results of `rows` at `preset`.
    pub fn new(preset: &ExperimentPreset, rows: &[Row]) -> Results {
        let rows = rows
            .iter()
            .map(|r| ResultRow {
                experiment: r.experiment,
                model: r.model,
                task: r.task,
                best_f1: r
                    .summary
                    .slacks
                    .iter()
                    .map(|x| (slack_key(x.slack), x.best_f1))
                    .collect(),
                average_precision: r
                    .summary
                    .slacks
                    .iter()
                    .map(|x| (slack_key(x.slack), x.average_precision))
                    .collect(),
                best_f1_ci95: r
                    .ci95
                    .iter()
                    .map(|x| (slack_key(x.slack), x.best_f1))
                    .collect(),
                per_sequence_best_f1: r
                    .per_sequence
                    .iter()
                    .map(|(id, a)| {
                        let by_slack = a
                            .counts
                            .iter()
                            .map(|c| (slack_key(c.slack), c.summary().best_f1))
                            .collect();
                        (id.clone(), by_slack)
                    })
                    .collect(),
                test_sequences: r.sequences,
                test_frames: r.summary.frames,
                iterations: preset.iterations_of(r.experiment, r.model),
            })
            .collect();
        Results {
            preset: preset.name.clone(),
            rows,
        }
    }
}

/// `DIR/stages.json`: the wall time of each stage (`dataset`, `train <e>-<net>`,
/// `eval <e>-<net>`), summed over the invocations that worked on it, so a run made in several
/// invocations still reports what each stage cost. Owned here; written atomically after each
/// stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes(pub BTreeMap<String, StageTime>);

/// One stage's entry in `stages.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// Wall time (s) of the recorded work on the stage.
    pub seconds: f64,
    /// The stage went on from output an interrupted invocation left, whose time was not
    /// recorded: `seconds` is then a lower bound.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub resumed: bool,
}

impl StageTimes {
    /// The file's name in the experiment directory.
    pub const FILE: &'static str = "stages.json";

    /// The times recorded in `dir` (none when the file is absent).
    pub fn read(dir: &Path) -> Result<StageTimes> {
        let p = dir.join(Self::FILE);
        match std::fs::read_to_string(&p) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| Error::File {
                path: p,
                what: e.to_string(),
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(StageTimes::default()),
            Err(source) => Err(Error::Io { path: p, source }),
        }
    }

    /// Records `seconds` of work on `stage` and writes the file: work from scratch replaces
    /// the entry; work that `went_on` from earlier output adds to the entry that output's
    /// invocation recorded, or, with none, starts one marked `resumed`.
    pub fn record(&mut self, dir: &Path, stage: &str, seconds: f64, went_on: bool) -> Result<()> {
        let entry = match (went_on, self.0.get(stage)) {
            (true, Some(t)) => StageTime {
                seconds: t.seconds + seconds,
                resumed: t.resumed,
            },
            (went_on, _) => StageTime {
                seconds,
                resumed: went_on,
            },
        };
        self.0.insert(stage.to_string(), entry);
        write_json(&dir.join(Self::FILE), self)
    }
}
