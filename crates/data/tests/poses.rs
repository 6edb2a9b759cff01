//! Initial-pose files: the accepted layouts, and clear errors for broken rotations.

use opde_data::read_poses;
use opde_geom::nalgebra::{Translation3, UnitQuaternion};
use opde_geom::pose::{pose_to_matrix, pose_to_rt};

use crate::common::scratch;

fn write(name: &str, text: &str) -> std::path::PathBuf {
    let p = scratch("poses").join(name);
    std::fs::write(&p, text).expect("writable");
    p
}

#[test]
fn rt_matrix_and_per_image_layouts_read_the_same_pose() {
    let pose = opde_geom::Pose::from_parts(
        Translation3::new(10.0, -5.0, 480.0),
        UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0),
    );
    let (r, t) = pose_to_rt(&pose);
    let rt = serde_json::json!([{"cam_R_m2c": r, "cam_t_m2c": t, "obj_id": 2}]);
    let m = serde_json::json!([{"cam_from_obj": pose_to_matrix(&pose)}]);
    let per_image = serde_json::json!({"0": [{"cam_R_m2c": r, "cam_t_m2c": t}], "4": []});
    let a = read_poses(&write("rt.json", &rt.to_string()), None).expect("reads");
    let b = read_poses(&write("m.json", &m.to_string()), None).expect("reads");
    let c = read_poses(&write("gt.json", &per_image.to_string()), Some(0)).expect("reads");
    assert_eq!(a[0].obj_id, Some(2));
    for p in [&a[0], &b[0], &c[0]] {
        assert!((p.cam_from_obj.translation.vector - pose.translation.vector).norm() < 1e-4);
        assert!(p.cam_from_obj.rotation.angle_to(&pose.rotation) < 1e-5);
    }
}

#[test]
fn a_non_orthonormal_rotation_is_an_error_naming_the_pose() {
    let text = r#"[{"cam_R_m2c": [1,0,0, 0,1,0, 0,0,1], "cam_t_m2c": [0,0,500]},
                   {"cam_R_m2c": [2,0,0, 0,1,0, 0,0,1], "cam_t_m2c": [0,0,500]}]"#;
    let e = read_poses(&write("scaled.json", text), None)
        .expect_err("scaled")
        .to_string();
    assert!(e.contains("pose 1") && e.contains("not orthonormal"), "{e}");
    let mirror = r#"[{"cam_R_m2c": [-1,0,0, 0,1,0, 0,0,1], "cam_t_m2c": [0,0,500]}]"#;
    let e = read_poses(&write("mirror.json", mirror), None)
        .expect_err("det −1")
        .to_string();
    assert!(e.contains("reflection"), "{e}");
}

#[test]
fn malformed_and_ambiguous_files_are_clear_errors() {
    let e = read_poses(&write("bad.json", "{\"poses\": 3}"), None)
        .expect_err("not poses")
        .to_string();
    assert!(e.contains("not a poses file"), "{e}");
    let e = read_poses(&write("empty.json", "[]"), None)
        .expect_err("empty")
        .to_string();
    assert!(e.contains("no poses"), "{e}");
    let two = r#"{"0": [], "1": []}"#;
    let e = read_poses(&write("two.json", two), None)
        .expect_err("which image")
        .to_string();
    assert!(e.contains("--image"), "{e}");
    let nan = r#"[{"cam_from_obj": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,2]]}]"#;
    let e = read_poses(&write("row.json", nan), None)
        .expect_err("not rigid")
        .to_string();
    assert!(e.contains("bottom row"), "{e}");
}
