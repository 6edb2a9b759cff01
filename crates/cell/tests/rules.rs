//! The rules the cell applies, against hand-made poses: insertability, alignment, the judge of
//! an insertion; the estimator's error rates; the binomial test.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use opde_cell::{Belief, Estimator, Insertability, Scorer, binomial_two_sided, insertion_correct};
use opde_geom::{CandidateGrid, Pose, SymmetryFrame};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A frame whose axis is the object's z through (0, 0, 5): poses below tilt the axis directly.
fn frame() -> SymmetryFrame {
    SymmetryFrame::from_axis(nalgebra::Point3::new(0.0, 0.0, 5.0), Vector3::z()).expect("axis")
}

/// A part whose axis is tilted `deg` from vertical about the world x axis.
fn tilted(deg: f32) -> Pose {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 10.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), deg.to_radians()),
    )
}

#[test]
fn lying_allows_an_axis_within_its_angle_of_horizontal_either_way() {
    let rule = Insertability::Lying { max_deg: 30.0 };
    let f = frame();
    // 90° from vertical = horizontal; 61° from vertical = 29° above horizontal.
    for (deg, ok) in [
        (90.0, true),
        (61.0, true),
        (59.0, false),
        (0.0, false),
        (119.0, true),
        (121.0, false),
        (151.0, false),
        (180.0, false),
    ] {
        assert_eq!(
            rule.allows(&tilted(deg), &f),
            ok,
            "axis {deg}° from vertical"
        );
    }
}

#[test]
fn upright_allows_only_the_decided_face_up() {
    let rule = Insertability::Upright { max_deg: 20.0 };
    let f = frame();
    for (deg, ok) in [
        (0.0, true),
        (19.0, true),
        (21.0, false),
        (90.0, false),
        (180.0, false),
        (161.0, false),
    ] {
        assert_eq!(
            rule.allows(&tilted(deg), &f),
            ok,
            "axis {deg}° from vertical"
        );
    }
}

#[test]
fn insertability_by_shape_and_by_name() {
    // object-1 (30 mm long, radius 5) lies; object-2 (14 mm long, radius 10) stands.
    assert_eq!(
        Insertability::for_shape(30.8, 5.0),
        Insertability::Lying { max_deg: 30.0 }
    );
    assert_eq!(
        Insertability::for_shape(14.0, 10.0),
        Insertability::Upright { max_deg: 20.0 }
    );
    assert_eq!(
        Insertability::parse("upright:15"),
        Ok(Insertability::Upright { max_deg: 15.0 })
    );
    for bad in [
        "upright",
        "sideways:10",
        "lying:abc",
        "lying:95",
        "lying:-1",
        "lying:NaN",
    ] {
        assert!(Insertability::parse(bad).is_err(), "{bad}");
    }
}

proptest! {
    /// Aligning any pose makes it insertable, by the smallest turn: the axis's distance to the
    /// allowed set (its elevation for lying, its angle to up for upright).
    #[test]
    fn alignment_makes_any_pose_insertable_by_the_smallest_turn(
        ax in -1.0f32..1.0, ay in -1.0f32..1.0, az in -1.0f32..1.0, angle in 0.0f32..std::f32::consts::PI,
    ) {
        let axis = Vector3::new(ax, ay, az);
        prop_assume!(axis.norm() > 0.1);
        let pose = Isometry3::from_parts(
            Translation3::new(3.0, -2.0, 8.0),
            UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle),
        );
        let f = frame();
        let up = (pose.rotation * f.axis_obj()).z.clamp(-1.0, 1.0);
        for (rule, needed) in [
            (Insertability::Lying { max_deg: 0.5 }, up.abs().asin()),
            (Insertability::Upright { max_deg: 0.5 }, up.acos()),
        ] {
            let turn = rule.alignment(&pose, &f);
            let aligned = Isometry3::from_parts(pose.translation, turn * pose.rotation);
            prop_assert!(rule.allows(&aligned, &f), "{rule:?}");
            prop_assert!((turn.angle() - needed).abs() < 2e-3, "turned {} for {}", turn.angle(), needed);
        }
    }
}

fn certain(scorer: &Scorer, init: &Pose, f: &SymmetryFrame) -> Belief {
    let empty = opde_geom::PointCloud::new(Vec::new());
    scorer
        .believe(&empty, init, f, 0)
        .expect("the baseline needs no cloud")
}

#[test]
fn the_judge_of_an_insertion_wants_the_decided_reflection_and_revolution() {
    let grid = CandidateGrid::default();
    let f = frame();
    let init = tilted(0.0);
    let revolved = |deg: f32| init * f.revolve_obj(deg);
    let flipped = init * f.flip_obj();
    // The reflection task: any revolution, not the other end.
    let reflection = Scorer::AsEstimated {
        window_deg: None,
        tolerance_deg: None,
        grid,
    };
    let b = certain(&reflection, &init, &f);
    assert!(insertion_correct(&b, &init, &grid, &f));
    assert!(insertion_correct(&b, &revolved(100.0), &grid, &f));
    assert!(!insertion_correct(&b, &flipped, &grid, &f));
    // The pose task with a 15° window centred on the estimate: ±7 bins.
    let pose = Scorer::AsEstimated {
        window_deg: Some(15.0),
        tolerance_deg: None,
        grid,
    };
    let b = certain(&pose, &init, &f);
    assert!(insertion_correct(&b, &revolved(7.0), &grid, &f));
    assert!(insertion_correct(&b, &revolved(-7.0), &grid, &f));
    assert!(!insertion_correct(&b, &revolved(9.0), &grid, &f));
    assert!(!insertion_correct(&b, &flipped, &grid, &f));
    // An uncertain belief is never right to insert.
    let unsure = Belief::uncertain("test".into(), &init, &f);
    assert!(!insertion_correct(&unsure, &init, &grid, &f));
}

