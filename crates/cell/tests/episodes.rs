//! Whole episodes in a tiny cell: a step of each kind, a never-certain policy flipping to its
//! budget, the strategy blind to the truth, and determinism for a seed.

use opde_cell::{
    ActionKind, Cell, Contender, Episode, Insertability, Scorer, StepResult, Stop, Strategy,
    StrategyKind, run_episode,
};
use opde_geom::CandidateGrid;
use opde_synth::object::SynthObject;

use crate::common::{
    certified_rule, distribution, opde_scorer, paper, perfect, shipped_predictor, tiny,
};

fn baseline(window_deg: Option<f32>) -> Contender<'static> {
    paper(Scorer::AsEstimated {
        window_deg,
        tolerance_deg: None,
        grid: CandidateGrid::default(),
    })
}

fn kinds(ep: &Episode) -> Vec<ActionKind> {
    ep.steps.iter().map(|s| s.action).collect()
}

#[test]
fn a_trusted_estimator_inserts_every_part_rightly() {
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let mut config = tiny(4, Insertability::Lying { max_deg: 30.0 });
    config.estimator = perfect();
    let ep = run_episode(&object, config, &baseline(None), 11, false, |_, _| {}).expect("runs");
    assert!(ep.inserts >= 1, "{:?}", kinds(&ep));
    assert_eq!(ep.incorrect, 0, "{ep:#?}");
    assert_eq!(ep.correct + ep.failures + ep.aligns + ep.flips, ep.grasps);
}

#[test]
fn a_certain_part_that_is_not_insertable_is_aligned_and_then_is() {
    let object = SynthObject::load("builtin:object-2", 2).expect("built in");
    let mut config = tiny(4, Insertability::Upright { max_deg: 20.0 });
    config.estimator = perfect();
    let (mut aligns, mut made_insertable) = (0, 0);
    // Bins where the aligned part's approach stays free (seeds re-picked when the built-in
    // parts took their exact axis: a 0.15 mm move of the frame changes which grasps get
    // through; in bin 1 the aligned part's approach is then blocked and the cell flips another).
    for seed in [3, 4, 6] {
        let ep = run_episode(
            &object,
            config,
            &baseline(Some(15.0)),
            seed,
            false,
            |_, _| {},
        )
        .expect("runs");
        assert_eq!(
            ep.incorrect, 0,
            "a perfect estimator never inserts wrongly: {ep:#?}"
        );
        aligns += ep.aligns;
        made_insertable += ep.aligned_insertable;
        // An aligned part comes next and is inserted: the step after an alignment that made
        // the part insertable is an insertion.
        for w in ep.steps.windows(2) {
            if w[0].result
                == (StepResult::Aligned {
                    insertable_now: true,
                })
            {
                assert_eq!(w[1].action, ActionKind::Insert, "{:?}", kinds(&ep));
            }
        }
    }
    assert!(
        aligns >= 1 && made_insertable >= 1,
        "{aligns} aligns, {made_insertable} made insertable"
    );
}

#[test]
fn a_policy_that_is_never_certain_flips_until_its_budget() {
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let predictor = shipped_predictor("object-1");
    // object-1's pose rule is not certified: it decides nothing.
    assert!(!certified_rule(&predictor, "pose").decides());
    let scorer = paper(opde_scorer(&predictor, "pose"));
    let mut config = tiny(4, Insertability::Lying { max_deg: 30.0 });
    config.grasp_budget = 3;
    let ep = run_episode(&object, config, &scorer, 5, false, |_, _| {}).expect("runs");
    assert_eq!(ep.stop, Stop::Budget);
    assert_eq!(ep.grasps, 3);
    assert_eq!(ep.flips, 3, "{:?}", kinds(&ep));
    assert_eq!(ep.inserts + ep.correct + ep.incorrect, 0);
    assert!(ep.steps.iter().all(|s| s.certain_detections == 0));
}

