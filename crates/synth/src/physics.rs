//! The physics drop: copies of a part fall into the bin (rapier3d) and settle; their final poses
//! are the ground truth. All copies share one collider: parry's VHACD convex decomposition of the
//! mesh (a trimesh collider settles ~1000× slower, DESIGN.md).
//!
//! The simulation runs in metres (rapier's tolerances are tuned for it); poses come back in mm.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use opde_geom::{Pose, TriMesh};
use rand::Rng;
use rapier3d::prelude::*;

use crate::SynthError;
use crate::bin::BinConfig;

const MM: f32 = 0.001;
/// Steel, kg/m³.
const DENSITY: f32 = 7800.0;
/// Simulation step (s); small so that falling parts cannot tunnel through each other.
const DT: f32 = 1.0 / 240.0;
/// At most this many steps (10 s simulated) before giving up on settling.
pub const MAX_STEPS: usize = 2400;
/// Drops tried before giving up on a pile that will not settle.
/// (object-1 at 30 copies needs up to 4 now and then: scene 166 of seed 12 failed 3 in a row.)
pub const MAX_DROPS: u32 = 8;
/// After this many steps (1 s) the damping rises to let the pile come to rest.
const SETTLE_AFTER_STEPS: usize = 240;
const SETTLE_LINEAR_DAMPING: f32 = 5.0;
const SETTLE_ANGULAR_DAMPING: f32 = 20.0;
/// In the settling phase a part sleeps (is frozen) once its farthest point has moved slower
/// than this (mm/s) for `SLEEP_AFTER_S`.
const SLEEP_MM_S: f32 = 20.0;
const SLEEP_AFTER_S: f32 = 0.2;
/// A sleeping pile is verified by this many steps (0.5 s) without sleep: it is at rest when no
/// part moves more than `REST_MOVE_MM` or tilts its axis more than `REST_TILT_DEG`.
const VERIFY_STEPS: usize = 120;
pub const REST_MOVE_MM: f32 = 1.0;
pub const REST_TILT_DEG: f32 = 3.0;
/// Rapier's length unit (m): the size of a typical part, for its tolerances.
const LENGTH_UNIT: f32 = 0.01;
/// Rest (every part asleep) is checked every this many steps (0.25 s).
const REST_CHECK_STEPS: usize = 60;

/// A part's collision shape, built once and shared by every copy in every scene.
#[derive(Clone)]
pub struct PhysicsPart {
    shape: SharedShape,
    /// Radius of the part's bounding sphere about its model origin, mm (for spawning).
    radius_mm: f32,
    /// The middle of the mesh's bounding box, model frame (mm).
    middle_mm: Point3<f32>,
    mass_properties: MassProperties,
    /// Symmetry axis, model frame.
    axis: Vector,
}

impl PhysicsPart {
    /// `axis_obj` is the part's symmetry axis in its model frame (unit).
    pub fn new(mesh: &TriMesh, axis_obj: nalgebra::Vector3<f32>) -> Self {
        let vertices: Vec<Vector> = mesh
            .vertices
            .iter()
            .map(|v| Vector::new(v.x * MM, v.y * MM, v.z * MM))
            .collect();
        let shape = SharedShape::convex_decomposition(&vertices, &mesh.triangles);
        let radius_mm = mesh
            .vertices
            .iter()
            .map(|v| v.coords.norm())
            .fold(0.0, f32::max);
        // A slender part's inertia about its own axis is tiny, which makes rapier's contacts
        // jittery for it. Giving every axis the largest principal inertia keeps the mass and the
        // centre of mass (so rest poses stay physical) and calms the pile.
        let mp = shape.mass_properties(DENSITY);
        let i = mp.principal_inertia();
        let imax = i.x.max(i.y).max(i.z);
        let mass_properties = MassProperties::new(mp.local_com, mp.mass(), Vector::splat(imax));
        let middle_mm = mesh.bounds().map_or(Point3::origin(), |b| b.centre());
        let axis = Vector::new(axis_obj.x, axis_obj.y, axis_obj.z).normalize_or_zero();
        Self {
            shape,
            radius_mm,
            middle_mm,
            mass_properties,
            axis,
        }
    }

    /// The compound collider (metres), e.g. for intersection checks.
    pub fn shape(&self) -> &SharedShape {
        &self.shape
    }

    /// Number of convex pieces of the decomposition.
    pub fn pieces(&self) -> usize {
        self.shape.as_compound().map_or(1, |c| c.shapes().len())
    }
}

