//! Output helpers: JSON files, a tee of two writers.

use anyhow::{Context as _, Result, bail};
use frsba_study::report::{self};
use std::io::Write;
use std::path::Path;

pub(crate) fn write_json_file<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        report::create_dir(parent)?;
    }
    report::write_json(path, value)?;
    Ok(())
}

/// Writes every line to both.
pub(crate) struct Tee<A: Write, B: Write>(pub(crate) A, pub(crate) B);

impl<A: Write, B: Write> Write for Tee<A, B> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write_all(buf)?;
        self.1.write_all(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()?;
        self.1.flush()
    }
}

/// Add `key` to the JSON object in `path`, every other number kept bit for bit (serde_json's
/// `float_roundtrip`: its default parser reads some numbers one ulp off, and the run JSON's
/// indexes would then differ from `frsba report`'s).
pub(crate) fn add_to_json_file(path: &Path, key: &str, item: serde_json::Value) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let Some(map) = value.as_object_mut() else {
        bail!("{}: not a JSON object", path.display());
    };
    map.insert(key.into(), item);
    write_json_file(path, &value)
}