/// The strategy sees only the observation and the beliefs: moving every part after the
/// observation was made leaves its choice as it was.
#[test]
fn scrambling_the_truth_after_the_drop_leaves_the_chosen_action_unchanged() {
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let config = tiny(5, Insertability::Lying { max_deg: 30.0 });
    let grid = CandidateGrid::default();
    let scorer = baseline(None).scorer;
    let mut cell = Cell::new(&object, config, grid, 8).expect("drops");
    let obs = cell.observe().expect("observes");
    assert!(!obs.detections.is_empty());
    let beliefs: Vec<_> = obs
        .detections
        .iter()
        .map(|d| scorer.believe(&obs.cloud, &d.cam_from_obj_init, &object.spec.frame(), 0))
        .collect::<Result<_, _>>()
        .expect("believes");
    // Both kinds, on the baseline's beliefs (everything certain) and on beliefs where only the
    // ends are known (so the distribution strategy re-places).
    let frame = object.spec.frame();
    let ends_only: Vec<_> = obs
        .detections
        .iter()
        .map(|d| {
            let mut b = opde_cell::Belief::uncertain("test".into(), &d.cam_from_obj_init, &frame);
            b.reflection_mass = [0.7, 0.3];
            b
        })
        .collect();
    let choose = |cell: &Cell| {
        [StrategyKind::Paper, StrategyKind::Distribution].map(|kind| {
            [&beliefs, &ends_only].map(|beliefs| {
                Strategy::new(kind, config.insertability, config.gripper, 99).choose(
                    &obs,
                    beliefs,
                    &cell.geometry(),
                    config.bin.inner_mm,
                )
            })
        })
    };
    let before = choose(&cell);
    let truth = cell.truth();
    let scrambled: Vec<_> = truth
        .iter()
        .rev()
        .map(|p| opde_geom::Pose::from_parts(p.translation, p.rotation.inverse()))
        .collect();
    cell.set_truth(&scrambled);
    assert_ne!(cell.truth(), truth);
    assert_eq!(choose(&cell), before);
    assert!(before.iter().flatten().all(|a| a.is_some()));
}

#[test]
fn the_same_seed_runs_the_same_episode() {
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let config = tiny(4, Insertability::Lying { max_deg: 30.0 });
    let run = |seed| {
        let mut ep =
            run_episode(&object, config, &baseline(None), seed, false, |_, _| {}).expect("runs");
        ep.seconds = 0.0;
        ep.steps.iter_mut().for_each(|s| s.seconds = 0.0);
        ep
    };
    let a = run(21);
    assert_eq!(a, run(21));
    assert_ne!(a.steps, run(22).steps);
}

/// Regression: a pile that still crept after a caught part was dropped back (once bin seed 6 of
/// the default object-1 cell, its first grasp: a part tilting 4° over 20 s simulated) aborted
/// the whole run with "the physics did not settle"; now the cell images it as it is and says
/// so. Since the built-in parts took their exact axis no seed of the first 140 creeps, so a
/// part dropped from 30 mm with one physics step per round stands in for the creeping pile.
#[test]
fn regression_a_creeping_pile_aborted_the_run() {
    use rand::SeedableRng;
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let bin = opde_synth::bin::BinConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
    let (mut pile, _, _) =
        opde_synth::physics::drop_until_settled(&[&object.physics], &[6], &bin, 0, &mut rng)
            .expect("a pile");
    let mut lifted = pile.pose(0);
    lifted.translation.vector.z += 30.0;
    pile.place(0, &lifted);
    let (steps, settled) = opde_cell::settle_pile(&mut pile, 1).expect("imaged as it is");
    assert!(!settled && steps == 2, "{steps} steps, settled {settled}");
    // With the cell's own budget the same pile comes to rest.
    let (_, settled) =
        opde_cell::settle_pile(&mut pile, opde_synth::physics::MAX_STEPS).expect("settles");
    assert!(settled);
}

