//! Shipping an experiment's networks: each trained run of `DIR/runs/` copied into the
//! repository's `models/` (trimmed, [`liquids_nets::shipped::ship_run`]) and `models/index.json`
//! written from the experiment's own `results.json` and `stages.json`, so the figures
//! `liquids models` lists are the ones the experiment measured.

use std::path::Path;

use liquids_nets::shipped::{Index, Provenance, ShippedModel, ShippedScore, FORMAT, SLACK};

use super::dir::ExperimentDir;
use super::preset::ExperimentPreset;
use super::results::{Results, StageTimes};
use crate::{Error, Result};

/// Ships every network of the experiment in `dir` into `models` (created if missing; the
/// networks of an earlier index there are replaced, others left alone), recording `commit` as
/// the code that trained them and `date` (YYYY-MM-DD) as the day. Returns the index written.
///
/// # Errors
/// An experiment without `results.json`, a network it scored without a trained run, or files
/// that cannot be read or written.
pub fn ship(dir: &ExperimentDir, models: &Path, commit: &str, date: &str) -> Result<Index> {
    let results = Results::read(dir.path())?;
    let times = StageTimes::read(dir.path())?;
    std::fs::create_dir_all(models).map_err(|source| Error::Io {
        path: models.to_path_buf(),
        source,
    })?;
    let key = format!("{}", SLACK as i64);
    let mut shipped = Vec::new();
    for e in liquids_data::Experiment::ALL {
        for (kind, task) in ExperimentPreset::networks(e) {
            let Some(row) = results
                .rows
                .iter()
                .find(|r| r.experiment == e && r.model == kind && r.task == task)
            else {
                continue;
            };
            let name = format!("{}-{}", e.name(), kind.name());
            let run = dir.run(&name);
            if !run.exists() {
                return Err(Error::File {
                    path: run.path().to_path_buf(),
                    what: format!("{name} is in results.json but has no run"),
                });
            }
            let (weights, sha256) = liquids_nets::shipped::ship_run(&run, models, &name)?;
            shipped.push(ShippedModel {
                name: name.clone(),
                experiment: e,
                kind,
                task,
                preset: results.preset.clone(),
                iterations: row.iterations,
                results: ShippedScore {
                    slack: SLACK,
                    best_f1: row.best_f1.get(&key).copied().flatten(),
                    best_f1_ci95: row.best_f1_ci95.get(&key).copied().flatten(),
                    average_precision: row.average_precision.get(&key).copied().flatten(),
                    test_sequences: row.test_sequences,
                    test_frames: row.test_frames,
                },
                trained: Provenance {
                    commit: commit.to_string(),
                    command: format!(
                        "liquids experiment all --preset {} --out DIR",
                        results.preset
                    ),
                    date: date.to_string(),
                    train_seconds: times.0.get(&format!("train {name}")).map(|t| t.seconds),
                },
                weights,
                sha256,
            });
        }
    }
    if shipped.is_empty() {
        return Err(Error::File {
            path: dir.file(ExperimentDir::RESULTS),
            what: "no network to ship".into(),
        });
    }
    // Keep the entries of an earlier index that this experiment does not replace.
    let mut models_list: Vec<ShippedModel> = match Index::read(models) {
        Ok(old) => old
            .models
            .into_iter()
            .filter(|m| !shipped.iter().any(|s| s.name == m.name))
            .collect(),
        Err(_) => Vec::new(),
    };
    models_list.extend(shipped);
    let order = |m: &ShippedModel| {
        let kinds = liquids_nets::ModelKind::ALL;
        (
            m.experiment as usize,
            kinds.iter().position(|k| *k == m.kind),
        )
    };
    models_list.sort_by_key(order);
    let index = Index {
        format: FORMAT,
        models: models_list,
    };
    index.write(models)?;
    Ok(index)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::super::config_differences;
    use super::*;

    /// The rule that a change of the standard preset retrains and replaces the shipped
    /// networks in the same change: each shipped run's recorded configuration is the one the
    /// preset gives its stage now.
    #[test]
    fn every_shipped_network_is_its_stage_of_the_standard_preset_as_it_is_now() {
        let index = liquids_nets::shipped::index().unwrap();
        let preset = ExperimentPreset::named("standard").unwrap();
        let cache = tempfile::tempdir().unwrap();
        assert!(!index.models.is_empty());
        for m in &index.models {
            assert_eq!(m.preset, preset.name, "{}", m.name);
            let run = liquids_nets::shipped::materialize_in(cache.path(), &m.name).unwrap();
            let shipped = run.config().unwrap();
            let now = preset.train_config(
                m.experiment,
                m.kind,
                m.task,
                Path::new("dataset"),
                Path::new("out"),
            );
            let differences = config_differences(&shipped, &now);
            assert!(
                differences.is_empty(),
                "{}: the standard preset changed ({}); retrain the standard experiment and ship \
                 its networks (`liquids models ship`)",
                m.name,
                differences.join("; ")
            );
            assert_eq!(
                (shipped.iterations, m.iterations),
                (now.iterations, now.iterations),
                "{}",
                m.name
            );
        }
    }
}
