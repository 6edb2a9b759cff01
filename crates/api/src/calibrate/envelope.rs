//! The certificate's envelope (docs/robustness.md), fitted on the fitting split: the view must
//! pin the fitted axis at least as tightly as it did for a given share of those cases. The
//! thresholds are then certified on cal/ behind the gate, and the test split is never looked at.

use opde_data::bop::SplitDigest;
use opde_eval::{Policy, PoseDistribution, RevolutionCheck, Temperatures, log_sum_exp};
use opde_geom::CandidateGrid;
use opde_model::{DataRef, Envelope};

use super::cases::HeldOut;
use crate::error::{ApiError, Result};

/// The share of the fitting split's scored cases each of the envelope's gates lets through
/// (`opde calibrate --envelope`); a gate without a share is not fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeShares {
    /// The view must pin the fitted axis as tightly as for this share of the cases.
    pub position: f32,
    /// The view must pin the fitted axis's direction as tightly as for this share.
    pub tilt: Option<f32>,
    /// Both ends of the fitted part must meet the view's depth as well as for this share.
    pub support: Option<f32>,
    /// At most as many rays may see behind the worse-fitting half's part.
    pub behind: Option<f32>,
    /// At most as many rays may see behind the better-fitting half's part.
    pub best_half: Option<f32>,
    /// The view may sample the part no more coarsely (mm per pixel at its distance).
    pub pitch: Option<f32>,
    /// The better-fitting half's surface residuals may be no larger.
    pub rms: Option<f32>,
    /// The part's geometry (the evidence) must favour the end the network reads (nothing to
    /// fit: on unless `ends=none`; a model without the evidence term gets no such gate).
    pub ends: bool,
    /// A windowed decision's window must hold the revolution the evidence reads best (nothing
    /// to fit: on unless `revolution=none`; a model without the evidence term gets no such
    /// gate).
    pub revolution: bool,
}

impl EnvelopeShares {
    /// The position and behind gates at one share (the envelope before per-gate shares).
    pub fn both(share: f32) -> Self {
        Self {
            position: share,
            tilt: None,
            support: None,
            behind: Some(share),
            best_half: None,
            pitch: None,
            rms: None,
            ends: true,
            revolution: true,
        }
    }

    /// `Q` (the position and behind gates), or gates named with their shares:
    /// `position=Q,tilt=Q|none,support=Q|none,behind=Q|none,best-half=Q|none,pitch=Q|none,
    /// rms=Q|none,ends=agree|none,revolution=agree|none`, a plain `Q` among them for the position and behind gates not
    /// named (`0.99,best-half=0.97`); the ends and revolution gates are on unless `=none`;
    /// `none` for no envelope (`Ok(None)`).
    pub fn parse(s: &str) -> std::result::Result<Option<Self>, String> {
        if s == "none" {
            return Ok(None);
        }
        let share = |v: &str| match v.trim().parse::<f32>() {
            Ok(q) if q > 0.0 && q <= 1.0 => Ok(q),
            _ => Err(format!("expected a share in (0, 1], got {v:?}")),
        };
        let optional = |v: &str| match v.trim() {
            "none" => Ok(None),
            v => share(v).map(Some),
        };
        let (mut position, mut behind, mut best_half, mut plain) = (None, None, None, None);
        let (mut pitch, mut rms, mut ends, mut revolution) = (None, None, None, None);
        let (mut tilt, mut support) = (None, None);
        let agree = |gate: &str, v: &str| match v.trim() {
            "agree" => Ok(true),
            "none" => Ok(false),
            v => Err(format!("expected {gate}=agree or {gate}=none, got {v:?}")),
        };
        for part in s.split(',') {
            match part.split_once('=') {
                Some(("position", v)) if position.is_none() => position = Some(share(v)?),
                Some(("tilt", v)) if tilt.is_none() => tilt = Some(optional(v)?),
                Some(("support", v)) if support.is_none() => support = Some(optional(v)?),
                Some(("behind", v)) if behind.is_none() => behind = Some(optional(v)?),
                Some(("best-half", v)) if best_half.is_none() => best_half = Some(optional(v)?),
                Some(("pitch", v)) if pitch.is_none() => pitch = Some(optional(v)?),
                Some(("rms", v)) if rms.is_none() => rms = Some(optional(v)?),
                Some(("ends", v)) if ends.is_none() => ends = Some(agree("ends", v)?),
                Some(("revolution", v)) if revolution.is_none() => {
                    revolution = Some(agree("revolution", v)?);
                }
                None if plain.is_none() => plain = Some(share(part)?),
                _ => {
                    return Err(format!(
                        "expected Q, or position=Q,tilt=Q|none,support=Q|none,behind=Q|none,best-half=Q|none,pitch=Q|none,rms=Q|none,ends=agree|none,revolution=agree|none (each gate once), got {s:?}"
                    ));
                }
            }
        }
        let Some(position) = position.or(plain) else {
            return Err(format!(
                "{s:?} gives the position gate no share: name it (position=Q) or give a plain Q"
            ));
        };
        Ok(Some(Self {
            position,
            tilt: tilt.flatten(),
            support: support.flatten(),
            behind: behind.unwrap_or(plain),
            best_half: best_half.flatten(),
            pitch: pitch.flatten(),
            rms: rms.flatten(),
            ends: ends.unwrap_or(true),
            revolution: revolution.unwrap_or(true),
        }))
    }
}

