//! Raw command-line arguments (clap). Each command turns them into validated settings once.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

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
}

#[derive(Debug, Args)]
pub struct ObjectArgs {
    /// The part's mesh (.stl, .ply, .obj, in mm) or a built-in part: builtin:object-1 (screw-like),
    /// builtin:object-2 (cylinder with one square recess), builtin:shaft.
    pub mesh: String,
    /// Symmetry axis: auto (principal axis of the surface inertia, refined so that rotating the
    /// surface about it moves it least; or a BOP models_info.json
    /// continuous symmetry beside an obj_NNNNNN.ply), x, y, z, or a direction X,Y,Z in the
    /// mesh's frame.
    #[arg(long, default_value = "auto")]
    pub axis: String,
    /// Number of farthest-point-sampled keypoints.
    #[arg(long, default_value_t = 32)]
    pub keypoints: usize,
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
    /// The part: builtin:object-1, builtin:object-2, builtin:shaft, or a mesh file in mm.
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
    /// Noise of the test split: default (Zivid-like) or none. Train scenes are written without
    /// noise (the trainer adds it on the fly) unless --train-noise default.
    #[arg(long, default_value = "default")]
    pub noise: String,
    /// Noise of the train split: none or default.
    #[arg(long, default_value = "none")]
    pub train_noise: String,
    /// Share of scenes (the last ones) that go to test/.
    #[arg(long, default_value_t = 0.1)]
    pub test_fraction: f32,
    /// Bin interior W×D×H in mm.
    #[arg(long, default_value = "200x150x80")]
    pub bin: String,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}
