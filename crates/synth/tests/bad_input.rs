//! Bad input: clear errors, or a warning where the result is still valid.

use opde_synth::bin::BinConfig;
use opde_synth::{SynthError, generate};

use crate::common::{scratch, tiny};

#[test]
fn a_part_that_does_not_fit_the_bin() {
    let mut cfg = tiny("builtin:object-2", 1);
    cfg.bin = BinConfig {
        inner_mm: [20.0, 60.0, 40.0],
        ..BinConfig::default()
    };
    let e = generate(&cfg, &scratch("fit"), &|_| {}).expect_err("too large");
    assert!(matches!(e, SynthError::PartTooLarge { .. }), "{e}");
    assert!(e.to_string().contains("--bin"), "{e}");
}

#[test]
fn zero_instances_or_scenes() {
    let mut cfg = tiny("builtin:object-2", 1);
    cfg.instances = (0, 0);
    assert!(matches!(
        generate(&cfg, &scratch("zero"), &|_| {}),
        Err(SynthError::TooFew { .. })
    ));
    let mut cfg = tiny("builtin:object-2", 1);
    cfg.scenes = 0;
    assert!(matches!(
        generate(&cfg, &scratch("zero-s"), &|_| {}),
        Err(SynthError::TooFew { .. })
    ));
    // No train or test scenes is fine with cal scenes (a model that needs no training).
    cfg.cal_scenes = 1;
    cfg.validate().expect("cal scenes alone");
    let mut cfg = tiny("builtin:object-2", 1);
    cfg.instances = (9, 3);
    assert!(matches!(
        generate(&cfg, &scratch("range"), &|_| {}),
        Err(SynthError::BadRange { lo: 9, hi: 3 })
    ));
}

#[test]
fn an_unwritable_or_used_output_folder() {
    // A path below a regular file cannot be created.
    let file = scratch("file");
    std::fs::create_dir_all(file.parent().expect("parent")).expect("tmp");
    std::fs::write(&file, b"x").expect("writable tmp");
    let e =
        generate(&tiny("builtin:object-2", 1), &file.join("out"), &|_| {}).expect_err("unwritable");
    assert!(matches!(e, SynthError::Unwritable { .. }), "{e}");
    // A folder that already holds a dataset is not overwritten.
    let used = scratch("used");
    generate(&tiny("builtin:object-2", 1), &used, &|_| {}).expect("first run");
    let e = generate(&tiny("builtin:object-2", 1), &used, &|_| {}).expect_err("not empty");
    assert!(matches!(e, SynthError::OutputNotEmpty(_)), "{e}");
}

#[test]
fn a_non_watertight_mesh_gives_a_warning_and_a_dataset() {
    // object-2 without its bottom face: still renders and drops, but is open.
    let mut mesh = opde_synth::parts::builtin_part("object-2").expect("built in");
    mesh.triangles
        .retain(|t| !t.iter().all(|&i| mesh.vertices[i as usize].z == 0.0));
    let dir = scratch("open");
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("open.stl");
    opde_data::stl::write_stl(&path, &mesh).expect("writes");
    let s = generate(
        &tiny(path.to_str().expect("utf-8"), 1),
        &dir.join("out"),
        &|_| {},
    )
    .expect("still valid");
    assert!(
        s.warnings.iter().any(|w| w.contains("not watertight")),
        "{:?}",
        s.warnings
    );
}

#[test]
fn an_unknown_builtin() {
    let e = generate(&tiny("builtin:nut", 1), &scratch("unknown"), &|_| {}).expect_err("unknown");
    assert!(e.to_string().contains("builtin:object-1"), "{e}");
}
