//! The certificate's envelope (issue 27): its gates refuse what lies outside, a model.json
//! without one still reads, and on a real bin the gates refuse a decoy beside a part while
//! the part's own pose passes.

use opde_data::bop::SplitDigest;
use opde_geom::nalgebra::Translation3;
use opde_geom::refine::RefineError;
use opde_geom::{PoseNoise, crop_sphere_indices, perturbed_pose};
use opde_model::{
    AxisRefiner, Certification, DataRef, Envelope, FitMeasure, ModelConfig, best_half_behind_share,
    best_half_rms_mm, ends_margin_nats, gate,
};
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn envelope(position_sd_mm: f32, behind_share: Option<f32>) -> Envelope {
    Envelope {
        position_sd_mm,
        tilt_sd_deg: None,
        tilt_quantile: None,
        end_support: None,
        end_support_quantile: None,
        behind_share,
        quantile: 0.97,
        behind_quantile: None,
        best_half_behind_share: None,
        best_half_quantile: None,
        pitch_mm: None,
        pitch_quantile: None,
        rms_mm: None,
        rms_quantile: None,
        ends_agree_share: None,
        revolution_agree_share: None,
        data: DataRef::Digest(SplitDigest {
            dataset: "d".into(),
            split: "val".into(),
            seed: Some(3),
            scenes: 40,
            files: 160,
            sha256: "cd".repeat(32),
        }),
    }
}

/// A part's pose as the paper's estimator gives it (its noise, the true end).
fn paper_noise_pose(
    cam_from_obj: &opde_geom::Pose,
    frame: &opde_geom::SymmetryFrame,
    rng: &mut ChaCha8Rng,
) -> opde_geom::Pose {
    perturbed_pose(cam_from_obj, frame, false, 0.0, &PoseNoise::default(), rng)
}

fn measure(position_sd_mm: f32, behind_share: f32) -> FitMeasure {
    FitMeasure {
        shift_mm: 1.0,
        tilt_deg: 2.0,
        rms_mm: 0.15,
        surface_points: 1000,
        contour_points: 100,
        position_sd_mm,
        tilt_sd_deg: 0.1,
        initial_depth_median_mm: 1.0,
        behind_share,
        pitch_mm: 0.27,
        coarse_start: false,
        end_support: 0.9,
    }
}

proptest! {
    #[test]
    fn the_gates_pass_a_pose_whose_worse_half_lies_inside_and_refuse_it_beyond(
        limit in 0.001f32..1.0, share in 0.0f32..1.0, a in 0.0f32..2.0, b in 0.0f32..2.0,
        ba in 0.0f32..1.0, bb in 0.0f32..1.0,
    ) {
        let e = envelope(limit, Some(share));
        let verdict = gate(&[measure(a, ba), measure(b, bb)], &e);
        let inside = a.max(b) <= limit && ba.max(bb) <= share;
        prop_assert_eq!(verdict.is_ok(), inside);
        if a.max(b) > limit {
            let is_unpinned = matches!(verdict, Err(RefineError::Unpinned { .. }));
            prop_assert!(is_unpinned);
        }
    }
}

fn best_half_envelope(position_sd_mm: f32, best_half: f32) -> Envelope {
    Envelope {
        behind_share: None,
        best_half_behind_share: Some(best_half),
        best_half_quantile: Some(0.97),
        quantile: 0.99,
        ..envelope(position_sd_mm, None)
    }
}

proptest! {
    #[test]
    fn the_best_half_gate_passes_a_pose_when_either_half_lies_inside(
        share in 0.0f32..1.0, ba in 0.0f32..1.0, bb in 0.0f32..1.0,
    ) {
        let e = best_half_envelope(1.0, share);
        let verdict = gate(&[measure(0.01, ba), measure(0.01, bb)], &e);
        prop_assert_eq!(verdict.is_ok(), ba.min(bb) <= share);
        if let Err(e) = verdict {
            let neither = matches!(e, RefineError::NeitherHalfThere { .. });
            prop_assert!(neither);
        }
        // The halves' order does not matter, and one fit for both halves is its own best.
        prop_assert_eq!(
            best_half_behind_share(&[measure(0.01, ba), measure(0.01, bb)]),
            best_half_behind_share(&[measure(0.01, bb), measure(0.01, ba)])
        );
        prop_assert_eq!(best_half_behind_share(&[measure(0.01, ba)]), ba);
    }
}

