//! The training loop: short and explicit, as candle's examples are. Resumable at any step:
//! the state file holds the last weights, the optimiser's moments and the position in the
//! epoch, and the shuffle of epoch e is a pure function of (seed, e).

use crate::augment::Degradation;
use crate::checkpoint::{
    fill_varmap, load_tensors, meta_path, save_json, save_tensors, varmap_tensors, DatasetInfo,
    EpochRecord, WeightsMeta, WEIGHTS_FORMAT, WEIGHTS_VERSION,
};
use crate::data::{TensorBatch, ViewCache};
use crate::error::{NetError, Result};
use crate::model::{FabricNet, NetConfig};
use crate::optim::{AdamW, AdamWConfig};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use fabric_data::rng::Rng;
use fabric_data::targets::TARGET_COUNT;
use fabric_data::Dataset;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Weight of the regression term against the pattern cross-entropy (targets lie in [0, 1],
/// so their MSE is ≈ 0.08 for a mean predictor while the cross-entropy starts at ln 5).
pub const REGRESSION_WEIGHT: f64 = 10.0;
/// Steps between two state saves inside an epoch.
const STATE_EVERY: usize = 50;
/// Linear warm-up steps of the learning rate (then cosine decay to 5 % at the end).
const WARMUP_STEPS: usize = 100;

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub dataset: PathBuf,
    pub output: PathBuf,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub val_split: f64,
    pub seed: u64,
    pub resume: bool,
    pub augment: bool,
    pub config: NetConfig,
    pub command_line: String,
    pub code_version: String,
    /// Stop (with the state saved, as an interruption would leave it) after this many steps
    /// of this run; `None`: run to the end.
    pub stop_after_steps: Option<usize>,
    /// Train on only the first N samples of the training split (quick comparisons).
    pub max_train: Option<usize>,
    /// Start from these weights (same architecture) instead of a random initialisation:
    /// a network for another capture fine-tuned from the default one.
    pub init: Option<PathBuf>,
}

/// Progress of one step, for a progress bar.
pub struct StepInfo {
    pub epoch: usize,
    pub epochs: usize,
    pub step: usize,
    pub steps: usize,
    pub loss: f64,
    pub samples_per_s: f64,
    pub seconds_left: f64,
}

pub trait Observer: Sync {
    fn loading(&self, _done: u64, _total: u64) {}
    fn step(&self, _info: &StepInfo) {}
    fn epoch(&self, _record: &EpochRecord) {}
    fn resumed(&self, _epoch: usize, _step: usize) {}
}

/// What must match for a state file to be resumed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunKey {
    dataset: String,
    samples: usize,
    dataset_seed: u64,
    batch: usize,
    lr: f64,
    val_split: f64,
    seed: u64,
    augment: bool,
    config: NetConfig,
    max_train: Option<usize>,
    #[serde(default)]
    init: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct TrainState {
    key: RunKey,
    epoch: usize,
    step: usize,
    adam_step: u64,
    history: Vec<EpochRecord>,
    best_epoch: usize,
    best_val_loss: f64,
    best_val_accuracy: f64,
    /// Running sums of the current epoch's training loss.
    epoch_loss_sum: f64,
    epoch_loss_count: usize,
}

pub fn state_paths(output: &Path) -> (PathBuf, PathBuf) {
    (
        output.with_extension("state.safetensors"),
        output.with_extension("state.json"),
    )
}

/// Loss of a batch: cross-entropy of the pattern plus weighted MSE of the targets.
pub fn batch_loss(net: &FabricNet, b: &TensorBatch) -> candle_core::Result<(Tensor, Tensor)> {
    let out = net.forward(&b.whole, &b.crop)?;
    let ce = candle_nn::loss::cross_entropy(&out.logits, &b.patterns)?;
    let mse = (&out.targets - &b.targets)?.sqr()?.mean_all()?;
    Ok(((ce + (mse * REGRESSION_WEIGHT)?)?, out.logits))
}

