//! The campaign: pick a target and a seed, mutate, run the input in a subprocess under an
//! address-space limit and a timeout, classify how it ended, keep what failed.

use std::collections::BTreeMap;
use std::io::Read;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::corpus::seeds;
use crate::mutate::mutate;
use crate::targets::Target;

/// How one execution ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verdict {
    /// Exit 0 (accepted) or 1 (refused with a message): both are answers.
    Handled,
    /// Accepted, but the result broke an oracle (exit 3), or a file cut short was accepted:
    /// a silent wrong answer.
    Silent,
    Panic,
    /// Killed by the memory limit, or an allocation failure abort.
    OutOfMemory,
    Hang,
    /// Any other signal or exit code.
    Crash,
}

impl Verdict {
    fn name(self) -> &'static str {
        match self {
            Verdict::Handled => "handled",
            Verdict::Silent => "silent",
            Verdict::Panic => "panic",
            Verdict::OutOfMemory => "oom",
            Verdict::Hang => "hang",
            Verdict::Crash => "crash",
        }
    }
}

/// How one `opde-fuzz exec` ended.
pub struct Execution {
    pub verdict: Verdict,
    /// Exit 0: the target accepted the input (exit 1 is a refusal with a message).
    pub accepted: bool,
    /// What it printed on stderr (at most 64 KiB).
    pub stderr: String,
}

