//! The geometric evidence on generated Zivid bins of object-2 (exact axis, the simulated
//! sensor's noise, neighbours in the crop): about refined axes it finds the revolution of a part
//! whose recess faces the camera; the model folder keeps the mesh, checked by its hash, and the
//! cue band's cost table, used only while it is intact and built for the same part.

use opde_geom::{CandidateGrid, PoseNoise, random_initial_pose};
use opde_model::evidence_store::{NotStored, TABLE_FILE};
use opde_model::{
    Axes, AxisRefiner, EvidenceTerm, GeometricEvidence, ModelConfig, ModelError, TableSource,
    prepare,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn argmax(v: &[f32]) -> usize {
    (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap()
}

#[test]
fn the_evidence_finds_the_revolution_of_a_part_whose_recess_faces_the_camera() {
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    let grid = CandidateGrid::default();
    let term = EvidenceTerm::new(false, 1.0);
    let profile = refiner.profile();
    let evidence =
        GeometricEvidence::new(&object.mesh, &object.spec, Some(&profile), &grid, &term).unwrap();
    let mut cfg = ModelConfig::cpu();
    cfg.refine_axis = true;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut facing, mut right) = (0, 0);
    for scene_id in 0..2 {
        let (scene, cloud) = crate::fixture::zivid_bin(&object, scene_id);
        for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.7) {
            // The recess is in the top face (+z of the mesh).
            let ray = inst.cam_from_obj.translation.vector.normalize();
            let normal = inst.cam_from_obj.rotation * opde_geom::nalgebra::Vector3::z();
            if normal.dot(&ray) > -0.7 {
                continue;
            }
            let init =
                random_initial_pose(&inst.cam_from_obj, &frame, &PoseNoise::default(), &mut rng);
            let x = match prepare(&cloud, &object.spec, &init, &cfg, Axes::Refine(&refiner), 1) {
                Ok(x) => x,
                Err(ModelError::RefinementFailed(_)) => continue,
                Err(e) => panic!("{e}"),
            };
            let truth = x.halves.ground_truth_bin(&grid, &inst.cam_from_obj, &frame);
            let best = grid.bin(argmax(&evidence.log_likelihoods(&x))).unwrap();
            facing += 1;
            let off = (best.revolution as i32 - truth.revolution as i32).rem_euclid(360);
            if best.reflection == truth.reflection && off.min(360 - off) <= 7 {
                right += 1;
            }
        }
    }
    assert!(
        facing >= 4,
        "{facing} parts with the recess toward the camera"
    );
    assert!(
        right * 10 >= facing * 8,
        "the evidence's peak is within 7° of the truth for {right} of {facing}"
    );
}

