//! fabricfit: a thin command line over the fabric-* library crates.

mod cli;
mod commands;
mod io;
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            ui::print_error(&e);
            ExitCode::FAILURE
        }
    }
}
