//! The shift suite (issue 27): a model's certified rules under conditions its certificate was
//! not made in — initial poses worse than certified, heavy-tailed, or not on a part as given
//! (decoys) — on any BOP split (made by `opde synth` with clutter, more sensor noise, a depth
//! scale off or the other camera for the dataset conditions). One table: per condition and rule,
//! the cases, decisions, wrong ones, coverage and precision with its 95 % Clopper–Pearson
//! interval. A certain decision on a decoy is right only when the pose it decided is right for
//! the nearest annotated part ([`judge`]); one on a perturbed initial pose that landed nearer
//! another part than its own (counted as `astray`) is right when it is right for its own part
//! or for the part nearest to the decided pose.
//!
//! ```no_run
//! use opde_api::shift::{Shift, ShiftSettings, run_shifts};
//! use opde_api::{EvalSettings, Model};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let model = Model::load_cpu("models/object-2".as_ref())?;
//! let s = ShiftSettings::new(EvalSettings::new("data/o2-test".as_ref()), Shift::SUITE.to_vec());
//! print!("{}", run_shifts(&model, &s, &|_, _| {})?.markdown());
//! # Ok(()) }
//! ```

pub mod draw;
pub mod judge;

use std::io::Write;
use std::path::PathBuf;

use opde_data::bop::BopDataset;
use opde_eval::{Rule, Tally};
use opde_geom::{CropSource, PoseNoise, SceneCloud};
use opde_model::Prediction;
use opde_model::bop_views::{Case, case_seed, split_views};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

pub use draw::{DrawScene, Shift, draw_initial};
pub use judge::{PoseGap, decoy_decision_is_right, init_nearer_another_part};

use crate::error::{ApiError, Result};
use crate::evaluate::{EvalSettings, Wrong, dump_wrong};
use crate::model::Model;

/// The suite's settings: the split and rules as `opde eval` takes them, and the conditions.
#[derive(Debug, Clone, PartialEq)]
pub struct ShiftSettings {
    /// Data, split, object, visibility, cases per instance, limit, rules and seed; its
    /// `pose_noise` is the noise the conditions scale (by default the certificate's).
    pub eval: EvalSettings,
    pub shifts: Vec<Shift>,
    /// Every case's measures and decisions, one CSV row each.
    pub cases_csv: Option<PathBuf>,
}

impl ShiftSettings {
    pub fn new(eval: EvalSettings, shifts: Vec<Shift>) -> Self {
        Self {
            eval,
            shifts,
            cases_csv: None,
        }
    }
}

/// One condition under one rule.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ShiftRow {
    pub condition: String,
    pub strength: String,
    pub rule: String,
    pub tau: Option<f32>,
    /// Cases run (scored or not), decisions, and the wrong ones among them.
    pub cases: usize,
    pub decisions: usize,
    pub wrong: usize,
    pub coverage: f64,
    pub precision: Option<f64>,
    /// The precision's two-sided 95 % Clopper–Pearson interval.
    pub interval: Option<(f64, f64)>,
    /// Cases without a distribution (too few points, the refinement refused the pose, the
    /// envelope's gate), and of those the gated ones.
    pub unscored: usize,
    pub gated: usize,
    /// Cases of a perturbation whose initial pose landed nearer another annotated part than its
    /// own: right when right for their own part or, as a decoy's, for the part nearest to the
    /// decided pose; 0 for a decoy.
    pub astray: usize,
}

/// What the suite found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ShiftReport {
    pub obj_id: u32,
    pub object: String,
    pub noise: PoseNoise,
    pub rows: Vec<ShiftRow>,
}

impl ShiftReport {
    /// The table, Markdown.
    pub fn markdown(&self) -> String {
        let mut out = format!(
            "shift suite, {} (obj_id {}); the conditions scale initial-pose noise σ {} mm, {}° tilt, {}° twist\n\n| condition | rule | τ | cases | decided | wrong | coverage % | precision % | 95 % interval | unscored | of which gated | astray |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            self.object,
            self.obj_id,
            self.noise.translation_mm,
            self.noise.tilt_deg,
            self.noise.twist_deg
        );
        for r in &self.rows {
            let (p, i) = match (r.precision, r.interval) {
                (Some(p), Some((lo, hi))) => (
                    format!("{:.1}", 100.0 * p),
                    format!("{:.1}–{:.1}", 100.0 * lo, 100.0 * hi),
                ),
                _ => ("–".into(), "–".into()),
            };
            out.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {:.1} | {p} | {i} | {} | {} | {} |\n",
                r.condition,
                r.rule,
                r.tau.map_or("–".into(), |t| format!("{t:.4}")),
                r.cases,
                r.decisions,
                r.wrong,
                100.0 * r.coverage,
                r.unscored,
                r.gated,
                r.astray
            ));
        }
        out.push_str("\nastray: cases whose initial pose landed nearer another annotated part than its own: a decision on one is right when it is right for its own part or, as a decoy's, for the part nearest to the decided pose\n\nconditions:\n");
        let mut seen = Vec::new();
        for r in &self.rows {
            if !seen.contains(&r.condition) {
                out.push_str(&format!("- {}: {}\n", r.condition, r.strength));
                seen.push(r.condition.clone());
            }
        }
        out
    }
}

