//! The real, external files in ../shared/data (see its README).

use opde_data::intrinsics::read_intrinsics;
use opde_data::{AxisSource, DepthOptions, ObjectSpec, read_cloud, read_mesh};
use opde_geom::mesh::AxisChoice;
use opde_geom::nalgebra::{Point3, Vector3};

use crate::common::shared_data;

/// The Misumi shaft's axis is not the model's x axis: it is tilted by 3.0° in the x–z plane.
/// Evidence independent of opde (circle centres of vertex slabs, read straight from the STL): the
/// centre's z falls from 4.50 mm at x = −14 to 2.96 mm at x = 15.3, i.e. atan(1.54 / 29.3) = 3.0°,
/// while y stays 0. The head end (x ≈ −14) is where the axis passes (y, z) = (0, 4.5).
#[test]
fn misumi_shaft_axis_radius_and_residuals() {
    let Some(path) = shared_data("wrs2018/09_BGPSL6-9-L30-F7.stl") else {
        return;
    };
    let mesh = read_mesh(&path).expect("the real STL reads");
    assert_eq!(mesh.triangles.len(), 1142);
    let spec = ObjectSpec::from_mesh(
        &mesh,
        "shaft",
        "stl",
        AxisChoice::Auto,
        AxisSource::Auto,
        32,
    )
    .expect("onboards");
    let frame = spec.frame();
    let axis = frame.axis_obj();
    let tilt_from_x = axis.x.abs().min(1.0).acos().to_degrees();
    assert!(
        (tilt_from_x - 3.0).abs() < 0.3,
        "axis {axis:?} is {tilt_from_x}° from x"
    );
    assert!(axis.y.abs() < 1e-3, "axis {axis:?} leaves the x–z plane");
    // The axis passes (y, z) ≈ (0, 4.5) at the head end, x = −14.
    let o = frame.origin_obj();
    let t = (-14.0 - o.x) / axis.x;
    let at_head = o + axis * t;
    assert!(
        (at_head - Point3::new(-14.0, 0.0, 4.5)).norm() < 0.1,
        "axis passes {at_head:?} at x = −14"
    );
    // Radius (DESIGN.md: largest distance from the symmetry origin) ≈ 16.6: half-length 16.0
    // along the tilted axis and the Ø9 head.
    assert!(
        (spec.radius_mm - 16.6).abs() < 0.15,
        "radius {}",
        spec.radius_mm
    );
    let r = spec.residuals;
    assert!(r.revolution_max_mm < 0.5, "{r:?}");
    // The flip puts the Ø9 head where the Ø6 body is: 1.5 mm, far above the noise floor.
    assert!(r.reflection_max_mm > 1.4, "{r:?}");
    assert!(r.reflection_max_mm > 5.0 * r.revolution_max_mm, "{r:?}");
    assert_eq!(spec.keypoints_obj.len(), 32);
}

#[test]
fn misumi_shaft_with_the_x_axis_forced_shows_the_tilt_in_its_residual() {
    let Some(path) = shared_data("wrs2018/09_BGPSL6-9-L30-F7.stl") else {
        return;
    };
    let mesh = read_mesh(&path).expect("reads");
    let forced = ObjectSpec::from_mesh(
        &mesh,
        "s",
        "stl",
        AxisChoice::Direction(Vector3::x()),
        AxisSource::Given,
        8,
    )
    .expect("onboards");
    let auto = ObjectSpec::from_mesh(&mesh, "s", "stl", AxisChoice::Auto, AxisSource::Auto, 8)
        .expect("onboards");
    assert!(forced.residuals.revolution_max_mm > 3.0 * auto.residuals.revolution_max_mm);
}

#[test]
fn keymatchnet_pcd_loads_with_unit_normals() {
    let Some(path) = shared_data("keymatchnet-scene/point_cloud.pcd") else {
        return;
    };
    let loaded = read_cloud(&path, &DepthOptions::default()).expect("the real PCD reads");
    assert_eq!(loaded.cloud.len(), 29_173);
    assert_eq!(loaded.dropped, 0);
    let normals = loaded.cloud.normals.as_ref().expect("has normals");
    assert!(normals.iter().all(|n| (n.norm() - 1.0).abs() < 1e-3));
    let b = loaded.cloud.bounds().expect("non-empty");
    assert!(
        b.min.z >= 420.0 && b.max.z <= 505.0,
        "z in {}..{}",
        b.min.z,
        b.max.z
    );
}

#[test]
fn zivid_depth_png_becomes_an_organised_cloud_in_mm() {
    let (Some(png), Some(json)) = (
        shared_data("zivid-bin-wrs14/depth.png"),
        shared_data("zivid-bin-wrs14/camera_and_bin.json"),
    ) else {
        return;
    };
    let camera = read_intrinsics(&json).expect("intrinsics read");
    assert_eq!(camera.image_size, Some((1944, 1200)));
    let loaded = read_cloud(
        &png,
        &DepthOptions {
            camera: Some(camera),
            depth_scale: Some(0.1),
        },
    )
    .expect("reads");
    assert_eq!(loaded.organised, Some((1944, 1200)));
    assert_eq!(loaded.cloud.len() + loaded.dropped, 1944 * 1200);
    let b = loaded.cloud.bounds().expect("non-empty");
    assert!(
        b.min.z >= 390.0 && b.max.z <= 545.0,
        "z in {}..{}",
        b.min.z,
        b.max.z
    );
    let normals = loaded
        .cloud
        .normals
        .as_ref()
        .expect("depth clouds get normals");
    // Normals face the camera.
    assert!(
        loaded
            .cloud
            .points
            .iter()
            .zip(normals)
            .all(|(p, n)| n.dot(&-p.coords) >= 0.0)
    );
}

#[test]
fn bin_stl_reads_at_bin_size() {
    let Some(path) = shared_data("wrs2018/NormalRackBin.stl") else {
        return;
    };
    let mesh = read_mesh(&path).expect("reads");
    let b = mesh.bounds().expect("vertices");
    assert!(
        b.extent().max() > 100.0,
        "a bin is larger than 100 mm: {:?}",
        b.extent()
    );
}