/// The pitch bound's slack beyond the fitting split's quantile: the gate is for another camera or
/// distance, which change the pitch by tens of percent (the 640 × 480 camera at the same
/// distance: ×1.9), not for a view a few millimetres farther than the fitting split's farthest
/// (o2-cert/cal's coarsest pitch lies 1.1 % beyond o2-cert/val's, and 2.3 % of its cases beyond
/// val's coarsest: the camera's distance is drawn per scene).
pub const PITCH_SLACK: f32 = 1.1;

/// The envelope whose gates each cover their share of `cases` (the fitting split's scored
/// cases), the ends gate with the share it lets through under temperatures `t` and the
/// revolution gate with the share of cases whose best 15° window on `grid` holds the evidence's
/// peak (none when the cases hold no evidence).
pub fn fit(
    cases: &[HeldOut],
    shares: EnvelopeShares,
    t: &Temperatures,
    grid: &CandidateGrid,
    data: SplitDigest,
) -> Result<Envelope> {
    let all = [
        Some(shares.position),
        shares.tilt,
        shares.support,
        shares.behind,
        shares.best_half,
        shares.pitch,
        shares.rms,
    ];
    if let Some(q) = all.into_iter().flatten().find(|q| !(*q > 0.0 && *q <= 1.0)) {
        return Err(ApiError::settings(format!(
            "--envelope shares must be within (0, 1], got {q}"
        )));
    }
    let position_sd_mm = quantile_of(cases.iter().map(|c| c.position_sd_mm).collect(), shares.position)
        .ok_or_else(|| {
            ApiError::settings(
                "the fitting split has no scored case to fit the envelope on: add val scenes, or calibrate with --envelope none",
            )
        })?;
    let bound = |q: Option<f32>, of: fn(&HeldOut) -> f32| {
        q.and_then(|q| quantile_of(cases.iter().map(of).collect(), q))
    };
    let apart = |q: Option<f32>| q.filter(|&q| q != shares.position);
    let with_evidence = cases.iter().all(|c| c.evidence.is_some());
    let share_of =
        |agrees: &[bool]| agrees.iter().filter(|&&a| a).count() as f32 / agrees.len() as f32;
    let revolution_agree_share = if shares.revolution && with_evidence {
        let agrees = cases
            .iter()
            .map(|c| revolution_agrees(c, t, grid))
            .collect::<Result<Vec<bool>>>()?;
        Some(share_of(&agrees))
    } else {
        None
    };
    Ok(Envelope {
        position_sd_mm,
        tilt_sd_deg: bound(shares.tilt, |c| c.tilt_sd_deg),
        tilt_quantile: shares.tilt,
        // A lower bound: the share lies at or above it.
        end_support: bound(shares.support, |c| -c.end_support).map(|s| -s),
        end_support_quantile: shares.support,
        behind_share: bound(shares.behind, |c| c.behind_share),
        best_half_behind_share: bound(shares.best_half, |c| c.best_half_behind_share),
        quantile: shares.position,
        behind_quantile: apart(shares.behind),
        best_half_quantile: shares.best_half,
        pitch_mm: bound(shares.pitch, |c| c.pitch_mm).map(|p| p * PITCH_SLACK),
        pitch_quantile: shares.pitch,
        rms_mm: bound(shares.rms, |c| c.best_half_rms_mm),
        rms_quantile: shares.rms,
        ends_agree_share: (shares.ends && with_evidence)
            .then(|| share_of(&cases.iter().map(|c| ends_agree(c, t)).collect::<Vec<_>>())),
        revolution_agree_share,
        data: DataRef::Digest(data),
    })
}