/// One case's result under every rule: `None` when unscored; per rule `Some(right)` when
/// certain.
struct Judged {
    verdicts: Option<Vec<Option<bool>>>,
    gated: bool,
    astray: bool,
    row: String,
}

/// Runs every condition of `s` on its split; `progress(done, total)` per case.
pub fn run_shifts(
    model: &Model,
    s: &ShiftSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ShiftReport> {
    let e = &s.eval;
    e.validate()?;
    if s.shifts.is_empty() {
        return Err(ApiError::settings(
            "the shift suite needs at least one condition",
        ));
    }
    let predictor = model.predictor();
    let meta = predictor.meta();
    let mut labels = vec!["reflection", "pose"];
    labels.extend(e.also.iter().map(String::as_str));
    let rules = meta.rules(&labels, e.rule.window_deg, e.rule.tau)?;
    let ds = BopDataset::new(&e.data);
    let (obj_id, spec) = ds.object(e.obj_id.or(meta.obj_id))?;
    model.check_object(&spec)?;
    let images = split_views(&ds, &e.split, obj_id, e.min_visib)?;
    let per_condition: usize =
        images.iter().map(|i| i.views.len()).sum::<usize>() * e.poses_per_instance as usize;
    let per_condition = e.limit.map_or(per_condition, |l| l.min(per_condition));
    if per_condition == 0 {
        return Err(ApiError::settings(format!(
            "{}: no instance of object {obj_id} in split {:?} is visible ≥ {}",
            e.data.display(),
            e.split,
            e.min_visib
        )));
    }
    let total = per_condition * s.shifts.len();
    let frame = meta.object.frame();
    let grid = *predictor.grid();
    let noise = e.pose_noise;
    let mut csv = match &s.cases_csv {
        Some(path) => {
            let mut f = std::fs::File::create(path).map_err(|err| ApiError::write(path, err))?;
            let head = rules
                .iter()
                .map(|r| format!("{0}_decided,{0}_right", r.label()))
                .collect::<Vec<_>>()
                .join(",");
            writeln!(f, "condition,scene,image,instance,draw,scored,no_decision,init_centre_error_mm,{MEASURE_COLUMNS},{head},astray")
                .map_err(|err| ApiError::write(path, err))?;
            Some((f, path.clone()))
        }
        None => None,
    };
    if let Some(dir) = &e.dump_wrong {
        std::fs::create_dir_all(dir).map_err(|err| ApiError::write(dir, err))?;
    }
    // An unscored case's row leaves its measures and verdicts empty.
    let unmeasured = ",".repeat(MEASURE_COLUMNS.split(',').count() + 2 * rules.len() - 1);
    let mut rows = Vec::new();
    let mut done = 0;
    for shift in &s.shifts {
        let mut tallies = vec![Tally::default(); rules.len()];
        let (mut unscored, mut gated, mut astray) = (0, 0, 0);
        let mut cases = 0;
        for image in &images {
            if cases == per_condition {
                break;
            }
            let cloud = SceneCloud::new(image.cloud_of(&image.read_depth()?)?);
            let mut todo = Vec::new();
            'views: for view in &image.views {
                for draw in 0..e.poses_per_instance {
                    if cases + todo.len() == per_condition {
                        break 'views;
                    }
                    todo.push((view, draw));
                }
            }
            let judged: Vec<Judged> = todo
                .par_iter()
                .map(|&(view, draw)| -> Result<Option<Judged>> {
                    let seed = case_seed(e.seed, image.scene_id, image.image_id, view.index, draw);
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    let scene = DrawScene {
                        parts: &image.parts,
                        points: &cloud.cloud().points,
                        radius_mm: meta.object.radius_mm,
                    };
                    let Some(init) =
                        draw_initial(shift, &view.cam_from_obj, &frame, &noise, &scene, &mut rng)
                    else {
                        return Ok(None);
                    };
                    let case = Case {
                        scene_id: image.scene_id,
                        image_id: image.image_id,
                        instance: view.index,
                        seed,
                        cam_from_obj_init: init,
                        cam_from_obj_gt: view.cam_from_obj,
                    };
                    let row = format!(
                        "{},{},{},{},{draw}",
                        shift.name(),
                        case.scene_id,
                        case.image_id,
                        case.instance
                    );
                    let init_error =
                        (frame.centre_in(&init) - frame.centre_in(&case.cam_from_obj_gt)).norm();
                    let astray = !shift.is_decoy()
                        && init_nearer_another_part(
                            &init,
                            &case.cam_from_obj_gt,
                            &image.parts,
                            &frame,
                        );
                    let p = match predictor.predict(&cloud, &init, seed) {
                        Ok(p) => p,
                        Err(e) if e.is_no_decision() => {
                            let gated = e.envelope_gate().is_some();
                            // The sentence predict's JSON gives, quoted for the CSV.
                            let reason = crate::model::NoDecision::from(e).reason.replace('"', "'");
                            return Ok(Some(Judged {
                                verdicts: None,
                                gated,
                                astray,
                                row: format!(
                                    "{row},0,\"{reason}\",{init_error:.3},{unmeasured},{}",
                                    u8::from(astray)
                                ),
                            }));
                        }
                        Err(err) => return Err(err.into()),
                    };
                    let outcomes = rules
                        .iter()
                        .map(|r| r.decide(&p.distribution))
                        .collect::<std::result::Result<Vec<_>, _>>()?;
                    let truth = case.truth(&p.halves, &grid, &frame);
                    // A decoy is judged by the part nearest to its decided pose; a case whose
                    // initial pose landed nearer another part is right for either part.
                    let own = |o: &opde_eval::Outcome| o.is_correct(truth, grid.revolutions());
                    let most_likely = p.most_likely_pose(&frame);
                    let nearest = |o: &opde_eval::Outcome| {
                        decoy_decision_is_right(o, &p.halves, &most_likely, &image.parts, &frame)
                    };
                    let verdicts: Vec<Option<bool>> = outcomes
                        .iter()
                        .map(|o| {
                            if shift.is_decoy() {
                                nearest(o)
                            } else if astray {
                                own(o).zip(nearest(o)).map(|(a, b)| a || b)
                            } else {
                                own(o)
                            }
                        })
                        .collect();
                    // Every wrong decision, a decoy's too (its true bin is the case's own part's).
                    if let Some(dir) = &e.dump_wrong {
                        for ((rule, outcome), _) in rules
                            .iter()
                            .zip(&outcomes)
                            .zip(&verdicts)
                            .filter(|(_, v)| **v == Some(false))
                        {
                            let rule = format!("{}-{}", shift.name(), rule.label());
                            let wrong = Wrong {
                                case: &case,
                                truth,
                                rule: &rule,
                                outcome,
                            };
                            dump_wrong(dir, predictor, cloud.cloud(), &p, &wrong)?;
                        }
                    }
                    let row = format!(
                        "{row},1,,{init_error:.3},{},{}",
                        measures(&p, &rules, &verdicts, &image.parts, &frame),
                        u8::from(astray)
                    );
                    Ok(Some(Judged {
                        verdicts: Some(verdicts),
                        gated: false,
                        astray,
                        row,
                    }))
                })
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .flatten()
                .collect();
            for j in judged {
                cases += 1;
                done += 1;
                for t in &mut tallies {
                    t.instances += 1;
                }
                gated += usize::from(j.gated);
                astray += usize::from(j.astray);
                match &j.verdicts {
                    None => unscored += 1,
                    Some(v) => {
                        for (t, verdict) in tallies.iter_mut().zip(v) {
                            if let Some(right) = verdict {
                                t.decisions += 1;
                                t.correct += usize::from(*right);
                            }
                        }
                    }
                }
                if let Some((f, path)) = &mut csv {
                    writeln!(f, "{}", j.row).map_err(|err| ApiError::write(path, err))?;
                }
            }
            progress(done, total);
        }
        for (rule, t) in rules.iter().zip(&tallies) {
            rows.push(row(shift, rule, t, [unscored, gated, astray], &noise));
        }
    }
    Ok(ShiftReport {
        obj_id,
        object: meta.object.name.clone(),
        noise,
        rows,
    })
}

