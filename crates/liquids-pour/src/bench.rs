//! A bench of pouring trials: the plan over scenes, fills and requests, and the summary of
//! their errors (`DIR/summary.json`). Each trial is its own directory (`DIR/trials/NNN/`), so
//! a bench that is stopped resumes trial by trial.

use std::path::{Path, PathBuf};

use liquids_scene::{ContainerKind, SceneConfig, Trajectory};
use liquids_sim::Preset;
use serde::{Deserialize, Serialize};

use crate::trial::{Mode, PerceptionSettings, PourResult, TrialConfig};
use crate::{Error, Result};

/// The scenes trials cycle through: every source and every target once.
pub const PAIRS: [(ContainerKind, ContainerKind); 3] = [
    (ContainerKind::Cup, ContainerKind::Bowl),
    (ContainerKind::Bottle, ContainerKind::DogDish),
    (ContainerKind::Mug, ContainerKind::FruitBowl),
];

/// The fills trials alternate between, every [`PAIRS`]-many trials.
pub const FILLS: [f64; 2] = [0.9, 0.6];

/// The trials of a bench: trial `i` pours `targets[(i + i / 3) mod R]` (so that every scene
/// meets every request) from scene `PAIRS[i mod 3]` at fill `FILLS[(i / 3) mod 2]`, seed `i`,
/// once in each of `modes` (the perception settings with perception), into
/// `dir/trials/NNN/MODE` (`oracle`, `perception`).
pub fn plan(
    trials: usize,
    targets: &[f64],
    preset: Preset,
    modes: &[(Mode, Option<PerceptionSettings>)],
    dir: &Path,
) -> Result<Vec<(TrialConfig, PathBuf)>> {
    if trials == 0 || targets.is_empty() {
        return Err(Error::Request(
            "a bench needs at least one trial and one request".into(),
        ));
    }
    let mut out = Vec::new();
    for i in 0..trials {
        for (mode, perception) in modes {
            let (source, target) = PAIRS[i % PAIRS.len()];
            let scene = SceneConfig {
                source,
                target,
                fill: FILLS[(i / PAIRS.len()) % FILLS.len()],
                trajectory: Trajectory::Slow,
            };
            let request = targets[(i + i / PAIRS.len()) % targets.len()];
            let mut cfg = TrialConfig::new(scene, preset, request, *mode);
            cfg.seed = i as u64;
            cfg.perception = perception.clone();
            cfg.validate()?;
            out.push((
                cfg,
                dir.join("trials").join(format!("{i:03}")).join(mode.name()),
            ));
        }
    }
    Ok(out)
}

/// Errors of one mode over its trials (ml).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModeSummary {
    /// The mode.
    pub mode: Mode,
    /// Trials.
    pub trials: usize,
    /// Mean of |poured - requested| (ml).
    pub mean_abs_error_ml: f64,
    /// Median of the same (ml).
    pub median_abs_error_ml: f64,
    /// Largest of the same (ml).
    pub max_abs_error_ml: f64,
    /// Mean of poured - requested: the bias (ml).
    pub mean_error_ml: f64,
    /// Mean spilled (ml).
    pub spilled_ml: f64,
}

/// `summary.json`: per mode, and every trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The solver's preset.
    pub preset: Preset,
    /// Per mode.
    pub modes: Vec<ModeSummary>,
    /// Every trial's result.
    pub trials: Vec<PourResult>,
}

/// The summary of `results`, per mode in the order they first appear.
pub fn summarize(preset: Preset, results: &[PourResult]) -> Summary {
    let mut modes: Vec<Mode> = Vec::new();
    for r in results {
        if !modes.contains(&r.mode) {
            modes.push(r.mode);
        }
    }
    let modes = modes
        .into_iter()
        .map(|mode| {
            let rs: Vec<&PourResult> = results.iter().filter(|r| r.mode == mode).collect();
            let mut abs: Vec<f64> = rs.iter().map(|r| r.error_ml.abs()).collect();
            abs.sort_by(f64::total_cmp);
            let n = abs.len();
            let median = if n % 2 == 1 {
                abs[n / 2]
            } else {
                0.5 * (abs[n / 2 - 1] + abs[n / 2])
            };
            ModeSummary {
                mode,
                trials: n,
                mean_abs_error_ml: abs.iter().sum::<f64>() / n as f64,
                median_abs_error_ml: median,
                max_abs_error_ml: abs[n - 1],
                mean_error_ml: rs.iter().map(|r| r.error_ml).sum::<f64>() / n as f64,
                spilled_ml: rs.iter().map(|r| r.spilled_ml).sum::<f64>() / n as f64,
            }
        })
        .collect();
    Summary {
        preset,
        modes,
        trials: results.to_vec(),
    }
}

/// A bench directory's [`Summary`].
pub const SUMMARY_FILE: &str = "summary.json";
/// A bench directory's errors against the requests, as PNG (and `.svg` beside it).
pub const ERRORS_PNG: &str = "errors.png";

