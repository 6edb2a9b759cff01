//! A scene refuses what cannot be judged, with the reason.

use opde_api::{ApiError, Scene, SceneError};

fn scene_err(r: Result<Scene, ApiError>) -> SceneError {
    match r {
        Err(ApiError::Scene(e)) => e,
        Err(e) => panic!("not a scene error: {e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn an_empty_or_all_nan_cloud_is_refused() {
    assert_eq!(scene_err(Scene::from_points(&[], None)), SceneError::Empty);
    let nan = [[f32::NAN, 0.0, 1.0]; 5];
    assert_eq!(
        scene_err(Scene::from_points(&nan, None)),
        SceneError::NoFinitePoints { total: 5 }
    );
}

#[test]
fn a_cloud_in_metres_is_refused_with_the_fix() {
    let metres: Vec<[f32; 3]> = (0..100).map(|i| [i as f32 * 0.001, 0.0, 0.5]).collect();
    let e = scene_err(Scene::from_points(&metres, None));
    assert!(matches!(e, SceneError::LooksLikeMetres { .. }));
    assert!(e.to_string().contains("scale it by 1000"), "{e}");
}

#[test]
fn points_at_one_place_are_refused() {
    let same = [[1.0, 2.0, 500.0]; 50];
    assert_eq!(
        scene_err(Scene::from_points(&same, None)),
        SceneError::AtOnePlace { points: 50 }
    );
}

#[test]
fn normals_must_match_the_points() {
    let pts = [[0.0, 0.0, 500.0], [10.0, 0.0, 500.0]];
    let e = scene_err(Scene::from_points(&pts, Some(&[[0.0, 0.0, -1.0]])));
    assert_eq!(
        e,
        SceneError::NormalCount {
            points: 2,
            normals: 1
        }
    );
}

#[test]
fn non_finite_points_are_dropped_and_bad_normals_counted() {
    let pts = [
        [0.0, 0.0, 500.0],
        [f32::NAN, 0.0, 500.0],
        [10.0, 0.0, 500.0],
    ];
    let normals = [[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]];
    let s = Scene::from_points(&pts, Some(&normals)).expect("two points are a scene");
    assert_eq!((s.len(), s.dropped, s.bad_normals), (2, 1, 1));
}

#[test]
fn a_depth_image_needs_a_plausible_camera_and_scale() {
    let depth = opde_data::depth::DepthImage {
        width: 8,
        height: 6,
        data: vec![4000; 48],
    };
    let k = opde_data::intrinsics::Intrinsics::from_cam_k(&[
        600.0, 0.0, 4.0, 0.0, 600.0, 3.0, 0.0, 0.0, 1.0,
    ]);
    assert!(matches!(
        scene_err(Scene::from_depth(&depth, &k, -1.0)),
        SceneError::DepthScale(_)
    ));
    // Intrinsics of an image twice the size: the principal point sits at this one's corner.
    let big = opde_data::intrinsics::Intrinsics::from_cam_k(&[
        600.0, 0.0, 8.0, 0.0, 600.0, 6.0, 0.0, 0.0, 1.0,
    ]);
    let e = scene_err(Scene::from_depth(&depth, &big, 0.1));
    assert!(e.to_string().contains("another image size"), "{e}");
    let s = Scene::from_depth(&depth, &k, 0.1).expect("a flat wall at 400 mm");
    assert_eq!(s.len(), 48);
}
