//! The fingers' approach against hand-made surfaces: a wall beside a part, a neighbour on either
//! side, something on top; the fewest parts to move; and the test's invariance under turning the
//! scene about the grasp point.

use nalgebra::{Point3, Rotation2, Vector2};
use opde_cell::{Gripper, HEADINGS, Obstacles};
use proptest::prelude::*;

/// The part: Ø20 (radius 10), its top at 14 mm, grasped at the origin.
const RADIUS: f32 = 10.0;
const TOP: f32 = 14.0;

/// A square patch of surface points (every 0.5 mm) at height `z`, `[x0, x1] × [y0, y1]`.
fn patch(x: [f32; 2], y: [f32; 2], z: f32) -> Vec<Point3<f32>> {
    let steps = |a: f32, b: f32| ((b - a) / 0.5) as usize + 1;
    let mut out = Vec::new();
    for i in 0..steps(x[0], x[1]) {
        for j in 0..steps(y[0], y[1]) {
            out.push(Point3::new(x[0] + 0.5 * i as f32, y[0] + 0.5 * j as f32, z));
        }
    }
    out
}

fn obstacles(points: Vec<Point3<f32>>) -> Obstacles {
    Obstacles::new(
        Point3::new(0.0, 0.0, 7.0),
        TOP,
        points,
        RADIUS,
        &Gripper::default(),
    )
}

/// The heading's direction, folded to [0°, 180°).
fn degrees(heading: f32) -> f32 {
    heading.to_degrees().rem_euclid(180.0)
}

#[test]
fn beside_a_wall_the_fingers_close_along_it() {
    // A wall's top 2 mm beyond the part's rim on +y, 80 mm high, running along x.
    let wall = patch([-40.0, 40.0], [12.0, 16.0], 80.0);
    let gripper = Gripper::default();
    let o = obstacles(wall);
    let best = o.best();
    assert!(best.is_free(&gripper), "{best:?}");
    assert_eq!(o.at(0.0).count(), 0, "along the wall");
    // Across the wall a finger lands on it; the freest heading is not across.
    assert!(o.at(std::f32::consts::FRAC_PI_2).count() >= gripper.blocking_px);
    assert!((degrees(best.heading) - 90.0).abs() > 30.0, "{best:?}");
}

#[test]
fn neighbours_on_both_sides_leave_the_line_between_them_free_and_block_every_other() {
    // Two lying neighbours (tops at 20 mm) touching the part on ±x: the fingers close along y.
    let mut points = patch([11.0, 31.0], [-7.0, 7.0], 20.0);
    points.extend(patch([-31.0, -11.0], [-7.0, 7.0], 20.0));
    let gripper = Gripper::default();
    let o = obstacles(points);
    let best = o.best();
    assert!(best.is_free(&gripper), "{best:?}");
    assert_eq!(o.at(std::f32::consts::FRAC_PI_2).count(), 0, "between them");
    assert!(o.at(0.0).count() >= gripper.blocking_px, "onto them");
    assert!(
        degrees(best.heading) > 30.0 && degrees(best.heading) < 150.0,
        "{best:?}"
    );
}

#[test]
fn something_on_top_of_the_part_blocks_every_heading() {
    let o = obstacles(patch([-3.0, 3.0], [-3.0, 3.0], 25.0));
    assert!(!o.best().is_free(&Gripper::default()));
    assert_eq!(o.blockers(&Gripper::default(), |_| None), None);
}

#[test]
fn a_surface_no_higher_than_the_clearance_above_the_top_is_not_in_the_way() {
    let gripper = Gripper::default();
    let o = obstacles(patch(
        [-16.0, 16.0],
        [-16.0, 16.0],
        TOP + gripper.clearance_mm,
    ));
    assert_eq!(o.best().in_the_way, 0);
}

#[test]
fn the_fewest_parts_to_move_free_one_heading() {
    // Three neighbours: on +x, on −x and on +y. Fingers closing along x land on both x
    // neighbours, along y on the +y one only: moving that one part frees the approach.
    let mut points = patch([11.0, 31.0], [-7.0, 7.0], 20.0);
    points.extend(patch([-31.0, -11.0], [-7.0, 7.0], 20.0));
    points.extend(patch([-7.0, 7.0], [11.0, 31.0], 20.0));
    let owner = |p: &Point3<f32>| {
        Some(if p.x > 10.5 {
            0
        } else if p.x < -10.5 {
            1
        } else {
            2
        })
    };
    let o = obstacles(points);
    let gripper = Gripper::default();
    assert!(!o.best().is_free(&gripper));
    let parts = o.blockers(&gripper, owner).expect("movable");
    assert_eq!(parts.into_iter().collect::<Vec<_>>(), vec![2]);
    // Points nobody owns (a wall) on the +y side: then both x neighbours must go.
    let wall_owner = |p: &Point3<f32>| owner(p).filter(|&i| i != 2);
    let parts = o.blockers(&gripper, wall_owner).expect("movable");
    assert_eq!(parts.into_iter().collect::<Vec<_>>(), vec![0, 1]);
}

proptest! {
    /// Turning the surfaces about the grasp point by a multiple of the heading step turns the
    /// freest heading with them and keeps what is in the way.
    #[test]
    fn turning_the_scene_by_a_heading_step_keeps_the_approach(
        blobs in proptest::collection::vec((-25.0f32..25.0, -25.0f32..25.0, 15.0f32..40.0), 0..6),
        steps in 0usize..HEADINGS,
    ) {
        let points: Vec<Point3<f32>> = blobs
            .iter()
            .flat_map(|&(x, y, z)| patch([x, x + 4.0], [y, y + 4.0], z))
            .collect();
        let turn = Rotation2::new(steps as f32 * std::f32::consts::PI / HEADINGS as f32);
        let turned: Vec<Point3<f32>> = points
            .iter()
            .map(|p| {
                let q = turn * Vector2::new(p.x, p.y);
                Point3::new(q.x, q.y, p.z)
            })
            .collect();
        let counts = |o: &Obstacles| -> Vec<usize> {
            (0..HEADINGS)
                .map(|k| o.at(k as f32 * std::f32::consts::PI / HEADINGS as f32).count())
                .collect()
        };
        let (a, b) = (obstacles(points), obstacles(turned));
        let (ca, cb) = (counts(&a), counts(&b));
        for k in 0..HEADINGS {
            prop_assert_eq!(ca[k], cb[(k + steps) % HEADINGS], "heading {}", k);
        }
        prop_assert_eq!(a.best().in_the_way, b.best().in_the_way);
    }
}
