//! Helpers: fixture paths, scratch folders, the shared real data.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "opde-data-{}-{}-{name}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir is writable");
    dir
}

/// `../shared/data/REL` seen from the workspace root (or `$OPDE_SHARED_DATA/REL`), or `None`
/// (with the reason printed) when the shared folder is absent.
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    let root = std::env::var_os("OPDE_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let path = root.join(rel);
    if path.exists() {
        Some(path)
    } else {
        skip_note(&path);
        None
    }
}

/// Says why a test skipped. Written to the stderr handle directly: the test harness captures
/// `println!`, and a skip should be visible in the normal test output.
fn skip_note(missing: &Path) {
    use std::io::Write as _;
    let _ = writeln!(
        std::io::stderr(),
        "skipped: {} is absent (the real test data live in ../shared/data beside the repository; set OPDE_SHARED_DATA)",
        missing.display()
    );
}
