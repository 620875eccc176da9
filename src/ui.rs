//! What the user sees besides results: errors and progress, in one place.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Instant;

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
        let text = match cause.downcast_ref::<std::io::Error>() {
            Some(io) => io_words(io),
            None => cause.to_string(),
        };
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

/// An operating-system error in words, without Rust's "(os error N)".
fn io_words(e: &std::io::Error) -> String {
    use std::io::ErrorKind;
    match e.kind() {
        ErrorKind::NotFound => "no such file or folder".into(),
        ErrorKind::PermissionDenied => "permission denied".into(),
        ErrorKind::IsADirectory => "is a folder, not a file".into(),
        ErrorKind::AlreadyExists => "already exists".into(),
        _ => {
            let t = e.to_string();
            match t.find(" (os error") {
                Some(i) => t[..i].to_string(),
                None => t,
            }
        }
    }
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

/// Progress of long work on stderr: a bar on a terminal; in a log (stderr not a terminal, as
/// in a batch job) one line every few seconds instead; nothing when quiet.
pub struct Progress {
    bar: ProgressBar,
    log: Option<Mutex<LogState>>,
    what: String,
}

struct LogState {
    start: Instant,
    last: Instant,
    done: u64,
    len: u64,
}

/// Seconds between two progress lines in a log.
const LOG_EVERY_S: f64 = 5.0;

impl Progress {
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
        let Some(log) = &self.log else { return };
        let mut st = log.lock().expect("progress lock");
        st.done += n;
        if st.last.elapsed().as_secs_f64() >= LOG_EVERY_S {
            st.last = Instant::now();
            let secs = st.start.elapsed().as_secs_f64();
            let rate = st.done as f64 / secs.max(1e-9);
            let left = (st.len.saturating_sub(st.done)) as f64 / rate.max(1e-9);
            let detail = self.bar.prefix();
            let sep = if detail.is_empty() { "" } else { ", " };
            eprintln!(
                "fabricfit: {} {}/{} ({rate:.1}/s, {left:.0} s left{sep}{detail})",
                self.what, st.done, st.len
            );
        }
    }

    pub fn finish_and_clear(&self) {
        self.bar.finish_and_clear();
    }

    /// Extra text after the bar (loss, rate...).
    pub fn set_detail(&self, detail: String) {
        self.bar.set_prefix(detail);
    }

    pub fn set_position(&self, pos: u64) {
        let d = pos.saturating_sub(self.bar.position());
        self.inc(d);
    }
}

/// Progress over `len` steps of `what`.
pub fn progress(len: u64, what: &str, quiet: bool) -> Progress {
    let terminal = std::io::stderr().is_terminal();
    let target = if quiet || !terminal {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    };
    let bar = ProgressBar::with_draw_target(Some(len), target);
    bar.set_style(
        ProgressStyle::with_template("{msg:>8} [{bar:30}] {pos}/{len} {rate} eta {eta} {prefix}")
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
    let log = (!quiet && !terminal).then(|| {
        let now = Instant::now();
        Mutex::new(LogState {
            start: now,
            last: now,
            done: 0,
            len,
        })
    });
    Progress {
        bar,
        log,
        what: what.to_string(),
    }
}
