//! The training set in memory (8-bit views, as stored: 20,000 samples take about 2 GB) and
//! batches of linear tensors, clean or degraded.

use crate::augment::Degradation;
use crate::error::{NetError, Result};
use candle_core::{Device, Tensor};
use fabric_data::dataset::View;
use fabric_data::image_io::{decode, load_rgb8, Rgb8};
use fabric_data::rng::Rng;
use fabric_data::targets::{normalise, pattern_label, TARGET_COUNT, TARGET_SPECS};
use fabric_data::Dataset;
use fabric_model::param_table::Quantity;
use rayon::prelude::*;

/// One sample's views and answers.
pub struct CachedSample {
    pub index: u64,
    pub whole: Rgb8,
    pub crop: Rgb8,
    pub target: [f32; TARGET_COUNT],
    pub pattern: usize,
}

pub struct ViewCache {
    pub samples: Vec<CachedSample>,
    pub side: usize,
    /// Fabric coverage of the whole view (the same for every sample of a dataset).
    whole_mask: Vec<f32>,
    lut: [f32; 256],
}

/// A batch ready for the network.
pub struct TensorBatch {
    pub whole: Tensor,
    pub crop: Tensor,
    /// (B, TARGET_COUNT) f32.
    pub targets: Tensor,
    /// (B,) u32 pattern labels.
    pub patterns: Tensor,
    pub labels: Vec<usize>,
    pub target_rows: Vec<[f32; TARGET_COUNT]>,
}

impl ViewCache {
    /// Decode every view of `positions` (indices into `ds.records`) into memory.
    pub fn load(
        ds: &Dataset,
        positions: &[usize],
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Self> {
        let samples: Vec<CachedSample> = positions
            .par_iter()
            .map(|&k| {
                let r = &ds.records[k];
                let s = CachedSample {
                    index: r.index,
                    whole: load_rgb8(&ds.dir.join(&r.files.whole))?,
                    crop: load_rgb8(&ds.dir.join(&r.files.crop))?,
                    target: normalise(&r.params),
                    pattern: pattern_label(&r.params).ok_or_else(|| {
                        NetError::Invalid(format!(
                            "sample {} has a custom draft, not one of the five patterns",
                            r.index
                        ))
                    })?,
                };
                progress(1);
                Ok(s)
            })
            .collect::<Result<_>>()?;
        let side = ds.spec.views.whole.size as usize;
        if ds.spec.views.crop.size as usize != side {
            return Err(NetError::Invalid(format!(
                "the whole view ({side}²) and the crop ({}²) differ in size; FabricNet needs both the same",
                ds.spec.views.crop.size
            )));
        }
        for s in &samples {
            for v in [&s.whole, &s.crop] {
                if v.width as usize != side || v.height as usize != side {
                    return Err(NetError::Invalid(format!(
                        "sample {}: a view is {}x{}, the dataset says {side}²",
                        s.index, v.width, v.height
                    )));
                }
            }
        }
        let encoding = ds.spec.scene.image.encoding;
        let whole_mask = whole_coverage(ds)?;
        let lut = std::array::from_fn(|i| decode(i as f32 / 255.0, encoding));
        Ok(Self {
            samples,
            side,
            whole_mask,
            lut,
        })
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    fn linear(&self, v: &Rgb8) -> Vec<f32> {
        let n = self.side * self.side;
        let mut out = vec![0.0f32; 3 * n];
        for i in 0..n {
            for c in 0..3 {
                out[c * n + i] = self.lut[v.data[3 * i + c] as usize];
            }
        }
        out
    }

    /// A batch of the samples at `order`, degraded with `degrade` (drawn per sample from
    /// `seed`) or clean.
    pub fn batch(
        &self,
        order: &[usize],
        degrade: Option<(&Degradation, u64)>,
        dev: &Device,
    ) -> Result<TensorBatch> {
        let side = self.side;
        let per: Vec<(Vec<f32>, Vec<f32>, [f32; TARGET_COUNT])> = order
            .par_iter()
            .map(|&k| {
                let s = &self.samples[k];
                let mut whole = self.linear(&s.whole);
                let mut crop = self.linear(&s.crop);
                let mut target = s.target;
                if let Some((d, seed)) = degrade {
                    let mut rng = Rng::new(seed ^ fabric_model::noise::splitmix64(s.index));
                    let draw = d.draw(&mut rng);
                    draw.apply(&mut whole, side, Some(&self.whole_mask), 0.25, &mut rng);
                    draw.apply(&mut crop, side, None, 1.0, &mut rng);
                    // Zooming in by s makes yarns look coarser: the apparent density is
                    // density / s, and that is what the views now show.
                    for (t, spec) in target.iter_mut().zip(TARGET_SPECS.iter()) {
                        if spec.quantity == Quantity::Density {
                            let norm = spec.target.expect("a target");
                            let y = norm.invert(*t as f64) / draw.scale;
                            *t = norm.apply(y).clamp(0.0, 1.0) as f32;
                        }
                    }
                }
                (whole, crop, target)
            })
            .collect();
        let b = order.len();
        let n = 3 * side * side;
        let mut whole = Vec::with_capacity(b * n);
        let mut crop = Vec::with_capacity(b * n);
        let mut targets = Vec::with_capacity(b * TARGET_COUNT);
        let mut target_rows = Vec::with_capacity(b);
        for (w, c, t) in per {
            whole.extend_from_slice(&w);
            crop.extend_from_slice(&c);
            targets.extend_from_slice(&t);
            target_rows.push(t);
        }
        let labels: Vec<usize> = order.iter().map(|&k| self.samples[k].pattern).collect();
        let shape = (b, 3, side, side);
        Ok(TensorBatch {
            whole: Tensor::from_vec(whole, shape, dev)?,
            crop: Tensor::from_vec(crop, shape, dev)?,
            targets: Tensor::from_vec(targets, (b, TARGET_COUNT), dev)?,
            patterns: Tensor::from_vec(
                labels.iter().map(|&l| l as u32).collect::<Vec<_>>(),
                b,
                dev,
            )?,
            labels,
            target_rows,
        })
    }
}

/// Coverage of the whole view under the dataset's scene (which pixels are fabric).
fn whole_coverage(ds: &Dataset) -> Result<Vec<f32>> {
    let spec = &ds.spec;
    let scene = spec.views.photo_scene(&spec.scene)?;
    let params = fabric_model::FabricParams::defaults(fabric_model::params::PatternSpec::Builtin(
        fabric_model::BuiltinPattern::Plain,
    ));
    let mut st = spec.views.settings(View::Whole, 0);
    st.spp = 4;
    let img =
        fabric_model::render(&params, &scene, &st, None).map_err(fabric_data::DataError::from)?;
    Ok(img.coverage)
}
