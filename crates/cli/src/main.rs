//! `opde`: revolution and reflection uncertainty for rotationally symmetric parts.

mod args;
mod bench_cmd;
mod calibrate_cmd;
mod cell_cmd;
mod demo_cmd;
mod eval_cmd;
mod info_cmd;
mod object_cmd;
mod onboard_cmd;
mod out;
mod predict_cmd;
mod serve_cmd;
mod synth_cmd;
mod train_cmd;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // Like other Unix tools, end quietly when the reader of our output goes away
    // (`opde … | head`): Rust ignores SIGPIPE, which makes every later write fail instead.
    // SAFETY: restoring a signal's default disposition before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    opde_model::keep_freed_memory();
    let cli = args::Cli::parse();
    match dispatch(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// Runs one command (also how `opde onboard` runs its stages).
pub fn dispatch(command: args::Command) -> anyhow::Result<()> {
    match command {
        args::Command::Object(a) => object_cmd::run(a),
        args::Command::Info(a) => info_cmd::run(a),
        args::Command::Bench(a) => bench_cmd::run(a),
        args::Command::Synth(a) => synth_cmd::run(a),
        args::Command::Predict(a) => predict_cmd::run(a),
        args::Command::Eval(a) => eval_cmd::run(a),
        args::Command::Calibrate(a) => calibrate_cmd::run(a),
        args::Command::Train(a) => train_cmd::run(a),
        args::Command::Demo(a) => demo_cmd::run(a),
        args::Command::Onboard(a) => onboard_cmd::run(a),
        args::Command::Cell(a) => cell_cmd::run(a),
        args::Command::Serve(a) => serve_cmd::run(a),
    }
}

/// One line: the whole cause chain, outermost first, leaving out a cause whose text the
/// message before it already quotes (typed errors name their cause in their own message).
fn one_line(e: &anyhow::Error) -> String {
    let mut line = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}
