//! The on-disk dataset: its description (`dataset.json`), per-sample records (JSON Lines
//! manifests), file naming, and the views every sample carries.
//!
//! ```text
//! OUT_DIR/dataset.json                      seed, count, scene, views, sampler
//! OUT_DIR/manifest.jsonl                    one record per finished sample (unsharded runs, or merged)
//! OUT_DIR/manifest-shard-I-of-N.jsonl       the same, per shard
//! OUT_DIR/samples/00000/00000042_whole.png  the whole photo at the working size
//! OUT_DIR/samples/00000/00000042_crop.png   a centre crop at full photo resolution
//! OUT_DIR/samples/00000/00000042.json       the sample's params.json
//! ```

use crate::error::DataError;
use crate::error::ViewOption;
use crate::sampler::SamplerConfig;
use fabric_model::limits::MAX_IMAGE_SIDE;

/// Largest samples per pixel of a view.
pub const MAX_VIEW_SPP: u32 = 4096;
use fabric_model::{FabricParams, PreparedScene, RenderSettings, Scene, Window};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const DATASET_FORMAT: &str = "fabricfit-dataset";
pub const DATASET_VERSION: u32 = 1;
pub const DATASET_FILE: &str = "dataset.json";

/// Size and sampling of one view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSize {
    /// Output side in pixels (views are square).
    pub size: u32,
    /// Samples per pixel.
    pub spp: u32,
}

/// The views of a sample, defined on a square "photo" of `photo_size` pixels that the scene
/// camera sees: `whole` is the entire photo downsampled to `whole.size`, `crop` is the
/// centre `crop.size` pixels at full photo resolution (one output pixel per photo pixel).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    pub photo_size: u32,
    pub whole: ViewSize,
    pub crop: ViewSize,
}

/// The default views (docs/data.md): a 12 MP phone photo's centre square (3024 px) maps to
/// a 3072 px photo; the whole view is 128² at 16 spp, the crop its centre 128² at full
/// resolution and 4 spp.
pub const DEFAULT_PHOTO_SIZE: u32 = 3072;
pub const DEFAULT_WHOLE: ViewSize = ViewSize { size: 128, spp: 16 };
pub const DEFAULT_CROP: ViewSize = ViewSize { size: 128, spp: 4 };
/// Samples in the default training set (`scripts/train-default.sh`), and the count
/// `fabricfit generate` uses when none is given.
pub const DEFAULT_TRAINING_COUNT: u64 = 20_000;

impl Default for ViewSpec {
    fn default() -> Self {
        Self {
            photo_size: DEFAULT_PHOTO_SIZE,
            whole: DEFAULT_WHOLE,
            crop: DEFAULT_CROP,
        }
    }
}

/// Which view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    Whole,
    Crop,
}

impl ViewSpec {
    pub fn validate(&self) -> Result<(), DataError> {
        if !(16..=MAX_IMAGE_SIDE).contains(&self.photo_size) {
            return Err(DataError::View {
                option: ViewOption::PhotoSize,
                message: format!("{} is out of range [16, {MAX_IMAGE_SIDE}]", self.photo_size),
            });
        }
        let views = [
            (self.whole, ViewOption::WholeSize, ViewOption::WholeSpp),
            (self.crop, ViewOption::CropSize, ViewOption::CropSpp),
        ];
        for (v, size, spp) in views {
            if v.size == 0 || v.size > self.photo_size {
                return Err(DataError::View {
                    option: size,
                    message: format!(
                        "{} is out of range [1, photo size = {}]",
                        v.size, self.photo_size
                    ),
                });
            }
            if v.spp == 0 || v.spp > MAX_VIEW_SPP {
                return Err(DataError::View {
                    option: spp,
                    message: format!("{} is out of range [1, {MAX_VIEW_SPP}]", v.spp),
                });
            }
        }
        Ok(())
    }

