//! `opde` for Python: a thin shell over `opde-api`. numpy arrays in and out (float32 or float64
//! in, one copy into opde's f32 points), the interpreter released while opde computes, and
//! every refusal raised as `opde.OpdeError` (a `ValueError`) with opde's one-line message.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use numpy::ndarray::{Array1, Array2, ArrayView3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use opde_api::{ApiError, Model as ApiModel, PoseResult, RuleChoice, Scene as ApiScene, one_line};
use opde_data::DepthOptions;
use opde_data::intrinsics::{parse_intrinsics, read_intrinsics};
use opde_geom::Pose;
use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::pose::{pose_from_matrix, pose_to_matrix};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(
    _opde,
    OpdeError,
    PyValueError,
    "An input opde refuses (a wrong shape, NaN, metres for millimetres, a non-rigid pose, an unreadable file, a model for another part), with opde's one-line message."
);

fn err(e: ApiError) -> PyErr {
    OpdeError::new_err(one_line(&e))
}

fn bad(message: impl Into<String>) -> PyErr {
    OpdeError::new_err(message.into())
}

/// An `(N, 3)` array of float32 or float64 as opde's rows (the one copy; a C-contiguous
/// float32 array is read as one slice).
fn rows3<R>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    row: impl Fn(f32, f32, f32) -> R,
) -> PyResult<Vec<R>> {
    let check = |shape: &[usize]| -> PyResult<()> {
        if shape.len() != 2 || shape[1] != 3 {
            return Err(bad(format!(
                "{what} must be an (N, 3) array of x, y, z in mm, got shape {shape:?}"
            )));
        }
        Ok(())
    };
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f32>>() {
        check(a.shape())?;
        if let Ok(flat) = a.as_slice() {
            return Ok(flat
                .chunks_exact(3)
                .map(|c| row(c[0], c[1], c[2]))
                .collect());
        }
        return Ok(a
            .as_array()
            .rows()
            .into_iter()
            .map(|r| row(r[0], r[1], r[2]))
            .collect());
    }
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f64>>() {
        check(a.shape())?;
        let f = |v: f64| v as f32;
        if let Ok(flat) = a.as_slice() {
            return Ok(flat
                .chunks_exact(3)
                .map(|c| row(f(c[0]), f(c[1]), f(c[2])))
                .collect());
        }
        return Ok(a
            .as_array()
            .rows()
            .into_iter()
            .map(|r| row(f(r[0]), f(r[1]), f(r[2])))
            .collect());
    }
    Err(bad(format!(
        "{what} must be a float32 or float64 numpy array of shape (N, 3)"
    )))
}

/// A `(K, 4, 4)` (or one `(4, 4)`) array of `cam_from_obj` poses, each through the rigidity
/// check every pose file goes through.
fn poses_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Pose>> {
    fn collect<T: Copy + Into<f64>>(a: ArrayView3<'_, T>) -> Vec<[[f32; 4]; 4]> {
        a.outer_iter()
            .map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m[[i, j]].into() as f32)))
            .collect()
    }
    // The shape first: the matrices are read by index.
    let shape_ok = obj
        .cast::<numpy::PyUntypedArray>()
        .map(|a| {
            let s = a.shape();
            (s.len() == 3 && s[1] == 4 && s[2] == 4) || (s.len() == 2 && s == [4, 4])
        })
        .unwrap_or(false);
    if !shape_ok {
        return Err(bad(
            "poses must be a float32 or float64 numpy array of shape (K, 4, 4) or (4, 4) (cam_from_obj, mm)",
        ));
    }
    let matrices = if let Ok(a) = obj.extract::<PyReadonlyArray3<'_, f32>>() {
        collect(a.as_array())
    } else if let Ok(a) = obj.extract::<PyReadonlyArray3<'_, f64>>() {
        collect(a.as_array())
    } else if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f64>>() {
        collect(a.as_array().insert_axis(numpy::ndarray::Axis(0)))
    } else if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f32>>() {
        collect(a.as_array().insert_axis(numpy::ndarray::Axis(0)))
    } else {
        return Err(bad(
            "poses must be a float32 or float64 numpy array of shape (K, 4, 4) (cam_from_obj, mm)",
        ));
    };
    matrices
        .iter()
        .enumerate()
        .map(|(i, m)| pose_from_matrix(m).map_err(|e| bad(format!("pose {i}: {e}"))))
        .collect()
}

