//! The fingers' way down to a part: a top-down parallel gripper whose ±90° wrist turns its
//! closing line to any heading (a line through the grasp point repeats every 180°).
//!
//! A surface point is *in the way* of an approach along a heading when it is higher than the
//! part's believed top plus the clearance and lies on top of the part (within its radius about
//! the grasp point) or under a finger: within the finger room beyond the radius along the
//! closing line and within half the finger width across it. The approach along a heading is
//! free when fewer than `blocking_px` points are in the way. The strategy picks the heading
//! with the fewest (the first of equals) in the observed depth; the cell judges the grasp at
//! that same heading on the noise-free render.

use std::collections::BTreeSet;

use nalgebra::Point3;
use opde_geom::Pose;

use crate::gripper::{DepthView, GraspGeometry, Gripper};

/// Headings the closing line is tried at, evenly over 180° (every 15°).
pub const HEADINGS: usize = 12;

/// The approach the gripper takes to a part: its closing line's heading and what lies in its
/// way there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// The closing line's heading (world, radians about z from +x; in [0, π)).
    pub heading: f32,
    /// Surface points in the way at that heading.
    pub in_the_way: usize,
}

impl Approach {
    pub fn is_free(&self, gripper: &Gripper) -> bool {
        self.in_the_way < gripper.blocking_px
    }
}

/// The surface points that could be in the way of an approach to a part: higher than its
/// believed top plus the clearance, within the fingers' reach at any heading. Found once, then
/// tested per heading.
pub struct Obstacles {
    /// Horizontal offsets (mm, world) of the points from the grasp point, with the points.
    near: Vec<([f32; 2], Point3<f32>)>,
    radius_mm: f32,
    finger_mm: f32,
    half_width_mm: f32,
}

impl Obstacles {
    /// Of `points` (world), those that could be in the way of the fingers to a part of radius
    /// `radius_mm` grasped at `grasp_point` whose top is at height `top`.
    pub fn new(
        grasp_point: Point3<f32>,
        top: f32,
        points: impl IntoIterator<Item = Point3<f32>>,
        radius_mm: f32,
        gripper: &Gripper,
    ) -> Self {
        let reach = Self::reach_mm(radius_mm, gripper);
        let c = grasp_point;
        let near = points
            .into_iter()
            .filter(|p| p.z > top + gripper.clearance_mm)
            .map(|p| ([p.x - c.x, p.y - c.y], p))
            .filter(|(d, _)| d[0].hypot(d[1]) <= reach)
            .collect();
        Obstacles {
            near,
            radius_mm,
            finger_mm: gripper.finger_mm,
            half_width_mm: gripper.finger_width_mm / 2.0,
        }
    }

    /// How far from the grasp point (horizontally) a finger reaches at any heading, mm.
    fn reach_mm(radius_mm: f32, gripper: &Gripper) -> f32 {
        (radius_mm + gripper.finger_mm).hypot(gripper.finger_width_mm / 2.0)
    }

    /// Whether the point at horizontal offset `d` is in the way of the closing line at `heading`.
    fn in_the_way(&self, d: [f32; 2], heading: f32) -> bool {
        let (s, c) = heading.sin_cos();
        let along = (d[0] * c + d[1] * s).abs();
        let across = (-d[0] * s + d[1] * c).abs();
        d[0].hypot(d[1]) <= self.radius_mm
            || (along <= self.radius_mm + self.finger_mm && across <= self.half_width_mm)
    }

    /// The points in the way at `heading`.
    pub fn at(&self, heading: f32) -> impl Iterator<Item = &Point3<f32>> {
        self.near
            .iter()
            .filter(move |(d, _)| self.in_the_way(*d, heading))
            .map(|(_, p)| p)
    }

    /// The approach at the heading with the fewest points in the way.
    pub fn best(&self) -> Approach {
        headings()
            .map(|heading| Approach {
                heading,
                in_the_way: self.at(heading).count(),
            })
            .min_by_key(|a| a.in_the_way)
            .expect("at least one heading")
    }

    /// The fewest detected parts whose removal frees the approach at some heading, by `owner`
    /// (the part a point belongs to, `None` when it is no detected part's: a wall, a hidden
    /// part). `None` when no heading can be freed by moving parts; empty when one is free.
    pub fn blockers(
        &self,
        gripper: &Gripper,
        owner: impl Fn(&Point3<f32>) -> Option<usize>,
    ) -> Option<BTreeSet<usize>> {
        // Each point's owner once, not once per heading.
        let owners: Vec<Option<usize>> = self.near.iter().map(|(_, p)| owner(p)).collect();
        headings()
            .filter_map(|heading| {
                let mut parts = BTreeSet::new();
                let mut unowned = 0;
                let in_the_way = self.near.iter().zip(&owners);
                for (_, o) in in_the_way.filter(|((d, _), _)| self.in_the_way(*d, heading)) {
                    match o {
                        Some(i) => {
                            parts.insert(*i);
                        }
                        None => unowned += 1,
                    }
                }
                (unowned < gripper.blocking_px).then_some(parts)
            })
            .min_by_key(|parts| parts.len())
    }
}

/// The headings tried, in [0, π).
fn headings() -> impl Iterator<Item = f32> {
    (0..HEADINGS).map(|k| k as f32 * std::f32::consts::PI / HEADINGS as f32)
}

impl GraspGeometry<'_> {
    /// The surface points in `view` that could be in the way of the fingers to a part believed
    /// at `world_from_obj`.
    pub fn obstacles(
        &self,
        world_from_obj: &Pose,
        view: &DepthView,
        gripper: &Gripper,
    ) -> Obstacles {
        let c = self.grasp_point(world_from_obj);
        let reach = Obstacles::reach_mm(self.radius_mm, gripper);
        Obstacles::new(
            c,
            self.z_range(world_from_obj).0,
            view.points_within(&c, reach),
            self.radius_mm,
            gripper,
        )
    }

    /// The approach to a part believed at `world_from_obj` in `view`, at its freest heading.
    pub fn approach(&self, world_from_obj: &Pose, view: &DepthView, gripper: &Gripper) -> Approach {
        self.obstacles(world_from_obj, view, gripper).best()
    }

    /// Whether the approach to a part believed at `world_from_obj` is free in `view` at some
    /// heading.
    pub fn approach_free(
        &self,
        world_from_obj: &Pose,
        view: &DepthView,
        gripper: &Gripper,
    ) -> bool {
        self.approach(world_from_obj, view, gripper)
            .is_free(gripper)
    }

    /// Whether the approach along `heading` is free in `view` (the judge, at the heading the
    /// strategy chose).
    pub fn approach_free_along(
        &self,
        world_from_obj: &Pose,
        heading: f32,
        view: &DepthView,
        gripper: &Gripper,
    ) -> bool {
        let in_the_way = self
            .obstacles(world_from_obj, view, gripper)
            .at(heading)
            .count();
        Approach {
            heading,
            in_the_way,
        }
        .is_free(gripper)
    }
}