/// Runs `opde-fuzz exec TARGET FILE` once.
pub fn execute(
    target: Target,
    file: &Path,
    timeout: Duration,
    memory_gib: u64,
) -> Result<Execution> {
    let exe = std::env::current_exe().context("the fuzzer's own path")?;
    let limit = memory_gib << 30;
    let mut cmd = Command::new(exe);
    cmd.arg("exec")
        .arg(target.name())
        .arg(file)
        .env("RAYON_NUM_THREADS", "1")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    // SAFETY: setrlimit is async-signal-safe and touches only the child.
    unsafe {
        cmd.pre_exec(move || {
            let rl = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &rl) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().context("spawn the exec subprocess")?;
    let mut stderr = child.stderr.take().expect("piped");
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = stderr.by_ref().take(64 << 10).read_to_end(&mut buf);
        String::from_utf8_lossy(&buf).into_owned()
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break Some(status);
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let text = reader.join().unwrap_or_default();
    let accepted = status.is_some_and(|s| s.code() == Some(0));
    let verdict = match status {
        None => Verdict::Hang,
        Some(s) => match (s.code(), s.signal()) {
            (Some(0 | 1), _) => Verdict::Handled,
            (Some(c), _) if c == crate::targets::WRONG_ANSWER as i32 => Verdict::Silent,
            (Some(101), _) => Verdict::Panic,
            (_, Some(libc::SIGABRT)) if text.contains("memory allocation") => Verdict::OutOfMemory,
            (_, Some(libc::SIGKILL | libc::SIGSEGV)) if text.is_empty() => Verdict::OutOfMemory,
            _ => Verdict::Crash,
        },
    };
    Ok(Execution {
        verdict,
        accepted,
        stderr: text,
    })
}

/// Whether `input` is `seed` cut short: every format here declares its length (counts, sizes,
/// end markers, closing brackets) except OBJ, whose lines may simply stop, so such an input must
/// be refused. For text, the cut must take more than the tail of the last word (a number cut to
/// fewer digits, or the optional name after `endsolid`, is still a whole file).
fn cut_short(target: Target, seed: &[u8], input: &[u8]) -> bool {
    if target == Target::Obj || input.len() >= seed.len() || !seed.starts_with(input) {
        return false;
    }
    let removed = &seed[input.len()..];
    let whole_word = |b: &u8| !b.is_ascii_whitespace();
    if target.is_text() {
        removed.iter().skip_while(|b| whole_word(b)).any(whole_word)
    } else {
        // A binary file may end with a checksum: any byte cut is the file cut.
        !removed.is_empty()
    }
}

/// A short signature of a failure, to count distinct ones: the verdict and the panic location
/// or message.
fn signature(target: Target, verdict: Verdict, stderr: &str) -> String {
    let detail = stderr
        .lines()
        .find(|l| {
            l.contains("panicked at") || l.contains("memory allocation") || l.starts_with("oracle:")
        })
        .map(|l| match l.strip_prefix("oracle: ") {
            // The law broken, without the numbers after it.
            Some(law) => law.split(": ").next().unwrap_or(law).to_string(),
            None => l
                .split("panicked at ")
                .nth(1)
                .unwrap_or(l)
                .trim_end_matches(':')
                .to_string(),
        })
        .unwrap_or_default();
    format!("{} {} {}", target.name(), verdict.name(), detail)
}

pub struct Campaign {
    targets: Vec<Target>,
    corpus: Vec<(Target, Vec<u8>)>,
    seed: u64,
    out: PathBuf,
    jobs: usize,
    timeout: Duration,
    memory_gib: u64,
}

#[derive(Default)]
struct Tally {
    execs: u64,
    by_target: BTreeMap<&'static str, (u64, u64)>,
    findings: BTreeMap<String, (u64, PathBuf, Duration)>,
}

impl Tally {
    /// Counts one execution; a failure whose signature is new is kept under
    /// `findings_dir/TARGET/NAME.EXT` with its stderr beside it.
    fn record(
        &mut self,
        target: Target,
        run: &Execution,
        input: &[u8],
        name: &str,
        findings_dir: &Path,
        at: Duration,
    ) -> Result<()> {
        self.execs += 1;
        let counts = self.by_target.entry(target.name()).or_default();
        counts.0 += 1;
        if run.verdict == Verdict::Handled {
            return Ok(());
        }
        counts.1 += 1;
        let sig = signature(target, run.verdict, &run.stderr);
        if let Some(seen) = self.findings.get_mut(&sig) {
            seen.0 += 1;
            return Ok(());
        }
        let sub = findings_dir.join(target.name());
        std::fs::create_dir_all(&sub)?;
        let ext = target.file_name().rsplit('.').next().unwrap_or("bin");
        let path = sub.join(format!("{name}.{ext}"));
        std::fs::write(&path, input)?;
        std::fs::write(
            sub.join(format!("{name}.{ext}.txt")),
            format!("{sig}\n\n{}", run.stderr),
        )?;
        println!(
            "[{:>6.1} s] new finding: {sig} → {}",
            at.as_secs_f64(),
            path.display()
        );
        self.findings.insert(sig, (1, path, at));
        Ok(())
    }
}

impl Campaign {
    pub fn new(
        names: &[String],
        seed: u64,
        out: PathBuf,
        jobs: usize,
        timeout: u64,
        memory_gib: u64,
    ) -> Result<Self> {
        let targets: Vec<Target> = if names.is_empty() {
            Target::ALL.to_vec()
        } else {
            names
                .iter()
                .map(|n| {
                    Target::by_name(n)
                        .with_context(|| format!("unknown target {n:?} (see opde-fuzz targets)"))
                })
                .collect::<Result<_>>()?
        };
        if jobs == 0 {
            bail!("--jobs must be at least 1");
        }
        let mut corpus = Vec::new();
        for &t in &targets {
            for (_, bytes) in seeds(t)? {
                corpus.push((t, bytes));
            }
        }
        Ok(Self {
            targets,
            corpus,
            seed,
            out,
            jobs,
            timeout: Duration::from_secs(timeout),
            memory_gib,
        })
    }

    /// Fuzzes for `duration`; returns the number of distinct findings.
    pub fn run(self, duration: Duration) -> Result<usize> {
        let findings_dir = self.out.join("findings");
        let work = self.out.join("work");
        std::fs::create_dir_all(&findings_dir)?;
        std::fs::create_dir_all(&work)?;
        println!(
            "fuzzing {} targets ({} seeds) for {} s, {} job(s), {} s timeout, {} GiB address space; findings in {}",
            self.targets.len(),
            self.corpus.len(),
            duration.as_secs(),
            self.jobs,
            self.timeout.as_secs(),
            self.memory_gib,
            findings_dir.display()
        );
        let tally = Arc::new(Mutex::new(Tally::default()));
        let start = Instant::now();
        let this = Arc::new(self);
        let workers: Vec<_> = (0..this.jobs)
            .map(|job| {
                let (this, tally, work, findings_dir) = (
                    this.clone(),
                    tally.clone(),
                    work.clone(),
                    findings_dir.clone(),
                );
                std::thread::spawn(move || -> Result<()> {
                    let mut rng = ChaCha8Rng::seed_from_u64(this.seed);
                    rng.set_stream(job as u64);
                    let dir = work.join(format!("job{job}"));
                    std::fs::create_dir_all(&dir)?;
                    let mut n = 0u64;
                    while start.elapsed() < duration {
                        let (target, seed) = &this.corpus[rng.random_range(0..this.corpus.len())];
                        let input = mutate(&mut rng, seed, target.is_text());
                        let file = dir.join(target.file_name());
                        std::fs::write(&file, &input)?;
                        let mut run = execute(*target, &file, this.timeout, this.memory_gib)?;
                        if run.accepted && cut_short(*target, seed, &input) {
                            run.verdict = Verdict::Silent;
                            run.stderr = format!(
                                "oracle: a file cut short was accepted: {} of {} bytes\n",
                                input.len(),
                                seed.len()
                            );
                        }
                        n += 1;
                        let name = format!("{}-{job}-{n}", run.verdict.name());
                        tally.lock().expect("no panics hold the lock").record(
                            *target,
                            &run,
                            &input,
                            &name,
                            &findings_dir,
                            start.elapsed(),
                        )?;
                    }
                    Ok(())
                })
            })
            .collect();
        for w in workers {
            w.join()
                .map_err(|_| anyhow::anyhow!("a fuzz worker panicked"))??;
        }
        let t = tally.lock().expect("workers are done");
        let secs = start.elapsed().as_secs_f64();
        println!(
            "\n{} executions in {secs:.0} s ({:.1} per second)",
            t.execs,
            t.execs as f64 / secs
        );
        println!("target         execs   failing");
        for (name, (n, bad)) in &t.by_target {
            println!("{name:<14} {n:>6} {bad:>9}");
        }
        println!("{} distinct findings", t.findings.len());
        for (sig, (count, path, at)) in &t.findings {
            println!(
                "  {count:>5} × {sig} (first at {:.0} s: {})",
                at.as_secs_f64(),
                path.display()
            );
        }
        let failing: u64 = t.by_target.values().map(|(_, bad)| bad).sum();
        // The plain closing line CI reads: handled inputs pass, the others fail.
        println!("fuzz: {} passed, {failing} failed", t.execs - failing);
        let _ = std::fs::remove_dir_all(&work);
        Ok(t.findings.len())
    }
}

/// Replays every kept input under `dir/TARGET/FILE` (text reports `*.txt` skipped).
pub fn replay(dir: &Path, timeout: u64, memory_gib: u64) -> Result<usize> {
    let (mut bad, mut total) = (0, 0);
    let scratch = std::env::temp_dir().join(format!("opde-fuzz-replay-{}", std::process::id()));
    std::fs::create_dir_all(&scratch)?;
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    for sub in entries {
        let name = sub.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let target = Target::by_name(name)
            .with_context(|| format!("{}: not a target name", sub.display()))?;
        let mut files: Vec<PathBuf> = std::fs::read_dir(&sub)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_none_or(|e| e != "txt"))
            .collect();
        files.sort();
        for f in files {
            // The target reads its input under the name it expects (the extension picks the format).
            let input = scratch.join(target.file_name());
            std::fs::copy(&f, &input)?;
            let run = execute(target, &input, Duration::from_secs(timeout), memory_gib)?;
            total += 1;
            // A file once accepted in silence (cut short, say) must now be refused.
            let silent_before = f
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("silent"));
            let refused = run.verdict == Verdict::Handled && !run.accepted;
            if run.verdict != Verdict::Handled || (silent_before && !refused) {
                bad += 1;
                println!(
                    "{}: {} {}",
                    f.display(),
                    run.verdict.name(),
                    run.stderr.lines().next().unwrap_or("")
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    println!("{total} inputs replayed, {bad} still failing");
    Ok(bad)
}
