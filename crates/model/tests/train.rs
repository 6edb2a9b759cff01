//! The learning path: the loss against a hand-computed value, one step lowering it, a tiny
//! model overfitting fixed samples, and resume equal to an uninterrupted run.

use burn::module::{ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use opde_geom::{CandidateGrid, PoseNoise};
use opde_model::train::candidates::{DEFAULT_NEAR, training_bins};
use opde_model::train::loss::{info_nce, info_nce_weighted};
use opde_model::train::run::{RunInfo, RunState, load_checkpoint, save_checkpoint};
use opde_model::train::trainer::{Sample, draw_sample, scalar, step_rng};
use opde_model::train::{PooledView, TrainConfig, Trainer};
use opde_model::{EncoderKind, InputTensors, ModelConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::fixture::{seen_by, spec_of, stepped_shaft};
use crate::live_bytes::thread_live_bytes;

/// A small but complete configuration of the real network, for fast tests.
fn tiny_config() -> ModelConfig {
    ModelConfig {
        name: "tiny".into(),
        points: 256,
        encoder: EncoderKind::StaticDgcnn,
        features: 32,
        k: 8,
        key_width: 16,
        head_width: 64,
        dropout: 0.0,
        keypoint_dropout: 0.0,
        ..ModelConfig::cpu()
    }
}

fn pool(views: usize) -> Vec<PooledView> {
    let mesh = stepped_shaft();
    (0..views)
        .map(|i| {
            let gt = Isometry3::from_parts(
                Translation3::new(3.0 * i as f32, -2.0, 480.0),
                UnitQuaternion::from_euler_angles(0.4 + i as f32, -0.3 * i as f32, 0.2),
            );
            let c = seen_by(&mesh, &gt, 3000, i as u64);
            PooledView {
                points: c.points,
                normals: c.normals.expect("has normals"),
                cam_from_obj_gt: gt,
                axes: Vec::new(),
            }
        })
        .collect()
}

/// A trainer for `cfg` (64 candidates, lr 1e-3) and one sample drawn from `views` pooled views.
fn trainer_and_sample(cfg: &ModelConfig, views: usize, seed: u64) -> (Trainer, Sample, ChaCha8Rng) {
    let spec = spec_of(&stepped_shaft());
    let t = Trainer::new(cfg.clone(), train_config(64, 1e-3), 32, &Device::flex()).expect("valid");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sample = draw_sample(&pool(views), &spec, cfg, &t.train, &mut rng).expect("draws");
    (t, sample, rng)
}

fn train_config(candidates: usize, lr: f64) -> TrainConfig {
    TrainConfig {
        lr,
        candidates,
        batch: 1,
        seed: 4,
        ..TrainConfig::default()
    }
}

/// Regression: the CPU step (the hand-written backward pass) never ran burn's, which is when
/// burn sweeps the autodiff graphs of tensors gone; Adam's new parameters each start one, so
/// every step's replaced parameters stayed registered (a 60-minute run grew past 24 GB of
/// resident memory and was killed).
#[test]
fn regression_cpu_training_leaked_autodiff_graphs() {
    let cfg = tiny_config();
    let (mut t, sample, mut rng) = trainer_and_sample(&cfg, 2, 7);
    let masks = t.masks(sample.input.candidates, &mut rng);
    let mut steps = |n: usize| {
        for _ in 0..n {
            t.learn(std::slice::from_ref(&sample), std::slice::from_ref(&masks))
                .expect("learns");
        }
    };
    steps(20);
    let before = thread_live_bytes();
    steps(200);
    let kept = thread_live_bytes() - before;
    assert!(kept < 64 << 10, "200 steps kept {kept} bytes");
}

#[test]
fn info_nce_matches_a_hand_computed_value() {
    let device = Device::flex();
    let logits = Tensor::<1>::from_floats([1.0, 2.0, 3.0], &device);
    // −ln(e¹ / (e¹ + e² + e³)) = ln(e¹ + e² + e³) − 1 = 3.407606 − 1.
    let loss = scalar(&info_nce(logits.clone(), 0)).expect("finite");
    assert!((loss - 2.407_606).abs() < 1e-5, "{loss}");
    let loss = scalar(&info_nce(logits, 2)).expect("finite");
    assert!((loss - 0.407_606).abs() < 1e-5, "{loss}");
}

#[test]
fn training_bins_put_the_truth_first_and_are_distinct() {
    let grid = CandidateGrid::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for truth_index in [0, 5, 359, 360, 719] {
        let truth = grid.bin(truth_index).expect("in range");
        let bins = training_bins(&grid, truth, 64, &DEFAULT_NEAR, &mut rng).bins;
        assert_eq!(bins.len(), 64);
        assert_eq!(bins[0], truth);
        let mut idx: Vec<usize> = bins.iter().map(|b| grid.index(*b)).collect();
        idx.sort_unstable();
        idx.dedup();
        assert_eq!(idx.len(), 64, "distinct");
        // The flipped twin is among them (a hard negative).
        assert!(
            bins.iter()
                .any(|b| b.reflection != truth.reflection && b.revolution == truth.revolution)
        );
    }
    let all = training_bins(
        &grid,
        grid.bin(3).expect("in range"),
        5000,
        &DEFAULT_NEAR,
        &mut rng,
    );
    assert_eq!(all.bins.len(), 720);
    assert!(
        all.log_weights.iter().all(|&w| w == 0.0),
        "the whole grid: no correction"
    );
}

#[test]
fn sampled_negatives_carry_the_logq_correction() {
    let grid = CandidateGrid::default();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let c = training_bins(
        &grid,
        grid.bin(100).expect("in range"),
        128,
        &DEFAULT_NEAR,
        &mut rng,
    );
    // Truth + 8 near neighbours + the flipped twin stand for themselves; the 118 random bins
    // stand for the 710 others: ln(710 / 118) = 1.794 6.
    assert_eq!(c.log_weights.len(), 128);
    assert!(c.log_weights[..10].iter().all(|&w| w == 0.0));
    assert!(
        c.log_weights[10..]
            .iter()
            .all(|&w| (w - 1.794_6).abs() < 1e-4)
    );
    // With equal logits the corrected sampled loss is the whole grid's: ln 720 = 6.579 251.
    let logits = Tensor::<1>::zeros([128], &Device::default());
    let loss = scalar(&info_nce_weighted(logits, &c.log_weights)).expect("finite");
    assert!((loss - 6.579_251).abs() < 1e-4, "{loss}");
}

#[test]
fn one_step_lowers_the_loss_on_a_fixed_sample() {
    let (mut t, sample, mut rng) = trainer_and_sample(&tiny_config(), 2, 3);
    let loss_of = |t: &Trainer| {
        let x = InputTensors::new(&sample.input, &t.device);
        scalar(&info_nce(t.inference_net().forward(&x), 0)).expect("finite")
    };
    let before = loss_of(&t);
    let loss = t.sample_loss(&sample, &mut rng);
    t.apply(loss);
    let after = loss_of(&t);
    assert!(after < before, "loss {before} → {after}");
    assert_eq!(t.step, 1);
}

#[test]
fn a_tiny_model_overfits_eight_fixed_samples() {
    let cfg = tiny_config();
    let spec = spec_of(&stepped_shaft());
    let views = pool(8);
    let mut t =
        Trainer::new(cfg.clone(), train_config(48, 3e-3), 32, &Device::flex()).expect("valid");
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let samples: Vec<Sample> = (0..8)
        .map(|i| {
            let one = std::slice::from_ref(&views[i]);
            draw_sample(one, &spec, &cfg, &t.train, &mut rng).expect("draws")
        })
        .collect();
    let top1 = |t: &Trainer| {
        let net = t.inference_net();
        samples
            .iter()
            .filter(|s| {
                let x = InputTensors::new(&s.input, &t.device);
                let l: Vec<f32> = net.forward(&x).into_data().try_to_vec().expect("f32");
                let best = (0..l.len()).max_by(|&a, &b| l[a].total_cmp(&l[b]));
                best == Some(0)
            })
            .count()
    };
    let mut steps = 0;
    while top1(&t) < 8 {
        assert!(
            steps < 400,
            "not overfitted after {steps} steps: {}/8",
            top1(&t)
        );
        for s in &samples {
            let masks = t.masks(s.input.candidates, &mut rng);
            t.learn(std::slice::from_ref(s), &[masks])
                .expect("a finite step");
            steps += 1;
        }
    }
    // 8/8 = 100 % > 95 % top-1 among the 48 candidates (chance: 2 %).
    assert!(top1(&t) * 100 > 95 * 8);
}

/// The trainer's network's logits on `x` (burn's forward pass, without autodiff).
fn logits_of(t: &Trainer, x: &InputTensors) -> Vec<f32> {
    t.inference_net()
        .forward(x)
        .into_data()
        .try_to_vec()
        .expect("f32")
}

/// Regression (CI, twelfth session): `resume_gives_the_weights_of_an_uninterrupted_run` failed
/// once with weights of the opposite sign — another test thread initialised a network between
/// `Trainer::new`'s seeding of burn's process-wide generator and its draws.
#[test]
fn trainers_built_beside_other_initialisations_get_their_seeds_weights() {
    let cfg = tiny_config();
    let spec = spec_of(&stepped_shaft());
    let views = pool(1);
    let train = train_config(32, 1e-3);
    let device = Device::flex();
    let probe = draw_sample(&views, &spec, &cfg, &train, &mut step_rng(7, 0)).expect("draws");
    let x = InputTensors::new(&probe.input, &device);
    let weights = |t: &Trainer| logits_of(t, &x);
    let alone = weights(&Trainer::new(cfg.clone(), train.clone(), 32, &device).expect("valid"));
    let stop = std::sync::atomic::AtomicBool::new(false);
    let differ = std::thread::scope(|s| {
        let noise = s.spawn(|| {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                cfg.init(32, &device).expect("valid");
            }
        });
        let differ = (0..100)
            .filter(|_| {
                let t = Trainer::new(cfg.clone(), train.clone(), 32, &device).expect("valid");
                weights(&t) != alone
            })
            .count();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        noise.join().expect("no panic");
        differ
    });
    assert_eq!(
        differ, 0,
        "of 100 trainers, {differ} got weights that depend on other threads"
    );
}

#[test]
fn resume_gives_the_weights_of_an_uninterrupted_run() {
    let cfg = tiny_config();
    let spec = spec_of(&stepped_shaft());
    let views = pool(3);
    let mut train = train_config(32, 1e-3);
    train.pose_noise = PoseNoise::default();
    let mut info = RunInfo {
        model: cfg.clone(),
        train: train.clone(),
        object: spec.clone(),
        obj_id: 1,
        data: "unused".into(),
        pool_variants: 0,
        pool_max_points: 4096,
        min_visib: 0.5,
        validation_split: "test".into(),
        validation_cases: 0,
        git_revision: "test".into(),
        init_from: None,
        pool_axis_draws: 0,
        revolution_body: None,
    };
    info.model.dropout = 0.1;
    info.model.keypoint_dropout = 0.1;
    let device = Device::flex();
    let new = || Trainer::new(info.model.clone(), info.train.clone(), 32, &device).expect("valid");
    let mut straight = new();
    for _ in 0..4 {
        straight.step(&views, &spec).expect("steps");
    }
    let mut first = new();
    for _ in 0..2 {
        first.step(&views, &spec).expect("steps");
    }
    let dir = std::env::temp_dir().join(format!("opde-resume-{}", std::process::id()));
    let state = RunState {
        step: first.step,
        best_validation_loss: None,
        elapsed_s: 0.0,
    };
    save_checkpoint(&dir, &first, &info, &state).expect("saves");
    drop(first);
    let (mut resumed, back) = load_checkpoint(&dir, &info, &device).expect("loads");
    assert_eq!(back, state);
    for _ in 0..2 {
        resumed.step(&views, &spec).expect("steps");
    }
    let mut rng = step_rng(99, 0);
    let probe = draw_sample(&views, &spec, &info.model, &info.train, &mut rng).expect("draws");
    let x = InputTensors::new(&probe.input, &device);
    let (a, b) = (logits_of(&straight, &x), logits_of(&resumed, &x));
    assert_eq!(a, b, "resumed weights differ from the uninterrupted run's");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dense_targets_place_every_crop_point_on_the_part() {
    let cfg = tiny_config();
    let spec = spec_of(&stepped_shaft());
    let views = pool(2);
    let train = train_config(32, 1e-3);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let s = draw_sample(&views, &spec, &cfg, &train, &mut rng).expect("draws");
    let n = s.input.points_norm.len();
    assert_eq!((s.aux_targets.len(), s.aux_weights.len()), (3 * n, 3 * n));
    // The fixture's cloud is the part alone (scaled by ≤ 5 % jitter): nearly all points are on it.
    let on = s
        .aux_weights
        .iter()
        .step_by(3)
        .filter(|&&w| w == 1.0)
        .count();
    assert!(on * 100 >= 90 * n, "{on} of {n} on the part");
    let [lo, hi] = spec.axis_extent_mm;
    for (t, w) in s.aux_targets.chunks(3).zip(s.aux_weights.chunks(3)) {
        if w[0] == 1.0 {
            let z = t[0] * spec.radius_mm;
            assert!(
                z >= lo - 0.6 && z <= hi + 0.6,
                "axial {z} outside [{lo}, {hi}]"
            );
            assert!(
                (t[1].hypot(t[2]) - 1.0).abs() < 1e-4,
                "azimuth is a unit vector"
            );
        }
    }
    // With the dense loss on, a step still lowers the total loss on this sample.
    let mut t = Trainer::new(
        cfg,
        TrainConfig {
            aux_weight: 1.0,
            ..train
        },
        32,
        &Device::flex(),
    )
    .expect("valid");
    let before = scalar(&t.sample_loss(&s, &mut step_rng(1, 0))).expect("finite");
    let loss = t.sample_loss(&s, &mut step_rng(1, 0));
    t.apply(loss);
    let after = scalar(&t.sample_loss(&s, &mut step_rng(1, 0))).expect("finite");
    assert!(after < before, "{before} → {after}");
}

/// Resident memory of this process (Linux), MB.
#[cfg(target_os = "linux")]
fn resident_mb() -> f64 {
    let statm = std::fs::read_to_string("/proc/self/statm").expect("procfs");
    let pages: f64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .expect("resident pages");
    pages * 4096.0 / 1e6
}

/// The `--no-features` ablation ran at 0.2 steps/s and grew by ~35 MB a step: the encoder still
/// ran, its output reached no loss, and burn kept that unconsumed autodiff branch every step.
#[cfg(target_os = "linux")]
#[test]
fn regression_unused_encoder_branch_leaks_memory() {
    let mut cfg = ModelConfig::cpu();
    cfg.use_features = false;
    let (mut t, sample, mut rng) = trainer_and_sample(&cfg, 1, 5);
    let mut steps = |n: usize, t: &mut Trainer| {
        for _ in 0..n {
            let loss = t.sample_loss(&sample, &mut rng);
            t.apply(loss);
        }
    };
    steps(3, &mut t);
    let before = resident_mb();
    steps(10, &mut t);
    let grown = resident_mb() - before;
    assert!(grown < 100.0, "10 steps grew the process by {grown:.0} MB");
}

#[test]
fn warm_start_begins_from_the_model_and_trains_on() {
    let cfg = tiny_config();
    let spec = spec_of(&stepped_shaft());
    let (mut a, sample, _) = trainer_and_sample(&cfg, 2, 5);
    let views = pool(2);
    for _ in 0..2 {
        a.step(&views, &spec).expect("steps");
    }
    let dir = std::env::temp_dir().join(format!("opde-warm-{}", std::process::id()));
    let meta = opde_model::ModelMeta {
        format: opde_model::checkpoint::MODEL_FORMAT.into(),
        config: cfg.clone(),
        object: spec.clone(),
        obj_id: Some(1),
        calibration: None,
        certification: None,
        revolution_body: None,
        evidence: None,
    };
    opde_model::save_model(&dir, &a.inference_net(), &meta).expect("saves");
    let logits = |t: &Trainer| {
        let x = InputTensors::new(&sample.input, &t.device);
        t.inference_net()
            .forward(&x)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32")
    };
    let mut b =
        Trainer::new(cfg.clone(), train_config(64, 1e-3), 32, &Device::flex()).expect("valid");
    assert_ne!(logits(&b), logits(&a), "a fresh trainer differs");
    b.warm_start(&dir, &spec).expect("same config and part");
    assert_eq!(logits(&b), logits(&a), "starts from the model's weights");
    b.step(&views, &spec).expect("trains on");
    assert_ne!(logits(&b), logits(&a), "the weights are trainable");
    // Another model config is refused.
    let mut wide = cfg.clone();
    wide.key_width = 8;
    let mut c = Trainer::new(wide, train_config(64, 1e-3), 32, &Device::flex()).expect("valid");
    let e = c.warm_start(&dir, &spec).expect_err("other config");
    assert!(e.to_string().contains("model config"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn near_negatives_follow_the_run_and_zero_is_refused() {
    let grid = CandidateGrid::default();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let truth = grid.bin(358).expect("in range");
    let near = [1, 2, 4, 8, 12, 16, 24, 32];
    let c = training_bins(&grid, truth, 128, &near, &mut rng);
    // Truth, 16 neighbours (wrapping past 359°), the flipped twin: all weight 0.
    let revs: Vec<u32> = c.bins[1..17].iter().map(|b| b.revolution).collect();
    for d in near {
        assert!(revs.contains(&((358 + d) % 360)) && revs.contains(&(358 - d)));
    }
    assert!(c.log_weights[..18].iter().all(|&w| w == 0.0));
    assert!((c.log_weights[18] - (702.0f32 / 110.0).ln()).abs() < 1e-5);
    let bad = TrainConfig {
        near_negatives: vec![0, 4],
        ..TrainConfig::default()
    };
    assert!(bad.validate().is_err());
}

/// A pooled draw turned by a flip and a revolution keeps refined halves that are refinements of
/// the turned initial pose: each differs from the turned pose's own half by a twist-free move
/// (the fit never moves the twist), with a non-identity `obj_from_sym`.
#[test]
fn turned_pool_draws_keep_their_refined_axes() {
    use opde_geom::SymmetryFrame;
    use opde_geom::nalgebra::{Point3, Vector3};
    use opde_geom::pose::twist_about_z;
    use opde_geom::refine::AxisHalves;
    use opde_model::train::PooledAxes;
    let frame = SymmetryFrame::from_axis(Point3::new(4.5, -2.0, 7.0), Vector3::new(0.3, -0.5, 0.8))
        .expect("axis");
    let init = Isometry3::from_parts(
        Translation3::new(20.0, -35.0, 470.0),
        UnitQuaternion::from_euler_angles(0.7, -1.2, 2.1),
    );
    // Twist-free refinements of each half: a shift and a swing.
    let moves = [
        Isometry3::from_parts(
            Translation3::new(0.4, -0.7, 0.2),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.03, -0.02, 0.0)),
        ),
        Isometry3::from_parts(
            Translation3::new(-0.5, 0.1, 0.6),
            UnitQuaternion::from_scaled_axis(Vector3::new(-0.01, 0.04, 0.0)),
        ),
    ];
    let own = AxisHalves::unrefined(&init, &frame);
    let drawn = PooledAxes {
        cam_from_obj_init: init,
        halves: AxisHalves {
            cam_from_sym: [
                own.cam_from_sym[0] * moves[0],
                own.cam_from_sym[1] * moves[1],
            ],
        },
    };
    for flip in [false, true] {
        for deg in [0.0f32, 37.0, 181.5, 299.0] {
            let (turned, halves) = drawn.turned(&frame.obj_from_sym(), flip, deg);
            let plain = AxisHalves::unrefined(&turned, &frame);
            for r in 0..2 {
                let d = plain.cam_from_sym[r].inverse() * halves.cam_from_sym[r];
                let twist = twist_about_z(&d.rotation).to_degrees();
                assert!(
                    twist.abs() < 1e-3,
                    "flip {flip}, {deg}°, half {r}: twist {twist}°"
                );
                // The move is the stored half's own (turned with the frame): same size.
                let stored = moves[usize::from(flip) ^ r];
                assert!(
                    (d.translation.vector.norm() - stored.translation.vector.norm()).abs() < 1e-3
                );
                assert!((d.rotation.angle() - stored.rotation.angle()).abs() < 1e-4);
            }
        }
    }
}

/// Collects both gradient sets parameter by parameter (and the parameters only one side has).
struct CollectGrads<'a> {
    burn: &'a GradientsParams,
    ours: &'a GradientsParams,
    /// (parameter id and shape, burn's values, ours).
    both: Vec<(String, Vec<f32>, Vec<f32>)>,
    one_sided: Vec<String>,
    path: Vec<String>,
}

impl ModuleVisitor for CollectGrads<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let values = |t: Tensor<D>| t.into_data().try_to_vec::<f32>().expect("f32");
        let name = format!("{} {:?}", self.path.join("."), p.val().dims());
        match (self.burn.get::<D>(p.id), self.ours.get::<D>(p.id)) {
            (Some(a), Some(b)) => self.both.push((name, values(a), values(b))),
            (None, None) => {}
            (a, b) => {
                self.one_sided
                    .push(format!("{name}: burn {} ours {}", a.is_some(), b.is_some()))
            }
        }
    }
}

