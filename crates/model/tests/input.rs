//! The input stage: candidate keypoints follow the grid exactly; crops are exact in size and
//! frame; bad poses give typed errors.

use opde_data::ObjectSpec;
use opde_geom::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use opde_geom::{CandidateGrid, PointCloud, Pose};
use opde_model::{Axes, ModelConfig, ModelError, candidate_keypoints, prepare};

use crate::fixture::{seen_by, spec_of, stepped_shaft};

/// The shaft stored off its axis and tilted, so that `obj_from_sym` is far from identity.
fn spec_and_mesh() -> (ObjectSpec, opde_geom::TriMesh) {
    let obj_from_model = Isometry3::from_parts(
        Translation3::new(4.0, -2.0, 7.0),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 0.9),
    );
    let mesh = stepped_shaft().transformed(&obj_from_model);
    (spec_of(&mesh), mesh)
}

fn init_pose() -> Pose {
    Isometry3::from_parts(
        Translation3::new(20.0, -10.0, 480.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -0.7),
    )
}

/// The part's surface as seen in the camera frame (all of it, with outward normals).
fn scene(mesh: &opde_geom::TriMesh, cam_from_obj: &Pose, n: usize) -> PointCloud {
    seen_by(mesh, cam_from_obj, n, 3)
}

#[test]
fn candidate_keypoints_match_the_grid_exactly() {
    let (spec, _) = spec_and_mesh();
    let grid = CandidateGrid::default();
    let init = init_pose();
    let bins: Vec<_> = grid.bins().collect();
    let got = candidate_keypoints(
        &spec,
        &grid,
        &bins,
        &opde_geom::refine::AxisHalves::unrefined(&init, &spec.frame()),
    );
    let k = spec.keypoints();
    assert_eq!(got.len(), 720 * 32);
    for (c, bin) in grid.bins().enumerate() {
        let cam_from_obj = grid.candidate(&init, &spec.frame(), bin);
        for (j, kp) in k.iter().enumerate() {
            let want = cam_from_obj * kp;
            assert!(
                (got[c * 32 + j] - want).norm() < 1e-3,
                "candidate {c} keypoint {j}"
            );
        }
    }
}

#[test]
fn prepared_input_has_the_configured_shapes_and_frame() {
    let (spec, mesh) = spec_and_mesh();
    let init = init_pose();
    let cfg = ModelConfig::cpu();
    let x = prepare(
        &scene(&mesh, &init, 20_000),
        &spec,
        &init,
        &cfg,
        Axes::Initial,
        1,
    )
    .expect("prepares");
    assert_eq!(
        (x.points_norm.len(), x.normals.len()),
        (cfg.points, cfg.points)
    );
    assert_eq!((x.candidates, x.keypoints), (720, 32));
    assert_eq!((x.neighbours.len(), x.offsets.len()), (720 * 32, 720 * 32));
    assert!(
        x.points_norm
            .iter()
            .all(|p| p.coords.norm() <= cfg.crop_factor + 1e-5)
    );
    assert!(x.neighbours.iter().all(|&i| (i as usize) < cfg.points));
    // At the true pose (bin 0), keypoints lie on the surface: each is within ~1 mm of its
    // nearest crop point (1024 of 20,000 samples: spacing ~1 mm on this 1,100 mm² part).
    let mm = |v: &Vector3<f32>| v.norm() / cfg.offset_scale * x.radius_mm;
    let worst = x.offsets[..32].iter().map(mm).fold(0.0, f32::max);
    assert!(
        worst < 1.5,
        "keypoint {worst} mm from the crop at the true pose"
    );
    // The crop centre is the symmetry-frame origin seen through the pose.
    assert!((x.centre_cam - init * spec.frame().origin_obj()).norm() < 1e-4);
    let mut again = prepare(
        &scene(&mesh, &init, 20_000),
        &spec,
        &init,
        &cfg,
        Axes::Initial,
        1,
    )
    .expect("prepares");
    again.times = x.times;
    assert_eq!(x, again, "deterministic");
}

#[test]
fn fewer_points_than_n_are_repeated() {
    let (spec, mesh) = spec_and_mesh();
    let init = init_pose();
    let x = prepare(
        &scene(&mesh, &init, 300),
        &spec,
        &init,
        &ModelConfig::paper(),
        Axes::Initial,
        1,
    )
    .expect("prepares");
    assert_eq!(x.points_norm.len(), 4096);
    assert_eq!(x.points_in_crop, 300);
}