/// The settled result of one drop.
#[derive(Debug, Clone, PartialEq)]
pub struct Settled {
    /// `world_from_obj` of each part that ended inside the bin, mm.
    pub poses: Vec<Pose>,
    /// Which part each pose belongs to (index into the `parts` given to [`drop_parts`]).
    pub kinds: Vec<usize>,
    /// Simulation steps taken.
    pub steps: usize,
    /// The rest check passed: largest displacement (mm) and axis tilt (degrees) of a part
    /// while the sleeping pile ran on for 0.5 s without sleep.
    pub rest_check: (f32, f32),
}

pub fn to_rapier(p: &Pose) -> Pose3 {
    let q = p.rotation;
    let t = p.translation.vector * MM;
    Pose3::from_parts(
        Vector::new(t.x, t.y, t.z),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn from_rapier(p: &Pose3) -> Pose {
    let (t, q) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x / MM, t.y / MM, t.z / MM),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// The fixed bodies of the bin: floor and walls as boxes; the physics walls reach `extra_mm`
/// higher than the real ones so that nothing bounces out while falling in.
pub fn bin_colliders(bin: &BinConfig, extra_mm: f32) -> Vec<(Pose3, SharedShape)> {
    bin.boxes(bin.inner_mm[2] + extra_mm)
        .into_iter()
        .map(|(lo, hi)| {
            let c = nalgebra::center(&lo, &hi).coords * MM;
            let h = (hi - lo) * (0.5 * MM);
            (
                Pose3::translation(c.x, c.y, c.z),
                SharedShape::cuboid(h.x, h.y, h.z),
            )
        })
        .collect()
}

/// Spawn spacing: the largest part's bounding-sphere diameter plus 5 % (mm).
fn spawn_cell(parts: &[&PhysicsPart]) -> f32 {
    2.0 * parts.iter().map(|p| p.radius_mm).fold(0.0, f32::max) * 1.05
}

/// A world with gravity along −z and the bin's fixed colliders.
fn bin_world(bin: &BinConfig, extra_mm: f32) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = DT;
    world.integration_parameters.length_unit = LENGTH_UNIT;
    // Twice rapier's default: fewer piles need a second drop (6 vs 9 of 16, measured).
    world.integration_parameters.num_solver_iterations = 8;
    for (pose, shape) in bin_colliders(bin, extra_mm) {
        let body = world.insert_body(RigidBodyBuilder::fixed().pose(pose));
        world.insert_collider(ColliderBuilder::new(shape).friction(0.6), Some(body));
    }
    world
}

fn add_part(
    world: &mut PhysicsWorld,
    part: &PhysicsPart,
    world_from_obj: &Pose,
) -> RigidBodyHandle {
    let body = RigidBodyBuilder::dynamic()
        .pose(to_rapier(world_from_obj))
        .linear_damping(0.5)
        .angular_damping(2.0)
        .ccd_enabled(true)
        .build();
    let handle = world.insert_body(body);
    world.insert_collider(
        ColliderBuilder::new(part.shape.clone())
            .mass_properties(part.mass_properties)
            .friction(0.5)
            .restitution(0.05),
        Some(handle),
    );
    handle
}

/// Removes a body's spin about its own symmetry axis. Rapier's contacts cannot hold a slender
/// round part that lies still from spinning about its axis (its friction has no torsional
/// part at a line contact), so in the settling phase that spin, which no real resting part has,
/// is taken out before each step.
fn stop_spin(body: &mut RigidBody, axis_obj: Vector) {
    if body.is_sleeping() {
        return;
    }
    let axis = body.rotation() * axis_obj;
    let w = body.angvel();
    body.set_angvel(w - axis * w.dot(axis), false);
}

/// Strong damping for the settling phase, with an eager sleep threshold (`eager_sleep`) or
/// without any sleeping (to verify that a sleeping pile is really at rest).
fn settle_mode(body: &mut RigidBody, eager_sleep: bool) {
    body.set_linear_damping(SETTLE_LINEAR_DAMPING);
    body.set_angular_damping(SETTLE_ANGULAR_DAMPING);
    let a = body.activation_mut();
    a.normalized_linear_threshold = if eager_sleep {
        SLEEP_MM_S * MM / LENGTH_UNIT
    } else {
        -1.0
    };
    a.time_until_sleep = SLEEP_AFTER_S;
    if !eager_sleep {
        body.wake_up(true);
    }
}

/// Largest displacement (mm) and axis tilt (degrees) between two sets of poses.
pub fn pile_motion(parts: &[&PhysicsPart], kinds: &[usize], a: &[Pose], b: &[Pose]) -> (f32, f32) {
    a.iter()
        .zip(b)
        .zip(kinds)
        .fold((0.0f32, 0.0f32), |(m, t), ((p, q), &k)| {
            let ax = parts[k].axis;
            let axis = nalgebra::Vector3::new(ax.x, ax.y, ax.z);
            let tilt = (p.rotation * axis).angle(&(q.rotation * axis)).to_degrees();
            (
                m.max((p.translation.vector - q.translation.vector).norm()),
                t.max(tilt),
            )
        })
}

/// Drops `counts[k]` copies of `parts[k]` into the bin from random poses just above it, in
/// layers of a grid so that no two start overlapping, and simulates until all are at rest.
pub fn drop_parts(
    parts: &[&PhysicsPart],
    counts: &[usize],
    bin: &BinConfig,
    scene: u32,
    rng: &mut impl Rng,
) -> Result<Settled, SynthError> {
    let mut pile = Pile::drop(parts, counts, bin, rng);
    let rest = pile.settle(SETTLE_AFTER_STEPS, MAX_STEPS, scene)?;
    Ok(Settled::in_bin(&pile, rest))
}

/// [`drop_parts`] until the pile comes to rest: a pile that does not is dropped again (the
/// stream goes on, so this stays deterministic); `MAX_DROPS` failures in a row are an error.
/// Returns the pile, how it came to rest, and the drops it took.
pub fn drop_until_settled(
    parts: &[&PhysicsPart],
    counts: &[usize],
    bin: &BinConfig,
    scene: u32,
    rng: &mut impl Rng,
) -> Result<(Pile, Rest, u32), SynthError> {
    let mut attempt = 1;
    loop {
        let mut pile = Pile::drop(parts, counts, bin, rng);
        match pile.settle(SETTLE_AFTER_STEPS, MAX_STEPS, scene) {
            Ok(rest) => return Ok((pile, rest, attempt)),
            Err(SynthError::Unsettled { .. }) if attempt < MAX_DROPS => attempt += 1,
            Err(e) => return Err(e),
        }
    }
}

impl Settled {
    /// The parts of a pile at rest that stayed in the bin.
    pub fn in_bin(pile: &Pile, rest: Rest) -> Self {
        let (mut poses, mut kinds) = (Vec::new(), Vec::new());
        for (i, pose) in pile.present().into_iter().zip(rest.poses) {
            if pile.in_bin(i, &pose) {
                poses.push(pose);
                kinds.push(pile.kind(i));
            }
        }
        Self {
            poses,
            kinds,
            steps: rest.steps,
            rest_check: rest.rest_check,
        }
    }
}

/// A pile of parts in the bin that stays simulated between actions: the drop that makes a
/// scene, and the bin-picking cell, which removes parts, puts others back in new poses and lets
/// the pile settle again (only what moved is simulated; the rest sleeps).
pub struct Pile {
    parts: Vec<PhysicsPart>,
    bin: BinConfig,
    world: PhysicsWorld,
    /// Per part, in spawn order: its body (`None` once removed) and which of `parts` it is.
    bodies: Vec<(Option<RigidBodyHandle>, usize)>,
    /// Parts that moved since the pile was last at rest: the ones the rest check wakes.
    moved: Vec<bool>,
}

impl Pile {
    /// Spawns `counts[k]` copies of `parts[k]` above the bin (not yet simulated).
    pub fn drop(
        parts: &[&PhysicsPart],
        counts: &[usize],
        bin: &BinConfig,
        rng: &mut impl Rng,
    ) -> Self {
        let cell = spawn_cell(parts);
        let [w, d, h] = bin.inner_mm;
        let mut world = bin_world(bin, 3.0 * cell);

        let (nx, ny) = (
            ((w / cell).floor() as usize).max(1),
            ((d / cell).floor() as usize).max(1),
        );
        let mut order: Vec<usize> = counts
            .iter()
            .enumerate()
            .flat_map(|(k, &n)| std::iter::repeat_n(k, n))
            .collect();
        shuffle(&mut order, rng);
        let mut bodies = Vec::with_capacity(order.len());
        for (i, &k) in order.iter().enumerate() {
            let layer = i / (nx * ny);
            let slot = i % (nx * ny);
            let (gx, gy) = (slot % nx, slot / nx);
            // Cells are at least `cell` wide; jitter within the slack keeps neighbours apart.
            let (cw, cd) = (w / nx as f32, d / ny as f32);
            let x = -w / 2.0 + cw * (gx as f32 + 0.5) + (cw - cell) * (rng.random::<f32>() - 0.5);
            let y = -d / 2.0 + cd * (gy as f32 + 0.5) + (cd - cell) * (rng.random::<f32>() - 0.5);
            let z = h + cell * (layer as f32 + 0.5);
            let q = random_rotation(rng);
            let start = Isometry3::from_parts(Translation3::new(x, y, z), q);
            bodies.push((Some(add_part(&mut world, parts[k], &start)), k));
        }
        let moved = vec![true; bodies.len()];
        Self {
            parts: parts.iter().map(|&p| p.clone()).collect(),
            bin: *bin,
            world,
            bodies,
            moved,
        }
    }

    /// Parts ever spawned (removed ones keep their index).
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// Whether part `i` is still in the pile.
    pub fn contains(&self, i: usize) -> bool {
        self.bodies.get(i).is_some_and(|b| b.0.is_some())
    }

    /// The parts still in the pile.
    pub fn present(&self) -> Vec<usize> {
        (0..self.bodies.len())
            .filter(|&i| self.contains(i))
            .collect()
    }

    /// Which of the given parts part `i` is.
    pub fn kind(&self, i: usize) -> usize {
        self.bodies[i].1
    }

    /// `world_from_obj` of part `i` (mm); the last pose it had if removed.
    ///
    /// # Panics
    /// If `i` was removed.
    pub fn pose(&self, i: usize) -> Pose {
        let h = self.bodies[i].0.expect("a part still in the pile");
        from_rapier(self.world.bodies[h].position())
    }

    /// Takes part `i` out of the pile (a grasp that lifts it away); parts resting on it wake.
    pub fn remove(&mut self, i: usize) {
        if let Some(h) = self.bodies[i].0.take() {
            self.world.remove_body(h);
            self.mark_awake_as_moved();
        }
    }

    /// Puts part `i` at `world_from_obj` at rest (a gripper letting go of it), to fall from there.
    pub fn place(&mut self, i: usize, world_from_obj: &Pose) {
        if let Some(h) = self.bodies[i].0 {
            let body = &mut self.world.bodies[h];
            body.set_position(to_rapier(world_from_obj), true);
            body.set_linvel(Vector::ZERO, true);
            body.set_angvel(Vector::ZERO, true);
            settle_mode(body, true);
            body.wake_up(true);
            self.moved[i] = true;
        }
    }

    /// Marks the parts that are awake as moved: those a removal or a falling part disturbed,
    /// which the rest check must verify.
    fn mark_awake_as_moved(&mut self) {
        for (m, (h, _)) in self.moved.iter_mut().zip(&self.bodies) {
            if let Some(h) = h {
                *m |= !self.world.bodies[*h].is_sleeping();
            }
        }
    }

    /// Whether part `i` at `world_from_obj` has its middle inside the real bin: within its
    /// walls and below its rim (plus half a part).
    pub fn in_bin(&self, i: usize, world_from_obj: &Pose) -> bool {
        let cell = spawn_cell(&self.parts.iter().collect::<Vec<_>>());
        let [w, d, h] = self.bin.inner_mm;
        let c = (world_from_obj * self.parts[self.kind(i)].middle_mm).coords;
        c.x.abs() < w / 2.0 && c.y.abs() < d / 2.0 && c.z > 0.0 && c.z < h + cell / 2.0
    }

    fn handles(&self) -> impl Iterator<Item = (usize, RigidBodyHandle, usize)> + '_ {
        self.bodies
            .iter()
            .enumerate()
            .filter_map(|(i, &(h, k))| h.map(|h| (i, h, k)))
    }

    fn poses_now(&self) -> Vec<Pose> {
        self.handles()
            .map(|(_, h, _)| from_rapier(self.world.bodies[h].position()))
            .collect()
    }

    fn stop_spins(&mut self) {
        let hs: Vec<_> = self.handles().collect();
        for (_, h, k) in hs {
            stop_spin(&mut self.world.bodies[h], self.parts[k].axis);
        }
    }

    /// Sets the settling regime on the parts that moved (with eager sleep, or without sleep to
    /// verify rest).
    fn settle_moved(&mut self, eager_sleep: bool) {
        let hs: Vec<_> = self.handles().collect();
        for (i, h, _) in hs {
            if self.moved[i] {
                settle_mode(&mut self.world.bodies[h], eager_sleep);
            }
        }
    }

    /// Simulates until the pile is at rest: the first `free_steps` steps with the drop's light
    /// damping, then strongly damped with eager sleep; a pile asleep is verified by running the
    /// parts that moved without sleep for 0.5 s. Afterwards nothing counts as moved.
    pub fn settle(
        &mut self,
        free_steps: usize,
        max_steps: usize,
        scene: u32,
    ) -> Result<Rest, SynthError> {
        // (Shared shapes: the clone is a few reference counts.)
        let owned = self.parts.clone();
        let parts: Vec<&PhysicsPart> = owned.iter().collect();
        let kinds: Vec<usize> = self.handles().map(|(_, _, k)| k).collect();
        let mut before = self.poses_now();
        let mut steps = 0;
        let mut last_motion = (f32::INFINITY, f32::INFINITY);
        let mut rest: Option<(Vec<Pose>, (f32, f32))> = None;
        if free_steps == 0 {
            self.settle_moved(true);
        }
        while steps < max_steps {
            if steps >= free_steps {
                self.stop_spins();
            }
            self.world.step();
            steps += 1;
            if steps == free_steps {
                // Once the pile has formed: rapier has no rolling resistance, so strong damping
                // stands in for it, and parts that barely move are put to sleep (frozen):
                // slender parts lying in contact otherwise jitter on at a few mm/s with tiny
                // amplitude.
                self.settle_moved(true);
            }
            if steps % REST_CHECK_STEPS == 0 {
                let now = self.poses_now();
                last_motion = pile_motion(&parts, &kinds, &before, &now);
                before = now;
                self.mark_awake_as_moved();
                if self
                    .handles()
                    .all(|(_, h, _)| self.world.bodies[h].is_sleeping())
                {
                    // Asleep is not yet at rest: a part may have been frozen while slowly
                    // tipping. Wake what moved, let it run without sleeping, and keep the pile
                    // only if nothing moves.
                    let asleep = self.poses_now();
                    self.settle_moved(false);
                    for _ in 0..VERIFY_STEPS {
                        self.stop_spins();
                        self.world.step();
                    }
                    steps += VERIFY_STEPS;
                    let (moved, tilt) = pile_motion(&parts, &kinds, &asleep, &self.poses_now());
                    if moved < REST_MOVE_MM && tilt < REST_TILT_DEG {
                        rest = Some((asleep, (moved, tilt)));
                        break;
                    }
                    last_motion = (moved, tilt);
                    self.settle_moved(true);
                }
            }
        }
        // A pile that never fell asleep but creeps less than the rest thresholds per check
        // window is at rest as far as the annotation goes (the depth is rendered from these
        // same poses).
        if rest.is_none() && last_motion.0 < REST_MOVE_MM && last_motion.1 < REST_TILT_DEG {
            rest = Some((self.poses_now(), last_motion));
        }
        let Some((poses, rest_check)) = rest else {
            return Err(SynthError::Unsettled {
                scene,
                detail: format!(
                    "after {steps} steps the pile still moves: a part by {:.2} mm or tilts {:.2}°",
                    last_motion.0, last_motion.1
                ),
            });
        };
        // What moved goes back to the eager-sleep regime and falls asleep again once stepped.
        self.settle_moved(true);
        self.moved.iter_mut().for_each(|m| *m = false);
        Ok(Rest {
            steps,
            rest_check,
            poses,
        })
    }
}

/// A pile at rest, as [`Pile::settle`] found it.
pub struct Rest {
    pub steps: usize,
    /// Largest displacement (mm) and axis tilt (degrees) of a part in the rest check.
    pub rest_check: (f32, f32),
    /// `world_from_obj` of each present part (in [`Pile::present`] order) when it fell asleep.
    pub poses: Vec<Pose>,
}

/// A uniformly random rotation (Shoemake's method, from three uniforms).
pub fn random_rotation(rng: &mut impl Rng) -> UnitQuaternion<f32> {
    let (u1, u2, u3): (f32, f32, f32) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (t2, t3) = (std::f32::consts::TAU * u2, std::f32::consts::TAU * u3);
    UnitQuaternion::from_quaternion(Quaternion::new(
        b * t3.cos(),
        a * t2.sin(),
        a * t2.cos(),
        b * t3.sin(),
    ))
}

fn shuffle<T>(v: &mut [T], rng: &mut impl Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}
