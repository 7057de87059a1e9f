//! The shipped networks: the standard experiment's eight networks, built into the library, by
//! name wherever a checkpoint is taken (`liquids predict --checkpoint e1-lstm`). The one owner
//! of the repository's `models/` directory:
//!
//! ```text
//! models/index.json                      Index: per network its name, kind, task, results on
//!                                        its test split, and the commit that trained it
//! models/<name>/                         the training run, trimmed to what inference reads:
//!   config.json, metrics.jsonl,          the run's own files (RunDir's names)
//!   latest.json, init.json,
//!   checkpoints/NNNNNNNN/state.json,     its final checkpoint, without the optimizer's moments
//!   checkpoints/NNNNNNNN/weights.safetensors
//! ```
//!
//! The build script embeds every file of `models/`, so an installed binary needs no clone. A
//! name is turned into a path by [`locate`]: the network's trimmed run is written once into the
//! cache ([`cache_dir`]), under a directory named after its weights' digest, and every consumer
//! then reads it as it reads any run ([`crate::run_dir`]): the task and kind from its
//! `config.json`, the weights from its latest checkpoint. A path that exists always wins over
//! a name. The shipped runs cannot be resumed (no `model.bpk`, no `optimizer.bpk`); they can be
//! started from (`liquids train --init e1-cnn`).
//!
//! Python reads the same directory (`liquids.shipped`, `liquids.torch.models.load("e1-lstm")`).

use std::path::{Path, PathBuf};

use liquids_data::{Experiment, Target};
use serde::{Deserialize, Serialize};

use crate::run_dir::{sha256_hex, RunDir};
use crate::{io_err, Error, ModelKind, Result};

mod embedded {
    include!(concat!(env!("OUT_DIR"), "/shipped_files.rs"));
}

/// The index's file name in `models/`.
pub const INDEX: &str = "index.json";
/// The index's format version.
pub const FORMAT: u32 = 1;
/// The slack (pixels) at which an index states each network's score.
pub const SLACK: f64 = 2.0;

/// `models/index.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Index {
    /// [`FORMAT`].
    pub format: u32,
    /// One entry per network, in experiment order.
    pub models: Vec<ShippedModel>,
}

/// One shipped network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShippedModel {
    /// Its name (`e1-lstm`): the experiment and the network.
    pub name: String,
    /// The experiment it was trained and scored for.
    pub experiment: Experiment,
    /// The network.
    pub kind: ModelKind,
    /// What it finds, from what.
    pub task: Target,
    /// The experiment preset of the run that trained it.
    pub preset: String,
    /// Training iterations.
    pub iterations: usize,
    /// Its score on its experiment's test split, as the experiment measured it.
    pub results: ShippedScore,
    /// Who made it.
    pub trained: Provenance,
    /// The weights file, relative to `models/`.
    pub weights: String,
    /// SHA-256 of the weights file, lower-case hex.
    pub sha256: String,
}

/// A shipped network's score (the experiment's `results.json` row).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShippedScore {
    /// The slack (pixels) of the figures below: [`SLACK`].
    pub slack: f64,
    /// Best F1 over thresholds (`None`: undefined).
    pub best_f1: Option<f64>,
    /// Its 95 % bootstrap interval over the test sequences.
    pub best_f1_ci95: Option<[f64; 2]>,
    /// Average precision.
    pub average_precision: Option<f64>,
    /// Test sequences scored.
    pub test_sequences: usize,
    /// Test frames scored.
    pub test_frames: usize,
}

/// Where a shipped network came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The commit of the code that trained it (the binary that ran the experiment).
    pub commit: String,
    /// The command that trained it.
    pub command: String,
    /// The date it was shipped (YYYY-MM-DD).
    pub date: String,
    /// Wall time of its training stage (s), as the experiment's `stages.json` recorded it.
    pub train_seconds: Option<f64>,
}

impl Index {
    /// The entry named `name`.
    ///
    /// # Errors
    /// [`Error::UnknownModel`], listing the names there are.
    pub fn find(&self, name: &str) -> Result<&ShippedModel> {
        self.models
            .iter()
            .find(|m| m.name == name)
            .ok_or_else(|| Error::UnknownModel {
                given: name.to_string(),
                names: self.listed(),
            })
    }

    /// The names, in index order.
    pub fn names(&self) -> Vec<String> {
        self.models.iter().map(|m| m.name.clone()).collect()
    }

