//! Whole datasets: readable by the BOP reader, visibility consistent with the masks, and
//! byte-identical for the same seed.

use std::path::Path;

use opde_data::ObjectSpec;
use opde_data::bop::{BopDataset, BopScene, mask_visib_path, read_models_info};
use opde_synth::generate;
use opde_synth::writer::{IMAGE_ID, mask_path};
use sha2::{Digest, Sha256};

use crate::common::{scratch, tiny};

/// SHA-256 over every file's relative path and bytes, in path order.
fn digest(root: &Path) -> String {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).expect("readable") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                walk(&p, out)
            } else {
                out.push(p)
            }
        }
    }
    let mut files = Vec::new();
    walk(root, &mut files);
    files.sort();
    let mut h = Sha256::new();
    for f in files {
        h.update(
            f.strip_prefix(root)
                .expect("inside")
                .to_string_lossy()
                .as_bytes(),
        );
        h.update(std::fs::read(&f).expect("readable"));
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn mask_count(path: &Path) -> u64 {
    let d = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).expect("mask exists"),
    ));
    let mut r = d.read_info().expect("png");
    let mut buf = vec![0; r.output_buffer_size().expect("size")];
    r.next_frame(&mut buf).expect("frame");
    buf.iter().filter(|&&v| v == 255).count() as u64
}

#[test]
fn dataset_reads_back_and_visibility_matches_the_masks() {
    let out = scratch("readback");
    let cfg = tiny("builtin:object-2", 3);
    let summary = generate(&cfg, &out, &|_| {}).expect("generates");
    assert_eq!((summary.train_scenes, summary.test_scenes), (1, 1));
    let ds = BopDataset::new(&out);
    let info = read_models_info(&ds.models_info_path()).expect("models_info");
    // The recess breaks the symmetry: no continuous symmetry is declared.
    assert!(info[&1].symmetries_continuous.is_empty());
    let specs: std::collections::BTreeMap<String, ObjectSpec> = serde_json::from_slice(
        &std::fs::read(ds.models_dir().join("opde_objects.json")).expect("written"),
    )
    .expect("JSON");
    assert_eq!(specs["1"].name, "object-2");
    opde_data::ply::read_ply(&ds.model_path(1)).expect("model PLY");
    let mut instances = 0;
    for (split, id) in [("train", 0u32), ("test", 1)] {
        assert_eq!(ds.scene_ids(split).expect("listed"), vec![id]);
        let dir = ds.scene_dir(split, id);
        let scene = BopScene::read(&dir, true).expect("BOP reader reads it");
        let info = &scene.gt_info.as_ref().expect("gt_info")[&IMAGE_ID];
        let depth = opde_data::depth::read_depth_png(&opde_data::bop::depth_path(&dir, IMAGE_ID))
            .expect("depth");
        assert_eq!((depth.width, depth.height), (640, 480));
        assert_eq!(scene.cameras[&IMAGE_ID].depth_scale, 0.1);
        let factor = opde_data::bop::read_scene_noise(&dir)
            .expect("readable")
            .expect("written")[&IMAGE_ID];
        if split == "train" {
            assert_eq!(factor, 1.0, "train scenes are written without noise");
        } else {
            assert!((factor - 1.0).abs() < 0.02, "depth factor {factor}");
        }
        for (k, gi) in info.iter().enumerate() {
            let all = mask_count(&mask_path(&dir, IMAGE_ID, k));
            let visib = mask_count(&mask_visib_path(&dir, IMAGE_ID, k));
            assert_eq!(
                (all, visib),
                (gi.px_count_all, gi.px_count_visib),
                "scene {id} instance {k}"
            );
            assert!((gi.visib_fract - visib as f32 / all.max(1) as f32).abs() < 1e-6);
            assert!(gi.px_count_valid <= gi.px_count_all);
            instances += 1;
        }
    }
    assert_eq!(instances, summary.instances);
}

