//! `fabricfit train`: train FabricNet on a generated dataset, or score weights on one.

use crate::cli::TrainArgs;
use crate::plot;
use crate::ui;
use anyhow::{bail, Context, Result};
use fabric_net::augment::Degradation;
use fabric_net::checkpoint::EpochRecord;
use fabric_net::train::{train, Observer, StepInfo, TrainOptions};
use fabric_net::{NetConfig, Predictor};
use std::path::Path;
use std::sync::Mutex;

/// The default weights (assets/fabricnet/default.*), built into the binary so that an
/// installed `fabricfit` finds them from any folder.
const BUNDLED_WEIGHTS: &[u8] = include_bytes!("../../assets/fabricnet/default.safetensors");
const BUNDLED_META: &str = include_str!("../../assets/fabricnet/default.json");

/// The flat capture's weights (assets/fabricnet/flat.*, `scripts/train-flat.sh`).
const BUNDLED_FLAT_WEIGHTS: &[u8] = include_bytes!("../../assets/fabricnet/flat.safetensors");
const BUNDLED_FLAT_META: &str = include_str!("../../assets/fabricnet/flat.json");

pub fn bundled_weights() -> Result<Predictor> {
    Predictor::from_bytes(
        BUNDLED_WEIGHTS,
        BUNDLED_META,
        Path::new("the bundled FabricNet weights"),
    )
    .context("the bundled FabricNet weights")
}

/// The bundled weights for a capture: the flat network for a flat one (`--flat`, or a
/// scene whose sample is a plane), the default (cylinder) one otherwise.
pub fn bundled_weights_for(flat: bool) -> Result<Predictor> {
    if !flat {
        return bundled_weights();
    }
    Predictor::from_bytes(
        BUNDLED_FLAT_WEIGHTS,
        BUNDLED_FLAT_META,
        Path::new("the bundled flat-capture FabricNet weights"),
    )
    .context("the bundled flat-capture FabricNet weights")
}

struct Progress {
    quiet: bool,
    bar: Mutex<Option<ui::Progress>>,
    epoch_seen: Mutex<usize>,
}

impl Observer for Progress {
    fn loading(&self, done: u64, total: u64) {
        let mut b = self.bar.lock().unwrap();
        if b.is_none() {
            *b = Some(ui::progress(total, "load", self.quiet));
        }
        if let Some(bar) = b.as_ref() {
            bar.inc(1);
            if done == total {
                bar.finish_and_clear();
            }
        }
    }
    fn resumed(&self, epoch: usize, step: usize) {
        ui::note(
            self.quiet,
            &format!("resuming at epoch {} step {step}", epoch + 1),
        );
    }
    fn step(&self, s: &StepInfo) {
        let mut seen = self.epoch_seen.lock().unwrap();
        let mut b = self.bar.lock().unwrap();
        if *seen != s.epoch {
            if let Some(bar) = b.take() {
                bar.finish_and_clear();
            }
            let bar = ui::progress(
                s.steps as u64,
                &format!("epoch {}/{}", s.epoch, s.epochs),
                self.quiet,
            );
            bar.inc((s.step - 1) as u64);
            *b = Some(bar);
            *seen = s.epoch;
        }
        if let Some(bar) = b.as_ref() {
            bar.set_detail(format!(
                "loss {:.4}, {:.1} samples/s, {:.0} min left",
                s.loss,
                s.samples_per_s,
                s.seconds_left / 60.0
            ));
            bar.inc(1);
        }
    }
    fn epoch(&self, r: &EpochRecord) {
        if let Some(bar) = self.bar.lock().unwrap().take() {
            bar.finish_and_clear();
        }
        ui::note(
            self.quiet,
            &format!(
                "epoch {}: train loss {:.4}, validation loss {:.4}, pattern accuracy {:.1}%, {:.1} samples/s",
                r.epoch,
                r.train_loss,
                r.val_loss,
                100.0 * r.val_accuracy,
                r.samples_per_s
            ),
        );
    }
}

