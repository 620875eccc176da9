//! Every flag of the `fabricfit` command line, parsed in one place.

use clap::{Args, Parser, Subcommand, ValueEnum};
use fabric_data::dataset::{DEFAULT_CROP, DEFAULT_PHOTO_SIZE, DEFAULT_WHOLE};
use fabric_data::generate::MAX_COUNT;
use fabric_model::limits::{MAX_IMAGE_SIDE, MAX_SPP};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "fabricfit",
    version,
    about = "Capture woven-fabric appearance from a single flash photo",
    arg_required_else_help = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render a parameter set under a scene to PNG (display-encoded) or EXR (linear).
    Render(RenderArgs),
    /// Make a synthetic dataset by sampling the parameter distributions of Table 2 of Jin et
    /// al., "Woven Fabric Capture from a Single Photo" (SIGGRAPH Asia 2022, supplementary
    /// material), and rendering each sample's views.
    Generate(GenerateArgs),
    /// Evaluate the BRDF for one yarn frame and one pair of directions; prints JSON.
    Brdf(BrdfArgs),
    /// Train FabricNet on a dataset made by `generate`, or score weights with --evaluate.
    Train(TrainArgs),
    /// Recover the fabric's parameters from photos: FabricNet's start, the spectrum's yarn
    /// densities, and a refinement through the differentiable renderer.
    Fit(FitArgs),
    /// Write a parameter set for other renderers: a Mitsuba 3 BSDF plugin with baked
    /// textures, the scene and a draped cloth (mitsuba/), and glTF 2.0 (fabric.glb).
    Export(ExportArgs),
    /// Compare two linear renders of one view (EXR, alpha = coverage) as the evaluation
    /// does: relative RMS of 8×8-pixel averages and log-spectrum correlation; prints JSON.
    Compare(CompareArgs),
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// The image to score (.exr).
    pub image: PathBuf,
    /// The reference (.exr), the same size.
    pub reference: PathBuf,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// Parameter file (params.json, e.g. a fit's).
    pub params: PathBuf,
    /// Output folder; default: beside the parameters, PHOTO.export for a fit's PHOTO.fit/,
    /// else NAME.export for NAME.json.
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
    /// The scene that scene.xml reproduces; default: the bundled cylinder capture scene.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Texels per yarn cell of the Mitsuba textures (the yarn frame's resolution).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub texels_per_cell: u32,
    /// Texels per yarn cell of the glTF textures.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub gltf_texels_per_cell: u32,
    /// The draped cloth's size in millimetres, across x along the warp.
    #[arg(long, value_parser = parse_size, default_value = "240x300")]
    pub drape_size: (u32, u32),
    /// Samples per pixel written into the Mitsuba scenes.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=MAX_SPP as i64))]
    pub spp: u32,
    /// No progress output.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct FitArgs {
    /// Photos (PNG, JPEG or BMP); each is fitted in turn.
    #[arg(required = true)]
    pub photos: Vec<PathBuf>,
    /// The capture scene; default: the bundled cylinder scene.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// A photo of the fabric lying flat, the phone parallel above it, flash on: no scene file
    /// needed (field of view from the EXIF, else a 26 mm lens; docs/capture.md).
    #[arg(long, conflicts_with = "scene")]
    pub flat: bool,
    /// With --flat: camera to fabric, with its unit (25cm, 250mm, 0.25m; default 25cm). The
    /// yarn densities scale with it.
    #[arg(long, requires = "flat", value_parser = parse_distance, conflicts_with = "mm_per_pixel")]
    pub distance: Option<f64>,
    /// With --flat: millimetres of fabric per photo pixel at the centre, instead of --distance.
    #[arg(long, requires = "flat", value_parser = parse_positive)]
    pub mm_per_pixel: Option<f64>,
    /// With --flat: the lens's 35 mm equivalent focal length in mm (overrides the EXIF).
    #[arg(long = "focal-35mm", requires = "flat", value_parser = parse_positive)]
    pub focal_35mm: Option<f64>,
    /// Output folder (with several photos: one sub-folder per photo inside it); default: a
    /// folder beside each photo, named after it (photo.jpg → photo.fit/).
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
    /// FabricNet weights; default: the bundled assets/fabricnet/default.safetensors.
    #[arg(long, conflicts_with = "no_net")]
    pub weights: Option<PathBuf>,
    /// Do not use FabricNet: start from the spectrum and image statistics.
    #[arg(long)]
    pub no_net: bool,
    /// Time against accuracy (docs/results.md measures each).
    #[arg(long, value_enum, default_value_t = BudgetArg::Default)]
    pub budget: BudgetArg,
    /// The refinement's optimiser.
    #[arg(long, value_enum, default_value_t = MethodArg::GaussNewton)]
    pub method: MethodArg,
    /// Hold the overall gain at 1 (the scene's exposure is trusted) instead of fitting it.
    #[arg(long)]
    pub fixed_gain: bool,
    /// FabricNet's estimate only (or the spectrum start with --no-net): no refinement.
    #[arg(long)]
    pub no_refine: bool,
    /// The sample's in-plane rotation relative to the scene, degrees, instead of estimating
    /// it from the photo's spectrum (0: the sample lies as the scene says).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true,
          value_parser = parse_rotation)]
    pub rotation: Option<f64>,
    /// Hold a parameter at a known value instead of fitting it (repeatable), e.g.
    /// --hold warp.density=120 or --hold noise_level=3; names as in params.json
    /// (docs/params.md).
    #[arg(long = "hold", value_name = "NAME=VALUE", value_parser = parse_hold)]
    pub hold: Vec<Hold>,
    /// Hold the weave: a built-in pattern name (plain, twill, twill-90, satin, satin-90) or a
    /// JSON file with a draft ({"draft": [[1, 0], [0, 1]]}, rows = wefts, 1 = warp on top).
    #[arg(long, value_name = "NAME|DRAFT.json")]
    pub pattern: Option<String>,
    /// Refinement iterations per candidate (default: the budget's).
    #[arg(long, hide = true)]
    pub iterations: Option<u64>,
    /// Weight of the texture term (default 0.3).
    #[arg(long, hide = true)]
    pub texture_weight: Option<f64>,
    /// The true parameters of a synthetic photo: printed beside the recovered ones, and the
    /// report judges the fit at them (report.json's "truth": loss, errors, verdict).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Seed of the render sample patterns.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also print each report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(short, long)]
    pub quiet: bool,
    /// Photos fitted side by side (a batch), the threads shared between them: two one-thread
    /// fits fit more photos per minute than one two-thread fit (docs/results.md)
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub jobs: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BudgetArg {
    Fast,
    Default,
    Best,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Trust region with JᵀJ as the Hessian (Steihaug CG).
    GaussNewton,
    /// L-BFGS with a backtracking (Armijo) line search.
    Lbfgs,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Dataset folder to train on (or to score, with --evaluate).
    #[arg(required_unless_present = "evaluate")]
    pub dataset: Option<PathBuf>,
    /// Output weights (.safetensors); the metadata JSON, the loss curves (.loss.png) and the
    /// resumable state (.state.*) are written beside it.
    #[arg(short = 'o', long = "output", required_unless_present = "evaluate")]
    pub output: Option<PathBuf>,
    #[arg(long, default_value_t = 6)]
    pub epochs: usize,
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub batch: u64,
    /// Peak learning rate (warm-up, then cosine decay).
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// Fraction of the samples held out for validation (a stable hash of each index).
    #[arg(long, default_value_t = 0.1)]
    pub val_split: f64,
    /// Seed of initialisation, shuffling and augmentation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Continue an interrupted run where it stopped (optimiser state included).
    #[arg(long)]
    pub resume: bool,
    /// Train on clean renders only (no phone degradations).
    #[arg(long)]
    pub no_augment: bool,
    /// Use only the first N samples of the training split (for quick comparisons).
    #[arg(long)]
    pub max_train: Option<usize>,
    /// Start from these weights instead of a random initialisation (fine-tuning, e.g. the
    /// flat capture's network from the default one).
    #[arg(long, value_name = "WEIGHTS")]
    pub init: Option<PathBuf>,
    /// Score weights on this dataset instead of training.
    #[arg(long, value_name = "DATASET_DIR", conflicts_with_all = ["dataset", "output", "resume"])]
    pub evaluate: Option<PathBuf>,
    /// Weights to score (default: the bundled assets/fabricnet/default.safetensors).
    #[arg(long, requires = "evaluate")]
    pub weights: Option<PathBuf>,
    /// Score on degraded views (the training augmentations, fixed seed) instead of clean ones.
    #[arg(long, requires = "evaluate")]
    pub degraded: bool,
    /// Print the evaluation as JSON.
    #[arg(long, requires = "evaluate")]
    pub json: bool,
    /// Also write the confusion matrix as a PNG.
    #[arg(long, requires = "evaluate")]
    pub confusion_png: Option<PathBuf>,
    /// No progress output.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Parameter file (params.json).
    pub params: PathBuf,
    /// Scene file; default: the bundled cylinder capture scene.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Output image: .png or .jpg (display-encoded) or .exr (linear, alpha = fabric coverage);
    /// default: the parameter file's name with .png, beside it.
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
    /// Image size WxH (default: the scene camera's).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Samples per pixel.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=MAX_SPP as i64))]
    pub spp: u32,
    /// Seed of the per-pixel sample pattern.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// PNG bit depth.
    #[arg(long, value_enum, default_value_t = BitDepth::Eight)]
    pub bit_depth: BitDepth,
    /// No progress output.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// Dataset folder (created; an existing dataset with the same settings is resumed).
    pub out_dir: PathBuf,
    /// Number of samples in the dataset (indices 0..count) [default: 20000, the size of
    /// the default training set].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_COUNT))]
    pub count: Option<u64>,
    /// Dataset seed: sample i of seed S is always the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scene file; default: the bundled cylinder capture scene.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Render only shard I of N (samples with index mod N = I), e.g. for an array job.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<fabric_data::Shard>,
    /// Sampler overrides (JSON; any field of docs/data.md's table).
    #[arg(long)]
    pub sampler: Option<PathBuf>,
    /// Only these patterns (repeatable); overrides the sampler's list.
    #[arg(long = "pattern")]
    pub patterns: Vec<String>,
    /// Side of the square photo the views are cut from, pixels.
    #[arg(long, default_value_t = DEFAULT_PHOTO_SIZE)]
    pub photo_size: u32,
    /// Side of the whole-photo view, pixels.
    #[arg(long, default_value_t = DEFAULT_WHOLE.size)]
    pub whole_size: u32,
    /// Samples per pixel of the whole-photo view.
    #[arg(long, default_value_t = DEFAULT_WHOLE.spp)]
    pub whole_spp: u32,
    /// Side of the full-resolution crop, pixels.
    #[arg(long, default_value_t = DEFAULT_CROP.size)]
    pub crop_size: u32,
    /// Samples per pixel of the crop.
    #[arg(long, default_value_t = DEFAULT_CROP.spp)]
    pub crop_spp: u32,
    /// Stop after this many new samples (rerun to continue).
    #[arg(long)]
    pub limit: Option<u64>,
    /// Combine the shard manifests of a finished dataset into manifest.jsonl, then exit.
    #[arg(long, conflicts_with_all = ["count", "shard", "limit"])]
    pub merge: bool,
    /// No progress output.
    #[arg(short, long)]
    pub quiet: bool,
}

