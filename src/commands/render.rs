//! `fabricfit render`: a parameter set under a scene, to PNG or EXR.

use crate::cli::{BitDepth, RenderArgs};
use crate::io::{self, ImageFormat};
use crate::ui;
use anyhow::{anyhow, Result};
use fabric_model::{render, RenderSettings};

pub fn run(args: &RenderArgs) -> Result<()> {
    let format = io::output_format(&args.output)?;
    io::check_output_dir(&args.output)?;
    let params = io::read_params(&args.params)?;
    let mut scene = io::read_scene(args.scene.as_deref())?;
    if let Some((w, h)) = args.size {
        scene.camera.width = w;
        scene.camera.height = h;
    }
    let prepared = scene.prepare().map_err(|e| anyhow!("scene: {e}"))?;
    let settings = RenderSettings::full(&prepared, args.spp, args.seed);
    settings.validate().map_err(|e| anyhow!(e))?;

    let bar = ui::progress(settings.height as u64, "render", args.quiet);
    let tick = |n: u64| bar.inc(n);
    let image = render(&params, &prepared, &settings, Some(&tick)).map_err(|e| anyhow!(e))?;
    bar.finish_and_clear();

    match format {
        ImageFormat::Png => io::write_png(
            &image,
            scene.image.encoding,
            args.bit_depth == BitDepth::Sixteen,
            &args.output,
        ),
        ImageFormat::Exr => io::write_exr(&image, &args.output),
    }
}
