//! The shift suite's draws keep their stated strengths, and its judge of decoys holds a decided
//! pose to the nearest part (issue 27).

use opde_api::shift::draw::{
    BESIDE_MM, DrawScene, HEAVY_TAIL_SHARE, OFF_PART_MARGIN_MM, TURNED_DEG,
};
use opde_api::shift::{
    PoseGap, Shift, decoy_decision_is_right, draw_initial, init_nearer_another_part,
};
use opde_eval::{Decision, Outcome, Window};
use opde_geom::nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use opde_geom::refine::AxisHalves;
use opde_geom::{Pose, PoseNoise, SymmetryFrame};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn frame() -> SymmetryFrame {
    SymmetryFrame::from_axis(Point3::new(1.0, -2.0, 3.0), Vector3::new(0.2, 0.1, 1.0))
        .expect("an axis")
}

fn part(rx: f32, ry: f32, x: f32, y: f32) -> Pose {
    Translation3::new(x, y, 450.0) * UnitQuaternion::from_euler_angles(rx, ry, 0.3)
}

fn axis(p: &Pose, f: &SymmetryFrame) -> Vector3<f32> {
    (p * f.obj_from_sym()).rotation * Vector3::z()
}

const NO_SCENE: DrawScene = DrawScene {
    parts: &[],
    points: &[],
    radius_mm: 10.0,
};

