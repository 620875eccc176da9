//! Reader throughput: one epoch over a dataset's training split, decoding every view.
//!
//!     cargo run --release -p fabric-data --example read_dataset -- DATASET_DIR [BATCH]

use fabric_data::Dataset;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .ok_or("usage: read_dataset DATASET_DIR [BATCH]")?;
    let batch: usize = args
        .next()
        .map_or(Ok(64), |b| b.parse().map_err(|_| "BATCH must be a number"))?;
    let t0 = Instant::now();
    let ds = Dataset::open(std::path::Path::new(&dir))?;
    let split = ds.split(0.1);
    let opened = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut n = 0usize;
    let mut mean = 0.0f64;
    for b in ds.batches(&split.train, batch, Some(0)) {
        let b = b?;
        n += b.indices.len();
        mean += b.whole.iter().map(|&v| v as f64).sum::<f64>() / b.whole.len() as f64
            * b.indices.len() as f64;
    }
    let secs = t1.elapsed().as_secs_f64();
    println!(
        "{} records ({} train, {} validation) opened in {opened:.2} s; one epoch of {n} samples decoded in {secs:.1} s ({:.0} samples/s, batch {batch}); mean linear value {:.4}",
        ds.len(),
        split.train.len(),
        split.validation.len(),
        n as f64 / secs,
        mean / n as f64
    );
    Ok(())
}
