//! Weights on disk: safetensors written atomically, with a metadata JSON beside them that
//! says what architecture they are and how they were made.

use crate::error::{NetError, Result};
use crate::model::NetConfig;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub const WEIGHTS_FORMAT: &str = "fabricnet";
pub const WEIGHTS_VERSION: u32 = 1;

/// One epoch of the loss curves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_accuracy: f64,
    pub samples_per_s: f64,
    pub seconds: f64,
}

/// Where the training data came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    pub path: String,
    pub samples: usize,
    pub seed: u64,
    pub scene: fabric_model::Scene,
    pub views: fabric_data::ViewSpec,
}

/// The metadata JSON written beside a weights file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WeightsMeta {
    pub format: String,
    pub version: u32,
    pub config: NetConfig,
    pub dataset: DatasetInfo,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub val_split: f64,
    pub seed: u64,
    pub augment: bool,
    /// Mean normalised target over the training split: the mean predictor of evaluations.
    pub train_target_mean: Vec<f32>,
    pub history: Vec<EpochRecord>,
    pub best_epoch: usize,
    pub best_val_loss: f64,
    pub best_val_accuracy: f64,
    pub command_line: String,
    pub code_version: String,
}

/// `W.safetensors` → `W.json`.
pub fn meta_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// Write `bytes` to `path` through a temporary file in the same folder.
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".fabricfit-tmp-{}-{name}", std::process::id()));
    let r = write(&tmp)
        .and_then(|_| std::fs::rename(&tmp, path).map_err(|e| NetError::io("write", path, e)));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

pub fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    write_atomic(path, |tmp| {
        candle_core::safetensors::save(tensors, tmp)
            .map_err(|e| NetError::weights(path, format!("cannot write: {e}")))
    })
}

pub fn save_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("metadata serialises") + "\n";
    write_atomic(path, |tmp| {
        std::fs::write(tmp, text.as_bytes()).map_err(|e| NetError::io("write", tmp, e))
    })
}

pub fn varmap_tensors(vm: &VarMap) -> HashMap<String, Tensor> {
    vm.data()
        .lock()
        .expect("varmap lock")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect()
}

/// Read a safetensors file, with a clear error for a missing, truncated or foreign file.
pub fn load_tensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    if !path.exists() {
        return Err(NetError::weights(path, "no such weights file"));
    }
    candle_core::safetensors::load(path, &Device::Cpu).map_err(|_| {
        NetError::weights(
            path,
            "not a readable safetensors file (corrupt or truncated?)",
        )
    })
}

/// Copy saved tensors into the VarMap's variables; every variable must be present with its
/// shape, otherwise the file holds weights of another architecture.
pub fn fill_varmap(vm: &VarMap, tensors: &HashMap<String, Tensor>, path: &Path) -> Result<()> {
    let data = vm.data().lock().expect("varmap lock");
    for (name, var) in data.iter() {
        match tensors.get(name) {
            Some(t) if t.dims() == var.dims() => var.set(t)?,
            Some(t) => {
                return Err(NetError::weights(
                    path,
                    format!(
                    "weights of another architecture: {name} is {:?}, this FabricNet needs {:?}",
                    t.dims(),
                    var.dims()
                ),
                ))
            }
            None => {
                return Err(NetError::weights(
                    path,
                    format!("weights of another architecture: {name} is missing"),
                ))
            }
        }
    }
    Ok(())
}

pub fn load_meta(weights: &Path) -> Result<WeightsMeta> {
    let path = meta_path(weights);
    let text = std::fs::read_to_string(&path).map_err(|e| NetError::io("read", &path, e))?;
    let meta: WeightsMeta = serde_json::from_str(&text)
        .map_err(|e| NetError::weights(&path, format!("not a FabricNet metadata file: {e}")))?;
    if meta.format != WEIGHTS_FORMAT || meta.version != WEIGHTS_VERSION {
        return Err(NetError::weights(
            &path,
            format!(
                "format {} version {} is not supported",
                meta.format, meta.version
            ),
        ));
    }
    Ok(meta)
}