/// Golden: the digest of every byte of a tiny dataset. It changes whenever the generator's
/// output changes (parts, physics, camera, noise, encoders): update it deliberately, with a note.
/// Last change: the spec's residuals gained the flip twin (issue 30, `residuals.twin`), so
/// `models/opde_objects.json` changed; nothing a scene is made from depends on the residuals.
/// Before: built-in parts took their exact axis (issue 11), the same file only.
const GOLDEN_DIGEST: &str = "da13945e18bc3c4ca5642dd34b3d8845b0c8919cc8d59e32ad6f4a313729b5ba";

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let (a, b, c) = (scratch("det-a"), scratch("det-b"), scratch("det-c"));
    generate(&tiny("builtin:object-1", 9), &a, &|_| {}).expect("generates");
    generate(&tiny("builtin:object-1", 9), &b, &|_| {}).expect("generates");
    generate(&tiny("builtin:object-1", 10), &c, &|_| {}).expect("generates");
    let (da, db, dc) = (digest(&a), digest(&b), digest(&c));
    assert_eq!(da, db, "same seed, different bytes");
    assert_ne!(da, dc, "different seeds, same bytes");
    assert_eq!(da, GOLDEN_DIGEST, "the generator's output changed");
}

#[test]
fn val_scenes_leave_the_train_and_test_scenes_as_they_were() {
    let (a, b) = (scratch("val-none"), scratch("val-one"));
    generate(&tiny("builtin:object-2", 5), &a, &|_| {}).expect("generates");
    let mut cfg = tiny("builtin:object-2", 5);
    cfg.val_scenes = 1;
    let summary = generate(&cfg, &b, &|_| {}).expect("generates");
    assert_eq!(
        (
            summary.train_scenes,
            summary.test_scenes,
            summary.val_scenes
        ),
        (1, 1, 1)
    );
    for split in ["train", "test"] {
        assert_eq!(
            digest(&a.join(split)),
            digest(&b.join(split)),
            "{split}/ changed"
        );
    }
    // Regression: the settings file gained "val_scenes": 0 and changed every dataset's bytes;
    // it is written only when there are val scenes.
    let settings = |d: &Path| std::fs::read_to_string(d.join("opde_synth.json")).expect("written");
    assert!(!settings(&a).contains("val_scenes") && settings(&b).contains("\"val_scenes\": 1"));
    // The val scene comes after the others.
    let ds = BopDataset::new(&b);
    assert_eq!(ds.scene_ids("val").expect("val split"), vec![2]);
    assert!(!a.join("val").exists());
}

#[test]
fn cal_scenes_come_after_val_and_leave_the_other_splits_as_they_were() {
    let (a, b) = (scratch("cal-none"), scratch("cal-two"));
    let mut cfg = tiny("builtin:object-2", 5);
    cfg.val_scenes = 1;
    generate(&cfg, &a, &|_| {}).expect("generates");
    cfg.cal_scenes = 2;
    let summary = generate(&cfg, &b, &|_| {}).expect("generates");
    assert_eq!(
        (summary.val_scenes, summary.cal_scenes, summary.scenes),
        (1, 2, 5)
    );
    for split in ["train", "test", "val"] {
        assert_eq!(
            digest(&a.join(split)),
            digest(&b.join(split)),
            "{split}/ changed"
        );
    }
    let ds = BopDataset::new(&b);
    assert_eq!(ds.scene_ids("cal").expect("cal split"), vec![3, 4]);
    let settings = |d: &Path| std::fs::read_to_string(d.join("opde_synth.json")).expect("written");
    assert!(!settings(&a).contains("cal_scenes") && settings(&b).contains("\"cal_scenes\": 2"));
}