/// object-1's wrong end overhangs the background: with two fits, the worse half's body sees
/// behind it on 10–30 % of its rays (median 0.12 on o1-cert/val), the right half's about 1 %.
/// The gate on the worse half refused about 4 % of the part's own poses at the certificate's
/// noise; the gate on the better half passes them and still refuses a fit that neither half's
/// body explains (a pose slid 26 mm along a pin: 23–86 % of the rays).
#[test]
fn regression_a_part_whose_wrong_end_overhangs_the_background_was_refused() {
    let own = [measure(0.02, 0.24), measure(0.02, 0.009)];
    assert!(gate(&own, &envelope(0.139, Some(0.232))).is_err());
    assert!(gate(&own, &best_half_envelope(0.209, 0.048)).is_ok());
    let slid = [measure(0.12, 0.2344)];
    let why = gate(&slid, &best_half_envelope(0.209, 0.048)).expect_err("refused");
    assert!(
        why.to_string().contains("either way up") && why.to_string().contains("23 %"),
        "{why}"
    );
    assert!(best_half_behind_share(&[measure(0.02, f32::NAN), measure(0.02, 0.0)]).is_nan());
    assert!(
        gate(
            &[measure(0.02, f32::NAN)],
            &best_half_envelope(0.209, 0.048)
        )
        .is_err()
    );
}

#[test]
fn a_nan_or_infinite_measure_is_outside_and_an_envelope_without_the_behind_bound_skips_it() {
    for bad in [f32::NAN, f32::INFINITY] {
        assert!(gate(&[measure(bad, 0.0)], &envelope(1.0, Some(0.5))).is_err());
        assert!(gate(&[measure(0.01, bad)], &envelope(1.0, Some(0.5))).is_err());
    }
    assert!(gate(&[measure(0.01, 0.99)], &envelope(1.0, None)).is_ok());
    let why = gate(&[measure(0.01, 0.6)], &envelope(1.0, Some(0.2)))
        .expect_err("outside")
        .to_string();
    assert!(
        why.contains("does not look like this part") && why.contains("60 %"),
        "{why}"
    );
}

#[test]
fn a_certification_written_before_envelopes_reads_and_says_it_records_none() {
    let c = crate::certification::certification(1.0);
    let mut json = serde_json::to_value(&c).expect("JSON");
    assert!(
        json.get("envelope").is_none(),
        "no envelope, no key: {json}"
    );
    json.as_object_mut().expect("object").remove("envelope");
    let back: Certification = serde_json::from_value(json).expect("reads");
    assert_eq!(back.envelope, None);
    assert!(
        back.covers().contains("records no envelope"),
        "{}",
        back.covers()
    );
    let mut with = c.clone();
    with.envelope = Some(envelope(0.033, Some(0.042)));
    let back: Certification =
        serde_json::from_str(&serde_json::to_string(&with).expect("JSON")).expect("reads");
    assert_eq!(back, with);
    // An envelope written before per-gate shares has no keys for them, and reads.
    let json = serde_json::to_string(&with).expect("JSON");
    assert!(
        !json.contains("best_half") && !json.contains("behind_quantile"),
        "{json}"
    );
    let mut best = c.clone();
    best.envelope = Some(best_half_envelope(0.209, 0.048));
    let best_back: Certification =
        serde_json::from_str(&serde_json::to_string(&best).expect("JSON")).expect("reads");
    assert_eq!(best_back, best);
    let covers = best_back.covers();
    assert!(
        covers.contains("better-fitting half")
            && covers.contains("4.8 %")
            && covers.contains("the bounds the 99 %, 97 %"),
        "{covers}"
    );
    assert!(
        back.covers().contains("±0.033 mm") && back.covers().contains("4.2 %"),
        "{}",
        back.covers()
    );
}

