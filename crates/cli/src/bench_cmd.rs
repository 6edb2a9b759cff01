//! `opde bench`: the network's speed on this machine (`opde_api::bench`), per repetition and
//! stage, in the layout of the PyTorch reference, so that the two can be run interleaved in one
//! sitting and compared (docs/performance.md).

use std::time::Duration;

use anyhow::{Result, bail};
use opde_api::bench::{BenchSettings, Row, bench};
use serde_json::json;

use crate::args::{BenchArgs, BenchImpl, BenchMode};
use crate::out::outln;

pub fn run(a: BenchArgs) -> Result<()> {
    if a.threads == 0 {
        bail!("--threads must be at least 1");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build_global()
        .map_err(|e| anyhow::anyhow!("cannot set up {} threads: {e}", a.threads))?;
    let rows = bench(&BenchSettings {
        mode: match a.mode {
            BenchMode::Infer => opde_api::bench::BenchMode::Infer,
            BenchMode::Train => opde_api::bench::BenchMode::Train,
        },
        backend: match a.backend {
            BenchImpl::Opde => opde_api::bench::BenchImpl::Opde,
            BenchImpl::Burn => opde_api::bench::BenchImpl::Burn,
        },
        config: a.config.clone(),
        candidates: a.candidates,
        warmup: a.warmup,
        reps: a.reps,
    })?;
    report(&a, &rows);
    Ok(())
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn report(a: &BenchArgs, rows: &[Row]) {
    let backend = match a.backend {
        BenchImpl::Opde => "opde",
        BenchImpl::Burn => "burn",
    };
    let mode = match a.mode {
        BenchMode::Infer => "infer",
        BenchMode::Train => "train",
    };
    if a.json {
        let rows: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                serde_json::Value::Object(
                    r.iter()
                        .map(|(k, d)| (k.to_string(), json!(ms(*d))))
                        .collect(),
                )
            })
            .collect();
        outln!(
            "{}",
            json!({"impl": backend, "mode": mode, "config": a.config, "threads": a.threads, "rows": rows})
        );
        return;
    }
    outln!(
        "opde bench: {mode}, {} config, {backend}, {} thread(s), {} repetitions after {} warm-up (ms)",
        a.config,
        a.threads,
        a.reps,
        a.warmup
    );
    outln!("| stage | min | median | max |");
    outln!("|---|---|---|---|");
    for (i, (name, _)) in rows[0].iter().enumerate() {
        let mut v: Vec<f64> = rows.iter().map(|r| ms(r[i].1)).collect();
        v.sort_by(f64::total_cmp);
        outln!(
            "| {name} | {:.2} | {:.2} | {:.2} |",
            v[0],
            v[v.len() / 2],
            v[v.len() - 1]
        );
    }
}
