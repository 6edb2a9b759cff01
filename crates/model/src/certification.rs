//! Certified decision thresholds as `model.json` keeps them (`opde calibrate` writes them), and
//! the rules every command decides with: the certified threshold of each rule by default, a
//! rule that could not be certified deciding nothing, `--tau` overriding both.

use opde_data::bop::SplitDigest;
use opde_eval::{Bootstrap, Certificate};
use opde_geom::PoseNoise;
use serde::{Deserialize, Serialize};

/// Where held-out data came from: its digest, or (models calibrated before digests) a folder
/// name as text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum DataRef {
    Digest(SplitDigest),
    Legacy(String),
}

impl DataRef {
    /// Short text for headers: `dataset/split (seed S, sha256 0123abcd…)`.
    pub fn describe(&self) -> String {
        match self {
            DataRef::Digest(d) => format!(
                "{}/{} ({} scenes{}, sha256 {}…)",
                d.dataset,
                d.split,
                d.scenes,
                d.seed.map_or(String::new(), |s| format!(", seed {s}")),
                &d.sha256[..d.sha256.len().min(12)]
            ),
            DataRef::Legacy(text) => text.clone(),
        }
    }

    pub fn split(&self) -> Option<&str> {
        match self {
            DataRef::Digest(d) => Some(&d.split),
            DataRef::Legacy(_) => None,
        }
    }
}

/// One certified rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CertifiedRule {
    /// `reflection`, `pose`, `N-fold`, `N-fold+reflection`.
    pub rule: String,
    /// The window of a windowed rule, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_deg: Option<f32>,
    pub certificate: Certificate,
    /// The scene-level bootstrap of the certified threshold's bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bootstrap: Option<Bootstrap>,
    /// Share of the held-out cases the rule decides at τ = the target (uncertified), used to
    /// say how many scenes a certification would need.
    pub coverage_at_target: f64,
    /// The rule's own revolution temperature as a power on the model's calibrated revolution,
    /// fitted on the fitting split for a rule that merges bins (n-fold, ends-alike;
    /// `opde_eval::fit_revolution_power`); the certificate holds with it. `None`: the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revolution_power: Option<f32>,
}

/// What certification used and concluded (`model.json`'s `certification`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Certification {
    pub target: f64,
    pub alpha: f64,
    /// The loosest threshold certification could pick (`opde calibrate --min-tau`).
    #[serde(default)]
    pub min_tau: f32,
    /// The temperatures the thresholds hold for: new temperatures void them.
    pub revolution_temperature: f32,
    pub reflection_temperature: f32,
    pub data: DataRef,
    /// How the initial poses of the held-out cases were drawn (one per instance).
    pub pose_noise: PoseNoise,
    pub seed: u64,
    pub min_visib: f32,
    pub rules: Vec<CertifiedRule>,
    /// What the certificate covers; `None` in a model.json written before envelopes (it
    /// decides as it did then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub envelope: Option<Envelope>,
}