/// On a simulated Zivid bin: a part's own noisy pose and the same pose 20 mm across the view
/// ray, through the refinement with the shipped object-2's envelope bounds. The part's own
/// poses mostly pass; no decoy that the refinement accepts passes the gates.
#[test]
fn the_gates_refuse_decoys_beside_a_part_that_the_refinement_accepts() {
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let mut refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    refiner.envelope = Some(envelope(0.033, Some(0.042)));
    let crop_mm = ModelConfig::cpu().crop_factor * object.spec.radius_mm;
    let (scene, cloud) = crate::fixture::zivid_bin(&object, 0);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut own, mut own_passed, mut decoys, mut decoys_passed) = (0, 0, 0, 0);
    for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.5) {
        let init = paper_noise_pose(&inst.cam_from_obj, &frame, &mut rng);
        let centre = frame.centre_in(&init);
        let across = centre
            .coords
            .cross(&opde_geom::nalgebra::Vector3::x())
            .normalize()
            * 20.0;
        let decoy = Translation3::from(across) * init;
        for (pose, is_decoy) in [(init, false), (decoy, true)] {
            let c = frame.centre_in(&pose);
            let inside = crop_sphere_indices(&cloud, &c, crop_mm);
            let verdict = refiner.fit_halves(&cloud, &inside, &pose, &frame);
            let passed = verdict.is_ok();
            if is_decoy {
                decoys += 1;
                decoys_passed += usize::from(passed);
            } else {
                own += 1;
                own_passed += usize::from(passed);
            }
        }
    }
    assert!(own >= 5, "too few visible parts: {own}");
    assert!(
        own_passed * 10 >= own * 7,
        "the parts' own poses: {own_passed} of {own} passed"
    );
    assert_eq!(
        decoys_passed, 0,
        "{decoys_passed} of {decoys} decoys passed the gates"
    );
}

#[test]
fn a_damaged_envelope_makes_the_certification_invalid() {
    let mut c = crate::certification::certification(1.0);
    assert_eq!(c.invalid(), None);
    for (sd, behind, q) in [
        (f32::NAN, Some(0.1), 0.97),
        (-0.1, Some(0.1), 0.97),
        (0.03, Some(1.5), 0.97),
        (0.03, None, 0.0),
    ] {
        let mut e = envelope(sd, behind);
        e.quantile = q;
        c.envelope = Some(e);
        assert!(
            c.invalid().is_some_and(|w| w.contains("envelope")),
            "{sd} {behind:?} {q}"
        );
    }
    c.envelope = Some(envelope(0.03, None));
    assert_eq!(c.invalid(), None);
    for (bound, q) in [(1.5, Some(0.97)), (0.05, Some(0.0)), (f32::NAN, None)] {
        let mut e = best_half_envelope(0.03, bound);
        e.best_half_quantile = q;
        c.envelope = Some(e);
        assert!(
            c.invalid().is_some_and(|w| w.contains("envelope")),
            "{bound} {q:?}"
        );
    }
    for share in [0.0, 1.5, f32::NAN] {
        let mut e = envelope(0.03, None);
        e.ends_agree_share = Some(share);
        c.envelope = Some(e.clone());
        assert!(
            c.invalid().is_some_and(|w| w.contains("envelope")),
            "{share}"
        );
        e.ends_agree_share = None;
        e.revolution_agree_share = Some(share);
        c.envelope = Some(e);
        assert!(
            c.invalid().is_some_and(|w| w.contains("envelope")),
            "revolution {share}"
        );
    }
}

/// On a simulated Zivid bin of object-1 pins, with the best-half gate at the bounds object-1 is
/// certified with: the pins' own noisy poses pass, and a pose slid 26 mm along a pin's axis
/// (the decoys beside a part that came out certain and wrong on o1-cert/val) never does.
#[test]
fn the_best_half_gate_refuses_a_pose_slid_along_a_pin_and_passes_its_own() {
    let object = crate::fixture::builtin("object-1");
    let frame = object.spec.frame();
    let mut refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    refiner.envelope = Some(best_half_envelope(0.33, 0.05));
    let crop_mm = ModelConfig::cpu().crop_factor * object.spec.radius_mm;
    let (scene, cloud) = crate::fixture::zivid_bin(&object, 0);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut own, mut own_passed, mut slid, mut slid_passed) = (0, 0, 0, 0);
    for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.5) {
        let init = paper_noise_pose(&inst.cam_from_obj, &frame, &mut rng);
        let axis = (init * frame.obj_from_sym()).rotation * opde_geom::nalgebra::Vector3::z();
        for (pose, is_slid) in [
            (init, false),
            (Translation3::from(axis * 26.0) * init, true),
            (Translation3::from(axis * -26.0) * init, true),
        ] {
            let inside = crop_sphere_indices(&cloud, &frame.centre_in(&pose), crop_mm);
            let passed = refiner.fit_halves(&cloud, &inside, &pose, &frame).is_ok();
            if is_slid {
                slid += 1;
                slid_passed += usize::from(passed);
            } else {
                own += 1;
                own_passed += usize::from(passed);
            }
        }
    }
    assert!(own >= 5, "too few visible parts: {own}");
    assert!(
        own_passed * 10 >= own * 8,
        "the pins' own poses: {own_passed} of {own} passed"
    );
    assert_eq!(slid_passed, 0, "{slid_passed} of {slid} slid poses passed");
}

