//! Checkpoint files: safetensors for tensors, YAML for the human-readable
//! config beside them. Writes are atomic (temporary file, fsync, rename), so
//! a checkpoint is never half-written; reads name the file and what is wrong.

use crate::normalizer::Normalizer;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors reading or writing checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint file {path} does not exist; expected a run folder written by `pqm train` (it holds model/weights.safetensors and model/config.yaml)")]
    Missing { path: PathBuf },
    #[error("checkpoint file {path} is corrupt or truncated: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("checkpoint file {path} does not fit this network: {reason}")]
    Mismatch {
        path: PathBuf,
        #[source]
        reason: Box<LoadError>,
    },
    #[error("cannot write checkpoint {path}: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// Why named tensors do not fit what would load them (networks,
/// optimisers, normalisers, replay); whatever returns one has changed
/// nothing.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("tensor `{0}` is missing")]
    Missing(String),
    #[error("tensor `{name}`: {source}")]
    Unreadable {
        name: String,
        #[source]
        source: candle_core::Error,
    },
    #[error("tensor `{name}` has shape {found:?}, expected {expected:?}")]
    Shape {
        name: String,
        found: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("tensor `{name}` has shape {found:?} ({dtype:?}), expected {expected:?} (F32): the checkpoint is from a network of another size")]
    Network {
        name: String,
        found: Vec<usize>,
        dtype: candle_core::DType,
        expected: Vec<usize>,
    },
    #[error("`{prefix}`: {source}")]
    Normalizer {
        prefix: String,
        #[source]
        source: crate::normalizer::NormalizerError,
    },
    #[error("the weights hold aimers for {held} but not for `{task}`")]
    NoAimer { task: String, held: String },
    /// Sizes that do not fit, as described.
    #[error("{0}")]
    Unfit(String),
    /// A learner that has no such part (transfer from DQN, aimers of DDPG).
    #[error("{0}")]
    Refused(String),
    #[error("not a safetensors file: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

impl CheckpointError {
    /// The file `path` does not fit what loads it, for `reason`.
    pub fn mismatch(path: &Path, reason: LoadError) -> Self {
        Self::Mismatch {
            path: path.to_path_buf(),
            reason: Box::new(reason),
        }
    }
}

/// Named tensors as read from or written to one safetensors file.
pub type TensorMap = HashMap<String, Tensor>;

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let err = |e: std::io::Error| CheckpointError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(err)?;
    }
    let tmp = path.with_extension("tmp");
    {
        let mut f = fs::File::create(&tmp).map_err(err)?;
        f.write_all(bytes).map_err(err)?;
        f.sync_all().map_err(err)?;
    }
    fs::rename(&tmp, path).map_err(err)
}

/// Writes named tensors as safetensors, atomically (temporary file, fsync,
/// rename): a crash leaves the previous file or the new one, never half.
pub fn save_tensors(path: &Path, tensors: &[(String, Tensor)]) -> Result<(), CheckpointError> {
    save_tensors_with_metadata(path, tensors, HashMap::new())
}

/// [`save_tensors`] with string metadata in the safetensors header (the
/// resume state keeps its counters and RNG state there, so one file is one
/// consistent snapshot).
pub fn save_tensors_with_metadata(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("safetensors.tmp");
    let werr = |reason: String| CheckpointError::Write {
        path: path.to_path_buf(),
        reason,
    };
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|e| werr(e.to_string()))?;
    }
    let data = tensors.iter().map(|(name, t)| (name.as_str(), t));
    let metadata = (!metadata.is_empty()).then_some(metadata);
    safetensors::serialize_to_file(data, metadata, &tmp).map_err(|e| werr(e.to_string()))?;
    fs::File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(|e| werr(e.to_string()))?;
    fs::rename(&tmp, path).map_err(|e| werr(e.to_string()))
}

/// Reads a safetensors file; a missing file and a corrupt one are told
/// apart, and both name the path.
pub fn load_tensors(path: &Path, device: &Device) -> Result<TensorMap, CheckpointError> {
    Ok(load_tensors_with_metadata(path, device)?.0)
}

/// [`load_tensors`] that also returns the header's metadata (empty when
/// there is none).
pub fn load_tensors_with_metadata(
    path: &Path,
    device: &Device,
) -> Result<(TensorMap, HashMap<String, String>), CheckpointError> {
    if !path.exists() {
        return Err(CheckpointError::Missing {
            path: path.to_path_buf(),
        });
    }
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = fs::read(path).map_err(|e| corrupt(e.to_string()))?;
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| corrupt(e.to_string()))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let map = candle_core::safetensors::load_buffer(&bytes, device)
        .map_err(|e| corrupt(e.to_string()))?;
    Ok((map, metadata))
}

/// A normaliser's statistics as named tensors (`{prefix}.sum`, ...).
pub fn normalizer_tensors(
    norm: &Normalizer,
    prefix: &str,
) -> candle_core::Result<Vec<(String, Tensor)>> {
    let (sum, sum_sq, count) = norm.stats();
    Ok(vec![
        (format!("{prefix}.sum"), Tensor::new(sum, &Device::Cpu)?),
        (
            format!("{prefix}.sum_sq"),
            Tensor::new(sum_sq, &Device::Cpu)?,
        ),
        (
            format!("{prefix}.count"),
            Tensor::new(&[count], &Device::Cpu)?,
        ),
    ])
}

