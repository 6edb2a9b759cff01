//! The service's core, without HTTP: the loaded models and one predict request from its body
//! to the answer document (sync, so the fuzzer can feed it bodies in-process).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use base64::Engine;
use opde_api::{ApiError, Model, PredictReport, RuleChoice, Scene, one_line};
use opde_data::DepthOptions;
use opde_data::intrinsics::{check_depth_scale, parse_intrinsics};
use serde::Deserialize;

use crate::config::{Limits, ServeConfig};
use crate::metrics::Metrics;

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Model(#[from] ApiError),
    #[error("{0}")]
    Config(String),
}

/// A refused request: its HTTP status and opde's one-line message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    pub status: u16,
    pub message: String,
}

impl Refusal {
    pub fn bad(message: impl Into<String>) -> Self {
        Self {
            status: 400,
            message: message.into(),
        }
    }

    fn too_large(message: impl Into<String>) -> Self {
        Self {
            status: 413,
            message: message.into(),
        }
    }
}

impl From<ApiError> for Refusal {
    fn from(e: ApiError) -> Self {
        let status = match e {
            ApiError::Cancelled => 499,
            _ => 400,
        };
        Self {
            status,
            message: one_line(&e),
        }
    }
}

/// A predict request's body.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PredictRequest {
    model: Option<String>,
    cloud: CloudIn,
    /// What `opde predict --poses` accepts.
    poses: serde_json::Value,
    /// Picks the list of a per-image poses map.
    image: Option<u32>,
    policy: Option<String>,
    window_deg: Option<f32>,
    tau: Option<f32>,
    seed: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CloudIn {
    format: String,
    data_base64: String,
    /// What an `--intrinsics` file holds (a depth image only).
    intrinsics: Option<serde_json::Value>,
    depth_scale: Option<f32>,
}

/// The loaded models and what the service counts.
pub struct Service {
    models: BTreeMap<String, Arc<Model>>,
    pub limits: Limits,
    pub token: Option<String>,
    pub metrics: Metrics,
    pub workers: usize,
    pub queue: usize,
}

impl Service {
    /// Loads every model once; a bad folder or two folders of one name stop the start.
    pub fn load(config: &ServeConfig) -> Result<Self, ServiceError> {
        if config.models.is_empty() {
            return Err(ServiceError::Config("give at least one --model DIR".into()));
        }
        if config.workers == 0 {
            return Err(ServiceError::Config("--workers must be at least 1".into()));
        }
        let mut models = BTreeMap::new();
        for dir in &config.models {
            let name = dir
                .file_name()
                .and_then(|n| n.to_str())
                .ok_or_else(|| {
                    ServiceError::Config(format!("{}: a model folder needs a name", dir.display()))
                })?
                .to_string();
            let model = Model::load_cpu(dir)?;
            if models.insert(name.clone(), Arc::new(model)).is_some() {
                return Err(ServiceError::Config(format!(
                    "two model folders are named {name:?}: requests name a model by its folder's name, so rename one"
                )));
            }
        }
        Ok(Self {
            models,
            limits: config.limits,
            token: config.token.clone(),
            metrics: Metrics::default(),
            workers: config.workers,
            queue: config.queue,
        })
    }

    /// `GET /v1/models`: names, parts, certified rules.
    pub fn models_json(&self) -> serde_json::Value {
        let list: Vec<serde_json::Value> = self
            .models
            .iter()
            .map(|(name, m)| {
                let rules: Vec<String> = ["reflection", "pose"]
                    .iter()
                    .filter_map(|r| {
                        m.rule(&RuleChoice {
                            policy: r.to_string(),
                            ..RuleChoice::default()
                        })
                        .ok()
                        .map(|r| r.describe())
                    })
                    .collect();
                serde_json::json!({
                    "name": name,
                    "part": m.meta().object.name,
                    "obj_id": m.meta().obj_id,
                    "rules": rules,
                })
            })
            .collect();
        serde_json::json!({ "models": list })
    }

