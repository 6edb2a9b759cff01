//! The batch call a cell makes, checked against the command line: loads `models/object-2`,
//! makes a synthetic bin of 20 parts seen by the simulated Zivid, draws one initial pose per
//! part the way a pose estimator errs, predicts all 20 in one call, then runs the same scene and
//! poses through `opde predict --json` and asserts that every decision, reflection mass and
//! probability is the same.
//!
//! ```sh
//! cargo build --release -p opde && cargo run --release -p opde-api --example predict_bin
//! ```
//!
//! Should print 20 decisions and end with "the library and opde predict agree on all 20 poses".

use std::path::{Path, PathBuf};
use std::process::Command;

use opde_api::object::shipped_model;
use opde_api::sample_bin::SampleBin;
use opde_api::{Model, PoseResult, PredictReport, RuleChoice, Scene};
use opde_data::read_poses;
use opde_synth::object::SynthObject;

const PARTS: usize = 20;
const SEED: u64 = 4242;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = Model::load_cpu(&shipped_model("object-2"))?;
    let object = SynthObject::load("builtin:object-2", 1)?;
    model.check_object(&object.spec)?;

    // A bin of 20 parts, its depth image, camera and initial poses written where `opde predict`
    // reads them, and the poses read back as any caller's poses are.
    let bin = SampleBin::zivid("builtin:object-2", PARTS, SEED)?;
    let dir = std::env::temp_dir().join(format!("opde-predict-bin-{}", std::process::id()));
    let files = bin.write(&dir)?;
    let (depth, cam) = (&bin.depth, &bin.camera);
    let poses_file = files.poses_json.clone();
    let poses: Vec<_> = read_poses(&poses_file, None)?
        .into_iter()
        .map(|p| p.cam_from_obj)
        .collect();

    // The library: the scene indexed once, 20 poses in one call.
    let scene = Scene::from_depth(depth, &cam.intrinsics(), cam.depth_scale)?;
    let rule = model.rule(&RuleChoice::default())?;
    let results = model.predict(&scene, &poses, &rule, 0)?;
    for (i, r) in results.iter().enumerate() {
        println!("pose {i:2}: {}", describe(r));
    }
    // As text, as the command prints it (f32 numbers in their shortest form), then parsed.
    let ours: serde_json::Value = serde_json::from_str(&serde_json::to_string(
        &PredictReport::new(&model, rule, &results, None, false),
    )?)?;

    // The same through the command line.
    let out = Command::new(opde_binary()?)
        .args(["predict", "--json", "--model"])
        .arg(model.dir())
        .arg("--cloud")
        .arg(&files.depth_png)
        .arg("--intrinsics")
        .arg(&files.camera_json)
        .arg("--poses")
        .arg(&poses_file)
        .output()?;
    assert!(
        out.status.success(),
        "opde predict failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    assert_eq!(
        ours["poses"], theirs["poses"],
        "the per-pose documents differ"
    );
    assert_eq!(ours["rule"], theirs["rule"]);
    let acts = results
        .iter()
        .filter(|r| r.action() == Some(opde_eval::Action::Act))
        .count();
    assert!(
        results.iter().any(|r| r.scored.is_ok()),
        "no pose was scored: the bin or the model is broken"
    );
    std::fs::remove_dir_all(&dir)?;
    println!(
        "the library and opde predict agree on all {PARTS} poses ({acts} certain under {})",
        ours["rule"]["policy"]["rule"]
    );
    Ok(())
}

fn describe(r: &PoseResult) -> String {
    match &r.scored {
        Ok(s) => {
            let [m0, m1] = s.reflection_mass();
            format!(
                "{:?}, reflection masses {m0:.3} / {m1:.3}, best window {:.1} %",
                s.outcome.action(),
                s.best_window.mass * 100.0
            )
        }
        Err(no) => format!("no decision: {}", no.reason),
    }
}

/// The `opde` binary beside this example's (`target/release/opde`), or `$OPDE_BIN`.
fn opde_binary() -> Result<PathBuf, String> {
    if let Ok(bin) = std::env::var("OPDE_BIN") {
        return Ok(bin.into());
    }
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join("opde"))
        .filter(|p| p.exists())
        .ok_or("build the command line first: cargo build --release -p opde (or set OPDE_BIN)")?;
    Ok(bin)
}