fn matrix<'py>(py: Python<'py>, pose: &Pose) -> Bound<'py, PyArray2<f32>> {
    let m = pose_to_matrix(pose);
    Array2::from_shape_fn((4, 4), |(i, j)| m[i][j]).into_pyarray(py)
}

/// A checked, indexed scene: predict many times against it without indexing it again.
#[pyclass(frozen, module = "opde")]
struct Scene {
    inner: Arc<ApiScene>,
}

#[pymethods]
impl Scene {
    /// A scene of `points` (N, 3) in mm, camera frame, with optional unit `normals` (N, 3).
    #[new]
    #[pyo3(signature = (points, normals=None))]
    fn new(
        py: Python<'_>,
        points: &Bound<'_, PyAny>,
        normals: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let pts = rows3(points, "points", Point3::new)?;
        let nrm = normals
            .map(|n| rows3(n, "normals", Vector3::new))
            .transpose()?;
        let scene = py.detach(|| ApiScene::from_vecs(pts, nrm)).map_err(err)?;
        Ok(Self {
            inner: Arc::new(scene),
        })
    }

    /// Reads any cloud opde reads straight into a scene (no numpy arrays on the way: the
    /// fastest path for a cell that only predicts on it): PLY, PCD, NPY, or a depth PNG with
    /// `intrinsics` (a path or a dict) and `depth_scale` mm per unit.
    #[staticmethod]
    #[pyo3(signature = (path, intrinsics=None, depth_scale=None))]
    fn read(
        py: Python<'_>,
        path: PathBuf,
        intrinsics: Option<&Bound<'_, PyAny>>,
        depth_scale: Option<f32>,
    ) -> PyResult<Self> {
        let camera = intrinsics.map(|i| intrinsics_of(py, i)).transpose()?;
        let options = DepthOptions {
            camera,
            depth_scale,
        };
        let scene = py.detach(|| ApiScene::read(&path, &options)).map_err(err)?;
        Ok(Self {
            inner: Arc::new(scene),
        })
    }

    /// Points in the scene (non-finite ones dropped).
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Points dropped on the way in (a NaN or infinite coordinate).
    #[getter]
    fn dropped(&self) -> usize {
        self.inner.dropped
    }

    /// Normals that were zero or not finite (all normals are then re-estimated).
    #[getter]
    fn bad_normals(&self) -> usize {
        self.inner.bad_normals
    }
}

/// A model folder, loaded once.
#[pyclass(frozen, module = "opde")]
struct Model {
    inner: Arc<ApiModel>,
}

/// One initial pose's result.
#[pyclass(frozen, module = "opde")]
struct Result {
    model: Arc<ApiModel>,
    inner: PoseResult,
}

fn rule_choice(policy: &str, window_deg: f32, tau: Option<f32>) -> RuleChoice {
    RuleChoice {
        policy: policy.to_string(),
        window_deg,
        tau,
    }
}

#[pymethods]
impl Model {
    /// Loads a model folder (`model.json`, `model.safetensors`, the evidence files).
    #[new]
    #[pyo3(signature = (path, device="cpu"))]
    fn new(py: Python<'_>, path: PathBuf, device: &str) -> PyResult<Self> {
        let device = opde_model::device_by_name(device).map_err(|e| err(e.into()))?;
        let model = py.detach(|| ApiModel::load(&path, &device)).map_err(err)?;
        Ok(Self {
            inner: Arc::new(model),
        })
    }