fn sensor_envelope(pitch_mm: f32, rms_mm: f32) -> Envelope {
    Envelope {
        pitch_mm: Some(pitch_mm),
        pitch_quantile: Some(1.0),
        rms_mm: Some(rms_mm),
        rms_quantile: Some(0.995),
        ..envelope(1.0, None)
    }
}

proptest! {
    #[test]
    fn the_sensor_gates_refuse_a_coarser_view_and_a_noisier_surface_on_the_better_half(
        pitch in 0.05f32..2.0, limit in 0.05f32..2.0, ra in 0.0f32..0.5, rb in 0.0f32..0.5,
        rms_limit in 0.01f32..0.5,
    ) {
        let with = |p: f32, rms: f32| FitMeasure { pitch_mm: p, rms_mm: rms, ..measure(0.01, 0.0) };
        let fits = [with(pitch, ra), with(pitch, rb)];
        let verdict = gate(&fits, &sensor_envelope(limit, rms_limit));
        prop_assert_eq!(best_half_rms_mm(&fits), ra.min(rb));
        prop_assert_eq!(verdict.is_ok(), pitch <= limit && ra.min(rb) <= rms_limit);
        match verdict {
            Err(RefineError::Coarser { .. }) => prop_assert!(pitch > limit),
            Err(RefineError::Noisier { .. }) => prop_assert!(pitch <= limit),
            Err(e) => prop_assert!(false, "unexpected {e}"),
            Ok(()) => {}
        }
    }
}

/// The dataset conditions on fresh splits (session 26): the 640 × 480 camera and twice the
/// sensor noise were decided as if certified (object-2's pose 2 wrong in 40, its reflection 1
/// in 25), though the view differs in what `opde predict` sees: how finely it samples the part
/// and how rough its surface is. On the same four bins seen three ways, with bounds like
/// object-2's: the Zivid view's own poses pass; the small camera's are refused as coarser,
/// the noisier sensor's as noisier.
#[test]
fn regression_another_camera_or_a_noisier_sensor_was_decided_as_if_certified() {
    let object = crate::fixture::builtin("object-2");
    let frame = object.spec.frame();
    let mut refiner = AxisRefiner::from_mesh(&object.mesh, &frame).unwrap();
    refiner.envelope = Some(sensor_envelope(0.28, 0.17));
    let crop_mm = ModelConfig::cpu().crop_factor * object.spec.radius_mm;
    let noisier = NoiseConfig::default().scaled(2.0);
    for (name, camera, noise) in [
        ("zivid", CameraConfig::zivid(), NoiseConfig::default()),
        (
            "small camera",
            CameraConfig::small(),
            NoiseConfig::default(),
        ),
        ("twice the noise", CameraConfig::zivid(), noisier),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut fitted, mut passed, mut coarser, mut noisier) = (0, 0, 0, 0);
        for scene_id in 0..4 {
            let (scene, cloud) = crate::fixture::bin_seen_by(&object, scene_id, &camera, &noise);
            for inst in scene.instances.iter().filter(|i| i.visib_fract() >= 0.5) {
                let init = paper_noise_pose(&inst.cam_from_obj, &frame, &mut rng);
                let inside = crop_sphere_indices(&cloud, &frame.centre_in(&init), crop_mm);
                match refiner.fit_halves(&cloud, &inside, &init, &frame) {
                    Ok(_) => passed += 1,
                    Err(opde_model::ModelError::RefinementFailed(RefineError::Coarser {
                        ..
                    })) => coarser += 1,
                    Err(opde_model::ModelError::RefinementFailed(RefineError::Noisier {
                        ..
                    })) => noisier += 1,
                    Err(_) => continue,
                }
                fitted += 1;
            }
        }
        assert!(fitted >= 5, "{name}: only {fitted} poses fitted");
        let (expected, got) = match name {
            "zivid" => ("pass", passed),
            "small camera" => ("coarser", coarser),
            _ => ("noisier", noisier),
        };
        assert!(
            got * 10 >= fitted * 8,
            "{name}: {got} of {fitted} fitted poses {expected} (passed {passed}, coarser {coarser}, noisier {noisier})"
        );
    }
}

