//! Datasets of real recordings (spec section 8): RGB video labelled by a thermal camera and
//! heated water, written by `liquids real import`. Same layout as a synthetic dataset, so
//! every reader, `train`, `eval` and `predict` works on it:
//!
//! ```text
//! DATASET/dataset.json                 format liquids-real/1: the recordings, their splits
//! DATASET/sequences/<id>/meta.json     how it was imported (files, calibration, threshold)
//! DATASET/sequences/<id>/rgb/NNNNNN.png     colour frames, 8-bit RGB
//! DATASET/sequences/<id>/labels/NNNNNN.png  RGBA: B = 255 and A = 255 where the thermal
//!                                           camera saw hot liquid; R, G (cup, bowl) unknown = 0
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::plan::{is_safe_name, Splits};
use crate::{Error, Result};

/// Format of a real dataset's `dataset.json`.
pub const REAL_FORMAT: &str = "liquids-real/1";

/// What the labels of real recordings mean.
pub const LABELS_NOTE: &str =
    "Labels come from a thermal camera registered to the RGB camera by a \
    table-plane homography: B = 255 and A = 255 where the warped thermal image is hot (heated \
    liquid seen by the thermal camera, i.e. visible liquid); 0 elsewhere. Cup and bowl (R, G, A = \
    85 / 170) are unknown and left 0, and hidden liquid is not labelled, so these recordings are \
    in the detection experiments (e1, e2, e4) only.";

/// `dataset.json` of a dataset of real recordings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealDatasetJson {
    /// [`REAL_FORMAT`].
    pub format: String,
    /// Code that wrote it.
    pub code_version: String,
    /// The recordings, in `sequences/<id>/`, in id order.
    pub recordings: Vec<Recording>,
    /// What the labels mean ([`LABELS_NOTE`]).
    pub labels_note: String,
}

/// One imported recording.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    /// Id, also its directory name under `sequences/`.
    pub id: String,
    /// Number of frames (`000000.png` ..).
    pub frames: usize,
    /// Frame width (pixels).
    pub width: u32,
    /// Frame height (pixels).
    pub height: u32,
    /// Frame rate of the RGB recording (frames/s).
    pub fps: f64,
    /// Whether any frame has liquid.
    pub liquid: bool,
    /// Its part in each experiment.
    pub splits: Splits,
}

impl RealDatasetJson {
    /// An empty real dataset.
    pub fn new() -> RealDatasetJson {
        RealDatasetJson {
            format: REAL_FORMAT.into(),
            code_version: crate::CODE_VERSION.into(),
            recordings: Vec::new(),
            labels_note: LABELS_NOTE.into(),
        }
    }

    /// Adds `r`, replacing a recording of the same id; keeps id order.
    pub fn upsert(&mut self, r: Recording) {
        self.recordings.retain(|x| x.id != r.id);
        self.recordings.push(r);
        self.recordings.sort_by(|a, b| a.id.cmp(&b.id));
    }

    /// Writes `root/dataset.json` atomically.
    pub fn write(&self, root: &Path) -> Result<()> {
        let path = crate::dataset_dir::DatasetDir::new(root).dataset_json();
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Format {
            path: path.clone(),
            what: e.to_string(),
        })?;
        crate::generate::write_atomic(&path, text.as_bytes())
    }
}

impl Default for RealDatasetJson {
    fn default() -> Self {
        RealDatasetJson::new()
    }
}

/// Parses and checks a real dataset's `dataset.json` text (read from `path`).
pub fn parse_real(path: &Path, text: &str) -> Result<RealDatasetJson> {
    let d: RealDatasetJson = serde_json::from_str(text).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    if d.format != REAL_FORMAT {
        return Err(Error::Format {
            path: path.to_path_buf(),
            what: format!("format '{}' is not {REAL_FORMAT}", d.format),
        });
    }
    for r in &d.recordings {
        if !is_safe_name(&r.id) {
            return Err(Error::Format {
                path: path.to_path_buf(),
                what: format!(
                    "recording '{}' is not a plain name inside the dataset",
                    r.id
                ),
            });
        }
    }
    Ok(d)
}

/// Reads `root/dataset.json` of a real dataset, or `None` when there is none yet.
pub fn read_real(root: &Path) -> Result<Option<RealDatasetJson>> {
    let path = crate::dataset_dir::DatasetDir::new(root).dataset_json();
    match std::fs::read_to_string(&path) {
        Ok(text) => parse_real(&path, &text).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(Error::Io { path, source }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(id: &str) -> Recording {
        Recording {
            id: id.into(),
            frames: 3,
            width: 8,
            height: 6,
            fps: 30.0,
            liquid: true,
            splits: Splits::default(),
        }
    }

    #[test]
    fn upsert_replaces_by_id_and_keeps_id_order() {
        let mut d = RealDatasetJson::new();
        d.upsert(rec("b"));
        d.upsert(rec("a"));
        let mut b2 = rec("b");
        b2.frames = 9;
        d.upsert(b2);
        let ids: Vec<_> = d
            .recordings
            .iter()
            .map(|r| (r.id.as_str(), r.frames))
            .collect();
        assert_eq!(ids, [("a", 3), ("b", 9)]);
    }

    #[test]
    fn a_recording_id_with_a_separator_is_refused() {
        let mut d = RealDatasetJson::new();
        d.upsert(rec("../x"));
        let text = serde_json::to_string(&d).unwrap();
        let e = parse_real(Path::new("dataset.json"), &text).unwrap_err();
        assert!(e.to_string().contains("not a plain name"), "{e}");
    }
}