    /// The scene with its camera set to the photo resolution (square).
    pub fn photo_scene(&self, scene: &Scene) -> Result<PreparedScene, DataError> {
        let mut s = scene.clone();
        s.camera.width = self.photo_size;
        s.camera.height = self.photo_size;
        Ok(s.prepare()?)
    }

    /// Render settings of a view, for a per-sample render seed.
    pub fn settings(&self, view: View, render_seed: u64) -> RenderSettings {
        let p = self.photo_size as f64;
        match view {
            View::Whole => RenderSettings {
                window: Window {
                    x0: 0.0,
                    y0: 0.0,
                    x1: p,
                    y1: p,
                },
                width: self.whole.size,
                height: self.whole.size,
                spp: self.whole.spp,
                seed: render_seed,
                clamp: None,
            },
            View::Crop => {
                let h = self.crop.size as f64 * 0.5;
                RenderSettings {
                    window: Window {
                        x0: p * 0.5 - h,
                        y0: p * 0.5 - h,
                        x1: p * 0.5 + h,
                        y1: p * 0.5 + h,
                    },
                    width: self.crop.size,
                    height: self.crop.size,
                    spp: self.crop.spp,
                    seed: render_seed ^ 0x00c0_ffee,
                    clamp: None,
                }
            }
        }
    }
}

/// `dataset.json`: everything that determines the samples' bytes, plus the count.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    pub format: String,
    pub version: u32,
    pub seed: u64,
    /// Samples 0..count make up the dataset.
    pub count: u64,
    pub scene: Scene,
    pub views: ViewSpec,
    pub sampler: SamplerConfig,
}

impl DatasetSpec {
    pub fn new(
        seed: u64,
        count: u64,
        scene: Scene,
        views: ViewSpec,
        sampler: SamplerConfig,
    ) -> Self {
        Self {
            format: DATASET_FORMAT.into(),
            version: DATASET_VERSION,
            seed,
            count,
            scene,
            views,
            sampler,
        }
    }

    pub fn read(dir: &Path) -> Result<Option<Self>, DataError> {
        let path = dir.join(DATASET_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(DataError::io("read", &path, e)),
        };
        let spec: DatasetSpec = fabric_model::json::parse(&text, "a dataset description", &[])
            .map_err(|e| {
                DataError::file(&path, format!("not a fabricfit dataset description: {e}"))
            })?;
        if spec.format != DATASET_FORMAT || spec.version != DATASET_VERSION {
            return Err(DataError::file(
                &path,
                format!(
                    "format {} version {} is not supported",
                    spec.format, spec.version
                ),
            ));
        }
        Ok(Some(spec))
    }

    /// Why `self` (on disk) cannot be continued by a run asking for `other`, if it cannot.
    pub fn conflict(&self, other: &DatasetSpec) -> Option<String> {
        if self.seed != other.seed {
            return Some(format!(
                "was generated with seed {}, not {}",
                self.seed, other.seed
            ));
        }
        if self.scene != other.scene {
            return Some("was generated with another scene".into());
        }
        if self.views != other.views {
            return Some("was generated with other view sizes".into());
        }
        if self.sampler != other.sampler {
            return Some("was generated with another sampler configuration".into());
        }
        None
    }

    /// The per-sample seed (parameters and render noise) of sample `index`.
    pub fn sample_seed(&self, index: u64) -> u64 {
        fabric_model::noise::splitmix64(self.seed ^ fabric_model::noise::splitmix64(index))
    }

    /// The parameters of sample `index`: the one path generation and its tests share.
    pub fn sample_params(&self, index: u64) -> FabricParams {
        self.sampler
            .sample(&mut crate::rng::Rng::new(self.sample_seed(index)))
    }
}

/// File names of one sample, relative to the dataset folder.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleFiles {
    pub whole: String,
    pub crop: String,
    pub params: String,
}

