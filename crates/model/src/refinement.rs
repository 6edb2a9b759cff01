//! The axis refinement stage of the input (docs/refinement.md): the part's revolution-invariant
//! body, kept in the model folder, fitted to the crop in each reflection half.

use std::time::{Duration, Instant};

use opde_geom::refine::{
    AxisHalves, ObservedView, Pinhole, ProfilePoint, RefineConfig, RevolutionBody,
};
use opde_geom::{PointCloud, Pose, SymmetryFrame, TriMesh};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// The body as `model.json` keeps it: profile points and the cell they were made on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyProfile {
    pub cell_mm: f32,
    pub points: Vec<ProfilePoint>,
}

/// A part's body with the fit's settings.
#[derive(Debug, Clone)]
pub struct AxisRefiner {
    body: RevolutionBody,
    flip_symmetric: bool,
    pub config: RefineConfig,
}

/// Tolerance (mm) within which the flipped body is the body: one fit serves both halves.
const FLIP_TOLERANCE_MM: f32 = 0.1;

impl AxisRefiner {
    /// The body of `mesh` (object frame) about `frame`'s axis.
    pub fn from_mesh(mesh: &TriMesh, frame: &SymmetryFrame) -> Result<Self, ModelError> {
        Ok(Self::from_body(RevolutionBody::new(mesh, frame)?))
    }

    pub fn from_profile(profile: &BodyProfile) -> Result<Self, ModelError> {
        Ok(Self::from_body(RevolutionBody::from_profile(
            profile.points.clone(),
            profile.cell_mm,
        )?))
    }

    fn from_body(body: RevolutionBody) -> Self {
        let flip_symmetric = body.is_flip_symmetric(FLIP_TOLERANCE_MM);
        Self {
            body,
            flip_symmetric,
            config: RefineConfig::default(),
        }
    }

    pub fn profile(&self) -> BodyProfile {
        BodyProfile {
            cell_mm: self.body.cell,
            points: self.body.points().to_vec(),
        }
    }

    /// Both halves' refined axes from the crop (`inside`: indices of the cloud's points within
    /// the crop around the initial pose), and the time it took. The pixel grid is found from
    /// the points; the cloud's normals are used when it has them.
    pub fn halves(
        &self,
        cloud: &PointCloud,
        inside: &[usize],
        cam_from_obj_init: &Pose,
        frame: &SymmetryFrame,
    ) -> Result<(AxisHalves, Duration), ModelError> {
        let start = Instant::now();
        let points: Vec<_> = inside.iter().map(|&i| cloud.points[i]).collect();
        let normals: Option<Vec<_>> = cloud
            .normals
            .as_ref()
            .map(|n| inside.iter().map(|&i| n[i]).collect());
        let view = ObservedView::new(&points, normals.as_deref(), Pinhole::for_cloud(&points)?)?;
        let (halves, _) = AxisHalves::refined(
            &view,
            &self.body,
            self.flip_symmetric,
            cam_from_obj_init,
            frame,
            &self.config,
        )?;
        Ok((halves, start.elapsed()))
    }
}
