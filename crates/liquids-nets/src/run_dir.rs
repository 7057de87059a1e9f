//! The training run directory: its one owner. Every file name of a run is a constant here, and
//! every crate reads a run through [`RunDir`] (or [`resolve`] for "a run, a checkpoint or a
//! weights file").
//!
//! ```text
//! RUN_DIR/config.json                     the resolved TrainConfig (seed included)
//! RUN_DIR/metrics.jsonl                   {"iteration", "loss", "its_per_s", "seconds"} per iteration,
//!                                          and "heldout_loss", "heldout_f1" where it was scored
//! RUN_DIR/checkpoints/NNNNNNNN/           model.bpk, optimizer.bpk, state.json, weights.safetensors
//! RUN_DIR/latest.json                     {"checkpoint": "checkpoints/NNNNNNNN"}
//! RUN_DIR/init.json                       with `init`: the weights file started from and its SHA-256
//! RUN_DIR/start.json                      with `lstm_start = distil`: the fitted start's report
//! ```
//!
//! A checkpoint holds everything needed to continue exactly: the weights with their parameter
//! identities (`model.bpk`), Adam's moments (`optimizer.bpk`), the iteration and reader
//! position (`state.json`), and the weights under the PyTorch reference's names
//! (`weights.safetensors`, what every other tool reads).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::distil::DistilReport;
use crate::training::config::TrainConfig;
use crate::training::step::adam;
use crate::{io_err, Error, Result};

/// A training run's directory (see the module's layout).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
}

/// `state.json` of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Iterations done.
    pub iteration: usize,
    /// Items consumed from the reader (its position).
    pub items: u64,
    /// The last iteration's loss.
    pub loss: f64,
}

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metric {
    /// Iteration (1-based).
    pub iteration: usize,
    /// Mean loss of the iteration.
    pub loss: f64,
    /// Iterations per second so far in this process.
    pub its_per_s: f64,
    /// Seconds since this process started training.
    pub seconds: f64,
    /// Loss on the held-out subset, at the iterations it was scored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heldout_loss: Option<f64>,
    /// Best F1 at slack 2 on the held-out subset (`None` there: undefined, or not scored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heldout_f1: Option<f64>,
    /// Loss on the same-sized subset of the training sequences, scored with the held-out one
    /// (absent in logs from before it was scored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_subset_loss: Option<f64>,
    /// Best F1 at slack 2 on that training subset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_subset_f1: Option<f64>,
}

impl RunDir {
    /// The resolved training configuration.
    pub const CONFIG: &'static str = "config.json";
    /// One [`Metric`] per line.
    pub const METRICS: &'static str = "metrics.jsonl";
    /// The folder of checkpoint directories `NNNNNNNN/`.
    pub const CHECKPOINTS: &'static str = "checkpoints";
    /// `{"checkpoint": "checkpoints/NNNNNNNN"}`.
    pub const LATEST: &'static str = "latest.json";
    /// The [`InitRecord`] of a run started from other weights.
    pub const INIT: &'static str = "init.json";
    /// The [`DistilReport`] of a run whose LSTM start was fitted to a CNN.
    pub const START: &'static str = "start.json";
    /// A checkpoint's burn record of the network.
    pub const MODEL: &'static str = "model.bpk";
    /// A checkpoint's burn record of Adam's state.
    pub const OPTIMIZER: &'static str = "optimizer.bpk";
    /// A checkpoint's [`TrainState`].
    pub const STATE: &'static str = "state.json";
    /// A checkpoint's weights under the reference's names (`liquids_nets::weights`).
    pub const WEIGHTS: &'static str = "weights.safetensors";