/// Regression: the judge tested the approach at the part's *true* top while the strategy tested
/// it at the believed top, so a part believed 2 mm higher than it is looked free to the strategy
/// and was blocked for the judge (object-2, 30 pucks: 9.2 of 40 flips per bin failed). With the
/// sensor noise off the two tests see the same surfaces, so a grasp that looks free must get
/// through unless it misses — here with every belief 2.5 mm too high (an estimator's 2.5 σ).
#[test]
fn regression_the_judge_tested_the_approach_at_the_true_top() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let mut config = tiny(30, Insertability::Upright { max_deg: 20.0 });
    config.camera = opde_synth::camera::CameraConfig::zivid();
    config.bin = opde_synth::bin::BinConfig::default();
    config.noise = opde_synth::noise::NoiseConfig::none();
    let mut cell = Cell::new(&object, config, CandidateGrid::default(), 1).expect("drops");
    let obs = cell.observe().expect("observes");
    let geometry = cell.geometry();
    let world_from_cam = obs.cam_from_world.inverse();
    let mut free = 0;
    for (d, det) in obs.detections.iter().enumerate() {
        let believed =
            nalgebra::Translation3::new(0.0, 0.0, 2.5) * world_from_cam * det.cam_from_obj_init;
        if !geometry.approach_free(&believed, &obs.view(), &config.gripper) {
            continue;
        }
        free += 1;
        let action = opde_cell::Action {
            kind: ActionKind::Flip,
            detection: d,
            world_from_obj_believed: believed,
            heading: geometry
                .approach(&believed, &obs.view(), &config.gripper)
                .heading,
            release: None,
            confidence: 0.0,
            then: None,
        };
        assert_ne!(cell.grasp_fails(&action), Some("occluded"), "detection {d}");
    }
    assert!(free >= 5, "{free} free-looking detections");
}

/// Issue 32: a part lying on its side whose reflection is certain (its pose is not) is the
/// distribution strategy's choice over parts that know nothing, and is stood up the right way:
/// its decided face up, on the open floor, insertable.
#[test]
fn a_part_lying_on_its_side_with_a_certain_reflection_is_stood_up_the_right_way() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let mut config = tiny(6, Insertability::Upright { max_deg: 20.0 });
    config.estimator = perfect();
    let frame = object.spec.frame();
    let mut tried = 0;
    for seed in 1..20 {
        let mut cell = Cell::new(&object, config, CandidateGrid::default(), seed).expect("drops");
        let obs = cell.observe().expect("observes");
        let world_from_cam = obs.cam_from_world.inverse();
        let geometry = cell.geometry();
        // Nothing known about any part but one lying down whose approach is free: its end.
        let lying = obs.detections.iter().position(|d| {
            let world_from_obj = world_from_cam * d.cam_from_obj_init;
            opde_cell::axis_world(&world_from_obj, &frame).z.abs() < 0.3
                && geometry.approach_free(&world_from_obj, &obs.view(), &config.gripper)
        });
        let Some(lying) = lying else { continue };
        tried += 1;
        let beliefs: Vec<_> = obs
            .detections
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let mut b =
                    opde_cell::Belief::uncertain("test".into(), &d.cam_from_obj_init, &frame);
                if i == lying {
                    b.reflection_mass = [1.0, 0.0];
                    b.reflection_certain = Some(0);
                }
                b
            })
            .collect();
        let mut strategy = Strategy::new(
            StrategyKind::Distribution,
            config.insertability,
            config.gripper,
            seed,
        );
        let action = strategy
            .choose(&obs, &beliefs, &geometry, config.bin.inner_mm)
            .expect("an action");
        assert_eq!(action.kind, ActionKind::AlignReflection, "seed {seed}");
        assert_eq!(action.detection, lying);
        assert!(action.then.is_none(), "a quarter turn is one placement");
        let done = cell
            .execute(&action, &obs, &beliefs[lying])
            .expect("executes");
        assert_eq!(
            done.result,
            StepResult::Aligned {
                insertable_now: true
            },
            "seed {seed}: the part stands with its decided face up"
        );
        if tried == 3 {
            return;
        }
    }
    panic!("only {tried} bins had a free lying part");
}

/// Issue 32: the distribution strategy with a rule that never decides (object-1's pose rule is
/// not certified) still ends within its budget, having inserted nothing.
#[test]
fn a_never_certain_policy_ends_within_its_budget_under_the_distribution_strategy() {
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let predictor = shipped_predictor("object-1");
    let contender = distribution(opde_scorer(&predictor, "pose"));
    let mut config = tiny(4, Insertability::Lying { max_deg: 30.0 });
    config.grasp_budget = 4;
    let ep = run_episode(&object, config, &contender, 5, false, |_, _| {}).expect("runs");
    assert_eq!(ep.stop, Stop::Budget);
    assert_eq!(ep.grasps, 4);
    assert_eq!(
        ep.inserts + ep.correct + ep.incorrect,
        0,
        "{:?}",
        kinds(&ep)
    );
}

