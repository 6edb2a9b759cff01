//! The built-in parts: closed, outward, sized like real parts, symmetric apart from their cue.

use opde_geom::mesh::{AxisChoice, analyse_mesh, cue_keypoints};
use opde_geom::nalgebra::Vector3;
use opde_synth::parts::{BUILTIN_PARTS, OBJECT_2_RECESS_OFFSET, builtin_part};

fn volume(m: &opde_geom::TriMesh) -> f32 {
    (0..m.triangles.len())
        .map(|t| {
            let [a, b, c] = m.corners(t);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum()
}

#[test]
fn builtins_are_closed_outward_and_part_sized() {
    for (name, _) in BUILTIN_PARTS {
        let m = builtin_part(name).expect("built in");
        m.validate().expect("valid");
        assert!(m.is_watertight(), "{name} is not watertight");
        assert!(volume(&m) > 0.0, "{name} faces inward");
        let e = m.bounds().expect("vertices").extent();
        assert!((10.0..=40.0).contains(&e.max()), "{name} is {e:?} mm");
    }
}

#[test]
fn object_volumes_match_their_drawings() {
    let pi = std::f32::consts::PI;
    // object-2: Ø20 × 14 cylinder minus a 5 × 5 × 2.5 recess (64-gon: 99.84 % of the circle).
    let v2 = volume(&builtin_part("object-2").expect("built in"));
    let want2 = pi * 100.0 * 14.0 * 0.9984 - 5.0 * 5.0 * 2.5;
    assert!((v2 / want2 - 1.0).abs() < 0.002, "{v2} vs {want2}");
    // object-1 carries a 1.2 × 1.2 × 0.8 tack; its volume exceeds the revolved body's by that.
    let v1 = volume(&builtin_part("object-1").expect("built in"));
    assert!(v1 > 0.0);
}

#[test]
fn cues_break_the_symmetry_and_nothing_else_does() {
    let z = AxisChoice::Direction(Vector3::z());
    // object-1: the head makes the flip obvious; the revolution residual comes from the 0.8 mm
    // tack alone, so its maximum is about the tack's size while the RMS stays tiny.
    let a1 = analyse_mesh(&builtin_part("object-1").expect("built in"), z, 8, 0)
        .expect("valid")
        .residuals;
    assert!(a1.reflection_max_mm > 1.5, "{a1:?}");
    assert!(
        a1.revolution_max_mm > 0.4 && a1.revolution_max_mm < 1.5,
        "{a1:?}"
    );
    assert!(a1.revolution_rms_mm < 0.1, "{a1:?}");
    // object-2: the recess is the only cue for both revolution and reflection.
    let a2 = analyse_mesh(&builtin_part("object-2").expect("built in"), z, 8, 0)
        .expect("valid")
        .residuals;
    assert!(
        a2.revolution_max_mm > 1.5 && a2.revolution_rms_mm < 0.6,
        "{a2:?}"
    );
    assert!(a2.reflection_max_mm > 1.5, "{a2:?}");
    // The shaft has no cue.
    let s = analyse_mesh(&builtin_part("shaft").expect("built in"), z, 8, 0)
        .expect("valid")
        .residuals;
    assert!(s.revolution_max_mm < 0.05, "{s:?}");
}

/// Regression: the cue pulled `opde object builtin:object-2`'s auto axis 3.8° off the part's
/// axis (the inertia axis alone); the refinement must find the true one.
#[test]
fn auto_axis_of_cued_parts_is_their_true_axis() {
    for name in ["object-1", "object-2"] {
        let a = analyse_mesh(
            &builtin_part(name).expect("built in"),
            AxisChoice::Auto,
            8,
            0,
        )
        .expect("valid");
        let axis = a.frame.axis_obj();
        let off = axis.z.abs().min(1.0).acos().to_degrees();
        let o = a.frame.origin_obj();
        assert!(off < 0.1, "{name}: axis {axis:?} is {off}° off z");
        assert!(o.x.hypot(o.y) < 0.05, "{name}: axis passes {o:?}");
    }
}

#[test]
fn cue_keypoints_land_on_the_recess_face_and_nowhere_on_a_plain_shaft() {
    // object-2's recess lies in its top face (z = 14 in the model frame), centred 4.5 mm off the
    // axis; the cue is that face's band the recess sweeps under revolution, and the recess.
    let mesh = builtin_part("object-2").expect("built in");
    let a = analyse_mesh(&mesh, AxisChoice::Auto, 32, 0).expect("valid");
    let near_recess_band = |p: &opde_geom::nalgebra::Point3<f32>| {
        let r = p.x.hypot(p.y);
        p.z > 11.0 && (r - OBJECT_2_RECESS_OFFSET).abs() < 3.6
    };
    let spread = a
        .keypoints_obj
        .iter()
        .filter(|p| near_recess_band(p))
        .count();
    let (k, placed) = cue_keypoints(&mesh, &a.frame, 32, 16, 0).expect("valid");
    assert_eq!((k.len(), placed), (32, 16));
    assert_eq!(
        &k[..16],
        &a.keypoints_obj[..16],
        "the spread ones are FPS as before"
    );
    let on_band = k[16..].iter().filter(|p| near_recess_band(p)).count();
    assert_eq!(
        on_band,
        16,
        "every cue keypoint on the recess band: {:?}",
        &k[16..]
    );
    assert!(
        spread <= 8,
        "{spread} of 32 spread keypoints already on the band"
    );
    // No cue: all 32 spread, as plain FPS.
    let shaft = builtin_part("shaft").expect("built in");
    let s = analyse_mesh(&shaft, AxisChoice::Auto, 32, 0).expect("valid");
    let (k, placed) = cue_keypoints(&shaft, &s.frame, 32, 16, 0).expect("valid");
    assert_eq!(placed, 0);
    assert_eq!(k, s.keypoints_obj);
}
