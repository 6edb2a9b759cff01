//! Physics truth: settled parts are inside the bin, do not intersect it, and are at rest.

use opde_synth::bin::BinConfig;
use opde_synth::object::SynthObject;
use opde_synth::physics::{REST_MOVE_MM, REST_TILT_DEG, bin_colliders, drop_parts, to_rapier};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::query::contact;

#[test]
fn settled_parts_are_inside_the_bin_clear_of_it_and_at_rest() {
    let bin = BinConfig::default();
    for (name, seed) in [("builtin:object-1", 1u64), ("builtin:object-2", 2)] {
        let object = SynthObject::load(name, 1).expect("built in");
        let parts = [&object.physics];
        let settled = drop_parts(&parts, &[25], &bin, 0, &mut ChaCha8Rng::seed_from_u64(seed))
            .expect("settles");
        assert!(
            settled.poses.len() >= 22,
            "{name}: only {} of 25 parts stayed in the bin",
            settled.poses.len()
        );
        let walls = bin_colliders(&bin, 0.0);
        for pose in &settled.poses {
            let m = object.mesh.transformed(pose);
            let b = m.bounds().expect("vertices");
            let [w, d, _] = bin.inner_mm;
            // Inside: within the walls (0.5 mm contact tolerance) and above the floor.
            assert!(
                b.min.x > -w / 2.0 - 0.5 && b.max.x < w / 2.0 + 0.5,
                "{name}: x {:?}..{:?}",
                b.min.x,
                b.max.x
            );
            assert!(
                b.min.y > -d / 2.0 - 0.5 && b.max.y < d / 2.0 + 0.5,
                "{name}: y {:?}..{:?}",
                b.min.y,
                b.max.y
            );
            assert!(b.min.z > -0.5, "{name}: below the floor: {}", b.min.z);
            // The collider does not penetrate floor or walls by more than 0.5 mm.
            for (wall_pose, wall) in &walls {
                if let Ok(Some(c)) = contact(
                    &to_rapier(pose),
                    object.physics.shape().as_ref(),
                    wall_pose,
                    wall.as_ref(),
                    0.0,
                ) {
                    assert!(
                        c.dist > -0.0005,
                        "{name}: penetrates the bin by {} mm",
                        -c.dist * 1000.0
                    );
                }
            }
        }
        // At rest: the pile, asleep, ran on for 0.5 s without sleeping and nothing moved
        // more than 1 mm or tilted more than 3° (rapier's resting contacts creep a little).
        let (moved, tilt) = settled.rest_check;
        assert!(
            moved < REST_MOVE_MM && tilt < REST_TILT_DEG,
            "{name}: {moved} mm / {tilt}°"
        );
    }
}

#[test]
fn the_same_seed_settles_the_same_way() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let bin = BinConfig::default();
    let run = |seed| {
        drop_parts(
            &[&object.physics],
            &[10],
            &bin,
            0,
            &mut ChaCha8Rng::seed_from_u64(seed),
        )
        .expect("settles")
        .poses
    };
    assert_eq!(run(4), run(4));
    assert_ne!(run(4), run(5));
}

/// Golden: a seeded drop's settled poses (the physics stream every dataset is made from). Taken
/// before `Pile` took over the drop loop, so the refactor is pinned to change nothing.
#[test]
fn drop_golden() {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let settled = drop_parts(
        &[&object.physics],
        &[6],
        &BinConfig::default(),
        0,
        &mut ChaCha8Rng::seed_from_u64(7),
    )
    .expect("settles");
    let t: Vec<[f32; 3]> = settled
        .poses
        .iter()
        .map(|p| p.translation.vector.into())
        .collect();
    assert_eq!(settled.poses.len(), GOLDEN_DROP.len());
    for (got, want) in t.iter().zip(GOLDEN_DROP) {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-3, "{got:?} vs {want:?}");
        }
    }
    assert_eq!(settled.steps, GOLDEN_DROP_STEPS);
}

const GOLDEN_DROP: [[f32; 3]; 6] = [
    [-84.88159, -56.67704, 9.921041],
    [-68.9996, -50.040356, 9.941501],
    [29.34245, -54.92022, 9.956268],
    [44.909832, -54.31077, 9.958435],
    [76.263756, -65.46216, 9.962018],
    [-78.86329, -13.214422, -0.04979735],
];
const GOLDEN_DROP_STEPS: usize = 420;
