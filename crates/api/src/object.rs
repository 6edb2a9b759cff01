//! A part from its mesh: the mesh read (a file or `builtin:NAME`), its axis chosen (a
//! built-in's exact line, a BOP folder's continuous symmetry, a given direction, or found), and
//! the object spec made from them: symmetry frame, radius, keypoints.

use std::path::{Path, PathBuf};

use opde_data::bop::continuous_axis_beside;
use opde_data::{AxisSource, DataErrorKind, ObjectSpec, read_mesh};
use opde_geom::mesh::AxisChoice;
use opde_geom::nalgebra::Vector3;
use opde_geom::{GeomError, TriMesh};
use opde_synth::parts::{BUILTIN_PREFIX, builtin_axis, builtin_part};

use crate::error::{ApiError, Result};

/// A surface that moves less than this under revolution (or flip) counts as symmetric (mm).
pub const SYMMETRIC_BELOW_MM: f32 = 0.5;

/// What a spec's residuals say about the part's symmetry, one line each (as `opde object`
/// prints them): the revolution, then the ends (the flip at its best revolution, the twin).
pub fn symmetry_lines(r: &opde_geom::mesh::SymmetryResiduals) -> Vec<String> {
    let mut lines = vec![if r.revolution_max_mm < SYMMETRIC_BELOW_MM {
        format!(
            "revolution-symmetric surface: rotation about the axis changes it by {:.2} mm",
            r.revolution_max_mm
        )
    } else {
        format!(
            "not revolution-symmetric: rotation about the axis changes it by up to {:.2} mm ({})",
            r.revolution_max_mm,
            if r.fold.is_some() {
                "an n-fold part"
            } else {
                "a cue"
            }
        )
    }];
    if let Some(f) = r.fold {
        lines.push(format!(
            "{}-fold: turned by {:.1}° the surface moves by only {:.2} mm, so the revolution is known up to the fold at best; certify it with --rules {}-fold (opde onboard's default for such a part)",
            f.n,
            360.0 / f.n as f32,
            f.max_mm,
            f.n
        ));
    }
    lines.push(match r.twin {
        Some(t) if t.ends_alike() => format!(
            "the ends look alike: flipped and turned to {:.1}° the surface moves by only {:.2} mm, so no rule can know the end; certify the revolution up to that twin with --rules ends-alike (opde onboard's default for such a part)",
            t.revolution_deg, t.max_mm
        ),
        _ if r.reflection_max_mm < SYMMETRIC_BELOW_MM => format!(
            "reflection-symmetric surface: the flip changes it by only {:.2} mm, so shape alone cannot tell the ends apart",
            r.reflection_max_mm
        ),
        Some(t) => format!(
            "the ends differ: the flip changes the surface by up to {:.2} mm at its best revolution ({:.1}°), {:.2} mm at the same one",
            t.max_mm, t.revolution_deg, r.reflection_max_mm
        ),
        None => format!(
            "the ends differ: the flip changes the surface by up to {:.2} mm",
            r.reflection_max_mm
        ),
    });
    lines
}

/// The rules a part's symmetry supports, as `opde onboard` certifies them unless told: the
/// revolution up to the ends' twin (`ends-alike`) for a part whose ends look alike (no rule can
/// know its end, so neither the reflection nor the full pose); the reflection and the pose up
/// to the fold (`N-fold`) for an n-fold part (its full revolution is unknowable); else
/// `reflection` and `pose`.
pub fn part_rules(r: &opde_geom::mesh::SymmetryResiduals) -> Vec<String> {
    match (r.twin, r.fold) {
        (Some(t), _) if t.ends_alike() => vec!["ends-alike".into()],
        (_, Some(f)) => vec!["reflection".into(), format!("{}-fold", f.n)],
        _ => vec!["reflection".into(), "pose".into()],
    }
}

/// How to make a part's spec; the defaults are `opde object`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSettings {
    /// A mesh file, or `builtin:NAME`.
    pub mesh: String,
    /// `auto`, `x`, `y`, `z` or `X,Y,Z`.
    pub axis: String,
    pub keypoints: usize,
    pub cue_keypoints: usize,
    /// mm per mesh unit.
    pub scale: f32,
    /// Default: the built-in's name or the file's stem.
    pub name: Option<String>,
}

impl ObjectSettings {
    pub fn new(mesh: &str) -> Self {
        Self {
            mesh: mesh.to_string(),
            axis: "auto".into(),
            keypoints: 32,
            cue_keypoints: 0,
            scale: 1.0,
            name: None,
        }
    }
}

/// The mesh named by `spec` when it is `builtin:NAME`; `None` for a file path.
pub fn builtin_mesh(spec: &str) -> Result<Option<TriMesh>> {
    match spec.strip_prefix(BUILTIN_PREFIX) {
        Some(name) => Ok(Some(builtin_part(name)?)),
        None => Ok(None),
    }
}

