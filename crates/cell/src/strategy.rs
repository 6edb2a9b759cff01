//! The cell's re-orientation strategies, one grasp per step, from the observation and the
//! beliefs only (never the truth).
//!
//! - [`StrategyKind::Paper`], the paper's activity diagram: insert the most certain insertable
//!   part; else align the most certain part that is not insertable; else flip the most visible
//!   part.
//! - [`StrategyKind::Distribution`] uses what the distribution knows beyond act / re-orient:
//!   after the inserts, it re-places the part that brings the most insertions per grasp — a part
//!   certain for the task aligned, a part whose reflection is certain stood with its decided face
//!   up ("align on reflection"), else a part stood on its likelier end ("place", with the half
//!   turn a wrong end costs in its expected grasps), counting a certain part the move unblocks —
//!   and flips only when no part can be re-placed. A certain part the camera sees too little
//!   of ([`Strategy::with_min_seen`]: a neighbour over part of it), or below a recheck level
//!   ([`Strategy::with_recheck_below`], off by default), is first set down on the open floor,
//!   turned about the vertical, and inserted from a later view.
//!
//! Both re-place as a top-down gripper can: a release tilt of at most 90° (a half turn is two
//! placements, each a grasp: the first lays the part on its side and the strategy follows it up
//! on the next view) and a wrist of ±90°. Only parts whose approach is free in the observed
//! depth are grasped (a flip falls back to the most visible part at all), and a grasp point that
//! failed is not tried again until the bin changes.

use std::collections::BTreeMap;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use opde_geom::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::approach::Approach;
use crate::gripper::{GraspGeometry, Gripper, Insertability, Release, axis_world};
use crate::observation::Observation;
use crate::scorer::Belief;
use crate::spot::HeightMap;

/// Height a flipped part is dropped from above the surface under it, mm.
const FLIP_DROP_MM: f32 = 10.0;
/// Height a placed part is let go from above the surface under it, mm.
pub const PLACE_DROP_MM: f32 = 5.0;
/// The largest tilt one release can give a part (the gripper turns it in the hand), degrees.
pub const MAX_RELEASE_TILT_DEG: f32 = 90.0;
/// A blocking surface point within the part's bounding sphere (plus this, mm, for the pose's
/// noise) of a part's grasp point is that part's.
const BLOCKER_MARGIN_MM: f32 = 1.0;
/// Room around a set-down part's footprint for the placement error, mm.
const SPOT_MARGIN_MM: f32 = 2.0;
/// A grasp point this close to one that failed is not tried again, mm …
const FAILED_RADIUS_MM: f32 = 5.0;
/// … until a grasp or a release within this many footprints of it has changed the bin there.
const CHANGED_FOOTPRINTS: f32 = 2.0;
/// A part set down to be looked at again is turned about the vertical by the wrist's whole
/// range as it goes down, degrees: the next view sees its cue facing another way, so that a
/// misreading tied to how the part faced the camera is not simply repeated.
pub const RECHECK_TWIST_DEG: f32 = 90.0;
/// A half turn's second placement takes the detection within this of where the first left the
/// part (mm, horizontally; a part laid on its side may roll) …
const FOLLOW_UP_MM: f32 = 15.0;
/// … whose axis is within this of the axis the first placement gave it (degrees, either end).
const FOLLOW_UP_DEG: f32 = 35.0;

/// Which strategy decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StrategyKind {
    Paper,
    Distribution,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionKind {
    Insert,
    /// A part certain for the task re-placed insertable.
    Align,
    /// A part whose reflection is certain stood with its decided face up.
    AlignReflection,
    /// A part with nothing certain stood on its likelier end.
    Place,
    /// A random re-placement.
    Flip,
    /// A part certain and insertable, but below the strategy's recheck level or seen too
    /// little, set down on the open floor to be looked at again before it is inserted.
    Recheck,
}

impl ActionKind {
    pub fn name(&self) -> &'static str {
        match self {
            ActionKind::Insert => "insert",
            ActionKind::Align => "align",
            ActionKind::AlignReflection => "align on reflection",
            ActionKind::Place => "place",
            ActionKind::Flip => "flip",
            ActionKind::Recheck => "recheck",
        }
    }
}

