//! The tracking network a pour perceives with: a training run (or one of its checkpoints)
//! opened through [`liquids_nets::run_dir`], refused when it cannot track or cannot stream.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use liquids_data::reader::Input;
use liquids_data::Experiment;
use liquids_data::Target;
use liquids_nets::run_dir::{resolve, run_of};
use liquids_nets::{ModelKind, Net};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The network a perception trial or a volume model uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkInfo {
    /// Its training run's directory.
    pub run: PathBuf,
    /// The checkpoint's weights.
    pub weights: PathBuf,
    /// CNN or LSTM-CNN.
    pub kind: ModelKind,
    /// Tracking (E3) or detection and tracking (E4).
    pub task: Target,
    /// What it sees.
    pub input: Input,
    /// The dataset it was trained on.
    pub dataset: PathBuf,
    /// The split it was trained on.
    pub split: Experiment,
}

/// Opens the network of `checkpoint` (a run directory, its latest checkpoint, or one of its
/// checkpoint directories) for streaming, refusing one that cannot track or cannot stream.
pub fn open_network(checkpoint: &Path, device: &Device) -> Result<(Net, NetworkInfo)> {
    let not_a_run = |what: String| {
        Error::Request(format!(
            "{what}; --checkpoint must be a training run (`liquids train --out RUN`) or one of \
             its checkpoints, whose config.json says what the network was trained for"
        ))
    };
    let Some(run) = run_of(checkpoint) else {
        return Err(not_a_run(format!(
            "{}: not a training run or one of its checkpoints",
            checkpoint.display()
        )));
    };
    let tc = run.config().map_err(|e| not_a_run(e.to_string()))?;
    let run = run.path().to_path_buf();
    if tc.task == Target::Detection {
        return Err(Error::Request(format!(
            "{}: a detection network (visible liquid only); pouring needs the liquid hidden in \
             the target too: a tracking network (E4, `liquids train --task both`, from RGB; or \
             E3, `--task tracking`, from the segmented map)",
            run.display()
        )));
    }
    if tc.net.kind == ModelKind::MfCnn {
        return Err(Error::Request(format!(
            "{}: an MF-CNN, a window model; pouring streams one frame at a time and needs an \
             LSTM-CNN (`--model lstm`) or a CNN",
            run.display()
        )));
    }
    let weights = resolve(checkpoint)?.weights;
    let net = liquids_nets::checkpoint::load(&weights, None, Some(tc.net.kind), device)?;
    let (input, _) = liquids_nets::training::task_io(tc.task);
    Ok((
        net,
        NetworkInfo {
            run,
            weights,
            kind: tc.net.kind,
            task: tc.task,
            input,
            dataset: tc.dataset,
            split: tc.split,
        },
    ))
}