#[test]
fn a_model_folder_keeps_the_part_and_refuses_another() {
    let object = crate::fixture::builtin("object-2");
    let other = crate::fixture::builtin("object-1");
    let dir = std::env::temp_dir().join(format!("opde-evidence-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let grid = CandidateGrid::default();
    let term = EvidenceTerm::new(true, 0.1);
    let built = GeometricEvidence::new(&object.mesh, &object.spec, None, &grid, &term).unwrap();
    built.save(&dir, &object.mesh, &object.spec).unwrap();
    GeometricEvidence::load(&dir, &object.spec, None, &grid, &term).expect("the same part");
    let e = GeometricEvidence::load(&dir, &other.spec, None, &grid, &term).unwrap_err();
    assert!(e.to_string().contains("is not the mesh of"), "{e}");
    assert!(built.save(&dir, &other.mesh, &object.spec).is_err());
    assert!(
        built.save(&dir, &other.mesh, &other.spec).is_err(),
        "another part's frame"
    );
    std::fs::remove_file(dir.join(opde_model::PART_FILE)).unwrap();
    let e = GeometricEvidence::load(&dir, &object.spec, None, &grid, &term).unwrap_err();
    assert!(e.to_string().contains("--evidence none"), "{e}");
    GeometricEvidence::remove(&dir).unwrap();
    assert!(!dir.join(TABLE_FILE).exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The stored cost table scores exactly as a freshly built one; a truncated, altered or stale
/// file is rebuilt (and written back), never used.
#[test]
fn a_stored_cost_table_scores_as_a_built_one_and_a_damaged_one_is_rebuilt() {
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let dir = std::env::temp_dir().join(format!("opde-evidence-table-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let grid = CandidateGrid::default();
    let term = EvidenceTerm::new(true, 0.1);
    let built = GeometricEvidence::new(&object.mesh, &object.spec, None, &grid, &term).unwrap();
    built.save(&dir, &object.mesh, &object.spec).unwrap();
    let (scene, cloud) = crate::fixture::zivid_bin(&object, 0);
    let inst = &scene.instances[0];
    let init = random_initial_pose(
        &inst.cam_from_obj,
        &frame,
        &PoseNoise::default(),
        &mut ChaCha8Rng::seed_from_u64(3),
    );
    let x = prepare(
        &cloud,
        &object.spec,
        &init,
        &ModelConfig::cpu(),
        Axes::Initial,
        1,
    )
    .unwrap();
    let expected = built.log_likelihoods(&x);
    let load = || GeometricEvidence::load(&dir, &object.spec, None, &grid, &term).unwrap();
    let stored = load();
    assert_eq!(stored.source(), &TableSource::Stored);
    assert_eq!(stored.log_likelihoods(&x), expected);
    let path = dir.join(TABLE_FILE);
    let good = std::fs::read(&path).unwrap();
    let mut altered = good.clone();
    *altered.last_mut().unwrap() ^= 0x40;
    let damaged: [(&str, Vec<u8>); 4] = [
        ("truncated", good[..good.len() / 2].to_vec()),
        ("altered", altered),
        ("not a table", b"solid ascii\n".to_vec()),
        ("empty", Vec::new()),
    ];
    for (what, bytes) in damaged {
        std::fs::write(&path, bytes).unwrap();
        let e = load();
        assert!(
            matches!(
                e.source(),
                TableSource::Rebuilt {
                    why: NotStored::Damaged(_),
                    saved: true
                }
            ),
            "{what}: {:?}",
            e.source()
        );
        assert_eq!(e.log_likelihoods(&x), expected, "{what}");
        assert_eq!(std::fs::read(&path).unwrap(), good, "{what}: written back");
    }
    let wider = EvidenceTerm {
        clip_mm: 1.5,
        ..term
    };
    let e = GeometricEvidence::load(&dir, &object.spec, None, &grid, &wider).unwrap();
    assert!(
        matches!(
            e.source(),
            TableSource::Rebuilt {
                why: NotStored::Stale,
                ..
            }
        ),
        "{:?}",
        e.source()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn log_softmax(v: &[f32]) -> Vec<f64> {
    let max = v.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x)) as f64;
    let z = max + v.iter().map(|&x| (x as f64 - max).exp()).sum::<f64>().ln();
    v.iter().map(|&x| x as f64 - z).collect()
}

fn log_sum_exp(v: &[f32]) -> f64 {
    let max = v.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x)) as f64;
    max + v.iter().map(|&x| (x as f64 - max).exp()).sum::<f64>().ln()
}

proptest::proptest! {
    /// With a reflection weight of its own, the combined logits revolve within each half as
    /// `network + weight · evidence` does, and weigh the halves as
    /// `network + reflection_weight · evidence` does; without one (a model.json from before it)
    /// they are exactly `network + weight · evidence`.
    #[test]
    fn a_reflection_weight_sets_the_halves_masses_and_leaves_the_revolution_within_a_half(
        network in proptest::collection::vec(-8.0f32..8.0, 2 * 12),
        evidence in proptest::collection::vec(-60.0f32..0.0, 2 * 12),
        weight in 0.0f32..0.5,
        reflection_weight in 0.0f32..0.5,
    ) {
        let one = EvidenceTerm::new(true, weight);
        let plain = one.combine(&network, &evidence, 2);
        for i in 0..plain.len() {
            proptest::prop_assert_eq!(plain[i], network[i] + weight * evidence[i]);
        }
        let two = EvidenceTerm { reflection_weight: Some(reflection_weight), ..one };
        let apart = two.combine(&network, &evidence, 2);
        let masses = EvidenceTerm::new(true, reflection_weight).combine(&network, &evidence, 2);
        for r in 0..2 {
            let half = r * 12..(r + 1) * 12;
            let (a, b) = (log_softmax(&apart[half.clone()]), log_softmax(&plain[half.clone()]));
            for (x, y) in a.iter().zip(&b) {
                proptest::prop_assert!((x - y).abs() < 1e-4, "within half {}: {} vs {}", r, x, y);
            }
            let (m, want) = (log_sum_exp(&apart[half.clone()]), log_sum_exp(&masses[half]));
            proptest::prop_assert!((m - want).abs() < 1e-3, "half {}'s mass: {} vs {}", r, m, want);
        }
    }
}

/// A model.json written before the reflection weight reads as one weight for both, and the
/// field is written only when set.
#[test]
fn an_evidence_term_without_a_reflection_weight_reads_as_one_weight() {
    let old = r#"{"network": true, "weight": 0.01, "clip_mm": 2.0, "sigma_mm": 0.5}"#;
    let term: EvidenceTerm = serde_json::from_str(old).unwrap();
    assert_eq!(term.reflection_weight, None);
    assert_eq!(term.reflection_weight(), 0.01);
    assert!(
        !serde_json::to_string(&term)
            .unwrap()
            .contains("reflection_weight")
    );
    let apart = EvidenceTerm {
        reflection_weight: Some(0.0),
        ..term
    };
    let back: EvidenceTerm = serde_json::from_str(&serde_json::to_string(&apart).unwrap()).unwrap();
    assert_eq!(back, apart);
    assert_eq!(back.reflection_weight(), 0.0);
    assert!(
        apart.describe().contains("in the reflection 0.0000"),
        "{}",
        apart.describe()
    );
}