    /// The names comma-separated, for messages ("none in this build" when there are none).
    fn listed(&self) -> String {
        if self.models.is_empty() {
            "none in this build".into()
        } else {
            self.names().join(", ")
        }
    }

    /// Writes `DIR/index.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(INDEX);
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Format {
            path: path.clone(),
            what: e.to_string(),
        })?;
        crate::write_atomic(&path, format!("{text}\n").as_bytes())
    }

    /// Reads `DIR/index.json`.
    pub fn read(dir: &Path) -> Result<Index> {
        let path = dir.join(INDEX);
        let bytes = std::fs::read(&path).map_err(io_err(&path))?;
        Index::parse(&path, &bytes)
    }

    fn parse(path: &Path, bytes: &[u8]) -> Result<Index> {
        let index: Index = serde_json::from_slice(bytes).map_err(|e| Error::Format {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        if index.format != FORMAT {
            return Err(Error::Format {
                path: path.to_path_buf(),
                what: format!("format {}, this build reads format {FORMAT}", index.format),
            });
        }
        Ok(index)
    }
}

/// The files built into this library: `(path relative to models/, bytes)`.
pub fn embedded_files() -> &'static [(&'static str, &'static [u8])] {
    embedded::FILES
}

fn embedded(rel: &str) -> Option<&'static [u8]> {
    embedded::FILES
        .iter()
        .find(|(p, _)| *p == rel)
        .map(|(_, b)| *b)
}

/// The index of the networks built into this library (empty when the build had no `models/`).
///
/// # Errors
/// An embedded index this build cannot read.
pub fn index() -> Result<Index> {
    match embedded(INDEX) {
        Some(bytes) => Index::parse(Path::new(INDEX), bytes),
        None => Ok(Index {
            format: FORMAT,
            models: Vec::new(),
        }),
    }
}

/// Where shipped networks are written out to be read: `$LIQUIDS_CACHE/models`, else
/// `$XDG_CACHE_HOME/liquids/models`, else `$HOME/.cache/liquids/models`, else the system's
/// temporary directory's `liquids-cache/models`.
pub fn cache_dir() -> PathBuf {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let base = var("LIQUIDS_CACHE")
        .or_else(|| var("XDG_CACHE_HOME").map(|p| p.join("liquids")))
        .or_else(|| var("HOME").map(|p| p.join(".cache").join("liquids")))
        .unwrap_or_else(|| std::env::temp_dir().join("liquids-cache"));
    base.join("models")
}

/// The shipped network `name` as a run directory in [`cache_dir`], written there (atomically:
/// into a temporary directory, then renamed) the first time. The directory is named after the
/// weights' digest, so a build that ships other weights under the same name writes its own.
///
/// # Errors
/// An unknown name ([`Error::UnknownModel`], listing the names), an embedded network whose
/// weights do not match its index, or a cache that cannot be written.
pub fn materialize(name: &str) -> Result<RunDir> {
    materialize_in(&cache_dir(), name)
}

/// [`materialize`] into `cache` instead of [`cache_dir`].
pub fn materialize_in(cache: &Path, name: &str) -> Result<RunDir> {
    let index = index()?;
    let model = index.find(name)?;
    let dest = cache.join(format!(
        "{}-{}",
        model.name,
        &model.sha256[..16.min(model.sha256.len())]
    ));
    let run = RunDir::new(&dest);
    if run.exists() && run.latest_weights().is_ok_and(|w| w.is_file()) {
        return Ok(run);
    }
    let weights = embedded(&model.weights).ok_or_else(|| Error::Format {
        path: PathBuf::from(&model.weights),
        what: format!("{name}: its weights are not built into this binary"),
    })?;
    let digest = sha256_hex(weights);
    if digest != model.sha256 {
        return Err(Error::Format {
            path: PathBuf::from(&model.weights),
            what: format!(
                "{name}: the built-in weights' SHA-256 is {digest}, the index says {}",
                model.sha256
            ),
        });
    }
    std::fs::create_dir_all(cache).map_err(io_err(cache))?;
    let tmp = cache.join(format!(".{}-{}.tmp", model.name, std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    let prefix = format!("{}/", model.name);
    for (rel, bytes) in embedded::FILES {
        let Some(inner) = rel.strip_prefix(&prefix) else {
            continue;
        };
        let path = tmp.join(inner);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io_err(parent))?;
        }
        std::fs::write(&path, bytes).map_err(io_err(&path))?;
    }
    match std::fs::rename(&tmp, &dest) {
        Ok(()) => Ok(run),
        // Another process wrote it first: theirs is the same bytes.
        Err(_) if run.exists() => {
            let _ = std::fs::remove_dir_all(&tmp);
            Ok(run)
        }
        Err(e) => Err(io_err(&dest)(e)),
    }
}