/// Writes `dir/summary.json` atomically, and the errors against the requests as
/// `dir/errors.png` and `dir/errors.svg`.
pub fn write_summary(dir: &Path, summary: &Summary) -> Result<()> {
    let path = dir.join(SUMMARY_FILE);
    let json = serde_json::to_vec_pretty(summary).map_err(|e| Error::Format {
        path: path.clone(),
        what: e.to_string(),
    })?;
    crate::write_atomic(&path, &json)?;
    let groups: Vec<(String, Vec<[f64; 2]>)> = summary
        .modes
        .iter()
        .map(|m| {
            (
                format!(
                    "{}: mean |error| {:.1} ml",
                    m.mode.name(),
                    m.mean_abs_error_ml
                ),
                summary
                    .trials
                    .iter()
                    .filter(|r| r.mode == m.mode)
                    .map(|r| [r.target_ml, r.error_ml])
                    .collect(),
            )
        })
        .collect();
    let fig = liquids_eval::plot::scatter_figure(
        "Closed-loop pouring: poured - requested",
        ("requested (ml)", "error (ml)"),
        &groups,
    );
    crate::write_atomic(&dir.join("errors.svg"), fig.to_svg().as_bytes())?;
    liquids_eval::write_png(
        &image::DynamicImage::ImageRgb8(fig.to_image()),
        &dir.join(ERRORS_PNG),
    )?;
    Ok(())
}

/// The `source-target-fill` of each trial in `plan` that is the scene and fill of one of
/// `sims` (simulation ids, `cup-bowl-60-fast`): trials that are not held out of that training.
pub fn seen_in_training(plan: &[(TrialConfig, PathBuf)], sims: &[String]) -> Vec<String> {
    let mut seen: Vec<String> = Vec::new();
    for (cfg, _) in plan {
        let prefix = format!(
            "{}-{}-{:.0}-",
            cfg.scene.source,
            cfg.scene.target,
            100.0 * cfg.scene.fill
        );
        let name = prefix.trim_end_matches('-').to_string();
        if sims.iter().any(|s| s.starts_with(&prefix)) && !seen.contains(&name) {
            seen.push(name);
        }
    }
    seen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_cycles_scenes_fills_and_requests_and_the_summary_counts_them() {
        let p = plan(
            7,
            &[50.0, 100.0],
            Preset::Quick,
            &[(Mode::Oracle, None)],
            Path::new("b"),
        )
        .unwrap();
        assert_eq!(p.len(), 7);
        assert_eq!(p[4].0.scene.source, ContainerKind::Bottle);
        assert_eq!(p[4].0.scene.fill, 0.6);
        assert_eq!(p[4].0.target_ml, 100.0);
        assert_eq!(p[4].1, Path::new("b/trials/004/oracle"));
        let results: Vec<PourResult> = p
            .iter()
            .enumerate()
            .map(|(i, (cfg, _))| PourResult {
                target_ml: cfg.target_ml,
                poured_ml: cfg.target_ml + i as f64 - 3.0,
                estimated_ml: cfg.target_ml,
                spilled_ml: 0.5,
                error_ml: i as f64 - 3.0,
                stopped_at_s: Some(1.0),
                upright_at_s: Some(2.0),
                frames: 90,
                mode: Mode::Oracle,
                settings: cfg.clone(),
                cost: None,
            })
            .collect();
        let s = summarize(Preset::Quick, &results);
        let m = &s.modes[0];
        // |errors| 3 2 1 0 1 2 3: sorted 0 1 1 2 2 3 3.
        assert_eq!(
            (m.trials, m.median_abs_error_ml, m.max_abs_error_ml),
            (7, 2.0, 3.0)
        );
        assert!((m.mean_abs_error_ml - 12.0 / 7.0).abs() < 1e-12 && m.mean_error_ml == 0.0);
        assert_eq!(
            seen_in_training(
                &p,
                &["mug-bowl-60-fast".into(), "cup-bowl-90-partial".into()]
            ),
            vec!["cup-bowl-90".to_string()]
        );
        let none = [(Mode::Oracle, None)];
        assert!(plan(0, &[50.0], Preset::Quick, &none, Path::new("b")).is_err());
    }

    #[test]
    fn the_pour_dataset_holds_out_every_scene_and_fill_of_the_bench() {
        let data = liquids_data::DatasetConfig::preset("pour").unwrap();
        let both = [(Mode::Oracle, None)];
        let p = plan(
            24,
            &[50.0, 100.0, 150.0],
            Preset::Quick,
            &both,
            Path::new("b"),
        )
        .unwrap();
        assert_eq!(seen_in_training(&p, &data.scenes), Vec::<String>::new());
        // Every source and every target of the bench is in the data, in other pairs.
        for (cfg, _) in &p {
            for name in [cfg.scene.source.to_string(), cfg.scene.target.to_string()] {
                assert!(data.scenes.iter().any(|s| s.contains(&name)), "{name}");
            }
        }
    }
}