/// The second placement of a half turn: where the first leaves the part and what it believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowUp {
    pub kind: ActionKind,
    /// The grasp point (world) at release.
    pub at: Point3<f32>,
    /// The believed symmetry axis (world) at release.
    pub axis: Vector3<f32>,
    /// The confidence the first placement acted on.
    pub confidence: f32,
}

/// One grasp: which detection, the pose it is believed to have, and for a re-orientation where
/// the gripper lets go of it (world frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Action {
    pub kind: ActionKind,
    pub detection: usize,
    pub world_from_obj_believed: Pose,
    /// The heading the fingers close along (world, radians about z).
    pub heading: f32,
    pub release: Option<Pose>,
    /// The belief's confidence (1 for the baseline); for a re-placement, the probability it
    /// acted on.
    pub confidence: f32,
    /// For the first placement of a half turn: the second one, on the next view.
    pub then: Option<FollowUp>,
}

pub struct Strategy {
    pub kind: StrategyKind,
    pub insertability: Insertability,
    pub gripper: Gripper,
    /// Grasp points (world) that failed, until the bin changes near them.
    failed: Vec<Point3<f32>>,
    /// The second placement the last grasp left to do.
    pending: Option<FollowUp>,
    /// Where the strategy set parts down on the open floor (every placement but a flip): the
    /// parts it has looked at there.
    set_down: Vec<SetDown>,
    /// The distribution strategy inserts a certain part whose confidence is below this only
    /// after a look at it on the open floor (see [`Self::with_recheck_below`]).
    recheck_below: f32,
    /// … and a certain part seen less than this share of itself likewise (see
    /// [`Self::with_min_seen`]).
    min_seen: f32,
    /// The strategy's own randomness: a flip's new orientation.
    rng: ChaCha8Rng,
}

/// A part the strategy set down on the open floor.
struct SetDown {
    /// Its grasp point at release (world).
    at: Point3<f32>,
    /// Whether it was believed insertable before (moved as it was): such a part, when not
    /// certain, is not moved twice.
    as_is: bool,
}

/// A detection the strategy may grasp.
struct Candidate {
    i: usize,
    world_from_obj: Pose,
    approach: Approach,
    free: bool,
}

