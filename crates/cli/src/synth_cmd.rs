//! `opde synth`: generate a synthetic BOP dataset with a progress bar and a closing summary.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::Summary;
use opde_synth::noise::NoiseConfig;
use opde_synth::{SynthConfig, generate};

use crate::args::SynthArgs;
use crate::out::outln;

/// `N` or `LO..HI` (inclusive).
fn parse_range(text: &str, flag: &str) -> Result<(usize, usize)> {
    let bad = || format!("{flag} {text:?}: expected a count N or a range LO..HI");
    Ok(match text.split_once("..") {
        Some((lo, hi)) => (
            lo.trim().parse().with_context(bad)?,
            hi.trim()
                .trim_start_matches('=')
                .parse()
                .with_context(bad)?,
        ),
        None => {
            let n = text.trim().parse().with_context(bad)?;
            (n, n)
        }
    })
}

fn parse_noise(text: &str, flag: &str) -> Result<NoiseConfig> {
    NoiseConfig::from_name(text).map_err(|e| anyhow::anyhow!("{flag} {e}"))
}

fn parse_bin(text: &str) -> Result<BinConfig> {
    let dims: Vec<f32> = text
        .split(['x', 'X', ','])
        .map(|s| s.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--bin {text:?}: expected W×D×H in mm, e.g. 200x150x80"))?;
    let [w, d, h] = dims[..] else {
        bail!("--bin {text:?}: expected three sizes W×D×H in mm, e.g. 200x150x80");
    };
    Ok(BinConfig {
        inner_mm: [w, d, h],
        ..BinConfig::default()
    })
}

/// Raw arguments → a validated generator config.
fn settings(a: &SynthArgs) -> Result<SynthConfig> {
    let mut cfg = SynthConfig::new(&a.object);
    cfg.scenes = a.scenes;
    cfg.seed = a.seed;
    cfg.camera = match a.camera.as_str() {
        "zivid" => CameraConfig::zivid(),
        "small" => CameraConfig::small(),
        other => bail!("--camera {other:?}: expected zivid or small"),
    };
    cfg.instances = parse_range(&a.instances, "--instances")?;
    cfg.distractors = parse_range(&a.distractors, "--distractors")?;
    cfg.test_noise = parse_noise(&a.noise, "--noise")?;
    cfg.train_noise = parse_noise(&a.train_noise, "--train-noise")?;
    cfg.test_fraction = a.test_fraction;
    cfg.val_scenes = a.val_scenes;
    cfg.cal_scenes = a.cal_scenes;
    cfg.bin = parse_bin(&a.bin)?;
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(a: SynthArgs) -> Result<()> {
    let cfg = settings(&a)?;
    if let Some(n) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .ok();
    }
    generate_with_bar(&cfg, &a.out)?;
    Ok(())
}

/// [`generate`] with a progress bar, then the closing summary (also onboard's data stages).
pub fn generate_with_bar(cfg: &SynthConfig, out: &Path) -> Result<Summary> {
    let bar = crate::out::bar(
        cfg.total_scenes() as u64,
        "{spinner} scenes {pos}/{len} [{bar:30}] {per_sec} ETA {eta} {msg}",
    )?;
    let instances = AtomicUsize::new(0);
    let summary = generate(cfg, out, &|r| {
        let n = instances.fetch_add(r.instances, Ordering::Relaxed) + r.instances;
        bar.set_message(format!("{n} instances"));
        bar.inc(1);
    });
    bar.finish_and_clear();
    let s = summary.with_context(|| format!("opde synth into {}", out.display()))?;
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    let secs = s.wall.as_secs_f64();
    outln!(
        "{} scenes ({} train, {} test{}) of {} in {}: {} instances, {} with visibility ≥ 0.5",
        s.scenes,
        s.train_scenes,
        s.test_scenes,
        [(s.val_scenes, "val"), (s.cal_scenes, "cal")]
            .iter()
            .filter(|(n, _)| *n > 0)
            .map(|(n, name)| format!(", {n} {name}"))
            .collect::<String>(),
        cfg.object,
        out.display(),
        s.instances,
        s.visible_half
    );
    outln!(
        "{secs:.1} s, {:.2} scenes/s ({} threads); collider: {} convex pieces; {} piles dropped again",
        s.scenes as f64 / secs,
        rayon::current_num_threads(),
        s.convex_pieces,
        s.redropped
    );
    let per = |d: std::time::Duration| d.as_secs_f64() * 1000.0 / s.scenes as f64;
    outln!(
        "per scene: physics {:.0} ms, render {:.0} ms, noise {:.0} ms, write {:.0} ms",
        per(s.times.physics),
        per(s.times.render),
        per(s.times.noise),
        per(s.times.write)
    );
    outln!(
        "preview: {}",
        opde_synth::writer::preview_path(&opde_synth::dataset::scene_dir(out, cfg, 0)).display()
    );
    Ok(s)
}