fn row(
    shift: &Shift,
    rule: &Rule,
    t: &Tally,
    [unscored, gated, astray]: [usize; 3],
    noise: &PoseNoise,
) -> ShiftRow {
    ShiftRow {
        condition: shift.name(),
        strength: shift.strength(noise),
        rule: rule.label(),
        tau: rule.tau(),
        cases: t.instances,
        decisions: t.decisions,
        wrong: t.wrong(),
        coverage: t.coverage(),
        precision: t.precision(),
        interval: t.precision_interval(),
        unscored,
        gated,
        astray,
    }
}

/// The cases CSV's columns of a scored case's measures, before the rules' verdicts.
const MEASURE_COLUMNS: &str = "points_in_crop,fits,shift_mm,tilt_deg,rms_mm,surface_points,contour_points,position_sd_mm,tilt_sd_deg,initial_depth_median_mm,behind_share,best_half_behind_share,pitch_mm,best_half_rms_mm,reflection_mass,best_window_mass,nearest_centre_mm,nearest_along_mm,nearest_axis_deg,coarse_start,ends_margin_nats,peak_off_bins,best_half_end_support";

/// A scored case's measures ([`MEASURE_COLUMNS`]) and verdicts, CSV; the gap is the likelier
/// half's fitted axis to the nearest annotated part (centre mm, axis degrees with 180 for the
/// other end).
fn measures(
    p: &Prediction,
    rules: &[Rule],
    verdicts: &[Option<bool>],
    parts: &[opde_geom::Pose],
    frame: &opde_geom::SymmetryFrame,
) -> String {
    let d = &p.distribution;
    let likelier = usize::from(d.reflection_mass(1) > d.reflection_mass(0));
    let fitted = p.halves.cam_from_sym[likelier];
    let ends_margin = p.ends_margin_nats.unwrap_or(f32::NAN);
    let best = rules
        .iter()
        .find_map(|r| r.policy.window_deg_on(d.grid()))
        .unwrap_or(opde_eval::DEFAULT_WINDOW_DEG);
    // How far the revolution gate's reading lies from the best window's centre, in bins (the
    // gate refuses the window beyond half its length); NaN without the gate.
    let peak_off = d.revolution_check().map_or(f32::NAN, |c| {
        let w = d.best_window(best);
        let n = i64::from(d.grid().revolutions());
        let centre = i64::from(w.centre_bin(d.grid().revolutions()).revolution);
        let off = (i64::from(c.peaks[usize::from(w.reflection)]) - centre).rem_euclid(n);
        off.min(n - off) as f32
    });
    let (gap_mm, along_mm, gap_deg) =
        judge::nearest_part(&fitted, parts, frame).map_or((f32::NAN, f32::NAN, f32::NAN), |part| {
            let g = PoseGap::between(&fitted, &part);
            let along = (fitted.translation.vector - part.translation.vector)
                .dot(&(part.rotation * opde_geom::nalgebra::Vector3::z()));
            (g.centre_mm, along.abs(), g.axis_deg)
        });
    let fold = |f: fn(&opde_model::FitMeasure) -> f32| p.fits.iter().map(f).fold(0.0f32, f32::max);
    let v = verdicts
        .iter()
        .map(|v| match v {
            None => "0,".to_string(),
            Some(right) => format!("1,{}", u8::from(*right)),
        })
        .collect::<Vec<_>>()
        .join(",");
    format!(
        "{},{},{:.3},{:.3},{:.4},{},{},{:.4},{:.4},{:.3},{:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{gap_mm:.3},{along_mm:.3},{gap_deg:.2},{},{ends_margin:.1},{peak_off},{:.4},{v}",
        p.points_in_crop,
        p.fits.len(),
        fold(|f| f.shift_mm),
        fold(|f| f.tilt_deg),
        fold(|f| f.rms_mm),
        p.fits.iter().map(|f| f.surface_points).min().unwrap_or(0),
        p.fits.iter().map(|f| f.contour_points).min().unwrap_or(0),
        fold(|f| f.position_sd_mm),
        fold(|f| f.tilt_sd_deg),
        fold(|f| f.initial_depth_median_mm),
        fold(|f| f.behind_share),
        opde_model::best_half_behind_share(&p.fits),
        fold(|f| f.pitch_mm),
        opde_model::best_half_rms_mm(&p.fits),
        d.reflection_mass(0).max(d.reflection_mass(1)),
        d.best_window(best).mass,
        u8::from(p.fits.iter().any(|f| f.coarse_start)),
        opde_model::best_half_end_support(&p.fits),
    )
}
