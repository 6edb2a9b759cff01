//! Where the gripper sets a re-placed part down: the lowest free spot in the bin, read from the
//! observed depth. A part stood up where it lay sits among its neighbours (an upright Ø20 × 14
//! puck's top is 6 mm under a lying one's), so its approach is blocked on the next view; set
//! down on the clear floor it can be grasped again.

use nalgebra::Point2;

use crate::gripper::DepthView;

/// Cell size of the height map, mm.
const CELL_MM: f32 = 2.0;
/// Spacing of the spots tried, mm.
const SPOT_STEP_MM: f32 = 4.0;
/// Spots whose highest surface is within this of the lowest count as equally low; the nearest
/// of them to the part is taken (mm).
const TIE_MM: f32 = 1.0;

/// The highest surface seen per cell of the bin's floor (world z, mm; 0 where nothing is seen:
/// the floor).
pub struct HeightMap {
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    top: Vec<f32>,
}

impl HeightMap {
    /// The map of `view` over a bin of `bin_inner_mm` (centred on the world origin, floor at
    /// z = 0).
    pub fn of(view: &DepthView, bin_inner_mm: [f32; 3]) -> Self {
        let (x0, y0) = (-bin_inner_mm[0] / 2.0, -bin_inner_mm[1] / 2.0);
        let nx = (bin_inner_mm[0] / CELL_MM).ceil().max(1.0) as usize;
        let ny = (bin_inner_mm[1] / CELL_MM).ceil().max(1.0) as usize;
        let mut top = vec![0.0f32; nx * ny];
        let world_from_cam = view.cam_from_world.inverse();
        let k = &view.intrinsics;
        for v in 0..view.height {
            for u in 0..view.width {
                let z = view.depth_mm[(v * view.width + u) as usize];
                if z <= 0.0 {
                    continue;
                }
                let p = world_from_cam * k.back_project(u as f32, v as f32, z);
                let (i, j) = ((p.x - x0) / CELL_MM, (p.y - y0) / CELL_MM);
                if i < 0.0 || j < 0.0 || i >= nx as f32 || j >= ny as f32 {
                    continue;
                }
                let c = &mut top[j as usize * nx + i as usize];
                *c = c.max(p.z.min(bin_inner_mm[2]));
            }
        }
        Self {
            x0,
            y0,
            nx,
            ny,
            top,
        }
    }

    /// The highest surface within `radius` of `(x, y)`.
    pub fn highest_within(&self, at: Point2<f32>, radius: f32) -> f32 {
        let r = (radius / CELL_MM).ceil() as i64;
        let (ci, cj) = (
            ((at.x - self.x0) / CELL_MM) as i64,
            ((at.y - self.y0) / CELL_MM) as i64,
        );
        let mut high = 0.0f32;
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i >= self.nx as i64 || j >= self.ny as i64 {
                    continue;
                }
                let centre = Point2::new(
                    self.x0 + (i as f32 + 0.5) * CELL_MM,
                    self.y0 + (j as f32 + 0.5) * CELL_MM,
                );
                if (centre - at).norm() <= radius {
                    high = high.max(self.top[j as usize * self.nx + i as usize]);
                }
            }
        }
        high
    }

    /// The spot to set a part of footprint `radius` down on: of the spots a footprint inside
    /// the walls, the one whose highest surface within the footprint is lowest (within 1 mm),
    /// nearest to `near`.
    pub fn lowest_spot(
        &self,
        near: Point2<f32>,
        radius: f32,
        bin_inner_mm: [f32; 3],
    ) -> Point2<f32> {
        let (hx, hy) = (
            (bin_inner_mm[0] / 2.0 - radius).max(0.0),
            (bin_inner_mm[1] / 2.0 - radius).max(0.0),
        );
        let steps = |h: f32| (2.0 * h / SPOT_STEP_MM).floor() as i64;
        let spots: Vec<(Point2<f32>, f32)> = (0..=steps(hy))
            .flat_map(|j| (0..=steps(hx)).map(move |i| (i, j)))
            .map(|(i, j)| {
                let p = Point2::new(-hx + i as f32 * SPOT_STEP_MM, -hy + j as f32 * SPOT_STEP_MM);
                (p, self.highest_within(p, radius))
            })
            .collect();
        let lowest = spots.iter().map(|s| s.1).fold(f32::INFINITY, f32::min);
        spots
            .into_iter()
            .filter(|s| s.1 <= lowest + TIE_MM)
            .min_by(|a, b| (a.0 - near).norm().total_cmp(&(b.0 - near).norm()))
            .map_or(near, |s| s.0)
    }
}
