//! What the user sees besides results: errors and progress, in one place.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Print a one-line error for `e` and its causes, worded for the command line.
pub fn print_error(e: &anyhow::Error) {
    let mut line = describe(e);
    line.retain(|c| c != '\n');
    eprintln!("fabricfit: error: {line}");
}

/// The one place where library errors become user messages: the context chain joined by
/// ": ", with options named by their flags rather than their dataset.json paths.
fn describe(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        if let Some(fabric_data::DataError::View { option, message }) =
            cause.downcast_ref::<fabric_data::DataError>()
        {
            parts.push(format!("{}: {message}", option.flag()));
            break;
        }
        let text = cause.to_string();
        // anyhow's chain repeats a source's text inside its parent's for transparent errors.
        if parts.last().is_none_or(|last| !last.ends_with(&text)) {
            parts.push(text);
        }
        if cause.downcast_ref::<fabric_data::DataError>().is_some() {
            break; // its Display already includes its io::Error source
        }
    }
    parts.join(": ")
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