proptest! {
    #[test]
    fn the_ends_margin_is_the_evidence_log_odds_of_the_likelier_end(
        half in 1usize..20, seed in 0u64..1000, shift in -100.0f32..100.0, lift in -50.0f32..50.0,
    ) {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let e: Vec<f32> = (0..2 * half).map(|_| rng.random_range(-500.0f32..0.0)).collect();
        let (m0, m1) = (ends_margin_nats(0, &e), ends_margin_nats(1, &e));
        prop_assert!((m0 + m1).abs() <= 1e-3, "{m0} against {m1}");
        // A constant added to every candidate says nothing about the ends.
        let shifted: Vec<f32> = e.iter().map(|x| x + shift).collect();
        prop_assert!((ends_margin_nats(0, &shifted) - m0).abs() <= 1e-2);
        // Every candidate of end 0 made `lift` nats likelier moves its margin by `lift`.
        let lifted: Vec<f32> = e
            .iter()
            .enumerate()
            .map(|(i, x)| if i < half { x + lift } else { *x })
            .collect();
        prop_assert!((ends_margin_nats(0, &lifted) - (m0 + lift)).abs() <= 1e-2);
    }
}

#[test]
fn an_ends_margin_without_two_halves_of_evidence_is_nan_and_so_outside() {
    assert!(ends_margin_nats(0, &[]).is_nan());
    assert!(ends_margin_nats(0, &[0.0, 1.0, 2.0]).is_nan());
    assert!(ends_margin_nats(2, &[0.0, 1.0]).is_nan());
    assert!(ends_margin_nats(0, &[f32::NEG_INFINITY; 4]).is_nan());
    assert!(ends_margin_nats(0, &[0.0, f32::NAN, 0.0, 0.0]).is_nan());
    assert_eq!(
        ends_margin_nats(0, &[0.0, f32::NEG_INFINITY]),
        f32::INFINITY
    );
}

#[test]
fn an_envelope_with_the_ends_gate_says_so_and_one_without_reads_as_before() {
    let mut e = envelope(0.05, Some(0.04));
    assert!(!e.describe().contains("end"));
    e.ends_agree_share = Some(0.976);
    let words = e.describe();
    assert!(
        words.contains("the part's geometry favours the end the network reads"),
        "{words}"
    );
    assert!(words.contains("97.6 %"), "{words}");
    let json = serde_json::to_string(&e).unwrap();
    assert!(json.contains("ends_agree_share"));
    let without = serde_json::to_string(&envelope(0.05, Some(0.04))).unwrap();
    assert!(!without.contains("ends_agree_share"));
    let read: Envelope = serde_json::from_str(&without).unwrap();
    assert_eq!(read.ends_agree_share, None);
}

#[test]
fn an_envelope_with_the_revolution_gate_says_so_and_one_without_reads_as_before() {
    let mut e = envelope(0.05, Some(0.04));
    assert!(!e.describe().contains("revolution"));
    e.revolution_agree_share = Some(0.412);
    let words = e.describe();
    assert!(
        words.contains(
            "a decided window holds the revolution the part's geometry reads inside its end bins"
        ),
        "{words}"
    );
    assert!(words.contains("41.2 %"), "{words}");
    let json = serde_json::to_string(&e).unwrap();
    assert!(json.contains("revolution_agree_share"));
    let read: Envelope = serde_json::from_str(&json).unwrap();
    assert_eq!(read, e);
    let without = serde_json::to_string(&envelope(0.05, Some(0.04))).unwrap();
    let read: Envelope = serde_json::from_str(&without).unwrap();
    assert_eq!(read.revolution_agree_share, None);
}

/// `e` (with a new bound set) reads back as itself; an envelope without the bound writes no
/// `key` and reads back as the plain one.
fn assert_round_trips_and_is_left_out_without(e: &Envelope, key: &str) {
    let json = serde_json::to_string(e).unwrap();
    let read: Envelope = serde_json::from_str(&json).unwrap();
    assert_eq!(&read, e);
    let plain = envelope(0.05, Some(0.04));
    let without = serde_json::to_string(&plain).unwrap();
    assert!(!without.contains(key), "{without}");
    let read: Envelope = serde_json::from_str(&without).unwrap();
    assert_eq!(read, plain);
}

