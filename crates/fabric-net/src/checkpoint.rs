//! Weights on disk: safetensors written atomically, with a metadata JSON beside them that
//! says what architecture they are and how they were made.

use crate::error::{NetError, Result};
use crate::model::NetConfig;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use fabric_data::image_io::{write_atomic, write_bytes_atomic};
use fabric_data::DataError;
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

/// Tensors as safetensors, written through a temporary file and a rename
/// (`fabric_data::image_io::write_atomic`, the project's one atomic writer).
pub fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    Ok(write_atomic(path, |tmp| {
        candle_core::safetensors::save(tensors, tmp)
            .map_err(|e| DataError::file(path, format!("cannot write weights: {e}")))
    })?)
}

pub fn save_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("metadata serialises") + "\n";
    Ok(write_bytes_atomic(path, text.as_bytes())?)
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
    parse_meta(&text, &path)
}

/// The metadata JSON of weights; `path` names it in errors.
pub fn parse_meta(text: &str, path: &Path) -> Result<WeightsMeta> {
    let meta: WeightsMeta = serde_json::from_str(text)
        .map_err(|e| NetError::weights(path, format!("not a FabricNet metadata file: {e}")))?;
    if meta.format != WEIGHTS_FORMAT || meta.version != WEIGHTS_VERSION {
        return Err(NetError::weights(
            path,
            format!(
                "format {} version {} is not supported",
                meta.format, meta.version
            ),
        ));
    }
    Ok(meta)
}