    /// The part's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.meta().object.name.clone()
    }

    /// The part's obj_id in its dataset, if the model records one.
    #[getter]
    fn obj_id(&self) -> Option<u32> {
        self.inner.meta().obj_id
    }

    /// Revolution bins per reflection half (360 on the 1° grid).
    #[getter]
    fn revolutions(&self) -> u32 {
        self.inner.grid().revolutions()
    }

    /// Each rule's threshold and what it rests on, as `opde predict` prints them.
    #[pyo3(signature = (rules=vec!["reflection".to_string(), "pose".to_string()], window_deg=15.0))]
    fn describe_rules(&self, rules: Vec<String>, window_deg: f32) -> PyResult<Vec<String>> {
        rules
            .iter()
            .map(|r| {
                self.inner
                    .rule(&rule_choice(r, window_deg, None))
                    .map(|r| r.describe())
                    .map_err(err)
            })
            .collect()
    }

    /// Every initial pose against one scene: `scene` an `opde.Scene` or points (N, 3) in mm
    /// (with `normals`); `poses` (K, 4, 4) `cam_from_obj`. Decided under `policy` (`pose`,
    /// `reflection`, `N-fold`, `N-fold+reflection`) at the model's certified threshold, or at
    /// `tau`. A pose opde cannot judge gives a result with `no_decision` set; it never raises.
    /// `seed` fixes the crop's resampling: the same inputs give what `opde predict` gives.
    #[pyo3(signature = (scene, poses, normals=None, seed=0, policy="pose", window_deg=15.0, tau=None))]
    #[allow(clippy::too_many_arguments)]
    fn predict(
        &self,
        py: Python<'_>,
        scene: &Bound<'_, PyAny>,
        poses: &Bound<'_, PyAny>,
        normals: Option<&Bound<'_, PyAny>>,
        seed: u64,
        policy: &str,
        window_deg: f32,
        tau: Option<f32>,
    ) -> PyResult<Vec<Result>> {
        let scene = match scene.cast::<Scene>() {
            Ok(s) => s.get().inner.clone(),
            Err(_) => Scene::new(py, scene, normals)?.inner,
        };
        let poses = poses_of(poses)?;
        let rule = self
            .inner
            .rule(&rule_choice(policy, window_deg, tau))
            .map_err(err)?;
        let model = self.inner.clone();
        let results = py
            .detach(|| model.predict(&scene, &poses, &rule, seed))
            .map_err(err)?;
        Ok(results
            .into_iter()
            .map(|inner| Result {
                model: self.inner.clone(),
                inner,
            })
            .collect())
    }

    /// Coverage and precision on a BOP split (`opde eval`): seeded initial poses with the
    /// given noise (σ mm, tilt °, twist °), every rule at its certified threshold (or `tau`).
    /// Returns `{"cases", "rows": [{task, tau, decisions, wrong, coverage_pct, precision_pct,
    /// precision_interval_pct}, …], "markdown"}`.
    #[pyo3(signature = (data, split="test", limit=None, seed=1, pose_noise=(1.0, 3.0, 0.5), tau=None, also=vec![]))]
    #[allow(clippy::too_many_arguments)]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        data: PathBuf,
        split: &str,
        limit: Option<usize>,
        seed: u64,
        pose_noise: (f32, f32, f32),
        tau: Option<f32>,
        also: Vec<String>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut s = opde_api::EvalSettings::new(&data);
        s.split = split.to_string();
        s.limit = limit;
        s.seed = seed;
        s.pose_noise = opde_geom::PoseNoise {
            translation_mm: pose_noise.0,
            tilt_deg: pose_noise.1,
            twist_deg: pose_noise.2,
        };
        s.rule.tau = tau;
        s.also = also;
        let model = self.inner.clone();
        let report = py
            .detach(|| opde_api::evaluate(&model, &s, &|_, _| {}))
            .map_err(err)?;
        let doc = serde_json::json!({
            "cases": report.cases,
            "rows": report.eval.rows(),
            "markdown": report.eval.markdown(),
        });
        py.import("json")?.call_method1("loads", (doc.to_string(),))
    }

    fn __repr__(&self) -> String {
        format!(
            "opde.Model({:?}, part {:?})",
            self.inner.dir().display().to_string(),
            self.inner.meta().object.name
        )
    }
}

fn action_name(a: opde_eval::Action) -> &'static str {
    match a {
        opde_eval::Action::Act => "act",
        opde_eval::Action::Reorient => "reorient",
    }
}

