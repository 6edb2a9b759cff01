//! `opde object`: onboard a part from its mesh.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use opde_api::object::{ObjectSettings, load_part, make_spec, symmetry_lines};
use opde_data::{AxisSource, ObjectSpec};

use crate::args::ObjectArgs;
use crate::out::outln;

/// Validated settings of `opde object`.
struct Settings {
    object: ObjectSettings,
    out: Option<PathBuf>,
    json: bool,
    export: Option<PathBuf>,
}

pub fn run(a: ObjectArgs) -> Result<()> {
    let s = Settings {
        object: ObjectSettings {
            mesh: a.mesh,
            axis: a.axis,
            keypoints: a.keypoints,
            cue_keypoints: a.cue_keypoints,
            scale: a.scale,
            name: a.name,
        },
        out: a.out,
        json: a.json,
        export: a.export,
    };
    let part = load_part(&s.object)?;
    let spec = make_spec(&s.object, &part)?;
    if let Some(out) = &s.out {
        spec.write(out)?;
    }
    if let Some(path) = &s.export {
        match opde_data::mesh_io::extension(path).as_str() {
            "stl" => opde_data::stl::write_stl(path, &part.mesh)?,
            "ply" => opde_data::ply::write_ply_mesh(path, &part.mesh)?,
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

pub fn print_summary(spec: &ObjectSpec, out: Option<&Path>, export: Option<&Path>) {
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
    for line in symmetry_lines(r) {
        outln!("           {line}");
    }
    match out {
        Some(p) => outln!("saved      {}", p.display()),
        None => outln!("(not saved; pass --out object.json to write the spec)"),
    }
    if let Some(p) = export {
        outln!("mesh       {}", p.display());
    }
}
