//! A tiny end-to-end experiment (run once, [`first`]): dataset, training, evaluation, report;
//! then, on a copy, a rerun reuses every stage, a lost stage is redone, a lengthened one trained on and scored anew, and one whose
//! config or start changed trained anew with everything after it.

use burn::tensor::Device;
use liquids_data::Experiment;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use liquids_eval::experiment::{run, ExperimentPreset, Row, StageTimes};
use liquids_nets::run_dir::RunDir;
use liquids_nets::ModelKind;

/// The tiny experiment (E3 and E4, which pulls in E1), run once for every test of this file;
/// the tests that change it work on a copy.
struct First {
    _dir: tempfile::TempDir,
    out: PathBuf,
    preset: ExperimentPreset,
    rows: Vec<Row>,
    stages: Vec<String>,
    report: String,
    /// The run's wall time (s).
    seconds: f64,
}

fn first() -> &'static First {
    static FIRST: OnceLock<First> = OnceLock::new();
    FIRST.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("exp");
        let preset = liquids_fixtures::experiment();
        let mut stages = Vec::new();
        let t0 = Instant::now();
        let rows = run(
            &[Experiment::E3, Experiment::E4],
            &preset,
            &out,
            &Device::flex(),
            &mut |m| stages.push(m.to_string()),
        )
        .unwrap();
        let seconds = t0.elapsed().as_secs_f64();
        let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
        First {
            _dir: dir,
            out,
            preset,
            rows,
            stages,
            report,
            seconds,
        }
    })
}

/// A copy of the directory `from` at `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

#[test]
fn e4_pulls_in_e1_and_every_stage_is_trained() {
    let f = first();
    let (rows, stages) = (&f.rows, &f.stages);
    // E4 pulls in E1 (its LSTM-CNN starts from E1's).
    let names: Vec<String> = rows
        .iter()
        .map(|r| format!("{}-{}", r.experiment, r.model))
        .collect();
    assert_eq!(
        names,
        ["e1-cnn", "e1-mfcnn", "e1-lstm", "e3-cnn", "e3-mfcnn", "e3-lstm", "e4-lstm"]
    );
    assert!(stages.iter().any(|s| s == "training e4-lstm"));
}

