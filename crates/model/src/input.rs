//! The network's input stage, outside autodiff: crop the scene around the initial pose,
//! resample to exactly N points, normalise, place the keypoints of every candidate pose, and
//! find each keypoint's nearest crop point.
//!
//! Frames: `cam` is the camera frame in mm; `norm` is the camera frame centred on the crop
//! centre (the symmetry-frame origin seen through the initial pose) and divided by the object
//! radius.

use std::time::{Duration, Instant};

use opde_data::ObjectSpec;
use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::refine::AxisHalves;
use opde_geom::{
    Bin, CandidateGrid, CropSource, DEFAULT_NORMAL_K, KnnGraph, PointCloud, Pose,
    estimate_normals_at, resample_indices,
};

use crate::{AxisRefiner, ModelConfig, ModelError};

/// Normals estimated here use support points up to this share of the object radius beyond the
/// crop, so that points at the crop's rim get whole neighbourhoods.
const NORMAL_MARGIN: f32 = 0.25;

/// Wall time of the input stage's parts (the paper's Table IV rows, and the refinement).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct InputTimes {
    /// Crop, resample, normals (when the cloud has none), normalise, xyz graph.
    pub crop_normals: Duration,
    /// Axis refinement of both halves (zero for a model without it).
    pub refine: Duration,
    /// Candidate keypoints and their nearest crop points.
    pub nearest: Duration,
}

/// Everything the network needs for one initial pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedInput {
    /// # Shapes: `[N]` points and normals of the crop, `norm` frame.
    pub points_norm: Vec<Point3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    /// # Shapes: `[N · k]`: the k nearest crop points of each crop point (itself first), the
    /// encoder's first graph.
    pub xyz_graph: Vec<u32>,
    /// # Shapes: `[C · K]`, candidate-major: the crop point nearest to keypoint `k` of
    /// candidate `c` is `neighbours[c · K + k]`.
    pub neighbours: Vec<u32>,
    /// # Shapes: `[C · K]`: `(x_i − x_j) · offset_scale`, keypoint minus its neighbour, `norm`.
    pub offsets: Vec<Vector3<f32>>,
    /// Candidates scored (the whole grid, or the subset asked for in training).
    pub candidates: usize,
    pub keypoints: usize,
    /// The axes the candidates of each reflection half revolve about (refined, or the initial
    /// pose's own).
    pub halves: AxisHalves,
    /// What each half's axis fit did (empty without refinement, or with given axes).
    pub fits: Vec<crate::FitMeasure>,
    /// The crop centre in the camera frame (mm) and the object radius (mm).
    pub centre_cam: Point3<f32>,
    pub radius_mm: f32,
    /// Scene points inside the crop before resampling.
    pub points_in_crop: usize,
    /// # Shapes: `[points_in_crop]`: those points, camera frame (mm), for the geometric
    /// evidence.
    pub crop_cam: Vec<Point3<f32>>,
    pub times: InputTimes,
}

/// The crop around an initial pose: its centre (camera frame, mm) and radius (mm), the scene
/// points near enough to support normals at its rim, and those inside it (indices into the
/// source's cloud).
struct Crop {
    centre_cam: Point3<f32>,
    crop_mm: f32,
    near: Vec<usize>,
    inside: Vec<usize>,
}

fn crop(
    source: &(impl CropSource + ?Sized),
    spec: &ObjectSpec,
    cam_from_obj_init: &Pose,
    cfg: &ModelConfig,
) -> Crop {
    let centre_cam = spec.frame().centre_in(cam_from_obj_init);
    let crop_mm = cfg.crop_factor * spec.radius_mm;
    let near = source.crop_indices(&centre_cam, crop_mm + NORMAL_MARGIN * spec.radius_mm);
    let cloud = source.cloud();
    let inside = near
        .iter()
        .copied()
        .filter(|&i| (cloud.points[i] - centre_cam).norm() <= crop_mm)
        .collect();
    Crop {
        centre_cam,
        crop_mm,
        near,
        inside,
    }
}

