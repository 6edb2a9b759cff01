//! The load test of `opde serve`, loopback only and bounded in requests and time. It starts
//! `opde serve --model models/object-2 --workers 1 --queue 16` as a child process and sends a
//! 20-pose Zivid bin (a 1944 × 1200 depth PNG, base64 in the JSON body):
//!
//! 1. the library call doing the same work (`Scene::parse` of the PNG, `Model::predict`, the
//!    document as text) in this process, 50 times, each followed by one request to the service:
//!    the medians of both give the service's per-request overhead;
//! 2. 1, 4 and 16 clients in a closed loop (each sends its next request when its answer came):
//!    throughput, p50 and p99 latency, failures; the saturating rate is the throughput at 16;
//! 3. an open loop at 4× the saturating rate: requests beyond the pool and queue must be
//!    answered 503 (never a time-out or a dropped connection), with the service's resident
//!    memory within 10 % of its peak at saturation;
//! 4. one good request after the overload, whose poses must equal the first answer's.
//!
//! ```sh
//! cargo build --release -p opde && cargo run --release -p opde-serve --example load
//! ```
//!
//! Asserts each of these and the per-request overhead bound (the median sequential request minus
//! the median library call ≤ 10 ms or ≤ 5 % of the request, whichever is larger),
//! and ends with "the service held under load". `--out FILE` writes the numbers as JSON.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use base64::Engine;
use opde_api::object::shipped_model;
use opde_api::sample_bin::SampleBin;
use opde_api::{Model, PredictReport, RuleChoice, Scene};
use opde_data::DepthOptions;
use opde_data::intrinsics::parse_intrinsics;

const PARTS: usize = 20;
const SEED: u64 = 3131;
/// Library calls and sequential requests, in turn, for the per-request overhead.
const PAIRED_CALLS: usize = 50;
/// (clients, requests in all) for the closed loops.
const CLOSED: [(usize, usize); 3] = [(1, 50), (4, 60), (16, 80)];
const OVERLOAD_FACTOR: f64 = 4.0;
const OVERLOAD_SECONDS: f64 = 20.0;
const QUEUE: usize = 16;
/// A client gives up on an answer after this long (the service's deadline is 60 s).
const CLIENT_TIMEOUT: Duration = Duration::from_secs(90);

/// One request's fate.
#[derive(Debug, Clone, Copy)]
enum Fate {
    Status(u16, Duration),
    /// No status line: a time-out, a reset or a closed connection.
    Dropped,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = parse_out()?;
    opde_model::keep_freed_memory();
    let model_dir = shipped_model("object-2");
    let bin = SampleBin::zivid("builtin:object-2", PARTS, SEED)?;
    let png = bin.depth_png();
    let body = serde_json::json!({
        "model": "object-2",
        "cloud": {
            "format": "depth_png",
            "data_base64": base64::engine::general_purpose::STANDARD.encode(&png),
            "intrinsics": bin.camera,
        },
        "poses": bin.poses_json(),
    })
    .to_string();
    let request = Arc::new(http_post(&body));
    println!(
        "request: a {PARTS}-pose Zivid bin, PNG {:.2} MB, body {:.2} MB",
        png.len() as f64 / 1e6,
        body.len() as f64 / 1e6
    );