/// Restores a normaliser saved by [`normalizer_tensors`].
pub fn load_normalizer(
    map: &TensorMap,
    prefix: &str,
    norm: &mut Normalizer,
) -> Result<(), LoadError> {
    let get = |name: &str| vector::<f64>(map, &format!("{prefix}.{name}"));
    let count = get("count")?.first().copied().unwrap_or(-1.0);
    norm.set_stats(get("sum")?, get("sum_sq")?, count)
        .map_err(|source| LoadError::Normalizer {
            prefix: prefix.to_string(),
            source,
        })
}

/// The tensor `name` of `map` as a vector.
pub fn vector<T: candle_core::WithDType>(map: &TensorMap, name: &str) -> Result<Vec<T>, LoadError> {
    map.get(name)
        .ok_or_else(|| LoadError::Missing(name.to_string()))?
        .to_vec1::<T>()
        .map_err(|source| LoadError::Unreadable {
            name: name.to_string(),
            source,
        })
}

/// The state and goal normalisers as named tensors (`state_norm.*`, `goal_norm.*`).
pub fn input_normalizer_tensors(
    state: &Normalizer,
    goal: &Normalizer,
) -> candle_core::Result<Vec<(String, Tensor)>> {
    let mut out = normalizer_tensors(state, "state_norm")?;
    out.extend(normalizer_tensors(goal, "goal_norm")?);
    Ok(out)
}

/// Named tensors as numbers (f64, whatever their type), sorted by name:
/// what two learners' weights are compared by.
pub fn tensor_values(
    tensors: Vec<(String, Tensor)>,
) -> candle_core::Result<Vec<(String, Vec<f64>)>> {
    let mut out = tensors
        .into_iter()
        .map(|(k, t)| {
            let values = t
                .to_dtype(candle_core::DType::F64)?
                .flatten_all()?
                .to_vec1()?;
            Ok((k, values))
        })
        .collect::<candle_core::Result<Vec<_>>>()?;
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// Restores both normalisers saved by [`input_normalizer_tensors`]; on error
/// neither changes.
pub fn load_input_normalizers(
    map: &TensorMap,
    state: &mut Normalizer,
    goal: &mut Normalizer,
) -> Result<(), LoadError> {
    let (mut s, mut g) = (state.clone(), goal.clone());
    load_normalizer(map, "state_norm", &mut s)?;
    load_normalizer(map, "goal_norm", &mut g)?;
    *state = s;
    *goal = g;
    Ok(())
}

/// Named tensors as the bytes of a safetensors file (to send weights over
/// a topic).
pub fn tensors_to_bytes(
    tensors: &[(String, Tensor)],
) -> Result<Vec<u8>, safetensors::SafeTensorError> {
    let data = tensors.iter().map(|(name, t)| (name.as_str(), t));
    safetensors::serialize(data, None)
}

/// Parses the bytes of a safetensors file; the error says what is wrong.
pub fn tensors_from_bytes(bytes: &[u8], device: &Device) -> Result<TensorMap, LoadError> {
    safetensors::SafeTensors::read_metadata(bytes)?;
    Ok(candle_core::safetensors::load_buffer(bytes, device)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensors_round_trip_bit_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let data: Vec<f32> = (0..12).map(|i| (i as f32 * 0.1).sin() / 3.0).collect();
        let t = Tensor::from_slice(&data, (3, 4), &Device::Cpu).unwrap();
        save_tensors(&path, &[("x".into(), t)]).unwrap();
        let back = load_tensors(&path, &Device::Cpu).unwrap();
        let got: Vec<f32> = back["x"].flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(
            got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert!(!path.with_extension("safetensors.tmp").exists());
    }

    #[test]
    fn missing_and_corrupt_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.safetensors");
        let err = load_tensors(&missing, &Device::Cpu)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("nope.safetensors") && err.contains("does not exist"),
            "{err}"
        );
        let bad = dir.path().join("bad.safetensors");
        let t = Tensor::zeros((64, 64), candle_core::DType::F32, &Device::Cpu).unwrap();
        save_tensors(&bad, &[("x".into(), t)]).unwrap();
        let bytes = fs::read(&bad).unwrap();
        fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
        let err = load_tensors(&bad, &Device::Cpu).unwrap_err();
        assert!(
            matches!(&err, CheckpointError::Corrupt { path, .. } if path == &bad),
            "{err}"
        );
        assert!(err.to_string().contains("corrupt or truncated"), "{err}");
    }

    #[test]
    fn normalizer_statistics_round_trip() {
        let mut n = Normalizer::new(2);
        n.update(&[1.0, 2.0, 3.0, 5.0]);
        let map: TensorMap = normalizer_tensors(&n, "s").unwrap().into_iter().collect();
        let mut m = Normalizer::new(2);
        load_normalizer(&map, "s", &mut m).unwrap();
        assert_eq!(n, m);
        let mut wrong = Normalizer::new(3);
        let err = load_normalizer(&map, "s", &mut wrong)
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected 3"), "{err}");
    }
}