#[pymethods]
impl Result {
    /// The distribution, (2, revolutions) float32: index [reflection, revolution]; None without
    /// one.
    #[getter]
    fn probabilities<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f32>>>> {
        let Ok(s) = &self.inner.scored else {
            return Ok(None);
        };
        let probs = s.distribution().probs().to_vec();
        let n = probs.len() / 2;
        let a = Array2::from_shape_vec((2, n), probs).map_err(|e| bad(e.to_string()))?;
        Ok(Some(a.into_pyarray(py)))
    }

    /// The two reflection halves' masses, (2,).
    #[getter]
    fn reflection_mass<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f32>>> {
        let s = self.inner.scored.as_ref().ok()?;
        Some(Array1::from(s.reflection_mass().to_vec()).into_pyarray(py))
    }

    /// The best window of the rule's width: (reflection, start degree, width degrees, mass).
    #[getter]
    fn best_window(&self) -> Option<(u8, f32, f32, f32)> {
        let s = self.inner.scored.as_ref().ok()?;
        let step = self.model.grid().step_deg();
        let w = s.best_window;
        Some((
            w.reflection,
            w.start as f32 * step,
            w.len as f32 * step,
            w.mass,
        ))
    }

    /// The most likely pose, (4, 4) `cam_from_obj` about its half's refined axis.
    #[getter]
    fn cam_from_obj<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f32>>> {
        let s = self.inner.scored.as_ref().ok()?;
        Some(matrix(py, &s.cam_from_obj_most_likely))
    }

    /// The initial pose as given (after the rigidity check), (4, 4).
    #[getter]
    fn cam_from_obj_init<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        matrix(py, &self.inner.cam_from_obj_init)
    }

    /// Scene points within the crop.
    #[getter]
    fn points_in_crop(&self) -> Option<usize> {
        Some(self.inner.scored.as_ref().ok()?.prediction.points_in_crop)
    }

    /// `"act"` (a certain decision) or `"reorient"`; None with `no_decision` set.
    #[getter]
    fn action(&self) -> Option<&'static str> {
        self.inner.action().map(action_name)
    }

    /// Why an uncertain pose is not acted on.
    #[getter]
    fn reason(&self) -> Option<String> {
        match &self.inner.scored.as_ref().ok()?.outcome {
            opde_eval::Outcome::Uncertain { reason, .. } => Some(reason.clone()),
            opde_eval::Outcome::Certain(_) => None,
        }
    }

    /// Why there is no distribution (too few points, the refinement refused the pose).
    #[getter]
    fn no_decision(&self) -> Option<String> {
        self.inner.scored.as_ref().err().map(|e| e.reason.clone())
    }

    /// The same distribution decided under another rule: (action, reason); (None, the
    /// no-decision reason) without a distribution.
    #[pyo3(signature = (policy, window_deg=15.0, tau=None))]
    fn decision(
        &self,
        policy: &str,
        window_deg: f32,
        tau: Option<f32>,
    ) -> PyResult<(Option<&'static str>, Option<String>)> {
        let s = match &self.inner.scored {
            Ok(s) => s,
            Err(e) => return Ok((None, Some(e.reason.clone()))),
        };
        let rule = self
            .model
            .rule(&rule_choice(policy, window_deg, tau))
            .map_err(err)?;
        let outcome = s.decision(&rule).map_err(err)?;
        let reason = match &outcome {
            opde_eval::Outcome::Uncertain { reason, .. } => Some(reason.clone()),
            opde_eval::Outcome::Certain(_) => None,
        };
        Ok((Some(action_name(outcome.action())), reason))
    }

    fn __repr__(&self) -> String {
        match (&self.inner.scored, self.inner.action()) {
            (Ok(s), Some(a)) => format!(
                "opde.Result(action={:?}, reflection_mass={:?}, best window {:.1} %)",
                action_name(a),
                s.reflection_mass(),
                s.best_window.mass * 100.0
            ),
            (Err(e), _) => format!("opde.Result(no_decision={:?})", e.reason),
            _ => "opde.Result()".into(),
        }
    }
}

