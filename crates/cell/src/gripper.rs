//! The top-down gripper: where it grasps a part, which poses it can insert from (with its ±90°
//! wrist), and the pose an alignment puts a part in. Whether its fingers get through is
//! `approach.rs`.
//!
//! The same approach test serves both sides of the cell, always at the believed pose (where the
//! gripper goes): the strategy asks it of the observed depth; the cell asks it of the noise-free
//! render of everything but the part itself to decide whether the grasp really gets through.

use nalgebra::{Point2, Point3, UnitQuaternion, Vector3};
use opde_data::intrinsics::Intrinsics;
use opde_geom::{Pose, SymmetryFrame, TriMesh};
use serde::{Deserialize, Serialize};

use crate::error::{CellError, check_range};

/// Which poses the gripper can insert a part from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case")]
pub enum Insertability {
    /// A slender part lying down: its axis at most `max_deg` from horizontal (the wrist's ±90°
    /// covers any heading; the decided reflection says which end goes first).
    Lying { max_deg: f32 },
    /// A part standing on the end its symmetry axis points away from: the axis at most
    /// `max_deg` from vertical, pointing up (the decided face up; the wrist corrects the
    /// revolution from the decision's window).
    Upright { max_deg: f32 },
}

impl Insertability {
    /// The default for a part of the given length along its axis and radius about it: lying
    /// within 30° of horizontal for a part longer than its diameter (object-1), else upright
    /// within 20° of vertical (object-2, a Ø20 × 14 puck).
    pub fn for_shape(axial_length_mm: f32, radius_mm: f32) -> Self {
        if axial_length_mm > 2.0 * radius_mm {
            Insertability::Lying { max_deg: 30.0 }
        } else {
            Insertability::Upright { max_deg: 20.0 }
        }
    }

    pub fn parse(s: &str) -> Result<Self, String> {
        let (kind, deg) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?}: give lying:DEG or upright:DEG"))?;
        let max_deg: f32 = deg
            .parse()
            .map_err(|_| format!("{deg:?} is not a number of degrees"))?;
        if !(max_deg.is_finite() && (0.0..=90.0).contains(&max_deg)) {
            return Err(format!("{max_deg}° must be within 0–90°"));
        }
        match kind {
            "lying" => Ok(Insertability::Lying { max_deg }),
            "upright" => Ok(Insertability::Upright { max_deg }),
            _ => Err(format!("{kind:?}: give lying:DEG or upright:DEG")),
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Insertability::Lying { max_deg } => format!("axis ≤ {max_deg}° from horizontal"),
            Insertability::Upright { max_deg } => {
                format!("axis ≤ {max_deg}° from vertical, the decided face up")
            }
        }
    }

    /// Whether a part at `world_from_obj` can be inserted.
    pub fn allows(&self, world_from_obj: &Pose, frame: &SymmetryFrame) -> bool {
        let up = axis_world(world_from_obj, frame).z.clamp(-1.0, 1.0);
        match *self {
            // Elevation of the axis above the horizontal plane, either way.
            Insertability::Lying { max_deg } => up.abs().asin().to_degrees() <= max_deg,
            Insertability::Upright { max_deg } => up.acos().to_degrees() <= max_deg,
        }
    }

    /// Placements it takes to set right a part stood insertable on the wrong end: a half turn
    /// (two) for an upright part; none for a lying one (either end may go first).
    pub fn wrong_end_placements(&self) -> usize {
        match self {
            Insertability::Lying { .. } => 0,
            Insertability::Upright { .. } => 2,
        }
    }

    /// The rotation (world frame) that turns a part at `world_from_obj` into the nearest
    /// insertable pose: its axis laid horizontal, or stood up.
    pub fn alignment(&self, world_from_obj: &Pose, frame: &SymmetryFrame) -> UnitQuaternion<f32> {
        let axis = axis_world(world_from_obj, frame);
        let goal = match self {
            Insertability::Lying { .. } => {
                let flat = Vector3::new(axis.x, axis.y, 0.0);
                if flat.norm() < 1e-3 {
                    Vector3::x()
                } else {
                    flat.normalize()
                }
            }
            Insertability::Upright { .. } => Vector3::z(),
        };
        UnitQuaternion::rotation_between(&axis, &goal).unwrap_or_else(|| {
            // Opposite: half a turn about any horizontal axis.
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI)
        })
    }
}