/// What a `--checkpoint`-like argument names: the path itself when it exists, else the
/// shipped network of that name, written out by [`materialize`].
///
/// # Errors
/// Neither a path nor a shipped name: [`Error::UnknownModel`], listing the names.
pub fn locate(arg: &Path) -> Result<PathBuf> {
    if arg.exists() {
        return Ok(arg.to_path_buf());
    }
    let index = index()?;
    match arg
        .to_str()
        .filter(|s| index.models.iter().any(|m| m.name == *s))
    {
        Some(name) => Ok(materialize(name)?.path().to_path_buf()),
        None => Err(Error::UnknownModel {
            given: arg.display().to_string(),
            names: index.listed(),
        }),
    }
}

/// Copies the run `run` into `models/<name>/`, trimmed to its configuration, metrics, start
/// record and final checkpoint's state and weights (no optimizer moments), replacing what was
/// there. Returns the weights' path relative to `models` and their SHA-256.
///
/// # Errors
/// A run without a checkpoint, or files that cannot be read or written.
pub fn ship_run(run: &RunDir, models: &Path, name: &str) -> Result<(String, String)> {
    let checkpoint = run.latest_checkpoint()?;
    let checkpoint_name = checkpoint
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| Error::Format {
            path: checkpoint.clone(),
            what: "a checkpoint without a name".into(),
        })?;
    let dest = models.join(name);
    let tmp = models.join(format!(".{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    let ckpt_rel = format!("{}/{checkpoint_name}", RunDir::CHECKPOINTS);
    std::fs::create_dir_all(tmp.join(&ckpt_rel)).map_err(io_err(&tmp))?;
    let copy = |from: PathBuf, to: PathBuf| -> Result<()> {
        std::fs::copy(&from, &to).map_err(io_err(&from))?;
        Ok(())
    };
    for f in [RunDir::CONFIG, RunDir::METRICS, RunDir::INIT] {
        let from = run.file(f);
        if from.is_file() {
            copy(from, tmp.join(f))?;
        }
    }
    for f in [RunDir::STATE, RunDir::WEIGHTS] {
        copy(checkpoint.join(f), tmp.join(&ckpt_rel).join(f))?;
    }
    let latest = serde_json::json!({ "checkpoint": ckpt_rel });
    let latest_path = tmp.join(RunDir::LATEST);
    std::fs::write(&latest_path, format!("{latest}\n")).map_err(io_err(&latest_path))?;
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(io_err(&dest))?;
    }
    std::fs::rename(&tmp, &dest).map_err(io_err(&dest))?;
    let weights_rel = format!("{name}/{ckpt_rel}/{}", RunDir::WEIGHTS);
    let bytes = std::fs::read(models.join(&weights_rel)).map_err(io_err(&dest))?;
    Ok((weights_rel, sha256_hex(&bytes)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(name: &str) -> ShippedModel {
        ShippedModel {
            name: name.into(),
            experiment: Experiment::E1,
            kind: ModelKind::Cnn,
            task: Target::Detection,
            preset: "standard".into(),
            iterations: 10,
            results: ShippedScore {
                slack: SLACK,
                best_f1: Some(0.5),
                best_f1_ci95: Some([0.4, 0.6]),
                average_precision: Some(0.3),
                test_sequences: 4,
                test_frames: 40,
            },
            trained: Provenance {
                commit: "abc".into(),
                command: "liquids experiment all --preset standard".into(),
                date: "2026-12-24".into(),
                train_seconds: Some(1.0),
            },
            weights: format!("{name}/checkpoints/00000010/weights.safetensors"),
            sha256: "00".into(),
        }
    }

    #[test]
    fn an_unknown_name_lists_the_names_there_are() {
        let index = Index {
            format: FORMAT,
            models: vec![entry("e1-cnn"), entry("e1-lstm")],
        };
        assert_eq!(index.find("e1-lstm").unwrap().name, "e1-lstm");
        let err = index.find("e1-lsmt").unwrap_err().to_string();
        assert!(
            err.contains("e1-lsmt") && err.contains("e1-cnn, e1-lstm"),
            "{err}"
        );
    }

    #[test]
    fn an_index_round_trips_and_refuses_another_format() {
        let d = tempfile::tempdir().unwrap();
        let mut index = Index {
            format: FORMAT,
            models: vec![entry("e3-cnn")],
        };
        index.write(d.path()).unwrap();
        assert_eq!(Index::read(d.path()).unwrap(), index);
        index.format = FORMAT + 1;
        index.write(d.path()).unwrap();
        let err = Index::read(d.path()).unwrap_err().to_string();
        assert!(err.contains("format"), "{err}");
    }

    #[test]
    fn an_existing_path_wins_over_a_name_and_a_missing_one_lists_the_names() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(locate(d.path()).unwrap(), d.path());
        let missing = d.path().join("no-such-run");
        let err = locate(&missing).unwrap_err().to_string();
        assert!(err.contains("no-such-run"), "{err}");
        for name in index().unwrap().names() {
            assert!(err.contains(&name), "{err} lacks {name}");
        }
    }

    #[test]
    fn shipping_a_run_keeps_what_inference_reads_and_drops_the_optimizer() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::new(d.path().join("run"));
        let ck = run.path().join("checkpoints/00000007");
        std::fs::create_dir_all(&ck).unwrap();
        std::fs::write(run.file(RunDir::CONFIG), "{}").unwrap();
        std::fs::write(run.file(RunDir::METRICS), "").unwrap();
        std::fs::write(
            run.file(RunDir::LATEST),
            r#"{"checkpoint": "checkpoints/00000007"}"#,
        )
        .unwrap();
        for f in [RunDir::STATE, RunDir::MODEL, RunDir::OPTIMIZER] {
            std::fs::write(ck.join(f), f).unwrap();
        }
        std::fs::write(ck.join(RunDir::WEIGHTS), b"weights").unwrap();
        let models = d.path().join("models");
        std::fs::create_dir_all(&models).unwrap();
        let (rel, sha) = ship_run(&run, &models, "e1-cnn").unwrap();
        assert_eq!(rel, "e1-cnn/checkpoints/00000007/weights.safetensors");
        assert_eq!(sha, sha256_hex(b"weights"));
        let shipped = RunDir::new(models.join("e1-cnn"));
        assert_eq!(shipped.latest_weights().unwrap(), models.join(&rel));
        assert!(shipped.exists());
        let kept = shipped.path().join("checkpoints/00000007");
        assert!(kept.join(RunDir::STATE).is_file());
        assert!(!kept.join(RunDir::MODEL).exists() && !kept.join(RunDir::OPTIMIZER).exists());
        // Shipping again replaces it.
        ship_run(&run, &models, "e1-cnn").unwrap();
        assert!(shipped.latest_weights().unwrap().is_file());
    }

    /// Every network built in: its files are there, its weights are the index's, and it
    /// loads as the network its run's configuration names.
    #[test]
    fn every_built_in_network_matches_its_index_and_loads() {
        let index = index().unwrap();
        assert_eq!(
            index.names(),
            [
                "e1-cnn", "e1-mfcnn", "e1-lstm", "e2-lstm", "e3-cnn", "e3-mfcnn", "e3-lstm",
                "e4-lstm"
            ],
            "the build ships the standard experiment's eight networks"
        );
        let d = tempfile::tempdir().unwrap();
        let dev = burn::tensor::Device::default();
        for m in &index.models {
            let bytes = embedded(&m.weights).unwrap_or_else(|| panic!("{}: no weights", m.name));
            assert_eq!(sha256_hex(bytes), m.sha256, "{}", m.name);
            let run = materialize_in(d.path(), &m.name).unwrap();
            let cfg = run.config().unwrap();
            assert_eq!((cfg.net.kind, cfg.task), (m.kind, m.task), "{}", m.name);
            let net = crate::checkpoint::load(&run.latest_weights().unwrap(), None, None, &dev)
                .unwrap()
                .config();
            assert_eq!(
                (net.kind, net.channels, net.layers),
                (cfg.net.kind, cfg.net.channels, cfg.net.layers),
                "{}",
                m.name
            );
            if net.kind == ModelKind::MfCnn {
                assert_eq!(net.window, cfg.net.window, "{}", m.name);
            }
            // Written once: a second call finds it.
            assert_eq!(materialize_in(d.path(), &m.name).unwrap(), run);
            assert!(
                m.results.best_f1.is_some() && m.results.test_sequences > 0,
                "{}",
                m.name
            );
        }
    }
}