    /// The run in `path` (which need not exist yet).
    pub fn new(path: impl Into<PathBuf>) -> RunDir {
        RunDir { path: path.into() }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A file or folder of the run by its name (one of the constants).
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Whether a run was started here (its `config.json` exists).
    pub fn exists(&self) -> bool {
        self.file(Self::CONFIG).is_file()
    }

    /// The resolved configuration (`config.json`).
    pub fn config(&self) -> Result<TrainConfig> {
        read_json(&self.file(Self::CONFIG))
    }

    /// Writes `config.json`.
    pub(crate) fn write_config(&self, cfg: &TrainConfig) -> Result<()> {
        write_json(&self.file(Self::CONFIG), cfg)
    }

    /// The lines of `metrics.jsonl` (an empty list when there is none yet).
    pub fn metrics(&self) -> Result<Vec<Metric>> {
        let path = self.file(Self::METRICS);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io_err(&path)(e)),
        };
        text.lines()
            .filter(|l| !l.trim().is_empty())
            .enumerate()
            .map(|(k, l)| {
                serde_json::from_str(l).map_err(|e| Error::Format {
                    path: path.clone(),
                    what: format!("line {}: {e}", k + 1),
                })
            })
            .collect()
    }

    /// The directory of the latest checkpoint (`latest.json`).
    pub fn latest_checkpoint(&self) -> Result<PathBuf> {
        #[derive(Deserialize)]
        struct Latest {
            checkpoint: String,
        }
        let l: Latest = read_json(&self.file(Self::LATEST))?;
        Ok(self.path.join(l.checkpoint))
    }

    /// The latest checkpoint's weights file.
    pub fn latest_weights(&self) -> Result<PathBuf> {
        Ok(self.latest_checkpoint()?.join(Self::WEIGHTS))
    }

    /// The latest checkpoint's state, `None` when there is no checkpoint or it cannot be read
    /// (a run interrupted before its first).
    pub fn latest_state(&self) -> Option<TrainState> {
        let dir = self.latest_checkpoint().ok()?;
        read_json(&dir.join(Self::STATE)).ok()
    }

    /// The weights files of every checkpoint, in order of iteration.
    pub fn checkpoint_weights(&self) -> Vec<PathBuf> {
        let Ok(entries) = std::fs::read_dir(self.file(Self::CHECKPOINTS)) else {
            return Vec::new();
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path().join(Self::WEIGHTS)))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        files
    }

    /// The record of the weights the run started from, `None` for a run started from scratch
    /// or one trained before runs kept it.
    pub fn init_record(&self) -> Result<Option<InitRecord>> {
        let p = self.file(Self::INIT);
        if !p.exists() {
            return Ok(None);
        }
        read_json(&p).map(Some)
    }

    pub(crate) fn write_init_record(&self, record: &InitRecord) -> Result<()> {
        write_json(&self.file(Self::INIT), record)
    }

    /// The report of the LSTM start fitted to a CNN, `None` when the run did not fit one.
    pub fn start_report(&self) -> Result<Option<DistilReport>> {
        let p = self.file(Self::START);
        if !p.exists() {
            return Ok(None);
        }
        read_json(&p).map(Some)
    }

    pub(crate) fn write_start_report(&self, report: &DistilReport) -> Result<()> {
        write_json(&self.file(Self::START), report)
    }

    /// Writes checkpoint `checkpoints/NNNNNNNN/` of `state.iteration` (staged, then renamed
    /// into place) and points `latest.json` at it.
    pub(crate) fn save_checkpoint(
        &self,
        net: &crate::Net,
        optim: &ModuleOptimizer,
        state: &TrainState,
    ) -> Result<()> {
        let name = format!("{}/{:08}", Self::CHECKPOINTS, state.iteration);
        let dir = self.path.join(&name);
        let staged = liquids_sim::files::Staged::begin(&dir)?;
        let tmp = staged.path().to_path_buf();
        let fmt = |p: &Path, e: String| Error::Format {
            path: p.to_path_buf(),
            what: e,
        };
        let mp = tmp.join(Self::MODEL);
        let bytes = net
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|e| fmt(&mp, format!("{e:?}")))?;
        std::fs::write(&mp, &*bytes).map_err(io_err(&mp))?;
        let op = tmp.join(Self::OPTIMIZER);
        let bytes = optim
            .to_record()
            .into_bytes()
            .map_err(|e| fmt(&op, format!("{e:?}")))?;
        std::fs::write(&op, &*bytes).map_err(io_err(&op))?;
        checkpoint::save(net, &tmp.join(Self::WEIGHTS))?;
        write_json(&tmp.join(Self::STATE), state)?;
        staged.commit(liquids_sim::files::Existing::Replace)?;
        write_json(
            &self.file(Self::LATEST),
            &serde_json::json!({ "checkpoint": name }),
        )
    }

    /// The network, optimiser and state of the checkpoint directory `dir` of a run of `cfg`.
    pub(crate) fn load_checkpoint(
        dir: &Path,
        cfg: &TrainConfig,
        device: &Device,
    ) -> Result<(crate::Net, ModuleOptimizer, TrainState)> {
        let fmt = |p: &Path, e: String| Error::Format {
            path: p.to_path_buf(),
            what: e,
        };
        let mp = dir.join(Self::MODEL);
        let bytes = std::fs::read(&mp).map_err(io_err(&mp))?;
        let rec = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| fmt(&mp, format!("{e:?}")))?;
        let net = checkpoint::init_locked(&cfg.net, device, None).load_record(rec);
        let op = dir.join(Self::OPTIMIZER);
        let bytes = std::fs::read(&op).map_err(io_err(&op))?;
        let optim = adam()
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| fmt(&op, format!("{e:?}")))?;
        let state: TrainState = read_json(&dir.join(Self::STATE))?;
        Ok((net, optim, state))
    }
}

