//! Inference for one part: a loaded model scores every candidate of the grid for an initial
//! pose and returns the pose distribution with the per-stage times of the paper's Table IV.

use std::path::Path;
use std::time::Duration;

use burn::prelude::*;
use opde_eval::{PoseDistribution, RevolutionCheck, Temperatures};
use opde_geom::nalgebra::Point3;
use opde_geom::refine::AxisHalves;
use opde_geom::{CandidateGrid, CropSource, Pose, SymmetryFrame};

use crate::checkpoint::{ModelMeta, load_model};
use crate::input::{Axes, crop_points, prepare};
use crate::network::{CpuNet, InputTensors, NetTimes, PoseNet};
use crate::{AxisRefiner, EvidenceTerm, GeometricEvidence, ModelError, PreparedInput};

/// Wall time of each inference stage once the scene is loaded.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    pub crop_normals: Duration,
    pub refine: Duration,
    pub encoder: Duration,
    pub nearest: Duration,
    pub aggregator: Duration,
    pub head: Duration,
    /// The geometric evidence of every candidate (zero for a model without it).
    pub evidence: Duration,
}

impl StageTimes {
    pub fn total(&self) -> Duration {
        self.crop_normals
            + self.refine
            + self.encoder
            + self.nearest
            + self.aggregator
            + self.head
            + self.evidence
    }

    /// `(name, time)` rows in pipeline order.
    pub fn rows(&self) -> [(&'static str, Duration); 7] {
        [
            ("crop + normals", self.crop_normals),
            ("axis refinement", self.refine),
            ("encoder", self.encoder),
            ("nearest neighbours", self.nearest),
            ("aggregator", self.aggregator),
            ("head", self.head),
            ("geometric evidence", self.evidence),
        ]
    }
}

/// One initial pose's result.
#[derive(Debug, Clone)]
pub struct Prediction {
    pub distribution: PoseDistribution,
    /// Scene points within the crop (before resampling to N).
    pub points_in_crop: usize,
    /// The crop centre, camera frame (mm).
    pub centre_cam: Point3<f32>,
    /// The axes the candidates revolved about (refined, or the initial pose's own).
    pub halves: AxisHalves,
    /// What each half's axis fit did (empty without refinement).
    pub fits: Vec<crate::FitMeasure>,
    /// The geometric evidence's log-odds for the likelier end (`opde_model::ends_margin_nats`);
    /// `None` for a model without the evidence term.
    pub ends_margin_nats: Option<f32>,
    pub times: StageTimes,
}

impl Prediction {
    /// The most likely pose, `cam_from_obj`: the most likely candidate about its half's axis.
    pub fn most_likely_pose(&self, frame: &SymmetryFrame) -> Pose {
        let grid = self.distribution.grid();
        self.halves.candidate(grid, self.distribution.most_likely()) * frame.sym_from_obj()
    }
}

/// A model ready to score: weights, metadata and the device they live on.
pub struct Predictor {
    /// None for a model that scores by the geometry alone and was saved without weights.
    net: Option<PoseNet>,
    /// The plain-Rust forward pass of the same weights, on the CPU device (`network::cpu`).
    cpu_net: Option<CpuNet>,
    meta: ModelMeta,
    grid: CandidateGrid,
    refiner: Option<AxisRefiner>,
    evidence: Option<(EvidenceTerm, GeometricEvidence)>,
    device: Device,
}

impl Predictor {
    /// Loads a model folder (`model.safetensors` + `model.json`; a geometry-only model may
    /// come without the weights).
    pub fn load(dir: &Path, device: &Device) -> Result<Self, ModelError> {
        let (net, meta) = load_model(dir, device)?;
        let evidence = match &meta.evidence {
            Some(term) => {
                let grid = CandidateGrid::new(meta.config.grid_step_deg)?;
                let body = meta.revolution_body.as_ref();
                Some((
                    *term,
                    GeometricEvidence::load(dir, &meta.object, body, &grid, term)?,
                ))
            }
            None => None,
        };
        let mut p = Self::new(net, meta, device)?;
        p.evidence = evidence;
        Ok(p)
    }

    /// Removes the evidence term (the network alone from now on) and returns it.
    pub fn take_evidence(&mut self) -> Option<(EvidenceTerm, GeometricEvidence)> {
        self.meta.evidence = None;
        self.evidence.take()
    }

    /// Scores with `term` and `evidence` from now on (the network alone with `None`); the
    /// metadata records the term.
    pub fn set_evidence(&mut self, evidence: Option<(EvidenceTerm, GeometricEvidence)>) {
        self.meta.evidence = evidence.as_ref().map(|(t, _)| *t);
        self.evidence = evidence;
    }