/// The scene points (camera frame, mm) inside the crop [`prepare`] takes around
/// `cam_from_obj_init`, before resampling ([`PreparedInput::crop_cam`]); also where the
/// refinement fails or the crop is too sparse to score.
pub fn crop_points(
    source: &(impl CropSource + ?Sized),
    spec: &ObjectSpec,
    cam_from_obj_init: &Pose,
    cfg: &ModelConfig,
) -> Vec<Point3<f32>> {
    let cloud = source.cloud();
    crop(source, spec, cam_from_obj_init, cfg)
        .inside
        .iter()
        .map(|&i| cloud.points[i])
        .collect()
}

/// How many distinct points `indices` holds, counting up to `enough` (then it stops).
fn distinct_points(cloud: &PointCloud, indices: &[usize], enough: usize) -> usize {
    let mut seen = std::collections::HashSet::new();
    for &i in indices {
        let p = cloud.points[i];
        seen.insert([p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]);
        if seen.len() >= enough {
            break;
        }
    }
    seen.len()
}

/// Keypoint `k` of every candidate `c` in the camera frame (mm), candidate-major `[C · K]`:
/// `cam_from_sym[r] · Rz(a) · sym_from_obj · keypoint` with the halves' axes (unrefined:
/// `cam_from_obj_init · obj_from_sym · S(r, a) · sym_from_obj · keypoint`).
pub fn candidate_keypoints(
    spec: &ObjectSpec,
    grid: &CandidateGrid,
    bins: &[Bin],
    halves: &AxisHalves,
) -> Vec<Point3<f32>> {
    let frame = spec.frame();
    let keypoints_sym: Vec<Point3<f32>> = spec
        .keypoints()
        .iter()
        .map(|k| frame.sym_from_obj() * k)
        .collect();
    let mut out = Vec::with_capacity(bins.len() * keypoints_sym.len());
    for &bin in bins {
        let cam_from_sym_candidate = halves.candidate(grid, bin);
        out.extend(keypoints_sym.iter().map(|k| cam_from_sym_candidate * k));
    }
    out
}

/// The axes the candidates revolve about.
#[derive(Debug, Clone, Copy)]
pub enum Axes<'a> {
    /// The initial pose's own (a model without refinement).
    Initial,
    /// Refined here, from the crop.
    Refine(&'a AxisRefiner),
    /// Refined before (the training pool's, from the full image around the same initial pose).
    Given(AxisHalves),
}

/// Prepares the input for one initial pose, scoring the whole grid. The cloud is in the camera
/// frame (mm); its normals are used when it has them, else estimated for the crop points. A
/// [`SceneCloud`](opde_geom::SceneCloud) (built once per scene) crops without scanning every
/// point; a plain [`PointCloud`] scans. For a
/// model whose config refines the axis (`axes` not `Initial`) the candidates revolve about each
/// half's refined axis, and a failed refinement is an error: no decision for this pose.
pub fn prepare(
    cloud: &(impl CropSource + ?Sized),
    spec: &ObjectSpec,
    cam_from_obj_init: &Pose,
    cfg: &ModelConfig,
    axes: Axes,
    seed: u64,
) -> Result<PreparedInput, ModelError> {
    let grid = CandidateGrid::new(cfg.grid_step_deg)?;
    let bins: Vec<Bin> = grid.bins().collect();
    prepare_for(cloud, spec, cam_from_obj_init, cfg, axes, &bins, seed)
}

