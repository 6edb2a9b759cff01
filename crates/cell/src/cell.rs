//! The simulated cell: a pile kept in the physics between grasps, the fixed camera above it, the
//! pose estimator, and the judge. The truth (the pile's poses, which part a detection is) stays
//! in here; the strategy gets an [`Observation`] and the beliefs made from it.

use std::time::Instant;

use nalgebra::{Point3, UnitQuaternion};
use opde_data::depth::DepthImage;
use opde_eval::{Decision, Outcome};
use opde_geom::{CandidateGrid, Pose, SceneCloud, SymmetryFrame, gaussian};
use opde_model::bop_views::case_seed;
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::DEPTH_SCALE;
use opde_synth::noise::{NoiseConfig, apply_noise, quantise};
use opde_synth::object::SynthObject;
use opde_synth::physics::{MAX_STEPS, Pile, drop_until_settled};
use opde_synth::render::{Frame, coverage};
use opde_synth::scene::render_bin;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::check_range;
use crate::gripper::{DepthView, GraspGeometry, Gripper, Insertability, Release};
use crate::observation::{Detection, Observation, StepResult};
use crate::picture::{Panel, panel};
use crate::scorer::{Belief, Scorer};
use crate::strategy::{Action, ActionKind, Strategy, StrategyKind, gripper_turn};
use crate::{CellError, Estimator};

/// Where a caught part is dropped back from (mm above the surface under it).
const CAUGHT_DROP_MM: f32 = 10.0;
/// A placement's error (the gripper's and the part's slip as it lets go): Gaussian σ on each
/// horizontal axis, mm, and on each component of the rotation vector, degrees.
pub const PLACE_SIGMA_MM: f32 = 1.0;
pub const PLACE_SIGMA_DEG: f32 = 2.0;
/// Stream offsets: the strategy's and the in-hand check's randomness apart from the world's.
const STRATEGY_STREAM: u64 = 0x5354_5241_5445_4759;
const CHECK_STREAM: u64 = 0x494e_4841_4e44_4348;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CellConfig {
    /// Parts dropped into the bin at the start.
    pub parts: usize,
    /// Correct insertions to stop after (K).
    pub insertions: usize,
    /// Grasps to stop after at the latest (failed ones count).
    pub grasp_budget: usize,
    /// Parts seen less than this share of their pixels are not detected.
    pub min_visib: f32,
    pub estimator: Estimator,
    pub gripper: Gripper,
    pub insertability: Insertability,
    /// The previous system's in-hand check, by the share of wrong poses it catches: a part
    /// about to be inserted wrongly is caught (a second camera sees it in the hand) and put
    /// back by a random drop instead. `None`: no check.
    pub in_hand_check: Option<f32>,
    /// The distribution strategy's recheck level ([`Strategy::with_recheck_below`]): a certain,
    /// insertable part whose rule's mass is below it is set down on the open floor and looked
    /// at again before it is inserted. 0: none is.
    pub recheck_below: f32,
    /// The distribution strategy's least seen share ([`Strategy::with_min_seen`]): a certain,
    /// insertable part the camera sees less of is set down on the open floor and looked at
    /// again before it is inserted. 0: none is.
    pub min_seen: f32,
    pub camera: CameraConfig,
    pub noise: NoiseConfig,
    pub bin: BinConfig,
}