/// Issue 32: the distribution strategy on the shipped object-2 model runs the same episode for
/// the same seed (its placements, follow-ups and spots included).
#[test]
fn the_distribution_strategy_runs_the_same_episode_for_the_same_seed() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let predictor = shipped_predictor("object-2");
    let contender = distribution(opde_scorer(&predictor, "pose"));
    let mut config = tiny(6, Insertability::Upright { max_deg: 20.0 });
    config.grasp_budget = 5;
    let run = || {
        let mut ep = run_episode(&object, config, &contender, 4, false, |_, _| {}).expect("runs");
        ep.seconds = 0.0;
        ep.steps.iter_mut().for_each(|s| s.seconds = 0.0);
        ep
    };
    let a = run();
    assert_eq!(a, run());
    assert_eq!(a.grasps, a.steps.len());
}

/// The first action of the strategies `make` builds with a recheck setting of 0 and `on`: both
/// opde strategies insert with 0 and the paper's with `on`, the distribution strategy with `on`
/// rechecks. Returns that strategy and its recheck.
fn rechecked_first(
    obs: &opde_cell::Observation,
    beliefs: &[opde_cell::Belief],
    cell: &Cell,
    bin: [f32; 3],
    on: f32,
    make: impl Fn(StrategyKind, f32) -> Strategy,
) -> (Strategy, opde_cell::Action) {
    let first = |s: &mut Strategy| {
        s.choose(obs, beliefs, &cell.geometry(), bin)
            .expect("an action")
    };
    assert_eq!(
        first(&mut make(StrategyKind::Distribution, 0.0)).kind,
        ActionKind::Insert
    );
    assert_eq!(
        first(&mut make(StrategyKind::Paper, on)).kind,
        ActionKind::Insert
    );
    let mut s = make(StrategyKind::Distribution, on);
    let recheck = first(&mut s);
    assert_eq!(recheck.kind, ActionKind::Recheck);
    (s, recheck)
}

/// Carries out `recheck` (the part stands insertable where it was set down), tells the strategy,
/// and returns where the part was let go (its grasp point, world).
fn carry_out(
    cell: &mut Cell,
    s: &mut Strategy,
    recheck: &opde_cell::Action,
    obs: &opde_cell::Observation,
    beliefs: &[opde_cell::Belief],
) -> nalgebra::Point3<f32> {
    let done = cell
        .execute(recheck, obs, &beliefs[recheck.detection])
        .expect("executes");
    assert_eq!(
        done.result,
        StepResult::Aligned {
            insertable_now: true
        }
    );
    s.grasp_done(recheck, &cell.geometry(), true);
    cell.geometry()
        .grasp_point(&recheck.release.expect("a release"))
}

/// The baseline scorer's beliefs (every part certain for the pose task: the estimator is right)
/// in every detection of `obs`, at `confidence` when given.
fn believe_all(
    obs: &opde_cell::Observation,
    object: &SynthObject,
    confidence: Option<f32>,
) -> Vec<opde_cell::Belief> {
    let scorer = baseline(Some(15.0)).scorer;
    let frame = object.spec.frame();
    obs.detections
        .iter()
        .map(|d| {
            let mut b = scorer
                .believe(&obs.cloud, &d.cam_from_obj_init, &frame, 0)
                .expect("believes");
            if let Some(c) = confidence {
                b.confidence = c;
            }
            b
        })
        .collect()
}

/// Three object-2 pucks standing apart on the floor of a small cell whose estimator is right, and
/// that cell's config: the recheck tests' bin.
fn three_standing(object: &SynthObject) -> (opde_cell::CellConfig, Cell<'_>) {
    let mut config = tiny(3, Insertability::Upright { max_deg: 20.0 });
    config.estimator = perfect();
    let mut cell = Cell::new(object, config, CandidateGrid::default(), 4).expect("drops");
    let geometry = cell.geometry();
    let poses = [
        standing(&geometry, -35.0, -20.0),
        standing(&geometry, 35.0, -20.0),
        standing(&geometry, 0.0, 20.0),
    ];
    cell.set_truth(&poses);
    (config, cell)
}

