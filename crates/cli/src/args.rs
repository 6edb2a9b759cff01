//! Raw command-line arguments (clap). Each command turns them into validated settings once.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use opde_api::calibrate::{EnvelopeShares, Targets};
use opde_geom::PoseNoise;

#[derive(Debug, Parser)]
#[command(
    name = "opde",
    version,
    about = "Revolution and reflection uncertainty for rotationally symmetric parts in 3D point clouds",
    long_about = "opde estimates, for a rotationally symmetric part seen in a colourless point cloud, the \
probability of each revolution (rotation about its axis) and reflection (which end is which) given an \
initial pose, and decides whether the pose is certain enough to act on. All lengths are millimetres; \
camera frames follow OpenCV (x right, y down, z forward)."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Onboard a part: find its symmetry axis, radius and keypoints and write an object spec.
    Object(ObjectArgs),
    /// Describe a point cloud, depth image or mesh file: counts, normals, bounds, units check.
    Info(InfoArgs),
    /// Generate a synthetic BOP dataset: parts dropped into a bin, seen by a simulated depth camera.
    Synth(SynthArgs),
    /// Score every revolution and reflection of initial poses in a cloud and decide: act or re-orient.
    Predict(PredictArgs),
    /// Coverage and precision of a model on a BOP split (the paper's Table I).
    Eval(EvalArgs),
    /// Fit a model's temperature on a held-out split so its probabilities are honest (written
    /// into its model.json); prints coverage and precision before and after.
    Calibrate(CalibrateArgs),
    /// Train a model for one part on a BOP dataset (InfoNCE over the candidate grid, Adam).
    Train(TrainArgs),
    /// Onboard a part end to end: object spec → synthetic data (train, val, cal) → training →
    /// temperatures and certified thresholds → evaluation on fresh test scenes → report.
    /// Resumable: rerun the same command to continue where it stopped.
    Onboard(OnboardArgs),
    /// A fresh simulated bin of object-2 (or a model's own part), a pose estimator's errors,
    /// the model's decisions per part, and plots: opde end to end in one command.
    Demo(DemoArgs),
    /// The bin-picking cell, simulated: the paper's strategy (insert the most certain insertable
    /// part, align a certain one, flip when nothing is certain) against the previous system
    /// that inserts the estimator's pose as it is, over many seeded bins; the paper's table.
    Cell(CellArgs),
    /// A resident HTTP/JSON service: models loaded once, POST /v1/predict answers what
    /// `opde predict --json` prints; a bounded worker pool and queue (503 beyond), limits, an
    /// optional bearer token, /metrics, /healthz; SIGTERM finishes the requests in flight.
    Serve(ServeArgs),
    /// The network's speed on this machine: per repetition and stage (encoder, aggregator,
    /// head; the input stage; or a training step), in the layout of the PyTorch reference so
    /// that the two can be compared side by side.
    Bench(BenchArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchMode {
    /// One forward pass over the 720 candidates.
    Infer,
    /// One training step (forward, backward, Adam) at --candidates candidates.
    Train,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchImpl {
    /// What `opde predict` and `opde train` run on the CPU: the plain-Rust forward pass, and
    /// for a training step its hand-written backward pass (then burn's Adam).
    Opde,
    /// burn's tensor forward pass and, for a training step, its autodiff (the path of a GPU
    /// device).
    Burn,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// The model config: cpu or paper.
    #[arg(long, default_value = "cpu")]
    pub config: String,
    #[arg(long, value_enum, default_value = "infer")]
    pub mode: BenchMode,
    #[arg(long = "backend", value_enum, default_value = "opde")]
    pub backend: BenchImpl,
    /// Worker threads (the comparison with PyTorch uses 1 on both sides).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed repetitions.
    #[arg(long, default_value_t = 20)]
    pub reps: usize,
    /// Untimed repetitions first.
    #[arg(long, default_value_t = 3)]
    pub warmup: usize,
    /// Candidates per training step (--mode train).
    #[arg(long, default_value_t = 128)]
    pub candidates: usize,
    /// One JSON line of per-repetition times (ms), as the PyTorch reference prints.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct CellArgs {
    /// The part: builtin:object-1, builtin:object-2 or an object spec (.json).
    #[arg(long, default_value = "builtin:object-1")]
    pub part: String,
    /// Model folder (default for a built-in part: the shipped models/NAME).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The task an insertion needs: reflection, pose (reflection and revolution within
    /// --window-deg) or task:N (a fixture of ±N° of revolution: act when the probability the
    /// insertion fails is at most the certified ε). Default: pose for object-2, else reflection.
    #[arg(long, visible_alias = "policy")]
    pub task: Option<String>,
    /// Certainty threshold; by default the model's certified threshold for the task (an
    /// uncertified task decides nothing, so the strategy only flips). Named in the header.
    #[arg(long)]
    pub tau: Option<f32>,
    /// Window of the pose task, degrees.
    #[arg(long, default_value_t = opde_eval::DEFAULT_WINDOW_DEG)]
    pub window_deg: f32,
    /// Strategies to run: both (distribution and baseline), all, or a comma list of
    /// distribution (opde's, beyond act / re-orient), paper (opde's under the paper's strategy),
    /// baseline (the estimator's pose as it is), baseline+check (with the in-hand check).
    #[arg(long, default_value = "both")]
    pub strategy: String,
    /// Give the baseline the previous system's in-hand check, catching this share of the wrong
    /// poses (1: every one): a second camera sees the part in the hand and a caught one is
    /// dropped back (one grasp and one in-hand image spent). `--in-hand-check` alone: 1; also
    /// the rate of `baseline+check`.
    #[arg(long, num_args = 0..=1, default_missing_value = "1")]
    pub in_hand_check: Option<f32>,
    /// The distribution strategy's recheck level: a part certain for the task and insertable
    /// whose mass is below this is not inserted where it lies but set down on the open floor,
    /// turned 90° about the vertical, and looked at again (one grasp more); a part the strategy
    /// set down is inserted at the certified threshold. 0: every certain part is inserted where
    /// it lies (the default). A level at or below τ does nothing. 0.97 kept object-2's tuning
    /// bins within 19 grasps per bin; what it costs and catches: docs/cell.md, "The recheck".
    #[arg(long, default_value_t = opde_api::cell::DEFAULT_RECHECK_BELOW)]
    pub recheck_below: f32,
    /// The distribution strategy's least seen share: a part certain for the task and
    /// insertable of which the camera sees less than this (its detection's pixels against the
    /// silhouette of the pose it is believed in: a neighbour lies over part of it) is not
    /// inserted where it lies but set down on the open floor, turned 90° about the vertical,
    /// and inserted from a later view that sees enough of it. 0: none is. The default cost
    /// object-2's tuning bins no grasp; why and what it caught: docs/cell.md, "The seen share".
    #[arg(long, default_value_t = opde_api::cell::DEFAULT_MIN_SEEN)]
    pub min_seen: f32,
    /// Bins (episodes) per strategy; bin i uses seed --first-seed + i, the same for both.
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// Seed of the first bin.
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Parts dropped into each bin (enough that the baseline, wrong on about half, can reach K).
    #[arg(long, default_value_t = 30)]
    pub parts: usize,
    /// Correct insertions an episode stops after (K).
    #[arg(long, default_value_t = 10)]
    pub insertions: usize,
    /// Grasps an episode stops after at the latest (default 4 × K).
    #[arg(long)]
    pub grasp_budget: Option<usize>,
    /// The estimator's rate of swapped ends (default 0.5: the symmetric body cannot tell them
    /// apart; the paper measured 0.864 for its object-1 estimator and 0.538 for object-2).
    #[arg(long)]
    pub wrong_reflection: Option<f32>,
    /// The estimator's rate of a revolution locked onto the truth (else uniform; default 1 −
    /// the wrong-reflection rate).
    #[arg(long)]
    pub revolution_right: Option<f32>,
    /// σ of a locked revolution's error, degrees.
    #[arg(long, default_value_t = 3.0)]
    pub revolution_sigma: f32,
    /// Poses the gripper inserts from: lying:DEG (axis within DEG of horizontal) or
    /// upright:DEG (axis within DEG of vertical, decided face up). Default by shape: lying:30
    /// for a part longer than its diameter, else upright:20.
    #[arg(long)]
    pub insertable: Option<String>,
    /// Parts seen less than this share of their pixels are not detected.
    #[arg(long, default_value_t = 0.5)]
    pub min_visib: f32,
    /// Folder for the pictures (one strip per strategy: the bin before each step of the first
    /// --pictures bins) and summary.json.
    #[arg(long, default_value = "opde-cell")]
    pub out: PathBuf,
    /// Bins per strategy drawn as a strip.
    #[arg(long, default_value_t = 1)]
    pub pictures: u64,
    /// Write every step of every episode here as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct OnboardArgs {
    /// The part's mesh (.stl, .ply, .obj; in mm unless --scale) or builtin:NAME.
    pub mesh: String,
    /// Folder for everything: object.json, data/, run/, model/, test-data/, report.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Minutes of training (wall clock, one process); 0: no training, the part's geometry alone
    /// scores (certified decisions in minutes). With a budget both scorers are certified and the
    /// one deciding more cal cases is shipped.
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// Training scenes (one bin drop and depth image each).
    #[arg(long, default_value_t = 200)]
    pub scenes: u32,
    /// Validation scenes (checkpoint choice and the temperatures).
    #[arg(long, default_value_t = 30)]
    pub val_scenes: u32,
    /// Calibration scenes, for certifying the thresholds (≈ 20 cases each with the default
    /// bins; 299 decisions all right certify 99 %).
    #[arg(long, default_value_t = 150)]
    pub cal_scenes: u32,
    /// Fresh test scenes (another seed), read only after the thresholds are frozen.
    #[arg(long, default_value_t = 100)]
    pub test_scenes: u32,
    /// Rules to certify and evaluate: reflection, pose, task:N, ends-alike, N-fold,
    /// N-fold+reflection [default: the part's own, from the object stage: ends-alike when its
    /// ends look alike (the flip test), reflection,N-fold for an n-fold part, else
    /// reflection,pose].
    #[arg(long, value_delimiter = ',')]
    pub rules: Vec<String>,
    /// Precision the certified rules must reach (95 % confidence); per rule as for calibrate,
    /// e.g. `pose=0.995,reflection=0.99`.
    #[arg(long, default_value = "0.99")]
    pub target: Targets,
    /// Symmetry axis, as for opde object: auto, x, y, z or X,Y,Z.
    #[arg(long, default_value = "auto")]
    pub axis: String,
    /// Keypoints on the revolution cue, as for opde object.
    #[arg(long, default_value_t = 0)]
    pub cue_keypoints: usize,
    /// Millimetres per mesh unit (1000 for a mesh in metres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Seed of the data and the training (test scenes use seed + 1000).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Model folder (default: the shipped models/object-2 of this repository).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The part in the bin, the model's own: builtin:NAME, a mesh, or an object spec (.json;
    /// for a model made by `opde onboard … --out DIR`, DIR/object.json).
    #[arg(long, default_value = opde_api::demo::PART)]
    pub part: String,
    /// Seed of the bin, the camera, the sensor noise and the initial-pose errors.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Copies dropped into the bin.
    #[arg(long, default_value_t = 20)]
    pub instances: usize,
    /// Parts seen less than this share of their pixels are listed but not judged.
    #[arg(long, default_value_t = 0.5)]
    pub min_visib: f32,
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// Folder for the plots (created).
    #[arg(long, default_value = "opde-demo")]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// BOP dataset (models/, train/, test/, val/), e.g. from `opde synth`; train/ is noise-free
    /// and noise is added here; val/ (written once with noise) is the validation split, or the
    /// first instances of test/ when the dataset has no val/ (a warning says so).
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: run.json, last/ and best/ models, loss.csv, loss.png, validation.md.
    #[arg(long)]
    pub out: PathBuf,
    /// The part, checked against the dataset's models/opde_objects.json: an object spec (.json),
    /// builtin:NAME, or a mesh. A spec of the same part (same mesh and axis) is used as given,
    /// e.g. one from `opde object builtin:object-2 --cue-keypoints 16`. Default: the
    /// dataset's spec.
    #[arg(long)]
    pub object: Option<String>,
    /// Object of the dataset (default: its only object).
    #[arg(long)]
    pub obj_id: Option<u32>,
    /// Model config: cpu (N 1024, static-graph DGCNN, f 128, key width 32) or paper (N 4096, DGCNN, f 512, key width 64).
    #[arg(long, default_value = "cpu")]
    pub config: String,
    /// Ablation: without the spatial term h_x (the paper's Table III).
    #[arg(long)]
    pub no_offsets: bool,
    /// Ablation: without the feature term h_f.
    #[arg(long)]
    pub no_features: bool,
    /// Revolve the candidates about each reflection half's refined axis (docs/refinement.md):
    /// the part's body goes into the model, the pool refines --axis-draws initial poses per view.
    /// The spec's axis must be the part's true one to within a few hundredths of a millimetre
    /// (built-in parts have it; a spec 0.15 mm off makes most fits fail). With --init-from: the
    /// model's network, now refining.
    #[arg(long)]
    pub refine_axis: bool,
    /// No training: --out becomes a model folder that scores by the part's geometry alone
    /// (refined axes, the evidence; no network, no weights), made in seconds. Calibrate and
    /// certify it with `opde calibrate --model OUT --data DATA` (docs/onboarding.md).
    #[arg(long)]
    pub geometry_only: bool,
    /// Initial poses refined per training view (with --refine-axis); each sample turns one by a
    /// random flip and revolution.
    #[arg(long, default_value_t = 8)]
    pub axis_draws: u32,
    /// Width of the keypoint vectors h_x, h_f, ĥ, overriding the config's (cpu 32, paper 64).
    #[arg(long)]
    pub key_width: Option<usize>,
    /// Stop after this many minutes of training in this session.
    #[arg(long, conflicts_with = "steps")]
    pub minutes: Option<f64>,
    /// Stop when the run reaches this many steps in total.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Continue the run in --out from its last checkpoint (its run.json settings are kept).
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Peak learning rate of Adam (the paper: 1e-4).
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Warm-up steps to the peak learning rate.
    #[arg(long, default_value_t = 0)]
    pub warmup: u64,
    /// Cosine decay of the learning rate to --lr-floor × lr at this step (0: constant).
    #[arg(long, default_value_t = 0)]
    pub decay_steps: u64,
    #[arg(long, default_value_t = 0.1)]
    pub lr_floor: f64,
    /// Samples per step.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Candidates scored per sample in training (the true one, its neighbours, the flipped one,
    /// random others); 720 = the whole grid, as the paper.
    #[arg(long, default_value_t = 720)]
    pub candidates: usize,
    /// Weight of the dense auxiliary loss (0: InfoNCE alone, as the paper): every crop point on
    /// the part also regresses where it sits on the part (axial coordinate, azimuth).
    #[arg(long, default_value_t = 0.0)]
    pub aux_weight: f32,
    /// Revolution offsets (bins, both signs) of the near negatives every sample scores besides
    /// the random ones, comma-separated (e.g. 1,2,4,8,12,16,24,32 to also teach the 15° window's
    /// shoulders).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub near_negatives: Vec<u32>,
    /// The error added to the truth to make each sample's initial pose: σ of translation per
    /// axis (mm), tilt and twist (degrees); the paper's 1 mm, 3°, 0.5° by default. The model
    /// learns to be as unsure as this noise makes it: match it to the estimator it will serve.
    #[arg(long, value_parser = parse_pose_noise, default_value = "1,3,0.5")]
    pub pose_noise: PoseNoise,
    /// Train on the plain sampled softmax: without the logQ shift of the random negatives' logits
    /// that makes the sub-sampled loss estimate the whole grid's (runs before it: under-confident
    /// models).
    #[arg(long)]
    pub no_sampling_correction: bool,
    /// Start from this model folder's weights (e.g. models/object-2) instead of random ones: a
    /// fine-tune with a fresh optimiser and this run's schedule. The model config comes from its
    /// model.json (with --refine-axis: the same network, now refining the axis); its part must
    /// be the dataset's mesh, in the same frame or not (a v3 model of a built-in part, made
    /// before its exact axis, fine-tunes into the new one).
    #[arg(long, conflicts_with_all = ["resume", "config", "key_width", "no_offsets", "no_features"])]
    pub init_from: Option<PathBuf>,
    /// Noisy copies of each training image in the pool.
    #[arg(long, default_value_t = 2)]
    pub variants: u32,
    /// Validation instances (the first of the val split), scored on the whole grid.
    #[arg(long, default_value_t = 200)]
    pub val_cases: usize,
    /// Validate and save a checkpoint every this many steps.
    #[arg(long, default_value_t = 500)]
    pub validate_every: u64,
    /// Skip training instances seen less than this share of their pixels.
    #[arg(long, default_value_t = 0.5)]
    pub min_visib: f32,
    /// Where the network runs: cpu (or gpu, in a build with the wgpu feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Worker threads for the pool, the steps' matrix products and validation (default: all
    /// cores). Where the cores are hyper-threads of fewer physical ones, 1 can be faster: on the
    /// 2-vCPU development machine a cpu-config step at 128 candidates takes 34 ms with 1 and
    /// 60 ms with 2 (docs/training.md).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The decision rule, shared by predict and eval.
#[derive(Debug, Args)]
pub struct PolicyArgs {
    /// Decision rule: reflection (which end is which), pose (reflection and revolution within a
    /// window), task:N, ends-alike (the revolution up to the flip twin of a part whose ends look
    /// alike), N-fold or N-fold+reflection (e.g. 4-fold for a part with 4 equal cues).
    #[arg(long, default_value = "pose")]
    pub policy: String,
    /// Certainty threshold τ: the rule's mass must reach it. By default the model's certified
    /// threshold for the rule (`opde calibrate` with a cal/ split); a rule that could not be
    /// certified decides nothing, and a model without certification decides at 0.99. Giving τ
    /// overrides the certificate (the header says so).
    #[arg(long)]
    pub tau: Option<f32>,
    /// Window w of the pose and n-fold rules, degrees.
    #[arg(long, default_value_t = opde_eval::DEFAULT_WINDOW_DEG)]
    pub window_deg: f32,
}

#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Model folder (model.json + model.safetensors; no weights for a geometry-only model), as written by training or onboarding; e.g. models/object-2.
    #[arg(long)]
    pub model: PathBuf,
    /// The scene cloud in the camera frame, mm (.ply, .pcd, .npy, or a depth .png with --intrinsics).
    #[arg(long, conflicts_with = "bop", required_unless_present = "bop")]
    pub cloud: Option<PathBuf>,
    /// Intrinsics for a depth-image --cloud: BOP {cam_K, depth_scale} or {camera_mat}.
    #[arg(long, requires = "cloud")]
    pub intrinsics: Option<PathBuf>,
    /// mm per depth unit of a depth-image --cloud.
    #[arg(long, requires = "cloud")]
    pub depth_scale: Option<f32>,
    /// A BOP scene folder (the one holding scene_camera.json); the cloud is its depth image --image.
    #[arg(long, requires = "image")]
    pub bop: Option<PathBuf>,
    /// Image id within --bop (also picks the image in a scene_gt.json-style --poses file).
    #[arg(long)]
    pub image: Option<u32>,
    /// Initial poses (mm): a list of {cam_R_m2c, cam_t_m2c} or {cam_from_obj: 4×4}, or a
    /// scene_gt.json-style map of such lists by image id.
    #[arg(long)]
    pub poses: PathBuf,
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// Write the distribution plot here (.png or .svg); with several poses, -NNN is added to the name.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print everything as JSON (including the 2 × 360 probabilities) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Print the time of each stage (load, crop + normals, axis refinement, encoder, nearest neighbours, aggregator, head, geometric evidence).
    #[arg(long)]
    pub timings: bool,
    /// Where the network runs: cpu (or gpu, in a build with the wgpu feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Seed of the crop's resampling (the same seed gives the same answer).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model folder (model.json + model.safetensors; no weights for a geometry-only model).
    #[arg(long)]
    pub model: PathBuf,
    /// BOP dataset folder (models/, train/, test/), e.g. as written by `opde synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// Split to evaluate.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Object to evaluate (default: the dataset's only object).
    #[arg(long)]
    pub obj_id: Option<u32>,
    /// Instances seen less than this share of their pixels are skipped.
    #[arg(long, default_value_t = 0.5)]
    pub min_visib: f32,
    /// Initial poses per instance (each a random reflection and revolution plus the paper's noise).
    #[arg(long, default_value_t = 1)]
    pub poses_per_instance: u32,
    /// Evaluate at most this many instances (all by default).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Certainty threshold τ of every rule, overriding the model's certified thresholds (by
    /// default each rule decides at its certified τ, and a rule that could not be certified
    /// decides nothing; a model without certification decides at 0.99).
    #[arg(long)]
    pub tau: Option<f32>,
    /// Window w of the pose rule, degrees.
    #[arg(long, default_value_t = opde_eval::DEFAULT_WINDOW_DEG)]
    pub window_deg: f32,
    /// Extra rules to tabulate, e.g. 4-fold (the model's certified n-fold and ends-alike rules
    /// are tabulated without it).
    #[arg(long)]
    pub also: Vec<String>,
    /// Write, for every certain decision that is wrong, its Fig. 1 plot, its crop (PLY, camera
    /// frame, mm) and its case (initial and true pose) into this folder; with --shift, the
    /// pose conditions' (the condition in the file name; a decoy has no true bin of its own).
    #[arg(long)]
    pub dump_wrong: Option<PathBuf>,
    /// Run the shift suite instead (docs/robustness.md): comma-separated conditions noise-xK
    /// (the --pose-noise σ times K), heavy-tails, decoy-turned, decoy-beside, decoy-off-part, or
    /// all; one table of decisions, wrong ones and precision per condition and rule.
    #[arg(long, value_delimiter = ',')]
    pub shift: Vec<String>,
    /// With --shift: every case's measures (refinement, crop) and decisions, one CSV row each.
    #[arg(long, requires = "shift")]
    pub cases_csv: Option<PathBuf>,
    /// The initial poses' error: σ of translation per axis (mm), tilt and twist (degrees); the
    /// paper's 1 mm, 3°, 0.5° by default. Set it to your pose estimator's to see its coverage.
    #[arg(long, value_parser = parse_pose_noise, default_value = "1,3,0.5")]
    pub pose_noise: PoseNoise,
    /// Seed of the initial poses and the crops.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the table as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the table as Markdown here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Also tabulate by view: the part's axis to the view ray (end-on under 20°, oblique,
    /// side-on over 70°) and, for a model with the geometric evidence, whether the crop shows
    /// the cue (at least 10 points only the cue explains, about the truth).
    #[arg(long)]
    pub by_view: bool,
    /// Also tabulate each rule's coverage and wrong decisions against τ (0.5 … 0.999): what a
    /// stricter or looser threshold would decide, certified or not.
    #[arg(long)]
    pub tau_sweep: bool,
    /// Where the network runs: cpu (or gpu, in a build with the wgpu feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Model folder (model.json + model.safetensors, or a geometry-only one); its model.json gets the temperatures and
    /// the certified thresholds.
    #[arg(long)]
    pub model: PathBuf,
    /// BOP dataset folder holding the held-out splits (`opde synth --val-scenes N --cal-scenes M`).
    #[arg(long)]
    pub data: PathBuf,
    /// Split the temperatures are fitted on (the one training chose its checkpoint on is fine).
    #[arg(long, default_value = "val")]
    pub split: String,
    /// Split the decision thresholds are certified on: held out from training, checkpoint
    /// choice, temperature fitting and test. Without it (no such folder) only the temperatures
    /// are fitted, and every rule stays uncertified.
    #[arg(long, default_value = "cal")]
    pub cal_split: String,
    /// Keep the model's temperatures and certify only (for a model whose fitting data is gone).
    #[arg(long)]
    pub keep_temperatures: bool,
    /// The geometric evidence term (docs/evidence.md): `with` adds every candidate's
    /// log-likelihood of the crop under the posed mesh to the network's logits, its weight
    /// fitted here with the temperatures (the dataset's mesh goes into the model folder as
    /// part.ply); `only` scores by the evidence alone (the geometric reference); `none` the
    /// network alone. Default: what the model does now.
    #[arg(long, value_enum)]
    pub evidence: Option<EvidenceMode>,
    /// With `--evidence with`: whether the evidence also weighs the two reflection halves.
    /// `none` (default): the network alone decides the reflection, the evidence the revolution
    /// within each half. `fit`: the halves' weight is searched too (the smallest within one
    /// standard error of the lowest −ln p(true reflection)); it can raise the reflection's
    /// coverage at 99 % but make its most confident decisions less sure (docs/evidence.md).
    #[arg(long, value_enum, default_value_t = ReflectionEvidence::None)]
    pub reflection_evidence: ReflectionEvidence,
    /// Precision the certified rules must reach, with confidence 1 − α; 0.995 for the stricter
    /// cells (zero errors then need ≥ 598 decisions, 299 at 0.99). Per rule too:
    /// `pose=0.995,reflection=0.99`, or `0.99,pose=0.995` (the rest at the plain number).
    #[arg(long, default_value = "0.99")]
    pub target: Targets,
    /// Error level of the guarantee: the certified precision holds with probability ≥ 1 − α.
    #[arg(long, default_value_t = 0.05)]
    pub alpha: f64,
    /// The loosest threshold certification may pick: a decision whose own confidence is below
    /// it is re-oriented even when the set of decisions would still meet the target.
    #[arg(long, default_value_t = 0.9)]
    pub min_tau: f32,
    /// Rules to certify: reflection, pose, task:N, ends-alike, N-fold, N-fold+reflection (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "reflection,pose")]
    pub rules: Vec<String>,
    /// Window w of the windowed rules, degrees.
    #[arg(long, default_value_t = opde_eval::DEFAULT_WINDOW_DEG)]
    pub window_deg: f32,
    /// Scene-level bootstrap resamples of each certified bound (0: none).
    #[arg(long, default_value_t = 1000)]
    pub bootstrap: usize,
    /// The reliability diagram (PNG or SVG); default: reliability.png in the model folder
    /// (none with --dry-run).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Use at most this many instances per split (all by default).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Instances seen less than this share of their pixels are skipped.
    #[arg(long, default_value_t = 0.5)]
    pub min_visib: f32,
    /// Seed of the initial poses and the crops (one initial pose per instance).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The initial poses' error: σ of translation per axis (mm), tilt and twist (degrees); the
    /// paper's 1 mm, 3°, 0.5° by default. Certify with your pose estimator's: the thresholds
    /// hold for the error they were certified under.
    #[arg(long, value_parser = parse_pose_noise, default_value = "1,3,0.5")]
    pub pose_noise: PoseNoise,
    /// Also measure view-dependent temperatures (one pair per tercile of the crop's point
    /// count, fitted on --split) against the global pair on cal/: NLL, ECE and certified
    /// coverage, printed only (model.json keeps the global pair).
    #[arg(long)]
    pub view_temperatures: bool,
    /// The certificate's envelope: Q fits the gates on --split so that each lets through that
    /// share of its cases (the view pins the fitted axis at least that tightly; no more of the
    /// rays through the fitted part see behind it), and certifies the thresholds behind them;
    /// `position=Q,tilt=Q|none,support=Q|none,behind=Q|none,best-half=Q|none,pitch=Q|none,
    /// rms=Q|none` chooses each gate's share apart (a plain Q among them for position and
    /// behind; `tilt`: the view pins the fitted axis's direction at least that tightly;
    /// `support`: at least as many of the rays through each end of the fitted part meet its
    /// depth, a lower bound; both off unless named); the ends gate
    /// (the part's geometry must favour the end the network reads) is on unless `ends=none`,
    /// and the revolution gate (a decided window must hold the revolution the part's geometry
    /// reads inside its end bins) unless `revolution=none`; `none` for no gate
    /// (docs/robustness.md).
    #[arg(long, default_value = "0.97", value_parser = parse_envelope)]
    pub envelope: EnvelopeShare,
    /// Print the fit and the tables, but leave model.json as it is.
    #[arg(long)]
    pub dry_run: bool,
    /// Where the network runs: cpu (or gpu, in a build with the wgpu feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

#[derive(Debug, Args)]
pub struct ObjectArgs {
    /// The part's mesh (.stl, .ply, .obj, in mm) or a built-in part: builtin:object-1 (screw-like),
    /// builtin:object-2 (cylinder with one square recess), builtin:shaft.
    pub mesh: String,
    /// Symmetry axis: auto (a built-in part's exact axis, its z through the origin; a BOP
    /// models_info.json continuous symmetry beside an obj_NNNNNN.ply; else the principal axis
    /// of the surface inertia, refined so that rotating the surface about it moves it least),
    /// x, y, z, or a direction X,Y,Z in the mesh's frame (through the surface centroid).
    #[arg(long, default_value = "auto")]
    pub axis: String,
    /// Number of farthest-point-sampled keypoints.
    #[arg(long, default_value_t = 32)]
    pub keypoints: usize,
    /// Of the keypoints, this many farthest-point-sampled on the revolution cue (the surface
    /// that revolving about the axis moves off itself: a recess, a tack), the rest over the
    /// whole surface. 0: all spread evenly (a small cue then gets 1–2).
    #[arg(long, default_value_t = 0)]
    pub cue_keypoints: usize,
    /// Millimetres per mesh unit (1000 for a mesh in metres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Name stored in the spec (default: the file's stem).
    #[arg(long)]
    pub name: Option<String>,
    /// Write the object spec here (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the spec as JSON on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Also write the mesh (in mm) to this file: .stl or .ply.
    #[arg(long)]
    pub export: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// A cloud (.ply, .pcd, .npy), a 16-bit depth image (.png) or a mesh (.stl, .obj, .ply with faces).
    pub file: PathBuf,
    /// Camera intrinsics for a depth image: BOP {cam_K, depth_scale} or {camera_mat, image_size}.
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Millimetres per depth unit (overrides the intrinsics file; BOP default 1.0; the Zivid PNG 0.1).
    #[arg(long)]
    pub depth_scale: Option<f32>,
    /// Print JSON instead of the summary.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// The part: builtin:object-1, builtin:object-2, builtin:shaft, a mesh file in mm, or an
    /// object spec from `opde object --out` (.json: its axis, frame and keypoints are kept, so
    /// the frame you onboarded is the one every later command uses).
    #[arg(long, default_value = "builtin:object-2")]
    pub object: String,
    /// Number of scenes (one bin drop and one depth image each).
    #[arg(long, default_value_t = 20)]
    pub scenes: u32,
    /// Output folder (must not hold a dataset yet).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed: the same seed gives byte-identical output.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Camera preset: zivid (1944 × 1200, the real bin data's intrinsics) or small (640 × 480).
    #[arg(long, default_value = "zivid")]
    pub camera: String,
    /// Copies per scene: N or LO..HI (inclusive).
    #[arg(long, default_value = "5..30")]
    pub instances: String,
    /// Distractor blocks per scene (rendered, not annotated): N or LO..HI.
    #[arg(long, default_value = "0")]
    pub distractors: String,
    /// Noise of the test split: default (Zivid-like), none, xK (the default sensor K times as
    /// bad: Gaussian σ, edge drop-out, holes) or scale+P / scale-P (every depth P % too far /
    /// near, the poses as annotated). Train scenes are written without noise (the trainer adds
    /// it on the fly) unless --train-noise default.
    #[arg(long, default_value = "default")]
    pub noise: String,
    /// Noise of the train split: none or default.
    #[arg(long, default_value = "none")]
    pub train_noise: String,
    /// Share of scenes (the last ones) that go to test/.
    #[arg(long, default_value_t = 0.1)]
    pub test_fraction: f32,
    /// Extra scenes written to val/ (noisy like test/): the held-out split that `opde train`
    /// validates on and `opde calibrate` fits the temperature on, so the test split stays unseen.
    /// The train and test scenes are the same with or without them.
    #[arg(long, default_value_t = 0)]
    pub val_scenes: u32,
    /// Extra scenes written to cal/ (noisy like test/), after the val ones: held out from
    /// training, checkpoint choice, temperature fitting and test, for certifying decision
    /// thresholds. The other splits are the same with or without them.
    #[arg(long, default_value_t = 0)]
    pub cal_scenes: u32,
    /// Bin interior W×D×H in mm.
    #[arg(long, default_value = "200x150x80")]
    pub bin: String,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// `--pose-noise MM,DEG,DEG`: the initial pose's error, σ of the translation per camera axis
/// (mm), of the tilt about each axis perpendicular to the symmetry axis and of the twist about
/// it (degrees).
pub fn parse_pose_noise(text: &str) -> Result<PoseNoise, String> {
    let v: Vec<f32> = text
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{text:?}: {e}; expected MM,DEG,DEG such as 1,3,0.5"))?;
    match v[..] {
        [t, tilt, twist] if v.iter().all(|x| x.is_finite() && *x >= 0.0) => Ok(PoseNoise {
            translation_mm: t,
            tilt_deg: tilt,
            twist_deg: twist,
        }),
        _ => Err(format!(
            "{text:?}: expected three non-negative numbers MM,DEG,DEG such as 1,3,0.5 (the paper's)"
        )),
    }
}

/// Whether `opde calibrate --evidence with` lets the evidence weigh the reflection halves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReflectionEvidence {
    /// The network alone weighs the halves (reflection weight 0).
    None,
    /// The halves' weight is fitted on the fitting split.
    Fit,
}

/// How `opde calibrate` sets a model's geometric evidence term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EvidenceMode {
    /// The network alone.
    None,
    /// The network's logits plus the weighted evidence.
    With,
    /// The evidence alone: the geometric reference.
    Only,
}

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// A model folder to serve (repeat for several); requests name it by its folder's name.
    #[arg(long = "model", required = true)]
    pub models: Vec<PathBuf>,
    /// Address to listen on; loopback unless you name another.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// A file whose one line is the token every endpoint but /healthz requires as
    /// `Authorization: Bearer TOKEN`.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Requests computed at once (each uses every core for its poses).
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Requests admitted to wait for a worker; beyond workers + queue, 503 with Retry-After.
    #[arg(long, default_value_t = 4)]
    pub queue: usize,
    /// Largest request body, MiB.
    #[arg(long, default_value_t = 64)]
    pub max_body_mib: usize,
    /// Most points a request's cloud may hold.
    #[arg(long, default_value_t = 5_000_000)]
    pub max_points: usize,
    /// Most initial poses per request.
    #[arg(long, default_value_t = 1000)]
    pub max_poses: usize,
    /// Seconds from admission to the answer before 504.
    #[arg(long, default_value_t = 60.0)]
    pub deadline_s: f64,
    /// Seconds a client may take to send its request's header, and again its body.
    #[arg(long, default_value_t = 10.0)]
    pub read_timeout_s: f64,
}

/// `--envelope Q|position=Q,behind=Q|none,…,ends=agree|none,revolution=agree|none`.
#[derive(Debug, Clone, Copy)]
pub struct EnvelopeShare(pub Option<EnvelopeShares>);

fn parse_envelope(s: &str) -> Result<EnvelopeShare, String> {
    EnvelopeShares::parse(s).map(EnvelopeShare)
}
