//! fabricfit: a thin command line over the fabric-* library crates.

mod cli;
mod commands;
mod io;
mod plot;
mod results_dir;
mod ui;

use clap::Parser;
use cli::{Cli, Command};
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => {
            // --help and --version
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            // Bare `fabricfit`: the help as clap formats it, and the usage-error exit code.
            let _ = e.print();
            return ExitCode::from(2);
        }
        Err(e) => {
            ui::print_usage_error(&e.render().to_string());
            return ExitCode::from(2);
        }
    };
    let result = match &cli.command {
        Command::Render(a) => commands::render::run(a),
        Command::Brdf(a) => commands::brdf::run(a),
        Command::Generate(a) => commands::generate::run(a),
        Command::Train(a) => commands::train::run(a),
        Command::Fit(a) => commands::fit::run(a),
        Command::Export(a) => commands::export::run(a),
        Command::Compare(a) => commands::compare::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            ui::print_error(&e);
            ExitCode::FAILURE
        }
    }
}

/// The code version recorded with trained weights: the crate version and, when built from
/// a git checkout, its commit (read by build.rs at build time, never at run time).
pub fn code_version() -> String {
    match option_env!("FABRICFIT_COMMIT") {
        Some(c) if !c.is_empty() => format!("{} ({c})", env!("CARGO_PKG_VERSION")),
        _ => env!("CARGO_PKG_VERSION").to_string(),
    }
}