fn parse_shard(s: &str) -> Result<fabric_data::Shard, String> {
    fabric_data::Shard::parse(s)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BitDepth {
    #[value(name = "8")]
    Eight,
    #[value(name = "16")]
    Sixteen,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum YarnArg {
    Warp,
    Weft,
}

#[derive(Args, Debug)]
pub struct BrdfArgs {
    /// Parameter file (params.json): supplies α, k_d, k_s of the yarn, w and Tρ.
    pub params: PathBuf,
    /// Which yarn's parameters to use.
    #[arg(long, value_enum)]
    pub yarn: YarnArg,
    /// Yarn normal ω_n, used as given.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub normal: [f64; 3],
    /// Yarn tangent ω_t, used as given.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub tangent: [f64; 3],
    /// Direction toward the light.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub wi: [f64; 3],
    /// Direction toward the camera.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub wo: [f64; 3],
    /// Macroscopic surface normal ω_m.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, default_value = "0,0,1")]
    pub macro_normal: [f64; 3],
}

fn parse_rotation(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(d) if d.is_finite() && d.abs() <= 180.0 => Ok(d),
        _ => Err(format!("\"{s}\" is not an angle in degrees within ±180")),
    }
}

/// A parameter given with `--hold`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Hold {
    /// (index into `CONTINUOUS`, value).
    Continuous(usize, f64),
    NoiseLevel(i64),
}

