//! `fabricfit generate`: a synthetic dataset from the Table 2 distributions.

use crate::cli::GenerateArgs;
use crate::io;
use crate::ui;
use anyhow::{Context, Result};
use fabric_data::dataset::{ViewSize, DEFAULT_TRAINING_COUNT};
use fabric_data::{merge, DatasetSpec, Plan, SamplerConfig, Shard, ViewSpec};
use std::time::Instant;

pub fn run(args: &GenerateArgs) -> Result<()> {
    if args.merge {
        let n = merge(&args.out_dir)?;
        ui::note(
            args.quiet,
            &format!(
                "merged {n} samples into {}",
                args.out_dir.join("manifest.jsonl").display()
            ),
        );
        return Ok(());
    }
    let count = args.count.unwrap_or(DEFAULT_TRAINING_COUNT);
    if args.count.is_none() {
        ui::note(
            args.quiet,
            &format!("no --count given: {count} samples, the size of the default training set"),
        );
    }
    let scene = io::read_scene(args.scene.as_deref())?;
    let mut sampler = match &args.sampler {
        None => SamplerConfig::default(),
        Some(p) => SamplerConfig::from_json_str(&io::read_text(p, "sampler file")?)
            .with_context(|| p.display().to_string())?,
    };
    if !args.patterns.is_empty() {
        sampler.patterns = args.patterns.clone();
    }
    let views = ViewSpec {
        photo_size: args.photo_size,
        whole: ViewSize {
            size: args.whole_size,
            spp: args.whole_spp,
        },
        crop: ViewSize {
            size: args.crop_size,
            spp: args.crop_spp,
        },
    };
    let plan = Plan {
        dir: args.out_dir.clone(),
        spec: DatasetSpec::new(args.seed, count, scene, views, sampler),
        shard: args.shard.unwrap_or(Shard::ALL),
        limit: args.limit,
    };
    let work = plan.prepare()?;
    if let Some(kept) = work.kept_count {
        ui::note(
            args.quiet,
            &format!(
                "the dataset already holds {kept} samples; --count {count} does not shrink it"
            ),
        );
    }
    let bar = ui::progress(work.take, "generate", args.quiet);
    let start = Instant::now();
    let summary = plan.run(&work, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let mut msg = format!(
        "{} new samples in {secs:.1} s ({:.1} samples/s), {} already finished, in {}",
        summary.rendered,
        summary.rendered as f64 / secs.max(1e-9),
        summary.skipped,
        args.out_dir.display()
    );
    if summary.remaining > 0 {
        msg.push_str(&format!("; {} left (rerun to continue)", summary.remaining));
    }
    ui::note(args.quiet, &msg);
    Ok(())
}
