//! Axis refinement on generated bins (the simulated Zivid, its noise, piles of object-2 with the
//! exact axis): the errors the issue asks for, from the paper's initial-pose noise.

use opde_geom::refine::{
    AxisError, AxisHalves, ObservedView, Pinhole, RefineConfig, RevolutionBody, refine_axis,
};
use opde_geom::{CandidateGrid, PoseNoise, perturbed_pose, random_initial_pose};
use opde_model::{Axes, AxisRefiner, ModelConfig, ModelError, prepare};
use opde_synth::camera::CameraConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn quantile(mut v: Vec<f32>, q: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * q).round() as usize]
}

#[test]
fn refinement_on_generated_bins_reaches_a_tenth_of_a_millimetre() {
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let body = RevolutionBody::new(&object.mesh, &frame).unwrap();
    let k = CameraConfig::zivid().intrinsics;
    let pinhole = Pinhole {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let crop_mm = 1.5 * object.spec.radius_mm;
    let (mut lateral, mut axial, mut tilt) = (Vec::new(), Vec::new(), Vec::new());
    let mut failed = 0;
    for scene_id in 0..2 {
        let (scene, cloud) = crate::fixture::zivid_bin(&object, scene_id);
        let normals_of = cloud.normals.as_ref().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7 + scene_id as u64);
        for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.5) {
            let init = perturbed_pose(
                &inst.cam_from_obj,
                &frame,
                false,
                rng.random::<f32>() * 360.0,
                &PoseNoise::default(),
                &mut rng,
            );
            let centre = frame.centre_in(&init);
            let (points, normals): (Vec<_>, Vec<_>) = cloud
                .points
                .iter()
                .zip(normals_of)
                .filter(|(p, _)| (*p - centre).norm() <= crop_mm)
                .map(|(p, n)| (*p, *n))
                .unzip();
            let view = ObservedView::new(&points, Some(&normals), pinhole).unwrap();
            let init_sym = init * frame.obj_from_sym();
            // The truth as the sensor saw it: its depth-scale jitter moves points along rays.
            let mut truth = inst.cam_from_obj * frame.obj_from_sym();
            truth.translation.vector *= scene.depth_factor;
            match refine_axis(&view, &body, &init_sym, &RefineConfig::default()) {
                Ok(fit) => {
                    let e = AxisError::between(&fit.cam_from_sym, &truth);
                    lateral.push(e.lateral_mm);
                    axial.push(e.axial_mm);
                    tilt.push(e.tilt_deg);
                }
                Err(_) => failed += 1,
            }
        }
    }
    assert!(
        lateral.len() >= 12,
        "{} fits, {failed} failed",
        lateral.len()
    );
    assert!(
        failed * 10 <= lateral.len(),
        "{failed} of {} failed",
        lateral.len() + failed
    );
    let (l50, l90) = (quantile(lateral.clone(), 0.5), quantile(lateral, 0.9));
    let (a50, t50) = (quantile(axial, 0.5), quantile(tilt, 0.5));
    assert!(
        l50 <= 0.1 && l90 <= 0.25,
        "lateral median {l50} mm, 90th percentile {l90} mm"
    );
    assert!(a50 <= 0.1, "axial median {a50} mm");
    assert!(t50 <= 0.3, "tilt median {t50}°");
}

/// The input stage with a refiner: the candidate at the ground-truth bin sits on the part (its
/// axis within a fraction of a millimetre of the truth), where without refinement it sits where
/// the initial pose put it.
#[test]
fn refined_candidates_revolve_about_the_part_and_label_it() {
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    let profile = serde_json::to_string(&refiner.profile()).unwrap();
    let refiner = AxisRefiner::from_profile(&serde_json::from_str(&profile).unwrap()).unwrap();
    let mut cfg = ModelConfig::cpu();
    cfg.refine_axis = true;
    let grid = CandidateGrid::new(cfg.grid_step_deg).unwrap();
    let (scene, cloud) = crate::fixture::zivid_bin(&object, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut refined, mut initial) = (Vec::new(), Vec::new());
    for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.5) {
        let init = random_initial_pose(&inst.cam_from_obj, &frame, &PoseNoise::default(), &mut rng);
        let mut truth = inst.cam_from_obj * frame.obj_from_sym();
        truth.translation.vector *= scene.depth_factor;
        let x = match prepare(&cloud, &object.spec, &init, &cfg, Axes::Refine(&refiner), 1) {
            Ok(x) => x,
            Err(e @ ModelError::RefinementFailed(_)) => {
                assert!(
                    e.to_string().starts_with("no decision: refinement failed"),
                    "{e}"
                );
                continue;
            }
            Err(e) => panic!("{e}"),
        };
        assert!(x.times.refine > std::time::Duration::ZERO);
        let bin = x.halves.ground_truth_bin(&grid, &inst.cam_from_obj, &frame);
        assert_eq!(
            bin.reflection,
            grid.ground_truth_bin(&init, &inst.cam_from_obj, &frame)
                .reflection
        );
        let at_truth = AxisError::between(&x.halves.candidate(&grid, bin), &truth);
        refined.push(at_truth.lateral_mm);
        let plain = AxisHalves::unrefined(&init, &frame);
        let plain_bin = plain.ground_truth_bin(&grid, &inst.cam_from_obj, &frame);
        initial.push(AxisError::between(&plain.candidate(&grid, plain_bin), &truth).lateral_mm);
    }
    assert!(refined.len() >= 5, "{} poses", refined.len());
    let (r, i) = (quantile(refined, 0.5), quantile(initial, 0.5));
    assert!(
        r < 0.1 && i > 0.5,
        "candidate at the truth bin: refined {r} mm, initial {i} mm"
    );
    // The config and the refiner must agree.
    let plain_cfg = ModelConfig::cpu();
    let init = scene.instances[0].cam_from_obj;
    assert!(matches!(
        prepare(
            &cloud,
            &object.spec,
            &init,
            &plain_cfg,
            Axes::Refine(&refiner),
            1
        ),
        Err(ModelError::InputMismatch(_))
    ));
    assert!(matches!(
        prepare(&cloud, &object.spec, &init, &cfg, Axes::Initial, 1),
        Err(ModelError::InputMismatch(_))
    ));
}

