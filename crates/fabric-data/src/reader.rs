//! Streaming a dataset for training: records in memory (small), images decoded per batch.

use crate::dataset::{finished_records, DatasetSpec, Record, DATASET_FILE};
use crate::error::DataError;
use crate::image_io::{load_linear, ViewTensor};
use crate::rng::Rng;
use crate::targets::{normalise, pattern_label, TARGET_COUNT};
use fabric_model::noise::splitmix64;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// An opened dataset: its description and the records of its finished samples.
pub struct Dataset {
    pub dir: PathBuf,
    pub spec: DatasetSpec,
    /// Sorted by index, one per index; shards are combined here (no merge needed).
    pub records: Vec<Record>,
}

/// One decoded sample.
#[derive(Clone, Debug)]
pub struct Sample {
    pub index: u64,
    pub whole: ViewTensor,
    pub crop: ViewTensor,
    pub target: [f32; TARGET_COUNT],
    pub pattern: usize,
}

/// A batch as flat arrays, ready to become tensors: images B×3×H×W, targets B×T.
#[derive(Clone, Debug)]
pub struct Batch {
    pub indices: Vec<u64>,
    pub whole: Vec<f32>,
    pub crop: Vec<f32>,
    pub targets: Vec<f32>,
    pub patterns: Vec<u32>,
}

/// Positions (into `Dataset::records`) of the training and validation samples.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
}

impl Dataset {
    pub fn open(dir: &Path) -> Result<Self, DataError> {
        let spec = DatasetSpec::read(dir)?
            .ok_or_else(|| DataError::file(dir, format!("is not a dataset (no {DATASET_FILE})")))?;
        let records: Vec<Record> = finished_records(dir)?
            .into_values()
            .filter(|r| r.index < spec.count)
            .collect();
        Ok(Self {
            dir: dir.to_path_buf(),
            spec,
            records,
        })
    }

    pub fn len(&self) -> usize {
        self.records.len()
    }
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// Deterministic split: a sample is in validation when a hash of its index falls below
    /// `validation_fraction`, so the split does not depend on order, shards or dataset size.
    pub fn split(&self, validation_fraction: f64) -> Split {
        let mut s = Split {
            train: Vec::new(),
            validation: Vec::new(),
        };
        for (k, r) in self.records.iter().enumerate() {
            let u =
                (splitmix64(r.index ^ 0x7a11_da7e_5eed_0001) >> 11) as f64 / (1u64 << 53) as f64;
            if u < validation_fraction {
                s.validation.push(k);
            } else {
                s.train.push(k);
            }
        }
        s
    }

    /// Decode sample at position `k`.
    pub fn load(&self, k: usize) -> Result<Sample, DataError> {
        let r = &self.records[k];
        let enc = self.spec.scene.image.encoding;
        Ok(Sample {
            index: r.index,
            whole: load_linear(&self.dir.join(&r.files.whole), enc)?,
            crop: load_linear(&self.dir.join(&r.files.crop), enc)?,
            target: normalise(&r.params),
            pattern: pattern_label(&r.params).ok_or_else(|| {
                DataError::Refused(format!(
                    "sample {} has a custom draft, not a class",
                    r.index
                ))
            })?,
        })
    }

    /// Batches over `positions`, shuffled by `shuffle_seed` (e.g. the epoch) when given.
    /// Images are decoded (in parallel) only when a batch is taken.
    pub fn batches<'a>(
        &'a self,
        positions: &[usize],
        batch_size: usize,
        shuffle_seed: Option<u64>,
    ) -> impl Iterator<Item = Result<Batch, DataError>> + 'a {
        let mut order = positions.to_vec();
        if let Some(seed) = shuffle_seed {
            let mut rng = Rng::new(seed);
            for i in (1..order.len()).rev() {
                order.swap(i, rng.below(i + 1));
            }
        }
        let chunks: Vec<Vec<usize>> = order
            .chunks(batch_size.max(1))
            .map(|c| c.to_vec())
            .collect();
        chunks.into_iter().map(move |chunk| {
            let samples: Vec<Sample> = chunk
                .par_iter()
                .map(|&k| self.load(k))
                .collect::<Result<_, _>>()?;
            let mut b = Batch {
                indices: Vec::with_capacity(samples.len()),
                whole: Vec::new(),
                crop: Vec::new(),
                targets: Vec::with_capacity(samples.len() * TARGET_COUNT),
                patterns: Vec::with_capacity(samples.len()),
            };
            for s in samples {
                b.indices.push(s.index);
                b.whole.extend_from_slice(&s.whole.data);
                b.crop.extend_from_slice(&s.crop.data);
                b.targets.extend_from_slice(&s.target);
                b.patterns.push(s.pattern as u32);
            }
            Ok(b)
        })
    }
}
