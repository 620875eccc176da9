//! `fabricfit render`: a parameter set under a scene, to PNG or EXR.

use crate::cli::{BitDepth, RenderArgs};
use crate::io::{self, ImageFormat};
use crate::ui;
use anyhow::{Context, Result};
use fabric_model::{render, RenderSettings};

pub fn run(args: &RenderArgs) -> Result<()> {
    let output = args
        .output
        .clone()
        .unwrap_or_else(|| args.params.with_extension("png"));
    let format = io::output_format(&output)?;
    io::check_output_dir(&output)?;
    let params = io::read_params(&args.params)?;
    let mut scene = io::read_scene(args.scene.as_deref())?;
    if let Some((w, h)) = args.size {
        scene.camera.width = w;
        scene.camera.height = h;
    }
    let prepared = scene.prepare().context("scene")?;
    let settings = RenderSettings::full(&prepared, args.spp, args.seed);
    settings.validate()?;

    let start = std::time::Instant::now();
    let bar = ui::progress(settings.height as u64, "render", args.quiet);
    let tick = |n: u64| bar.inc(n);
    let image = render(&params, &prepared, &settings, Some(&tick))?;
    bar.finish_and_clear();

    let sixteen = args.bit_depth == BitDepth::Sixteen;
    match format {
        ImageFormat::Png => io::write_png(&image, scene.image.encoding, sixteen, &output)?,
        ImageFormat::Exr => io::write_exr(&image, &output)?,
        ImageFormat::Jpeg => io::write_jpeg(&image, scene.image.encoding, &output)?,
    }
    let coverage =
        image.coverage.iter().map(|&c| c as f64).sum::<f64>() / image.coverage.len() as f64;
    ui::note(
        args.quiet,
        &format!(
            "wrote {} ({}x{}, {} spp, {:.0}% fabric) in {:.2} s",
            output.display(),
            settings.width,
            settings.height,
            settings.spp,
            coverage * 100.0,
            start.elapsed().as_secs_f64()
        ),
    );
    Ok(())
}