/// The part's symmetry axis in the world.
pub fn axis_world(world_from_obj: &Pose, frame: &SymmetryFrame) -> Vector3<f32> {
    world_from_obj.rotation * frame.axis_obj()
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gripper {
    /// Room each finger needs beyond the part's radius along the closing line, mm; a part set
    /// down takes a disk of (its radius about its axis + this).
    pub finger_mm: f32,
    /// Width of each finger across the closing line, mm.
    #[serde(default = "default_finger_width_mm")]
    pub finger_width_mm: f32,
    /// A surface higher than the part's top by more than this on top of it or under a finger
    /// blocks the approach (mm; covers the sensor noise and the pose noise of the part's own top).
    pub clearance_mm: f32,
    /// Pixels above that height it takes to block (isolated noisy pixels do not).
    pub blocking_px: usize,
    /// The grasp holds only when the believed grasp point is this close to the true one (mm).
    pub max_offset_mm: f32,
}

impl Default for Gripper {
    fn default() -> Self {
        Self {
            finger_mm: 6.0,
            finger_width_mm: default_finger_width_mm(),
            clearance_mm: 3.0,
            blocking_px: 5,
            max_offset_mm: 4.0,
        }
    }
}

fn default_finger_width_mm() -> f32 {
    12.0
}

impl Gripper {
    pub fn validate(&self) -> Result<(), CellError> {
        check_range(
            self.finger_mm.into(),
            0.0,
            100.0,
            "the finger room",
            "0–100 mm",
        )?;
        check_range(
            self.finger_width_mm.into(),
            0.0,
            100.0,
            "the finger width",
            "0–100 mm",
        )?;
        check_range(
            self.clearance_mm.into(),
            0.0,
            50.0,
            "the clearance",
            "0–50 mm",
        )?;
        check_range(
            self.max_offset_mm.into(),
            0.1,
            50.0,
            "the grasp tolerance",
            "0.1–50 mm",
        )
    }
}

/// How a re-placement lets go of a part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    /// The turn the part gets in the hand (world frame, about its grasp point).
    pub rotation: UnitQuaternion<f32>,
    /// Where its grasp point goes (world x, y).
    pub to: Point2<f32>,
    /// How far above the surface under it it is let go, mm.
    pub drop_mm: f32,
}

/// A depth image in mm with what the footprint test needs to read it in the world.
pub struct DepthView<'a> {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    pub cam_from_world: Pose,
    /// Depth in mm per pixel (0: no data).
    pub depth_mm: &'a [f32],
    /// Pixels to leave out: those of this id in this id image (the truth's own part).
    pub ignore: Option<(&'a [u16], u16)>,
}

