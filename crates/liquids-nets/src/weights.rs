//! Named tensors and safetensors files with the tensor names and layouts of
//! `torch_nets.py` (`trunk.convs.0.weight`, `fc1.bias`, `up.deconv.weight`, ...), plus our
//! metadata (model kind, input channels, trunk layers, window) in the file's `__metadata__`.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors};

use crate::{Error, Result};

/// One tensor: shape and row-major values.
#[derive(Clone, Debug, PartialEq)]
pub struct Named {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub values: Vec<f32>,
}

/// Tensors by name (sorted, so files are written in a fixed order).
pub type Weights = BTreeMap<String, Named>;

/// Reads a safetensors file of float32 tensors and its metadata; a NaN or infinite value is
/// refused, naming its tensor.
pub fn read(path: &Path) -> Result<(Weights, HashMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(crate::io_err(path))?;
    let bad = |what: String| Error::Format {
        path: path.to_path_buf(),
        what,
    };
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(format!("not a safetensors file: {e}")))?;
    let (_, meta) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad(format!("not a safetensors file: {e}")))?;
    let mut w = Weights::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(bad(format!(
                "tensor {name} is {:?}, only float32 is supported",
                view.dtype()
            )));
        }
        let values: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            // A diverged run's weights would give NaN maps without a word: refuse them.
            return Err(bad(format!(
                "tensor {name} holds {v} at flat index {i} (shape {:?}); NaN and infinite \
                 weights are refused",
                view.shape()
            )));
        }
        w.insert(
            name,
            Named {
                shape: view.shape().to_vec(),
                values,
            },
        );
    }
    Ok((w, meta.metadata().clone().unwrap_or_default()))
}

/// Writes tensors and metadata as a safetensors file (atomically). The header lists the
/// metadata and the tensors in sorted order, so the same weights always give the same bytes.
pub fn write(path: &Path, w: &Weights, metadata: HashMap<String, String>) -> Result<()> {
    let mut header = serde_json::Map::new();
    let meta: BTreeMap<String, String> = metadata.into_iter().collect();
    header.insert(
        "__metadata__".into(),
        serde_json::to_value(meta).unwrap_or_default(),
    );
    let mut offset = 0usize;
    for (name, t) in w {
        if t.values.len() != t.shape.iter().product::<usize>() {
            return Err(Error::Format {
                path: path.to_path_buf(),
                what: format!(
                    "tensor {name}: {} values for shape {:?}",
                    t.values.len(),
                    t.shape
                ),
            });
        }
        let end = offset + 4 * t.values.len();
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": t.shape, "data_offsets": [offset, end]}),
        );
        offset = end;
    }
    let mut head = serde_json::to_string(&serde_json::Value::Object(header))
        .unwrap_or_default()
        .into_bytes();
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + offset);
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(&head);
    for t in w.values() {
        for v in &t.values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    crate::write_atomic(path, &out)
}

/// Checks `w` against the expected names and shapes; the error names every missing, extra
/// and mis-shaped tensor.
pub fn check(path: &Path, w: &Weights, expected: &BTreeMap<String, Vec<usize>>) -> Result<()> {
    let missing: Vec<&str> = expected
        .keys()
        .filter(|k| !w.contains_key(*k))
        .map(|k| k.as_str())
        .collect();
    let extra: Vec<&str> = w
        .keys()
        .filter(|k| !expected.contains_key(*k))
        .map(|k| k.as_str())
        .collect();
    let shapes: Vec<String> = expected
        .iter()
        .filter_map(|(k, s)| {
            w.get(k)
                .filter(|t| &t.shape != s)
                .map(|t| format!("{k} is {:?}, expected {s:?}", t.shape))
        })
        .collect();
    if missing.is_empty() && extra.is_empty() && shapes.is_empty() {
        return Ok(());
    }
    let mut parts = Vec::new();
    if !missing.is_empty() {
        parts.push(format!("missing {}", missing.join(", ")));
    }
    if !extra.is_empty() {
        parts.push(format!("unexpected {}", extra.join(", ")));
    }
    if !shapes.is_empty() {
        parts.push(format!("mis-shaped {}", shapes.join("; ")));
    }
    Err(Error::Format {
        path: path.to_path_buf(),
        what: format!("weights do not fit the model: {}", parts.join("; ")),
    })
}
