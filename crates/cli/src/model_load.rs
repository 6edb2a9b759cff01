//! Loading a model folder for a command, with a word on stderr where its evidence table had to
//! be rebuilt and could not be stored (every later load then rebuilds it too).

use std::path::Path;

use anyhow::Result;
use opde_model::evidence_store::{NotStored, TABLE_FILE};
use opde_model::{Device, Predictor, TableSource};

/// [`Predictor::load`], noting an evidence table that is rebuilt at every load.
pub fn load_predictor(dir: &Path, device: &Device) -> Result<Predictor> {
    let predictor = Predictor::load(dir, device)?;
    if let Some(TableSource::Rebuilt { why, saved: false }) =
        predictor.evidence().map(|e| e.source())
    {
        let why = match why {
            NotStored::Missing => "missing".to_string(),
            NotStored::Stale => "built for another part or grid".to_string(),
            NotStored::Damaged(w) => format!("damaged: {w}"),
        };
        eprintln!(
            "note: {}/{TABLE_FILE} ({why}) was rebuilt from part.ply and could not be stored there (read-only folder?): every load will rebuild it (about 2 s)",
            dir.display()
        );
    }
    Ok(predictor)
}
