//! `opde onboard MESH --out DIR`: a user's part from its mesh to a calibrated, certified,
//! evaluated model in one command, stage by stage through `opde_api::Onboard` (each stage the
//! library call of the opde command it names, printed as that command so a user can rerun it);
//! `DIR/onboard.json` records the settings and the finished stages, so rerunning the same
//! command continues where it stopped.

use anyhow::{Context, Result};
use opde_api::geometry_model::geometry_model;
use opde_api::object::{load_part, make_spec};
use opde_api::{Onboard, OnboardSettings, Stage};

use crate::args::OnboardArgs;
use crate::out::outln;

fn settings(a: &OnboardArgs) -> OnboardSettings {
    OnboardSettings {
        mesh: a.mesh.clone(),
        minutes: a.minutes,
        scenes: a.scenes,
        val_scenes: a.val_scenes,
        cal_scenes: a.cal_scenes,
        test_scenes: a.test_scenes,
        rules: a.rules.clone(),
        target: a.target.all,
        rule_targets: a.target.rules.clone(),
        axis: a.axis.clone(),
        cue_keypoints: a.cue_keypoints,
        scale: a.scale,
        seed: a.seed,
    }
}

/// Runs one stage through the library, printing what its command prints.
fn run_stage(o: &Onboard, stage: Stage) -> Result<()> {
    match stage {
        Stage::Object => {
            let s = o.object_settings();
            let spec = make_spec(&s, &load_part(&s)?)?;
            o.save_object(&spec)?;
            crate::object_cmd::print_summary(&spec, Some(&o.path("object.json")), None);
        }
        Stage::Synth => {
            let (cfg, out) = o.synth_config()?;
            crate::synth_cmd::generate_with_bar(&cfg, &out)?;
        }
        Stage::TestData => {
            let (cfg, out) = o.test_synth_config()?;
            crate::synth_cmd::generate_with_bar(&cfg, &out)?;
        }
        Stage::Train => {
            geometry_model(&o.geometry_settings())?;
            if o.settings.trains() {
                let s = o.train_settings(crate::train_cmd::GIT_REVISION)?;
                let summary = crate::train_cmd::train_with_bars(&s, "cpu")?;
                o.check_trained(&summary)?;
            }
        }
        Stage::Calibrate => {
            let mut calibrated = Vec::new();
            for scorer in o.settings.scorers() {
                outln!("scorer {}:", scorer.name());
                let (dir, s) = o.calibrate_settings(scorer)?;
                let model = crate::predict_cmd::load_model(&dir, "cpu")?;
                let run = crate::calibrate_cmd::calibrate_with_bar(model, &s)?;
                crate::calibrate_cmd::print(&dir, &run);
                calibrated.push((scorer, run.meta));
            }
            outln!("{}", o.ship(&calibrated)?.1);
        }
        Stage::Eval => {
            let mut scorers = Vec::new();
            for (scorer, dir, s) in o.eval_runs()? {
                outln!("scorer {} on the test scenes:", scorer.name());
                let m = crate::predict_cmd::load_model(&dir, "cpu")?;
                let report = crate::eval_cmd::evaluate_with_bar(&m, &s)?;
                crate::out::write_out(format_args!("{}", report.printed(&dir, &s)));
                scorers.push((scorer, m.meta().clone(), report));
            }
            outln!("report: {}", o.write_reports(&scorers)?.display());
        }
    }
    Ok(())
}

pub fn run(a: OnboardArgs) -> Result<()> {
    let mut o = Onboard::open(&a.out, settings(&a))?;
    let n = Stage::ALL.len();
    for (i, stage) in Stage::ALL.into_iter().enumerate() {
        let bar = format!("[{}{}]", "■".repeat(i + 1), "□".repeat(n - i - 1));
        if o.is_done(stage) {
            outln!("{bar} stage {}/{n} {}: done before", i + 1, stage.name());
            continue;
        }
        outln!(
            "{bar} stage {}/{n} {}: {}\n  $ opde {}",
            i + 1,
            stage.name(),
            o.describe(stage),
            o.command_line(stage)
        );
        run_stage(&o, stage).with_context(|| format!("stage {}", stage.name()))?;
        o.finish(stage)?;
    }
    outln!(
        "\nonboarded {}: model {}, report {}",
        o.settings.mesh,
        o.path("model").display(),
        o.path("report.md").display()
    );
    Ok(())
}