#[test]
fn a_split_digest_names_its_data_by_content_not_by_path() {
    let (a, b) = (scratch("digest-a"), scratch("digest-b"));
    let mut cfg = tiny("builtin:object-2", 8);
    cfg.cal_scenes = 1;
    generate(&cfg, &a, &|_| {}).expect("generates");
    generate(&cfg, &b, &|_| {}).expect("generates");
    let (da, db) = (
        BopDataset::new(&a).split_digest("cal").expect("digest"),
        BopDataset::new(&b).split_digest("cal").expect("digest"),
    );
    assert_eq!(da.sha256, db.sha256, "same scenes, same digest");
    assert_eq!((da.seed, da.scenes, da.split.as_str()), (Some(8), 1, "cal"));
    assert!(da.files >= 4, "{da:?}");
    assert_ne!(da.dataset, db.dataset, "the folder's name, not its path");
    assert!(!da.dataset.contains('/'));
    // Any change to a scene file changes the digest.
    let gt = b.join("cal/000002/scene_gt.json");
    let mut text = std::fs::read_to_string(&gt).expect("written");
    text.push(' ');
    std::fs::write(&gt, text).expect("writable");
    let changed = BopDataset::new(&b).split_digest("cal").expect("digest");
    assert_ne!(changed.sha256, da.sha256);
    assert_ne!(
        BopDataset::new(&a)
            .split_digest("test")
            .expect("digest")
            .sha256,
        da.sha256
    );
}

#[test]
fn synth_takes_an_object_spec_and_keeps_its_frame_and_keypoints() {
    let dir = scratch("from-spec");
    std::fs::create_dir_all(&dir).expect("writable");
    // A user's part: a mesh file and a spec of it with keypoints on its cue.
    let mesh = opde_synth::parts::builtin_part("object-2").expect("built in");
    let mesh_path = dir.join("part.stl");
    opde_data::stl::write_stl(&mesh_path, &mesh).expect("writes");
    let spec = ObjectSpec::from_mesh(
        &mesh,
        "part",
        "part.stl",
        opde_geom::mesh::AxisChoice::Auto,
        opde_data::AxisSource::Auto,
        16,
    )
    .and_then(|s| s.with_cue_keypoints(&mesh, 4))
    .expect("a spec");
    let spec_path = dir.join("part.json");
    spec.write(&spec_path).expect("writes");
    // The mesh's relative path is found beside the spec.
    let out = dir.join("data");
    let cfg = tiny(spec_path.to_str().expect("utf-8"), 3);
    generate(&cfg, &out, &|_| {}).expect("generates");
    let (_, written) = BopDataset::new(&out).object(None).expect("one object");
    assert_eq!(written, spec, "the dataset's spec is the user's");
    // A spec whose mesh changed since is refused.
    let mut other = spec.clone();
    other.mesh.sha256 = "0".repeat(64);
    let bad = dir.join("bad.json");
    other.write(&bad).expect("writes");
    let err = generate(
        &tiny(bad.to_str().expect("utf-8"), 3),
        &dir.join("bad"),
        &|_| {},
    )
    .map(|_| ())
    .expect_err("refused");
    assert!(
        err.to_string()
            .contains("not the mesh the spec was made from"),
        "{err}"
    );
}

#[test]
fn one_scene_made_alone_has_the_bytes_it_has_in_the_whole_dataset() {
    let cfg = tiny("builtin:object-2", 17);
    let (whole, alone) = (scratch("whole"), scratch("alone"));
    generate(&cfg, &whole, &|_| {}).expect("the dataset");
    let report = opde_synth::generate_scene(&cfg, &alone, 1).expect("scene 1 alone");
    assert_eq!((report.scene, report.split), (1, "test"));
    let scene = |root: &Path| root.join("test/000001");
    assert_eq!(digest(&scene(&whole)), digest(&scene(&alone)));
    assert!(
        !alone.join("train").exists(),
        "only the scene asked for is made"
    );
    assert!(
        opde_synth::generate_scene(&cfg, &alone, 2).is_err(),
        "a scene past the dataset's"
    );
    for dir in [whole, alone] {
        let _ = std::fs::remove_dir_all(dir);
    }
}