/// The smallest value at or below which share `q` of `values` lie (the order statistic
/// ⌈q·n⌉); infinite values sort last. `None` without values.
pub fn quantile_of(mut values: Vec<f32>, q: f32) -> Option<f32> {
    values.retain(|v| !v.is_nan());
    if values.is_empty() {
        return None;
    }
    values.sort_by(f32::total_cmp);
    // q as written (0.99), not its f32 (0.99000001): ⌈0.99 · 100⌉ is 99, not 100.
    let q: f64 = q.to_string().parse().unwrap_or(f64::from(q));
    let k = ((q * values.len() as f64 - 1e-9).ceil() as usize).clamp(1, values.len());
    Some(values[k - 1])
}

/// The evidence's log-odds for the end the calibrated distribution (temperatures `t`) makes
/// likelier, as `Predictor::score` gates it; NaN without evidence.
pub fn ends_margin_nats(c: &HeldOut, t: &Temperatures) -> f32 {
    let Some(evidence) = &c.evidence else {
        return f32::NAN;
    };
    let logits = t.apply(&c.case.logits, 2);
    let per = logits.len() / 2;
    let mass = |r: usize| log_sum_exp(logits[r * per..(r + 1) * per].iter().map(|&l| l as f64));
    opde_model::ends_margin_nats(usize::from(mass(1) > mass(0)), evidence)
}

fn ends_agree(c: &HeldOut, t: &Temperatures) -> bool {
    opde_model::ends_gate(ends_margin_nats(c, t)).is_ok()
}

/// Whether the case's best 15° window (the default pose rule's, under temperatures `t`) holds
/// the revolution its evidence reads best; false without evidence.
fn revolution_agrees(c: &HeldOut, t: &Temperatures, grid: &CandidateGrid) -> Result<bool> {
    let Some(check) = c.evidence.as_deref().and_then(RevolutionCheck::from_scores) else {
        return Ok(false);
    };
    let d = PoseDistribution::from_logits(*grid, &t.apply(&c.case.logits, 2))?;
    let best = Policy::pose()
        .with_tau(f32::MIN_POSITIVE)
        .decide_unchecked(&d)?;
    Ok(check.refusal(&best, grid).is_none())
}

