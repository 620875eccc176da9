//! What the user sees besides results: errors and progress, in one place.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Print a one-line error for `e` and its causes.
pub fn print_error(e: &anyhow::Error) {
    let mut line = format!("{e:#}");
    line.retain(|c| c != '\n');
    eprintln!("fabricfit: error: {line}");
}

/// Print a command-line usage error from clap as one line (without the usage block).
pub fn print_usage_error(rendered: &str) {
    let line: Vec<&str> = rendered
        .lines()
        .map(str::trim)
        .filter(|l| {
            !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information")
        })
        .collect();
    let line = line.join(" ");
    eprintln!(
        "fabricfit: {}",
        line.strip_prefix("error: ")
            .map(|l| format!("error: {l}"))
            .unwrap_or(line.clone())
    );
}

/// A one-line status message on stderr, unless quiet.
pub fn note(quiet: bool, message: &str) {
    if !quiet {
        eprintln!("fabricfit: {message}");
    }
}

/// A progress bar on stderr (hidden when `quiet` or when stderr is not a terminal).
pub fn progress(len: u64, what: &str, quiet: bool) -> ProgressBar {
    let target = if quiet {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    };
    let bar = ProgressBar::with_draw_target(Some(len), target);
    bar.set_style(
        ProgressStyle::with_template("{msg:>8} [{bar:30}] {pos}/{len} {rate} eta {eta}")
            .expect("valid template")
            .with_key(
                "rate",
                |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.1}/s", s.per_sec());
                },
            )
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}
