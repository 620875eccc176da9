//! Generating a synthetic dataset: reproducible to the bit, restartable, shardable.
//!
//! Sample i of seed S depends only on (S, i, scene, views, sampler): its parameters come from
//! a generator seeded by (S, i), its renders are deterministic for any thread count. Files
//! are written to temporary names and renamed; the manifest record is appended last, so a
//! record always points at complete files. A restart skips every sample with a record whose
//! files exist.

use crate::dataset::{
    finished_records, DatasetSpec, Record, SampleFiles, Shard, View, DATASET_FILE,
};
use crate::error::DataError;
use crate::image_io::{png_bytes, write_bytes_atomic, TEMP_PREFIX};
use fabric_model::{render, FabricParams, PreparedScene};
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One generation run.
#[derive(Clone, Debug)]
pub struct Plan {
    pub dir: PathBuf,
    pub spec: DatasetSpec,
    pub shard: Shard,
    /// Stop after this many new samples (a time-limited batch job); `None` = all.
    pub limit: Option<u64>,
}

/// What a run did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Summary {
    /// Samples of this shard that were already finished.
    pub skipped: u64,
    /// Samples rendered by this run.
    pub rendered: u64,
    /// Samples of this shard still missing after the run (non-zero only with a limit).
    pub remaining: u64,
}

/// The samples of one shard that a run must still produce.
pub struct Work {
    /// Indices to render now (this shard's missing samples, at most `--limit` of them),
    /// produced lazily so that a count of 10⁸ costs no memory.
    count: u64,
    shard: Shard,
    done: std::collections::BTreeSet<u64>,
    /// How many samples this run renders.
    pub take: u64,
    pub skipped: u64,
    pub remaining_after: u64,
    /// The dataset's count when it is larger than the one asked for (a dataset never
    /// shrinks), so that the caller can say so.
    pub kept_count: Option<u64>,
}

impl Work {
    /// The indices this run renders, in increasing order.
    pub fn todo(&self) -> impl Iterator<Item = u64> + Send + '_ {
        let first = self.shard.index.min(self.count);
        (first..self.count)
            .step_by(self.shard.total as usize)
            .filter(|i| !self.done.contains(i))
            .take(self.take as usize)
    }
}

/// Largest dataset: sample files are named with 8-digit indices.
pub const MAX_COUNT: u64 = 100_000_000;

/// Remove the temporary files in `dir` for which `stale(pid, name)` holds.
fn remove_temp_files(dir: &Path, stale: impl Fn(&str, &str) -> bool) {
    let Ok(files) = std::fs::read_dir(dir) else {
        return;
    };
    for f in files.flatten() {
        let file_name = f.file_name().to_string_lossy().into_owned();
        let Some((pid, name)) = file_name
            .strip_prefix(TEMP_PREFIX)
            .and_then(|r| r.split_once('-'))
        else {
            continue;
        };
        if stale(pid, name) {
            let _ = std::fs::remove_file(f.path());
        }
    }
}

/// Whether process `pid` still runs (Linux: /proc; elsewhere assume not, so that a stale
/// file is removed).
fn process_alive(pid: u32) -> bool {
    Path::new("/proc").is_dir() && Path::new(&format!("/proc/{pid}")).exists()
}

/// Render the views and parameters of sample `index` (no file I/O).
pub fn render_sample(
    spec: &DatasetSpec,
    scene: &PreparedScene,
    index: u64,
) -> Result<(FabricParams, Vec<u8>, Vec<u8>), DataError> {
    let seed = spec.sample_seed(index);
    let params = spec.sample_params(index);
    let enc = spec.scene.image.encoding;
    let whole = render(
        &params,
        scene,
        &spec.views.settings(View::Whole, seed),
        None,
    )?;
    let crop = render(&params, scene, &spec.views.settings(View::Crop, seed), None)?;
    Ok((
        params,
        png_bytes(&whole, enc, false)?,
        png_bytes(&crop, enc, false)?,
    ))
}

impl Plan {
    /// Check the arguments, create the folder and `dataset.json` (or check that an existing
    /// one is the same dataset), and find the work left for this shard.
    pub fn prepare(&self) -> Result<Work, DataError> {
        let spec = &self.spec;
        if spec.count == 0 {
            return Err(DataError::Refused("count must be at least 1".into()));
        }
        if spec.count > MAX_COUNT {
            return Err(DataError::Refused(format!(
                "count {} is more than the {MAX_COUNT} samples a dataset can hold",
                spec.count
            )));
        }
        spec.views.validate()?;
        spec.sampler.validate()?;
        spec.views.photo_scene(&spec.scene)?;
        if self.dir.exists() && !self.dir.is_dir() {
            return Err(DataError::file(&self.dir, "exists and is not a folder"));
        }
        std::fs::create_dir_all(&self.dir).map_err(|e| DataError::io("create", &self.dir, e))?;
        let on_disk = DatasetSpec::read(&self.dir)?;
        let write_spec = match &on_disk {
            None => {
                if std::fs::read_dir(&self.dir)
                    .map(|mut d| d.next().is_some())
                    .unwrap_or(false)
                {
                    return Err(DataError::file(
                        &self.dir,
                        format!("is not empty and holds no {DATASET_FILE}: choose a new or empty folder"),
                    ));
                }
                Some(spec.clone())
            }
            Some(old) => {
                if let Some(why) = old.conflict(spec) {
                    return Err(DataError::file(
                        &self.dir,
                        format!("{why}: resume with the same settings, or use another folder"),
                    ));
                }
                // A larger count extends the dataset; a smaller one never shrinks it.
                (spec.count > old.count).then(|| spec.clone())
            }
        };
        if let Some(s) = write_spec {
            let text = serde_json::to_string_pretty(&s).expect("spec serialises") + "\n";
            write_bytes_atomic(&self.dir.join(DATASET_FILE), text.as_bytes())?;
        }
        self.remove_own_temp_files()?;
        self.repair_own_manifest()?;
        let count = on_disk
            .as_ref()
            .map_or(spec.count, |d| d.count.max(spec.count));
        let done: std::collections::BTreeSet<u64> = finished_records(&self.dir)?
            .into_keys()
            .filter(|&i| i < count && self.shard.contains(i))
            .collect();
        let (i, n) = (self.shard.index, self.shard.total);
        let mine = if i < count {
            (count - i).div_ceil(n)
        } else {
            0
        };
        let skipped = done.len() as u64;
        let missing = mine - skipped;
        let take = self.limit.map_or(missing, |l| l.min(missing));
        Ok(Work {
            count,
            shard: self.shard,
            done,
            take,
            skipped,
            remaining_after: missing - take,
            kept_count: (count > spec.count).then_some(count),
        })
    }

