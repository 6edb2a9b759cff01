//! `opde`: revolution and reflection uncertainty for rotationally symmetric parts.

mod args;
mod builtin;
mod info_cmd;
mod object_cmd;
mod synth_cmd;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = args::Cli::parse();
    let result = match cli.command {
        args::Command::Object(a) => object_cmd::run(a),
        args::Command::Info(a) => info_cmd::run(a),
        args::Command::Synth(a) => synth_cmd::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the whole cause chain, outermost first.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
