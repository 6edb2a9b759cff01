//! `opde info`: what a cloud, depth image or mesh file holds (`opde_api::info`), with a units
//! check.

use anyhow::Result;
use opde_api::info::{Report, describe};
use opde_data::DepthOptions;
use opde_data::intrinsics::{check_depth_scale, read_intrinsics};

use crate::args::InfoArgs;
use crate::out::outln;

pub fn run(a: InfoArgs) -> Result<()> {
    if let Some(s) = a.depth_scale {
        check_depth_scale(s).map_err(|m| anyhow::anyhow!("--depth-scale: {m}"))?;
    }
    let camera = a.intrinsics.as_deref().map(read_intrinsics).transpose()?;
    let depth = DepthOptions {
        camera,
        depth_scale: a.depth_scale,
    };
    let report = describe(&a.file, &depth)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

fn fmt3(v: [f32; 3]) -> String {
    format!("{:.2}, {:.2}, {:.2}", v[0], v[1], v[2])
}

fn print_report(r: &Report) {
    let (bounds, warnings) = match r {
        Report::Cloud {
            file,
            points,
            dropped_invalid,
            organised,
            has_normals,
            unit_normals,
            bounds,
            warnings,
            ..
        } => {
            let org = organised.map_or(String::new(), |[w, h]| {
                format!(", organised {w} × {h} ({dropped_invalid} pixels without depth)")
            });
            outln!("{}: point cloud, {points} points{org}", file.display());
            let normals = match (has_normals, unit_normals) {
                (false, _) => "none".to_string(),
                (true, Some(true)) => "yes, unit length".to_string(),
                (true, _) => "yes, not all unit length".to_string(),
            };
            outln!("normals    {normals}");
            (bounds, warnings)
        }
        Report::Mesh {
            file,
            vertices,
            triangles,
            area_mm2,
            watertight,
            bounds,
            warnings,
        } => {
            outln!(
                "{}: mesh, {vertices} vertices, {triangles} triangles",
                file.display()
            );
            outln!(
                "surface    {area_mm2:.4} mm², {}",
                if *watertight {
                    "watertight"
                } else {
                    "not watertight"
                }
            );
            (bounds, warnings)
        }
    };
    outln!(
        "bounds     min ({}) max ({}) mm",
        fmt3(bounds.min_mm),
        fmt3(bounds.max_mm)
    );
    outln!("extent     {} mm", fmt3(bounds.extent_mm));
    for w in warnings {
        outln!("warning    {w}");
    }
}
