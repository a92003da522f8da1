//! Checkpoints in the safetensors format (an 8-byte little-endian header length, a JSON header
//! naming each tensor's dtype, shape and byte range, then the raw little-endian data), read and
//! written with the `safetensors` crate and written atomically (temp file + rename).
//! `checkpoint.safetensors` holds the main net under its PyTorch `state_dict` keys, so
//! `safetensors.torch.load_file` + `load_state_dict` works; `resume.safetensors` adds the target
//! net, the Adam moments and the counters for `--resume`. A net holding NaN or Inf is neither
//! written nor loaded.

use safetensors::{Dtype, SafeTensors, View};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// One named f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl View for &Tensor {
    fn dtype(&self) -> Dtype {
        Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Owned(self.data.iter().flat_map(|v| v.to_le_bytes()).collect())
    }
    fn data_len(&self) -> usize {
        self.data.len() * 4
    }
}

/// Errors of reading and writing checkpoints; each is one line naming the file. The OS error
/// of `Io` is part of its message, not a `source()`, so `{e:#}` chains print it once.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the file failed.
    #[error("{file}: {error}")]
    Io { file: String, error: std::io::Error },
    /// Not a safetensors file, or a truncated or corrupt one.
    #[error("{file}: not a valid safetensors file (truncated or corrupt): {msg}")]
    Format { file: String, msg: String },
    /// A valid file that does not fit: a missing tensor or metadata entry, a wrong shape.
    #[error("{file}: {msg}")]
    Mismatch { file: String, msg: String },
    /// A tensor in the file holds NaN or Inf.
    #[error("{file}: tensor `{key}` holds {value} at index {index}: the net is not usable")]
    NotFinite { file: String, key: String, index: usize, value: f32 },
    /// A writer was handed a tensor holding NaN or Inf; the file was left as it was.
    #[error("{file}: not written: tensor `{key}` holds {value} at index {index}")]
    NotWritten { file: String, key: String, index: usize, value: f32 },
    /// `--resume` on a run folder without resume.safetensors.
    #[error(
        "{dir}: the run has no checkpoint yet (resume.safetensors is written at the first log{}): nothing to resume",
        .first_log.map(|n| format!(", iteration {n}")).unwrap_or_default()
    )]
    NoCheckpoint { dir: String, first_log: Option<u64> },
}

impl CheckpointError {
    /// Whether the error is in the input (a missing, corrupt, truncated, non-finite or
    /// mismatched checkpoint: exit code 2 at the CLI) rather than a failure to write.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, CheckpointError::Io { .. } | CheckpointError::NotWritten { .. })
    }
}

/// The first NaN or Inf among `tensors`: (tensor name, index in the tensor, value).
fn first_non_finite(tensors: &[Tensor]) -> Option<(&str, usize, f32)> {
    tensors.iter().find_map(|t| t.data.iter().position(|v| !v.is_finite()).map(|i| (t.name.as_str(), i, t.data[i])))
}

/// Serialise tensors (f32) and string metadata to safetensors bytes. Panics when a tensor's
/// data does not fill its shape.
pub fn to_bytes(tensors: &[Tensor], metadata: &BTreeMap<String, String>) -> Vec<u8> {
    for t in tensors {
        assert_eq!(t.shape.iter().product::<usize>(), t.data.len(), "tensor {}", t.name);
    }
    let meta: Option<HashMap<String, String>> = (!metadata.is_empty()).then(|| metadata.clone().into_iter().collect());
    // with consistent shapes the only error left is a header over 100 MB
    safetensors::serialize(tensors.iter().map(|t| (t.name.as_str(), t)), meta).expect("safetensors header over 100 MB")
}

/// Parse safetensors bytes (f32 tensors only), in the order of their data in the file.
pub fn from_bytes(file: &str, bytes: &[u8]) -> Result<(Vec<Tensor>, BTreeMap<String, String>), CheckpointError> {
    let fmt = |msg: String| CheckpointError::Format { file: file.to_string(), msg };
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| fmt(e.to_string()))?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| fmt(e.to_string()))?;
    let mut tensors = Vec::new();
    for name in header.offset_keys() {
        let view = st.tensor(&name).map_err(|e| fmt(e.to_string()))?;
        if view.dtype() != Dtype::F32 {
            return Err(fmt(format!("tensor `{name}` has dtype {} (only F32 is read)", view.dtype())));
        }
        let data = view.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        tensors.push(Tensor { name, shape: view.shape().to_vec(), data });
    }
    let metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
    Ok((tensors, metadata))
}