/// Regression (issue 11): object-1's body is not flip-symmetric, so each half is fitted on its
/// own, and the wrong end's body often fits a view poorly; that failed the whole pose ("no
/// decision") for a quarter of the test instances. The failed half now revolves about the
/// other's axis turned end for end, and the true half stays accurate.
#[test]
fn regression_the_wrong_halfs_poor_fit_no_longer_fails_the_pose() {
    let object = crate::fixture::builtin("object-1");
    let frame = object.spec.frame();
    let refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    let mut cfg = ModelConfig::cpu();
    cfg.refine_axis = true;
    let grid = CandidateGrid::new(cfg.grid_step_deg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut poses, mut failed, mut lateral) = (0, 0, Vec::new());
    for scene_id in 0..2 {
        let (scene, cloud) = crate::fixture::zivid_bin(&object, scene_id);
        for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.5) {
            let init =
                random_initial_pose(&inst.cam_from_obj, &frame, &PoseNoise::default(), &mut rng);
            poses += 1;
            let x = match prepare(&cloud, &object.spec, &init, &cfg, Axes::Refine(&refiner), 1) {
                Ok(x) => x,
                Err(ModelError::RefinementFailed(_)) => {
                    failed += 1;
                    continue;
                }
                Err(e) => panic!("{e}"),
            };
            let mut truth = inst.cam_from_obj * frame.obj_from_sym();
            truth.translation.vector *= scene.depth_factor;
            let bin = x.halves.ground_truth_bin(&grid, &inst.cam_from_obj, &frame);
            lateral.push(AxisError::between(&x.halves.candidate(&grid, bin), &truth).lateral_mm);
        }
    }
    assert!(poses >= 10, "{poses} poses");
    assert!(failed * 20 <= poses, "{failed} of {poses} poses failed");
    let median = quantile(lateral, 0.5);
    assert!(median < 0.1, "median lateral error {median} mm");
}

/// Issue 11: a pool view is cut around the truth with 5 mm to spare, and each initial pose's
/// crop is cut from it; wherever the view was cut (its centre moved by up to 5 mm), the refined
/// halves equal those refined from the whole image's crop — the cut never bounds a crop.
#[test]
fn moving_a_pool_views_centre_by_5_mm_leaves_refined_poses_unchanged() {
    use opde_geom::{crop_sphere_indices, crop_sphere_within};
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    let crop_mm = ModelConfig::cpu().crop_factor * object.spec.radius_mm;
    let near_mm = crop_mm + 5.0;
    let (scene, cloud) = crate::fixture::zivid_bin(&object, 0);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut compared, mut from_near) = (0, 0);
    for inst in scene
        .instances
        .iter()
        .filter(|i| i.visib_fract() >= 0.5)
        .take(6)
    {
        let init = perturbed_pose(
            &inst.cam_from_obj,
            &frame,
            false,
            0.0,
            &PoseNoise::default(),
            &mut rng,
        );
        let centre = frame.centre_in(&init);
        let whole = crop_sphere_indices(&cloud, &centre, crop_mm);
        let Ok((want, _)) = refiner.halves(&cloud, &whole, &init, &frame) else {
            continue;
        };
        let truth = frame.centre_in(&inst.cam_from_obj);
        for offset in [
            [0.0, 0.0, 0.0],
            [5.0, 0.0, 0.0],
            [0.0, -5.0, 0.0],
            [0.0, 0.0, 5.0],
            [2.0, 2.0, -1.0],
        ] {
            let view_centre = truth + opde_geom::nalgebra::Vector3::from(offset);
            let near = crop_sphere_indices(&cloud, &view_centre, near_mm);
            let inside = crop_sphere_within(&cloud, &near, &view_centre, near_mm, &centre, crop_mm);
            if (centre - view_centre).norm() + crop_mm < near_mm {
                from_near += 1;
            }
            assert_eq!(
                inside, whole,
                "the crop moved with the view's centre ({offset:?})"
            );
            let (got, _) = refiner.halves(&cloud, &inside, &init, &frame).unwrap();
            assert_eq!(
                got, want,
                "refined halves moved with the view's centre ({offset:?})"
            );
            compared += 1;
        }
    }
    assert!(
        compared >= 15 && from_near >= 5,
        "{compared} compared, {from_near} cut from the view"
    );
}