/// The name a spec gets by default: the built-in's name or the file's stem.
pub fn default_name(spec: &str) -> String {
    spec.strip_prefix(BUILTIN_PREFIX)
        .map(str::to_string)
        .unwrap_or_else(|| {
            Path::new(spec)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("object")
                .to_string()
        })
}

/// The shipped model of a built-in part: `models/NAME` in the working directory, else in this
/// source tree.
pub fn shipped_model(name: &str) -> PathBuf {
    let local = Path::new("models").join(name);
    if local.join("model.json").exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}

/// `auto` (`None`), `x`, `y`, `z` or `X,Y,Z`.
pub fn parse_axis(text: &str) -> Result<Option<Vector3<f32>>> {
    let bad = |m: String| Err(ApiError::Settings(m));
    Ok(match text.to_ascii_lowercase().as_str() {
        "auto" => None,
        "x" => Some(Vector3::x()),
        "y" => Some(Vector3::y()),
        "z" => Some(Vector3::z()),
        other => {
            let Ok(parts) = other
                .split(',')
                .map(|s| s.trim().parse::<f32>())
                .collect::<Result<Vec<f32>, _>>()
            else {
                return bad(format!("--axis {text:?}: expected auto, x, y, z or X,Y,Z"));
            };
            let [x, y, z] = parts[..] else {
                return bad(format!(
                    "--axis {text:?}: a direction needs three numbers X,Y,Z"
                ));
            };
            let v = Vector3::new(x, y, z);
            if !(v.norm() > 1e-6 && v.iter().all(|c| c.is_finite())) {
                return bad(format!(
                    "--axis {text:?}: the direction must be non-zero and finite"
                ));
            }
            Some(v)
        }
    })
}

/// The part as read and the axis it will be analysed about.
pub struct Part {
    pub mesh: TriMesh,
    pub axis: AxisChoice,
    pub axis_source: AxisSource,
    pub name: String,
}

/// Reads the mesh (scaled, checked) and chooses its axis.
pub fn load_part(s: &ObjectSettings) -> Result<Part> {
    if s.keypoints == 0 {
        return Err(ApiError::settings("--keypoints must be at least 1"));
    }
    if s.cue_keypoints > s.keypoints {
        return Err(ApiError::Settings(format!(
            "--cue-keypoints {} is more than --keypoints {}: the cue ones are part of the total",
            s.cue_keypoints, s.keypoints
        )));
    }
    if !(s.scale.is_finite() && s.scale > 0.0) {
        return Err(ApiError::Settings(format!(
            "--scale must be a positive number of mm per mesh unit, got {}",
            s.scale
        )));
    }
    // The axis a part comes with: a built-in's exact one, else a BOP folder's.
    let (mesh, known) = match builtin_mesh(&s.mesh)? {
        Some(m) => (m, Some((builtin_axis(), AxisSource::Builtin))),
        None => {
            let path = Path::new(&s.mesh);
            let mesh = if s.scale == 1.0 {
                read_mesh(path).map_err(|e| match e.kind {
                    DataErrorKind::Geometry(GeomError::MeshLooksLikeMetres { .. }) => {
                        ApiError::Settings(format!("{e}; here: --scale 1000"))
                    }
                    _ => e.into(),
                })?
            } else {
                let m = opde_data::read_mesh_unchecked(path)?.scaled(s.scale);
                m.validate().map_err(|e| {
                    ApiError::Settings(format!("{} scaled by {}: {e}", path.display(), s.scale))
                })?;
                m
            };
            let bop = continuous_axis_beside(path)?;
            (
                mesh,
                bop.map(|d| (AxisChoice::Direction(d), AxisSource::Bop)),
            )
        }
    };
    let (axis, axis_source) = match (parse_axis(&s.axis)?, known) {
        // A built-in's own direction (`--axis z`) is its exact line, as `opde synth` uses.
        (Some(d), Some(k @ (AxisChoice::Line { direction, .. }, AxisSource::Builtin)))
            if d.normalize().dot(&direction).abs() > 0.9999 =>
        {
            k
        }
        (Some(d), _) => (AxisChoice::Direction(d), AxisSource::Given),
        (None, Some(k)) => k,
        (None, None) => (AxisChoice::Auto, AxisSource::Auto),
    };
    Ok(Part {
        mesh,
        axis,
        axis_source,
        name: s.name.clone().unwrap_or_else(|| default_name(&s.mesh)),
    })
}

/// The part's spec: symmetry frame, radius, keypoints (some on the cue when asked).
pub fn make_spec(s: &ObjectSettings, part: &Part) -> Result<ObjectSpec> {
    let spec = ObjectSpec::from_mesh(
        &part.mesh,
        &part.name,
        &s.mesh,
        part.axis,
        part.axis_source,
        s.keypoints,
    )
    .and_then(|spec| match s.cue_keypoints {
        0 => Ok(spec),
        n => spec.with_cue_keypoints(&part.mesh, n),
    })
    .map_err(|e| ApiError::Settings(format!("cannot onboard {}: {e}", s.mesh)))?;
    let mut spec = spec;
    spec.mesh.scale = s.scale;
    Ok(spec)
}