/// Write a safetensors file atomically. Tensors holding NaN or Inf are refused
/// ([`CheckpointError::NotWritten`]) and the file is left as it was.
pub fn write(path: &Path, tensors: &[Tensor], metadata: &BTreeMap<String, String>) -> Result<(), CheckpointError> {
    let file = path.display().to_string();
    if let Some((key, index, value)) = first_non_finite(tensors) {
        return Err(CheckpointError::NotWritten { file, key: key.to_string(), index, value });
    }
    crate::map::movingai::write_atomic(path, &to_bytes(tensors, metadata)).map_err(|e| CheckpointError::Io {
        file,
        error: match e {
            crate::map::MapError::Io { error, .. } => error,
            other => std::io::Error::other(other.to_string()),
        },
    })
}

/// Read a safetensors file.
pub fn read(path: &Path) -> Result<(Vec<Tensor>, BTreeMap<String, String>), CheckpointError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|error| CheckpointError::Io { file: file.clone(), error })?;
    from_bytes(&file, &bytes)
}

/// Split a flat parameter buffer into its named tensors (names prefixed with `prefix`).
pub fn named(spec: &crate::nn::NetSpec, flat: &[f32], prefix: &str) -> Vec<Tensor> {
    spec.tensors()
        .into_iter()
        .map(|t| Tensor { name: format!("{prefix}{}", t.name), shape: t.shape.clone(), data: flat[t.offset..t.offset + t.len()].to_vec() })
        .collect()
}

/// Assemble a flat parameter buffer from named tensors, checking every name and shape and
/// refusing NaN or Inf ([`CheckpointError::NotFinite`]).
pub fn flat(spec: &crate::nn::NetSpec, tensors: &[Tensor], prefix: &str, file: &str) -> Result<Vec<f32>, CheckpointError> {
    let mut out = vec![0.0; spec.num_params()];
    for t in spec.tensors() {
        let key = format!("{prefix}{}", t.name);
        let Some(found) = tensors.iter().find(|x| x.name == key) else {
            return Err(CheckpointError::Mismatch {
                file: file.into(),
                msg: format!("tensor `{key}` is missing (is this checkpoint for another network?)"),
            });
        };
        if found.shape != t.shape {
            return Err(CheckpointError::Mismatch {
                file: file.into(),
                msg: format!("tensor `{key}` has shape {:?}, the network needs {:?}", found.shape, t.shape),
            });
        }
        if let Some(index) = found.data.iter().position(|v| !v.is_finite()) {
            return Err(CheckpointError::NotFinite { file: file.into(), key, index, value: found.data[index] });
        }
        out[t.offset..t.offset + t.len()].copy_from_slice(&found.data);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn round_trip_and_layout() {
        let t = vec![
            Tensor { name: "fc1.weight".into(), shape: vec![2, 3], data: vec![1., 2., 3., 4., 5., 6.] },
            Tensor { name: "fc1.bias".into(), shape: vec![2], data: vec![-1., 0.5] },
        ];
        let meta = BTreeMap::from([("format".to_string(), "pt".to_string())]);
        let bytes = to_bytes(&t, &meta);
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!((8 + n) % 8, 0);
        assert_eq!(bytes.len(), 8 + n + 8 * 4);
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        // the crate lays the data out by name: fc1.bias first
        assert_eq!(header["fc1.bias"]["data_offsets"], serde_json::json!([0, 8]));
        assert_eq!(header["fc1.weight"]["data_offsets"], serde_json::json!([8, 32]));
        assert_eq!(header["__metadata__"], serde_json::json!({ "format": "pt" }));
        let (back, m) = from_bytes("x", &bytes).unwrap();
        assert_eq!(back, vec![t[1].clone(), t[0].clone()]);
        assert_eq!(m, meta);
        assert!(from_bytes("x", &bytes[..20]).is_err());
        assert!(from_bytes("x", b"\xff\xff\xff\xff\xff\xff\xff\x7f").is_err());
    }
}
