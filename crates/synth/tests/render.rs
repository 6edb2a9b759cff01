//! Geometry truth of the simulated depth sensor.

use opde_geom::mesh::MeshDistance;
use opde_geom::nalgebra::{Isometry3, Point3, Vector3};
use opde_synth::SynthConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::parts::cuboid;
use opde_synth::render::{NO_PART, Rasteriser};
use opde_synth::scene::{SceneRecipe, make_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::parry::shape::TriMesh as ParryMesh;
use rapier3d::prelude::{Pose3, Vector};

fn scene(object: &SynthObject, cfg: &SynthConfig, seed: u64) -> opde_synth::scene::Scene {
    let noise = NoiseConfig::none();
    let recipe = SceneRecipe {
        object,
        distractor: None,
        instances: (12, 12),
        distractors: (0, 0),
        bin: &cfg.bin,
        camera: &cfg.camera,
        noise: &noise,
        depth_scale: 0.1,
    };
    make_scene(&recipe, 0, &mut ChaCha8Rng::seed_from_u64(seed)).expect("scene")
}

#[test]
fn a_plane_at_a_known_distance_renders_to_that_depth_exactly() {
    let cam = CameraConfig::small();
    let mut r = Rasteriser::new(cam.width, cam.height, cam.intrinsics);
    // A 2 m square 500 mm in front of the camera, facing it.
    let plane = cuboid(
        Point3::new(-1000.0, -1000.0, 500.0),
        Point3::new(1000.0, 1000.0, 510.0),
    );
    r.draw(&plane, &Isometry3::identity(), NO_PART);
    let f = r.finish();
    // Exact to float rounding, and exactly 5000 in the written 0.1 mm units.
    assert!(
        f.depth_mm.iter().all(|&z| (z - 500.0).abs() < 1e-3),
        "some pixel is not 500 mm"
    );
    assert!(
        opde_synth::noise::quantise(&f.depth_mm, 0.1)
            .iter()
            .all(|&d| d == 5000)
    );
}

#[test]
fn depth_pixels_lie_on_the_posed_meshes() {
    let cfg = SynthConfig {
        camera: CameraConfig::zivid(),
        ..SynthConfig::new("builtin:object-1")
    };
    let object = SynthObject::load(&cfg.object, 1).expect("built in");
    let s = scene(&object, &cfg, 3);
    let distance = MeshDistance::new(&object.mesh);
    let k = cfg.camera.intrinsics;
    let w = cfg.camera.width;
    let mut d = Vec::new();
    for (i, inst) in s.instances.iter().enumerate() {
        let obj_from_cam = inst.cam_from_obj.inverse();
        for (p, &id) in s.clean.ids.iter().enumerate() {
            if id as usize != i + 1 {
                continue;
            }
            // The written depth (quantised to 0.1 mm), back-projected.
            let z = s.depth[p] as f32 * 0.1;
            let (u, v) = ((p as u32 % w) as f32, (p as u32 / w) as f32);
            let cam = Point3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
            d.push(distance.distance(&(obj_from_cam * cam)));
        }
    }
    assert!(d.len() > 10_000, "only {} part pixels", d.len());
    d.sort_by(f32::total_cmp);
    let (median, p99) = (d[d.len() / 2], d[d.len() * 99 / 100]);
    assert!(
        median < 0.1 && p99 < 0.5,
        "median {median} mm, p99 {p99} mm over {} pixels",
        d.len()
    );
}

#[test]
fn rasteriser_agrees_with_parry_ray_casts() {
    let cfg = SynthConfig {
        camera: CameraConfig::small(),
        ..SynthConfig::new("builtin:object-2")
    };
    let object = SynthObject::load(&cfg.object, 1).expect("built in");
    let s = scene(&object, &cfg, 11);
    // Everything the camera sees, as parry trimeshes in the camera frame (mm).
    let to_parry = |m: &opde_geom::TriMesh, pose: &opde_geom::Pose| {
        let v = m
            .vertices
            .iter()
            .map(|p| pose * p)
            .map(|p| Vector::new(p.x, p.y, p.z))
            .collect();
        ParryMesh::new(v, m.triangles.clone()).expect("valid trimesh")
    };
    let mut meshes: Vec<ParryMesh> = cfg
        .bin
        .render_meshes()
        .iter()
        .map(|m| to_parry(m, &s.cam_from_world))
        .collect();
    meshes.extend(
        s.instances
            .iter()
            .map(|i| to_parry(&object.mesh, &i.cam_from_obj)),
    );
    let k = cfg.camera.intrinsics;
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    let (mut agree, mut total) = (0usize, 0usize);
    for v in 0..h {
        for u in 0..w {
            let dir = Vector::new((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0);
            let ray = Ray::new(Vector::ZERO, dir);
            let hit = meshes
                .iter()
                .filter_map(|m| m.cast_ray(&Pose3::IDENTITY, &ray, 1e4, true))
                .fold(f32::INFINITY, f32::min);
            let parry_z = if hit.is_finite() { hit * dir.z } else { 0.0 };
            let ours = s.clean.depth_mm[(v * w + u) as usize];
            total += 1;
            if (ours - parry_z).abs() <= 1.0 {
                agree += 1;
            }
        }
    }
    let share = agree as f64 / total as f64;
    assert!(
        share >= 0.999,
        "only {:.4} % of pixels agree to 1 mm",
        share * 100.0
    );
}

#[test]
fn the_camera_looks_down_at_the_bin() {
    let cam = CameraConfig::small();
    let pose = cam.sample_pose(&mut ChaCha8Rng::seed_from_u64(1));
    // The bin floor's centre is about 480 mm in front of the camera, near the image centre.
    let p = pose * Point3::origin();
    assert!((p.z - 480.0).abs() < 60.0, "{p:?}");
    let world_up_in_cam = pose.rotation * Vector3::z();
    assert!(
        world_up_in_cam.z < -0.99,
        "camera z should point down: {world_up_in_cam:?}"
    );
}
