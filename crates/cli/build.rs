//! Records the commit the binary is built from (`OPDE_GIT_REVISION`), so that a training run's
//! `run.json` names it wherever the binary runs; "-dirty" when tracked files differ from it;
//! "unknown" outside a git checkout (e.g. a crate from a registry).

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let revision = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(rev) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=OPDE_GIT_REVISION={revision}");
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        for f in ["HEAD", "index"] {
            println!("cargo:rerun-if-changed={dir}/{f}");
        }
        // Any edit of the sources can make the tree dirty (cargo scans the folder's files).
        println!("cargo:rerun-if-changed=../../crates");
    }
}