impl CellConfig {
    pub fn validate(&self) -> Result<(), CellError> {
        check_range(self.parts as f64, 1.0, 200.0, "the parts dropped", "1–200")?;
        check_range(
            self.insertions as f64,
            1.0,
            1000.0,
            "the insertions",
            "1–1000",
        )?;
        check_range(
            self.grasp_budget as f64,
            1.0,
            10_000.0,
            "the grasp budget",
            "1–10000",
        )?;
        check_range(
            self.min_visib.into(),
            0.0,
            1.0,
            "the minimum visibility",
            "0–1",
        )?;
        check_range(
            self.recheck_below.into(),
            0.0,
            1.0,
            "the recheck level",
            "0–1",
        )?;
        check_range(
            self.min_seen.into(),
            0.0,
            1.0,
            "the least seen share",
            "0–1",
        )?;
        self.estimator.validate()?;
        self.gripper.validate()?;
        self.bin.validate()?;
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: usize,
    pub action: ActionKind,
    /// Index of the grasped detection in this step's observation.
    pub detection: usize,
    pub confidence: f32,
    /// The share of the grasped part the camera saw ([`Observation::seen_share`]).
    #[serde(default)]
    pub seen: f32,
    pub certain: bool,
    pub detections: usize,
    pub certain_detections: usize,
    #[serde(flatten)]
    pub result: StepResult,
    /// Parts left in the bin after the step (and parts that fell out of it).
    pub parts_left: usize,
    pub fell_out: usize,
    pub physics_steps: usize,
    /// False when the pile still crept after the step and was imaged as it was.
    pub settled: bool,
    pub seconds: f64,
}

/// What [`Cell::execute`] did.
pub struct Executed {
    pub result: StepResult,
    /// Physics steps the pile took to settle.
    pub physics_steps: usize,
    /// False when the pile still crept after 20 s simulated and was imaged as it was.
    pub settled: bool,
}

impl Executed {
    fn nothing_moved(result: StepResult) -> Self {
        Self {
            result,
            physics_steps: 0,
            settled: true,
        }
    }
}

/// Why an episode stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stop {
    /// K correct insertions made.
    Done,
    /// The grasp budget ran out first.
    Budget,
    /// Nothing left to grasp (no detection, or every grasp point failed).
    Empty,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    pub seed: u64,
    pub strategy: String,
    pub grasps: usize,
    pub correct: usize,
    pub incorrect: usize,
    pub failures: usize,
    pub inserts: usize,
    pub aligns: usize,
    /// Parts with a certain reflection stood with the decided face up (each placement counts).
    #[serde(default)]
    pub align_reflections: usize,
    /// Parts stood on their likelier end (each placement counts).
    #[serde(default)]
    pub places: usize,
    pub flips: usize,
    /// Certain parts set down on the open floor to be looked at again (below the recheck level
    /// or seen too little).
    #[serde(default)]
    pub rechecks: usize,
    pub caught: usize,
    /// Alignments after which the part was truly insertable.
    pub aligned_insertable: usize,
    pub fell_out: usize,
    pub stop: Stop,
    pub seconds: f64,
    pub steps: Vec<StepRecord>,
}

impl Episode {
    /// Adds a step: one grasp, counted by its action and its result.
    fn count(&mut self, step: StepRecord) {
        self.grasps += 1;
        match step.action {
            ActionKind::Insert => self.inserts += 1,
            ActionKind::Align => self.aligns += 1,
            ActionKind::AlignReflection => self.align_reflections += 1,
            ActionKind::Place => self.places += 1,
            ActionKind::Flip => self.flips += 1,
            ActionKind::Recheck => self.rechecks += 1,
        }
        match step.result {
            StepResult::Inserted { correct: true } => self.correct += 1,
            StepResult::Inserted { correct: false } => self.incorrect += 1,
            StepResult::Caught => self.caught += 1,
            StepResult::Aligned { insertable_now } => {
                self.aligned_insertable += usize::from(insertable_now)
            }
            StepResult::Flipped => {}
            StepResult::Failed { .. } => self.failures += 1,
        }
        self.steps.push(step);
    }
}

pub struct Cell<'a> {
    object: &'a SynthObject,
    config: CellConfig,
    frame: SymmetryFrame,
    grid: CandidateGrid,
    pile: Pile,
    cam_from_world: Pose,
    /// The world's randomness: the drop, the camera, sensor noise, the estimator, drops.
    rng: ChaCha8Rng,
    /// Whether the in-hand check catches a wrong pose (its own stream, so that a check with
    /// another catch rate leaves the world's draws as they were).
    check_rng: ChaCha8Rng,
    /// The last observation's truth: which pile part each detection is, and its clean render.
    sources: Vec<usize>,
    clean: Option<Frame>,
    fell_out: usize,
}