/// The task rule's judge is the fixture's: the true revolution, not rounded to a bin, within
/// ±N° of the commanded one (the decided window's centre), and the decided end.
#[test]
fn the_task_rules_judge_measures_the_true_revolution_against_the_tolerance() {
    let grid = CandidateGrid::default();
    let f = frame();
    let init = tilted(0.0);
    let revolved = |deg: f32| init * f.revolve_obj(deg);
    let window = opde_eval::Policy::Task {
        tolerance_deg: 7.5,
        tau: 0.9,
    }
    .window_deg_on(&grid);
    assert_eq!(window, Some(15.0));
    let task = Scorer::AsEstimated {
        window_deg: window,
        tolerance_deg: Some(7.5),
        grid,
    };
    let b = certain(&task, &init, &f);
    for (deg, right) in [
        (0.0, true),
        (7.4, true),
        (-7.4, true),
        (7.6, false),
        (-7.6, false),
    ] {
        assert_eq!(
            insertion_correct(&b, &revolved(deg), &grid, &f),
            right,
            "{deg}°"
        );
    }
    assert!(!insertion_correct(&b, &(init * f.flip_obj()), &grid, &f));
    // The bins' judge of the 15° window rounds first: 7.4° is bin 7, inside; 7.6° is bin 8.
    let pose = Scorer::AsEstimated {
        window_deg: Some(15.0),
        tolerance_deg: None,
        grid,
    };
    let b = certain(&pose, &init, &f);
    assert!(insertion_correct(&b, &revolved(7.4), &grid, &f));
    assert!(!insertion_correct(&b, &revolved(7.6), &grid, &f));
}

/// The shipped object-2's task rule at ±7.5° holds the certificate of its 15° window rule: the
/// same decisions, so the same threshold; another tolerance was not certified.
#[test]
fn the_task_rule_at_the_windows_tolerance_takes_the_window_rules_certificate() {
    let predictor = crate::common::shipped_predictor("object-2");
    let rules = predictor
        .meta()
        .rules(&["pose", "task:7.5", "task:3"], 15.0, None)
        .expect("rules");
    assert!(matches!(
        rules[1].threshold,
        opde_eval::Threshold::Certified { .. }
    ));
    assert_eq!(rules[1].tau(), rules[0].tau());
    assert!(!rules[2].decides(), "{}", rules[2].describe());
    assert!(
        rules[2].describe().contains("task:3"),
        "{}",
        rules[2].describe()
    );
}

/// The estimator's stated wrong rates are what its poses give under the cell's judge (20,000
/// draws; the rates within 1.5 points).
#[test]
fn the_estimators_wrong_rate_is_what_its_poses_give() {
    let grid = CandidateGrid::default();
    let f = frame();
    let truth = tilted(35.0);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (est, window) in [
        (Estimator::coin_flip(), None),
        (Estimator::coin_flip(), Some(15.0)),
        (
            Estimator {
                wrong_reflection: 0.2,
                revolution_right: 0.9,
                ..Estimator::coin_flip()
            },
            Some(15.0),
        ),
        (
            Estimator {
                wrong_reflection: 0.864,
                ..Estimator::coin_flip()
            },
            None,
        ),
    ] {
        let scorer = Scorer::AsEstimated {
            window_deg: window,
            tolerance_deg: None,
            grid,
        };
        let n = 20_000;
        let wrong = (0..n)
            .filter(|_| {
                let init = est.initial_pose(&truth, &f, &mut rng);
                !insertion_correct(&certain(&scorer, &init, &f), &truth, &grid, &f)
            })
            .count();
        let seen = wrong as f64 / n as f64;
        let said = est.wrong_rate(window);
        assert!(
            (seen - said).abs() < 0.015,
            "{est:?} {window:?}: {seen} drawn vs {said} stated"
        );
    }
}

/// Exact values: P(X = 0 or 10) = 2/1024; P(X ≤ 1 or ≥ 9) = 22/1024 under Binom(10, ½).
#[test]
fn the_two_sided_binomial_test_matches_exact_sums() {
    assert!((binomial_two_sided(5, 10, 0.5) - 1.0).abs() < 1e-9);
    assert!((binomial_two_sided(0, 10, 0.5) - 2.0 / 1024.0).abs() < 1e-9);
    assert!((binomial_two_sided(9, 10, 0.5) - 22.0 / 1024.0).abs() < 1e-9);
    assert!((binomial_two_sided(0, 0, 0.3) - 1.0).abs() < 1e-12);
    // No wrong insertion in 200 is unlikely under a 50 % rate, plausible under 0.1 %.
    assert!(binomial_two_sided(0, 200, 0.5) < 1e-50);
    assert!(binomial_two_sided(0, 200, 0.001) > 0.5);
}