/// `NAME=VALUE` for one continuous parameter or the noise level, checked against its valid
/// range.
fn parse_hold(s: &str) -> Result<Hold, String> {
    use fabric_model::param_table::CONTINUOUS;
    use fabric_model::params::MAX_NOISE_LEVEL;
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("\"{s}\" is not NAME=VALUE (e.g. warp.density=120)"))?;
    let name = name.trim();
    if name == "noise_level" {
        return match value.trim().parse::<i64>() {
            Ok(q) if (0..=MAX_NOISE_LEVEL as i64).contains(&q) => Ok(Hold::NoiseLevel(q)),
            _ => Err(format!(
                "noise_level must be a whole number in 0..={MAX_NOISE_LEVEL}, not \"{}\"",
                value.trim()
            )),
        };
    }
    let i = CONTINUOUS
        .iter()
        .position(|c| c.name == name)
        .ok_or_else(|| {
            let names: Vec<&str> = CONTINUOUS.iter().map(|c| c.name).collect();
            format!(
                "no parameter \"{name}\"; one of noise_level, {}",
                names.join(", ")
            )
        })?;
    let spec = &CONTINUOUS[i];
    match value.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (spec.valid.min..=spec.valid.max).contains(&v) => {
            Ok(Hold::Continuous(i, v))
        }
        _ => Err(format!(
            "{name} must be a number in {}..={}, not \"{}\"",
            spec.valid.min,
            spec.valid.max,
            value.trim()
        )),
    }
}

/// A length with its unit (mm, cm or m), in metres.
fn parse_distance(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let (number, scale) = if let Some(n) = t.strip_suffix("mm") {
        (n, 1e-3)
    } else if let Some(n) = t.strip_suffix("cm") {
        (n, 1e-2)
    } else if let Some(n) = t.strip_suffix('m') {
        (n, 1.0)
    } else {
        return Err(format!("\"{s}\" needs a unit: e.g. 25cm, 250mm or 0.25m"));
    };
    match number.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => Err(format!("\"{s}\" is not a positive length such as 25cm")),
    }
}

fn parse_positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("\"{s}\" is not a positive number")),
    }
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("\"{s}\" is not WxH (e.g. 512x512)"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|&n| (1..=MAX_IMAGE_SIDE).contains(&n))
    };
    match (parse(w), parse(h)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err(format!(
            "\"{s}\" is not WxH with sides in 1..={MAX_IMAGE_SIDE}"
        )),
    }
}

fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let bad = || format!("\"{s}\" is not a vector X,Y,Z of three finite numbers");
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut v = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(bad)?;
    }
    if v.iter().all(|x| *x == 0.0) {
        return Err(format!("\"{s}\" has zero length"));
    }
    Ok(v)
}