    // 1. The library doing the same work in this process, call by call in turn with one request
    //    to the service, so that both see the same machine.
    let server = Server::start(&model_dir)?;
    let rss = RssSampler::start(server.child.id());
    let reference = match send(&server.addr, &request, true) {
        (Fate::Status(200, _), Some(text)) => serde_json::from_str::<serde_json::Value>(&text)?,
        (fate, text) => return Err(format!("the first request failed: {fate:?} {text:?}").into()),
    };
    let (library, one_client_median) = {
        let model = Model::load_cpu(&model_dir)?;
        let rule = model.rule(&RuleChoice::default())?;
        // The camera as the service reads it from the request.
        let depth = DepthOptions {
            camera: Some(parse_intrinsics(
                Path::new("intrinsics"),
                &serde_json::to_value(&bin.camera)?,
            )?),
            depth_scale: None,
        };
        let (mut lib, mut svc) = (Vec::new(), Vec::new());
        for _ in 0..PAIRED_CALLS {
            let t = Instant::now();
            let scene = Scene::parse(Path::new("depth.png"), "png", &png, &depth)?;
            let results = model.predict(&scene, &bin.cam_from_obj_init, &rule, 0)?;
            let text = serde_json::to_string(&PredictReport::new(
                &model,
                rule.clone(),
                &results,
                None,
                false,
            ))?;
            std::hint::black_box(text);
            lib.push(t.elapsed());
            match send(&server.addr, &request, false).0 {
                Fate::Status(200, t) => svc.push(t),
                fate => return Err(format!("a sequential request failed: {fate:?}").into()),
            }
        }
        (median(&mut lib), median(&mut svc))
    };
    println!(
        "{PAIRED_CALLS} library calls (parse, predict, document) in turn with {PAIRED_CALLS} requests: medians {:.1} ms and {:.1} ms",
        ms(library),
        ms(one_client_median)
    );

    // 2. Closed loops, then 3. the overload and 4. a good request after it.
    let mut rows = Vec::new();
    for (clients, requests) in CLOSED {
        rss.phase(&format!("{clients} clients"));
        let started = Instant::now();
        let fates = closed_loop(&server.addr, &request, clients, requests);
        rows.push(Row::new(
            &format!("{clients} clients"),
            fates,
            started.elapsed(),
        ));
    }
    let saturating = rows.last().map_or(0.0, |r| r.throughput);
    let rate = OVERLOAD_FACTOR * saturating;
    rss.phase("overload");
    let started = Instant::now();
    let fates = open_loop(&server.addr, &request, rate, OVERLOAD_SECONDS);
    rows.push(Row::new(
        &format!("open loop at {rate:.1}/s (4× saturation)"),
        fates,
        started.elapsed(),
    ));
    rss.phase("after");
    let after = send(&server.addr, &request, true);
    let peaks = rss.stop();

    // The table.
    println!(
        "\n| load | requests | 200 | 503 | other | dropped | throughput /s | p50 ms | p99 ms |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {} | {} | {:.2} | {:.0} | {:.0} |",
            r.name,
            r.requests,
            r.ok,
            r.busy,
            r.other,
            r.dropped,
            r.throughput,
            ms(r.p50),
            ms(r.p99)
        );
    }
    let peak = |phase: &str| peaks.iter().find(|(p, _)| p == phase).map_or(0, |p| p.1);
    let (rss_saturation, rss_overload) = (peak("16 clients"), peak("overload"));
    println!(
        "\nresident memory of the service: peak {:.1} MiB at 16 clients, {:.1} MiB in the overload",
        rss_saturation as f64 / 1024.0,
        rss_overload as f64 / 1024.0
    );
    // Signed: the two processes' medians differ by a few per cent either way.
    let overhead = ms(one_client_median) - ms(library);
    let bound = Duration::from_millis(10).max(one_client_median.mul_f64(0.05));
    println!(
        "per-request overhead: {:.1} ms median request − {:.1} ms median library call = {overhead:+.1} ms (bound {:.1} ms)",
        ms(one_client_median),
        ms(library),
        ms(bound)
    );
    let good_after = match &after {
        (Fate::Status(200, _), Some(text)) => {
            let got: serde_json::Value = serde_json::from_str(text)?;
            got["poses"] == reference["poses"]
        }
        _ => false,
    };
    println!(
        "a good request after the overload: {}, the same poses as the first answer: {good_after}",
        match after.0 {
            Fate::Status(code, t) => format!("{code} in {:.0} ms", ms(t)),
            Fate::Dropped => "dropped".into(),
        }
    );

    if let Some(path) = out {
        let doc = serde_json::json!({
            "request": {"poses": PARTS, "body_bytes": body.len(), "seed": SEED},
            "library_median_ms": ms(library),
            "sequential_request_median_ms": ms(one_client_median),
            "rows": rows.iter().map(Row::json).collect::<Vec<_>>(),
            "rss_kib": {"saturation": rss_saturation, "overload": rss_overload},
            "overhead_ms": overhead,
            "overhead_bound_ms": ms(bound),
            "good_after_overload": good_after,
        });
        std::fs::write(&path, serde_json::to_string_pretty(&doc)?)?;
    }

    // What must hold.
    for r in &rows[..CLOSED.len()] {
        assert_eq!(
            r.ok, r.requests,
            "{}: every request below saturation is answered 200",
            r.name
        );
    }
    let over = &rows[CLOSED.len()];
    assert!(over.busy > 0, "4× the saturating rate must meet 503s");
    assert_eq!(
        over.dropped + over.other,
        0,
        "an overload is answered 200 or 503, never dropped or timed out"
    );
    assert!(
        rss_overload as f64 <= 1.10 * rss_saturation as f64,
        "resident memory in the overload ({rss_overload} KiB) beyond 10 % over saturation's ({rss_saturation} KiB)"
    );
    assert!(
        good_after,
        "a good request after the overload must be answered as before"
    );
    assert!(
        overhead <= ms(bound),
        "the per-request overhead exceeds its bound"
    );
    println!("the service held under load");
    Ok(())
}

