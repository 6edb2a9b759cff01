//! Axis refinement on generated bins (the simulated Zivid, its noise, piles of object-2 with the
//! exact axis): the errors the issue asks for, from the paper's initial-pose noise.

use opde_data::AxisSource;
use opde_data::depth::{DepthImage, depth_to_cloud};
use opde_geom::mesh::AxisChoice;
use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::refine::{
    AxisError, ObservedView, Pinhole, RefineConfig, RevolutionBody, refine_axis,
};
use opde_geom::{PoseNoise, perturbed_pose};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::DEPTH_SCALE;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::parts::builtin_part;
use opde_synth::scene::{SceneRecipe, make_scene};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn quantile(mut v: Vec<f32>, q: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * q).round() as usize]
}

#[test]
fn refinement_on_generated_bins_reaches_a_tenth_of_a_millimetre() {
    let object = SynthObject::from_mesh(
        builtin_part("object-2").unwrap(),
        "object-2",
        "builtin:object-2",
        AxisChoice::Line {
            point: Point3::origin(),
            direction: Vector3::z(),
        },
        AxisSource::Given,
        1,
    )
    .unwrap();
    let frame = object.spec.frame();
    let body = RevolutionBody::new(&object.mesh, &frame).unwrap();
    let camera = CameraConfig::zivid();
    let k = camera.intrinsics;
    let pinhole = Pinhole {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let recipe = SceneRecipe {
        object: &object,
        distractor: None,
        instances: (12, 12),
        distractors: (0, 0),
        bin: &BinConfig::default(),
        camera: &camera,
        noise: &NoiseConfig::default(),
        depth_scale: DEPTH_SCALE,
    };
    let crop_mm = 1.5 * object.spec.radius_mm;
    let (mut lateral, mut axial, mut tilt) = (Vec::new(), Vec::new(), Vec::new());
    let mut failed = 0;
    for scene_id in 0..2 {
        let mut rng = ChaCha8Rng::seed_from_u64(40 + scene_id as u64);
        let scene = make_scene(&recipe, scene_id, &mut rng).unwrap();
        let cloud = depth_to_cloud(
            &DepthImage {
                width: camera.width,
                height: camera.height,
                data: scene.depth.clone(),
            },
            &k,
            DEPTH_SCALE,
        );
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
                .zip(&cloud.normals)
                .filter(|(p, _)| p.z.is_finite() && (*p - centre).norm() <= crop_mm)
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