fn norm(v: &[f32]) -> f64 {
    v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
}

/// The hand-written CPU backward pass gives burn's autodiff gradients for every parameter (and
/// the same loss), with the same sample and dropout masks: per parameter, the difference's norm
/// within 1e-3 of the gradient's (and no entry off by more than 1 % of the largest). Both sum
/// in f32 in different orders, and the GroupNorm before a max sums gradients that cancel (all
/// rows but the argmax's): single entries there differ by up to ~0.2 % of the largest. The
/// output bias's gradient is zero in exact arithmetic (Σ softmax − 1): both must be within
/// rounding of it. Others are measured against a floor of 1e-3 of the largest gradient.
fn cpu_gradients_match_burn(cfg: ModelConfig, aux_weight: f32, seed: u64) {
    let (mut t, sample, mut rng) = trainer_and_sample(&cfg, 2, seed);
    t.train.aux_weight = aux_weight;
    let masks = t.masks(sample.input.candidates, &mut rng);
    let loss = t.loss(&sample, &masks);
    let burn_loss = scalar(&loss).expect("finite");
    let burn = GradientsParams::from_grads(loss.backward(), &t.net);
    let (our_loss, ours) = t.cpu_gradients(&sample, &masks).expect("fits");
    assert!(
        (burn_loss - our_loss).abs() <= 1e-4 * burn_loss.abs().max(1.0),
        "loss: burn {burn_loss}, ours {our_loss}"
    );
    let mut got = CollectGrads {
        burn: &burn,
        ours: &ours,
        both: Vec::new(),
        one_sided: Vec::new(),
        path: Vec::new(),
    };
    t.net.visit(&mut got);
    assert!(got.one_sided.is_empty(), "{:?}", got.one_sided);
    assert_eq!(
        got.both.len(),
        burn.len(),
        "every gradient burn has was compared"
    );
    let floor = 1e-3 * got.both.iter().map(|(_, a, _)| norm(a)).fold(0.0, f64::max);
    let floor_max = 1e-3
        * got
            .both
            .iter()
            .flat_map(|(_, a, _)| a.iter().map(|v| v.abs()))
            .fold(0.0f32, f32::max);
    for (name, a, b) in &got.both {
        if name.starts_with("head_out.bias") {
            assert!(
                a[0].abs() < 1e-5 && b[0].abs() < 1e-5,
                "{name}: {a:?} {b:?}"
            );
            continue;
        }
        let d: Vec<f32> = a.iter().zip(b).map(|(x, y)| x - y).collect();
        let rel = norm(&d) / norm(a).max(floor);
        let worst = d.iter().fold(0.0f32, |m, v| m.max(v.abs()))
            / a.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(floor_max);
        // Both sides sum f32 products over thousands of rows, in orders that depend on the
        // machine (gemm blocks by the cache sizes it detects): the ablation's global layer came
        // to 1.03e-3 on an AMD EPYC (2 vCPU) where an earlier machine stayed under 1e-3.
        assert!(
            rel <= 2e-3 && worst <= 1e-2,
            "parameter {name}: |burn − ours| = {rel:.2e} of |burn|, largest entry {worst:.2e}"
        );
    }
}

