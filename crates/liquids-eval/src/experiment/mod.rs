//! The paper's four experiments end to end: the dataset, each network's training (the paper's
//! schedule scaled by a preset), evaluation on the test split, and `REPORT.md`. Every stage
//! leaves its output in `DIR/` and is skipped when rerun, so a crashed run resumes from the
//! last finished stage (a training stage resumes from its last checkpoint). A stage is kept
//! only while it is what the preset asks for: a run whose recorded configuration differs from
//! the preset's in more than its iteration count (which a rerun lengthens), or that grew from
//! other weights than its start now holds (a start trained again, in this invocation or an
//! interrupted one: by the digest in the run's `init.json`), is trained anew, and so is
//! everything downstream of it.

//!
//! - [`dir`]: the experiment directory's layout ([`ExperimentDir`]);
//! - [`preset`]: the presets and each stage's training configuration ([`ExperimentPreset`]);
//! - [`results`]: the report's rows, `results.json` and `stages.json`;
//! - `report`: `REPORT.md` and the figure grids;
//! - [`ship`]: the experiment's networks copied into the repository's `models/`;
//! - here: the stage runner ([`run`]) and when a stage's output is kept ([`config_differences`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use liquids_data::{generate, Experiment, Phase, Shard};
use liquids_nets::run_dir::{resolve, InitRecord, RunDir};
use liquids_nets::training::{train_observed, TrainConfig};

pub mod dir;
pub mod preset;
mod report;
pub mod results;
pub mod ship;

pub use dir::ExperimentDir;
pub use preset::{ExperimentPreset, Iterations};
pub use results::{ResultRow, Results, Row, StageTime, StageTimes, BOOTSTRAP_RESAMPLES};

use crate::evaluation::{
    read_sequences, write_curves, HeldOutSubset, HELDOUT_FRAMES, HELDOUT_SEQUENCES,
};
use crate::grid::read_selection;
use crate::metric::bootstrap;
use crate::qualitative::{display_name, QualitativeOptions};
use crate::score::Summary;
use crate::visual::VideoEncoder;
use crate::Accumulator;
use crate::{write_atomic, write_json, Error, Result};
use report::{experiment_grid, report};

/// Progress messages.
pub type Progress<'a> = &'a mut dyn FnMut(&str);

