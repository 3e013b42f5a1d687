//! Files of a run directory written whole or cut back: JSON replaced atomically, a record
//! file cut back to its length at a checkpoint.

use anyhow::{ensure, Context, Result};
use serde::Serialize;
use std::path::Path;

/// Writes JSON atomically (write, then rename); NaN becomes null.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(value)?)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

/// Cuts a record file of the run (`metrics.csv`, ...) back to its length at the
/// checkpoint, `bytes`; returns it open for appending.
pub fn cut_back(path: &Path, bytes: u64) -> Result<std::fs::File> {
    let file = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    let len = file.metadata()?.len();
    ensure!(
        len >= bytes,
        "{} holds {len} bytes, fewer than the {bytes} of the checkpoint",
        path.display()
    );
    file.set_len(bytes)?;
    Ok(file)
}