/// Intrinsics from a path (any file `--intrinsics` accepts) or a dict of the same content.
fn intrinsics_of(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
) -> PyResult<opde_data::intrinsics::CameraFile> {
    if obj.cast::<PyDict>().is_ok() {
        let text: String = py
            .import("json")?
            .call_method1("dumps", (obj,))?
            .extract()?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("intrinsics: {e}")))?;
        return parse_intrinsics(Path::new("<intrinsics dict>"), &value).map_err(|e| err(e.into()));
    }
    let path: PathBuf = obj
        .extract()
        .map_err(|_| bad("intrinsics must be a path or a dict (cam_K, depth_scale, …)"))?;
    read_intrinsics(&path).map_err(|e| err(e.into()))
}

/// Reads any cloud opde reads (PLY, PCD, NPY, or a depth PNG with `intrinsics` and
/// `depth_scale` mm per unit): `(points, normals)`, (N, 3) float32 each, normals None when the
/// file has none. Non-finite points are dropped.
#[pyfunction]
#[pyo3(signature = (path, intrinsics=None, depth_scale=None))]
#[allow(clippy::type_complexity)]
fn read_cloud<'py>(
    py: Python<'py>,
    path: PathBuf,
    intrinsics: Option<&Bound<'py, PyAny>>,
    depth_scale: Option<f32>,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Option<Bound<'py, PyArray2<f32>>>)> {
    let camera = intrinsics.map(|i| intrinsics_of(py, i)).transpose()?;
    let options = DepthOptions {
        camera,
        depth_scale,
    };
    let loaded = py
        .detach(|| opde_data::read_cloud(&path, &options))
        .map_err(|e| err(e.into()))?;
    let cloud = loaded.cloud;
    let n = cloud.len();
    let flat = |rows: Vec<f32>| -> PyResult<Array2<f32>> {
        Array2::from_shape_vec((n, 3), rows).map_err(|e| bad(e.to_string()))
    };
    let points = flat(cloud.points.iter().flat_map(|p| [p.x, p.y, p.z]).collect())?;
    let normals = cloud
        .normals
        .map(|ns| flat(ns.iter().flat_map(|v| [v.x, v.y, v.z]).collect()))
        .transpose()?;
    Ok((points.into_pyarray(py), normals.map(|a| a.into_pyarray(py))))
}

/// Fits a model folder's temperatures on `split` and certifies each rule on `cal_split`
/// (`opde calibrate`), writing both into its model.json unless `dry_run`. Returns `{"written",
/// "certification"}` (the certificate table as Markdown, or None without a cal split).
#[pyfunction]
#[pyo3(signature = (model, data, rules=vec!["reflection".to_string(), "pose".to_string()], target=0.99, split="val", cal_split="cal", limit=None, seed=1, dry_run=false))]
#[allow(clippy::too_many_arguments)]
fn calibrate<'py>(
    py: Python<'py>,
    model: PathBuf,
    data: PathBuf,
    rules: Vec<String>,
    target: f64,
    split: &str,
    cal_split: &str,
    limit: Option<usize>,
    seed: u64,
    dry_run: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let mut s = opde_api::CalibrateSettings::new(&data);
    s.rules = rules;
    s.target = target;
    s.split = split.to_string();
    s.cal_split = cal_split.to_string();
    s.limit = limit;
    s.seed = seed;
    s.dry_run = dry_run;
    let run = py
        .detach(|| {
            let m = ApiModel::load_cpu(&model)?;
            opde_api::calibrate(m, &s, &|_, _, _| {})
        })
        .map_err(err)?;
    let doc = serde_json::json!({
        "written": run.written,
        "certification": run.certification.as_ref().map(|t| t.markdown()),
        "warnings": run.warnings,
    });
    py.import("json")?.call_method1("loads", (doc.to_string(),))
}

#[pymodule]
fn _opde(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The network's temporaries (5–30 MB each) otherwise cost an mmap and page faults per
    // tensor op (`opde_model::keep_freed_memory`); OPDE_KEEP_FREED_MEMORY=0 leaves glibc's
    // malloc as the host process set it.
    if std::env::var("OPDE_KEEP_FREED_MEMORY").as_deref() != Ok("0") {
        opde_model::keep_freed_memory();
    }
    m.add_class::<Model>()?;
    m.add_class::<Scene>()?;
    m.add_class::<Result>()?;
    m.add_function(wrap_pyfunction!(read_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate, m)?)?;
    m.add("OpdeError", m.py().get_type::<OpdeError>())?;
    Ok(())
}