/// Runs experiments `which` at `preset` into `out` (training and scoring on `device`),
/// writing `out/REPORT.md`.
pub fn run(
    which: &[Experiment],
    preset: &ExperimentPreset,
    out: &Path,
    device: &burn::tensor::Device,
    progress: Progress,
) -> Result<Vec<Row>> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let dir = ExperimentDir::new(out);
    let mut stages: Vec<(String, f64)> = Vec::new();
    let mut times = StageTimes::read(out)?;
    let dataset = dir.dataset();
    progress("dataset");
    let t = Instant::now();
    let made = generate(
        &preset.dataset,
        &dataset,
        Shard::ALL,
        Phase::All,
        &mut |_| {},
    )?;
    let secs = t.elapsed().as_secs_f64();
    if made.sims_done + made.sequences_done > 0 {
        let went_on = made.sims_skipped + made.sequences_skipped > 0;
        times.record(out, "dataset", secs, went_on)?;
    }
    stages.push(("dataset".into(), secs));
    // E4 needs E1's LSTM-CNN, and with the init chain E2 needs E1's CNN.
    let mut order: Vec<Experiment> = which.to_vec();
    if order.iter().any(|&e| preset.needs_e1(e)) && !order.contains(&Experiment::E1) {
        order.insert(0, Experiment::E1);
    }
    order.sort_by_key(|e| Experiment::ALL.iter().position(|x| x == e));
    let device = device.clone();
    let mut rows = Vec::new();
    let mut figures = Vec::new();
    for e in order {
        for (kind, task) in ExperimentPreset::networks(e) {
            let name = format!("{}-{}", e.name(), kind.name());
            let run_dir = dir.run(&name).path().to_path_buf();
            let cfg = preset.train_config(e, kind, task, &dataset, out);
            if let Some(why) = stale(&run_dir, &cfg)? {
                progress(&format!("{name}: {why}; training it anew"));
                std::fs::remove_dir_all(&run_dir).map_err(io(&run_dir))?;
            }
            // The last checkpoint an earlier invocation left, if any: done when it reached the
            // iterations, else trained on from it (interrupted or shorter).
            let run = RunDir::new(&run_dir);
            let latest = run.latest_checkpoint().ok();
            let done = run
                .latest_state()
                .is_some_and(|s| s.iteration >= cfg.iterations);
            let resume = !done && latest.is_some() && run.exists();
            let t = Instant::now();
            if !done {
                progress(&format!("training {name}"));
                let held = match cfg.eval_every {
                    Some(_) => Some(HeldOutSubset::new(
                        &dataset,
                        e,
                        task,
                        HELDOUT_SEQUENCES,
                        HELDOUT_FRAMES,
                        cfg.loss,
                    )?),
                    None => None,
                };
                let mut score = held.as_ref().map(HeldOutSubset::hook);
                let hook = score
                    .as_mut()
                    .map(|f| f as liquids_nets::training::HeldOutFn);
                if resume {
                    train_observed(
                        None,
                        &run_dir,
                        true,
                        Some(cfg.iterations),
                        &device,
                        &mut |_| {},
                        hook,
                    )?;
                } else {
                    if run_dir.exists() {
                        std::fs::remove_dir_all(&run_dir).map_err(io(&run_dir))?;
                    }
                    train_observed(
                        Some(&cfg),
                        &run_dir,
                        false,
                        None,
                        &device,
                        &mut |_| {},
                        hook,
                    )?;
                }
            }
            let train_s = if done { 0.0 } else { t.elapsed().as_secs_f64() };
            if !done {
                times.record(out, &format!("train {name}"), train_s, resume)?;
            }
            let eval_dir = dir.eval(&name);
            let summary_path = eval_dir.join(crate::score::SUMMARY);
            let t = Instant::now();
            // Reused only when the network was not (re)trained just now and the summary, the
            // per-sequence counts and the grid's selected frames are all there: a stage
            // resumed or lengthened scores its new weights.
            if !done && eval_dir.exists() {
                std::fs::remove_dir_all(&eval_dir).map_err(io(&eval_dir))?;
            }
            let reuse = std::fs::read_to_string(&summary_path)
                .ok()
                .and_then(|s| serde_json::from_str::<Summary>(&s).ok())
                .filter(|_| read_selection(&eval_dir).is_some())
                .zip(read_sequences(&eval_dir));
            let (summary, per_sequence, eval_s) = match reuse {
                Some((s, per)) => (s, per, 0.0),
                None => {
                    progress(&format!("evaluating {name}"));
                    let ckpt = RunDir::new(&run_dir).latest_weights()?;
                    let net = liquids_nets::checkpoint::load(&ckpt, None, None, &device)?;
                    let done = crate::evaluation::evaluate_into(
                        &net,
                        &dataset,
                        e,
                        task,
                        &crate::DEFAULT_SLACKS,
                        &eval_dir,
                        QualitativeOptions::new(Some(0), display_name(kind)),
                        VideoEncoder::default(),
                        &device,
                    )?;
                    let secs = t.elapsed().as_secs_f64();
                    times.record(out, &format!("eval {name}"), secs, false)?;
                    (done.summary, done.per_sequence, secs)
                }
            };
            write_curves(&run_dir, &eval_dir, &format!("{name}: learning curves"))?;
            let groups: Vec<Accumulator> = per_sequence.iter().map(|(_, a)| a.clone()).collect();
            let ci95 = bootstrap(&groups, BOOTSTRAP_RESAMPLES, 0);
            stages.push((format!("train {name}"), train_s));
            stages.push((format!("eval {name}"), eval_s));
            rows.push(Row {
                experiment: e,
                model: kind,
                task,
                summary,
                sequences: per_sequence.len(),
                seconds: [train_s, eval_s],
                ci95,
                per_sequence,
            });
        }
        figures.push(experiment_grid(e, &dataset, out)?);
    }
    write_json(
        &dir.file(ExperimentDir::RESULTS),
        &Results::new(preset, &rows),
    )?;
    let report = report(preset, &rows, &stages, &times, &figures);
    let p = dir.file(ExperimentDir::REPORT);
    write_atomic(&p, report.as_bytes())?;
    Ok(rows)
}

/// Why the run in `run_dir` can be neither kept nor resumed as the stage `cfg` describes, or
/// `None` when there is no run there or it fits: it grew from other weights than its start
/// (`cfg.init`) now holds (see [`start_changed`]), or its recorded `config.json` differs from
/// `cfg` (see [`config_differences`]). A `config.json` that cannot be read is an error, not a
/// reason to delete the run.
fn stale(run_dir: &Path, cfg: &TrainConfig) -> Result<Option<String>> {
    let run = RunDir::new(run_dir);
    if !run.exists() {
        return Ok(None);
    }
    if let Some(init) = cfg.init.as_deref() {
        if let Some(why) = start_changed(run_dir, init)? {
            let start = init.file_name().unwrap_or_default().to_string_lossy();
            return Ok(Some(format!("its start, runs/{start}, {why}")));
        }
    }
    let diffs = config_differences(&run.config()?, cfg);
    Ok((!diffs.is_empty()).then(|| {
        format!(
            "its config.json differs from the preset's ({})",
            diffs.join(", ")
        )
    }))
}