fn parse_out() -> Result<Option<PathBuf>, String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.as_slice() {
        [] => Ok(None),
        [flag, path] if flag == "--out" => Ok(Some(path.into())),
        _ => Err("usage: load [--out FILE.json]".into()),
    }
}

fn http_post(body: &str) -> Vec<u8> {
    let mut raw = format!(
        "POST /v1/predict HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        body.len()
    )
    .into_bytes();
    raw.extend_from_slice(body.as_bytes());
    raw
}

/// One request on its own connection; the body of the answer when `keep` is set.
fn send(addr: &str, request: &[u8], keep: bool) -> (Fate, Option<String>) {
    let t = Instant::now();
    let Ok(mut s) = TcpStream::connect(addr) else {
        return (Fate::Dropped, None);
    };
    let _ = s.set_read_timeout(Some(CLIENT_TIMEOUT));
    // A write cut short (the service answered 503 before reading the body) still has an answer
    // to read.
    let _ = s.write_all(request);
    let mut answer = Vec::new();
    let _ = s.read_to_end(&mut answer);
    let text = String::from_utf8_lossy(&answer);
    let status = text
        .strip_prefix("HTTP/1.1 ")
        .and_then(|r| r.get(..3))
        .and_then(|c| c.parse::<u16>().ok());
    match status {
        Some(code) => (
            Fate::Status(code, t.elapsed()),
            keep.then(|| {
                text.split_once("\r\n\r\n")
                    .map_or(String::new(), |(_, b)| b.to_string())
            }),
        ),
        None => (Fate::Dropped, None),
    }
}

fn closed_loop(addr: &str, request: &Arc<Vec<u8>>, clients: usize, requests: usize) -> Vec<Fate> {
    let per_client = requests.div_ceil(clients);
    let handles: Vec<_> = (0..clients)
        .map(|_| {
            let (addr, request) = (addr.to_string(), request.clone());
            std::thread::spawn(move || {
                (0..per_client)
                    .map(|_| send(&addr, &request, false).0)
                    .collect::<Vec<_>>()
            })
        })
        .collect();
    handles
        .into_iter()
        .flat_map(|h| h.join().expect("a client thread"))
        .collect()
}

/// Requests started at a fixed rate, each on its own thread, whatever the answers do.
fn open_loop(addr: &str, request: &Arc<Vec<u8>>, rate: f64, seconds: f64) -> Vec<Fate> {
    let n = (rate * seconds).ceil().max(1.0) as usize;
    let (tx, rx) = mpsc::channel();
    let start = Instant::now();
    for i in 0..n {
        let due = start + Duration::from_secs_f64(i as f64 / rate);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let (addr, request, tx) = (addr.to_string(), request.clone(), tx.clone());
        std::thread::spawn(move || {
            let _ = tx.send(send(&addr, &request, false).0);
        });
    }
    drop(tx);
    rx.iter().collect()
}

struct Row {
    name: String,
    requests: usize,
    ok: usize,
    busy: usize,
    other: usize,
    dropped: usize,
    throughput: f64,
    p50: Duration,
    p99: Duration,
}

