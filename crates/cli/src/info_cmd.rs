//! `opde info`: what a cloud, depth image or mesh file holds, with a units check.

use std::path::PathBuf;

use anyhow::{Result, bail};
use opde_data::intrinsics::{check_depth_scale, read_intrinsics};
use opde_data::mesh_io::extension;
use opde_data::ply::read_ply;
use opde_data::{DepthOptions, LoadedCloud, read_cloud, read_mesh_unchecked};
use opde_geom::{Bounds, TriMesh};
use serde::Serialize;

use crate::args::InfoArgs;
use crate::out::outln;

/// Data spanning less than this (in file units) are almost surely metres, not millimetres.
const METRES_SUSPECT_BELOW: f32 = 5.0;

#[derive(Debug, Serialize)]
struct BoundsJson {
    min_mm: [f32; 3],
    max_mm: [f32; 3],
    extent_mm: [f32; 3],
}

impl From<Bounds> for BoundsJson {
    fn from(b: Bounds) -> Self {
        Self {
            min_mm: b.min.into(),
            max_mm: b.max.into(),
            extent_mm: b.extent().into(),
        }
    }
}

#[derive(Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Report {
    Cloud {
        file: PathBuf,
        points: usize,
        dropped_invalid: usize,
        organised: Option<[u32; 2]>,
        has_normals: bool,
        unit_normals: Option<bool>,
        bounds: BoundsJson,
        warnings: Vec<String>,
    },
    Mesh {
        file: PathBuf,
        vertices: usize,
        triangles: usize,
        area_mm2: f32,
        watertight: bool,
        bounds: BoundsJson,
        warnings: Vec<String>,
    },
}

fn units_warning(b: &Bounds) -> Option<String> {
    let d = b.diagonal();
    (d < METRES_SUSPECT_BELOW).then(|| {
        format!(
            "the data span only {d:.4} units: opde expects millimetres; if these are metres, scale by 1000"
        )
    })
}

fn mesh_report(file: PathBuf, mesh: &TriMesh) -> Result<Report> {
    let Some(bounds) = mesh.bounds() else {
        bail!("{}: the mesh has no vertices", file.display());
    };
    let mut warnings: Vec<String> = units_warning(&bounds).into_iter().collect();
    if mesh.triangles.is_empty() {
        warnings.push("the mesh has no triangles".into());
    }
    let watertight = mesh.is_watertight();
    if !watertight && !mesh.triangles.is_empty() {
        warnings.push(
            "the mesh is not watertight (some edges do not join exactly two triangles)".into(),
        );
    }
    Ok(Report::Mesh {
        file,
        vertices: mesh.vertices.len(),
        triangles: mesh.triangles.len(),
        area_mm2: mesh.area(),
        watertight,
        bounds: bounds.into(),
        warnings,
    })
}

fn cloud_report(file: PathBuf, loaded: &LoadedCloud) -> Report {
    let (cloud, dropped, organised) = (&loaded.cloud, loaded.dropped, loaded.organised);
    let bounds = cloud
        .bounds()
        .expect("read_cloud returns a non-empty cloud");
    let mut warnings: Vec<String> = units_warning(&bounds).into_iter().collect();
    let unit_normals = cloud
        .normals
        .as_ref()
        .map(|n| n.iter().all(|v| (v.norm() - 1.0).abs() < 1e-3));
    if unit_normals == Some(false) {
        warnings.push("some normals are not unit length".into());
    }
    if loaded.bad_normals > 0 {
        warnings.push(format!(
            "{} normals are zero or not finite: the file's normals are dropped (predict re-estimates them)",
            loaded.bad_normals
        ));
    }
    // Pixels without depth are normal in a depth image; NaN points in a cloud file are not.
    if dropped > 0 && organised.is_none() {
        warnings.push(format!(
            "{dropped} points without valid coordinates were dropped"
        ));
    }
    Report::Cloud {
        file,
        points: cloud.len(),
        dropped_invalid: dropped,
        organised: organised.map(|(w, h)| [w, h]),
        has_normals: cloud.has_normals(),
        unit_normals,
        bounds: bounds.into(),
        warnings,
    }
}

pub fn run(a: InfoArgs) -> Result<()> {
    if let Some(s) = a.depth_scale {
        check_depth_scale(s).map_err(|m| anyhow::anyhow!("--depth-scale: {m}"))?;
    }
    let file = a.file.clone();
    let report = match extension(&a.file).as_str() {
        "stl" | "obj" => mesh_report(file, &read_mesh_unchecked(&a.file)?)?,
        // A PLY with faces is a mesh, without them a cloud: read it once and decide.
        "ply" => {
            let contents = read_ply(&a.file)?;
            if contents.triangles.is_empty() {
                let loaded = LoadedCloud::from_raw(&a.file, contents.cloud, None)?;
                cloud_report(file, &loaded)
            } else {
                mesh_report(file, &contents.into_mesh())?
            }
        }
        _ => {
            let camera = a.intrinsics.as_deref().map(read_intrinsics).transpose()?;
            let depth = DepthOptions {
                camera,
                depth_scale: a.depth_scale,
            };
            cloud_report(file, &read_cloud(&a.file, &depth)?)
        }
    };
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
