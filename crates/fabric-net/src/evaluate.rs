//! Scoring weights on a dataset: pattern accuracy, the confusion matrix, and the mean
//! absolute error of every parameter in natural units beside a mean predictor's.

use crate::augment::Degradation;
use crate::data::ViewCache;
use crate::error::{NetError, Result};
use crate::infer::Predictor;
use crate::model::PATTERN_COUNT;
use candle_core::Device;
use fabric_data::targets::{CONTINUOUS_TARGET_COUNT, TARGET_COUNT, TARGET_NAMES, TARGET_SPECS};
use fabric_data::Dataset;
use fabric_model::params::MAX_NOISE_LEVEL;
use serde::Serialize;
use std::path::Path;

#[derive(Clone, Debug, Serialize)]
pub struct ParamError {
    pub name: String,
    pub unit: String,
    pub mae: f64,
    pub mean_predictor_mae: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    pub dataset: String,
    pub samples: usize,
    pub degraded: bool,
    pub pattern_accuracy: f64,
    /// confusion[true][predicted], pattern order plain, twill, twill-90, satin, satin-90.
    pub confusion: [[usize; PATTERN_COUNT]; PATTERN_COUNT],
    pub params: Vec<ParamError>,
    pub ms_per_sample: f64,
}

/// A normalised target in natural units (Q in levels).
fn natural(k: usize, t: f32) -> f64 {
    if k < CONTINUOUS_TARGET_COUNT {
        TARGET_SPECS[k]
            .target
            .expect("a target")
            .invert(t.clamp(0.0, 1.0) as f64)
    } else {
        t.clamp(0.0, 1.0) as f64 * MAX_NOISE_LEVEL as f64
    }
}

pub fn evaluate(
    predictor: &Predictor,
    dataset: &Path,
    degrade: Option<(&Degradation, u64)>,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<Evaluation> {
    let ds = Dataset::open(dataset)?;
    if ds.is_empty() {
        return Err(NetError::Invalid(format!(
            "{} holds no finished samples",
            dataset.display()
        )));
    }
    if ds.spec.views.whole.size as usize != predictor.view_size() {
        return Err(NetError::Invalid(format!(
            "the dataset's views are {}², these weights read {}²",
            ds.spec.views.whole.size,
            predictor.view_size()
        )));
    }
    let all: Vec<usize> = (0..ds.len()).collect();
    let total = all.len() as u64;
    let loaded = std::sync::atomic::AtomicU64::new(0);
    let cache = ViewCache::load(&ds, &all, &|n| {
        let d = loaded.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n;
        progress(d / 2, total);
    })?;
    let mean = &predictor.meta.train_target_mean;
    let mut confusion = [[0usize; PATTERN_COUNT]; PATTERN_COUNT];
    let mut abs = [0.0f64; TARGET_COUNT];
    let mut base = [0.0f64; TARGET_COUNT];
    let start = std::time::Instant::now();
    let dev = Device::Cpu;
    let mut done = 0u64;
    for chunk in all.chunks(64) {
        let b = cache.batch(chunk, degrade, &dev)?;
        let preds = predictor.predict_batch(&b.whole, &b.crop)?;
        for ((p, label), truth) in preds.iter().zip(&b.labels).zip(&b.target_rows) {
            let best = (0..PATTERN_COUNT)
                .max_by(|&a, &c| p.probabilities[a].total_cmp(&p.probabilities[c]))
                .unwrap_or(0);
            confusion[*label][best] += 1;
            for k in 0..TARGET_COUNT {
                let t = natural(k, truth[k]);
                abs[k] += (natural(k, p.targets[k]) - t).abs();
                base[k] += (natural(k, mean.get(k).copied().unwrap_or(0.5)) - t).abs();
            }
        }
        done += chunk.len() as u64;
        progress(total / 2 + done / 2, total);
    }
    let n = all.len() as f64;
    let correct: usize = (0..PATTERN_COUNT).map(|k| confusion[k][k]).sum();
    let params = (0..TARGET_COUNT)
        .map(|k| ParamError {
            name: TARGET_NAMES[k].to_string(),
            unit: if k < CONTINUOUS_TARGET_COUNT {
                TARGET_SPECS[k].unit.to_string()
            } else {
                "levels".into()
            },
            mae: abs[k] / n,
            mean_predictor_mae: base[k] / n,
        })
        .collect();
    Ok(Evaluation {
        dataset: dataset.display().to_string(),
        samples: all.len(),
        degraded: degrade.is_some(),
        pattern_accuracy: correct as f64 / n,
        confusion,
        params,
        ms_per_sample: start.elapsed().as_secs_f64() * 1000.0 / n,
    })
}
