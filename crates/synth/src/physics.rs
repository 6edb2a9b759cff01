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
const MAX_STEPS: usize = 2400;
/// After this many steps (1 s) the damping rises to let the pile come to rest.
const SETTLE_AFTER_STEPS: usize = 240;
const SETTLE_LINEAR_DAMPING: f32 = 5.0;
const SETTLE_ANGULAR_DAMPING: f32 = 20.0;
const SLEEP_MM_S: f32 = 20.0;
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
}

impl PhysicsPart {
    pub fn new(mesh: &TriMesh) -> Self {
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
        // A slender part's inertia about its own axis is tiny, and rapier's friction then fails
        // to stop it spinning about that axis while it lies still. Giving every axis the largest
        // principal inertia keeps the mass and centre of mass (so the rest poses stay physical)
        // and lets the pile come to rest.
        let mp = shape.mass_properties(DENSITY);
        let i = mp.principal_inertia();
        let imax = i.x.max(i.y).max(i.z);
        let mass_properties = MassProperties::new(mp.local_com, mp.mass(), Vector::splat(imax));
        let middle_mm = mesh.bounds().map_or(Point3::origin(), |b| b.centre());
        Self {
            shape,
            radius_mm,
            middle_mm,
            mass_properties,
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
    /// Largest displacement (mm) and turn (degrees) of a part over the last 0.25 s (zero when
    /// every part slept throughout).
    pub last_motion: (f32, f32),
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

/// Drops `counts[k]` copies of `parts[k]` into the bin from random poses just above it, in
/// layers of a grid so that no two start overlapping, and simulates until all are at rest.
pub fn drop_parts(
    parts: &[&PhysicsPart],
    counts: &[usize],
    bin: &BinConfig,
    scene: u32,
    rng: &mut impl Rng,
) -> Result<Settled, SynthError> {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = DT;
    world.integration_parameters.length_unit = LENGTH_UNIT;

    let cell = 2.0 * parts.iter().map(|p| p.radius_mm).fold(0.0, f32::max) * 1.05;
    let [w, d, h] = bin.inner_mm;
    for (pose, shape) in bin_colliders(bin, 3.0 * cell) {
        let body = world.insert_body(RigidBodyBuilder::fixed().pose(pose));
        world.insert_collider(ColliderBuilder::new(shape).friction(0.6), Some(body));
    }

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
    let mut handles = Vec::with_capacity(order.len());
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
        let body = RigidBodyBuilder::dynamic()
            .pose(to_rapier(&start))
            .linear_damping(0.5)
            .angular_damping(2.0)
            .ccd_enabled(true)
            .build();
        let handle = world.insert_body(body);
        world.insert_collider(
            ColliderBuilder::new(parts[k].shape.clone())
                .mass_properties(parts[k].mass_properties)
                .friction(0.5)
                .restitution(0.05),
            Some(handle),
        );
        handles.push((handle, k));
    }

    let poses_now = |world: &PhysicsWorld| -> Vec<Pose> {
        handles
            .iter()
            .map(|(hd, _)| from_rapier(world.bodies[*hd].position()))
            .collect()
    };
    let motion = |a: &[Pose], b: &[Pose]| {
        a.iter().zip(b).fold((0.0f32, 0.0f32), |(m, t), (p, q)| {
            (
                m.max((p.translation.vector - q.translation.vector).norm()),
                t.max(p.rotation.angle_to(&q.rotation).to_degrees()),
            )
        })
    };
    let mut before = poses_now(&world);
    let mut steps = 0;
    let mut last_motion = (f32::INFINITY, f32::INFINITY);
    let mut asleep = false;
    while steps < MAX_STEPS {
        world.step();
        steps += 1;
        if steps == SETTLE_AFTER_STEPS {
            // Once the pile has formed: rapier has no rolling resistance, and slender parts
            // lying in contact creep about their axes at ~1 rad/s with tiny amplitude. Strong
            // damping stands in for rolling resistance, and a sleep threshold of 20 mm/s at the
            // part's farthest point (sustained for 0.2 s) lets the engine freeze what is still.
            for (hd, _) in &handles {
                let b = &mut world.bodies[*hd];
                b.set_linear_damping(SETTLE_LINEAR_DAMPING);
                b.set_angular_damping(SETTLE_ANGULAR_DAMPING);
                let a = b.activation_mut();
                a.normalized_linear_threshold = SLEEP_MM_S * MM / LENGTH_UNIT;
                a.time_until_sleep = 0.2;
            }
        }
        if steps % REST_CHECK_STEPS == 0 {
            let now = poses_now(&world);
            last_motion = motion(&before, &now);
            before = now;
            if handles
                .iter()
                .all(|(hd, _)| world.bodies[*hd].is_sleeping())
            {
                asleep = true;
                break;
            }
        }
    }
    if !asleep {
        let moving = handles
            .iter()
            .filter(|(hd, _)| !world.bodies[*hd].is_sleeping())
            .count();
        return Err(SynthError::Unsettled {
            scene,
            detail: format!(
                "after {steps} steps {moving} parts are still awake; the last 0.25 s moved one by {:.2} mm / {:.2}°",
                last_motion.0, last_motion.1
            ),
        });
    }
    let mut poses = Vec::new();
    let mut kinds = Vec::new();
    for (hd, k) in &handles {
        let pose = from_rapier(world.bodies[*hd].position());
        // The middle of the part (its model origin may lie on its surface).
        let c = (pose * parts[*k].middle_mm).coords;
        // Inside the real bin: within its walls and below its rim (plus half a part).
        if c.x.abs() < w / 2.0 && c.y.abs() < d / 2.0 && c.z > 0.0 && c.z < h + cell / 2.0 {
            poses.push(pose);
            kinds.push(*k);
        }
    }
    Ok(Settled {
        poses,
        kinds,
        steps,
        last_motion,
    })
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

/// The centre of a pose, for reports.
pub fn centre(p: &Pose) -> Point3<f32> {
    Point3::from(p.translation.vector)
}