impl Strategy {
    pub fn new(
        kind: StrategyKind,
        insertability: Insertability,
        gripper: Gripper,
        seed: u64,
    ) -> Self {
        Self {
            kind,
            insertability,
            gripper,
            failed: Vec::new(),
            pending: None,
            set_down: Vec::new(),
            recheck_below: 0.0,
            min_seen: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The distribution strategy's recheck level: a part certain for the task and insertable
    /// whose confidence (the rule's mass) is below `level` is not inserted from where it lies
    /// but set down on the open floor ([`ActionKind::Recheck`]); a part the strategy set down
    /// there (any placement but a flip) is inserted on the rule's certified threshold alone.
    /// 0 (the default): every certain part is inserted where it lies. The paper's strategy
    /// ignores it.
    pub fn with_recheck_below(mut self, level: f32) -> Self {
        self.recheck_below = level;
        self
    }

    /// The distribution strategy's least seen share: a part certain for the task and
    /// insertable of which the camera sees less than `share` ([`Observation::seen_share`]: a
    /// neighbour over part of it) is not inserted from where it lies but set down on the open
    /// floor ([`ActionKind::Recheck`]) and inserted from a later view that sees enough of it;
    /// a part the strategy set down and still sees too little of is not set down again.
    /// 0: every certain part is inserted however little is seen of it. The paper's
    /// strategy ignores it.
    pub fn with_min_seen(mut self, share: f32) -> Self {
        self.min_seen = share;
        self
    }

    /// Tells the strategy how its last grasp went: a failed grasp point is avoided until a
    /// successful grasp or a release near it has changed the bin there; a half turn's first
    /// placement that held leaves its second to do.
    pub fn grasp_done(&mut self, action: &Action, part: &GraspGeometry, succeeded: bool) {
        let at = part.grasp_point(&action.world_from_obj_believed);
        self.pending = action.then.filter(|_| succeeded);
        if !succeeded {
            self.failed.push(at);
            return;
        }
        let released = action.release.map(|r| part.grasp_point(&r));
        if action.kind != ActionKind::Flip
            && let Some(at) = released
        {
            let as_is = self
                .insertability
                .allows(&action.world_from_obj_believed, &part.frame);
            self.set_down.push(SetDown { at, as_is });
        }
        let near = CHANGED_FOOTPRINTS * part.footprint(&self.gripper);
        self.failed.retain(|f| {
            let far = |p: &Point3<f32>| (f.xy() - p.xy()).norm() > near;
            far(&at) && released.as_ref().is_none_or(far)
        });
    }

    /// The next grasp, or `None` when nothing is detected (or every detection's grasp failed).
    pub fn choose(
        &mut self,
        obs: &Observation,
        beliefs: &[Belief],
        part: &GraspGeometry,
        bin_inner_mm: [f32; 3],
    ) -> Option<Action> {
        let pending = self.pending.take();
        let view = obs.view();
        let world_from_cam = obs.cam_from_world.inverse();
        let candidates: Vec<Candidate> = beliefs
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let world_from_obj = world_from_cam * b.cam_from_obj;
                let approach = part.approach(&world_from_obj, &view, &self.gripper);
                Candidate {
                    i,
                    world_from_obj,
                    approach,
                    free: approach.is_free(&self.gripper),
                }
            })
            .filter(|c| {
                let g = part.grasp_point(&c.world_from_obj);
                self.failed
                    .iter()
                    .all(|f| (f - g).norm() > FAILED_RADIUS_MM)
            })
            .collect();
        let visible = |c: &Candidate| (obs.detections[c.i].visible_px, std::cmp::Reverse(c.i));
        // Most certain first; among equals (the baseline believes everything) the most visible.
        let order = |a: &&Candidate, b: &&Candidate| {
            let (ca, cb) = (beliefs[a.i].confidence, beliefs[b.i].confidence);
            ca.total_cmp(&cb).then(visible(a).cmp(&visible(b)))
        };
        let best =
            |pick: &dyn Fn(&Candidate) -> bool| candidates.iter().filter(|c| pick(c)).max_by(order);
        let insertable = |c: &Candidate| self.insertability.allows(&c.world_from_obj, &part.frame);
        let certain = |c: &Candidate| beliefs[c.i].is_certain() && c.free;
        // The most certain part the strategy is sure of; whether it is sure (a silhouette drawn
        // for the share seen) is asked of the most certain first, so mostly once.
        let mut ready: Vec<&Candidate> = candidates
            .iter()
            .filter(|c| certain(c) && insertable(c))
            .collect();
        ready.sort_by(|a, b| order(b, a));
        if let Some(c) = ready.into_iter().find(|c| self.sure(c, beliefs, part, obs)) {
            return Some(Action {
                kind: ActionKind::Insert,
                detection: c.i,
                world_from_obj_believed: c.world_from_obj,
                heading: c.approach.heading,
                release: None,
                confidence: beliefs[c.i].confidence,
                then: None,
            });
        }
        // Re-placed parts go to the lowest free spot, nearest first (the map is made once).
        let map = std::cell::OnceCell::new();
        let place = |kind, c: &Candidate, at: Pose, confidence| {
            let (mut turn, then) = self.turn(&at, part);
            if kind == ActionKind::Recheck {
                turn = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    RECHECK_TWIST_DEG.to_radians(),
                ) * turn;
            }
            let reach = part.footprint(&self.gripper) + SPOT_MARGIN_MM;
            let to = map
                .get_or_init(|| HeightMap::of(&view, bin_inner_mm))
                .lowest_spot(part.grasp_point(&at).xy(), reach, bin_inner_mm);
            let release = Release {
                rotation: turn,
                to,
                drop_mm: PLACE_DROP_MM,
            };
            let release = part.release_pose(&at, &release, &view, &self.gripper, bin_inner_mm);
            Action {
                kind,
                detection: c.i,
                world_from_obj_believed: at,
                heading: c.approach.heading,
                release: Some(release),
                confidence,
                then: then.map(|axis| FollowUp {
                    kind,
                    at: part.grasp_point(&release),
                    axis,
                    confidence,
                }),
            }
        };
        if let Some(f) = pending
            && let Some((c, at)) = self.follow_up(&f, &candidates, beliefs, part, &world_from_cam)
        {
            return Some(place(f.kind, c, at, f.confidence));
        }
        let moved = match self.kind {
            StrategyKind::Paper => best(&|c| certain(c) && !insertable(c)).map(|c| {
                place(
                    ActionKind::Align,
                    c,
                    c.world_from_obj,
                    beliefs[c.i].confidence,
                )
            }),
            StrategyKind::Distribution => self
                .best_move(&candidates, beliefs, part, obs, &visible)
                .map(|(c, kind, at, p)| place(kind, c, at, p)),
        };
        if moved.is_some() {
            return moved;
        }
        // Nothing to re-place: flip the most visible part (whose approach is free if any is).
        let by_visibility = |pick: &dyn Fn(&Candidate) -> bool| {
            candidates
                .iter()
                .filter(|c| pick(c))
                .max_by_key(|c| visible(c))
        };
        let c = by_visibility(&|c| c.free).or_else(|| by_visibility(&|_| true))?;
        let turn = gripper_turn(&mut self.rng);
        let release = Release {
            rotation: turn,
            to: part.grasp_point(&c.world_from_obj).xy(),
            drop_mm: FLIP_DROP_MM,
        };
        let release = part.release_pose(
            &c.world_from_obj,
            &release,
            &view,
            &self.gripper,
            bin_inner_mm,
        );
        Some(Action {
            kind: ActionKind::Flip,
            detection: c.i,
            world_from_obj_believed: c.world_from_obj,
            heading: c.approach.heading,
            release: Some(release),
            confidence: beliefs[c.i].confidence,
            then: None,
        })
    }

    /// The distribution strategy's re-placement, by the insertions it is expected to bring per
    /// grasp. A part stood insertable from the pose it is believed in takes its placements and
    /// the insert, plus, when it was believed on the wrong end (1 − that end's mass; a part
    /// certain for the task is not), the half turn that sets it right; a part that alone stands
    /// in the way of a certain insertable one also frees that one (one more insertion for its
    /// insert; [`Self::frees`]). The best part by that rate, then by visibility.
    fn best_move<'c>(
        &self,
        candidates: &'c [Candidate],
        beliefs: &[Belief],
        part: &GraspGeometry,
        obs: &Observation,
        visible: &dyn Fn(&Candidate) -> (usize, std::cmp::Reverse<usize>),
    ) -> Option<(&'c Candidate, ActionKind, Pose, f32)> {
        let view = obs.view();
        let world_from_cam = obs.cam_from_world.inverse();
        let insertable = |p: &Pose| self.insertability.allows(p, &part.frame);
        let frees = self.frees(candidates, beliefs, part, &view);
        let mut best: Option<(f32, &Candidate, ActionKind, Pose, f32)> = None;
        for c in candidates.iter().filter(|c| c.free) {
            let b = &beliefs[c.i];
            let (kind, at, p) = if b.is_certain() {
                // Certain, insertable and free, yet not inserted: below the recheck level or
                // seen too little. One the strategy set down and still sees too little of is
                // not set down again (a neighbour moved away lets it be inserted).
                if insertable(&c.world_from_obj) {
                    if self.looked_at(c, part) {
                        continue;
                    }
                    (ActionKind::Recheck, c.world_from_obj, b.confidence)
                } else {
                    (ActionKind::Align, c.world_from_obj, 1.0)
                }
            } else {
                let r = b
                    .reflection_certain
                    .unwrap_or(u8::from(b.reflection_mass[1] > b.reflection_mass[0]));
                let kind = if b.reflection_certain.is_some() {
                    ActionKind::AlignReflection
                } else {
                    ActionKind::Place
                };
                let at = world_from_cam * b.cam_from_obj_by_reflection[r as usize];
                (kind, at, b.reflection_mass[r as usize])
            };
            let g = part.grasp_point(&c.world_from_obj);
            let frees = frees.get(&c.i).copied().unwrap_or(0.0);
            // A part believed insertable that is not certain is moved only to free another, or
            // — once — to the open floor, where nothing hides its cue.
            let as_is = insertable(&at);
            let moved_before = self.set_down_near(g, |s| s.as_is);
            if kind != ActionKind::Recheck
                && as_is
                && frees == 0.0
                && (moved_before || b.reflection_certain.is_none())
            {
                continue;
            }
            let placements = if as_is { 1 } else { self.placements(&at, part) };
            let grasps = placements as f32
                + 1.0
                + (1.0 - p) * self.insertability.wrong_end_placements() as f32;
            let rate = (1.0 + frees) / (grasps + frees);
            let better = best.as_ref().is_none_or(|(s, bc, ..)| {
                rate.total_cmp(s).then(visible(c).cmp(&visible(bc))).is_gt()
            });
            if better {
                best = Some((rate, c, kind, at, p));
            }
        }
        best.map(|(_, c, kind, at, p)| (c, kind, at, p))
    }

    /// The certain, insertable parts each part frees by moving: those whose approach it alone
    /// stands in the way of at some heading (a point in the way is the part's whose grasp point
    /// is nearest, within its bounding sphere). By detection. (Sharing an insertion among
    /// several parts in the way, and passing a blocked part's share on to the parts in its way,
    /// changed 1 of 20 tuning bins and no total: docs/cell.md.)
    fn frees(
        &self,
        candidates: &[Candidate],
        beliefs: &[Belief],
        part: &GraspGeometry,
        view: &crate::gripper::DepthView,
    ) -> BTreeMap<usize, f32> {
        let reach = part.reach_mm() + BLOCKER_MARGIN_MM;
        let insertable = |c: &Candidate| self.insertability.allows(&c.world_from_obj, &part.frame);
        let mut frees = BTreeMap::new();
        for x in candidates
            .iter()
            .filter(|c| !c.free && beliefs[c.i].is_certain() && insertable(c))
        {
            let owner = |p: &Point3<f32>| {
                candidates
                    .iter()
                    .filter(|o| o.i != x.i)
                    .map(|o| {
                        (
                            o.i,
                            (part.grasp_point(&o.world_from_obj).xy() - p.xy()).norm(),
                        )
                    })
                    .filter(|&(_, d)| d <= reach)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(i, _)| i)
            };
            let parts = part
                .obstacles(&x.world_from_obj, view, &self.gripper)
                .blockers(&self.gripper, owner);
            if let Some(parts) = parts
                && let [alone] = parts.into_iter().collect::<Vec<_>>()[..]
            {
                *frees.entry(alone).or_insert(0.0) += 1.0;
            }
        }
        frees
    }

    /// The detection a half turn's first placement left, and the pose it is believed in: the
    /// end its certain reflection says, else the end the first placement believed.
    fn follow_up<'c>(
        &self,
        f: &FollowUp,
        candidates: &'c [Candidate],
        beliefs: &[Belief],
        part: &GraspGeometry,
        world_from_cam: &Pose,
    ) -> Option<(&'c Candidate, Pose)> {
        let cos = FOLLOW_UP_DEG.to_radians().cos();
        let axis_of = |p: &Pose| axis_world(p, &part.frame);
        let (c, _) = candidates
            .iter()
            .filter(|c| c.free)
            .filter(|c| axis_of(&c.world_from_obj).dot(&f.axis).abs() >= cos)
            .map(|c| {
                (
                    c,
                    (part.grasp_point(&c.world_from_obj).xy() - f.at.xy()).norm(),
                )
            })
            .filter(|&(_, d)| d <= FOLLOW_UP_MM)
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let b = &beliefs[c.i];
        let by = |r: usize| world_from_cam * b.cam_from_obj_by_reflection[r];
        let r = match b.reflection_certain {
            Some(r) => r as usize,
            None => usize::from(axis_of(&by(0)).dot(&f.axis) < 0.0),
        };
        Some((c, by(r)))
    }

    /// Whether the distribution strategy inserts a certain, insertable part where it lies: it
    /// is seen at least the strategy's share ([`Self::with_min_seen`]), and its mass reaches
    /// the recheck level or the strategy set it down there itself. The paper's strategy
    /// inserts every certain part.
    fn sure(
        &self,
        c: &Candidate,
        beliefs: &[Belief],
        part: &GraspGeometry,
        obs: &Observation,
    ) -> bool {
        let b = &beliefs[c.i];
        self.kind == StrategyKind::Paper
            || ((self.min_seen <= 0.0
                || obs.seen_share(c.i, part.mesh, &b.cam_from_obj) >= self.min_seen)
                && (b.confidence >= self.recheck_below || self.looked_at(c, part)))
    }

    /// Whether the strategy set this part down where it lies (any placement but a flip).
    fn looked_at(&self, c: &Candidate, part: &GraspGeometry) -> bool {
        self.set_down_near(part.grasp_point(&c.world_from_obj), |_| true)
    }

    /// Whether the strategy set a part down (one that `which` takes) at `grasp_point`, within
    /// the radius a failed grasp point is known by (the placement error is σ 1 mm).
    fn set_down_near(&self, grasp_point: Point3<f32>, which: impl Fn(&SetDown) -> bool) -> bool {
        self.set_down
            .iter()
            .any(|s| which(s) && (s.at.xy() - grasp_point.xy()).norm() <= FAILED_RADIUS_MM)
    }

    /// Placements it takes to make a part at `world_from_obj` insertable.
    fn placements(&self, world_from_obj: &Pose, part: &GraspGeometry) -> usize {
        let (_, rest) = self.turn(world_from_obj, part);
        1 + usize::from(rest.is_some())
    }

    /// The rotation (world) of the next placement towards the nearest insertable pose, and,
    /// when that takes a tilt beyond one release's and the release's 90° does not reach an
    /// insertable pose, the axis this placement leaves (the rest is the next placement's).
    fn turn(
        &self,
        world_from_obj: &Pose,
        part: &GraspGeometry,
    ) -> (UnitQuaternion<f32>, Option<Vector3<f32>>) {
        let full = self.insertability.alignment(world_from_obj, &part.frame);
        let axis = axis_world(world_from_obj, &part.frame);
        let goal = full * axis;
        let tilt = axis.angle(&goal).to_degrees();
        if tilt <= MAX_RELEASE_TILT_DEG + 1e-3 {
            return (full, None);
        }
        let about = axis
            .cross(&goal)
            .try_normalize(1e-4)
            .or_else(|| axis.cross(&Vector3::x()).try_normalize(1e-4))
            .unwrap_or_else(Vector3::y);
        let first = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_unchecked(about),
            MAX_RELEASE_TILT_DEG.to_radians(),
        );
        // A part a little past lying (its decided face a few degrees down) stands within the
        // insertable tilt after the one release it can have.
        let after =
            Pose::rotation_wrt_point(first, part.grasp_point(world_from_obj)) * world_from_obj;
        if self.insertability.allows(&after, &part.frame) {
            return (first, None);
        }
        (first, Some(first * axis))
    }
}

/// A flip as the gripper can make it: the part tilted by up to 90° about a horizontal axis of
/// random heading, and turned by the wrist by up to ±90°.
pub fn gripper_turn(rng: &mut impl Rng) -> UnitQuaternion<f32> {
    let heading = rng.random_range(0.0..std::f32::consts::TAU);
    let tilt = rng.random_range(0.0..=MAX_RELEASE_TILT_DEG).to_radians();
    let wrist = rng.random_range(-90.0f32..=90.0).to_radians();
    let horizontal = nalgebra::Unit::new_normalize(Vector3::new(heading.cos(), heading.sin(), 0.0));
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), wrist)
        * UnitQuaternion::from_axis_angle(&horizontal, tilt)
}