impl<'a> Cell<'a> {
    /// Drops `config.parts` copies of `object` (seeded) and mounts the camera above the bin.
    pub fn new(
        object: &'a SynthObject,
        config: CellConfig,
        grid: CandidateGrid,
        seed: u64,
    ) -> Result<Self, CellError> {
        config.validate()?;
        config.bin.check_fits(2.0 * object.spec.radius_mm)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (pile, _, _) = drop_until_settled(
            &[&object.physics],
            &[config.parts],
            &config.bin,
            0,
            &mut rng,
        )?;
        let mut cell = Self {
            object,
            frame: object.spec.frame(),
            grid,
            pile,
            cam_from_world: config.camera.sample_pose(&mut rng),
            config,
            rng,
            check_rng: ChaCha8Rng::seed_from_u64(seed ^ CHECK_STREAM),
            sources: Vec::new(),
            clean: None,
            fell_out: 0,
        };
        cell.remove_fallen();
        Ok(cell)
    }

    pub fn geometry(&self) -> GraspGeometry<'_> {
        GraspGeometry {
            mesh: &self.object.mesh,
            frame: self.frame,
            radius_mm: self.object.spec.axis_radius_mm,
        }
    }

    /// Parts still in the bin.
    pub fn parts_left(&self) -> usize {
        self.pile.present().len()
    }

    /// `world_from_obj` of every part in the bin (the truth; for tests and pictures).
    pub fn truth(&self) -> Vec<Pose> {
        self.pile
            .present()
            .iter()
            .map(|&i| self.pile.pose(i))
            .collect()
    }

    /// Moves every part in the bin to the given poses (the truth scrambled, for the test that
    /// the strategy never reads it).
    pub fn set_truth(&mut self, poses: &[Pose]) {
        for (i, p) in self.pile.present().into_iter().zip(poses) {
            self.pile.place(i, p);
        }
    }

    /// Renders the bin, adds the sensor's noise and runs the estimator on every part in view.
    pub fn observe(&mut self) -> Result<Observation, CellError> {
        let cam = &self.config.camera;
        let present = self.pile.present();
        let poses: Vec<Pose> = present
            .iter()
            .map(|&i| self.cam_from_world * self.pile.pose(i))
            .collect();
        let clean = render_bin(
            &self.config.bin,
            cam,
            &self.cam_from_world,
            present
                .iter()
                .zip(&poses)
                .map(|(&i, p)| (&self.object.mesh, *p, (i + 1) as u16)),
        );
        let mut visible = vec![0usize; self.pile.len() + 1];
        for &id in &clean.ids {
            if let Some(v) = visible.get_mut(id as usize) {
                *v += 1;
            }
        }
        let mut noisy = clean.depth_mm.clone();
        if !self.config.noise.is_none() {
            apply_noise(
                &mut noisy,
                cam.width,
                cam.height,
                &self.config.noise,
                &mut self.rng,
            );
        }
        let depth = quantise(&noisy, DEPTH_SCALE);
        let depth_mm: Vec<f32> = depth.iter().map(|&d| d as f32 * DEPTH_SCALE).collect();
        let cloud = opde_data::depth::depth_to_cloud(
            &DepthImage {
                width: cam.width,
                height: cam.height,
                data: depth,
            },
            &cam.intrinsics,
            DEPTH_SCALE,
        )
        .to_cloud();
        self.sources.clear();
        let mut detections = Vec::new();
        for (&i, cam_from_obj) in present.iter().zip(&poses) {
            let seen = visible[i + 1];
            if seen == 0 {
                continue;
            }
            let full = coverage(
                &self.object.mesh,
                cam_from_obj,
                &cam.intrinsics,
                cam.width,
                cam.height,
            )
            .count();
            if full == 0 || (seen as f32) < self.config.min_visib * full as f32 {
                continue;
            }
            let init = self
                .config
                .estimator
                .initial_pose(cam_from_obj, &self.frame, &mut self.rng);
            detections.push(Detection {
                cam_from_obj_init: init,
                visible_px: seen,
            });
            self.sources.push(i);
        }
        self.clean = Some(clean);
        Ok(Observation {
            width: cam.width,
            height: cam.height,
            intrinsics: cam.intrinsics,
            cam_from_world: self.cam_from_world,
            depth_mm,
            cloud: SceneCloud::new(cloud),
            detections,
        })
    }

    /// Why the grasp of `action` would not hold, judged on the truth of the last observation:
    /// `occluded` when the approach to the believed pose (where the gripper goes) is blocked by
    /// the true surfaces of everything but the part itself — the strategy's own approach test,
    /// at the heading it chose, on the noise-free render — or `missed` when the believed grasp
    /// point is off the true one by more than the gripper's tolerance.
    pub fn grasp_fails(&self, action: &Action) -> Option<&'static str> {
        let src = self.sources[action.detection];
        let clean = self.clean.as_ref().expect("observe() before a grasp");
        let view = DepthView {
            width: clean.width,
            height: clean.height,
            intrinsics: self.config.camera.intrinsics,
            cam_from_world: self.cam_from_world,
            depth_mm: &clean.depth_mm,
            ignore: Some((&clean.ids, (src + 1) as u16)),
        };
        let geometry = self.geometry();
        let believed = &action.world_from_obj_believed;
        if !geometry.approach_free_along(believed, action.heading, &view, &self.config.gripper) {
            return Some("occluded");
        }
        let offset =
            (geometry.grasp_point(believed) - geometry.grasp_point(&self.pile.pose(src))).norm();
        (offset > self.config.gripper.max_offset_mm).then_some("missed")
    }

    /// Carries out `action` on the part behind its detection, judges it, and lets the pile
    /// settle.
    pub fn execute(
        &mut self,
        action: &Action,
        obs: &Observation,
        belief: &Belief,
    ) -> Result<Executed, CellError> {
        if let Some(why) = self.grasp_fails(action) {
            return Ok(Executed::nothing_moved(failed(why)));
        }
        let src = self.sources[action.detection];
        let world_from_obj = self.pile.pose(src);
        // The part in the hand: what the gripper does to the believed pose it does to the true.
        let held =
            |release: &Pose| release * action.world_from_obj_believed.inverse() * world_from_obj;
        let release = match action.kind {
            ActionKind::Insert => {
                let correct = insertion_correct(
                    belief,
                    &(self.cam_from_world * world_from_obj),
                    &self.grid,
                    &self.frame,
                );
                let caught = !correct
                    && self
                        .config
                        .in_hand_check
                        .is_some_and(|rate| self.check_rng.random::<f32>() < rate);
                if !caught {
                    self.pile.remove(src);
                    return self.settle(StepResult::Inserted { correct });
                }
                let turn = gripper_turn(&mut self.rng);
                let here = self.geometry().grasp_point(&action.world_from_obj_believed);
                let release = Release {
                    rotation: turn,
                    to: here.xy(),
                    drop_mm: CAUGHT_DROP_MM,
                };
                self.geometry().release_pose(
                    &action.world_from_obj_believed,
                    &release,
                    &obs.view(),
                    &self.config.gripper,
                    self.config.bin.inner_mm,
                )
            }
            _ => action.release.expect("a re-orientation has a release pose"),
        };
        let release = self.placement_error(&release);
        self.pile.place(src, &held(&release));
        let mut executed = self.settle(match action.kind {
            ActionKind::Insert => StepResult::Caught,
            ActionKind::Flip => StepResult::Flipped,
            ActionKind::Align
            | ActionKind::AlignReflection
            | ActionKind::Place
            | ActionKind::Recheck => StepResult::Aligned {
                insertable_now: false,
            },
        })?;
        // Whether an alignment worked is known once the part has come to rest.
        if let StepResult::Aligned { insertable_now } = &mut executed.result {
            *insertable_now = self.pile.contains(src)
                && self
                    .config
                    .insertability
                    .allows(&self.pile.pose(src), &self.frame);
        }
        Ok(executed)
    }

    /// Where a release really puts the part: `release` off by the placement error (about the
    /// grasp point).
    fn placement_error(&mut self, release: &Pose) -> Pose {
        let rng = &mut self.rng;
        let mut g = |sigma: f32| gaussian(rng, sigma);
        let shift = nalgebra::Vector3::new(g(PLACE_SIGMA_MM), g(PLACE_SIGMA_MM), 0.0);
        let sd = PLACE_SIGMA_DEG.to_radians();
        let rotation =
            UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(g(sd), g(sd), g(sd)));
        let at = self.geometry().grasp_point(release);
        nalgebra::Translation3::from(shift) * Pose::rotation_wrt_point(rotation, at) * release
    }

    /// Lets the pile settle after an action that ended in `result`; parts that fell out of the
    /// bin are gone.
    fn settle(&mut self, result: StepResult) -> Result<Executed, CellError> {
        let (physics_steps, settled) = settle_pile(&mut self.pile, MAX_STEPS)?;
        self.remove_fallen();
        Ok(Executed {
            result,
            physics_steps,
            settled,
        })
    }

    /// Parts that left the bin (a flip that bounced out) are gone from the cell.
    fn remove_fallen(&mut self) {
        for i in self.pile.present() {
            if !self.pile.in_bin(i, &self.pile.pose(i)) {
                self.pile.remove(i);
                self.fell_out += 1;
            }
        }
    }

    /// The step's picture: the observed depth with the chosen part's believed outline, coloured
    /// by what happened (`record`: the step's result, number and the share seen).
    pub fn panel(&self, obs: &Observation, action: &Action, record: &StepRecord) -> Panel {
        let cam = &self.config.camera;
        let cam_from_obj = self.cam_from_world * action.world_from_obj_believed;
        let outline = coverage(
            &self.object.mesh,
            &cam_from_obj,
            &cam.intrinsics,
            cam.width,
            cam.height,
        );
        let crop = crate::picture::bin_crop(&self.config.bin, cam, &self.cam_from_world);
        let (colour, what) = crate::picture::describe(action, &record.result, record.seen);
        // The two fingers where they close, at the part's top.
        let g = self.geometry();
        let believed = &action.world_from_obj_believed;
        let c = g.grasp_point(believed);
        let top = g.z_range(believed).0;
        let (s, co) = action.heading.sin_cos();
        let out = g.radius_mm + self.config.gripper.finger_mm / 2.0;
        let fingers = [1.0, -1.0].map(|side| {
            let p = Point3::new(c.x + side * out * co, c.y + side * out * s, top);
            cam.intrinsics.project(&(self.cam_from_world * p))
        });
        panel(
            obs,
            crop,
            &outline,
            &fingers,
            colour,
            &format!("{}: {what}", record.step),
        )
    }
}

