//! `REPORT.md`: an experiment's tables with their intervals, the paper's findings judged side
//! by side, and the figure grids.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use liquids_data::Experiment;
use liquids_nets::training::LrSchedule;
use liquids_nets::ModelKind;

use super::preset::ExperimentPreset;
use super::results::{Row, StageTimes, BOOTSTRAP_RESAMPLES};
use crate::evaluation::{HELDOUT_FRAMES, HELDOUT_SEQUENCES};
use crate::grid::{compose_grid, read_selection};
use crate::metric::bootstrap_difference;
use crate::qualitative::display_name;
use crate::{write_png, Error, Result};

/// Composes `DIR/figures/<experiment>-grid.png` from the selected frames of the experiment's
/// evaluations (rows: the first network's selection; columns: input, labels, each network);
/// returns its path relative to `DIR`.
pub(crate) fn experiment_grid(e: Experiment, dataset: &Path, out: &Path) -> Result<String> {
    let nets = ExperimentPreset::networks(e);
    let eval_dir = |kind: ModelKind| {
        super::dir::ExperimentDir::new(out).eval(&format!("{}-{}", e.name(), kind.name()))
    };
    let first = eval_dir(nets[0].0);
    let rows = read_selection(&first).ok_or_else(|| Error::File {
        path: first.join("selected"),
        what: "no selected frames".into(),
    })?;
    let columns: Vec<(String, PathBuf)> = nets
        .iter()
        .map(|(kind, _)| {
            (
                display_name(*kind).to_string(),
                eval_dir(*kind).join("selected"),
            )
        })
        .collect();
    let img = compose_grid(dataset, nets[0].1.truth(), &rows, &columns)?;
    let dir = out.join(super::dir::ExperimentDir::FIGURES);
    std::fs::create_dir_all(&dir).map_err(|source| Error::Io {
        path: dir.clone(),
        source,
    })?;
    let name = format!("{}-grid.png", e.name());
    write_png(&image::DynamicImage::ImageRgb8(img), &dir.join(&name))?;
    Ok(format!("figures/{name}"))
}

fn f1_at(r: &Row, slack: f64) -> Option<f64> {
    r.summary
        .slacks
        .iter()
        .find(|s| s.slack == slack)
        .and_then(|s| s.best_f1)
}

/// Whether `a` beats `b` in best F1 at `slack`: "held [lo, hi]", "did not hold [lo, hi]" or
/// "cannot be told apart [lo, hi]" from the 95 % bootstrap interval of the difference (paired
/// when both were scored on the same test sequences), or "not measured".
fn ordering(a: Option<&Row>, b: Option<&Row>, slack: f64) -> String {
    let (Some(a), Some(b)) = (a, b) else {
        return "not measured".into();
    };
    let Some(k) = a
        .per_sequence
        .first()
        .and_then(|(_, acc)| acc.counts.iter().position(|c| c.slack == slack))
    else {
        return "not measured".into();
    };
    let ids = |r: &Row| {
        r.per_sequence
            .iter()
            .map(|(id, _)| id.clone())
            .collect::<Vec<_>>()
    };
    let paired = ids(a) == ids(b);
    let groups = |r: &Row| {
        r.per_sequence
            .iter()
            .map(|(_, x)| x.clone())
            .collect::<Vec<_>>()
    };
    match bootstrap_difference(&groups(a), &groups(b), k, paired, BOOTSTRAP_RESAMPLES, 0) {
        None => "undefined".into(),
        Some([lo, hi]) => format!(
            "{}, difference {lo:+.3} .. {hi:+.3}",
            crate::compare::Verdict::of(lo, hi).words()
        ),
    }
}

