//! BOP scenes and models_info: write → read gives the same data.

use std::collections::BTreeMap;

use opde_data::bop::{
    BopDataset, BopScene, ContinuousSymmetry, GtInfo, GtInstance, ModelInfo, SceneCamera,
    depth_path, read_models_info, write_models_info,
};
use opde_data::depth::{DepthImage, read_depth_png, write_depth_png};
use opde_data::ply::{read_ply, write_ply_mesh};
use opde_geom::mesh::revolve_profile;
use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::common::scratch;

fn scene() -> BopScene {
    let pose = Isometry3::from_parts(
        Translation3::new(12.5, -3.25, 480.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3),
    );
    let mut s = BopScene::default();
    for image in [0u32, 1, 12] {
        s.cameras.insert(
            image,
            SceneCamera {
                cam_k: [1786.6, 0.0, 984.2, 0.0, 1785.7, 609.5, 0.0, 0.0, 1.0],
                depth_scale: 0.1,
                cam_r_w2c: None,
                cam_t_w2c: Some([0.0, 0.0, 500.0]),
            },
        );
        s.gt.insert(
            image,
            vec![
                GtInstance::new(&pose, 1),
                GtInstance::new(&pose.inverse(), 2),
            ],
        );
    }
    let info = GtInfo {
        bbox_obj: [10, 20, 30, 40],
        bbox_visib: [12, 22, 20, 30],
        px_count_all: 1200,
        px_count_valid: 1100,
        px_count_visib: 600,
        visib_fract: 0.5,
    };
    s.gt_info = Some(
        s.gt.iter()
            .map(|(k, v)| (*k, vec![info.clone(); v.len()]))
            .collect(),
    );
    s
}

#[test]
fn scene_json_round_trips() {
    let root = scratch("bop");
    let ds = BopDataset::new(&root);
    let dir = ds.scene_dir("test", 3);
    let s = scene();
    s.write(&dir).expect("writes");
    let back = BopScene::read(&dir, true).expect("reads");
    assert_eq!(back, s);
    assert_eq!(ds.scene_ids("test").expect("lists"), vec![3]);
    // Poses survive the row-major rotation encoding.
    let p = s.gt[&0][0].cam_from_obj().expect("rigid");
    let q = back.gt[&0][0].cam_from_obj().expect("rigid");
    assert!(p.rotation.angle_to(&q.rotation) < 1e-6);
    // An image that is not there is a clear error.
    let e = back.camera(&dir, 5).expect_err("no image 5");
    assert!(
        e.to_string().contains("no image 5") && e.to_string().contains("0, 1, 12"),
        "{e}"
    );
}

#[test]
fn gt_info_that_disagrees_with_gt_is_an_error() {
    let dir = scratch("bop-mismatch");
    let mut s = scene();
    s.gt_info
        .as_mut()
        .expect("set")
        .get_mut(&1)
        .expect("image 1")
        .pop();
    s.write(&dir).expect("writes");
    let e = BopScene::read(&dir, true).expect_err("mismatch");
    assert!(
        e.to_string().contains("scene_gt_info.json") && e.to_string().contains("image 1"),
        "{e}"
    );
}

#[test]
fn depth_png_round_trips_bit_exact() {
    let dir = scratch("bop-depth");
    let img = DepthImage {
        width: 7,
        height: 5,
        data: (0..35u16).map(|i| i.wrapping_mul(1871)).collect(),
    };
    let p = depth_path(&dir, 4);
    std::fs::create_dir_all(p.parent().expect("has parent")).expect("writable");
    write_depth_png(&p, &img).expect("writes");
    assert_eq!(read_depth_png(&p).expect("reads"), img);
}

#[test]
fn models_and_models_info_round_trip() {
    let ds = BopDataset::new(scratch("bop-models"));
    std::fs::create_dir_all(ds.models_dir()).expect("writable");
    let mesh = revolve_profile(&[(0.0, 0.0), (4.0, 0.0), (4.0, 10.0), (0.0, 10.0)], 12);
    write_ply_mesh(&ds.model_path(1), &mesh).expect("writes");
    let back = read_ply(&ds.model_path(1)).expect("reads").into_mesh();
    assert_eq!(back, mesh);

    let mut info = ModelInfo::from_mesh(&mesh);
    assert!(
        (info.diameter - (8.0f32 * 8.0 + 100.0).sqrt()).abs() < 0.01,
        "diameter {}",
        info.diameter
    );
    info.symmetries_continuous.push(ContinuousSymmetry {
        axis: [0.0, 0.0, 1.0],
        offset: [0.0, 0.0, 0.0],
    });
    let mut all = BTreeMap::new();
    all.insert(1u32, info.clone());
    all.insert(
        2u32,
        ModelInfo {
            symmetries_continuous: vec![],
            symmetries_discrete: vec![[1.0; 16]],
            ..info
        },
    );
    write_models_info(&ds.models_info_path(), &all).expect("writes");
    let read = read_models_info(&ds.models_info_path()).expect("reads");
    assert_eq!(read, all);
    assert_eq!(read[&1].continuous_axis(), Some(Vector3::z()));
    assert_eq!(read[&2].continuous_axis(), None);
}

#[test]
fn scene_noise_round_trips_and_rejects_nonsense() {
    let dir = scratch("scene-noise");
    assert_eq!(opde_data::bop::read_scene_noise(&dir).unwrap(), None);
    let factors = BTreeMap::from([(0u32, 1.0031f32), (3, 0.9987)]);
    opde_data::bop::write_scene_noise(&dir, &factors).unwrap();
    assert_eq!(
        opde_data::bop::read_scene_noise(&dir).unwrap(),
        Some(factors)
    );
    let path = opde_data::bop::scene_noise_path(&dir);
    for bad in [
        r#"{"0": {"depth_factor": 1000.0}}"#,
        r#"{"x": {"depth_factor": 1.0}}"#,
        r#"{"0": {"depth_factor": "one"}}"#,
        r#"{"0": "#,
    ] {
        std::fs::write(&path, bad).unwrap();
        let e = opde_data::bop::read_scene_noise(&dir)
            .unwrap_err()
            .to_string();
        assert!(e.contains("scene_noise.json"), "{bad}: {e}");
    }
}
