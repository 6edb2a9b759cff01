//! Geometric evidence: the distance field reads back the mesh's distance, and the candidates'
//! log-likelihoods peak at the pose the points were drawn from, for a part whose mesh is
//! modelled off its axis (non-identity `obj_from_sym`).

use opde_geom::evidence::{CueBand, CueTable, EvidenceConfig, PartEvidence};
use opde_geom::mesh::{MeshDistance, sample_surface};
use opde_geom::nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use opde_geom::refine::{AxisHalves, RevolutionBody};
use opde_geom::{Bin, CandidateGrid, Pose, SymmetryFrame, TriMesh};
use proptest::prelude::*;

use crate::refine::{HALF_HEIGHT, cam_from_sym_true, cuboid, part};

/// The cylinder with a 1.2 × 1.2 × 0.8 mm tack on one end, 4.6 mm off the axis.
fn tacked() -> (TriMesh, SymmetryFrame) {
    part(Some(cuboid(
        Point3::new(4.0, -0.6, HALF_HEIGHT),
        Point3::new(5.2, 0.6, HALF_HEIGHT + 0.8),
    )))
}

/// Surface samples of `mesh` posed as `cam_from_obj` that face the camera at the origin.
fn facing_points(mesh: &TriMesh, cam_from_obj: &Pose) -> Vec<Point3<f32>> {
    let s = sample_surface(mesh, 40_000, 7).unwrap();
    s.points
        .iter()
        .zip(&s.normals)
        .map(|(p, n)| (cam_from_obj * p, cam_from_obj.rotation * n))
        .filter(|(p, n)| n.dot(&p.coords) < 0.0)
        .map(|(p, _)| p)
        .collect()
}

fn turned(cam_from_sym: &Pose, deg: f32) -> Pose {
    cam_from_sym
        * Isometry3::from_parts(
            Default::default(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()),
        )
}

fn argmax(v: &[f32]) -> usize {
    (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap()
}

fn evidence(mesh: &TriMesh, frame: &SymmetryFrame, cfg: EvidenceConfig) -> PartEvidence {
    let body = RevolutionBody::new(mesh, frame).unwrap();
    PartEvidence::new(mesh, frame, body, &CandidateGrid::default(), cfg).unwrap()
}

#[test]
fn the_evidence_peaks_at_the_true_revolution_and_reflection() {
    let (mesh, frame) = tacked();
    let ev = evidence(&mesh, &frame, EvidenceConfig::default());
    let band = ev.band().expect("the tack is a cue");
    assert!(band.z.1 > HALF_HEIGHT + 0.8 && band.rho.0 < 4.0 && band.rho.1 > 5.2);
    let grid = CandidateGrid::default();
    let axis = cam_from_sym_true(true, 0.0);
    let halves = AxisHalves::unrefined(&(axis * frame.sym_from_obj()), &frame);
    for truth_deg in [0.0, 123.0, 301.0] {
        let cam_from_obj = turned(&axis, truth_deg) * frame.sym_from_obj();
        let points = facing_points(&mesh, &cam_from_obj);
        let ll = ev.log_likelihoods(&points, &halves);
        let best = grid.bin(argmax(&ll)).unwrap();
        assert_eq!(best.reflection, 0, "{truth_deg}°: the flipped half won");
        let off = (best.revolution as f32 - truth_deg).rem_euclid(360.0);
        assert!(
            off.min(360.0 - off) <= 1.0,
            "{truth_deg}°: peak at {best:?}"
        );
        // Far revolutions hide the tack where the view shows none: clearly less likely.
        let far = grid.index(Bin {
            reflection: 0,
            revolution: ((truth_deg as u32) + 90) % 360,
        });
        assert!(
            ll[argmax(&ll)] - ll[far] > 20.0,
            "{} vs {}",
            ll[argmax(&ll)],
            ll[far]
        );
    }
}

#[test]
fn a_part_without_a_cue_scores_every_revolution_alike() {
    let (mesh, frame) = part(None);
    let ev = evidence(&mesh, &frame, EvidenceConfig::default());
    assert!(ev.band().is_none());
    let grid = CandidateGrid::default();
    let axis = cam_from_sym_true(false, 40.0);
    let points = facing_points(&mesh, &(axis * frame.sym_from_obj()));
    let ll = ev.log_likelihoods(
        &points,
        &AxisHalves::unrefined(&(axis * frame.sym_from_obj()), &frame),
    );
    let per = grid.revolutions() as usize;
    for half in ll.chunks(per) {
        assert!(half.iter().all(|&v| v == half[0]));
    }
}

#[test]
fn bad_evidence_settings_are_refused() {
    let (mesh, frame) = tacked();
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let grid = CandidateGrid::default();
    for cfg in [
        EvidenceConfig {
            sigma_mm: 0.0,
            ..Default::default()
        },
        EvidenceConfig {
            clip_mm: f32::NAN,
            ..Default::default()
        },
    ] {
        let e = PartEvidence::new(&mesh, &frame, body.clone(), &grid, cfg).unwrap_err();
        assert!(e.to_string().contains("evidence settings"), "{e}");
    }
}

/// An 8 × 8 × 4 mm box about the z axis and its cost table over a band, built once.
fn box_table() -> &'static (TriMesh, CueBand, CueTable) {
    static TABLE: std::sync::OnceLock<(TriMesh, CueBand, CueTable)> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mesh = cuboid(Point3::new(-4.0, -4.0, -2.0), Point3::new(4.0, 4.0, 2.0));
        let band = CueBand {
            rho: (0.5, 7.0),
            z: (1.0, 3.0),
        };
        let table = CueTable::new(&mesh, &band, 360, 1.0);
        (mesh, band, table)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// A point's row holds, at each revolution a, the clipped squared distance of the point
    /// turned by −a (as the candidate turned by a sees it), to within the table's cells.
    #[test]
    fn a_table_row_is_the_turned_points_cost(rho in 0.6f32..6.9, phi in 0.0f32..std::f32::consts::TAU, z in 1.05f32..2.95, a in 0usize..360) {
        let (mesh, _, table) = box_table();
        let mut costs = vec![0.0f32; 360];
        prop_assert!(table.add_costs(rho, phi, z, &mut costs));
        let turned = phi - (a as f32).to_radians();
        let p = Point3::new(rho * turned.cos(), rho * turned.sin(), z);
        let d = MeshDistance::new(mesh).distance(&p).min(1.0);
        // Nearest (ρ, z) cell (≤ 0.071 mm) and ½° between angle bins (≤ 0.06 mm at ρ 7).
        let (lo, hi) = ((d - 0.14).max(0.0), (d + 0.14).min(1.0));
        prop_assert!(costs[a] >= lo * lo - 1e-4 && costs[a] <= hi * hi + 1e-4, "{} vs d {d}", costs[a]);
        let mut outside = vec![0.0f32; 360];
        prop_assert!(!table.add_costs(rho, phi, 3.2, &mut outside));
        prop_assert!(outside.iter().all(|&c| c == 0.0));
    }
}