#[test]
fn bad_poses_and_clouds_are_typed_errors() {
    let (spec, mesh) = spec_and_mesh();
    let init = init_pose();
    let cloud = scene(&mesh, &init, 5000);
    let far = Isometry3::from_parts(Translation3::new(500.0, 0.0, 480.0), init.rotation);
    let e =
        prepare(&cloud, &spec, &far, &ModelConfig::cpu(), Axes::Initial, 1).expect_err("far away");
    assert!(matches!(e, ModelError::EmptyCrop { .. }), "{e}");
    assert!(e.to_string().contains("metres"), "{e}");
    let sparse = scene(&mesh, &init, 20);
    assert!(matches!(
        prepare(&sparse, &spec, &init, &ModelConfig::cpu(), Axes::Initial, 1),
        Err(ModelError::TooFewPoints {
            found: 20,
            needed: 32,
            ..
        })
    ));
    // A cloud without normals gets them estimated for the crop points, facing the camera.
    let bare = PointCloud::new(cloud.points.clone());
    let x = prepare(&bare, &spec, &init, &ModelConfig::cpu(), Axes::Initial, 1)
        .expect("estimates normals");
    let facing = x
        .normals
        .iter()
        .zip(&x.points_norm)
        .filter(|(n, p)| n.dot(&(x.centre_cam + p.coords * x.radius_mm).coords) < 0.0)
        .count();
    assert!(x.normals.iter().all(|n| (n.norm() - 1.0).abs() < 1e-4));
    assert_eq!(facing, x.normals.len(), "normals face the camera");
    // A cloud in metres: nothing lies within the crop of a pose given in mm.
    let metres = PointCloud::with_normals(
        cloud
            .points
            .iter()
            .map(|p| Point3::from(p.coords * 0.001))
            .collect(),
        cloud.normals.clone().expect("has"),
    )
    .expect("matching");
    assert!(matches!(
        prepare(&metres, &spec, &init, &ModelConfig::cpu(), Axes::Initial, 1),
        Err(ModelError::EmptyCrop { .. })
    ));
    let mut cfg = ModelConfig::cpu();
    cfg.crop_factor = 0.5;
    assert!(matches!(
        prepare(&cloud, &spec, &init, &cfg, Axes::Initial, 1),
        Err(ModelError::Config(_))
    ));
    assert!(ModelConfig::by_name("gpu").is_err());
}

/// Issue 15's input stage is exact: each keypoint's neighbour (found from the previous
/// candidate's through the xyz graph's certificate, or by the k-d tree) is a nearest crop point,
/// and a crop through the scene's index is the scan's — on a one-sided view, whose far-side
/// keypoints lie away from every crop point.
#[test]
fn the_keypoint_lookup_and_the_scene_index_are_exact() {
    let (spec, mesh) = spec_and_mesh();
    let init = init_pose();
    let cfg = ModelConfig::cpu();
    let whole = scene(&mesh, &init, 20_000);
    let normals = whole.normals.as_ref().expect("sampled with normals");
    let facing: Vec<usize> = (0..whole.len())
        .filter(|&i| normals[i].dot(&whole.points[i].coords) < 0.0)
        .collect();
    let view = whole.select(&facing);
    let x = prepare(&view, &spec, &init, &cfg, Axes::Initial, 1).expect("prepares");
    let keypoints = candidate_keypoints(
        &spec,
        &CandidateGrid::default(),
        &CandidateGrid::default().bins().collect::<Vec<_>>(),
        &x.halves,
    );
    let mut far = 0;
    for (j, k) in keypoints.iter().enumerate() {
        let k_norm = Point3::from((k - x.centre_cam) / x.radius_mm);
        let nearest = x
            .points_norm
            .iter()
            .map(|p| (p - k_norm).norm_squared())
            .fold(f32::INFINITY, f32::min);
        let got = (x.points_norm[x.neighbours[j] as usize] - k_norm).norm_squared();
        assert!(
            (got - nearest).abs() <= 1e-6 * nearest.max(1e-3),
            "keypoint {j}: {got} vs nearest {nearest}"
        );
        far += usize::from(nearest.sqrt() > 0.3);
    }
    assert!(
        far > 300,
        "only {far} far keypoints: the view is not one-sided"
    );
    let mut indexed = prepare(
        &opde_geom::SceneCloud::new(view),
        &spec,
        &init,
        &cfg,
        Axes::Initial,
        1,
    )
    .expect("prepares");
    indexed.times = x.times;
    assert_eq!(indexed, x, "the scene index crops what the scan crops");
}
