//! The geometric evidence on generated Zivid bins of object-2 (exact axis, the simulated
//! sensor's noise, neighbours in the crop): about refined axes it finds the revolution of a part
//! whose recess faces the camera; the model folder keeps the mesh, checked by its hash.

use opde_geom::{CandidateGrid, PoseNoise, random_initial_pose};
use opde_model::{
    Axes, AxisRefiner, EvidenceTerm, GeometricEvidence, ModelConfig, ModelError, prepare,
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
    GeometricEvidence::save_part(&dir, &object.mesh, &object.spec).unwrap();
    GeometricEvidence::load(&dir, &object.spec, None, &grid, &term).expect("the same part");
    let e = GeometricEvidence::load(&dir, &other.spec, None, &grid, &term).unwrap_err();
    assert!(e.to_string().contains("is not the mesh of"), "{e}");
    assert!(GeometricEvidence::save_part(&dir, &other.mesh, &object.spec).is_err());
    std::fs::remove_file(dir.join(opde_model::PART_FILE)).unwrap();
    let e = GeometricEvidence::load(&dir, &object.spec, None, &grid, &term).unwrap_err();
    assert!(e.to_string().contains("--evidence none"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