impl SampleFiles {
    pub fn for_index(index: u64) -> Self {
        let dir = format!("samples/{:05}", index / 1000);
        Self {
            whole: format!("{dir}/{index:08}_whole.png"),
            crop: format!("{dir}/{index:08}_crop.png"),
            params: format!("{dir}/{index:08}.json"),
        }
    }
    pub fn all(&self) -> [&str; 3] {
        [&self.whole, &self.crop, &self.params]
    }
}

/// One manifest line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Record {
    pub index: u64,
    pub seed: u64,
    pub files: SampleFiles,
    pub params: FabricParams,
}

/// Shard `index` of `total`: samples i with i mod total = index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub total: u64,
}

impl Shard {
    pub const ALL: Shard = Shard { index: 0, total: 1 };

    /// Parse "I/N" (0 ≤ I < N).
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("shard \"{s}\" is not I/N with 0 <= I < N (for example 0/4)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let i: u64 = i.trim().parse().map_err(|_| bad())?;
        let n: u64 = n.trim().parse().map_err(|_| bad())?;
        if n == 0 || i >= n {
            return Err(bad());
        }
        Ok(Self { index: i, total: n })
    }

    pub fn contains(&self, i: u64) -> bool {
        i % self.total == self.index
    }

    pub fn manifest_name(&self) -> String {
        if self.total == 1 {
            "manifest.jsonl".into()
        } else {
            format!("manifest-shard-{}-of-{}.jsonl", self.index, self.total)
        }
    }
}

/// All manifest files in a dataset folder.
pub fn manifest_paths(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io("read", dir, e))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            n.starts_with("manifest") && n.ends_with(".jsonl")
        })
        .collect();
    v.sort();
    Ok(v)
}

/// The records of one manifest. A last line without its newline is an interrupted write and
/// is ignored (its sample is redone); any other bad line is an error.
pub fn read_manifest(path: &Path) -> Result<Vec<Record>, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io("read", path, e))?;
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| {
            serde_json::from_str(l).map_err(|e| {
                DataError::file(path, format!("line {}: not a manifest record: {e}", n + 1))
            })
        })
        .collect()
}

/// Every finished sample of a dataset folder, one record per index (the last one written
/// wins), sorted by index; a record counts only if its files exist.
pub fn finished_records(dir: &Path) -> Result<BTreeMap<u64, Record>, DataError> {
    let mut out = BTreeMap::new();
    for p in manifest_paths(dir)? {
        for r in read_manifest(&p)? {
            if r.files.all().iter().all(|f| dir.join(f).is_file()) {
                out.insert(r.index, r);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_specs() {
        assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, total: 4 });
        for bad in ["4/4", "1", "a/b", "0/0", "-1/3", "1/2/3", ""] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let s = Shard::parse("2/3").unwrap();
        assert!(s.contains(5) && !s.contains(6));
        assert_eq!(Shard::ALL.manifest_name(), "manifest.jsonl");
        assert_eq!(s.manifest_name(), "manifest-shard-2-of-3.jsonl");
    }

    #[test]
    fn crop_window_is_centred_and_one_to_one() {
        let v = ViewSpec::default();
        let c = v.settings(View::Crop, 1);
        assert_eq!(c.window.x1 - c.window.x0, c.width as f64);
        assert_eq!((c.window.x0 + c.window.x1) * 0.5, v.photo_size as f64 * 0.5);
        let w = v.settings(View::Whole, 1);
        assert_eq!(w.window.x1, v.photo_size as f64);
    }

    #[test]
    fn interrupted_last_line_is_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("manifest.jsonl");
        let r = Record {
            index: 3,
            seed: 9,
            files: SampleFiles::for_index(3),
            params: FabricParams::example_twill(),
        };
        let line = serde_json::to_string(&r).unwrap();
        std::fs::write(&p, format!("{line}\n{}", &line[..40])).unwrap();
        assert_eq!(read_manifest(&p).unwrap(), vec![r]);
        std::fs::write(&p, format!("{{broken}}\n{line}\n")).unwrap();
        assert!(read_manifest(&p)
            .unwrap_err()
            .to_string()
            .contains("line 1"));
    }
}