fn loss_png(history: &[EpochRecord], path: &Path) -> Result<()> {
    let train: Vec<(f64, f64)> = history
        .iter()
        .map(|r| (r.epoch as f64, r.train_loss))
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .map(|r| (r.epoch as f64, r.val_loss))
        .collect();
    let img = plot::curves(
        &[
            (image::Rgb([40, 90, 220]), train),
            (image::Rgb([230, 120, 20]), val),
        ],
        640,
        400,
    );
    crate::io::write_rgb_png(&img, path)
}

pub fn run(args: &TrainArgs) -> Result<()> {
    if let Some(ds) = &args.evaluate {
        return evaluate(args, ds);
    }
    let dataset = args.dataset.clone().expect("clap requires a dataset");
    let output = args.output.clone().expect("clap requires -o");
    if output.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        bail!("output {} must end in .safetensors", output.display());
    }
    crate::io::check_output_dir(&output)?;
    let opts = TrainOptions {
        dataset,
        output: output.clone(),
        epochs: args.epochs,
        batch: args.batch as usize,
        lr: args.lr,
        val_split: args.val_split,
        seed: args.seed,
        resume: args.resume,
        augment: !args.no_augment,
        config: NetConfig::default(),
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
        code_version: crate::code_version(),
        stop_after_steps: None,
        max_train: args.max_train,
        init: args.init.clone(),
    };
    let obs = Progress {
        quiet: args.quiet,
        bar: Mutex::new(None),
        epoch_seen: Mutex::new(0),
    };
    let meta = train(&opts, &obs)?;
    let curves = output.with_extension("loss.png");
    loss_png(&meta.history, &curves)?;
    ui::note(
        args.quiet,
        &format!(
            "best epoch {} (validation loss {:.4}, pattern accuracy {:.1}%) in {}; loss curves in {}",
            meta.best_epoch,
            meta.best_val_loss,
            100.0 * meta.best_val_accuracy,
            output.display(),
            curves.display()
        ),
    );
    Ok(())
}

fn evaluate(args: &TrainArgs, dataset: &Path) -> Result<()> {
    let predictor = match &args.weights {
        Some(w) => Predictor::load(w).context("cannot load FabricNet weights")?,
        None => bundled_weights()?,
    };
    let bar = Mutex::new(None::<ui::Progress>);
    let degrade = Degradation::default();
    let eval = fabric_net::evaluate::evaluate(
        &predictor,
        dataset,
        args.degraded.then_some((&degrade, 0x5eed_e7a1)),
        &|done, total| {
            let mut b = bar.lock().unwrap();
            let p = b.get_or_insert_with(|| ui::progress(total, "evaluate", args.quiet));
            p.set_position(done);
        },
    )?;
    if let Some(b) = bar.lock().unwrap().take() {
        b.finish_and_clear();
    }
    if let Some(p) = &args.confusion_png {
        crate::io::write_rgb_png(&plot::confusion(&eval.confusion, 48), p)?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&eval).expect("evaluation serialises")
        );
        return Ok(());
    }
    let names = ["plain", "twill", "twill-90", "satin", "satin-90"];
    println!(
        "{} samples ({}), pattern accuracy {:.2}%, {:.2} ms per sample",
        eval.samples,
        if eval.degraded {
            "degraded views"
        } else {
            "clean views"
        },
        100.0 * eval.pattern_accuracy,
        eval.ms_per_sample
    );
    println!(
        "confusion (rows: true, columns: predicted): {}",
        names.join(", ")
    );
    for (name, row) in names.iter().zip(eval.confusion.iter()) {
        println!("  {name:>9} {row:?}");
    }
    println!(
        "{:<24} {:>12} {:>12}  unit",
        "parameter", "MAE", "mean pred."
    );
    for p in &eval.params {
        println!(
            "{:<24} {:>12.4} {:>12.4}  {}",
            p.name, p.mae, p.mean_predictor_mae, p.unit
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    /// The weights are in the binary: an installed `fabricfit` needs no checkout.
    #[test]
    fn bundled_weights_load() {
        let p = super::bundled_weights().unwrap();
        assert_eq!(p.view_size(), p.meta.config.view_size);
        assert!(p.meta.dataset.scene.camera.width > 0);
        let f = super::bundled_weights_for(true).unwrap();
        assert!(matches!(
            f.meta.dataset.scene.surface,
            fabric_model::scene::Surface::Plane { .. }
        ));
    }
}
