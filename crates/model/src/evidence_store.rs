//! The evidence's cue band and cost table stored beside a model (`part-evidence.bin`), so that
//! loading a model does not rebuild them from the mesh (≈ 2 s for object-2). A cache: a missing,
//! stale or damaged file is rebuilt from `part.ply`, never trusted.
//!
//! Layout: the 8-byte magic `OPDE-EVT`, a little-endian `u32` header length, the header as JSON
//! ([`Header`]), then the table's values as little-endian `f32`. The header keys the table to
//! what it was built from (table version, mesh hash, symmetry frame, revolutions, clip) and
//! carries the values' sha256, so a truncated or altered file is told apart from a good one.

use std::io::Write;
use std::path::Path;

use opde_data::ObjectSpec;
use opde_geom::evidence::{CueBand, CueTable, MAX_STORED_ENTRIES, TABLE_VERSION, TableLayout};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The stored table's file in a model folder.
pub const TABLE_FILE: &str = "part-evidence.bin";
const MAGIC: &[u8; 8] = b"OPDE-EVT";
/// A header longer than this is not one of ours.
const MAX_HEADER_BYTES: usize = 64 * 1024;

/// What a stored table was built from; a table is used only where all of it matches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableKey {
    pub version: u32,
    pub mesh_sha256: String,
    pub obj_from_sym: [[f32; 4]; 4],
    pub revolutions: usize,
    pub clip_mm: f32,
}

impl TableKey {
    pub fn new(spec: &ObjectSpec, revolutions: usize, clip_mm: f32) -> Self {
        Self {
            version: TABLE_VERSION,
            mesh_sha256: spec.mesh.sha256.clone(),
            obj_from_sym: spec.obj_from_sym,
            revolutions,
            clip_mm,
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct Header {
    key: TableKey,
    /// `None`: the part has no cue (and the file no values).
    band: Option<StoredBand>,
    values_sha256: String,
}

#[derive(Debug, Serialize, Deserialize)]
struct StoredBand {
    rho: (f32, f32),
    z: (f32, f32),
    rho0: f32,
    z0: f32,
    cell: f32,
    n_rho: usize,
    n_z: usize,
    bins: usize,
}

/// The band and table of a part, as stored (`None` for a part without a cue).
pub type StoredTable = Option<(CueBand, CueTable)>;

/// Why a stored table was not used.
#[derive(Debug, Clone, PartialEq)]
pub enum NotStored {
    Missing,
    /// Built for another mesh, frame, grid, clip or table version.
    Stale,
    /// Not a table file, truncated, or its values altered (the message says which).
    Damaged(String),
}

/// Reads `dir`'s stored table if it was built for `key`.
pub fn read(dir: &Path, key: &TableKey) -> Result<StoredTable, NotStored> {
    let path = dir.join(TABLE_FILE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(NotStored::Missing),
        Err(e) => return Err(NotStored::Damaged(e.to_string())),
    };
    parse(&bytes, key)
}

fn parse(bytes: &[u8], key: &TableKey) -> Result<StoredTable, NotStored> {
    let damaged = |why: &str| NotStored::Damaged(why.to_string());
    let rest = bytes
        .strip_prefix(MAGIC.as_slice())
        .ok_or_else(|| damaged("not an opde evidence table (wrong magic)"))?;
    let (len, rest) = rest
        .split_first_chunk::<4>()
        .ok_or_else(|| damaged("truncated before the header"))?;
    let len = u32::from_le_bytes(*len) as usize;
    if len > MAX_HEADER_BYTES || len > rest.len() {
        return Err(damaged("truncated or oversized header"));
    }
    let (header, values) = rest.split_at(len);
    let header: Header =
        serde_json::from_slice(header).map_err(|e| NotStored::Damaged(format!("header: {e}")))?;
    if header.key != *key {
        return Err(NotStored::Stale);
    }
    if hex_sha256(values) != header.values_sha256 {
        return Err(damaged("its values do not match their checksum"));
    }
    let Some(b) = header.band else {
        return if values.is_empty() {
            Ok(None)
        } else {
            Err(damaged("values stored for a part without a cue"))
        };
    };
    if values.len() % 4 != 0 || values.len() / 4 > MAX_STORED_ENTRIES {
        return Err(damaged(
            "its values are not a whole number of f32 within the size limit",
        ));
    }
    let values = values
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let layout = TableLayout {
        rho0: b.rho0,
        z0: b.z0,
        cell: b.cell,
        n_rho: b.n_rho,
        n_z: b.n_z,
        bins: b.bins,
    };
    let table = CueTable::from_parts(layout, values, key.clip_mm)
        .map_err(|e| NotStored::Damaged(e.to_string()))?;
    Ok(Some((CueBand { rho: b.rho, z: b.z }, table)))
}

/// Writes the table into `dir` (through a temporary file renamed into place, so a reader never
/// sees half a file).
pub fn write(
    dir: &Path,
    key: &TableKey,
    band: Option<(CueBand, &CueTable)>,
) -> std::io::Result<()> {
    let values: Vec<u8> = band
        .map(|(_, t)| t.values().iter().flat_map(|v| v.to_le_bytes()).collect())
        .unwrap_or_default();
    let header = Header {
        key: key.clone(),
        band: band.map(|(b, t)| {
            let l = t.layout();
            StoredBand {
                rho: b.rho,
                z: b.z,
                rho0: l.rho0,
                z0: l.z0,
                cell: l.cell,
                n_rho: l.n_rho,
                n_z: l.n_z,
                bins: l.bins,
            }
        }),
        values_sha256: hex_sha256(&values),
    };
    let header = serde_json::to_vec(&header).map_err(std::io::Error::other)?;
    let tmp = dir.join(format!("{TABLE_FILE}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(MAGIC)?;
        f.write_all(&(header.len() as u32).to_le_bytes())?;
        f.write_all(&header)?;
        f.write_all(&values)?;
        f.sync_all()?;
        std::fs::rename(&tmp, dir.join(TABLE_FILE))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn hex_sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}
