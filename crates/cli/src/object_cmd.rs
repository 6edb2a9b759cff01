//! `opde object`: onboard a part from its mesh.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use opde_data::bop::continuous_axis_beside;
use opde_data::{AxisSource, DataErrorKind, ObjectSpec, read_mesh};
use opde_geom::mesh::AxisChoice;
use opde_geom::{GeomError, TriMesh};
use opde_synth::parts::builtin_axis;

use crate::args::ObjectArgs;
use crate::builtin::{builtin_mesh, default_name};
use crate::out::outln;

/// A surface that moves less than this under revolution (or flip) counts as symmetric (mm).
const SYMMETRIC_BELOW_MM: f32 = 0.5;

/// Validated settings of `opde object`.
struct Settings {
    source: String,
    mesh: TriMesh,
    axis: AxisChoice,
    axis_source: AxisSource,
    keypoints: usize,
    cue_keypoints: usize,
    scale: f32,
    name: String,
    out: Option<PathBuf>,
    json: bool,
    export: Option<PathBuf>,
}

fn parse_axis(text: &str) -> Result<Option<Vector3<f32>>> {
    Ok(match text.to_ascii_lowercase().as_str() {
        "auto" => None,
        "x" => Some(Vector3::x()),
        "y" => Some(Vector3::y()),
        "z" => Some(Vector3::z()),
        other => {
            let parts: Vec<f32> = other
                .split(',')
                .map(|s| s.trim().parse::<f32>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--axis {text:?}: expected auto, x, y, z or X,Y,Z"))?;
            let [x, y, z] = parts[..] else {
                bail!("--axis {text:?}: a direction needs three numbers X,Y,Z");
            };
            let v = Vector3::new(x, y, z);
            if !(v.norm() > 1e-6 && v.iter().all(|c| c.is_finite())) {
                bail!("--axis {text:?}: the direction must be non-zero and finite");
            }
            Some(v)
        }
    })
}

impl Settings {
    fn from_args(a: ObjectArgs) -> Result<Self> {
        if a.keypoints == 0 {
            bail!("--keypoints must be at least 1");
        }
        if a.cue_keypoints > a.keypoints {
            bail!(
                "--cue-keypoints {} is more than --keypoints {}: the cue ones are part of the total",
                a.cue_keypoints,
                a.keypoints
            );
        }
        if !(a.scale.is_finite() && a.scale > 0.0) {
            bail!(
                "--scale must be a positive number of mm per mesh unit, got {}",
                a.scale
            );
        }
        // The axis a part comes with: a built-in's exact one, else a BOP folder's.
        let (mesh, known) = match builtin_mesh(&a.mesh)? {
            Some(m) => (m, Some((builtin_axis(), AxisSource::Builtin))),
            None => {
                let path = Path::new(&a.mesh);
                let mesh = if a.scale == 1.0 {
                    read_mesh(path).map_err(|e| match e.kind {
                        DataErrorKind::Geometry(GeomError::MeshLooksLikeMetres { .. }) => {
                            anyhow::anyhow!("{e}; here: --scale 1000")
                        }
                        _ => e.into(),
                    })?
                } else {
                    let m = opde_data::read_mesh_unchecked(path)?.scaled(a.scale);
                    m.validate()
                        .with_context(|| format!("{} scaled by {}", path.display(), a.scale))?;
                    m
                };
                let bop = continuous_axis_beside(path)?;
                (
                    mesh,
                    bop.map(|d| (AxisChoice::Direction(d), AxisSource::Bop)),
                )
            }
        };
        let (axis, axis_source) = match (parse_axis(&a.axis)?, known) {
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
        Ok(Self {
            name: a.name.unwrap_or_else(|| default_name(&a.mesh)),
            source: a.mesh,
            mesh,
            axis,
            axis_source,
            keypoints: a.keypoints,
            cue_keypoints: a.cue_keypoints,
            scale: a.scale,
            out: a.out,
            json: a.json,
            export: a.export,
        })
    }
}

pub fn run(args: ObjectArgs) -> Result<()> {
    let s = Settings::from_args(args)?;
    let spec = ObjectSpec::from_mesh(
        &s.mesh,
        &s.name,
        &s.source,
        s.axis,
        s.axis_source,
        s.keypoints,
    )
    .and_then(|spec| match s.cue_keypoints {
        0 => Ok(spec),
        n => spec.with_cue_keypoints(&s.mesh, n),
    })
    .map(|mut spec| {
        spec.mesh.scale = s.scale;
        spec
    })
    .with_context(|| format!("cannot onboard {}", s.source))?;
    if let Some(out) = &s.out {
        spec.write(out)?;
    }
    if let Some(path) = &s.export {
        match opde_data::mesh_io::extension(path).as_str() {
            "stl" => opde_data::stl::write_stl(path, &s.mesh)?,
            "ply" => opde_data::ply::write_ply_mesh(path, &s.mesh)?,
            other => bail!(
                "--export {}: cannot write .{other}; use .stl or .ply",
                path.display()
            ),
        }
    }
    if s.json {
        outln!("{}", serde_json::to_string_pretty(&spec)?);
    } else {
        print_summary(&spec, s.out.as_deref(), s.export.as_deref());
    }
    Ok(())
}

fn print_summary(spec: &ObjectSpec, out: Option<&Path>, export: Option<&Path>) {
    let frame = spec.frame();
    let axis = frame.axis_obj();
    let origin = frame.origin_obj();
    let how = match spec.axis_source {
        AxisSource::Auto => {
            "auto: surface inertia axis, refined to move the surface least under revolution"
        }
        AxisSource::Given => "given with --axis",
        AxisSource::Bop => "BOP models_info.json continuous symmetry",
        AxisSource::Builtin => "built-in part: its model z axis through the origin, exact",
    };
    let nearest = (0..3)
        .max_by(|&a, &b| axis[a].abs().total_cmp(&axis[b].abs()))
        .unwrap_or(2);
    let off_deg = axis[nearest].abs().min(1.0).acos().to_degrees();
    let r = &spec.residuals;
    let [lo, hi] = spec.axis_extent_mm;
    outln!(
        "object     {} ({}, {} triangles, sha256 {}…)",
        spec.name,
        spec.mesh.source,
        spec.mesh.triangles,
        &spec.mesh.sha256[..12]
    );
    outln!(
        "axis       ({:.4}, {:.4}, {:.4}) through ({:.2}, {:.2}, {:.2}) mm [{how}], {off_deg:.2}° from the mesh's {} axis",
        axis.x,
        axis.y,
        axis.z,
        origin.x,
        origin.y,
        origin.z,
        ["x", "y", "z"][nearest]
    );
    outln!(
        "size       {:.2} mm along the axis ({lo:.2} to {hi:.2}), {:.2} mm from it at most; radius {:.2} mm",
        hi - lo,
        spec.axis_radius_mm,
        spec.radius_mm
    );
    outln!(
        "keypoints  {} (farthest point sampling of the surface{})",
        spec.keypoints_obj.len(),
        match spec.cue_keypoints {
            0 => String::new(),
            n => format!("; {n} of them on the revolution cue"),
        }
    );
    outln!(
        "residuals  revolution {:.3} mm max ({:.3} rms), flip {:.3} mm max ({:.3} rms)",
        r.revolution_max_mm,
        r.revolution_rms_mm,
        r.reflection_max_mm,
        r.reflection_rms_mm
    );
    if r.revolution_max_mm < SYMMETRIC_BELOW_MM {
        outln!(
            "           revolution-symmetric surface: rotation about the axis changes it by {:.2} mm",
            r.revolution_max_mm
        );
    } else {
        outln!(
            "           not revolution-symmetric: rotation about the axis changes it by up to {:.2} mm (a cue, or an n-fold part)",
            r.revolution_max_mm
        );
    }
    if r.reflection_max_mm < SYMMETRIC_BELOW_MM {
        outln!(
            "           reflection-symmetric surface: the flip changes it by only {:.2} mm, so shape alone cannot tell the ends apart",
            r.reflection_max_mm
        );
    } else {
        outln!(
            "           the ends differ: the flip changes the surface by up to {:.2} mm",
            r.reflection_max_mm
        );
    }
    match out {
        Some(p) => outln!("saved      {}", p.display()),
        None => outln!("(not saved; pass --out object.json to write the spec)"),
    }
    if let Some(p) = export {
        outln!("mesh       {}", p.display());
    }
}
