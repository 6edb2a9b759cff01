//! Provenance of a split without machine paths: the dataset's name, the seed `opde synth` made
//! it with, and a SHA-256 of the split's scene files' contents.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::BopDataset;
use crate::error::{DataError, Result};

/// What names a split's data, wherever it lies.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitDigest {
    /// The dataset folder's name (not its path).
    pub dataset: String,
    pub split: String,
    /// The seed in the dataset's `opde_synth.json`, when `opde synth` made it.
    pub seed: Option<u64>,
    pub scenes: usize,
    pub files: usize,
    /// SHA-256 over every file of every scene folder of the split, in sorted order of their
    /// paths relative to the split folder: each path's UTF-8 bytes, a 0 byte, the content's
    /// length (8 bytes, little-endian), the content.
    pub sha256: String,
}

impl BopDataset {
    /// The digest of `split` (see [`SplitDigest`]).
    pub fn split_digest(&self, split: &str) -> Result<SplitDigest> {
        let split_dir = self.root.join(split);
        let ids = self.scene_ids(split)?;
        let mut files = Vec::new();
        for id in &ids {
            collect_files(&self.scene_dir(split, *id), &mut files)?;
        }
        files.sort();
        let mut hash = Sha256::new();
        for path in &files {
            let rel = path.strip_prefix(&split_dir).unwrap_or(path);
            let bytes = std::fs::read(path).map_err(|e| DataError::io(path, "read", e))?;
            hash.update(rel.to_string_lossy().as_bytes());
            hash.update([0u8]);
            hash.update((bytes.len() as u64).to_le_bytes());
            hash.update(&bytes);
        }
        let seed = std::fs::read(self.root.join("opde_synth.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|v| v.get("seed").and_then(serde_json::Value::as_u64));
        Ok(SplitDigest {
            dataset: dataset_name(&self.root),
            split: split.to_string(),
            seed,
            scenes: ids.len(),
            files: files.len(),
            sha256: format!("{:x}", hash.finalize()),
        })
    }
}

/// The folder's own name (of its canonical path for `.`).
fn dataset_name(root: &Path) -> String {
    let named = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    named(root)
        .or_else(|| root.canonicalize().ok().as_deref().and_then(named))
        .unwrap_or_else(|| "dataset".into())
}

fn collect_files(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, "list", e))?;
    for entry in entries {
        let path = entry.map_err(|e| DataError::io(dir, "list", e))?.path();
        if path.is_dir() {
            collect_files(&path, out)?;
        } else {
            out.push(path);
        }
    }
    Ok(())
}