/// Each of `bads` set into `e` by `set` makes a damaged model.json.
fn assert_damaged_by(e: &Envelope, bads: &[f32], set: fn(&mut Envelope, f32)) {
    for &bad in bads {
        let mut damaged = e.clone();
        set(&mut damaged, bad);
        let cert = Certification {
            envelope: Some(damaged),
            ..crate::certification::certification(1.0)
        };
        assert!(cert.invalid().is_some(), "{bad}");
    }
}

#[test]
fn an_envelope_with_the_tilt_gate_says_so_and_one_without_reads_as_before() {
    let mut e = envelope(0.05, Some(0.04));
    assert!(!e.describe().contains("direction"));
    e.tilt_sd_deg = Some(0.459);
    e.tilt_quantile = Some(0.995);
    let words = e.describe();
    assert!(
        words.contains("the view pins the fitted axis to ±0.050 mm or better, its direction to ±0.46° or better"),
        "{words}"
    );
    assert!(words.contains("99.5 %"), "{words}");
    assert_round_trips_and_is_left_out_without(&e, "tilt");
    // A bound that is no spread is a damaged model.json.
    assert_damaged_by(&e, &[0.0, -1.0, f32::NAN], |e, b| e.tilt_sd_deg = Some(b));
}

#[test]
fn an_envelope_with_the_end_support_gate_says_so_and_one_without_reads_as_before() {
    let mut e = envelope(0.05, Some(0.04));
    assert!(!e.describe().contains("each end"));
    e.end_support = Some(0.162);
    e.end_support_quantile = Some(0.998);
    let words = e.describe();
    assert!(
        words.contains("at least 16 % of the rays through each end of the fitted part meet it"),
        "{words}"
    );
    assert!(words.contains("99.8 %"), "{words}");
    assert_round_trips_and_is_left_out_without(&e, "end_support");
    // A support is a share: outside [0, 1] (or NaN) the model.json is damaged.
    assert_damaged_by(&e, &[-0.1, 1.5, f32::NAN], |e, b| e.end_support = Some(b));
}

proptest! {
    /// The end-support gate: a pose passes exactly when its better half's worse end meets the
    /// view as often as the bound asks, and a refusal names the gate. NaN is refused.
    #[test]
    fn the_end_support_gate_refuses_a_fit_whose_end_the_view_does_not_meet(
        a in 0.0f32..1.0, b in 0.0f32..1.0, limit in 0.0f32..1.0, nan in proptest::bool::ANY,
    ) {
        let e = Envelope { end_support: Some(limit), end_support_quantile: Some(0.998), ..envelope(1.0, None) };
        let with = |s: f32| FitMeasure { end_support: s, ..measure(0.01, 0.0) };
        let b = if nan { f32::NAN } else { b };
        let verdict = gate(&[with(a), with(b)], &e);
        prop_assert_eq!(verdict.is_ok(), !nan && a.max(b) >= limit);
        if let Err(err) = verdict {
            let is_support = matches!(err, RefineError::EndUnsupported { .. });
            prop_assert!(is_support, "{}", err);
            prop_assert!(err.to_string().contains("one end of the fitted part"));
        }
    }

    /// The tilt gate: a pose passes exactly when its worse half's direction is pinned within the
    /// bound, and a refusal names the gate.
    #[test]
    fn the_tilt_gate_refuses_a_fit_whose_direction_the_view_holds_looser_than_certified(
        a in 0.0f32..2.0, b in 0.0f32..2.0, limit in 0.01f32..2.0,
    ) {
        let e = Envelope { tilt_sd_deg: Some(limit), tilt_quantile: Some(0.995), ..envelope(1.0, None) };
        let with = |t: f32| FitMeasure { tilt_sd_deg: t, ..measure(0.01, 0.0) };
        let verdict = gate(&[with(a), with(b)], &e);
        prop_assert_eq!(verdict.is_ok(), a.max(b) <= limit);
        if let Err(err) = verdict {
            let is_tilt = matches!(err, RefineError::TiltUnpinned { .. });
            prop_assert!(is_tilt, "{}", err);
            prop_assert!(err.to_string().contains("direction"));
        }
    }
}