/// The judge of an insertion: the part truly at `cam_from_obj_true` is inserted rightly when
/// its ground-truth bin, about the axes the belief's candidates revolved about (the initial
/// pose's, or the model's refined ones), lies in what the belief decided (its reflection; for
/// the pose task also its revolution window). Under the task rule the fixture decides: the
/// true reflection is the decided one and the true revolution, unrounded, lies within the
/// tolerance of the commanded one (the decided window's centre). An uncertain belief is never
/// right to insert.
pub fn insertion_correct(
    belief: &Belief,
    cam_from_obj_true: &Pose,
    grid: &CandidateGrid,
    frame: &SymmetryFrame,
) -> bool {
    if let (Some(tolerance), Outcome::Certain(Decision::Pose { window })) =
        (belief.tolerance_deg, &belief.outcome)
    {
        let (reflection, twist_deg) =
            belief
                .halves
                .ground_truth_twist(grid, cam_from_obj_true, frame);
        let off = (twist_deg - window.centre_deg(grid)).rem_euclid(360.0);
        return reflection == window.reflection && off.min(360.0 - off) <= tolerance;
    }
    let truth = belief
        .halves
        .ground_truth_bin(grid, cam_from_obj_true, frame);
    belief
        .outcome
        .is_correct(truth, grid.revolutions())
        .unwrap_or(false)
}