    /// A predictor of `net` (none: the model must score by the geometry alone, and its
    /// evidence must be set before it predicts) for the part and config in `meta`.
    pub fn new(net: Option<PoseNet>, meta: ModelMeta, device: &Device) -> Result<Self, ModelError> {
        if net.is_none() && !meta.geometry_only() {
            return Err(ModelError::DamagedModel(
                "a model without a network must score by the geometry alone (model.json's evidence with \"network\": false)".into(),
            ));
        }
        let grid = CandidateGrid::new(meta.config.grid_step_deg)?;
        let mut refiner = match (&meta.config.refine_axis, &meta.revolution_body) {
            (false, _) => None,
            (true, Some(body)) => Some(AxisRefiner::from_profile(body)?),
            (true, None) => {
                return Err(ModelError::DamagedModel(
                    "the model refines the axis but its model.json holds no revolution_body: the folder is damaged or was edited by hand; re-save it with `opde train`".into(),
                ));
            }
        };
        if let Some(r) = &mut refiner {
            r.envelope = meta.certification.as_ref().and_then(|c| c.envelope.clone());
        }
        let cpu_net = match &net {
            Some(net) if *device == Device::flex() => Some(CpuNet::of(net)?),
            _ => None,
        };
        Ok(Self {
            net,
            cpu_net,
            meta,
            grid,
            refiner,
            evidence: None,
            device: device.clone(),
        })
    }

    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// Whether the model holds a network (a geometry-only model may not).
    pub fn has_network(&self) -> bool {
        self.net.is_some()
    }

    /// Gates fits by `envelope` from now on (none: every fit the refinement accepts);
    /// calibration measures cases without it. The metadata is unchanged.
    pub fn set_envelope_gate(&mut self, envelope: Option<crate::Envelope>) {
        if let Some(r) = &mut self.refiner {
            r.envelope = envelope;
        }
    }

    pub fn grid(&self) -> &CandidateGrid {
        &self.grid
    }

    /// The distribution over the grid for one initial pose. `seed` fixes the resampling of the
    /// crop, so the same inputs give the same output.
    pub fn predict(
        &self,
        cloud: &(impl CropSource + ?Sized),
        cam_from_obj_init: &Pose,
        seed: u64,
    ) -> Result<Prediction, ModelError> {
        self.score(&self.prepare(cloud, cam_from_obj_init, seed)?)
    }

    /// The network's input for one initial pose: the model's crop, keypoints and offsets.
    pub fn prepare(
        &self,
        cloud: &(impl CropSource + ?Sized),
        cam_from_obj_init: &Pose,
        seed: u64,
    ) -> Result<PreparedInput, ModelError> {
        prepare(
            cloud,
            &self.meta.object,
            cam_from_obj_init,
            &self.meta.config,
            self.refiner.as_ref().map_or(Axes::Initial, Axes::Refine),
            seed,
        )
    }

    /// The scene points (camera frame, mm) of the crop [`Predictor::prepare`] takes around
    /// `cam_from_obj_init`, whether or not that pose can be scored.
    pub fn crop(
        &self,
        cloud: &(impl CropSource + ?Sized),
        cam_from_obj_init: &Pose,
    ) -> Vec<Point3<f32>> {
        crop_points(
            cloud,
            &self.meta.object,
            cam_from_obj_init,
            &self.meta.config,
        )
    }

    /// The raw logits over the whole grid (before calibration): the network's, with the
    /// model's evidence term when it has one; and the times.
    pub fn logits(&self, x: &PreparedInput) -> Result<(Vec<f32>, StageTimes), ModelError> {
        let (network, evidence, times) = self.scores(x)?;
        Ok((self.combined(network, evidence.as_deref()), times))
    }

    fn combined(&self, network: Vec<f32>, evidence: Option<&[f32]>) -> Vec<f32> {
        match (&self.evidence, evidence) {
            (Some((term, _)), Some(e)) => term.combine(&network, e, 2),
            _ => network,
        }
    }