fn lr_at(base: f64, step: usize, total: usize) -> f64 {
    if step < WARMUP_STEPS {
        return base * (step + 1) as f64 / WARMUP_STEPS as f64;
    }
    let t = (step - WARMUP_STEPS) as f64 / (total.saturating_sub(WARMUP_STEPS)).max(1) as f64;
    base * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos()))
}

/// Validation loss and pattern accuracy on clean views.
fn validate(
    net: &FabricNet,
    cache: &ViewCache,
    positions: &[usize],
    batch: usize,
    dev: &Device,
) -> Result<(f64, f64)> {
    let (mut loss, mut correct, mut n) = (0.0, 0usize, 0usize);
    for chunk in positions.chunks(batch) {
        let b = cache.batch(chunk, None, dev)?;
        let (l, logits) = batch_loss(net, &b)?;
        loss += l.to_scalar::<f32>()? as f64 * chunk.len() as f64;
        let pred: Vec<u32> = logits.argmax(1)?.to_vec1()?;
        correct += pred
            .iter()
            .zip(&b.labels)
            .filter(|(p, l)| **p as usize == **l)
            .count();
        n += chunk.len();
    }
    Ok((loss / n.max(1) as f64, correct as f64 / n.max(1) as f64))
}

pub fn train(opts: &TrainOptions, obs: &dyn Observer) -> Result<WeightsMeta> {
    if opts.epochs == 0 || opts.batch == 0 {
        return Err(NetError::Invalid(
            "epochs and batch must be at least 1".into(),
        ));
    }
    if !(opts.val_split > 0.0 && opts.val_split < 1.0) {
        return Err(NetError::Invalid(format!(
            "validation split {} is not in (0, 1)",
            opts.val_split
        )));
    }
    let ds = Dataset::open(&opts.dataset)?;
    if ds.is_empty() {
        return Err(NetError::Invalid(format!(
            "{} holds no finished samples: generate some first",
            opts.dataset.display()
        )));
    }
    let mut split = ds.split(opts.val_split);
    if let Some(n) = opts.max_train {
        split.train.truncate(n);
    }
    if split.train.is_empty() || split.validation.is_empty() {
        return Err(NetError::Invalid(format!(
            "{} samples cannot be split into training and validation at {}: generate more",
            ds.len(),
            opts.val_split
        )));
    }
    if ds.spec.views.whole.size as usize != opts.config.view_size {
        return Err(NetError::Invalid(format!(
            "the dataset's views are {}², this FabricNet reads {}²",
            ds.spec.views.whole.size, opts.config.view_size
        )));
    }
    let total_load = (split.train.len() + split.validation.len()) as u64;
    let loaded = std::sync::atomic::AtomicU64::new(0);
    let tick = |n: u64| {
        let d = loaded.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n;
        obs.loading(d, total_load);
    };
    let mut all = split.train.clone();
    all.extend_from_slice(&split.validation);
    let cache = ViewCache::load(&ds, &all, &tick)?;
    let train_pos: Vec<usize> = (0..split.train.len()).collect();
    let val_pos: Vec<usize> = (split.train.len()..all.len()).collect();
    let mut mean = [0.0f64; TARGET_COUNT];
    for &k in &train_pos {
        for (m, t) in mean.iter_mut().zip(cache.samples[k].target) {
            *m += t as f64 / train_pos.len() as f64;
        }
    }

    let dev = Device::Cpu;
    let vm = VarMap::new();
    let net = FabricNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &opts.config)?;
    // Initialise deterministically from the run seed.
    {
        let data = vm.data().lock().expect("varmap lock");
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        let mut rng = Rng::new(opts.seed ^ 0x1417_fab0);
        for name in names {
            let v = &data[name];
            if name.ends_with(".bias") {
                v.set(&v.as_tensor().zeros_like()?)?;
            } else if name.ends_with("weight") {
                // Linear layers store (out, in); convolutions (k·k·in, out).
                let fan_in = if name.starts_with("head.") {
                    v.dims()[1]
                } else {
                    v.dims()[0]
                } as f64;
                let bound = (6.0 / fan_in).sqrt();
                let vals: Vec<f32> = (0..v.elem_count())
                    .map(|_| ((rng.uniform() * 2.0 - 1.0) * bound) as f32)
                    .collect();
                v.set(&Tensor::from_vec(vals, v.dims(), &dev)?)?;
            }
        }
    }
    if let Some(init) = &opts.init {
        fill_varmap(&vm, &load_tensors(init)?, init)?;
    }
    let mut opt = AdamW::new(
        vm.data().lock().expect("varmap lock").clone(),
        AdamWConfig {
            lr: opts.lr,
            ..Default::default()
        },
    )?;
    let key = RunKey {
        dataset: opts.dataset.display().to_string(),
        samples: ds.len(),
        dataset_seed: ds.spec.seed,
        batch: opts.batch,
        lr: opts.lr,
        val_split: opts.val_split,
        seed: opts.seed,
        augment: opts.augment,
        config: opts.config.clone(),
        max_train: opts.max_train,
        init: opts.init.as_ref().map(|p| p.display().to_string()),
    };
    let (state_w, state_j) = state_paths(&opts.output);
    let mut state = TrainState {
        key: key.clone(),
        epoch: 0,
        step: 0,
        adam_step: 0,
        history: Vec::new(),
        best_epoch: 0,
        best_val_loss: f64::INFINITY,
        best_val_accuracy: 0.0,
        epoch_loss_sum: 0.0,
        epoch_loss_count: 0,
    };
    if opts.resume {
        let text = std::fs::read_to_string(&state_j).map_err(|_| {
            NetError::weights(
                &opts.output,
                "nothing to resume: no training state beside it",
            )
        })?;
        let saved: TrainState = serde_json::from_str(&text)
            .map_err(|e| NetError::weights(&state_j, format!("not a training state file: {e}")))?;
        if saved.key != key {
            return Err(NetError::weights(
                &state_j,
                "was made by a run with other settings (dataset, batch, lr, split, seed, augmentation or architecture): resume with the same ones",
            ));
        }
        let tensors = load_tensors(&state_w)?;
        fill_varmap(&vm, &tensors, &state_w)?;
        if !opt.load_state(&tensors, saved.adam_step) {
            return Err(NetError::weights(
                &state_w,
                "the optimiser state is missing or of another architecture",
            ));
        }
        state = saved;
        obs.resumed(state.epoch, state.step);
    }

    let degrade = Degradation::default();
    let steps_per_epoch = train_pos.len().div_ceil(opts.batch);
    let total_steps = steps_per_epoch * opts.epochs;
    let save_state = |state: &TrainState, opt: &AdamW| -> Result<()> {
        let mut t = varmap_tensors(&vm);
        t.extend(opt.state());
        save_tensors(&state_w, &t)?;
        save_json(&state_j, state)
    };
    let run_start = Instant::now();
    let mut samples_done = 0usize;
    let mut steps_this_run = 0usize;
    while state.epoch < opts.epochs {
        let epoch_start = Instant::now();
        let mut order = train_pos.clone();
        let mut rng = Rng::new(opts.seed ^ fabric_model::noise::splitmix64(state.epoch as u64 + 1));
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let chunks: Vec<&[usize]> = order.chunks(opts.batch).collect();
        let mut epoch_samples = 0usize;
        while state.step < chunks.len() {
            let chunk = chunks[state.step];
            let global = state.epoch * steps_per_epoch + state.step;
            opt.set_lr(lr_at(opts.lr, global, total_steps));
            let aug_seed = opts.seed ^ fabric_model::noise::splitmix64((global as u64) << 1 | 1);
            let b = cache.batch(chunk, opts.augment.then_some((&degrade, aug_seed)), &dev)?;
            let (loss, _) = batch_loss(&net, &b)?;
            let l = loss.to_scalar::<f32>()? as f64;
            if !l.is_finite() {
                return Err(NetError::Invalid(format!(
                    "the training loss became {l} at epoch {} step {}: lower --lr",
                    state.epoch + 1,
                    state.step + 1
                )));
            }
            opt.backward_step(&loss)?;
            state.step += 1;
            state.adam_step = opt.step;
            state.epoch_loss_sum += l * chunk.len() as f64;
            state.epoch_loss_count += chunk.len();
            samples_done += chunk.len();
            epoch_samples += chunk.len();
            let rate = samples_done as f64 / run_start.elapsed().as_secs_f64().max(1e-9);
            let left = (total_steps - global - 1) as f64 * opts.batch as f64 / rate.max(1e-9);
            obs.step(&StepInfo {
                epoch: state.epoch + 1,
                epochs: opts.epochs,
                step: state.step,
                steps: chunks.len(),
                loss: state.epoch_loss_sum / state.epoch_loss_count.max(1) as f64,
                samples_per_s: rate,
                seconds_left: left,
            });
            steps_this_run += 1;
            if opts.stop_after_steps == Some(steps_this_run) {
                save_state(&state, &opt)?;
                return Err(NetError::Stopped {
                    epoch: state.epoch + 1,
                    step: state.step,
                });
            }
            if state.step.is_multiple_of(STATE_EVERY) {
                save_state(&state, &opt)?;
            }
        }
        let (val_loss, val_accuracy) = validate(&net, &cache, &val_pos, opts.batch.max(32), &dev)?;
        let secs = epoch_start.elapsed().as_secs_f64();
        let record = EpochRecord {
            epoch: state.epoch + 1,
            train_loss: state.epoch_loss_sum / state.epoch_loss_count.max(1) as f64,
            val_loss,
            val_accuracy,
            samples_per_s: epoch_samples as f64 / secs.max(1e-9),
            seconds: secs,
        };
        obs.epoch(&record);
        state.history.push(record);
        let improved = val_loss < state.best_val_loss;
        if improved {
            state.best_val_loss = val_loss;
            state.best_val_accuracy = val_accuracy;
            state.best_epoch = state.epoch + 1;
        }
        let meta = WeightsMeta {
            format: WEIGHTS_FORMAT.into(),
            version: WEIGHTS_VERSION,
            config: opts.config.clone(),
            dataset: DatasetInfo {
                path: opts.dataset.display().to_string(),
                samples: ds.len(),
                seed: ds.spec.seed,
                scene: ds.spec.scene.clone(),
                views: ds.spec.views,
            },
            epochs: opts.epochs,
            batch: opts.batch,
            lr: opts.lr,
            val_split: opts.val_split,
            seed: opts.seed,
            augment: opts.augment,
            train_target_mean: mean.iter().map(|&m| m as f32).collect(),
            history: state.history.clone(),
            best_epoch: state.best_epoch,
            best_val_loss: state.best_val_loss,
            best_val_accuracy: state.best_val_accuracy,
            command_line: opts.command_line.clone(),
            code_version: opts.code_version.clone(),
        };
        if improved {
            save_tensors(&opts.output, &varmap_tensors(&vm))?;
        }
        if opts.output.exists() {
            save_json(&meta_path(&opts.output), &meta)?;
        }
        state.epoch += 1;
        state.step = 0;
        state.epoch_loss_sum = 0.0;
        state.epoch_loss_count = 0;
        save_state(&state, &opt)?;
        if state.epoch == opts.epochs {
            return Ok(meta);
        }
    }
    // Resumed a run that had already finished: report what is on disk.
    crate::checkpoint::load_meta(&opts.output)
}