/// Why the run in `run_dir` did not grow from the weights its start `init` holds now, or
/// `None` when it did (or has no checkpoint yet: then it starts again anyway). By the
/// run's `init.json` (the SHA-256 of the weights it read), so a start retrained or lengthened
/// in any invocation, an interrupted one included, is seen, and one retrained to the same
/// bytes (training is deterministic) is not a change. A run from before `init.json` was kept
/// is judged by modification time, as `make` does: stale when the start's weights were
/// written after the run's first checkpoint.
fn start_changed(run_dir: &Path, init: &Path) -> Result<Option<String>> {
    let run = RunDir::new(run_dir);
    let Some(first) = run.checkpoint_weights().into_iter().next() else {
        return Ok(None);
    };
    match run.init_record()? {
        Some(then) => Ok((then.sha256 != InitRecord::of(init)?.sha256)
            .then(|| "holds other weights than it was trained from (init.json)".to_string())),
        None => {
            let written = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
            let (start, own) = (written(&resolve(init)?.weights), written(&first));
            Ok(match (start, own) {
                (Some(s), Some(o)) if s > o => {
                    Some("was written after it (no init.json, judged by modification time)".into())
                }
                _ => None,
            })
        }
    }
}

/// The fields in which two training configurations differ, as `field: old -> new` (nested
/// fields dotted, such as `loss.negative`). Not compared: `iterations` and `checkpoint_every`
/// (a stage lengthened trains on from its checkpoint), `workers` (training's bytes do not
/// depend on it) and the directory of `dataset` and `init` (an experiment directory can be
/// moved; `init` is compared by the run it names).
pub fn config_differences(old: &TrainConfig, new: &TrainConfig) -> Vec<String> {
    fn flat(prefix: &str, v: serde_json::Value, out: &mut BTreeMap<String, serde_json::Value>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    let key = if prefix.is_empty() {
                        k
                    } else {
                        format!("{prefix}.{k}")
                    };
                    flat(&key, v, out);
                }
            }
            v => {
                out.insert(prefix.to_string(), v);
            }
        }
    }
    let fields = |c: &TrainConfig| {
        // Through the text `config.json` holds, so an f32 reads as written (0.2, not the
        // f64 nearest to the f32).
        let mut m = BTreeMap::new();
        let text = serde_json::to_string(c).unwrap_or_default();
        if let Ok(v) = serde_json::from_str(&text) {
            flat("", v, &mut m);
        }
        for k in ["iterations", "checkpoint_every", "workers", "dataset"] {
            m.remove(k);
        }
        let run = c
            .init
            .as_deref()
            .and_then(Path::file_name)
            .map(|n| serde_json::Value::from(n.to_string_lossy().into_owned()));
        m.insert("init".into(), run.unwrap_or(serde_json::Value::Null));
        m
    };
    let (a, b) = (fields(old), fields(new));
    let shown = |v: Option<&serde_json::Value>| v.map_or("(absent)".into(), |v| v.to_string());
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k}: {} -> {}", shown(a.get(k)), shown(b.get(k))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use liquids_data::Target;
    use liquids_nets::loss::LossWeights;
    use liquids_nets::ModelKind;

    #[test]
    fn a_stage_config_differs_in_what_it_trains_not_in_its_length_workers_or_directory() {
        let p = ExperimentPreset::named("standard").unwrap();
        let stage = |o: &str| {
            let o = Path::new(o);
            p.train_config(
                Experiment::E1,
                ModelKind::Lstm,
                Target::Detection,
                &o.join("dataset"),
                o,
            )
        };
        let a = stage("/a");
        let mut b = stage("/moved/b");
        b.iterations *= 2;
        b.checkpoint_every *= 2;
        b.workers += 5;
        assert_eq!(config_differences(&a, &b), Vec::<String>::new());
        b.loss.negative = 0.5;
        b.init = Some("/moved/b/runs/e3-cnn".into());
        assert_eq!(
            config_differences(&a, &b),
            [
                "init: \"e1-cnn\" -> \"e3-cnn\"",
                "loss.negative: 0.3 -> 0.5"
            ]
        );
        // A field left out of the file at its default (negative_repeat at 1) and set.
        b.negative_repeat = 3;
        assert!(config_differences(&a, &b).contains(&"negative_repeat: (absent) -> 3".into()));
    }

    #[test]
    fn standard_trains_the_detection_cnn_longest_at_background_weight_0_3_and_tracking_as_before() {
        let p = ExperimentPreset::named("standard").unwrap();
        let (d, o) = (Path::new("D"), Path::new("O"));
        let paper = LossWeights::default();
        let heavier = LossWeights {
            positive: 1.0,
            negative: 0.3,
        };
        for (e, kind, task, iterations, loss) in [
            (
                Experiment::E1,
                ModelKind::Cnn,
                Target::Detection,
                3000,
                heavier,
            ),
            (
                Experiment::E1,
                ModelKind::MfCnn,
                Target::Detection,
                600,
                heavier,
            ),
            (
                Experiment::E1,
                ModelKind::Lstm,
                Target::Detection,
                320,
                heavier,
            ),
            (
                Experiment::E2,
                ModelKind::Lstm,
                Target::Detection,
                320,
                heavier,
            ),
            (
                Experiment::E3,
                ModelKind::Cnn,
                Target::Tracking,
                1500,
                paper,
            ),
            (
                Experiment::E3,
                ModelKind::Lstm,
                Target::Tracking,
                300,
                paper,
            ),
            (Experiment::E4, ModelKind::Lstm, Target::Both, 320, paper),
        ] {
            let c = p.train_config(e, kind, task, d, o);
            assert_eq!((c.iterations, c.loss), (iterations, loss), "{e} {kind:?}");
            assert_eq!(p.iterations_of(e, kind), iterations, "{e} {kind:?}");
        }
    }

    #[test]
    fn standard_trains_its_detection_lstms_over_whole_sequences() {
        let p = ExperimentPreset::named("standard").unwrap();
        let frames = (p.dataset.frames[1] - p.dataset.frames[0]) as usize;
        let (d, o) = (Path::new("D"), Path::new("O"));
        let cfg = |e, task| p.train_config(e, ModelKind::Lstm, task, d, o);
        for e in [Experiment::E1, Experiment::E2] {
            let c = cfg(e, Target::Detection);
            assert_eq!((c.unroll, c.bptt, c.iterations), (frames, 12, 320), "{e}");
            // The frames of 2,400 items of 12.
            assert_eq!(c.iterations * c.unroll, 2400 * 12);
        }
        let c = cfg(Experiment::E3, Target::Tracking);
        assert_eq!((c.unroll, c.bptt, c.iterations), (12, 12, 300));
        // E4 as the detection LSTM-CNNs: whole sequences, 320 of them.
        let c = cfg(Experiment::E4, Target::Both);
        assert_eq!((c.unroll, c.bptt, c.iterations), (frames, 12, 320));
        assert_eq!(p.iterations_of(Experiment::E4, ModelKind::Lstm), 320);
        // The paper's E4 is a tracking network: the tracking unroll.
        let paper = ExperimentPreset::named("paper").unwrap();
        let c = paper.train_config(Experiment::E4, ModelKind::Lstm, Target::Both, d, o);
        assert_eq!(
            (c.unroll, c.iterations),
            (paper.tracking_unroll, paper.iterations.e4_lstm)
        );
        // Without `bptt`, an unroll is one chunk of at most 32 frames.
        let c = paper.train_config(Experiment::E3, ModelKind::Lstm, Target::Tracking, d, o);
        assert_eq!((c.unroll, c.bptt), (160, 32));
        assert_eq!(
            paper.iterations_of(Experiment::E1, ModelKind::Lstm),
            paper.iterations.detection_lstm
        );
        // Every stage reads its own field.
        let mut q = ExperimentPreset::named("quick").unwrap();
        q.iterations = Iterations {
            detection_cnn: 1,
            detection_mfcnn: 2,
            detection_lstm: 3,
            tracking_cnn: 4,
            tracking: 5,
            e4_lstm: 6,
        };
        let got: Vec<usize> = [
            (Experiment::E1, ModelKind::Cnn),
            (Experiment::E1, ModelKind::MfCnn),
            (Experiment::E1, ModelKind::Lstm),
            (Experiment::E2, ModelKind::Lstm),
            (Experiment::E3, ModelKind::Cnn),
            (Experiment::E3, ModelKind::MfCnn),
            (Experiment::E3, ModelKind::Lstm),
            (Experiment::E4, ModelKind::Lstm),
        ]
        .iter()
        .map(|&(e, k)| q.iterations_of(e, k))
        .collect();
        assert_eq!(got, [1, 2, 3, 3, 4, 5, 5, 6]);
    }
}
