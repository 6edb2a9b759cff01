//! The network's forward pass: shapes, finiteness, determinism, ablations.

use burn::prelude::*;
use opde_geom::mesh::revolve_profile;
use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use opde_model::{Axes, InputTensors, ModelConfig, prepare};

use crate::fixture::{seen_by, spec_of, stepped_shaft};

fn input(cfg: &ModelConfig) -> (opde_model::PreparedInput, usize) {
    let mesh = stepped_shaft();
    let spec = spec_of(&mesh);
    let init = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 480.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -0.7),
    );
    let cloud = seen_by(&mesh, &init, 8000, 1);
    (
        prepare(&cloud, &spec, &init, cfg, Axes::Initial, 1).expect("prepares"),
        spec.keypoints_obj.len(),
    )
}

fn to_vec(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

#[test]
fn cpu_network_scores_every_candidate_deterministically() {
    let cfg = ModelConfig::cpu();
    let device = Device::flex();
    let (x, k) = input(&cfg);
    let net = cfg.init(k, &device).expect("valid config");
    let t = InputTensors::new(&x, &device);
    let a = net.forward(&t);
    assert_eq!(a.dims(), [720]);
    let a = to_vec(a);
    assert!(a.iter().all(|v| v.is_finite()));
    assert!(
        a.iter().any(|&v| v != a[0]),
        "all candidates got the same score"
    );
    assert_eq!(a, to_vec(net.forward(&t)), "inference is deterministic");
    // Ablations (same weights): without the spatial or the feature term the scores change.
    let no_offsets = to_vec(net.clone().ablated(false, true).forward(&t));
    let no_features = to_vec(net.ablated(true, false).forward(&t));
    assert_ne!(no_offsets, a);
    assert_ne!(no_features, a);
}

#[test]
fn a_saved_model_loads_bit_identical_and_guards_its_object() {
    use opde_model::{ModelError, ModelMeta, check_object, load_model, save_model};
    let cfg = ModelConfig::cpu();
    let device = Device::flex();
    let (x, k) = input(&cfg);
    let net = cfg.init(k, &device).expect("valid config");
    let t = InputTensors::new(&x, &device);
    let before = to_vec(net.forward(&t));
    let spec = spec_of(&stepped_shaft());
    let meta = ModelMeta {
        format: opde_model::checkpoint::MODEL_FORMAT.into(),
        config: cfg.clone(),
        object: spec.clone(),
        obj_id: Some(1),
        calibration: None,
        certification: None,
        revolution_body: None,
        evidence: None,
    };
    let dir = std::env::temp_dir().join(format!("opde-model-ckpt-{}", std::process::id()));
    save_model(&dir, &net, &meta).expect("saves");
    let (Some(loaded), back) = load_model(&dir, &device).expect("loads") else {
        panic!("saved with weights")
    };
    assert_eq!(back, meta);
    assert_eq!(
        to_vec(loaded.forward(&t)),
        before,
        "bit-identical after save and load"
    );
    check_object(&back, &spec).expect("same object");
    // Keypoints are the model's, not the part's: the same part with other keypoints passes.
    let mut rekeyed = spec.clone();
    rekeyed.keypoints_obj.reverse();
    check_object(&back, &rekeyed).expect("same part, other keypoints");
    // Another part: a typed error naming both.
    let other_mesh = revolve_profile(&[(0.0, 0.0), (6.0, 0.0), (6.0, 20.0), (0.0, 20.0)], 48);
    let mut other = spec_of(&other_mesh);
    other.name = "cap".into();
    let e = check_object(&back, &other).expect_err("wrong object");
    assert!(
        matches!(e, ModelError::WrongObject { .. }) && e.to_string().contains("cap"),
        "{e}"
    );
    // A config that does not fit the weights.
    let mut wrong = meta.clone();
    wrong.config.features = 64;
    std::fs::write(
        dir.join("model.json"),
        serde_json::to_string(&wrong).expect("json"),
    )
    .expect("writable");
    let e = load_model(&dir, &device).expect_err("mismatch");
    assert!(e.to_string().contains("model.safetensors"), "{e}");
    // A calibration temperature that is not positive is refused on load.
    let mut hot = meta.clone();
    hot.calibration = Some(calibration(-1.0));
    hot.write(&dir).expect("writable");
    let e = load_model(&dir, &device).expect_err("negative temperature");
    assert!(e.to_string().contains("temperatures"), "{e}");
    // Not a model folder.
    assert!(load_model(&dir.join("nope"), &device).is_err());
}

/// A fresh network of `cfg` for the stepped shaft and its metadata (uncalibrated, no evidence).
fn shaft_model(cfg: &ModelConfig, device: &Device) -> (opde_model::PoseNet, opde_model::ModelMeta) {
    let spec = spec_of(&stepped_shaft());
    let net = cfg.init(spec.keypoints_obj.len(), device).expect("valid");
    let meta = opde_model::ModelMeta {
        format: opde_model::checkpoint::MODEL_FORMAT.into(),
        config: cfg.clone(),
        object: spec,
        obj_id: Some(1),
        calibration: None,
        certification: None,
        revolution_body: None,
        evidence: None,
    };
    (net, meta)
}

/// A model that scores by the geometry alone loads without weights and has no network to ask;
/// one that scores with its network and lost its weights is refused, naming the file.
#[test]
fn a_geometry_only_model_needs_no_weights() {
    use opde_model::{EvidenceTerm, ModelError, Predictor, load_model, save_model};
    let (cfg, device) = (ModelConfig::cpu(), Device::flex());
    let (net, mut meta) = shaft_model(&cfg, &device);
    meta.evidence = Some(EvidenceTerm::new(false, 1.0));
    let dir = std::env::temp_dir().join(format!("opde-model-geometry-{}", std::process::id()));
    save_model(&dir, &net, &meta).expect("saves");
    std::fs::remove_file(dir.join("model.safetensors")).expect("removable");
    assert!(meta.geometry_only());
    let (none, back) = load_model(&dir, &device).expect("loads without weights");
    assert!(none.is_none());
    assert_eq!(back, meta);
    let p = Predictor::new(None, back, &device).expect("a predictor without a network");
    assert!(!p.has_network());
    let (x, _) = input(&cfg);
    assert!(matches!(p.network_logits(&x), Err(ModelError::NoNetwork)));
    // With the network in its scoring, the missing weights are an error, not a silent fallback.
    meta.evidence = Some(EvidenceTerm::new(true, 1.0));
    meta.write(&dir).expect("writable");
    let e = load_model(&dir, &device).expect_err("weights missing");
    assert!(e.to_string().contains("model.safetensors"), "{e}");
    assert!(Predictor::new(None, meta, &device).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Regression (issue 14, causes 1 and 4): a model folder was not validated on load. A non-rigid
/// `obj_from_sym` was replaced by the identity (or, holding 1e39, hung the rotation fit), a
/// reflection temperature of 1e-30 made the reflection policy act on the wrong end, NaN weights
/// turned every pose into "no decision", and a huge `points` allocated gigabytes.
#[test]
fn regression_model_folder_is_not_validated_on_load() {
    use opde_model::{ModelMeta, load_model, save_model};
    let (cfg, device) = (ModelConfig::cpu(), Device::flex());
    let (net, meta) = shaft_model(&cfg, &device);
    let dir = std::env::temp_dir().join(format!("opde-model-hostile-{}", std::process::id()));
    save_model(&dir, &net, &meta).expect("saves");
    load_model(&dir, &device).expect("the valid folder loads");
    let refuses = |edit: &dyn Fn(&mut ModelMeta), says: &str| {
        let mut m = meta.clone();
        edit(&mut m);
        m.write(&dir).expect("writable");
        let t = std::time::Instant::now();
        let e = load_model(&dir, &device).expect_err(says);
        assert!(e.to_string().contains(says), "{e}");
        assert!(t.elapsed().as_secs() < 5, "took {:?}", t.elapsed());
    };
    refuses(&|m| m.object.obj_from_sym[0][1] = 0.5, "obj_from_sym");
    refuses(&|m| m.object.obj_from_sym[0][0] = 1e30, "obj_from_sym");
    refuses(&|m| m.object.radius_mm = 0.0, "radius_mm");
    refuses(&|m| m.config.points = 1_000_000_000, "at most");
    refuses(
        &|m| m.calibration = Some(calibration(1e-30)),
        "temperatures",
    );
    meta.write(&dir).expect("writable");
    let weights = dir.join("model.safetensors");
    let mut w = std::fs::read(&weights).expect("saved");
    let at = 8 + u64::from_le_bytes(w[..8].try_into().expect("8 bytes")) as usize;
    w[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&weights, &w).expect("writable");
    let e = load_model(&dir, &device).expect_err("NaN weights");
    assert!(e.to_string().contains("NaN or infinite weight"), "{e}");
    std::fs::write(&weights, &w[..w.len() / 3]).expect("writable");
    let e = load_model(&dir, &device).expect_err("truncated weights");
    assert!(e.to_string().contains("safetensors"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Regression (issue 14): a crop of 2,000 copies of one point got a full distribution.
#[test]
fn regression_crop_of_copies_of_one_point_gets_a_distribution() {
    let cfg = ModelConfig::cpu();
    let spec = spec_of(&stepped_shaft());
    let init = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 480.0),
        UnitQuaternion::identity(),
    );
    let centre = spec.frame().centre_in(&init);
    let cloud = opde_geom::PointCloud::new(vec![centre; 2000]);
    let e = prepare(&cloud, &spec, &init, &cfg, Axes::Initial, 1).expect_err("degenerate");
    assert!(
        matches!(
            e,
            opde_model::ModelError::DegenerateCrop { distinct: 1, .. }
        ),
        "{e}"
    );
    assert!(e.to_string().starts_with("degenerate crop"), "{e}");
}

/// A calibration record with the given reflection temperature (revolution 1).
fn calibration(reflection_temperature: f32) -> opde_model::Calibration {
    opde_model::Calibration {
        revolution_temperature: 1.0,
        reflection_temperature,
        data: opde_model::DataRef::Legacy("d".into()),
        split: "val".into(),
        cases: 1,
        nll_before: 1.0,
        nll_after: 1.0,
        reflection_nll_before: 0.5,
        reflection_nll_after: 0.5,
    }
}

/// The largest |a − b| over two equally long logit vectors.
fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The plain-Rust forward pass equals burn's to 1e-4 on every logit, for the weights of `net`
/// and its ablations.
fn cpu_forward_matches(net: opde_model::PoseNet, x: &opde_model::PreparedInput) {
    let device = Device::flex();
    let t = InputTensors::new(x, &device);
    for (offsets, features) in [(true, true), (false, true), (true, false)] {
        let net = net.clone().ablated(offsets, features);
        let burn = to_vec(net.forward(&t));
        let (ours, _) = opde_model::CpuNet::of(&net)
            .expect("weights")
            .forward(x)
            .expect("fits");
        let d = max_diff(&burn, &ours);
        assert!(
            d <= 1e-4,
            "offsets {offsets}, features {features}: max |burn − cpu| = {d}"
        );
    }
}

#[test]
fn the_cpu_forward_matches_burn_for_the_shipped_model() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-2");
    let (net, meta) = opde_model::load_model(&dir, &Device::flex()).expect("shipped model");
    let net = net.expect("the shipped model has weights");
    let object = crate::fixture::builtin("object-2");
    let (scene, cloud) = crate::fixture::zivid_bin(&object, 0);
    let inst = &scene.instances[0];
    let mut cfg = meta.config.clone();
    cfg.refine_axis = false;
    let x = prepare(
        &cloud,
        &meta.object,
        &inst.cam_from_obj,
        &cfg,
        Axes::Initial,
        1,
    )
    .expect("prepares");
    cpu_forward_matches(net, &x);
}

#[test]
fn the_cpu_forward_matches_burn_for_fresh_cpu_weights() {
    let cfg = ModelConfig::cpu();
    let (x, k) = input(&cfg);
    cpu_forward_matches(cfg.init(k, &Device::flex()).expect("valid"), &x);
}

/// The paper config's dynamic graph: the blocked k-NN in feature space gives burn's neighbour
/// sets (random features: no ties at the k-th distance), so the logits agree.
#[test]
fn the_cpu_forward_matches_burn_for_the_paper_config() {
    let cfg = ModelConfig::paper();
    let (x, k) = input(&cfg);
    let net = cfg.init(k, &Device::flex()).expect("valid");
    let t = InputTensors::new(&x, &Device::flex());
    let burn = to_vec(net.forward(&t));
    let (ours, _) = opde_model::CpuNet::of(&net).unwrap().forward(&x).unwrap();
    let d = max_diff(&burn, &ours);
    assert!(d <= 1e-4, "max |burn − cpu| = {d}");
}
