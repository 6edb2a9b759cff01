//! Tests of the fuzzer: its mutations, its seeds, and the kept regression inputs, each of which
//! once crashed, hung or exhausted memory and must now be handled (exit 0 or 1).

use std::path::Path;
use std::process::Command;

fn fuzz(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_opde-fuzz"))
        .args(args)
        .output()
        .expect("the fuzzer runs")
}

/// Every seed is a valid input: its target accepts it (exit 0).
#[test]
fn every_seed_is_accepted() {
    let dir = std::env::temp_dir().join(format!("opde-fuzz-seeds-{}", std::process::id()));
    let o = fuzz(&["seeds", dir.to_str().expect("utf-8")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for target in std::fs::read_dir(&dir).expect("written") {
        let target = target.expect("entry").path();
        let name = target
            .file_name()
            .and_then(|n| n.to_str())
            .expect("utf-8")
            .to_string();
        for seed in std::fs::read_dir(&target).expect("a folder") {
            let seed = seed.expect("entry").path();
            // The target reads its input under its own file name (the extension picks the format).
            let scratch = dir.join(format!("{name}-exec"));
            std::fs::create_dir_all(&scratch).expect("writable");
            let ext = seed.extension().and_then(|e| e.to_str()).unwrap_or("");
            let input = scratch.join(format!("input.{ext}"));
            let input = match name.as_str() {
                "intrinsics" => scratch.join("camera.json"),
                "poses" => scratch.join("poses.json"),
                "scene_camera" | "scene_gt" => scratch.join(seed.file_name().expect("named")),
                "model_json" => scratch.join("model.json"),
                "safetensors" => scratch.join("model.safetensors"),
                "object_spec" => scratch.join("object.json"),
                _ => input,
            };
            std::fs::copy(&seed, &input).expect("copied");
            let o = fuzz(&["exec", &name, input.to_str().expect("utf-8")]);
            assert!(
                o.status.success(),
                "{}: {}",
                seed.display(),
                String::from_utf8_lossy(&o.stderr)
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The inputs the fuzzer once found failing (kept under `regressions/TARGET/`) are all handled.
#[test]
fn kept_findings_are_handled() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("regressions");
    let o = fuzz(&["replay", dir.to_str().expect("utf-8")]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("0 still failing"), "{out}");
}