/// An upright pose of `geometry`'s part resting on the floor with its grasp point over (x, y).
fn standing(geometry: &opde_cell::GraspGeometry, x: f32, y: f32) -> opde_geom::Pose {
    let turn = nalgebra::UnitQuaternion::rotation_between(
        &geometry.frame.axis_obj(),
        &nalgebra::Vector3::z(),
    )
    .expect("not opposite");
    let turned = opde_geom::Pose::from_parts(nalgebra::Translation3::identity(), turn);
    let c = geometry.grasp_point(&turned);
    let low = geometry.z_range(&turned).1;
    nalgebra::Translation3::new(x - c.x, y - c.y, 0.05 - low) * turned
}

/// Session 25: the approach needed a whole disk of finger room about the part, so a part
/// standing by the wall (whose top is higher than the part's) was never grasped, though a
/// two-finger gripper closing along the wall reaches it.
#[test]
fn regression_a_certain_part_standing_by_the_wall_was_never_grasped() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let mut config = tiny(3, Insertability::Upright { max_deg: 20.0 });
    config.estimator = perfect();
    let mut cell = Cell::new(&object, config, CandidateGrid::default(), 4).expect("drops");
    let geometry = cell.geometry();
    // By the +y wall (the part's rim 1.5 mm from it), and two more in the open.
    let by_wall_y = config.bin.inner_mm[1] / 2.0 - geometry.radius_mm - 1.5;
    let poses = [
        standing(&geometry, 0.0, by_wall_y),
        standing(&geometry, -35.0, -20.0),
        standing(&geometry, 35.0, -20.0),
    ];
    cell.set_truth(&poses);
    let obs = cell.observe().expect("observes");
    let world_from_cam = obs.cam_from_world.inverse();
    let geometry = cell.geometry();
    let frame = object.spec.frame();
    let by_wall = obs
        .detections
        .iter()
        .position(|d| (world_from_cam * d.cam_from_obj_init).translation.y > by_wall_y - 5.0)
        .expect("the part by the wall is seen");
    let believed = world_from_cam * obs.detections[by_wall].cam_from_obj_init;
    // The wall is in the way of fingers closing across it (the old disk's test)…
    let obstacles = geometry.obstacles(&believed, &obs.view(), &config.gripper);
    assert!(obstacles.at(std::f32::consts::FRAC_PI_2).count() >= config.gripper.blocking_px);
    // … not of fingers closing along it: the part, the only certain one, is inserted.
    let scorer = baseline(Some(15.0)).scorer;
    let beliefs: Vec<_> = obs
        .detections
        .iter()
        .enumerate()
        .map(|(i, d)| {
            if i == by_wall {
                scorer
                    .believe(&obs.cloud, &d.cam_from_obj_init, &frame, 0)
                    .expect("believes")
            } else {
                opde_cell::Belief::uncertain("test".into(), &d.cam_from_obj_init, &frame)
            }
        })
        .collect();
    let mut strategy = Strategy::new(
        StrategyKind::Distribution,
        config.insertability,
        config.gripper,
        4,
    );
    let action = strategy
        .choose(&obs, &beliefs, &geometry, config.bin.inner_mm)
        .expect("an action");
    assert_eq!(action.kind, ActionKind::Insert);
    assert_eq!(action.detection, by_wall);
    assert_eq!(cell.grasp_fails(&action), None, "the judge agrees");
}

/// Issue 32: a part certain for the task and insertable, but below the distribution strategy's
/// recheck level, is set down on the open floor first and inserted on the next view (where the
/// certified threshold alone decides); without the level, or under the paper's strategy, it is
/// inserted where it lies.
#[test]
fn a_certain_part_below_the_recheck_level_is_looked_at_again_before_it_is_inserted() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let (config, mut cell) = three_standing(&object);
    // Every part certain (the estimator is right), at 95 %.
    let believe = |obs: &opde_cell::Observation| believe_all(obs, &object, Some(0.95));
    let obs = cell.observe().expect("observes");
    let beliefs = believe(&obs);
    assert_eq!(beliefs.len(), 3, "every part is seen");
    let (mut s, recheck) = rechecked_first(
        &obs,
        &beliefs,
        &cell,
        config.bin.inner_mm,
        0.99,
        |kind, level| {
            Strategy::new(kind, config.insertability, config.gripper, 4).with_recheck_below(level)
        },
    );
    // Set down turned about the vertical by the wrist's range, so the next view differs.
    let release = recheck.release.expect("a release");
    let turned = release.rotation * recheck.world_from_obj_believed.rotation.inverse();
    assert!(
        (turned.angle().to_degrees() - opde_cell::RECHECK_TWIST_DEG).abs() < 1.0
            && turned.axis().is_some_and(|a| a.z.abs() > 0.99),
        "turned {:?}",
        turned.axis_angle()
    );
    let set_down = carry_out(&mut cell, &mut s, &recheck, &obs, &beliefs);
    // The next view: the part set down is inserted, the others (still at 95 %) are not.
    let obs = cell.observe().expect("observes");
    let beliefs = believe(&obs);
    let geometry = cell.geometry();
    let next = s
        .choose(&obs, &beliefs, &geometry, config.bin.inner_mm)
        .expect("an action");
    assert_eq!(next.kind, ActionKind::Insert);
    let at = geometry.grasp_point(&next.world_from_obj_believed);
    assert!(
        (at.xy() - set_down.xy()).norm() < 5.0,
        "inserted the part at {at:?}, set down at {set_down:?}"
    );
}