    /// One predict request, from its body to the answer (`opde predict --json`'s document).
    /// Stops early with status 499 once `cancel` is set. The text is serialised straight from
    /// the document (f32 numbers in their shortest form), as the command prints it.
    pub fn predict(&self, body: &[u8], cancel: &AtomicBool) -> Result<String, Refusal> {
        let req: PredictRequest = serde_json::from_slice(body)
            .map_err(|e| Refusal::bad(format!("the request body: {e}")))?;
        let model = match (&req.model, self.models.len()) {
            (Some(name), _) => self.models.get(name).ok_or_else(|| {
                Refusal::bad(format!(
                    "no model named {name:?}; this service has {}",
                    self.models.keys().cloned().collect::<Vec<_>>().join(", ")
                ))
            })?,
            (None, 1) => self.models.values().next().expect("one model"),
            (None, n) => {
                return Err(Refusal::bad(format!(
                    "this service has {n} models: name one in \"model\""
                )));
            }
        };
        let scene = self.scene(&req.cloud)?;
        let poses = opde_data::parse_poses(Path::new("request poses"), req.poses, req.image)
            .map_err(|e| Refusal::from(ApiError::from(e)))?;
        if poses.len() > self.limits.poses {
            return Err(Refusal::too_large(format!(
                "the request holds {} poses, more than the {} this service takes (--max-poses)",
                poses.len(),
                self.limits.poses
            )));
        }
        model.check_poses(&poses)?;
        let rule = model.rule(&RuleChoice {
            policy: req.policy.unwrap_or_else(|| "pose".into()),
            window_deg: req.window_deg.unwrap_or(opde_eval::DEFAULT_WINDOW_DEG),
            tau: req.tau,
        })?;
        let inits: Vec<_> = poses.iter().map(|p| p.cam_from_obj).collect();
        let results =
            model.predict_cancellable(&scene, &inits, &rule, req.seed.unwrap_or(0), cancel)?;
        for r in &results {
            let counter = match r.action() {
                Some(opde_eval::Action::Act) => &self.metrics.act,
                Some(opde_eval::Action::Reorient) => &self.metrics.reorient,
                None => &self.metrics.no_decision,
            };
            counter.fetch_add(1, Ordering::Relaxed);
        }
        let doc = PredictReport::new(model, rule, &results, None, false);
        serde_json::to_string(&doc).map_err(|e| Refusal {
            status: 500,
            message: format!("cannot encode the answer: {e}"),
        })
    }

    fn scene(&self, c: &CloudIn) -> Result<Scene, Refusal> {
        let format = match c.format.as_str() {
            "ply" | "pcd" | "npy" => c.format.as_str(),
            "depth_png" => "png",
            other => {
                return Err(Refusal::bad(format!(
                    "cloud.format {other:?}: expected ply, pcd, npy or depth_png"
                )));
            }
        };
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(c.data_base64.as_bytes())
            .map_err(|e| Refusal::bad(format!("cloud.data_base64: not base64: {e}")))?;
        let camera = match &c.intrinsics {
            Some(v) => Some(
                parse_intrinsics(Path::new("request cloud.intrinsics"), v)
                    .map_err(|e| Refusal::from(ApiError::from(e)))?,
            ),
            None => None,
        };
        if let Some(s) = c.depth_scale {
            check_depth_scale(s).map_err(|m| Refusal::bad(format!("cloud.depth_scale: {m}")))?;
        }
        let name = format!("request cloud ({})", c.format);
        let scene = Scene::parse(
            Path::new(&name),
            format,
            &bytes,
            &DepthOptions {
                camera,
                depth_scale: c.depth_scale,
            },
        )?;
        if scene.len() > self.limits.points {
            return Err(Refusal::too_large(format!(
                "the cloud holds {} points, more than the {} this service takes (--max-points)",
                scene.len(),
                self.limits.points
            )));
        }
        Ok(scene)
    }
}
