//! A tiny end-to-end experiment: dataset, training, evaluation, report; a rerun reuses every
//! stage and a lost stage is redone.

use liquids_data::Experiment;
use liquids_eval::experiment::{run, ExperimentPreset};

#[test]
fn a_tiny_experiment_runs_end_to_end_and_resumes_by_stage() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let preset = ExperimentPreset::named("tiny").unwrap();
    let mut stages = Vec::new();
    let rows = run(&[Experiment::E3, Experiment::E4], &preset, &out, &mut |m| {
        stages.push(m.to_string())
    })
    .unwrap();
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
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        report.contains("| e3 | lstm | tracking |") && report.contains("paper's findings"),
        "{report}"
    );
    for r in &rows {
        assert!(out
            .join("eval")
            .join(format!("{}-{}", r.experiment, r.model))
            .join("pr.svg")
            .exists());
        assert_eq!(r.summary.slacks.len(), 5);
    }
    // Tracking has liquid in the test frames: its F1 is defined.
    assert!(rows
        .iter()
        .filter(|r| r.experiment == Experiment::E3)
        .all(|r| r.summary.slacks[2].best_f1.is_some()));
    // A rerun does no work; removing one evaluation redoes only that stage.
    let mut again = Vec::new();
    let rows2 = run(&[Experiment::E3, Experiment::E4], &preset, &out, &mut |m| {
        again.push(m.to_string())
    })
    .unwrap();
    assert_eq!(again, ["dataset"], "{again:?}");
    assert!(rows2.iter().all(|r| r.seconds == [0.0, 0.0]));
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
    std::fs::remove_dir_all(out.join("eval/e3-cnn")).unwrap();
    let mut third = Vec::new();
    run(&[Experiment::E3], &preset, &out, &mut |m| {
        third.push(m.to_string())
    })
    .unwrap();
    assert_eq!(third, ["dataset", "evaluating e3-cnn"], "{third:?}");
    // An unknown preset is named.
    assert!(ExperimentPreset::named("huge")
        .unwrap_err()
        .to_string()
        .contains("huge"));
}