/// Whether a held-out case lies inside `e` (the gates' own comparisons) under temperatures `t`.
pub fn inside(c: &HeldOut, e: &Envelope, t: &Temperatures) -> bool {
    e.ends_agree_share.is_none_or(|_| ends_agree(c, t))
        && c.position_sd_mm <= e.position_sd_mm
        && e.tilt_sd_deg.is_none_or(|t| c.tilt_sd_deg <= t)
        && e.end_support.is_none_or(|s| c.end_support >= s)
        && e.behind_share.is_none_or(|b| c.behind_share <= b)
        && e.best_half_behind_share
            .is_none_or(|b| c.best_half_behind_share <= b)
        && e.pitch_mm.is_none_or(|p| c.pitch_mm <= p)
        && e.rms_mm.is_none_or(|r| c.best_half_rms_mm <= r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use opde_eval::CalibrationCase;

    fn case(position_sd_mm: f32, behind: f32, best: f32) -> HeldOut {
        HeldOut {
            scene: 0,
            points: 1000,
            position_sd_mm,
            tilt_sd_deg: 10.0 * position_sd_mm,
            end_support: 1.0 - position_sd_mm,
            behind_share: behind,
            best_half_behind_share: best,
            pitch_mm: 0.25,
            best_half_rms_mm: 0.1,
            network: Vec::new(),
            evidence: None,
            case: CalibrationCase::new(vec![0.0; 4], 0).expect("case"),
        }
    }

    /// The 4-candidate grid the hand-made cases score (2 revolutions, 180° apart, per end).
    fn small_grid() -> opde_geom::CandidateGrid {
        opde_geom::CandidateGrid::new(180.0).expect("a grid")
    }

    fn digest() -> SplitDigest {
        SplitDigest {
            dataset: "d".into(),
            split: "val".into(),
            seed: Some(1),
            scenes: 2,
            files: 4,
            sha256: "ab".repeat(32),
        }
    }

    /// The envelope `shares` fits on `cases` under the default temperatures, on the small grid.
    fn fitted(cases: &[HeldOut], shares: EnvelopeShares) -> Envelope {
        fit(
            cases,
            shares,
            &Temperatures::default(),
            &small_grid(),
            digest(),
        )
        .expect("fits")
    }

    /// `0.99_f32 as f64` is 0.990000009…, so the 0.99 quantile of 100 values took the 100th
    /// (the largest) instead of the 99th wherever q · n is whole.
    #[test]
    fn regression_a_quantile_of_a_whole_share_took_one_value_too_many() {
        let values: Vec<f32> = (1..=100).map(|i| i as f32).collect();
        assert_eq!(quantile_of(values.clone(), 0.99), Some(99.0));
        assert_eq!(quantile_of(values.clone(), 0.97), Some(97.0));
        assert_eq!(quantile_of(values.clone(), 0.975), Some(98.0));
        assert_eq!(quantile_of(values.clone(), 1.0), Some(100.0));
        assert_eq!(quantile_of(values, 0.001), Some(1.0));
    }

    #[test]
    fn the_envelope_flag_names_each_gate_or_one_share_for_the_old_two() {
        let parse = |s| EnvelopeShares::parse(s).expect(s);
        assert_eq!(parse("none"), None);
        assert_eq!(parse("0.97"), Some(EnvelopeShares::both(0.97)));
        let per_gate = EnvelopeShares {
            position: 0.995,
            tilt: None,
            support: None,
            behind: None,
            best_half: Some(0.97),
            pitch: None,
            rms: None,
            ends: true,
            revolution: true,
        };
        assert_eq!(
            parse("position=0.995,behind=none,best-half=0.97"),
            Some(per_gate)
        );
        assert_eq!(parse("0.995,behind=none,best-half=0.97"), Some(per_gate));
        assert_eq!(
            parse("0.995,tilt=0.99,behind=none,best-half=0.97"),
            Some(EnvelopeShares {
                tilt: Some(0.99),
                ..per_gate
            })
        );
        assert_eq!(
            parse("0.99,best-half=0.97").map(|s| (s.behind, s.best_half)),
            Some((Some(0.99), Some(0.97)))
        );
        for bad in [
            "1.5",
            "position=0",
            "behind=0.9",
            "0.9,0.8",
            "position=0.9,position=0.8",
            "tilt=0.9",
            "best-half=x",
            "0.9,ends=maybe",
            "0.9,ends=agree,ends=none",
            "0.9,revolution=maybe",
            "0.9,revolution=none,revolution=agree",
        ] {
            assert!(EnvelopeShares::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn each_gate_is_fitted_at_its_own_share_and_a_gate_without_one_is_left_out() {
        let cases: Vec<HeldOut> = (1..=100)
            .map(|i| {
                let x = i as f32 / 100.0;
                case(x, x / 2.0, x / 10.0)
            })
            .collect();
        let e = fitted(
            &cases,
            EnvelopeShares {
                position: 0.99,
                tilt: None,
                support: None,
                behind: None,
                best_half: Some(0.9),
                pitch: None,
                rms: Some(1.0),
                ends: true,
                revolution: true,
            },
        );
        assert_eq!(e.position_sd_mm, 0.99);
        assert_eq!(e.behind_share, None);
        assert!(
            e.best_half_behind_share
                .is_some_and(|b| (b - 0.09).abs() < 1e-6)
        );
        assert_eq!((e.quantile, e.best_half_quantile), (0.99, Some(0.9)));
        let t = Temperatures::default();
        assert!(inside(&case(0.5, 0.9, 0.08), &e, &t));
        assert!(!inside(&case(0.5, 0.0, 0.095), &e, &t));
        assert!(!inside(&case(0.995, 0.0, 0.0), &e, &t));
        // Cases without evidence get no ends gate.
        assert_eq!(e.ends_agree_share, None);
        assert_eq!((e.pitch_mm, e.rms_mm), (None, Some(0.1)));
        let pitched = fitted(
            &cases,
            EnvelopeShares {
                pitch: Some(1.0),
                ..EnvelopeShares::both(0.9)
            },
        );
        assert_eq!(pitched.pitch_mm, Some(0.25 * PITCH_SLACK));
        assert_eq!((e.tilt_sd_deg, pitched.tilt_sd_deg), (None, None));
        // The tilt gate: the view must hold the axis's direction as it did for its share.
        let tilted = fitted(
            &cases,
            EnvelopeShares {
                tilt: Some(0.9),
                ..EnvelopeShares::both(1.0)
            },
        );
        assert!(tilted.tilt_sd_deg.is_some_and(|b| (b - 9.0).abs() < 1e-5));
        assert_eq!(tilted.tilt_quantile, Some(0.9));
        assert!(inside(&case(0.9, 0.0, 0.0), &tilted, &t));
        assert!(!inside(&case(0.95, 0.0, 0.0), &tilted, &t));
        // The end-support gate, a lower bound: 90 % of the cases meet the ends at least as often.
        let supported = fitted(
            &cases,
            EnvelopeShares {
                support: Some(0.9),
                ..EnvelopeShares::both(1.0)
            },
        );
        assert!(
            supported
                .end_support
                .is_some_and(|b| (b - 0.1).abs() < 1e-5)
        );
        assert_eq!(supported.end_support_quantile, Some(0.9));
        assert!(inside(&case(0.9, 0.0, 0.0), &supported, &t));
        assert!(!inside(&case(0.95, 0.0, 0.0), &supported, &t));
        assert_eq!(
            EnvelopeShares::parse("0.99,support=0.998").map(|s| s.map(|s| s.support)),
            Ok(Some(Some(0.998)))
        );
        let sensor = EnvelopeShares::parse("0.99,pitch=0.995,rms=0.995").expect("parses");
        assert_eq!(
            sensor.map(|s| (s.pitch, s.rms)),
            Some((Some(0.995), Some(0.995)))
        );
        let old = fitted(&cases, EnvelopeShares::both(0.5));
        assert_eq!(
            (
                old.behind_share,
                old.behind_quantile,
                old.best_half_behind_share
            ),
            (Some(0.25), None, None)
        );
    }

    /// A case whose network makes end `likelier` the likelier (4 candidates, 2 per end) and
    /// whose evidence favours `evidence_end` by 5 nats.
    fn ended(likelier: usize, evidence_end: usize) -> HeldOut {
        let mut logits = vec![0.0; 4];
        logits[2 * likelier] = 3.0;
        let mut evidence = vec![-5.0; 4];
        evidence[2 * evidence_end] = 0.0;
        evidence[2 * evidence_end + 1] = 0.0;
        HeldOut {
            evidence: Some(evidence),
            case: CalibrationCase::new(logits, 0).expect("case"),
            ..case(0.01, 0.0, 0.0)
        }
    }

    #[test]
    fn the_ends_gate_lets_through_the_cases_where_network_and_evidence_agree_on_the_end() {
        let t = Temperatures::default();
        assert!(ends_margin_nats(&ended(0, 0), &t) > 4.0);
        assert!(ends_margin_nats(&ended(1, 0), &t) < -4.0);
        assert!(ends_margin_nats(&case(0.01, 0.0, 0.0), &t).is_nan());
        let cases = [ended(0, 0), ended(1, 1), ended(1, 1), ended(1, 0)];
        let shares = EnvelopeShares::both(1.0);
        assert!(shares.ends, "on unless ends=none");
        let e = fitted(&cases, shares);
        assert_eq!(e.ends_agree_share, Some(0.75));
        let verdicts: Vec<bool> = cases.iter().map(|c| inside(c, &e, &t)).collect();
        assert_eq!(verdicts, [true, true, true, false]);
        let off = EnvelopeShares::parse("1.0,ends=none")
            .expect("parses")
            .expect("an envelope");
        assert!(!off.ends);
        let e = fitted(&cases, off);
        assert_eq!(e.ends_agree_share, None);
        assert!(cases.iter().all(|c| inside(c, &e, &t)));
    }

    #[test]
    fn the_revolution_gate_is_on_by_default_and_its_share_counts_the_best_windows_holding_the_peak()
    {
        let t = Temperatures::default();
        // The network's likelier candidate is revolution 0 of end 0; `ended` gives both of the
        // end's revolutions the same evidence, whose peak is then its first bin (0).
        let agree = ended(0, 0);
        let mut disagree = ended(0, 0);
        disagree.evidence = Some(vec![-1.0, 0.0, -5.0, -5.0]);
        let cases = [agree.clone(), agree, disagree];
        let shares = EnvelopeShares::parse("1.0")
            .expect("parses")
            .expect("an envelope");
        assert!(shares.revolution, "on unless revolution=none");
        let e = fitted(&cases, shares);
        let share = e.revolution_agree_share.expect("gated");
        assert!((share - 2.0 / 3.0).abs() < 1e-6, "{share}");
        // It acts on decisions, not on the case: every case stays inside.
        assert!(cases.iter().all(|c| inside(c, &e, &t)));
        let off = EnvelopeShares::parse("1.0,revolution=none")
            .expect("parses")
            .expect("an envelope");
        let e = fitted(&cases, off);
        assert_eq!(e.revolution_agree_share, None);
        // Without evidence there is nothing to compare with: no gate.
        let bare = [case(0.01, 0.0, 0.0)];
        let e = fitted(&bare, shares);
        assert_eq!(e.revolution_agree_share, None);
    }
}