#[test]
fn the_init_chain_and_the_presets_rates_and_augmentation_reach_every_run() {
    let f = first();
    let (out, preset) = (&f.out, &f.preset);
    // The init chain: E1's MF-CNN and LSTM-CNN from E1's CNN, E4 from E1's LSTM-CNN, E3 at
    // random; the CNNs train for their own number of iterations.
    let init = |name: &str| {
        let c: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("runs").join(name).join("config.json")).unwrap(),
        )
        .unwrap();
        (
            c["init"]
                .as_str()
                .map(|p| p.rsplit('/').next().unwrap().to_string()),
            c["iterations"].clone(),
        )
    };
    assert_eq!(init("e1-cnn"), (None, 4.into()));
    assert_eq!(init("e1-mfcnn"), (Some("e1-cnn".into()), 3.into()));
    assert_eq!(init("e1-lstm"), (Some("e1-cnn".into()), 3.into()));
    assert_eq!(init("e4-lstm"), (Some("e1-lstm".into()), 3.into()));
    assert_eq!(init("e3-lstm"), (Some("e3-cnn".into()), 3.into()));
    assert_eq!(init("e3-mfcnn"), (Some("e3-cnn".into()), 3.into()));
    assert_eq!(init("e3-cnn"), (None, 4.into()));
    // The networks that start from another's weights fine-tune at `init_lr`, their trunk at
    // `init_trunk_lr` of it (frozen in `tiny`); every run records the preset's schedule and
    // augmentation.
    let (fine, trunk) = (preset.init_lr.unwrap(), preset.init_trunk_lr.unwrap());
    for (name, lr, trunk_lr) in [
        ("e1-cnn", preset.lr, 1.0),
        ("e1-lstm", fine, trunk),
        ("e4-lstm", fine, trunk),
        ("e3-mfcnn", fine, trunk),
        ("e3-cnn", preset.lr, 1.0),
    ] {
        let c: liquids_nets::training::TrainConfig = serde_json::from_str(
            &std::fs::read_to_string(out.join("runs").join(name).join("config.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(c.lr, lr, "{name}");
        assert_eq!(c.trunk_lr, trunk_lr, "{name}");
        assert_eq!(c.lr_schedule, preset.lr_schedule, "{name}");
        assert_eq!(c.augment, preset.augment, "{name}");
        // The detection networks at the preset's loss weights, the others at the paper's.
        let loss = match c.task {
            liquids_data::Target::Detection => preset.detection_loss.unwrap(),
            _ => liquids_nets::loss::LossWeights::default(),
        };
        assert_eq!(c.loss, loss, "{name}");
    }
}

#[test]
fn lstms_started_from_a_cnn_start_fitted_to_it_and_the_report_links_every_evaluation() {
    let f = first();
    let (out, rows, report) = (&f.out, &f.rows, &f.report);
    // The LSTM-CNNs that start from a CNN start fitted to it (`tiny` sets `lstm_start:
    // distil`); E4, which starts from an LSTM-CNN, takes its weights as they are.
    for (name, fitted) in [("e1-lstm", true), ("e3-lstm", true), ("e4-lstm", false)] {
        let run = out.join("runs").join(name);
        let c: liquids_nets::training::TrainConfig =
            serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap())
                .unwrap();
        let start = run.join("start.json");
        assert_eq!(start.exists(), fitted, "{name}");
        assert_eq!(
            c.lstm_start == liquids_nets::training::LstmStart::Distil,
            fitted,
            "{name}"
        );
        if fitted {
            let r: liquids_nets::distil::DistilReport =
                serde_json::from_str(&std::fs::read_to_string(start).unwrap()).unwrap();
            assert!(r.residual < r.residual_random, "{name}: {r:?}");
        }
    }
    assert!(
        report.contains("| e3 | lstm | tracking |") && report.contains("paper's findings"),
        "{report}"
    );
    for r in rows {
        let eval = out
            .join("eval")
            .join(format!("{}-{}", r.experiment, r.model));
        assert!(eval.join("pr.svg").exists());
        let png = image::open(eval.join("pr.png")).unwrap();
        assert_eq!((png.width(), png.height()), (640, 480));
        assert!(report.contains(&format!("(eval/{}-{}/pr.png)", r.experiment, r.model)));
        // The selected frames of the grid (every test sequence has liquid in `tiny`).
        let index = std::fs::read_to_string(eval.join("selected/index.json")).unwrap();
        assert!(index.contains("\"frame\""), "{index}");
        assert!(eval.join("grid.png").exists());
        assert_eq!(r.summary.slacks.len(), 5);
    }
}

#[test]
fn one_grid_per_experiment_shows_input_labels_and_each_network() {
    let f = first();
    let (out, report) = (&f.out, &f.report);
    // One grid per experiment: input, labels and a column per network.
    for (e, nets) in [("e1", 3), ("e3", 3), ("e4", 1)] {
        let g = image::open(out.join(format!("figures/{e}-grid.png"))).unwrap();
        let tile = image::open(out.join("eval/e1-cnn/grid.png")).unwrap();
        // Tiles are 40x32 frames scaled 3 times: 120 wide, 4 pixels apart, 26 of margins.
        assert_eq!(g.width(), 26 + (2 + nets) * 120 + (1 + nets) * 4, "{e}");
        assert_eq!(tile.width(), 26 + 3 * 120 + 2 * 4);
        assert!(
            report.contains(&format!("(figures/{e}-grid.png)")),
            "{report}"
        );
    }
}

#[test]
fn results_json_holds_the_summaries_numbers_and_an_interval_around_each_f1() {
    let f = first();
    let (out, preset, rows, report) = (&f.out, &f.preset, &f.rows, &f.report);
    // results.json: one row per network, the numbers of the summaries, an interval around
    // each defined F1; summary.json is the same object `liquids eval` writes.
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["preset"], "tiny");
    let jrows = results["rows"].as_array().unwrap();
    assert_eq!(jrows.len(), rows.len());
    for (j, r) in jrows.iter().zip(rows) {
        assert_eq!(j["experiment"], r.experiment.name());
        assert_eq!(j["model"], r.model.name());
        assert_eq!(j["test_sequences"], r.sequences);
        assert_eq!(j["test_frames"], r.summary.frames);
        let per = j["per_sequence_best_f1"].as_object().unwrap();
        assert_eq!(per.len(), r.sequences);
        assert!(per.values().all(|v| v.as_object().unwrap().len() == 5));
        assert_eq!(j["iterations"], preset.iterations_of(r.experiment, r.model));
        let f1 = r.summary.slacks[2].best_f1;
        let jf = j["best_f1"]["2"].as_f64();
        assert!(
            jf.zip(f1).map_or(jf == f1, |(p, q)| (p - q).abs() < 1e-12),
            "{jf:?} {f1:?}"
        );
        if let Some(f) = f1 {
            let ci = j["best_f1_ci95"]["2"].as_array().unwrap();
            let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
            assert!(
                lo <= hi && (0.0..=1.0).contains(&lo) && hi <= 1.0,
                "{ci:?} around {f}"
            );
        }
        let eval = out
            .join("eval")
            .join(format!("{}-{}", r.experiment, r.model));
        let summary: liquids_eval::score::Summary =
            serde_json::from_str(&std::fs::read_to_string(eval.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary.frames, r.summary.frames);
        for (x, y) in summary.slacks.iter().zip(&r.summary.slacks) {
            assert_eq!(x.truth_pixels, y.truth_pixels);
            assert!(x
                .best_f1
                .zip(y.best_f1)
                .is_none_or(|(p, q)| (p - q).abs() < 1e-12));
        }
    }
    assert!(
        report.contains("95 % bootstrap interval of the difference"),
        "{report}"
    );
}

#[test]
fn held_out_scores_while_training_are_drawn_as_learning_curves() {
    let f = first();
    let (out, preset, rows, report) = (&f.out, &f.preset, &f.rows, &f.report);
    // Scored while training at iteration 2 and at the end (3, or 4 for the CNNs), drawn as
    // learning curves.
    for r in rows {
        let name = format!("{}-{}", r.experiment, r.model);
        let m = RunDir::new(out.join("runs").join(&name)).metrics().unwrap();
        let scored: Vec<usize> = m
            .iter()
            .filter(|m| m.heldout_loss.is_some_and(f64::is_finite))
            .map(|m| m.iteration)
            .collect();
        assert_eq!(
            scored,
            [2, preset.iterations_of(r.experiment, r.model)],
            "{name}"
        );
        // The training subset is scored at the same iterations, on other frames than the
        // held-out one (the splits share no sequence), so its loss is its own.
        let trained: Vec<usize> = m
            .iter()
            .filter(|m| m.train_subset_loss.is_some_and(f64::is_finite))
            .map(|m| m.iteration)
            .collect();
        assert_eq!(trained, scored, "{name}");
        assert!(
            m.iter()
                .filter(|m| m.heldout_loss.is_some())
                .any(|m| m.train_subset_loss != m.heldout_loss),
            "{name}: the training subset scored the held-out frames"
        );
        let png = image::open(out.join("eval").join(&name).join("curves.png")).unwrap();
        assert_eq!((png.width(), png.height()), (640, 480));
        assert!(
            report.contains(&format!("(eval/{name}/curves.png)")),
            "{report}"
        );
    }
}

#[test]
fn tracking_f1_is_defined_on_the_tiny_test_frames() {
    let f = first();
    let rows = &f.rows;
    // Tracking has liquid in the test frames: its F1 is defined.
    assert!(rows
        .iter()
        .filter(|r| r.experiment == Experiment::E3)
        .all(|r| r.summary.slacks[2].best_f1.is_some()));
}

#[test]
fn stages_json_records_each_stages_wall_time_within_the_run() {
    let f = first();
    let (out, rows) = (&f.out, &f.rows);
    // `stages.json` records each stage's wall time, the rows' own.
    let times = StageTimes::read(out).unwrap();
    // Every stage took time, and together no more than the run did.
    let total: f64 = times.0.values().map(|t| t.seconds).sum();
    assert!(
        times.0["dataset"].seconds > 0.0 && total <= f.seconds,
        "stages {total} s, the run {} s",
        f.seconds
    );
    for r in rows {
        let name = format!("{}-{}", r.experiment, r.model);
        // (Read back from JSON: equal to ~1 ulp.)
        let close = |stage: String, s: f64| (times.0[&stage].seconds - s).abs() < 1e-9;
        assert!(close(format!("train {name}"), r.seconds[0]), "{name}");
        assert!(close(format!("eval {name}"), r.seconds[1]), "{name}");
    }
    assert_eq!(times.0.len(), 1 + 2 * rows.len());
    assert!(times.0.values().all(|t| !t.resumed));
}

#[test]
fn a_rerun_reuses_every_stage_and_redoes_only_what_was_lost_lengthened_or_changed() {
    let f = first();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    copy_dir(&f.out, &out);
    let (preset, rows) = (&f.preset, &f.rows);
    let times = StageTimes::read(&out).unwrap();
    // A rerun does no work; removing one evaluation redoes only that stage.
    let mut again = Vec::new();
    let rows2 = run(
        &[Experiment::E3, Experiment::E4],
        &preset,
        &out,
        &Device::flex(),
        &mut |m| again.push(m.to_string()),
    )
    .unwrap();
    assert_eq!(again, ["dataset"], "{again:?}");
    assert!(rows2.iter().all(|r| r.seconds == [0.0, 0.0]));
    // ... and its report gives the stages' recorded times, not the rerun's zeros.
    assert_eq!(StageTimes::read(&out).unwrap(), times);
    let report2 = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let e1 = rows[0].seconds[0];
    assert!(
        report2.contains(&format!(
            "- train e1-cnn: {e1:.1} s (this invocation 0.0 s; reused from an earlier invocation)"
        )),
        "{report2}"
    );
    // The reused summaries are the same numbers (read back from JSON: equal to ~1 ulp).
    for (a, b) in rows.iter().zip(&rows2) {
        for (x, y) in a.summary.slacks.iter().zip(&b.summary.slacks) {
            assert_eq!(x.truth_pixels, y.truth_pixels);
            match (x.best_f1, y.best_f1) {
                (Some(p), Some(q)) => assert!((p - q).abs() < 1e-12),
                (p, q) => assert_eq!(p, q),
            }
        }
    }
    // An evaluation whose grid frames are lost is redone too.
    std::fs::remove_dir_all(out.join("eval/e3-cnn")).unwrap();
    std::fs::remove_file(out.join("eval/e3-lstm/selected/index.json")).unwrap();
    let mut third = Vec::new();
    run(
        &[Experiment::E3],
        &preset,
        &out,
        &Device::flex(),
        &mut |m| third.push(m.to_string()),
    )
    .unwrap();
    assert_eq!(
        third,
        ["dataset", "evaluating e3-cnn", "evaluating e3-lstm"],
        "{third:?}"
    );
    assert!(out.join("eval/e3-lstm/selected/index.json").exists());
    // A stage lengthened trains on from its checkpoint and scores its new weights, not the
    // evaluation of the shorter run.
    let mut longer = preset.clone();
    longer.iterations.tracking = preset.iterations_of(Experiment::E3, ModelKind::Lstm) + 1;
    let mut want = vec!["dataset".to_string()];
    for (kind, _) in ExperimentPreset::networks(Experiment::E3) {
        if longer.iterations_of(Experiment::E3, kind) != preset.iterations_of(Experiment::E3, kind)
        {
            want.push(format!("training e3-{}", kind.name()));
            want.push(format!("evaluating e3-{}", kind.name()));
        }
    }
    assert!(want.len() > 1);
    let mut fourth = Vec::new();
    let rows4 = run(
        &[Experiment::E3],
        &longer,
        &out,
        &Device::flex(),
        &mut |m| fourth.push(m.to_string()),
    )
    .unwrap();
    assert_eq!(fourth, want, "{fourth:?}");
    let lstm = rows4.iter().find(|r| r.model == ModelKind::Lstm).unwrap();
    assert!(lstm.seconds[0] > 0.0 && lstm.seconds[1] > 0.0);
    // The lengthened stage's time is the shorter run's and this one's together.
    let first = rows
        .iter()
        .find(|r| r.experiment == Experiment::E3 && r.model == ModelKind::Lstm);
    let t = StageTimes::read(&out).unwrap().0["train e3-lstm"];
    assert!((t.seconds - (first.unwrap().seconds[0] + lstm.seconds[0])).abs() < 1e-9);
    assert!(!t.resumed);
    // A stage whose recorded config differs from the preset's in more than its length is
    // trained anew.
    let mut other = longer.clone();
    other.augment.colour += 0.25;
    let mut fifth = Vec::new();
    run(&[Experiment::E3], &other, &out, &Device::flex(), &mut |m| {
        fifth.push(m.to_string())
    })
    .unwrap();
    let colour = |c: f32| format!("augment.colour: {} -> {}", c, c + 0.25);
    assert_eq!(
        fifth[..4],
        [
            "dataset".to_string(),
            format!(
                "e3-cnn: its config.json differs from the preset's ({}); training it anew",
                colour(longer.augment.colour)
            ),
            "training e3-cnn".into(),
            "evaluating e3-cnn".into(),
        ],
        "{fifth:?}"
    );
    // (The retrained E3 CNN is its old weights to the byte: tracking reads no colours. What
    // trains its MF-CNN and LSTM-CNN anew is their own colour jitter.)
    for name in ["e3-mfcnn", "e3-lstm"] {
        assert!(
            fifth.contains(&format!(
                "{name}: its config.json differs from the preset's ({}); training it anew",
                colour(longer.augment.colour)
            )),
            "{fifth:?}"
        );
        assert!(fifth.contains(&format!("training {name}")), "{fifth:?}");
    }
    for name in ["e3-cnn", "e3-mfcnn", "e3-lstm"] {
        let run = out.join("runs").join(name);
        let c = RunDir::new(&run).config().unwrap();
        assert_eq!(c.augment, other.augment, "{name}");
        // Trained from its first iteration, not on from the old run's checkpoints.
        let its: Vec<usize> = RunDir::new(&run)
            .metrics()
            .unwrap()
            .iter()
            .map(|m| m.iteration)
            .collect();
        assert_eq!(its.first(), Some(&1), "{name}: {its:?}");
        assert!(its.windows(2).all(|w| w[0] < w[1]), "{name}: {its:?}");
    }
    // A start trained on in an invocation that stopped before the stages downstream (here
    // by `liquids train` itself): the next invocation keeps the start, which has its
    // iterations, and trains anew what grew from its old weights; by init.json, or for a run
    // without one (made before runs kept it) by modification time.
    let cnn = out.join("runs/e3-cnn");
    let its = RunDir::new(&cnn).metrics().unwrap().len();
    std::fs::remove_file(out.join("runs/e3-lstm/init.json")).unwrap();
    liquids_nets::training::train(
        None,
        &cnn,
        true,
        Some(its + 1),
        &Device::flex(),
        &mut |_| {},
    )
    .unwrap();
    let mut sixth = Vec::new();
    run(&[Experiment::E3], &other, &out, &Device::flex(), &mut |m| {
        sixth.push(m.to_string())
    })
    .unwrap();
    assert!(!sixth.contains(&"training e3-cnn".to_string()), "{sixth:?}");
    assert!(
        sixth.contains(
            &"e3-mfcnn: its start, runs/e3-cnn, holds other weights than it was trained from \
              (init.json); training it anew"
                .to_string()
        ),
        "{sixth:?}"
    );
    assert!(
        sixth.contains(
            &"e3-lstm: its start, runs/e3-cnn, was written after it (no init.json, judged by \
              modification time); training it anew"
                .to_string()
        ),
        "{sixth:?}"
    );
    // Trained again from the same start, deterministically: kept from here on.
    let mut seventh = Vec::new();
    run(&[Experiment::E3], &other, &out, &Device::flex(), &mut |m| {
        seventh.push(m.to_string())
    })
    .unwrap();
    assert!(
        !seventh.iter().any(|m| m.starts_with("training")),
        "{seventh:?}"
    );
}

#[test]
fn an_unknown_preset_is_named() {
    // An unknown preset is named.
    assert!(ExperimentPreset::named("huge")
        .unwrap_err()
        .to_string()
        .contains("huge"));
}

#[test]
fn shipping_copies_each_trained_network_with_the_figures_the_experiment_measured() {
    use liquids_eval::experiment::{ship::ship, ExperimentDir};
    let f = first();
    let d = tempfile::tempdir().unwrap();
    let models = d.path().join("models");
    let index = ship(
        &ExperimentDir::new(&f.out),
        &models,
        "0123abc",
        "2026-12-24",
    )
    .unwrap();
    assert_eq!(index.models.len(), f.rows.len());
    assert_eq!(liquids_nets::shipped::Index::read(&models).unwrap(), index);
    let times = StageTimes::read(&f.out).unwrap();
    for (m, r) in index.models.iter().zip(&f.rows) {
        let name = format!("{}-{}", r.experiment, r.model);
        assert_eq!(
            (m.name.as_str(), m.kind, m.task),
            (name.as_str(), r.model, r.task)
        );
        assert_eq!(m.results.best_f1, r.summary.slacks[2].best_f1, "{name}");
        assert_eq!(m.results.test_sequences, r.sequences);
        assert_eq!(m.trained.commit, "0123abc");
        assert_eq!(
            m.trained.train_seconds,
            times.0.get(&format!("train {name}")).map(|t| t.seconds)
        );
        // The final checkpoint's weights, byte for byte, and no optimizer state.
        let run = RunDir::new(f.out.join("runs").join(&name));
        let shipped = RunDir::new(models.join(&name));
        assert_eq!(
            std::fs::read(shipped.latest_weights().unwrap()).unwrap(),
            std::fs::read(run.latest_weights().unwrap()).unwrap()
        );
        assert_eq!(shipped.config().unwrap(), run.config().unwrap());
        assert!(!shipped
            .latest_checkpoint()
            .unwrap()
            .join(RunDir::OPTIMIZER)
            .exists());
        assert_eq!(models.join(&m.weights), shipped.latest_weights().unwrap());
    }
    // A directory that is no experiment: the error names its results.json.
    let err = ship(&ExperimentDir::new(d.path()), &models, "x", "2026-12-24").unwrap_err();
    assert!(err.to_string().contains("results.json"), "{err}");
}