/// Like [`prepare`], but for the candidates `bins` only, in that order (training's sub-sampled
/// negatives).
pub fn prepare_for(
    source: &(impl CropSource + ?Sized),
    spec: &ObjectSpec,
    cam_from_obj_init: &Pose,
    cfg: &ModelConfig,
    axes: Axes,
    bins: &[Bin],
    seed: u64,
) -> Result<PreparedInput, ModelError> {
    cfg.validate()?;
    if cfg.refine_axis == matches!(axes, Axes::Initial) {
        let (does, given) = if cfg.refine_axis {
            ("refines", "no refined axes")
        } else {
            ("does not refine", "refined axes")
        };
        return Err(ModelError::InputMismatch(format!(
            "the model config {does} the axis but the input stage was given {given}"
        )));
    }
    let t0 = Instant::now();
    let grid = CandidateGrid::new(cfg.grid_step_deg)?;
    let radius_mm = spec.radius_mm;
    let cloud = source.cloud();
    let Crop {
        centre_cam,
        crop_mm,
        near,
        inside,
    } = crop(source, spec, cam_from_obj_init, cfg);
    if inside.is_empty() {
        return Err(ModelError::EmptyCrop {
            centre_mm: centre_cam.into(),
            radius_mm: crop_mm,
        });
    }
    if inside.len() < cfg.min_points {
        return Err(ModelError::TooFewPoints {
            found: inside.len(),
            needed: cfg.min_points,
            radius_mm: crop_mm,
        });
    }
    // Copies of a few points (a stuck sensor, a hostile file) hold no shape: neighbourhoods,
    // normals and the xyz graph need at least k distinct points.
    let distinct = distinct_points(cloud, &inside, cfg.k);
    if distinct < cfg.k {
        return Err(ModelError::DegenerateCrop {
            distinct,
            needed: cfg.k,
        });
    }
    let (halves, fits, refine_time) = match axes {
        Axes::Refine(r) => r.fit_halves(cloud, &inside, cam_from_obj_init, &spec.frame())?,
        Axes::Given(h) => (h, Vec::new(), Duration::ZERO),
        Axes::Initial => (
            AxisHalves::unrefined(cam_from_obj_init, &spec.frame()),
            Vec::new(),
            Duration::ZERO,
        ),
    };
    let picked: Vec<usize> = resample_indices(inside.len(), cfg.points, seed)?
        .into_iter()
        .map(|i| inside[i])
        .collect();
    let crop_normals = match &cloud.normals {
        Some(normals) => picked.iter().map(|&i| normals[i]).collect(),
        None => {
            let support: Vec<Point3<f32>> = near.iter().map(|&i| cloud.points[i]).collect();
            let queries: Vec<Point3<f32>> = picked.iter().map(|&i| cloud.points[i]).collect();
            let k = DEFAULT_NORMAL_K.min(support.len());
            estimate_normals_at(&support, &queries, k, Point3::origin())?
        }
    };
    let to_norm = |p: &Point3<f32>| Point3::from((p - centre_cam) / radius_mm);
    let points_norm: Vec<Point3<f32>> = picked.iter().map(|&i| to_norm(&cloud.points[i])).collect();
    let graph = KnnGraph::new(&points_norm, cfg.k)?;
    let t1 = Instant::now();
    let keypoints_cam = candidate_keypoints(spec, &grid, bins, &halves);
    let keypoints = spec.keypoints_obj.len();
    let mut neighbours: Vec<u32> = Vec::with_capacity(keypoints_cam.len());
    let mut offsets = Vec::with_capacity(keypoints_cam.len());
    // The same keypoint of the previous candidate lies a grid step away when the bins run in
    // grid order: each keypoint's queries are one track (the answer is exact either way).
    let mut tracks: Vec<_> = (0..keypoints).map(|_| graph.track()).collect();
    for (j, k) in keypoints_cam.iter().enumerate() {
        let k_norm = to_norm(k);
        let n = tracks[j % keypoints].nearest(&k_norm);
        neighbours.push(n.index as u32);
        offsets.push((k_norm - points_norm[n.index]) * cfg.offset_scale);
    }
    let t2 = Instant::now();
    Ok(PreparedInput {
        points_norm,
        normals: crop_normals,
        xyz_graph: graph.into_rows(),
        neighbours,
        offsets,
        candidates: bins.len(),
        keypoints,
        halves,
        fits,
        centre_cam,
        radius_mm,
        points_in_crop: inside.len(),
        crop_cam: inside.iter().map(|&i| cloud.points[i]).collect(),
        times: InputTimes {
            crop_normals: (t1 - t0) - refine_time.min(t1 - t0),
            refine: refine_time,
            nearest: t2 - t1,
        },
    })
}
