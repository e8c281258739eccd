//! The `granpack-bed/1` JSON file. Floats are written in shortest round-trip
//! form, so they read back bit-identical.

use std::io::Write;

use crate::bed::Bed;

/// Writes `bed` as pretty JSON.
pub fn write(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *w, bed)?;
    w.write_all(b"\n")
}

/// Parses and validates a bed; the error is one line naming the problem.
pub fn read(bytes: &[u8]) -> Result<Bed, String> {
    let bed: Bed = serde_json::from_slice(bytes).map_err(|e| {
        if e.is_syntax() || e.is_eof() {
            format!("not a granpack bed file (invalid JSON: {e})")
        } else {
            format!("not a valid granpack-bed/1 file: {e}")
        }
    })?;
    bed.validate().map_err(|e| e.to_string())?;
    Ok(bed)
}
