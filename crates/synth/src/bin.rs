//! The bin the parts are dropped into, and the table it stands on. World frame: z up, the bin's
//! floor at z = 0, its interior centred on the z axis.

use nalgebra::Point3;
use opde_geom::TriMesh;
use serde::{Deserialize, Serialize};

use crate::SynthError;
use crate::parts::cuboid;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BinConfig {
    /// Interior width (x), depth (y) and height (z), mm.
    pub inner_mm: [f32; 3],
    /// Wall and floor thickness, mm.
    pub wall_mm: f32,
}

impl Default for BinConfig {
    /// A small-parts bin: 200 × 150 mm inside, 80 mm deep.
    fn default() -> Self {
        Self {
            inner_mm: [200.0, 150.0, 80.0],
            wall_mm: 5.0,
        }
    }
}

impl BinConfig {
    pub fn validate(&self) -> Result<(), SynthError> {
        let [w, d, h] = self.inner_mm;
        for (v, what) in [
            (w, "the bin width"),
            (d, "the bin depth"),
            (h, "the bin height"),
            (self.wall_mm, "the wall thickness"),
        ] {
            if !(v.is_finite() && (1.0..=5000.0).contains(&v)) {
                return Err(SynthError::OutOfRange {
                    what,
                    range: "1–5000 mm",
                    got: v,
                });
            }
        }
        Ok(())
    }

    /// Checks that a part of this diameter (largest extent) can lie in the bin.
    pub fn check_fits(&self, diameter_mm: f32) -> Result<(), SynthError> {
        let inner = self.inner_mm[0].min(self.inner_mm[1]);
        if diameter_mm >= inner {
            return Err(SynthError::PartTooLarge {
                diameter_mm,
                inner_mm: inner,
            });
        }
        Ok(())
    }

    /// The floor, the four walls and the table as boxes, world frame (mm).
    pub fn boxes(&self, wall_height_mm: f32) -> Vec<(Point3<f32>, Point3<f32>)> {
        let [w, d, _] = self.inner_mm;
        let t = self.wall_mm;
        let (x, y, h) = (w / 2.0, d / 2.0, wall_height_mm);
        vec![
            (
                Point3::new(-x - t, -y - t, -t),
                Point3::new(x + t, y + t, 0.0),
            ),
            (Point3::new(-x - t, -y - t, 0.0), Point3::new(-x, y + t, h)),
            (Point3::new(x, -y - t, 0.0), Point3::new(x + t, y + t, h)),
            (Point3::new(-x, -y - t, 0.0), Point3::new(x, -y, h)),
            (Point3::new(-x, y, 0.0), Point3::new(x, y + t, h)),
        ]
    }

    /// What the camera sees besides the parts: bin and a table 2 m across under it.
    pub fn render_meshes(&self) -> Vec<TriMesh> {
        let t = self.wall_mm;
        let mut out: Vec<TriMesh> = self
            .boxes(self.inner_mm[2])
            .into_iter()
            .map(|(lo, hi)| cuboid(lo, hi))
            .collect();
        out.push(cuboid(
            Point3::new(-1000.0, -1000.0, -t - 20.0),
            Point3::new(1000.0, 1000.0, -t),
        ));
        out
    }
}