    /// Temporary files left by an interrupted run of this shard: never complete, removed.
    /// In the dataset's root (dataset.json's), those of processes that no longer run.
    fn remove_own_temp_files(&self) -> Result<(), DataError> {
        // ".fabricfit-tmp-PID-NAME": the pid, then what was being written.
        remove_temp_files(&self.dir, |pid, _| {
            pid.parse::<u32>()
                .is_ok_and(|p| p != std::process::id() && !process_alive(p))
        });
        let Ok(buckets) = std::fs::read_dir(self.dir.join("samples")) else {
            return Ok(());
        };
        for b in buckets.flatten() {
            // In a bucket NAME starts with the sample's 8-digit index.
            remove_temp_files(&b.path(), |_, name| {
                name.get(..8)
                    .and_then(|n| n.parse::<u64>().ok())
                    .is_some_and(|i| self.shard.contains(i))
            });
        }
        Ok(())
    }

    /// Cut an interrupted last line off this shard's manifest before appending to it.
    fn repair_own_manifest(&self) -> Result<(), DataError> {
        let path = self.dir.join(self.shard.manifest_name());
        let Ok(bytes) = std::fs::read(&path) else {
            return Ok(());
        };
        if bytes.is_empty() || bytes.ends_with(b"\n") {
            return Ok(());
        }
        let keep = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(|e| DataError::io("repair", &path, e))?;
        f.set_len(keep as u64)
            .map_err(|e| DataError::io("repair", &path, e))
    }

    /// Produce the samples in `work`, calling `progress` after each one.
    pub fn run(&self, work: &Work, progress: &(dyn Fn() + Sync)) -> Result<Summary, DataError> {
        let spec = &self.spec;
        let scene = spec.views.photo_scene(&spec.scene)?;
        let manifest_path = self.dir.join(self.shard.manifest_name());
        let manifest = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&manifest_path)
            .map_err(|e| DataError::io("write", &manifest_path, e))?;
        let manifest = Mutex::new(manifest);
        work.todo().par_bridge().try_for_each(|index| {
            let record = self.produce(&scene, index)?;
            let mut line = serde_json::to_string(&record).expect("record serialises");
            line.push('\n');
            // One write per record, after its files are in place.
            manifest
                .lock()
                .expect("manifest lock")
                .write_all(line.as_bytes())
                .map_err(|e| DataError::io("write", &manifest_path, e))?;
            progress();
            Ok::<(), DataError>(())
        })?;
        Ok(Summary {
            skipped: work.skipped,
            rendered: work.take,
            remaining: work.remaining_after,
        })
    }

    fn produce(&self, scene: &PreparedScene, index: u64) -> Result<Record, DataError> {
        let (params, whole, crop) = render_sample(&self.spec, scene, index)?;
        let files = SampleFiles::for_index(index);
        let path = |f: &str| self.dir.join(f);
        let bucket = path(&files.whole);
        let bucket = bucket.parent().expect("sample files live in a bucket");
        std::fs::create_dir_all(bucket).map_err(|e| DataError::io("create", bucket, e))?;
        write_bytes_atomic(&path(&files.whole), &whole)?;
        write_bytes_atomic(&path(&files.crop), &crop)?;
        write_bytes_atomic(
            &path(&files.params),
            (params.to_json_pretty() + "\n").as_bytes(),
        )?;
        Ok(Record {
            index,
            seed: self.spec.sample_seed(index),
            files,
            params,
        })
    }
}

/// Combine the shard manifests of a finished dataset into one sorted `manifest.jsonl`.
/// Returns the number of samples; refuses while samples are missing.
pub fn merge(dir: &Path) -> Result<u64, DataError> {
    let spec = DatasetSpec::read(dir)?
        .ok_or_else(|| DataError::file(dir, format!("holds no {DATASET_FILE}")))?;
    let records = finished_records(dir)?;
    let missing = spec.count - records.range(..spec.count).count() as u64;
    if missing > 0 {
        return Err(DataError::file(
            dir,
            format!(
                "is missing {missing} of {} samples: finish every shard before merging",
                spec.count
            ),
        ));
    }
    let mut text = String::new();
    for r in records.values() {
        text.push_str(&serde_json::to_string(r).expect("record serialises"));
        text.push('\n');
    }
    write_bytes_atomic(&dir.join(Shard::ALL.manifest_name()), text.as_bytes())?;
    for p in crate::dataset::manifest_paths(dir)? {
        if p.file_name().is_some_and(|n| n != "manifest.jsonl") {
            std::fs::remove_file(&p).map_err(|e| DataError::io("remove", &p, e))?;
        }
    }
    Ok(records.len() as u64)
}