    /// The network's raw logits (zeros when the model scores by the evidence alone) and, for a
    /// model with an evidence term, the evidence's log-likelihoods, apart (calibration weighs
    /// them).
    #[allow(clippy::type_complexity)]
    pub fn scores(
        &self,
        x: &PreparedInput,
    ) -> Result<(Vec<f32>, Option<Vec<f32>>, StageTimes), ModelError> {
        let mut times = StageTimes {
            crop_normals: x.times.crop_normals,
            refine: x.times.refine,
            nearest: x.times.nearest,
            ..StageTimes::default()
        };
        let network = match &self.evidence {
            Some((term, _)) if !term.network => vec![0.0; x.candidates],
            _ => {
                let (logits, net) = self.network_logits(x)?;
                times.encoder = net.encoder;
                times.aggregator = net.aggregator;
                times.head = net.head;
                logits
            }
        };
        let evidence = self.evidence_scores(x)?.map(|(e, t)| {
            times.evidence = t;
            e
        });
        Ok((network, evidence, times))
    }

    /// The evidence's log-likelihoods of every candidate and the time they took; `None` for a
    /// model without the term.
    pub fn evidence_scores(
        &self,
        x: &PreparedInput,
    ) -> Result<Option<(Vec<f32>, Duration)>, ModelError> {
        let Some((_, evidence)) = &self.evidence else {
            return Ok(None);
        };
        if x.candidates != self.grid.len() {
            return Err(ModelError::InputMismatch(format!(
                "the geometric evidence scores the whole grid ({} candidates), the input holds {}",
                self.grid.len(),
                x.candidates
            )));
        }
        let t0 = std::time::Instant::now();
        let e = evidence.log_likelihoods(x);
        Ok(Some((e, t0.elapsed())))
    }

    /// The part's evidence, for a model with the term.
    pub fn evidence(&self) -> Option<&GeometricEvidence> {
        self.evidence.as_ref().map(|(_, e)| e)
    }

    /// The network's raw logits over the whole grid and its times.
    pub fn network_logits(&self, x: &PreparedInput) -> Result<(Vec<f32>, NetTimes), ModelError> {
        if let Some(net) = &self.cpu_net {
            return net.forward(x);
        }
        let Some(net) = &self.net else {
            return Err(ModelError::NoNetwork);
        };
        let tensors = InputTensors::new(x, &self.device);
        let (logits, net_times) = net.forward_timed(&tensors);
        let logits = logits
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ModelError::Numerics(format!("logits are not f32: {e:?}")))?;
        Ok((logits, net_times))
    }

    /// Scores a prepared input (the whole grid), with the model's calibrated temperatures.
    /// A model whose envelope gates the ends refuses a distribution whose likelier end the
    /// evidence does not favour ([`ModelError::EndsDisagree`]); one whose envelope gates the
    /// revolution checks the distribution's windowed decisions against the evidence's peaks
    /// ([`PoseDistribution::with_revolution_check`]).
    pub fn score(&self, x: &PreparedInput) -> Result<Prediction, ModelError> {
        let (network, evidence, times) = self.scores(x)?;
        let mut logits = self.combined(network, evidence.as_deref());
        let t = self.meta.temperatures();
        if t != Temperatures::default() {
            logits = t.apply(&logits, 2);
        }
        let mut distribution = PoseDistribution::from_logits(self.grid, &logits)
            .map_err(|e| ModelError::Numerics(e.to_string()))?;
        let likelier =
            usize::from(distribution.reflection_mass(1) > distribution.reflection_mass(0));
        let ends_margin = evidence
            .as_deref()
            .map(|e| crate::ends_margin_nats(likelier, e));
        let envelope = self.refiner.as_ref().and_then(|r| r.envelope.as_ref());
        let gates_ends = envelope.is_some_and(|e| e.ends_agree_share.is_some());
        let gates_revolution = envelope.is_some_and(|e| e.revolution_agree_share.is_some());
        let no_evidence = |gate: &str| {
            ModelError::DamagedModel(format!(
                "the certificate's envelope gates the {gate} by the geometric evidence, which this model does not score with: calibrate it again (`opde calibrate`)"
            ))
        };
        if gates_ends {
            crate::ends_gate(ends_margin.ok_or_else(|| no_evidence("ends"))?)?;
        }
        if gates_revolution {
            let e = evidence
                .as_deref()
                .ok_or_else(|| no_evidence("revolution"))?;
            let check = RevolutionCheck::from_scores(e).ok_or_else(|| {
                ModelError::InputMismatch(
                    "the evidence does not score two reflection halves".into(),
                )
            })?;
            distribution = distribution.with_revolution_check(check);
        }
        Ok(Prediction {
            distribution,
            points_in_crop: x.points_in_crop,
            centre_cam: x.centre_cam,
            halves: x.halves,
            fits: x.fits.clone(),
            ends_margin_nats: ends_margin,
            times,
        })
    }
}