impl DepthView<'_> {
    /// World heights (z, mm) of the pixels whose surface point lies within `radius` of
    /// `centre` horizontally.
    pub fn heights_within(&self, centre: &Point3<f32>, radius: f32) -> Vec<f32> {
        self.points_within(centre, radius)
            .into_iter()
            .map(|p| p.z)
            .collect()
    }

    /// The surface points (world) of the pixels that lie within `radius` of `centre`
    /// horizontally.
    pub fn points_within(&self, centre: &Point3<f32>, radius: f32) -> Vec<Point3<f32>> {
        let k = &self.intrinsics;
        let c = self.cam_from_world * centre;
        if c.z <= 1.0 {
            return Vec::new();
        }
        let world_from_cam = self.cam_from_world.inverse();
        // Surfaces above the centre are nearer the camera and look larger: half again as many
        // pixels as the radius at the centre's depth is ample for a part's height.
        let r_px = 1.5 * radius * k.fx.max(k.fy) / c.z + 2.0;
        let (u, v) = k.project(&c);
        let (x0, x1) = ((u - r_px).floor().max(0.0), (u + r_px).ceil());
        let (y0, y1) = ((v - r_px).floor().max(0.0), (v + r_px).ceil());
        let (x1, y1) = (
            x1.min(self.width as f32 - 1.0),
            y1.min(self.height as f32 - 1.0),
        );
        let mut out = Vec::new();
        if x0 > x1 || y0 > y1 {
            return out;
        }
        for y in y0 as u32..=y1 as u32 {
            for x in x0 as u32..=x1 as u32 {
                let i = (y * self.width + x) as usize;
                let z = self.depth_mm[i];
                if z <= 0.0 || self.ignore.is_some_and(|(ids, id)| ids[i] == id) {
                    continue;
                }
                let p = world_from_cam * k.back_project(x as f32, y as f32, z);
                if (p.x - centre.x).hypot(p.y - centre.y) <= radius {
                    out.push(p);
                }
            }
        }
        out
    }
}

/// A part as the gripper sees it: its mesh (object frame), its frame and radius.
pub struct GraspGeometry<'a> {
    pub mesh: &'a TriMesh,
    pub frame: SymmetryFrame,
    /// The part's radius about its axis, mm.
    pub radius_mm: f32,
}

impl GraspGeometry<'_> {
    /// The grasp point: the symmetry frame's origin (mid-extent on the axis), world frame.
    pub fn grasp_point(&self, world_from_obj: &Pose) -> Point3<f32> {
        self.frame.centre_in(world_from_obj)
    }

    /// Highest and lowest world z of the part's surface.
    pub fn z_range(&self, world_from_obj: &Pose) -> (f32, f32) {
        self.mesh
            .vertices
            .iter()
            .fold((f32::MIN, f32::MAX), |(hi, lo), v| {
                let z = (world_from_obj * v).z;
                (hi.max(z), lo.min(z))
            })
    }

    /// The radius of the disk a part set down takes with the fingers around it.
    pub fn footprint(&self, gripper: &Gripper) -> f32 {
        self.radius_mm + gripper.finger_mm
    }

    /// The radius of the part's bounding sphere about its grasp point, mm.
    pub fn reach_mm(&self) -> f32 {
        let c = self.frame.centre_in(&Pose::identity());
        self.mesh
            .vertices
            .iter()
            .map(|v| (v - c).norm())
            .fold(0.0, f32::max)
    }

    /// Where to let go of a part held at `world_from_obj` so that it ends up as `release`
    /// says: rotated (world frame, about its grasp point) above its spot, its lowest point the
    /// drop above the highest surface seen in the footprint there, the grasp point kept a
    /// footprint inside the bin's walls.
    pub fn release_pose(
        &self,
        world_from_obj: &Pose,
        release: &Release,
        view: &DepthView,
        gripper: &Gripper,
        bin_inner_mm: [f32; 3],
    ) -> Pose {
        let Release {
            rotation,
            to,
            drop_mm,
        } = *release;
        let c = self.grasp_point(world_from_obj);
        let reach = self.footprint(gripper);
        let (hx, hy) = (
            (bin_inner_mm[0] / 2.0 - reach).max(0.0),
            (bin_inner_mm[1] / 2.0 - reach).max(0.0),
        );
        let target = Point3::new(to.x.clamp(-hx, hx), to.y.clamp(-hy, hy), c.z);
        let floor = view
            .heights_within(&target, reach)
            .into_iter()
            .fold(0.0f32, f32::max);
        let turned = Pose::rotation_wrt_point(rotation, c) * world_from_obj;
        let low = self.z_range(&turned).1;
        let shift = Vector3::new(target.x - c.x, target.y - c.y, floor + drop_mm - low);
        nalgebra::Translation3::from(shift) * turned
    }
}