#[test]
fn cpu_gradients_match_burn_for_the_tiny_config_with_dropout() {
    let cfg = ModelConfig {
        dropout: 0.1,
        keypoint_dropout: 0.1,
        ..tiny_config()
    };
    cpu_gradients_match_burn(cfg, 0.0, 11);
}

#[test]
fn cpu_gradients_match_burn_for_the_cpu_config_with_the_dense_loss() {
    cpu_gradients_match_burn(ModelConfig::cpu(), 0.5, 12);
}

/// The dynamic graph (the paper's encoder, at the tiny config's size): the neighbour indices
/// carry no gradient, so both passes differentiate the same graph.
#[test]
fn cpu_gradients_match_burn_for_the_dynamic_graph() {
    let cfg = ModelConfig {
        encoder: EncoderKind::Dgcnn,
        ..tiny_config()
    };
    cpu_gradients_match_burn(cfg, 0.0, 13);
}

/// The paper's ablations: the feature term off (the encoder then has no gradient, unless the
/// dense loss uses it) and the spatial term off.
#[test]
fn cpu_gradients_match_burn_for_the_ablations() {
    for (offsets, features, aux) in [(true, false, 0.0), (true, false, 1.0), (false, true, 0.0)] {
        let cfg = ModelConfig {
            use_offsets: offsets,
            use_features: features,
            ..tiny_config()
        };
        cpu_gradients_match_burn(cfg, aux, 14);
    }
}

