//! The annotated views of a BOP split: for each image, the instances of one object seen at
//! least `min_visib` of their pixels. Shared by evaluation, training and the demo so that all
//! three pick instances the same way.

use std::path::PathBuf;

use opde_data::bop::{BopDataset, BopScene, SceneCamera, depth_path};
use opde_data::depth::{DepthImage, read_depth_png};
use opde_data::{DataError, Result};
use opde_geom::refine::AxisHalves;
use opde_geom::{
    Bin, CandidateGrid, PointCloud, Pose, PoseNoise, SceneCloud, SymmetryFrame, random_initial_pose,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// One ground-truth instance in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtView {
    /// Position in the image's `scene_gt.json` list.
    pub index: usize,
    pub cam_from_obj: Pose,
    pub visib_fract: f32,
}

/// One image with its usable instances.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageViews {
    pub scene_dir: PathBuf,
    pub scene_id: u32,
    pub image_id: u32,
    pub camera: SceneCamera,
    pub views: Vec<GtView>,
    /// Every annotated instance of the object in the image, whatever its visibility
    /// (`cam_from_obj`): what a decision off the given part is judged against.
    pub parts: Vec<Pose>,
}

impl ImageViews {
    pub fn read_depth(&self) -> Result<DepthImage> {
        read_depth_png(&depth_path(&self.scene_dir, self.image_id))
    }

    /// The camera-frame cloud of `depth` (this image's depth, or a noisy copy of it); an error
    /// naming the depth file when the camera does not fit the image.
    pub fn cloud_of(&self, depth: &DepthImage) -> Result<PointCloud> {
        self.camera.cloud(depth).map_err(|m| {
            DataError::new(
                depth_path(&self.scene_dir, self.image_id),
                opde_data::DataErrorKind::Invalid(m),
            )
        })
    }
}

/// Every image of `split` with its instances of `obj_id` seen at least `min_visib`; images
/// without such instances are left out. Needs `scene_gt_info.json` for the visibility.
pub fn split_views(
    ds: &BopDataset,
    split: &str,
    obj_id: u32,
    min_visib: f32,
) -> Result<Vec<ImageViews>> {
    let mut out = Vec::new();
    for scene_id in ds.scene_ids(split)? {
        let dir = ds.scene_dir(split, scene_id);
        let scene = BopScene::read(&dir, true)?;
        let info = scene.gt_info.as_ref().ok_or_else(|| {
            DataError::new(
                dir.join("scene_gt_info.json"),
                opde_data::DataErrorKind::Invalid(
                    "missing: the visibility of each instance is needed (BOP's calc_gt_info, or opde synth)".into(),
                ),
            )
        })?;
        for (&image_id, instances) in &scene.gt {
            let views: Vec<GtView> = instances
                .iter()
                .zip(info.get(&image_id).map_or(&[][..], Vec::as_slice))
                .enumerate()
                .filter(|(_, (gt, i))| gt.obj_id == obj_id && i.visib_fract >= min_visib)
                .map(|(index, (gt, i))| {
                    // BopScene::read has checked every pose: this cannot fail for a read scene.
                    let cam_from_obj = gt.cam_from_obj().map_err(|e| {
                        DataError::new(
                            dir.join("scene_gt.json"),
                            opde_data::DataErrorKind::Geometry(e),
                        )
                    })?;
                    Ok(GtView {
                        index,
                        cam_from_obj,
                        visib_fract: i.visib_fract,
                    })
                })
                .collect::<Result<_>>()?;
            if views.is_empty() {
                continue;
            }
            let parts = instances
                .iter()
                .filter(|gt| gt.obj_id == obj_id)
                .filter_map(|gt| gt.cam_from_obj().ok())
                .collect();
            out.push(ImageViews {
                scene_dir: dir.clone(),
                scene_id,
                image_id,
                camera: scene.camera(&dir, image_id)?.clone(),
                views,
                parts,
            });
        }
    }
    Ok(out)
}

/// A seed for one (scene, image, instance, draw), mixed from a run seed (SplitMix64 steps), so
/// every case gets its own reproducible stream whatever order cases run in.
pub fn case_seed(seed: u64, scene_id: u32, image_id: u32, index: usize, draw: u32) -> u64 {
    let mut z = seed;
    for v in [scene_id as u64, image_id as u64, index as u64, draw as u64] {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15).wrapping_add(v);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

/// One evaluation case: the seed of (scene, image, instance, draw), the initial pose drawn from
/// it (the truth with a random reflection and revolution plus the given noise; the paper's is
/// `PoseNoise::default()`) and the true pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Case {
    pub scene_id: u32,
    pub image_id: u32,
    /// Position of the instance in the image's `scene_gt.json` list.
    pub instance: usize,
    pub seed: u64,
    pub cam_from_obj_init: Pose,
    pub cam_from_obj_gt: Pose,
}

impl Case {
    /// The true bin among candidates that revolve about `halves` (a prediction's: refined, or
    /// the initial pose's own); DESIGN.md, "Axis refinement".
    pub fn truth(&self, halves: &AxisHalves, grid: &CandidateGrid, frame: &SymmetryFrame) -> Bin {
        halves.ground_truth_bin(grid, &self.cam_from_obj_gt, frame)
    }
}

impl ImageViews {
    pub fn case(
        &self,
        view: &GtView,
        draw: u32,
        run_seed: u64,
        frame: &SymmetryFrame,
        noise: &PoseNoise,
    ) -> Case {
        let seed = case_seed(run_seed, self.scene_id, self.image_id, view.index, draw);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let init = random_initial_pose(&view.cam_from_obj, frame, noise, &mut rng);
        Case {
            scene_id: self.scene_id,
            image_id: self.image_id,
            instance: view.index,
            seed,
            cam_from_obj_init: init,
            cam_from_obj_gt: view.cam_from_obj,
        }
    }
}

/// How the evaluation cases of a split are drawn: the run's seed, initial poses per instance,
/// and the frame and noise they are made with.
#[derive(Debug, Clone, Copy)]
pub struct CaseDraw<'a> {
    pub seed: u64,
    pub per_instance: u32,
    pub frame: &'a SymmetryFrame,
    pub noise: &'a PoseNoise,
}

impl CaseDraw<'_> {
    /// Calls `f` with each image's scene cloud and each of its cases (`per_instance` per
    /// instance, in order) until `limit` calls have returned `true` (`f` says whether a case
    /// counts); returns how many counted. Evaluation, calibration and the training's validation
    /// set all walk a split this way.
    pub fn for_each<E: From<DataError>>(
        &self,
        images: &[ImageViews],
        limit: usize,
        mut f: impl FnMut(&SceneCloud, &Case) -> Result<bool, E>,
    ) -> Result<usize, E> {
        let mut counted = 0;
        for image in images {
            if counted == limit {
                break;
            }
            let cloud = SceneCloud::new(image.cloud_of(&image.read_depth()?)?);
            for view in &image.views {
                for draw in 0..self.per_instance {
                    if counted == limit {
                        return Ok(counted);
                    }
                    let case = image.case(view, draw, self.seed, self.frame, self.noise);
                    counted += usize::from(f(&cloud, &case)?);
                }
            }
        }
        Ok(counted)
    }
}