/// The cases a certificate covers (docs/robustness.md): a case outside is refused with the
/// gate's reason instead of decided. Fitted on the fitting split (val), so that the thresholds
/// certified behind it on cal, and the test split, are not looked at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// The largest data-alone standard deviation of a fitted axis's position (mm,
    /// `FitMeasure::position_sd_mm`): beyond it, the initial pose's prior rather than the view
    /// places the axis, and a worse estimator than certified would go unnoticed.
    pub position_sd_mm: f32,
    /// The largest data-alone standard deviation of a fitted axis's direction (degrees,
    /// `FitMeasure::tilt_sd_deg`, the worse half's): beyond it, the view does not hold the axis's
    /// direction as it did in the cases certified (a body fitted across clutter). `None`: not
    /// gated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_sd_deg: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_quantile: Option<f32>,
    /// The smallest support of the fitted part's worse-supported end (a share of its rays, the
    /// better-supported half's, `opde_model::best_half_end_support`): below it, the body
    /// reaches past what the view shows of the part (a fit slid along it onto clutter). A lower
    /// bound, fitted so that its share of the fitting split lies at or above it. `None`: not
    /// gated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_support: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_support_quantile: Option<f32>,
    /// The largest share of the rays through the fitted part that see behind it
    /// (`FitMeasure::behind_share`): beyond it, the crop does not look like this part at this
    /// pose. `None` in an envelope made before this gate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub behind_share: Option<f32>,
    /// The largest share of the rays through the *better-fitting* half's part that see behind
    /// it (`opde_model::best_half_behind_share`): beyond it, the crop does not look like this
    /// part either way up. Unlike `behind_share` it does not refuse a part whose wrong end's body
    /// overhangs the background. `None`: no such gate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_half_behind_share: Option<f32>,
    /// The share within `best_half_behind_share`, when set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_half_quantile: Option<f32>,
    /// The coarsest sampling of the part (mm per pixel at its distance, `FitMeasure::pitch_mm`;
    /// the fitting split's quantile with 10 % slack, `opde_api::calibrate::PITCH_SLACK`):
    /// beyond it, the view comes from another camera or distance than certified. `None`: not
    /// gated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch_mm: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch_quantile: Option<f32>,
    /// The largest surface residual RMS about the better-fitting half's part
    /// (`opde_model::best_half_rms_mm`): beyond it, the sensor is noisier than certified.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_mm: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_quantile: Option<f32>,
    /// The ends gate, when set: the geometric evidence must favour the end the distribution
    /// makes likelier (`opde_model::ends_margin_nats` ≥ 0), as the network and the part's mesh
    /// agree in the cases certified. Nothing is fitted; the value is the share of the fitting
    /// split's scored cases it let through. `None`: not gated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ends_agree_share: Option<f32>,
    /// The revolution gate, when set: a windowed decision's window must hold the revolution the
    /// geometric evidence reads best (`opde_eval::RevolutionCheck`), as the network and the
    /// part's mesh agree in the decisions certified. Nothing is fitted; the value is the share
    /// of the fitting split's scored cases whose best 15° window holds the evidence's peak.
    /// `None`: not gated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revolution_agree_share: Option<f32>,
    /// The share of the fitting split's scored cases within each bound (the position bound's
    /// alone when `behind_quantile` is set).
    pub quantile: f32,
    /// The share within the behind bound, when it was chosen apart from the position bound's
    /// (`opde calibrate --envelope position=Q,behind=Q`); `None`: `quantile`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub behind_quantile: Option<f32>,
    pub data: DataRef,
}

impl Envelope {
    /// The gates' bounds with the share of the fitting split each covered, in words.
    pub fn describe(&self) -> String {
        let mut clauses = vec![(
            format!(
                "the view pins the fitted axis to ±{:.3} mm or better",
                self.position_sd_mm
            ),
            self.quantile,
        )];
        let share = |q: Option<f32>| q.unwrap_or(self.quantile);
        if let Some(t) = self.tilt_sd_deg {
            clauses.push((
                format!("its direction to ±{t:.2}° or better"),
                share(self.tilt_quantile),
            ));
        }
        if let Some(s) = self.end_support {
            clauses.push((
                format!(
                    "at least {:.0} % of the rays through each end of the fitted part meet it",
                    s * 100.0
                ),
                share(self.end_support_quantile),
            ));
        }
        if let Some(b) = self.behind_share {
            clauses.push((
                format!(
                    "at most {:.1} % of the rays through the fitted part see behind it",
                    b * 100.0
                ),
                share(self.behind_quantile),
            ));
        }
        if let Some(b) = self.best_half_behind_share {
            clauses.push((
                format!(
                    "at most {:.1} % of the rays through the better-fitting half's part see behind it",
                    b * 100.0
                ),
                share(self.best_half_quantile),
            ));
        }
        if let Some(p) = self.pitch_mm {
            clauses.push((
                format!("the view samples the part every {p:.3} mm or finer"),
                share(self.pitch_quantile),
            ));
        }
        if let Some(r) = self.rms_mm {
            clauses.push((
                format!("the surface residuals stay within {r:.3} mm RMS"),
                share(self.rms_quantile),
            ));
        }
        if let Some(q) = self.ends_agree_share {
            clauses.push((
                "the part's geometry favours the end the network reads".to_string(),
                q,
            ));
        }
        if let Some(q) = self.revolution_agree_share {
            clauses.push((
                "a decided window holds the revolution the part's geometry reads inside its end bins".to_string(),
                q,
            ));
        }
        let pct = |q: f32| {
            let s = format!("{:.1}", q * 100.0);
            s.strip_suffix(".0").map_or(s.clone(), str::to_string)
        };
        let shares = if clauses.iter().all(|(_, q)| *q == self.quantile) {
            format!("each bound the {} %", pct(self.quantile))
        } else {
            let listed: Vec<String> = clauses
                .iter()
                .map(|(_, q)| format!("{} %", pct(*q)))
                .collect();
            format!("the bounds the {}", listed.join(", "))
        };
        let words: Vec<&str> = clauses.iter().map(|(c, _)| c.as_str()).collect();
        let joined = match words.split_last() {
            Some((last, [])) => (*last).to_string(),
            Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
            None => String::new(),
        };
        format!("{joined} ({shares} of {} it covered)", self.data.describe())
    }