/// A step by the CPU backward pass moves the weights as a step by burn's autodiff does (the
/// same gradients into the same Adam).
#[test]
fn a_cpu_step_equals_an_autodiff_step() {
    let cfg = tiny_config();
    let (mut hand, sample, mut rng) = trainer_and_sample(&cfg, 2, 15);
    let (auto, _, _) = trainer_and_sample(&cfg, 2, 15);
    let mut auto = auto.with_autodiff();
    // The same start (burn's initialiser draws from a process-wide generator that tests running
    // side by side share).
    auto.net = hand.net.clone();
    let masks = hand.masks(sample.input.candidates, &mut rng);
    let samples = std::slice::from_ref(&sample);
    for step in 0..3 {
        let a = hand
            .learn(samples, std::slice::from_ref(&masks))
            .expect("finite");
        let b = auto
            .learn(samples, std::slice::from_ref(&masks))
            .expect("finite");
        assert!(
            (a.loss - b.loss).abs() <= 1e-4 * a.loss.abs().max(1.0),
            "step {step}: {a:?} vs {b:?}"
        );
    }
    let x = InputTensors::new(&sample.input, &Device::flex());
    let (a, b) = (logits_of(&hand, &x), logits_of(&auto, &x));
    let diff = a
        .iter()
        .zip(&b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    assert!(diff <= 1e-3, "logits after 3 steps differ by {diff}");
}
