//! ObjectSpec: creation, JSON round trip, checks on load.

use opde_data::{AxisSource, DataErrorKind, ObjectSpec};
use opde_geom::mesh::{AxisChoice, revolve_profile};

use crate::common::scratch;

fn spec() -> ObjectSpec {
    let mesh = revolve_profile(
        &[
            (0.0, 0.0),
            (5.0, 0.0),
            (5.0, 3.0),
            (3.0, 3.0),
            (3.0, 30.0),
            (0.0, 30.0),
        ],
        32,
    );
    ObjectSpec::from_mesh(
        &mesh,
        "shaft",
        "builtin:test",
        AxisChoice::Auto,
        AxisSource::Auto,
        16,
    )
    .expect("valid mesh")
}

#[test]
fn spec_round_trips_and_is_reproducible() {
    let s = spec();
    assert_eq!(s, spec(), "same mesh, same spec");
    assert_eq!(s.keypoints_obj.len(), 16);
    assert_eq!(s.mesh.sha256.len(), 64);
    let path = scratch("spec").join("object.json");
    s.write(&path).expect("writes");
    assert_eq!(ObjectSpec::read(&path).expect("reads"), s);
    assert!((s.frame().axis_obj().z.abs() - 1.0).abs() < 1e-5);
}

#[test]
fn spec_in_other_units_or_with_a_broken_frame_is_rejected() {
    let dir = scratch("spec-bad");
    let mut s = spec();
    s.units = "m".into();
    s.write(&dir.join("m.json")).expect("writes");
    let e = ObjectSpec::read(&dir.join("m.json")).expect_err("wrong units");
    assert!(
        matches!(e.kind, DataErrorKind::Invalid(_)) && e.to_string().contains("units"),
        "{e}"
    );

    let mut s = spec();
    s.obj_from_sym[0][0] = 3.0;
    s.write(&dir.join("f.json")).expect("writes");
    let e = ObjectSpec::read(&dir.join("f.json")).expect_err("not rigid");
    assert!(e.to_string().contains("obj_from_sym"), "{e}");
}

/// Golden: the spec of a fixed mesh (its hash, first keypoint and residuals) does not drift.
#[test]
fn spec_golden() {
    let s = spec();
    assert_eq!(&s.mesh.sha256[..16], GOLDEN_SHA_PREFIX);
    let k = s.keypoints_obj[0];
    assert!(
        k.iter()
            .zip(GOLDEN_FIRST_KEYPOINT)
            .all(|(a, b)| (a - b).abs() < 1e-4),
        "{k:?}"
    );
}
const GOLDEN_SHA_PREFIX: &str = "ad67a26346a8b53b";
const GOLDEN_FIRST_KEYPOINT: [f32; 3] = [-2.921_290_2, -0.600_014_15, 29.999_998];
