//! End-to-end tests of the `opde` binary, run as a user would.

mod catalogue;
mod serve;
mod shift;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn opde(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_opde"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/tests/fixtures")
        .join(name)
        .display()
        .to_string()
}

fn shared_data(rel: &str) -> Option<PathBuf> {
    let root = std::env::var_os("OPDE_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let p = root.join(rel);
    if p.exists() {
        Some(p)
    } else {
        skip_note(&p);
        None
    }
}

/// Each bad input fails with exit code 1 and exactly one line on stderr naming the file.
fn assert_one_line_error(o: &Output, must_contain: &[&str]) {
    assert_eq!(
        o.status.code(),
        Some(1),
        "stdout: {}\nstderr: {}",
        stdout(o),
        stderr(o)
    );
    let err = stderr(o);
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected:\n{err}"
    );
    assert!(err.starts_with("error: "), "{err}");
    for m in must_contain {
        assert!(err.contains(m), "{err:?} lacks {m:?}");
    }
}

#[test]
fn object_builtin_shaft_summary() {
    let o = opde(&["object", "builtin:shaft"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("revolution-symmetric surface"), "{out}");
    assert!(out.contains("the ends differ"), "{out}");
    assert!(out.contains("radius 16.62 mm"), "{out}");
}

#[test]
fn object_json_and_out_agree() {
    let dir = std::env::temp_dir().join(format!("opde-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("writable");
    let out = dir.join("shaft.json");
    let o = opde(&[
        "object",
        "builtin:shaft",
        "--json",
        "--keypoints",
        "8",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("saved")).expect("JSON");
    assert_eq!(printed, saved);
    assert_eq!(printed["keypoints_obj"].as_array().map(Vec::len), Some(8));
    assert_eq!(printed["units"], "mm");
    assert_eq!(printed["axis_source"], "builtin");
}

#[test]
fn object_with_given_axis_and_scale() {
    let o = opde(&[
        "object",
        &fixture("metres.stl"),
        "--scale",
        "1000",
        "--axis",
        "1,1,1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["axis_source"], "given");
    let m = &v["obj_from_sym"];
    let z = [
        m[0][2].as_f64().expect("n"),
        m[1][2].as_f64().expect("n"),
        m[2][2].as_f64().expect("n"),
    ];
    let s = 1.0 / 3f64.sqrt();
    assert!(z.iter().all(|c| (c.abs() - s).abs() < 1e-4), "{z:?}");
}

#[test]
fn bad_inputs_fail_in_one_line() {
    assert_one_line_error(
        &opde(&["info", &fixture("truncated.ply")]),
        &["truncated.ply", "ends early"],
    );
    assert_one_line_error(
        &opde(&["info", &fixture("lying_count.pcd")]),
        &["lying_count.pcd", "promises 100 points"],
    );
    assert_one_line_error(
        &opde(&["info", &fixture("nan_cloud.ply")]),
        &["nan_cloud.ply", "NaN"],
    );
    assert_one_line_error(
        &opde(&["object", &fixture("empty.stl")]),
        &["empty.stl", "no triangles"],
    );
    assert_one_line_error(
        &opde(&["object", &fixture("metres.stl")]),
        &["metres.stl", "metres", "1000"],
    );
    assert_one_line_error(&opde(&["object", "builtin:nope"]), &["builtin:shaft"]);
    assert_one_line_error(
        &opde(&["object", "builtin:shaft", "--axis", "1,2"]),
        &["--axis"],
    );
    assert_one_line_error(
        &opde(&["info", "/nonexistent.pcd"]),
        &["/nonexistent.pcd", "cannot read"],
    );
}

#[test]
fn info_warns_when_data_look_like_metres() {
    let o = opde(&["info", &fixture("metres.stl"), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["kind"], "mesh");
    assert!(
        v["warnings"][0]
            .as_str()
            .expect("a warning")
            .contains("metres"),
        "{v}"
    );
}

#[test]
fn info_on_the_real_pcd_and_depth_image() {
    let Some(pcd) = shared_data("keymatchnet-scene/point_cloud.pcd") else {
        return;
    };
    let o = opde(&["info", pcd.to_str().expect("utf-8"), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["points"], 29173);
    assert_eq!(v["unit_normals"], true);
    assert_eq!(v["warnings"].as_array().map(Vec::len), Some(0));

    let (Some(png), Some(cam)) = (
        shared_data("zivid-bin-wrs14/depth.png"),
        shared_data("zivid-bin-wrs14/camera_and_bin.json"),
    ) else {
        return;
    };
    let (png, cam) = (png.to_str().expect("utf-8"), cam.to_str().expect("utf-8"));
    let o = opde(&[
        "info",
        png,
        "--intrinsics",
        cam,
        "--depth-scale",
        "0.1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["organised"], serde_json::json!([1944, 1200]));
    let zmin = v["bounds"]["min_mm"][2].as_f64().expect("number");
    assert!((390.0..400.0).contains(&zmin), "{zmin}");
    // Without intrinsics the depth image is refused with the fix in the message.
    assert_one_line_error(&opde(&["info", png]), &["--intrinsics"]);
}

/// Says why a test skipped. Written to the stderr handle directly: the test harness captures
/// `println!`, and a skip should be visible in the normal test output.
fn skip_note(missing: &Path) {
    use std::io::Write as _;
    let _ = writeln!(
        std::io::stderr(),
        "skipped: {} is absent (the real test data live in ../shared/data beside the repository; set OPDE_SHARED_DATA)",
        missing.display()
    );
}

#[test]
fn object_takes_the_axis_of_a_bop_continuous_symmetry() {
    let dir = std::env::temp_dir().join(format!("opde-cli-bop-{}", std::process::id()));
    let models = dir.join("models");
    std::fs::create_dir_all(&models).expect("writable");
    // A shaft along z whose models_info.json declares the x axis: not the true axis, so the
    // result shows which one was used (the declared one wins over auto-detection).
    let mesh = opde_geom::mesh::revolve_profile(
        &[
            (0.0, 0.0),
            (5.0, 0.0),
            (5.0, 3.0),
            (3.0, 3.0),
            (3.0, 30.0),
            (0.0, 30.0),
        ],
        32,
    );
    opde_data::ply::write_ply_mesh(&models.join("obj_000007.ply"), &mesh).expect("writes");
    let mut info = opde_data::bop::ModelInfo::from_mesh(&mesh);
    info.symmetries_continuous
        .push(opde_data::bop::ContinuousSymmetry {
            axis: [1.0, 0.0, 0.0],
            offset: [0.0, 0.0, 0.0],
        });
    opde_data::bop::write_models_info(
        &models.join("models_info.json"),
        &[(7u32, info)].into_iter().collect(),
    )
    .expect("writes");
    let o = opde(&[
        "object",
        models.join("obj_000007.ply").to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(v["axis_source"], "bop");
    // The symmetry frame's z axis (third column of obj_from_sym) is the declared x axis.
    assert!(
        (v["obj_from_sym"][0][2].as_f64().expect("number").abs() - 1.0).abs() < 1e-6,
        "{}",
        v["obj_from_sym"]
    );
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("opde-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn synth_writes_a_bop_dataset_and_a_summary() {
    let out = scratch("synth");
    let o = opde(&[
        "synth",
        "--object",
        "builtin:object-1",
        "--scenes",
        "2",
        "--instances",
        "3..4",
        "--camera",
        "small",
        "--test-fraction",
        "0.5",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("2 scenes (1 train, 1 test) of builtin:object-1"),
        "{text}"
    );
    assert!(text.contains("per scene: physics"), "{text}");
    assert!(out.join("models/obj_000001.ply").exists());
    assert!(out.join("train/000000/preview/000000.png").exists());
    let scene =
        opde_data::bop::BopScene::read(&out.join("test/000001"), true).expect("BOP reads it");
    let n = scene.gt[&0].len();
    assert!((1..=4).contains(&n), "{n} instances");
    // A second run into the same folder refuses to overwrite it.
    let again = opde(&[
        "synth",
        "--scenes",
        "1",
        "--camera",
        "small",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_one_line_error(&again, &["already holds a dataset"]);
}

#[test]
fn synth_bad_arguments_fail_in_one_line() {
    let out = scratch("synth-bad");
    let o = out.to_str().expect("utf-8");
    assert_one_line_error(
        &opde(&["synth", "--instances", "0", "--out", o]),
        &["instances"],
    );
    assert_one_line_error(
        &opde(&["synth", "--instances", "9..3", "--out", o]),
        &["9..3"],
    );
    assert_one_line_error(
        &opde(&["synth", "--camera", "kinect", "--out", o]),
        &["zivid or small"],
    );
    assert_one_line_error(
        &opde(&[
            "synth", "--bin", "15x15x15", "--camera", "small", "--out", o,
        ]),
        &["does not fit", "--bin"],
    );
    assert_one_line_error(
        &opde(&["synth", "--object", "builtin:gear", "--out", o]),
        &["builtin:object-2"],
    );
}

#[test]
fn object_exports_a_builtin_mesh() {
    let dir = scratch("export");
    std::fs::create_dir_all(&dir).expect("writable");
    let stl = dir.join("part.stl");
    let o = opde(&[
        "object",
        "builtin:object-2",
        "--export",
        stl.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mesh = opde_data::read_mesh(&stl).expect("the exported STL reads back");
    assert_eq!(
        mesh.triangles.len(),
        opde_synth::parts::builtin_part("object-2")
            .expect("built in")
            .triangles
            .len()
    );
    assert!(
        stdout(&o).contains("not revolution-symmetric"),
        "{}",
        stdout(&o)
    );
}

/// The whole learning path from the command line on a tiny generated dataset: synth → train
/// (a few steps) → predict on a test image (JSON checked) → eval, plus the bad-input cases of
/// predict and eval.
#[test]
fn synth_train_predict_eval_on_a_tiny_dataset() {
    let root = scratch("pipeline");
    let data = root.join("data");
    let run = root.join("run");
    let d = data.to_str().expect("utf-8");
    let r = run.to_str().expect("utf-8");
    let o = opde(&[
        "synth",
        "--scenes",
        "3",
        "--instances",
        "6",
        "--camera",
        "small",
        "--seed",
        "2",
        "--test-fraction",
        "0.34",
        "--val-scenes",
        "1",
        "--cal-scenes",
        "1",
        "--out",
        d,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("1 val, 1 cal"), "{}", stdout(&o));
    let tiny_run = |out: &str| {
        opde(&[
            "train",
            "--data",
            d,
            "--out",
            out,
            "--steps",
            "4",
            "--validate-every",
            "2",
            "--candidates",
            "32",
            "--val-cases",
            "3",
            "--variants",
            "1",
            "--threads",
            "1",
        ])
    };
    let o = tiny_run(r);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("at step 4"), "{}", stdout(&o));
    // Reproducible training (issue 14): the same seed, data and thread count give identical
    // weights (with their parameter ids), metadata and tables; wall times live in their own
    // files. (optimizer.bpk holds the same moments in the order of burn's hash map.)
    let run2 = root.join("run2");
    let o = tiny_run(run2.to_str().expect("utf-8"));
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "last/model.safetensors",
        "last/model.json",
        "last/train-weights.bpk",
        "last/state.json",
        "best/model.safetensors",
        "best/model.json",
        "loss.csv",
        "validation.csv",
        "validation.md",
    ] {
        let read = |dir: &Path| std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(
            read(&run) == read(&run2),
            "{f} differs between two runs of one seed"
        );
    }
    assert!(run.join("timings.csv").exists() && run.join("last/timing.json").exists());
    for f in [
        "run.json",
        "loss.csv",
        "loss.png",
        "validation.csv",
        "validation.md",
    ] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    for f in [
        "model.safetensors",
        "model.json",
        "optimizer.bpk",
        "state.json",
    ] {
        assert!(run.join("last").join(f).exists(), "last/{f} missing");
    }
    let csv = std::fs::read_to_string(run.join("loss.csv")).expect("written");
    assert_eq!(csv.lines().count(), 5, "header + 4 steps:\n{csv}");
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("run.json")).expect("written"))
            .expect("JSON");
    assert_eq!(
        info["validation_split"], "val",
        "validates on the held-out split"
    );
    assert_eq!(info["train"]["correct_sampling"], true);
    // Regression: the revision was looked up from the working directory, so a run started
    // outside the checkout recorded "unknown"; it is the binary's own now.
    assert_eq!(info["git_revision"], env!("OPDE_GIT_REVISION"));
    // Resuming to 6 steps continues the same run; a fresh run into the same folder is refused.
    let o = opde(&["train", "--data", d, "--out", r, "--steps", "6", "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("at step 6"), "{}", stdout(&o));
    let o = opde(&["train", "--data", d, "--out", r, "--steps", "2"]);
    assert_one_line_error(&o, &["already holds a run", "--resume"]);
    let o = opde(&["train", "--data", d, "--out", r, "--threads", "0"]);
    assert_one_line_error(&o, &["--threads must be at least 1"]);
    // A fine-tune from that model with keypoints on the part's cue.
    let cue = root.join("cue.json");
    let o = opde(&[
        "object",
        "builtin:object-2",
        "--axis",
        "z",
        "--cue-keypoints",
        "8",
        "--out",
        cue.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("8 of them on the revolution cue"),
        "{}",
        stdout(&o)
    );
    let tuned = root.join("tuned");
    let last = run.join("last");
    let o = opde(&[
        "train",
        "--data",
        d,
        "--out",
        tuned.to_str().expect("utf-8"),
        "--init-from",
        last.to_str().expect("utf-8"),
        "--object",
        cue.to_str().expect("utf-8"),
        "--steps",
        "2",
        "--candidates",
        "32",
        "--val-cases",
        "2",
        "--variants",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tuned.join("last/model.json")).expect("written"),
    )
    .expect("JSON");
    assert_eq!(
        meta["object"]["cue_keypoints"], 8,
        "the run used the given spec"
    );
    let o = opde(&[
        "train",
        "--data",
        d,
        "--out",
        root.join("bad-init").to_str().expect("utf-8"),
        "--init-from",
        d,
        "--steps",
        "2",
    ]);
    assert_one_line_error(&o, &["--init-from", "not a model folder"]);

    // predict on the test scene with its own ground truth as the initial poses.
    let scene = data.join("test/000002");
    let s = scene.to_str().expect("utf-8");
    let gt = scene.join("scene_gt.json");
    let model = run.join("best");
    let m = model.to_str().expect("utf-8");
    let plot = root.join("p.png");
    let o = opde(&[
        "predict",
        "--model",
        m,
        "--bop",
        s,
        "--image",
        "0",
        "--poses",
        gt.to_str().expect("utf-8"),
        "--json",
        "--timings",
        "--plot",
        plot.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    let poses = v["poses"].as_array().expect("poses");
    assert_eq!(poses.len(), 6);
    let scored: Vec<&serde_json::Value> = poses.iter().filter_map(|p| p.get("result")).collect();
    assert!(!scored.is_empty(), "no pose was scored: {v}");
    for res in &scored {
        let probs: Vec<f64> = res["probs"]
            .as_array()
            .expect("probs")
            .iter()
            .map(|p| p.as_f64().expect("number"))
            .collect();
        assert_eq!(probs.len(), 720);
        assert!((probs.iter().sum::<f64>() - 1.0).abs() < 1e-3);
        assert!(res["times_ms"]["encoder"].as_f64().expect("timed") > 0.0);
        assert!(["act", "reorient"].contains(&res["action"].as_str().expect("action")));
    }
    assert!(root.join("p-000.png").exists(), "numbered plots");
    // The human table.
    let o = opde(&[
        "predict",
        "--model",
        m,
        "--bop",
        s,
        "--image",
        "0",
        "--poses",
        gt.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("decision"), "{}", stdout(&o));

    // Bad input: a scaled rotation, a pose far from the points, a cloud in metres.
    let predict_scene = |name: &str, poses: &str, json: bool| {
        let path = root.join(name);
        std::fs::write(&path, poses).expect("writable");
        let p = path.to_str().expect("utf-8");
        let mut args = vec![
            "predict", "--model", m, "--bop", s, "--image", "0", "--poses", p,
        ];
        if json {
            args.push("--json");
        }
        opde(&args)
    };
    let o = predict_scene(
        "bad.json",
        r#"[{"cam_R_m2c": [2,0,0, 0,1,0, 0,0,1], "cam_t_m2c": [0,0,500]}]"#,
        false,
    );
    assert_one_line_error(&o, &["bad.json", "pose 0", "not orthonormal"]);
    let o = predict_scene(
        "far.json",
        r#"[{"cam_R_m2c": [1,0,0, 0,1,0, 0,0,1], "cam_t_m2c": [5000,0,500]}]"#,
        true,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    let why = v["poses"][0]["no_decision"].as_str().expect("a reason");
    assert!(why.contains("no scene point"), "{why}");
    let far = root.join("far.json");
    let metres = root.join("metres.ply");
    let cloud = opde_geom::PointCloud::new(vec![
        opde_geom::nalgebra::Point3::new(0.0, 0.0, 0.5),
        opde_geom::nalgebra::Point3::new(0.01, 0.0, 0.5),
    ]);
    opde_data::ply::write_ply(&metres, &cloud, &[], opde_data::ply::PlyEncoding::Ascii)
        .expect("writes");
    let o = opde(&[
        "predict",
        "--model",
        m,
        "--cloud",
        metres.to_str().expect("utf-8"),
        "--poses",
        far.to_str().expect("utf-8"),
    ]);
    assert_one_line_error(&o, &["millimetres", "metres"]);

    // calibrate fits the temperatures on val/, certifies the thresholds on cal/ and writes both
    // into model.json; eval then decides with them.
    let calibrated = root.join("calibrated");
    std::fs::create_dir_all(&calibrated).expect("writable");
    for f in ["model.safetensors", "model.json"] {
        std::fs::copy(model.join(f), calibrated.join(f)).expect("copies");
    }
    let c = calibrated.to_str().expect("utf-8");
    for (split, why) in [
        ("val", "training chose"),
        ("test", "frozen before test is read"),
        ("train", "trained on it"),
    ] {
        let o = opde(&["calibrate", "--model", c, "--data", d, "--cal-split", split]);
        assert_one_line_error(&o, &["refusing to certify", split, why, "--cal-scenes"]);
    }
    let o = opde(&["calibrate", "--model", c, "--data", d, "--split", "cal"]);
    assert_one_line_error(
        &o,
        &["refusing to certify", "the temperatures are fitted on it"],
    );
    let o = opde(&["calibrate", "--model", c, "--data", d]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("calibrated (revolution T = "), "{out}");
    assert!(out.contains("certification on cal"), "{out}");
    // Six cal cases cannot show 99 % precision: nothing is certified, and it says why.
    assert!(out.contains("not certified: decides nothing"), "{out}");
    assert!(out.contains("needs ≥ 299 decisions"), "{out}");
    assert!(out.contains("expected calibration error"), "{out}");
    assert!(calibrated.join("reliability.png").exists(), "{out}");
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(calibrated.join("model.json")).expect("written"),
    )
    .expect("JSON");
    let t = meta["calibration"]["reflection_temperature"]
        .as_f64()
        .expect("a temperature");
    assert!(t > 0.0 && meta["calibration"]["split"] == "val", "{meta}");
    // Provenance without machine paths: the dataset's name, seed and a content hash.
    let cal = &meta["certification"]["data"];
    assert_eq!(cal["dataset"], "data", "{meta}");
    assert_eq!(cal["split"], "cal");
    assert_eq!(cal["seed"], 2);
    assert_eq!(cal["sha256"].as_str().map(str::len), Some(64));
    assert!(
        !meta.to_string().contains(root.to_str().expect("utf-8")),
        "{meta}"
    );
    let rules = meta["certification"]["rules"].as_array().expect("rules");
    assert_eq!(rules.len(), 2);
    assert!(
        rules
            .iter()
            .all(|r| r["certificate"]["threshold"].is_null())
    );
    let o = opde(&["eval", "--model", c, "--data", d]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("reflection: not certified, decides nothing"),
        "{out}"
    );
    assert!(
        out.contains("| reflection | not certified | 0 | 0 | 0.0 |"),
        "{out}"
    );
    // --tau overrides the certificate, says so, and --dump-wrong writes every wrong decision.
    let wrong = root.join("wrong");
    let o = opde(&[
        "eval",
        "--model",
        c,
        "--data",
        d,
        "--tau",
        "0.5",
        "--json",
        "--dump-wrong",
        wrong.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert!(
        v["rules"][0]
            .as_str()
            .is_some_and(|r| r.contains("given with --tau (overrides")),
        "{v}"
    );
    let wrong_count: u64 = v["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| r["wrong"].as_u64().expect("a count"))
        .sum();
    let files = |ext: &str| {
        std::fs::read_dir(&wrong)
            .expect("written")
            .filter(|e| {
                e.as_ref()
                    .expect("entry")
                    .path()
                    .extension()
                    .is_some_and(|x| x == ext)
            })
            .count() as u64
    };
    assert_eq!(files("json"), wrong_count, "{v}");
    assert_eq!(files("png"), wrong_count);
    assert_eq!(files("ply"), wrong_count);
    // A rule's own target: certified (and printed) at it, the others at the plain one.
    let o = opde(&[
        "calibrate",
        "--model",
        c,
        "--data",
        d,
        "--target",
        "0.99,reflection=0.95",
        "--dry-run",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("| reflection (target 95.0 %) |"), "{out}");
    assert!(out.contains("precision ≥ 95.0 %"), "{out}");
    assert!(out.contains("| pose | "), "{out}");
    // A model certified for a symmetry rule is evaluated on it without --also.
    let o = opde(&[
        "calibrate",
        "--model",
        c,
        "--data",
        d,
        "--rules",
        "reflection,pose,2-fold",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = opde(&["eval", "--model", c, "--data", d, "--limit", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("| 2-fold |"), "{}", stdout(&o));
    // The view-dependent measurement needs enough fitting cases, and says so.
    let o = opde(&[
        "calibrate",
        "--model",
        c,
        "--data",
        d,
        "--view-temperatures",
        "--dry-run",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("needs at least 30 fitting cases"),
        "{}",
        stderr(&o)
    );
    // A rerun certifying with the kept temperatures refuses the data they were fitted on.
    let o = opde(&[
        "calibrate",
        "--model",
        c,
        "--data",
        d,
        "--keep-temperatures",
        "--cal-split",
        "val",
    ]);
    assert_one_line_error(&o, &["refusing to certify", "val"]);
    let o = opde(&[
        "calibrate",
        "--model",
        c,
        "--data",
        d,
        "--split",
        "test",
        "--dry-run",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("optimistic"), "{}", stderr(&o));
    let o = opde(&[
        "eval",
        "--model",
        c,
        "--data",
        d,
        "--pose-noise",
        "0.25,1,0.5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("σ 0.25 mm, 1° tilt"), "{}", stdout(&o));
    let o = opde(&["eval", "--model", c, "--data", d, "--pose-noise", "1,3"]);
    assert!(
        !o.status.success() && stderr(&o).contains("MM,DEG,DEG"),
        "{}",
        stderr(&o)
    );

    // eval prints the paper's table; a model for another part is refused.
    let report = root.join("report.md");
    let o = opde(&[
        "eval",
        "--model",
        m,
        "--data",
        d,
        "--report",
        report.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("| object | instances | task |"),
        "{}",
        stdout(&o)
    );
    assert!(
        std::fs::read_to_string(&report)
            .expect("written")
            .contains("pose")
    );
    let other = root.join("other");
    let o = opde(&[
        "synth",
        "--scenes",
        "1",
        "--instances",
        "2",
        "--camera",
        "small",
        "--object",
        "builtin:shaft",
        "--test-fraction",
        "1",
        "--out",
        other.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = opde(&[
        "eval",
        "--model",
        m,
        "--data",
        other.to_str().expect("utf-8"),
    ]);
    assert_one_line_error(&o, &["trained for object", "object-2", "shaft"]);
    // Regression: predict on a scene of another part's dataset ran and printed distributions.
    let other_scene = other.join("test").join("000000");
    let other_gt = other_scene.join("scene_gt.json");
    let o = opde(&[
        "predict",
        "--model",
        m,
        "--bop",
        other_scene.to_str().expect("utf-8"),
        "--image",
        "0",
        "--poses",
        other_gt.to_str().expect("utf-8"),
    ]);
    assert_one_line_error(&o, &["not the model's part", "object-2", "shaft"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn onboard_runs_every_stage_resumes_and_refuses_other_settings() {
    let root = scratch("onboard");
    let dir = root.join("part");
    let mesh = root.join("cap.stl");
    std::fs::create_dir_all(&root).expect("writable");
    let o = opde(&[
        "object",
        "builtin:object-2",
        "--export",
        mesh.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let args = [
        "onboard",
        mesh.to_str().expect("utf-8"),
        "--out",
        dir.to_str().expect("utf-8"),
        "--minutes",
        "0.1",
        "--scenes",
        "2",
        "--val-scenes",
        "1",
        "--cal-scenes",
        "1",
        "--test-scenes",
        "1",
    ];
    let o = opde(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for stage in ["object", "synth", "train", "calibrate", "test-data", "eval"] {
        assert!(
            out.contains(&format!(" {stage}: ")),
            "stage {stage}:\n{out}"
        );
    }
    assert!(out.contains("$ opde synth --object"), "{out}");
    let report = std::fs::read_to_string(dir.join("report.md")).expect("written");
    assert!(report.contains("## Certified thresholds"), "{report}");
    assert!(report.contains("## On the fresh test scenes"), "{report}");
    assert!(dir.join("model/reliability.png").exists());
    // The dataset uses the onboarded spec as it is.
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("object.json")).expect("written"))
            .expect("JSON");
    let ds: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("data/models/opde_objects.json")).expect("written"),
    )
    .expect("JSON");
    assert_eq!(ds["1"], spec);
    // A rerun finds every stage done; other settings into the same folder are refused.
    let o = opde(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        stdout(&o).matches("done before").count(),
        6,
        "{}",
        stdout(&o)
    );
    let mut other = args.to_vec();
    other[5] = "0.2";
    let o = opde(&other);
    assert_one_line_error(&o, &["onboarded with other settings"]);
    let _ = std::fs::remove_dir_all(&root);
}

/// `opde onboard --minutes 0`, small: no train scenes, no training; the geometry-alone model
/// is calibrated, shipped without weights, evaluated, and loads where any model does.
#[test]
fn onboard_without_training_ships_the_geometry_alone_model() {
    let root = scratch("onboard-geometry");
    let dir = root.join("part");
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/test-parts/pin-key.stl");
    let o = opde(&[
        "onboard",
        mesh.to_str().expect("utf-8"),
        "--out",
        dir.to_str().expect("utf-8"),
        "--minutes",
        "0",
        "--val-scenes",
        "2",
        "--cal-scenes",
        "2",
        "--test-scenes",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("train --data") && out.contains("--geometry-only"),
        "{out}"
    );
    assert!(out.contains("--evidence only"), "{out}");
    assert!(
        out.contains("shipped as") && out.contains("the geometry scorer"),
        "{out}"
    );
    assert!(!dir.join("data/train").exists(), "no train scenes");
    assert!(!dir.join("run").exists(), "no training run");
    let model = dir.join("model");
    assert!(!model.join("model.safetensors").exists(), "no weights");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).expect("written"))
            .expect("JSON");
    assert_eq!(meta["evidence"]["network"], false);
    assert_eq!(meta["config"]["refine_axis"], true);
    assert!(meta["calibration"].is_object() && meta["certification"].is_object());
    let text = meta.to_string();
    assert!(
        !text.contains(root.to_str().expect("utf-8")),
        "an absolute path in model.json"
    );
    let report = std::fs::read_to_string(dir.join("report.md")).expect("written");
    assert!(
        report.contains("| geometry (shipped) | reflection |"),
        "{report}"
    );
    assert!(report.contains("training: none"), "{report}");
    assert!(report.contains("## What the view supports"), "{report}");
    assert!(report.contains("| pose | "), "{report}");
    // It predicts like any model, and refuses a calibration with a network it has not.
    let scene = dir.join("test-data/test/000000");
    let m = model.to_str().expect("utf-8");
    let o = opde(&[
        "predict",
        "--model",
        m,
        "--bop",
        scene.to_str().expect("utf-8"),
        "--image",
        "0",
        "--poses",
        scene.join("scene_gt.json").to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("reflection_mass"), "{}", stdout(&o));
    let data = dir.join("data");
    let o = opde(&[
        "calibrate",
        "--model",
        m,
        "--data",
        data.to_str().expect("utf-8"),
        "--evidence",
        "with",
        "--dry-run",
    ]);
    assert_one_line_error(&o, &["no network", "--evidence only"]);
    // The demo runs a bin of the model's own part; without --part it says what to pass.
    let demo = root.join("demo");
    let part = dir.join("object.json");
    let o = opde(&[
        "demo",
        "--model",
        m,
        "--part",
        part.to_str().expect("utf-8"),
        "--instances",
        "3",
        "--policy",
        "reflection",
        "--out",
        demo.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("3 × pin-key"), "{}", stdout(&o));
    assert!(demo.join("scene.png").exists());
    let o = opde(&["demo", "--model", m, "--out", demo.to_str().expect("utf-8")]);
    assert_one_line_error(&o, &["--part", "object.json", "pin-key"]);
    let _ = std::fs::remove_dir_all(&root);
}

/// The README's first command, smaller: the shipped object-2 model on a fresh bin.
#[test]
fn demo_runs_the_shipped_model_on_a_fresh_bin() {
    let out = scratch("demo");
    let o = opde(&[
        "demo",
        "--instances",
        "4",
        "--seed",
        "5",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for want in [
        "part",
        "visib",
        "reflection",
        "pose task",
        "reflection task",
        "scene.png",
    ] {
        assert!(text.contains(want), "{want:?} missing from:\n{text}");
    }
    assert!(out.join("scene.png").exists());
    let judged = std::fs::read_dir(&out).expect("written").count() - 1;
    let rows = text
        .lines()
        .filter(|l| l.contains('%') && !l.contains("task"))
        .count();
    assert!(
        judged >= 1 && rows >= 4,
        "{judged} plots, {rows} rows:\n{text}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// `opde cell` end to end on a small bin: the table, the strip, the step log and the binomial
/// line a user reads.
#[test]
fn cell_runs_both_strategies_and_prints_the_table() {
    let out = scratch("cell");
    let log = out.join("steps.json");
    let o = opde(&[
        "cell",
        "--parts",
        "4",
        "--insertions",
        "2",
        "--seeds",
        "1",
        "--first-seed",
        "3",
        "--out",
        out.to_str().expect("utf-8"),
        "--json",
        log.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for want in [
        "task reflection: reflection: τ",
        "certified",
        "estimator: ends swapped 50.0 %",
        // object-1's τ 0.9999 lies above the default recheck level: only a part seen too
        // little is rechecked.
        "recheck: a certain part seen less than 90 % is set down",
        "| distribution | ",
        "| baseline | ",
        "incorrect / insertions (95 % CI)",
        "exact two-sided binomial p",
        "strip-distribution-seed3.png",
    ] {
        assert!(text.contains(want), "{want:?} missing from:\n{text}");
    }
    assert!(out.join("strip-baseline-seed3.png").exists());
    let steps: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&log).expect("log")).expect("json");
    let episodes = steps.as_array().expect("a list of episodes");
    assert_eq!(episodes.len(), 2);
    for e in episodes {
        let n = e["steps"].as_array().expect("steps").len();
        assert_eq!(n as u64, e["grasps"].as_u64().expect("grasps"));
        assert!(n >= 2, "{e}");
        for s in e["steps"].as_array().expect("steps") {
            let seen = s["seen"].as_f64().expect("each step names the share seen");
            assert!((0.0..=1.0).contains(&seen), "{s}");
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// Issue 11: a model that refines the axis trains, keeps its part's body, and evaluates; the
/// refinement reads no mask (eval with every mask deleted gives the same table).
#[test]
fn a_refining_model_trains_evaluates_without_reading_masks_and_takes_the_evidence() {
    let root = scratch("refining");
    let data = root.join("data");
    let run = root.join("run");
    let d = data.to_str().expect("utf-8");
    let o = opde(&[
        "synth",
        "--scenes",
        "3",
        "--instances",
        "6",
        "--seed",
        "4",
        "--test-fraction",
        "0.34",
        "--val-scenes",
        "1",
        "--out",
        d,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = opde(&[
        "train",
        "--data",
        d,
        "--out",
        run.to_str().expect("utf-8"),
        "--steps",
        "2",
        "--validate-every",
        "2",
        "--candidates",
        "32",
        "--val-cases",
        "3",
        "--variants",
        "1",
        "--refine-axis",
        "--axis-draws",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Regression (issue 11): the built-in part's spec is the one `opde object` writes, on its
    // exact axis (the mesh's z through the origin, not the surface centroid 0.15 mm off).
    let o = opde(&["object", "builtin:object-2", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let written: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let dataset: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("models/opde_objects.json")).expect("written"),
    )
    .expect("JSON");
    assert_eq!(written, dataset["1"]);
    assert_eq!(written["axis_source"], "builtin");
    let origin: Vec<f64> = (0..3)
        .map(|r| written["obj_from_sym"][r][3].as_f64().expect("n"))
        .collect();
    assert_eq!(origin, [0.0, 0.0, 7.0]);
    let model = run.join("last");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).expect("saved"))
            .expect("JSON");
    assert_eq!(meta["config"]["refine_axis"], true);
    assert!(
        meta["revolution_body"]["points"]
            .as_array()
            .is_some_and(|p| p.len() > 100)
    );
    let m = model.to_str().expect("utf-8");
    let eval = || {
        let o = opde(&["eval", "--model", m, "--data", d, "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON");
        // The whole tally (decisions, refinement failures, likelihoods), not the timing.
        (v["evaluation"].clone(), v["mean_log_likelihood"].clone())
    };
    let before = eval();
    assert!(
        before.0["tallies"]
            .as_array()
            .is_some_and(|t| !t.is_empty()),
        "{:?}",
        before.0
    );
    for split in ["train", "test", "val"] {
        for scene in std::fs::read_dir(data.join(split)).expect("split") {
            let scene = scene.expect("entry").path();
            for masks in ["mask", "mask_visib"] {
                let _ = std::fs::remove_dir_all(scene.join(masks));
            }
        }
    }
    assert_eq!(eval(), before, "eval changed without the masks");
    // The geometric evidence: calibrate fits its weight, the folder keeps the mesh, eval and
    // predict say what scores; without its mesh the model is refused, `none` removes both.
    let o = opde(&["calibrate", "--model", m, "--data", d, "--evidence", "with"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("evidence weight"), "{}", stdout(&o));
    let with: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).expect("saved"))
            .expect("JSON");
    assert_eq!(with["evidence"]["network"], true);
    assert_eq!(
        with["evidence"]["reflection_weight"], 0.0,
        "by default the network alone weighs the reflection halves: {}",
        with["evidence"]
    );
    let o = opde(&[
        "calibrate",
        "--model",
        m,
        "--data",
        d,
        "--evidence",
        "with",
        "--reflection-evidence",
        "fit",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("In the reflection halves' masses"),
        "{}",
        stdout(&o)
    );
    let fitted: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).expect("saved"))
            .expect("JSON");
    assert!(
        fitted["evidence"]["reflection_weight"].is_number(),
        "{}",
        fitted["evidence"]
    );
    assert!(model.join("part.ply").is_file());
    assert!(
        model.join("part-evidence.bin").is_file(),
        "the cost table is stored"
    );
    let o = opde(&[
        "eval",
        "--model",
        m,
        "--data",
        d,
        "--by-view",
        "--tau-sweep",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("scores: network + geometric evidence"),
        "{out}"
    );
    for table in [
        "end-on (< 20°)",
        "oblique",
        "side-on (> 70°)",
        "cue seen",
        "cue not seen",
    ] {
        assert!(
            out.contains(&format!("object-2 {table} |")),
            "{table}: {out}"
        );
    }
    assert!(out.contains("coverage against τ"), "{out}");
    assert!(out.contains("| pose | 0.999 |"), "{out}");
    std::fs::rename(model.join("part.ply"), root.join("part.ply")).expect("movable");
    let o = opde(&["eval", "--model", m, "--data", d]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("part mesh"), "{}", stderr(&o));
    std::fs::rename(root.join("part.ply"), model.join("part.ply")).expect("movable");
    let o = opde(&["calibrate", "--model", m, "--data", d, "--evidence", "none"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!model.join("part.ply").exists());
    assert!(!model.join("part-evidence.bin").exists());
    let none: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).expect("saved"))
            .expect("JSON");
    assert!(none.get("evidence").is_none(), "{none}");
    // A damaged model folder: refining without its body is refused, not run unrefined.
    let mut broken = meta.clone();
    broken
        .as_object_mut()
        .expect("object")
        .remove("revolution_body");
    std::fs::write(model.join("model.json"), broken.to_string()).expect("writable");
    let o = opde(&["eval", "--model", m, "--data", d]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("revolution_body"), "{}", stderr(&o));
}

/// `opde bench` prints the PyTorch reference's layout (one JSON line, a row per repetition with
/// the stages' times) and refuses settings it cannot run.
#[test]
fn bench_times_the_network_in_the_references_layout() {
    let o = opde(&["bench", "--reps", "2", "--warmup", "0", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).expect("one JSON line");
    assert_eq!(v["impl"], "opde");
    assert_eq!(v["config"], "cpu");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    for stage in ["encoder", "aggregator", "head", "total", "input_nearest"] {
        let ms = rows[0][stage].as_f64().unwrap_or(-1.0);
        assert!(ms > 0.0, "{stage}: {}", rows[0]);
    }
    for backend in ["opde", "burn"] {
        let o = opde(&[
            "bench",
            "--mode",
            "train",
            "--backend",
            backend,
            "--reps",
            "1",
            "--warmup",
            "0",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        for stage in ["| gradients |", "| update |", "| total |"] {
            assert!(stdout(&o).contains(stage), "{backend}: {}", stdout(&o));
        }
    }
    for (args, says) in [
        (&["bench", "--reps", "0"][..], "--reps"),
        (&["bench", "--config", "huge"][..], "unknown config"),
    ] {
        let o = opde(args);
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    }
}
