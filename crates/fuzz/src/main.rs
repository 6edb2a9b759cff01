//! `opde-fuzz`: a fuzzer for opde's readers and loaders that runs on stable Rust.
//!
//! `opde-fuzz run` writes a seed corpus of valid files (one set per target), mutates them with
//! structure-aware mutations (header numbers, truncations, byte flips, lines, JSON values) and
//! runs every input in a subprocess (`opde-fuzz exec TARGET FILE`) under an address-space limit
//! and a timeout. A panic, an abort, a memory-limit kill or a timeout is a finding; each is kept
//! with what the process printed. `opde-fuzz replay DIR` runs a folder of kept inputs again.

mod corpus;
mod driver;
mod mutate;
mod seeds;
mod targets;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "opde-fuzz",
    about = "Fuzz opde's readers and loaders (stable Rust, subprocess per input)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fuzz for a while and report executions per second and what was found.
    Run {
        /// How long to fuzz, in seconds (default 90, the CI run; scripts/fuzz.sh takes minutes).
        #[arg(long, default_value_t = 90)]
        seconds: u64,
        /// Seed of the mutation stream.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where findings (and the seed corpus) go.
        #[arg(long, default_value = "target/fuzz")]
        out: PathBuf,
        /// Targets to fuzz (comma-separated; default all).
        #[arg(long, value_delimiter = ',')]
        targets: Vec<String>,
        /// Parallel subprocesses.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Per-input timeout in seconds.
        #[arg(long, default_value_t = 10)]
        timeout: u64,
        /// Per-input address-space limit in GiB.
        #[arg(long, default_value_t = 4)]
        memory_gib: u64,
        /// Exit 1 when anything was found (CI).
        #[arg(long)]
        fail_on_finding: bool,
    },
    /// Run one input through one target in this process (what `run` spawns).
    Exec { target: String, file: PathBuf },
    /// Run every kept input under DIR/TARGET/… again; exit 1 if any still fails.
    Replay {
        dir: PathBuf,
        #[arg(long, default_value_t = 10)]
        timeout: u64,
        #[arg(long, default_value_t = 4)]
        memory_gib: u64,
    },
    /// Write the seed corpus into DIR (one folder per target) and stop.
    Seeds { dir: PathBuf },
    /// List the targets.
    Targets,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            seconds,
            seed,
            out,
            targets,
            jobs,
            timeout,
            memory_gib,
            fail_on_finding,
        } => driver::Campaign::new(&targets, seed, out, jobs, timeout, memory_gib)
            .and_then(|c| c.run(std::time::Duration::from_secs(seconds)))
            .map(|found| {
                if fail_on_finding && found > 0 {
                    ExitCode::FAILURE
                } else {
                    ExitCode::SUCCESS
                }
            }),
        Command::Exec { target, file } => return targets::exec_main(&target, &file),
        Command::Replay {
            dir,
            timeout,
            memory_gib,
        } => driver::replay(&dir, timeout, memory_gib).map(|bad| {
            if bad == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }),
        Command::Seeds { dir } => corpus::write_all(&dir).map(|n| {
            println!("{n} seed files in {}", dir.display());
            ExitCode::SUCCESS
        }),
        Command::Targets => {
            for t in targets::Target::ALL {
                println!("{:<14} {}", t.name(), t.about());
            }
            Ok(ExitCode::SUCCESS)
        }
    };
    result.unwrap_or_else(|e| {
        eprintln!("error: {e:#}");
        ExitCode::FAILURE
    })
}
