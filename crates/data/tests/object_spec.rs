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

/// `docs/test-parts/NAME.stl`, whose axis is the mesh's z axis through the origin by
/// construction (`cargo run -p opde-synth --example test_parts`).
fn test_part(name: &str) -> opde_geom::TriMesh {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../docs/test-parts")
        .join(format!("{name}.stl"));
    opde_data::read_mesh(&path).expect("a committed test part")
}

/// A committed test part's spec with the automatic axis, as `opde object` makes it.
fn auto_spec(part: &str) -> ObjectSpec {
    ObjectSpec::from_mesh(
        &test_part(part),
        part,
        part,
        AxisChoice::Auto,
        AxisSource::Auto,
        16,
    )
    .expect("a mesh")
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(6))]

    /// The auto axis is as exact as the axis refinement needs (≤ 0.02 mm off the true line,
    /// ≤ 0.05° tilted, docs/refinement.md) wherever the mesh was moved and turned: the parts
    /// with a cue (pin-key's key, cap-4's bosses) pull the surface's centroid and inertia off the
    /// axis, which the revolution refinement must undo.
    #[test]
    fn the_auto_axis_is_exact_on_a_moved_and_turned_mesh(
        part in proptest::sample::select(vec!["pin-key", "cap-4", "spacer"]),
        (rx, ry, rz) in (-3.1f32..3.1, -1.5f32..1.5, -3.1f32..3.1),
        (tx, ty, tz) in (-200.0f32..200.0, -200.0f32..200.0, -200.0f32..200.0),
    ) {
        use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
        let moved_from_mesh = Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_euler_angles(rx, ry, rz),
        );
        let mesh = test_part(part).transformed(&moved_from_mesh);
        let spec = ObjectSpec::from_mesh(&mesh, part, "moved", AxisChoice::Auto, AxisSource::Auto, 16)
            .expect("a valid mesh");
        let frame = spec.frame();
        let true_axis = moved_from_mesh * Vector3::z();
        let true_origin = moved_from_mesh * opde_geom::nalgebra::Point3::origin();
        let tilt_deg = frame.axis_obj().dot(&true_axis).abs().min(1.0).acos().to_degrees();
        let d = frame.origin_obj() - true_origin;
        let offset_mm = (d - true_axis * d.dot(&true_axis)).norm();
        proptest::prop_assert!(tilt_deg <= 0.05, "{part}: tilt {tilt_deg}°");
        proptest::prop_assert!(offset_mm <= 0.02, "{part}: offset {offset_mm} mm");
    }
}

/// The flip test at the best revolution: the spacer's ends look alike (flipped and turned to its
/// twin it is the same surface, which the grid's candidates `S(1, a)` and `S(0, twin − a)` then
/// share), the pin's and the cap's do not.
#[test]
fn the_flip_test_finds_the_spacers_twin_and_none_on_the_pin() {
    use opde_geom::mesh::{MeshDistance, sample_surface};
    use opde_geom::{Bin, CandidateGrid, Pose};
    let mesh = test_part("spacer");
    let spec = ObjectSpec::from_mesh(
        &mesh,
        "spacer",
        "spacer",
        AxisChoice::Auto,
        AxisSource::Auto,
        16,
    )
    .expect("a mesh");
    let twin = spec.ends_twin_deg().expect("the spacer's ends look alike");
    assert!(
        spec.residuals.reflection_max_mm > 1.0,
        "not at the same revolution"
    );
    let grid = CandidateGrid::default();
    let frame = spec.frame();
    let in_obj = |b: Bin| {
        frame.obj_from_sym()
            * Pose::from_parts(Default::default(), grid.sym_rotation(b))
            * frame.sym_from_obj()
    };
    let distance = MeshDistance::new(&mesh);
    let samples = sample_surface(&mesh, 2000, 3).expect("samples").points;
    for a in [0u32, 37, 200] {
        let flipped = in_obj(Bin {
            reflection: 1,
            revolution: a,
        });
        let twin_bin = grid.nearest_bin(0, twin - a as f32);
        let same = in_obj(twin_bin).inverse() * flipped;
        let worst = samples
            .iter()
            .map(|p| distance.distance(&(same * p)))
            .fold(0.0f32, f32::max);
        assert!(
            worst < 0.35,
            "a = {a}: the twin moves the surface by {worst} mm"
        );
    }
    for part in ["pin-key", "cap-4"] {
        let spec = auto_spec(part);
        assert_eq!(spec.ends_twin_deg(), None, "{part}");
        assert!(
            spec.residuals.twin.expect("measured").max_mm > 1.0,
            "{part}"
        );
    }
}

/// The fold test: cap-4 is 4-fold and the hex nut 6-fold (the largest fold, not 2 or 3); the
/// pin, the spacer and the rib shaft have a single cue and no fold.
#[test]
fn the_fold_test_finds_cap4s_four_and_the_nuts_six_and_none_on_a_single_cue() {
    let fold = |part: &str| auto_spec(part).residuals.fold.map(|f| f.n);
    assert_eq!(fold("cap-4"), Some(4));
    assert_eq!(fold("hex-nut"), Some(6));
    for part in ["pin-key", "spacer", "rib-shaft"] {
        assert_eq!(fold(part), None, "{part}");
    }
}
