//! Checkpoints in the safetensors format (an 8-byte little-endian header length, a JSON header
//! naming each tensor's dtype, shape and byte range, then the raw little-endian data), written
//! atomically (temp file + rename). `checkpoint.safetensors` holds the main net under its
//! PyTorch `state_dict` keys, so `safetensors.torch.load_file` + `load_state_dict` works;
//! `resume.safetensors` adds the target net, the Adam moments and the counters for `--resume`.

use std::collections::BTreeMap;
use std::path::Path;

/// One named f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a safetensors file: {msg}")]
    Format { file: String, msg: String },
    #[error("{file}: {msg}")]
    Mismatch { file: String, msg: String },
}

/// Serialise tensors (f32) and string metadata to safetensors bytes.
pub fn to_bytes(tensors: &[Tensor], metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    if !metadata.is_empty() {
        header.insert("__metadata__".into(), serde_json::to_value(metadata).unwrap());
    }
    let mut offset = 0usize;
    for t in tensors {
        assert_eq!(t.shape.iter().product::<usize>(), t.data.len(), "tensor {}", t.name);
        let end = offset + t.data.len() * 4;
        header.insert(
            t.name.clone(),
            serde_json::json!({ "dtype": "F32", "shape": t.shape, "data_offsets": [offset, end] }),
        );
        offset = end;
    }
    let mut h = serde_json::Value::Object(header).to_string().into_bytes();
    // pad the header with spaces so the data starts 8-byte aligned
    while (8 + h.len()) % 8 != 0 {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + offset);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    for t in tensors {
        for v in &t.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Parse safetensors bytes (f32 tensors only), in header order of their data offsets.
pub fn from_bytes(file: &str, bytes: &[u8]) -> Result<(Vec<Tensor>, BTreeMap<String, String>), CheckpointError> {
    let fmt = |msg: String| CheckpointError::Format { file: file.to_string(), msg };
    if bytes.len() < 8 {
        return Err(fmt("shorter than 8 bytes".into()));
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    if n > bytes.len() - 8 {
        return Err(fmt(format!("header length {n} is beyond the end of the file")));
    }
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| fmt(format!("header is not JSON: {e}")))?;
    let data = &bytes[8 + n..];
    let mut metadata = BTreeMap::new();
    let mut tensors = Vec::new();
    for (name, v) in header {
        if name == "__metadata__" {
            metadata = serde_json::from_value(v).map_err(|e| fmt(format!("metadata: {e}")))?;
            continue;
        }
        if v["dtype"] != "F32" {
            return Err(fmt(format!("tensor {name} has dtype {} (only F32 is read)", v["dtype"])));
        }
        let shape: Vec<usize> = serde_json::from_value(v["shape"].clone()).map_err(|e| fmt(format!("tensor {name} shape: {e}")))?;
        let [a, b]: [usize; 2] =
            serde_json::from_value(v["data_offsets"].clone()).map_err(|e| fmt(format!("tensor {name} offsets: {e}")))?;
        if a > b || b > data.len() || (b - a) != shape.iter().product::<usize>() * 4 {
            return Err(fmt(format!("tensor {name}: byte range {a}..{b} does not fit its shape {shape:?} or the file")));
        }
        let values = data[a..b].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        tensors.push((a, Tensor { name, shape, data: values }));
    }
    tensors.sort_by_key(|(a, _)| *a);
    Ok((tensors.into_iter().map(|(_, t)| t).collect(), metadata))
}

/// Write a safetensors file atomically.
pub fn write(path: &Path, tensors: &[Tensor], metadata: &BTreeMap<String, String>) -> Result<(), CheckpointError> {
    crate::map::movingai::write_atomic(path, &to_bytes(tensors, metadata)).map_err(|e| CheckpointError::Io {
        file: path.display().to_string(),
        source: match e {
            crate::map::MapError::Io { source, .. } => source,
            other => std::io::Error::other(other.to_string()),
        },
    })
}

/// Read a safetensors file.
pub fn read(path: &Path) -> Result<(Vec<Tensor>, BTreeMap<String, String>), CheckpointError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| CheckpointError::Io { file: file.clone(), source: e })?;
    from_bytes(&file, &bytes)
}

/// Split a flat parameter buffer into its named tensors (names prefixed with `prefix`).
pub fn named(spec: &crate::nn::NetSpec, flat: &[f32], prefix: &str) -> Vec<Tensor> {
    spec.tensors()
        .into_iter()
        .map(|t| Tensor { name: format!("{prefix}{}", t.name), shape: t.shape.clone(), data: flat[t.offset..t.offset + t.len()].to_vec() })
        .collect()
}

/// Assemble a flat parameter buffer from named tensors, checking every name and shape.
pub fn flat(spec: &crate::nn::NetSpec, tensors: &[Tensor], prefix: &str, file: &str) -> Result<Vec<f32>, CheckpointError> {
    let mut out = vec![0.0; spec.num_params()];
    for t in spec.tensors() {
        let key = format!("{prefix}{}", t.name);
        let Some(found) = tensors.iter().find(|x| x.name == key) else {
            return Err(CheckpointError::Mismatch { file: file.into(), msg: format!("tensor {key} is missing (is this checkpoint for another network?)") });
        };
        if found.shape != t.shape {
            return Err(CheckpointError::Mismatch {
                file: file.into(),
                msg: format!("tensor {key} has shape {:?}, the network needs {:?}", found.shape, t.shape),
            });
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
        assert_eq!(header["fc1.bias"]["data_offsets"], serde_json::json!([24, 32]));
        let (back, m) = from_bytes("x", &bytes).unwrap();
        assert_eq!(back, t);
        assert_eq!(m, meta);
        assert!(from_bytes("x", &bytes[..20]).is_err());
        assert!(from_bytes("x", b"\xff\xff\xff\xff\xff\xff\xff\x7f").is_err());
    }
}
