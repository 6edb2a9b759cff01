//! Axis refinement measured on a BOP split of a built-in part: lateral, axial and tilt error
//! before and after (median / 90th percentile) by orientation class, from the paper's initial
//! noise, against the truth as the sensor saw it (its depth-scale jitter, `scene_noise.json`).
//! The part's spec uses its exact axis (the built-in parts are revolved about z).
//!
//! ```sh
//! opde synth --object builtin:object-2 --scenes 12 --test-fraction 1 --seed 777 --out data/o2-ref
//! cargo run --release -p opde-model --example axis_refinement -- data/o2-ref object-2 [CASES]
//! ```
//!
//! With `loose` as a fourth argument the crop is treated as a loose cloud: no normals, no
//! intrinsics (the grid found from the points, normals from the pixels).
//!
//! Ends by asserting the issue's targets over all fits: median lateral ≤ 0.1 mm, 90th percentile
//! ≤ 0.25 mm.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use opde_data::bop::{BopDataset, read_scene_noise};
use opde_geom::mesh::{AxisChoice, analyse_mesh};
use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::refine::{
    AxisError, AxisHalves, ObservedView, Pinhole, RefineConfig, RevolutionBody, ViewClass,
    refine_axis,
};
use opde_geom::{CandidateGrid, PoseNoise, crop_sphere_indices};
use opde_model::bop_views::{CaseDraw, split_views};

fn quantile(v: &[f32], q: f32) -> f32 {
    let mut v = v.to_vec();
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * q).round() as usize]
}

#[derive(Default)]
struct Errors {
    lateral: Vec<f32>,
    axial: Vec<f32>,
    tilt: Vec<f32>,
}

impl Errors {
    fn push(&mut self, e: AxisError) {
        self.lateral.push(e.lateral_mm);
        self.axial.push(e.axial_mm);
        self.tilt.push(e.tilt_deg);
    }

    fn cells(&self) -> String {
        let q =
            |v: &[f32], d: usize| format!("{:.d$} / {:.d$}", quantile(v, 0.5), quantile(v, 0.9));
        format!(
            "{} | {} | {}",
            q(&self.lateral, 3),
            q(&self.axial, 3),
            q(&self.tilt, 2)
        )
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(root), Some(part)) = (args.get(1), args.get(2)) else {
        return Err("usage: axis_refinement DATASET BUILTIN-PART [CASES]".into());
    };
    let limit: usize = args.get(3).map_or(Ok(300), |s| s.parse())?;
    let loose = args.get(4).is_some_and(|a| a == "loose");
    let ds = BopDataset::new(root);
    let (obj_id, _) = ds.object(None)?;
    let mesh = opde_synth::parts::builtin_part(part)?;
    let exact = AxisChoice::Line {
        point: Point3::origin(),
        direction: Vector3::z(),
    };
    let analysis = analyse_mesh(&mesh, exact, 8, 1)?;
    let frame = analysis.frame;
    let body = RevolutionBody::new(&mesh, &frame)?;
    let images = split_views(&ds, "test", obj_id, 0.5)?;
    let mut factors = BTreeMap::new();
    let mut truths = BTreeMap::new();
    for im in &images {
        let f = read_scene_noise(&im.scene_dir)?
            .and_then(|m| m.get(&im.image_id).copied())
            .unwrap_or(1.0);
        factors.insert((im.scene_id, im.image_id), (f, im.camera.intrinsics()));
        for v in &im.views {
            truths.insert((im.scene_id, im.image_id, v.index), v.cam_from_obj);
        }
    }
    let grid = CandidateGrid::new(1.0)?;
    let noise = PoseNoise::default();
    let draw = CaseDraw {
        seed: 5,
        per_instance: 1,
        frame: &frame,
        noise: &noise,
    };
    let cfg = RefineConfig::default();
    let crop_mm = 1.5 * analysis.radius_mm;
    let mut before: BTreeMap<ViewClass, Errors> = BTreeMap::new();
    let mut after: BTreeMap<ViewClass, Errors> = BTreeMap::new();
    let (mut all_before, mut all_after) = (Errors::default(), Errors::default());
    let (mut failed, mut cases, mut time) = (0, 0, Duration::ZERO);
    draw.for_each::<opde_data::DataError>(&images, limit, |cloud, case| {
        let (factor, k) = factors[&(case.scene_id, case.image_id)];
        let mut truth =
            truths[&(case.scene_id, case.image_id, case.instance)] * frame.obj_from_sym();
        truth.translation.vector *= factor;
        let idx = crop_sphere_indices(cloud, &frame.centre_in(&case.cam_from_obj_init), crop_mm);
        let normals = cloud.normals.as_ref().expect("depth clouds have normals");
        let points: Vec<_> = idx.iter().map(|&i| cloud.points[i]).collect();
        let crop_normals: Vec<_> = idx.iter().map(|&i| normals[i]).collect();
        let pinhole = Pinhole {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        };
        // Timed: the view and the fit (the crop is the input stage's, shared with the network).
        let start = Instant::now();
        let view = if loose {
            ObservedView::new(&points, None, Pinhole::for_cloud(&points).expect("a grid"))
        } else {
            ObservedView::new(&points, Some(&crop_normals), pinhole)
        }
        .expect("a crop with points");
        // The true reflection half's initial symmetry frame.
        let unrefined = AxisHalves::unrefined(&case.cam_from_obj_init, &frame);
        let half = case.truth(&unrefined, &grid, &frame).reflection;
        let init = unrefined.cam_from_sym[half as usize];
        let fit = refine_axis(&view, &body, &init, &cfg);
        time += start.elapsed();
        cases += 1;
        let class = ViewClass::of(&truth);
        match fit {
            Ok(fit) => {
                let (b, a) = (
                    AxisError::between(&init, &truth),
                    AxisError::between(&fit.cam_from_sym, &truth),
                );
                before.entry(class).or_default().push(b);
                after.entry(class).or_default().push(a);
                all_before.push(b);
                all_after.push(a);
            }
            Err(e) => {
                failed += 1;
                eprintln!("scene {} instance {}: {e}", case.scene_id, case.instance);
            }
        }
        Ok(true)
    })?;
    println!(
        "{part}: {cases} poses, {failed} refinements failed; {:.2} ms per pose (view + one fit)\n",
        time.as_secs_f64() * 1e3 / cases.max(1) as f64
    );
    println!("| class | poses | | lateral mm (median / p90) | axial mm | tilt ° |");
    println!("|---|---|---|---|---|---|");
    for class in ViewClass::ALL {
        if let (Some(b), Some(a)) = (before.get(&class), after.get(&class)) {
            println!(
                "| {} | {} | before | {} |",
                class.name(),
                b.lateral.len(),
                b.cells()
            );
            println!("| | | after | {} |", a.cells());
        }
    }
    println!(
        "| all | {} | before | {} |",
        all_before.lateral.len(),
        all_before.cells()
    );
    println!("| | | after | {} |", all_after.cells());
    let (l50, l90) = (
        quantile(&all_after.lateral, 0.5),
        quantile(&all_after.lateral, 0.9),
    );
    assert!(
        l50 <= 0.1 && l90 <= 0.25,
        "lateral after refinement: median {l50:.3} mm, 90th percentile {l90:.3} mm"
    );
    Ok(())
}