proptest! {
    #[test]
    fn whether_an_initial_pose_is_astray_depends_on_its_centre_alone(
        x in -12.0f32..12.0, y in -12.0f32..12.0, rx in -1.5f32..1.5, ry in -1.5f32..1.5,
    ) {
        let f = frame();
        let parts = [part(0.2, 0.1, 0.0, 0.0), part(0.2, 0.1, 7.0, 0.0)];
        // Any orientation about the same centre gives the same answer.
        let at = |rx: f32, ry: f32| {
            let q = part(rx, ry, 0.0, 0.0);
            let c = f.centre_in(&q);
            let target = f.centre_in(&parts[0]) + Vector3::new(x, y, 0.0);
            Translation3::from(target - c) * q
        };
        let (a, b) = (at(rx, ry), at(0.0, 0.0));
        prop_assert_eq!(
            init_nearer_another_part(&a, &parts[0], &parts, &f),
            init_nearer_another_part(&b, &parts[0], &parts, &f)
        );
        // And it is the nearer centre that decides.
        let c = f.centre_in(&a);
        let nearer_other = (c - f.centre_in(&parts[1])).norm() < (c - f.centre_in(&parts[0])).norm();
        prop_assert_eq!(init_nearer_another_part(&a, &parts[0], &parts, &f), nearer_other);
    }

    #[test]
    fn turned_axis_decoys_turn_the_axis_30_to_90_degrees_at_the_true_centre(
        seed in 0u64..10_000, rx in -1.5f32..1.5, ry in -1.5f32..1.5,
    ) {
        let (f, gt) = (frame(), part(rx, ry, 10.0, -5.0));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = draw_initial(&Shift::TurnedAxis, &gt, &f, &PoseNoise::default(), &NO_SCENE, &mut rng)
            .expect("a pose");
        prop_assert!((f.centre_in(&d) - f.centre_in(&gt)).norm() < 1e-3);
        // Either end: the angle to the nearer end of the true axis.
        let cos = axis(&d, &f).dot(&axis(&gt, &f)).abs().min(1.0);
        let deg = cos.acos().to_degrees();
        let turned = deg.min(180.0 - deg);
        prop_assert!(turned >= TURNED_DEG.0 - 0.01 && turned <= TURNED_DEG.1 + 0.01, "{turned}");
    }

    #[test]
    fn beside_decoys_lie_15_to_30_mm_across_the_view_ray_from_a_noisy_pose(
        seed in 0u64..10_000, x in -80.0f32..80.0, y in -60.0f32..60.0,
    ) {
        let (f, gt) = (frame(), part(0.4, -0.2, x, y));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = draw_initial(&Shift::Beside, &gt, &f, &PoseNoise::NONE, &NO_SCENE, &mut rng)
            .expect("a pose");
        let (c, g) = (f.centre_in(&d), f.centre_in(&gt));
        let moved = (c - g).norm();
        prop_assert!(moved >= BESIDE_MM.0 - 0.01 && moved <= BESIDE_MM.1 + 0.01, "{moved}");
        // Across the ray through the noisy (here: exact) pose's centre.
        prop_assert!((c - g).dot(&g.coords.normalize()).abs() < 1e-2);
    }

    #[test]
    fn off_part_decoys_keep_clear_of_every_part(seed in 0u64..10_000) {
        let f = frame();
        let parts = [part(0.1, 0.2, 0.0, 0.0), part(1.0, 0.0, 40.0, 0.0)];
        // Scene points on a floor plane 500 mm away, some beneath the parts.
        let points: Vec<_> = (0..400)
            .map(|i| Point3::new((i % 20) as f32 * 10.0 - 100.0, (i / 20) as f32 * 10.0 - 100.0, 500.0))
            .collect();
        let scene = DrawScene { parts: &parts, points: &points, radius_mm: 10.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        if let Some(d) = draw_initial(&Shift::OffPart, &parts[0], &f, &PoseNoise::default(), &scene, &mut rng) {
            for p in &parts {
                prop_assert!((f.centre_in(&d) - f.centre_in(p)).norm() >= 10.0 + OFF_PART_MARGIN_MM - 1e-3);
            }
        }
    }
}

#[test]
fn heavy_tails_give_about_a_tenth_of_the_poses_a_large_extra_error() {
    let (f, gt) = (frame(), part(0.3, 0.2, 5.0, 5.0));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = 4000;
    let large = (0..n)
        .filter(|_| {
            let d = draw_initial(
                &Shift::HeavyTails,
                &gt,
                &f,
                &PoseNoise::NONE,
                &NO_SCENE,
                &mut rng,
            )
            .expect("a pose");
            let moved = (f.centre_in(&d) - f.centre_in(&gt)).norm();
            let cos = axis(&d, &f).dot(&axis(&gt, &f)).abs().min(1.0);
            let tilt = cos.acos().to_degrees().min(180.0 - cos.acos().to_degrees());
            moved >= 2.99 || tilt >= 9.99
        })
        .count();
    let share = large as f32 / n as f32;
    assert!(
        (share - HEAVY_TAIL_SHARE).abs() < 0.015,
        "{large} of {n} poses have a heavy-tail error"
    );
}

#[test]
fn shift_names_round_trip_and_a_wrong_name_says_what_is_known() {
    for s in Shift::SUITE {
        assert_eq!(Shift::from_name(&s.name()).expect("known"), s);
    }
    assert_eq!(
        Shift::from_name("noise-x2.5").expect("known"),
        Shift::Noise(2.5)
    );
    let e = Shift::from_name("noise-x0")
        .expect_err("no zero noise")
        .to_string();
    assert!(
        e.contains("heavy-tails") && e.contains("decoy-off-part"),
        "{e}"
    );
    assert_eq!(
        Shift::parse_list(&["all".into()]).expect("all").len(),
        Shift::SUITE.len()
    );
}

fn certain_reflection(r: u8) -> Outcome {
    Outcome::Certain(Decision::Reflection {
        reflection: r,
        mass: 0.999,
    })
}

#[test]
fn a_decoy_decision_is_right_only_on_the_nearest_part_within_3_mm_and_10_degrees() {
    let f = frame();
    let parts = [part(0.2, 0.1, 0.0, 0.0), part(-0.4, 0.3, 60.0, 0.0)];
    let judge = |decided: &Pose, outcome: &Outcome| {
        let halves = AxisHalves::unrefined(decided, &f);
        decoy_decision_is_right(outcome, &halves, decided, &parts, &f).expect("certain")
    };
    // On the second part, exactly: right (reflection 0 is the pose's own half).
    assert!(judge(&parts[1], &certain_reflection(0)));
    // The other end of its axis: wrong.
    assert!(!judge(&parts[1], &certain_reflection(1)));
    // 4 mm beside it: wrong; 2 mm: right.
    assert!(!judge(
        &(Translation3::new(4.0, 0.0, 0.0) * parts[1]),
        &certain_reflection(0)
    ));
    assert!(judge(
        &(Translation3::new(2.0, 0.0, 0.0) * parts[1]),
        &certain_reflection(0)
    ));
    // A pose decision also needs the revolution within 7.5°.
    let pose = Outcome::Certain(Decision::Pose {
        window: Window {
            reflection: 0,
            start: 0,
            len: 15,
            mass: 0.99,
        },
    });
    let revolved = |deg: f32| parts[1] * f.revolve_obj(deg);
    assert!(judge(&revolved(5.0), &pose));
    assert!(!judge(&revolved(10.0), &pose));
    assert!(judge(&revolved(10.0), &certain_reflection(0)));
    // Uncertain: nothing to judge.
    let uncertain = Outcome::Uncertain {
        reason: String::new(),
        best_mass: 0.1,
    };
    let halves = AxisHalves::unrefined(&parts[0], &f);
    assert_eq!(
        decoy_decision_is_right(&uncertain, &halves, &parts[0], &parts, &f),
        None
    );
}

#[test]
fn a_pose_gap_measures_centre_axis_and_revolution() {
    let a = Pose::identity();
    let b = Translation3::new(0.0, 3.0, 4.0)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 20f32.to_radians());
    let g = PoseGap::between(&b, &a);
    assert!((g.centre_mm - 5.0).abs() < 1e-4);
    assert!(g.axis_deg.abs() < 1e-3);
    assert!((g.revolution_deg - 20.0).abs() < 1e-3, "{g:?}");
    let flipped = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI);
    assert!(
        (PoseGap::between(&Pose::from_parts(Default::default(), flipped), &a).axis_deg - 180.0)
            .abs()
            < 1e-3
    );
}

#[test]
fn an_initial_pose_nearer_a_neighbour_than_its_own_part_is_astray() {
    let f = frame();
    let own = part(0.2, 0.1, 0.0, 0.0);
    let parts = [own, part(-0.4, 0.3, 7.0, 0.0)];
    let moved = |x: f32| Translation3::new(x, 0.0, 0.0) * own;
    assert!(!init_nearer_another_part(&own, &own, &parts, &f));
    assert!(!init_nearer_another_part(&moved(3.0), &own, &parts, &f));
    assert!(init_nearer_another_part(&moved(4.5), &own, &parts, &f));
    assert!(init_nearer_another_part(&parts[1], &own, &parts, &f));
    // Alone in the bin, nothing else to be nearer.
    assert!(!init_nearer_another_part(&moved(20.0), &own, &[own], &f));
}