/// What a user names where weights are taken (`--checkpoint`, `--run`, `--init`): a weights
/// file, a checkpoint directory, or a run directory (its latest checkpoint), resolved once.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Resolved {
    /// The weights file.
    pub weights: PathBuf,
    /// The run it belongs to, where it is one's (a run, or `RUN/checkpoints/NNNNNNNN[/weights]`
    /// whose run holds a `config.json`).
    pub run: Option<RunDir>,
}

/// The run that `path` names without reading any checkpoint: a run directory (one holding a
/// `config.json`), or a checkpoint directory or weights file inside one
/// (`RUN/checkpoints/NNNNNNNN[/weights.safetensors]`); `None` otherwise.
pub fn run_of(path: &Path) -> Option<RunDir> {
    // RUN/checkpoints/NNNNNNNN -> RUN, when RUN holds a run.
    let run_of_checkpoint = |dir: &Path| {
        dir.parent()
            .filter(|p| p.file_name().is_some_and(|n| n == RunDir::CHECKPOINTS))
            .and_then(Path::parent)
            .map(RunDir::new)
            .filter(RunDir::exists)
    };
    if path.is_file() {
        path.parent().and_then(run_of_checkpoint)
    } else if path.join(RunDir::WEIGHTS).is_file() {
        run_of_checkpoint(path)
    } else {
        Some(RunDir::new(path)).filter(RunDir::exists)
    }
}

/// Resolves a weights file, a checkpoint directory or a run directory to its weights file and
/// run (see [`Resolved`]).
///
/// # Errors
/// A directory that is neither a checkpoint nor a run with a checkpoint.
pub fn resolve(path: &Path) -> Result<Resolved> {
    let run = run_of(path);
    let weights = if path.is_file() {
        path.to_path_buf()
    } else if path.join(RunDir::WEIGHTS).is_file() {
        path.join(RunDir::WEIGHTS)
    } else {
        RunDir::new(path).latest_weights()?
    };
    Ok(Resolved { weights, run })
}

/// `RUN_DIR/init.json`, written when a run starts from another's weights (`init`): which
/// weights file it read and the SHA-256 of its bytes, so that whoever trained on from that
/// start (a CNN retrained, a run lengthened) can tell the run no longer grew from what the
/// start now holds. The file name alone cannot tell: a run retrained in place keeps it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InitRecord {
    /// The weights file read, as [`resolve`] resolved `init` when the run began.
    pub weights: PathBuf,
    /// SHA-256 of that file's bytes when it was read, lower-case hex.
    pub sha256: String,
}

impl InitRecord {
    /// The record of starting from `init` (see [`resolve`]) now: the file it resolves to and
    /// its digest.
    pub fn of(init: &Path) -> Result<InitRecord> {
        InitRecord::of_file(resolve(init)?.weights)
    }

    /// The record of the weights file `weights` now.
    pub fn of_file(weights: PathBuf) -> Result<InitRecord> {
        let bytes = std::fs::read(&weights).map_err(io_err(&weights))?;
        let sha256 = sha256_hex(&bytes);
        Ok(InitRecord { weights, sha256 })
    }
}

/// SHA-256 of `bytes`, lower-case hex: how a run records the weights it started from and how
/// the shipped networks' index names their weights.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    crate::write_atomic(path, text.as_bytes())
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_and_its_weights_file_resolve_to_their_run_and_a_lone_file_to_none() {
        let d = std::env::temp_dir().join(format!("liquids-rundir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let ckpt = d.join("run/checkpoints/00000003");
        std::fs::create_dir_all(&ckpt).unwrap();
        std::fs::write(ckpt.join(RunDir::WEIGHTS), b"w").unwrap();
        std::fs::write(d.join("run").join(RunDir::CONFIG), b"{}").unwrap();
        std::fs::write(
            d.join("run").join(RunDir::LATEST),
            br#"{"checkpoint": "checkpoints/00000003"}"#,
        )
        .unwrap();
        let run = Some(RunDir::new(d.join("run")));
        let weights = ckpt.join(RunDir::WEIGHTS);
        for given in [d.join("run"), ckpt.clone(), weights.clone()] {
            let r = resolve(&given).unwrap();
            assert_eq!(
                (r.weights, r.run),
                (weights.clone(), run.clone()),
                "{given:?}"
            );
        }
        std::fs::write(d.join("lone.safetensors"), b"w").unwrap();
        assert_eq!(resolve(&d.join("lone.safetensors")).unwrap().run, None);
        let err = resolve(&d).unwrap_err().to_string();
        assert!(err.contains(RunDir::LATEST), "{err}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
