//! `opde eval --shift` and the certificate's envelope as a user meets them (issue 27): the suite's
//! one table on a small fixture, the same for the same seed; a pose outside the envelope gets
//! no decision with the gate named in the JSON; a wrong condition is refused by name.

use super::{opde, scratch, stderr, stdout};

fn tiny_dataset(name: &str) -> std::path::PathBuf {
    let data = scratch(name).join("data");
    let o = opde(&[
        "synth",
        "--scenes",
        "1",
        "--test-fraction",
        "1",
        "--instances",
        "8",
        "--seed",
        "6",
        "--out",
        data.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    data
}

fn shipped() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-2")
}

#[test]
fn the_shift_suite_prints_one_row_per_condition_and_rule_the_same_for_the_same_seed() {
    let data = tiny_dataset("shift-suite");
    let csv = data.parent().expect("root").join("cases.csv");
    let run = || {
        let o = opde(&[
            "eval",
            "--model",
            shipped().to_str().expect("utf-8"),
            "--data",
            data.to_str().expect("utf-8"),
            "--shift",
            "all",
            "--cases-csv",
            csv.to_str().expect("utf-8"),
            "--json",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_str::<serde_json::Value>(&stdout(&o)).expect("JSON")
    };
    let first = run();
    let rows = first["shift"]["rows"].as_array().expect("rows");
    let conditions = [
        "noise-x1",
        "noise-x2",
        "noise-x3",
        "heavy-tails",
        "decoy-turned",
        "decoy-beside",
        "decoy-off-part",
    ];
    assert_eq!(rows.len(), conditions.len() * 2, "{rows:?}");
    for (i, c) in conditions.iter().enumerate() {
        for (j, rule) in ["reflection", "pose"].iter().enumerate() {
            let r = &rows[2 * i + j];
            assert_eq!(r["condition"], *c);
            assert_eq!(r["rule"], *rule);
            assert!(
                r.get("task").is_none(),
                "the suite's rows carry no task key"
            );
            let (cases, decisions) = (
                r["cases"].as_u64().unwrap(),
                r["decisions"].as_u64().unwrap(),
            );
            assert!(cases >= 4 && decisions <= cases, "{r}");
        }
    }
    let lines = std::fs::read_to_string(&csv)
        .expect("written")
        .lines()
        .count();
    let cases: u64 = rows
        .iter()
        .step_by(2)
        .map(|r| r["cases"].as_u64().unwrap())
        .sum();
    assert_eq!(lines as u64, cases + 1, "one CSV row per case and a header");
    assert_eq!(run(), first, "the same seed gives the same table");

    let o = opde(&[
        "eval",
        "--model",
        shipped().to_str().expect("utf-8"),
        "--data",
        data.to_str().expect("utf-8"),
        "--shift",
        "noise-x0",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("heavy-tails"), "{}", stderr(&o));
}

/// Regression (issue 27): a pose outside the certificate's envelope is not decided, and the
/// JSON's `no_decision` names the gate. An envelope no fit can meet makes every pose outside.
#[test]
fn regression_a_pose_outside_the_envelope_gets_no_decision_naming_the_gate() {
    let data = tiny_dataset("shift-gate");
    let root = data.parent().expect("root").to_path_buf();
    let model = root.join("model");
    std::fs::create_dir_all(&model).expect("folder");
    for f in ["model.json", "model.safetensors", "part.ply"] {
        std::fs::copy(shipped().join(f), model.join(f)).expect("copied");
    }
    let path = model.join("model.json");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("JSON");
    assert!(
        meta["certification"]["envelope"].is_object(),
        "the shipped model carries its envelope"
    );
    meta["certification"]["envelope"]["position_sd_mm"] = serde_json::json!(1e-9);
    std::fs::write(&path, meta.to_string()).expect("written");
    let scene = data.join("test/000000");
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene.join("scene_gt.json")).expect("gt"))
            .expect("JSON");
    let poses = root.join("poses.json");
    std::fs::write(&poses, gt["0"].to_string()).expect("written");
    let o = opde(&[
        "predict",
        "--json",
        "--model",
        model.to_str().expect("utf-8"),
        "--cloud",
        scene.join("depth/000000.png").to_str().expect("utf-8"),
        "--intrinsics",
        scene.join("scene_camera.json").to_str().expect("utf-8"),
        "--poses",
        poses.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert!(
        doc["scoring"]
            .as_str()
            .is_some_and(|s| s.contains("certificate covers")),
        "{}",
        doc["scoring"]
    );
    let gated = doc["poses"]
        .as_array()
        .expect("poses")
        .iter()
        .filter(|p| {
            p["no_decision"]
                .as_str()
                .is_some_and(|r| r.starts_with("outside the certificate's envelope"))
        })
        .count();
    assert!(gated >= 4, "{}", stdout(&o));
    assert!(
        doc["poses"]
            .as_array()
            .expect("poses")
            .iter()
            .all(|p| p["result"]["action"] != "act"),
        "nothing outside the envelope is acted on"
    );
}