fn failed(why: &str) -> StepResult {
    StepResult::Failed { why: why.into() }
}

/// A strategy on a scorer's beliefs, by the name the table gives it.
pub struct Contender<'a> {
    pub name: String,
    pub strategy: StrategyKind,
    pub scorer: Scorer<'a>,
}

/// Runs a contender's strategy on its scorer's beliefs in the cell until `config.insertions` correct
/// insertions, the grasp budget, or an empty bin; the episode takes its name. `on_step` sees
/// the episode after every step (its last step just recorded: for a progress bar), and that
/// step's panel when `pictures`.
pub fn run_episode(
    object: &SynthObject,
    config: CellConfig,
    contender: &Contender,
    seed: u64,
    pictures: bool,
    mut on_step: impl FnMut(&Episode, Option<Panel>),
) -> Result<Episode, CellError> {
    let started = Instant::now();
    let scorer = &contender.scorer;
    let mut cell = Cell::new(object, config, scorer.grid(), seed)?;
    let mut strategy = Strategy::new(
        contender.strategy,
        config.insertability,
        config.gripper,
        seed ^ STRATEGY_STREAM,
    )
    .with_recheck_below(config.recheck_below)
    .with_min_seen(config.min_seen);
    let mut ep = Episode {
        seed,
        strategy: contender.name.clone(),
        grasps: 0,
        correct: 0,
        incorrect: 0,
        failures: 0,
        inserts: 0,
        aligns: 0,
        align_reflections: 0,
        places: 0,
        flips: 0,
        rechecks: 0,
        caught: 0,
        aligned_insertable: 0,
        fell_out: 0,
        stop: Stop::Budget,
        seconds: 0.0,
        steps: Vec::new(),
    };
    while ep.correct < config.insertions && ep.grasps < config.grasp_budget {
        let t = Instant::now();
        let obs = cell.observe()?;
        let beliefs = obs
            .detections
            .iter()
            .enumerate()
            .map(|(d, det)| {
                let seed = case_seed(seed, ep.grasps as u32, 0, d, 0);
                scorer.believe(&obs.cloud, &det.cam_from_obj_init, &cell.frame, seed)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let geometry = cell.geometry();
        let Some(action) = strategy.choose(&obs, &beliefs, &geometry, config.bin.inner_mm) else {
            ep.stop = Stop::Empty;
            break;
        };
        let belief = &beliefs[action.detection];
        let seen = obs.seen_share(action.detection, &object.mesh, &belief.cam_from_obj);
        let Executed {
            result,
            physics_steps,
            settled,
        } = cell.execute(&action, &obs, belief)?;
        let succeeded = !matches!(result, StepResult::Failed { .. });
        strategy.grasp_done(&action, &cell.geometry(), succeeded);
        let record = StepRecord {
            step: ep.grasps + 1,
            action: action.kind,
            detection: action.detection,
            confidence: action.confidence,
            seen,
            certain: belief.is_certain(),
            detections: obs.detections.len(),
            certain_detections: beliefs.iter().filter(|b| b.is_certain()).count(),
            result,
            parts_left: cell.parts_left(),
            fell_out: cell.fell_out,
            physics_steps,
            settled,
            seconds: t.elapsed().as_secs_f64(),
        };
        let picture = pictures.then(|| cell.panel(&obs, &action, &record));
        ep.count(record);
        on_step(&ep, picture);
        if cell.parts_left() == 0 {
            ep.stop = Stop::Empty;
            break;
        }
    }
    if ep.correct >= config.insertions {
        ep.stop = Stop::Done;
    }
    ep.fell_out = cell.fell_out;
    ep.seconds = started.elapsed().as_secs_f64();
    Ok(ep)
}

/// Lets `pile` settle: a pile still creeping after `max_steps` gets as many more; one that creeps
/// on (rapier's resting contacts can: a part tilting a few degrees over seconds) is left as it
/// is, which is what a real cell would image. Returns the physics steps taken and whether it
/// settled.
pub fn settle_pile(pile: &mut Pile, max_steps: usize) -> Result<(usize, bool), CellError> {
    let mut steps = 0;
    for _ in 0..2 {
        match pile.settle(0, max_steps, 0) {
            Ok(rest) => return Ok((steps + rest.steps, true)),
            Err(opde_synth::SynthError::Unsettled { .. }) => steps += max_steps,
            Err(e) => return Err(e.into()),
        }
    }
    Ok((steps, false))
}
