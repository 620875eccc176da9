//! Inference for the fitter: two views in, ranked pattern candidates with their parameter
//! estimates out.

use crate::checkpoint::{fill_varmap, load_meta, load_tensors, parse_meta, WeightsMeta};
use crate::error::{NetError, Result};
use crate::model::{FabricNet, PATTERN_COUNT};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use fabric_data::targets::{denormalise, TARGET_COUNT};
use fabric_model::{BuiltinPattern, FabricParams};
use std::path::Path;

/// One candidate weave with FabricNet's estimate of every other parameter.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub pattern: BuiltinPattern,
    pub probability: f64,
    pub params: FabricParams,
}

pub struct Predictor {
    pub meta: WeightsMeta,
    net: FabricNet,
    _vars: VarMap,
}

/// Raw network output for one sample.
#[derive(Clone, Debug)]
pub struct RawPrediction {
    pub probabilities: [f64; PATTERN_COUNT],
    pub targets: [f32; TARGET_COUNT],
}

impl Predictor {
    /// Load weights and their metadata JSON; a missing, corrupt or truncated file, or one
    /// of another architecture, is a clear error.
    pub fn load(weights: &Path) -> Result<Self> {
        let tensors = load_tensors(weights)?;
        let meta = load_meta(weights)?;
        Self::from_parts(tensors, meta, weights)
    }

    /// Weights held in memory (the ones built into the binary): the safetensors bytes and
    /// the metadata JSON; `name` stands for their path in errors.
    pub fn from_bytes(weights: &[u8], meta_json: &str, name: &Path) -> Result<Self> {
        let tensors =
            candle_core::safetensors::load_buffer(weights, &Device::Cpu).map_err(|_| {
                NetError::weights(
                    name,
                    "not a readable safetensors file (corrupt or truncated?)",
                )
            })?;
        let meta = parse_meta(meta_json, name)?;
        Self::from_parts(tensors, meta, name)
    }

    fn from_parts(
        tensors: std::collections::HashMap<String, Tensor>,
        meta: WeightsMeta,
        weights: &Path,
    ) -> Result<Self> {
        let vm = VarMap::new();
        let net = FabricNet::new(
            VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
            &meta.config,
        )?;
        fill_varmap(&vm, &tensors, weights)?;
        Ok(Self {
            meta,
            net,
            _vars: vm,
        })
    }

    pub fn view_size(&self) -> usize {
        self.meta.config.view_size
    }

    /// Predict for a batch: `whole` and `crop` are (B, 3, S, S) linear RGB tensors.
    pub fn predict_batch(&self, whole: &Tensor, crop: &Tensor) -> Result<Vec<RawPrediction>> {
        let out = self.net.forward(whole, crop)?;
        let probs: Vec<Vec<f32>> = candle_nn::ops::softmax(&out.logits, 1)?.to_vec2()?;
        let targets: Vec<Vec<f32>> = out.targets.to_vec2()?;
        Ok(probs
            .into_iter()
            .zip(targets)
            .map(|(p, t)| RawPrediction {
                probabilities: std::array::from_fn(|i| p[i] as f64),
                targets: std::array::from_fn(|i| t[i]),
            })
            .collect())
    }

    /// Candidates for one photo, most probable first. `whole` and `crop` are linear RGB,
    /// CHW, `view_size()`² each (as the fitter cuts them).
    pub fn candidates(&self, whole: &[f32], crop: &[f32]) -> Result<Vec<Candidate>> {
        let s = self.view_size();
        let n = 3 * s * s;
        if whole.len() != n || crop.len() != n {
            return Err(NetError::Invalid(format!(
                "FabricNet reads two 3×{s}×{s} views"
            )));
        }
        let dev = Device::Cpu;
        let w = Tensor::from_slice(whole, (1, 3, s, s), &dev)?;
        let c = Tensor::from_slice(crop, (1, 3, s, s), &dev)?;
        let raw = self.predict_batch(&w, &c)?.remove(0);
        let mut out: Vec<Candidate> = (0..PATTERN_COUNT)
            .map(|k| Candidate {
                pattern: BuiltinPattern::ALL[k],
                probability: raw.probabilities[k],
                params: denormalise(&raw.targets, k),
            })
            .collect();
        out.sort_by(|a, b| b.probability.total_cmp(&a.probability));
        Ok(out)
    }
}