impl Row {
    fn new(name: &str, fates: Vec<Fate>, wall: Duration) -> Self {
        let mut ok_times = Vec::new();
        let (mut busy, mut other, mut dropped) = (0, 0, 0);
        for f in &fates {
            match *f {
                Fate::Status(200, t) => ok_times.push(t),
                Fate::Status(503, _) => busy += 1,
                Fate::Status(_, _) => other += 1,
                Fate::Dropped => dropped += 1,
            }
        }
        let ok = ok_times.len();
        ok_times.sort();
        let pick = |q: f64| {
            ok_times
                .get(
                    ((ok as f64 * q).ceil() as usize)
                        .saturating_sub(1)
                        .min(ok.saturating_sub(1)),
                )
                .copied()
                .unwrap_or_default()
        };
        Self {
            name: name.to_string(),
            requests: fates.len(),
            ok,
            busy,
            other,
            dropped,
            throughput: ok as f64 / wall.as_secs_f64(),
            p50: pick(0.5),
            p99: pick(0.99),
        }
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "load": self.name, "requests": self.requests, "ok": self.ok, "503": self.busy,
            "other": self.other, "dropped": self.dropped, "throughput_per_s": self.throughput,
            "p50_ms": ms(self.p50), "p99_ms": ms(self.p99),
        })
    }
}

fn median(times: &mut [Duration]) -> Duration {
    times.sort();
    times[times.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// `opde serve` as a child process on an ephemeral loopback port.
struct Server {
    child: Child,
    addr: String,
}

impl Server {
    fn start(model: &Path) -> Result<Self, Box<dyn std::error::Error>> {
        let mut child = Command::new(opde_binary()?)
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--workers",
                "1",
                "--queue",
            ])
            .arg(QUEUE.to_string())
            .arg("--model")
            .arg(model)
            .stderr(Stdio::piped())
            .spawn()?;
        let mut err = child.stderr.take().ok_or("no stderr")?;
        let mut line = Vec::new();
        let mut byte = [0u8; 1];
        while !line.ends_with(b"\n") {
            if err.read(&mut byte)? == 0 {
                return Err(
                    format!("opde serve exited: {}", String::from_utf8_lossy(&line)).into(),
                );
            }
            line.push(byte[0]);
        }
        let line = String::from_utf8_lossy(&line).to_string();
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .ok_or_else(|| format!("no address in {line:?}"))?
            .to_string();
        // Drain the request log so the service never blocks on a full pipe.
        std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
        Ok(Self { child, addr })
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The service's resident memory (VmRSS), sampled every 50 ms; the peak per named phase.
struct RssSampler {
    phase: Arc<Mutex<String>>,
    peaks: Arc<Mutex<Vec<(String, u64)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl RssSampler {
    fn start(pid: u32) -> Self {
        let phase = Arc::new(Mutex::new(String::from("start")));
        let peaks = Arc::new(Mutex::new(Vec::<(String, u64)>::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (phase, peaks, stop) = (phase.clone(), peaks.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if let Some(kib) = vm_rss_kib(pid) {
                        let name = phase.lock().expect("phase").clone();
                        let mut p = peaks.lock().expect("peaks");
                        match p.iter_mut().find(|(n, _)| *n == name) {
                            Some(e) => e.1 = e.1.max(kib),
                            None => p.push((name, kib)),
                        }
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            })
        };
        Self {
            phase,
            peaks,
            stop,
            thread: Some(thread),
        }
    }

    fn phase(&self, name: &str) {
        *self.phase.lock().expect("phase") = name.to_string();
    }

    fn stop(mut self) -> Vec<(String, u64)> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.peaks.lock().expect("peaks").clone()
    }
}

fn vm_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The `opde` binary beside this example's (`target/release/opde`), or `$OPDE_BIN`.
fn opde_binary() -> Result<PathBuf, String> {
    if let Ok(bin) = std::env::var("OPDE_BIN") {
        return Ok(bin.into());
    }
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    exe.parent()
        .and_then(Path::parent)
        .map(|d| d.join("opde"))
        .filter(|p| p.exists())
        .ok_or_else(|| {
            "build the command line first: cargo build --release -p opde (or set OPDE_BIN)".into()
        })
}