pub(crate) fn report(
    preset: &ExperimentPreset,
    rows: &[Row],
    stages: &[(String, f64)],
    times: &StageTimes,
    figures: &[String],
) -> String {
    let mut s = String::new();
    let fmt = |v: Option<f64>| v.map_or("undefined".to_string(), |x| format!("{x:.3}"));
    let _ = writeln!(s, "# Experiments, preset `{}`\n", preset.name);
    let d = &preset.dataset;
    let _ = writeln!(
        s,
        "Setup: {} simulations, {} sequences of {} frames at {}x{} ({} spp); {} training iterations per CNN{} and {} per MF-CNN and LSTM-CNN{} (CNN batch {}, MF-CNN window {}, LSTM-CNN unroll {} / {}{} batch {}), Adam lr {}{}{}; loss weights 1.0 on liquid, 0.1 elsewhere{}; {}; {}. Test sets hold out whole simulations. Metric: pixel precision/recall at slack (Euclidean), micro-averaged over all test frames.\n",
        if d.scenes.iter().any(|x| x == "all") { 81 } else { d.scenes.len() },
        d.sequences,
        d.frames[1] - d.frames[0],
        d.width,
        d.height,
        d.spp,
        preset.iterations_of(Experiment::E1, ModelKind::Cnn),
        match preset.iterations_of(Experiment::E3, ModelKind::Cnn) {
            n if n != preset.iterations_of(Experiment::E1, ModelKind::Cnn) => format!(" ({n} for E3's)"),
            _ => String::new(),
        },
        match preset.iterations {
            n if n.tracking != n.detection_mfcnn => format!("{} ({} in E3)", n.detection_mfcnn, n.tracking),
            n => n.detection_mfcnn.to_string(),
        },
        match preset.iterations {
            n if n.detection_lstm == n.detection_mfcnn && n.e4_lstm == n.detection_mfcnn => String::new(),
            n if n.e4_lstm == n.detection_lstm => format!(" ({} per LSTM-CNN of E1, E2 and E4)", n.detection_lstm),
            n if n.e4_lstm == n.detection_mfcnn => format!(" ({} per detection LSTM-CNN, E1's and E2's)", n.detection_lstm),
            n => format!(" ({} per detection LSTM-CNN, E1's and E2's; {} for E4's)", n.detection_lstm, n.e4_lstm),
        },
        preset.cnn_batch,
        preset.window,
        match preset.e4_detection_unroll {
            true => format!("{} (E4's too)", preset.detection_unroll),
            false => preset.detection_unroll.to_string(),
        },
        preset.tracking_unroll,
        match preset.bptt {
            Some(b) => format!(" in truncated chunks of {b}"),
            None => String::new(),
        },
        preset.lstm_batch,
        preset.lr,
        match (preset.init_lr, preset.init_trunk_lr) {
            (Some(lr), None) => format!(" ({lr} for the networks started from another's weights)"),
            (lr, Some(f)) => format!(
                " (the networks started from another's weights{} with {})",
                lr.map_or(String::new(), |lr| format!(" at {lr}")),
                if f == 0.0 { "their trunk frozen".to_string() } else { format!("their trunk at {f} of it") },
            ),
            (None, None) => String::new(),
        },
        match preset.lr_schedule {
            LrSchedule::Constant => "",
            LrSchedule::Cosine => " with a cosine decay to 0",
        },
        match preset.detection_loss {
            Some(w) => format!(" ({} and {} for the detection networks, E1's and E2's)", w.positive, w.negative),
            None => String::new(),
        },
        match (preset.augment.flip, preset.augment.colour) {
            (false, 0.0) => "no augmentation".to_string(),
            (true, 0.0) => "training items mirrored left-right at random".to_string(),
            (false, c) => format!("a colour jitter of {c} on the training items"),
            (true, c) => format!(
                "training items mirrored left-right at random and colour-jittered by {c}"
            ),
        },
        match (preset.init_chain, preset.tracking_chain) {
            (true, false) => "E1's MF-CNN and LSTM-CNN and E2's LSTM-CNN start from E1's CNN, E4 from E1's LSTM-CNN, E3 at random",
            (true, true) => "E1's MF-CNN and LSTM-CNN and E2's LSTM-CNN start from E1's CNN, E3's MF-CNN and LSTM-CNN from E3's CNN, E4 from E1's LSTM-CNN",
            (false, true) => "E3's MF-CNN and LSTM-CNN start from E3's CNN, E4 from E1's LSTM-CNN, the others at random",
            (false, false) => "E4 starts from E1's LSTM-CNN, the others at random",
        }
    );
    let _ = writeln!(s, "| experiment | network | task | test sequences | best F1 slack 0 | 1 | 2 | 95 % CI at 2 | 4 | 8 | AP slack 2 |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let ap = r
            .summary
            .slacks
            .iter()
            .find(|x| x.slack == 2.0)
            .and_then(|x| x.average_precision);
        let ci = r
            .ci95
            .iter()
            .find(|x| x.slack == 2.0)
            .and_then(|x| x.best_f1)
            .map_or("undefined".to_string(), |[lo, hi]| {
                format!("{lo:.3} .. {hi:.3}")
            });
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.experiment,
            r.model,
            r.task,
            r.sequences,
            fmt(f1_at(r, 0.0)),
            fmt(f1_at(r, 1.0)),
            fmt(f1_at(r, 2.0)),
            ci,
            fmt(f1_at(r, 4.0)),
            fmt(f1_at(r, 8.0)),
            fmt(ap)
        );
    }
    let _ = writeln!(
        s,
        "\nPrecision-recall curves per slack (also as `pr.svg`; counts in `pr.csv`): {}.\n",
        rows.iter()
            .map(|r| {
                let name = format!("{}-{}", r.experiment, r.model);
                format!("[{name}](eval/{name}/pr.png)")
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "Learning curves (training loss; loss and best F1 at slack 2 on the first {HELDOUT_SEQUENCES} test sequences, the middle {HELDOUT_FRAMES} frames of each, and on the first {HELDOUT_SEQUENCES} training sequences likewise, every {} iterations: the gap between the two is what the network does not generalise):\n",
        preset
            .eval_every
            .map_or("(not scored)".to_string(), |k| k.to_string())
    );
    for r in rows {
        let name = format!("{}-{}", r.experiment, r.model);
        let _ = writeln!(s, "![{name} learning curves](eval/{name}/curves.png)");
    }
    let _ = writeln!(s);
    if !figures.is_empty() {
        let _ = writeln!(
            s,
            "Qualitative grids (rows: test sequences at their frame with the most liquid, the \
             last a negative sequence where the split has one; columns: input, labels, each \
             network's liquid probability):\n"
        );
        for f in figures {
            let alt = f.trim_start_matches("figures/").trim_end_matches(".png");
            let _ = writeln!(s, "![{alt}]({f})\n");
        }
    }
    let _ = writeln!(
        s,
        "## The paper's findings, side by side (best F1 at slack 2)\n"
    );
    let _ = writeln!(
        s,
        "Each ordering is judged by the 95 % bootstrap interval of the difference in best F1 \
         ({BOOTSTRAP_RESAMPLES} resamples of the test sequences; paired where both networks \
         saw the same test set): held when the whole interval is above 0, did not hold when \
         it is below, cannot be told apart when it contains 0.\n"
    );
    let row = |e: Experiment, m: ModelKind| rows.iter().find(|r| r.experiment == e && r.model == m);
    let get = |e: Experiment, m: ModelKind| row(e, m).and_then(|r| f1_at(r, 2.0));
    for (e, label) in [
        (Experiment::E1, "E1 detection"),
        (Experiment::E3, "E3 tracking"),
    ] {
        let (c, m, l) = (
            row(e, ModelKind::Cnn),
            row(e, ModelKind::MfCnn),
            row(e, ModelKind::Lstm),
        );
        let _ = writeln!(
            s,
            "- {label}: MF-CNN > CNN — {} (CNN {}, MF-CNN {}); LSTM-CNN > MF-CNN — {} (LSTM-CNN {}).",
            ordering(m, c, 2.0),
            fmt(get(e, ModelKind::Cnn)),
            fmt(get(e, ModelKind::MfCnn)),
            ordering(l, m, 2.0),
            fmt(get(e, ModelKind::Lstm)),
        );
    }
    let _ = writeln!(
        s,
        "- Multi-view detection (E2) lower than fixed-view (E1), LSTM-CNN: E1 > E2 — {} (E1 {}, E2 {}).",
        ordering(
            row(Experiment::E1, ModelKind::Lstm),
            row(Experiment::E2, ModelKind::Lstm),
            2.0
        ),
        fmt(get(Experiment::E1, ModelKind::Lstm)),
        fmt(get(Experiment::E2, ModelKind::Lstm))
    );
    let _ = writeln!(s, "- E4 (detection + tracking from RGB, LSTM-CNN from E1's weights): best F1 at slack 2 = {}.", fmt(get(Experiment::E4, ModelKind::Lstm)));
    let _ = writeln!(
        s,
        "\n## Wall time per stage\n\nEach stage's wall time as `DIR/stages.json` records it, summed over the invocations that worked on it, and this invocation's share.\n"
    );
    let (mut total, mut missing, mut partial) = (0.0, 0, 0);
    for (name, now) in stages {
        let line = match times.0.get(name) {
            Some(t) => {
                total += t.seconds;
                partial += usize::from(t.resumed);
                let what = match (*now > 0.0, t.resumed) {
                    (_, true) => "; resumed from an interrupted part whose time was not recorded",
                    (true, false) => "",
                    (false, false) => "; reused from an earlier invocation",
                };
                format!("{:.1} s (this invocation {now:.1} s{what})", t.seconds)
            }
            None => {
                missing += 1;
                format!("not recorded (this invocation {now:.1} s; finished before `stages.json` was kept)")
            }
        };
        let _ = writeln!(s, "- {name}: {line}");
    }
    let _ = writeln!(
        s,
        "\nAll stages: {total:.0} s ({:.0} min){}.",
        total / 60.0,
        match (missing, partial) {
            (0, 0) => String::new(),
            (m, 0) => format!("; a lower bound: {m} stage(s) not recorded"),
            (0, p) => format!("; a lower bound: {p} stage(s) resumed from unrecorded parts"),
            (m, p) => format!(
                "; a lower bound: {m} stage(s) not recorded, {p} resumed from unrecorded parts"
            ),
        }
    );
    s
}