    /// Every bound with its share, for validation.
    fn bounds(&self) -> [(Option<f32>, Option<f32>); 8] {
        [
            (self.tilt_sd_deg, self.tilt_quantile),
            (self.end_support, self.end_support_quantile),
            (self.behind_share, self.behind_quantile),
            (self.best_half_behind_share, self.best_half_quantile),
            (self.pitch_mm, self.pitch_quantile),
            (self.rms_mm, self.rms_quantile),
            (None, self.ends_agree_share),
            (None, self.revolution_agree_share),
        ]
    }
}

impl Certification {
    /// What makes a certification unusable (a hand-edited or damaged model.json), if anything:
    /// target and α outside (0, 1), a threshold outside (0, 1], a rule's revolution power
    /// outside ⅛ to 8 (NaN included).
    pub fn invalid(&self) -> Option<String> {
        let open_unit = |x: f64| x > 0.0 && x < 1.0;
        if !open_unit(self.target) || !open_unit(self.alpha) {
            return Some(format!(
                "target {} and α {} must lie strictly between 0 and 1",
                self.target, self.alpha
            ));
        }
        if let Some(e) = &self.envelope {
            let share = |x: f32| (0.0..=1.0).contains(&x);
            let spread = e.position_sd_mm.is_finite() && e.position_sd_mm > 0.0;
            let positive_share = |q: f32| share(q) && q > 0.0;
            let positive = |x: f32| x.is_finite() && x > 0.0;
            let [tilt, support, behind, best_half, pitch, rms, _, _] = e.bounds();
            let shares_ok = e.bounds().iter().all(|(_, q)| q.is_none_or(positive_share));
            if !(spread
                && tilt.0.is_none_or(positive)
                && support.0.is_none_or(share)
                && behind.0.is_none_or(share)
                && best_half.0.is_none_or(share)
                && pitch.0.is_none_or(positive)
                && rms.0.is_none_or(positive)
                && positive_share(e.quantile)
                && shares_ok)
            {
                return Some(format!(
                    "the envelope's bounds (±{} mm, ±{:?}°, {:?} end support, {:?} and {:?} behind, {:?} mm per pixel, {:?} mm RMS; shares {} and {:?}) must be positive spreads and shares within [0, 1]",
                    e.position_sd_mm,
                    e.tilt_sd_deg,
                    e.end_support,
                    e.behind_share,
                    e.best_half_behind_share,
                    e.pitch_mm,
                    e.rms_mm,
                    e.quantile,
                    e.bounds().map(|(_, q)| q)
                ));
            }
        }
        self.rules
            .iter()
            .find_map(|r| match r.certificate.threshold {
                Some(t) if !(t > 0.0 && t <= 1.0) => {
                    Some(format!("the {} threshold is {t}, outside (0, 1]", r.rule))
                }
                _ => match r.revolution_power {
                    Some(k) if !(0.125..=8.0).contains(&k) => Some(format!(
                        "the {} rule's revolution power is {k}, outside the fitted range ⅛ to 8",
                        r.rule
                    )),
                    _ => None,
                },
            })
    }

    /// The envelope in words, or that this certificate records none.
    pub fn covers(&self) -> String {
        match &self.envelope {
            Some(e) => format!("certificate covers: {}", e.describe()),
            None => "certificate records no envelope (made before envelopes): it holds for initial poses like those it was certified with".into(),
        }
    }

    pub fn rule(&self, label: &str, window_deg: Option<f32>) -> Option<&CertifiedRule> {
        self.rules
            .iter()
            .find(|r| r.rule == label && (label == "reflection" || r.window_deg == window_deg))
    }
}

/// Why a certificate without a threshold decides nothing, and how much data would change that.
pub fn not_certified_reason(r: &CertifiedRule, cases_per_scene: Option<f64>) -> String {
    let c = &r.certificate;
    let mut why = format!(
        "{} held-out cases gave no threshold with precision ≥ {:.1} % at {:.0} % confidence; that needs ≥ {} decisions all right",
        c.cases,
        c.target * 100.0,
        (1.0 - c.alpha) * 100.0,
        c.min_decisions
    );
    if r.coverage_at_target > 0.0 {
        let cases = (c.min_decisions as f64 / r.coverage_at_target).ceil();
        why.push_str(&format!(
            "; at its coverage of {:.1} % that is ≈ {cases:.0} cases",
            r.coverage_at_target * 100.0
        ));
        if let Some(per) = cases_per_scene.filter(|&p| p > 0.0) {
            why.push_str(&format!(" ≈ {:.0} cal scenes", (cases / per).ceil()));
        }
    } else {
        why.push_str("; it decided nothing at τ = the target either");
    }
    why
}
