//! opde-api's tests: one module per concern.

mod astray;
mod demo;
mod ends_gate;
mod grid;
mod onboard;
mod revolution_gate;
mod scene;
mod shift;
mod shift_suite;
mod tilt_gate;

/// A fresh scratch folder for test `name` (removed first if a run left it).
pub fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("opde-api-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}