/// Bin 3216 of issue 32's bins: a part certain for the pose task but a third hidden by a
/// neighbour (the camera saw 64 % of it) was inserted where it lay, its revolution 11° off.
/// Under a least seen share the distribution strategy sets such a part down on the open floor
/// first and inserts it from the next view, which sees all of it; a part it set down and still
/// sees too little of is not set down again. Without the share, or under the paper's strategy,
/// it is inserted where it lies.
#[test]
fn regression_a_certain_part_a_neighbour_hid_a_third_of_was_inserted_where_it_lay() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let (config, mut cell) = three_standing(&object);
    let believe = |obs: &opde_cell::Observation| believe_all(obs, &object, None);
    // What a neighbour over a third of each part would leave of its detection.
    let hide = |obs: &mut opde_cell::Observation| {
        for d in &mut obs.detections {
            d.visible_px = d.visible_px * 64 / 100;
        }
    };
    let mut obs = cell.observe().expect("observes");
    let beliefs = believe(&obs);
    assert_eq!(beliefs.len(), 3, "every part is seen");
    for (i, b) in beliefs.iter().enumerate() {
        let seen = obs.seen_share(i, &object.mesh, &b.cam_from_obj);
        assert!(seen > 0.97, "part {i} in the open is seen {seen}");
    }
    hide(&mut obs);
    let seen = obs.seen_share(0, &object.mesh, &beliefs[0].cam_from_obj);
    assert!((seen - 0.64).abs() < 0.03, "seen {seen}");
    let (mut s, recheck) = rechecked_first(
        &obs,
        &beliefs,
        &cell,
        config.bin.inner_mm,
        0.8,
        |kind, share| {
            Strategy::new(kind, config.insertability, config.gripper, 4).with_min_seen(share)
        },
    );
    let set_down = carry_out(&mut cell, &mut s, &recheck, &obs, &beliefs);
    // The next view sees all of it: it is the one inserted (the others are still hidden).
    let mut obs = cell.observe().expect("observes");
    let beliefs = believe(&obs);
    let near_set_down = |a: &opde_cell::Action| {
        (cell.geometry().grasp_point(&a.world_from_obj_believed).xy() - set_down.xy()).norm() < 5.0
    };
    let open: Vec<usize> = obs.detections.iter().map(|d| d.visible_px).collect();
    hide(&mut obs);
    let set_down_at = beliefs
        .iter()
        .position(|b| {
            let at = cell
                .geometry()
                .grasp_point(&(obs.cam_from_world.inverse() * b.cam_from_obj));
            (at.xy() - set_down.xy()).norm() < 5.0
        })
        .expect("the part set down is detected");
    obs.detections[set_down_at].visible_px = open[set_down_at];
    let next = s
        .choose(&obs, &beliefs, &cell.geometry(), config.bin.inner_mm)
        .expect("an action");
    assert_eq!(next.kind, ActionKind::Insert);
    assert!(near_set_down(&next), "inserted another part: {next:?}");
    // Were it still hidden there, it would not be set down again.
    obs.detections[set_down_at].visible_px = open[set_down_at] * 64 / 100;
    let next = s
        .choose(&obs, &beliefs, &cell.geometry(), config.bin.inner_mm)
        .expect("an action");
    assert!(
        !near_set_down(&next),
        "the part set down was grasped again: {next:?}"
    );
}
