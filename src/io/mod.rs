//! Reading and writing beds. Writers are pure over `impl Write`; files are
//! written through [`write_atomic`] (temporary file in the target directory,
//! then rename), so a failed run never leaves a half-written file and never
//! destroys an earlier result.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::bed::Bed;
use crate::error::{Error, Result};

pub mod csv;
pub mod json;
pub mod plot;
pub mod svg;

/// Output format, chosen from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `granpack-bed/1` JSON (`.json`).
    Json,
    /// Disk table CSV (`.csv`); a `contacts.csv` is written beside it.
    Csv,
    /// SVG picture (`.svg`).
    Svg,
}

impl Format {
    /// Format of `path` from its extension.
    ///
    /// # Errors
    /// Unknown or missing extension.
    pub fn from_path(path: &Path) -> Result<Format> {
        // A device or pipe without an extension (/dev/stdout) gets the bed file.
        if path.extension().is_none()
            && std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
        {
            return Ok(Format::Json);
        }
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("json") => Ok(Format::Json),
            Some("csv") => Ok(Format::Csv),
            Some("svg") => Ok(Format::Svg),
            other => Err(Error::setting(
                "--out",
                format!(
                    "{}: unknown output format {:?} (use .json, .csv or .svg)",
                    path.display(),
                    other.unwrap_or("")
                ),
            )),
        }
    }
}

/// Writes `path` atomically: `fill` writes into a temporary file in the same
/// directory, which is renamed over `path` only when everything succeeded.
///
/// # Errors
/// Missing directory, no permission, full disk: the error names `path`, and
/// any earlier file at `path` is left untouched.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let io_err = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    // A device or pipe (/dev/stdout, /dev/full, a FIFO) is written in place:
    // renaming a temporary file over it would replace the device node.
    if let Ok(meta) = std::fs::metadata(path)
        && !meta.is_file()
        && !meta.is_dir()
    {
        let result = (|| {
            let mut w =
                std::io::BufWriter::new(std::fs::OpenOptions::new().write(true).open(path)?);
            fill(&mut w)?;
            w.flush()
        })();
        return result.map_err(io_err);
    }
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::setting("--out", format!("{} is not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(e));
    }
    Ok(())
}

/// Writes `bed` to `path` in the format of its extension (atomically).
///
/// # Errors
/// As [`write_atomic`], or an unknown extension.
pub fn write_bed(bed: &Bed, path: &Path) -> Result<()> {
    match Format::from_path(path)? {
        Format::Json => write_atomic(path, |w| json::write(bed, w)),
        Format::Svg => write_atomic(path, |w| svg::write(bed, &svg::SvgOptions::default(), w)),
        Format::Csv => {
            let contacts = path.with_file_name(format!(
                "{}-contacts.csv",
                path.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            ));
            write_atomic(path, |w| csv::write_disks(bed, w))?;
            write_atomic(&contacts, |w| csv::write_contacts(bed, w))
        }
    }
}

/// Reads and validates a bed file.
///
/// # Errors
/// Unreadable file, not JSON, wrong schema, missing fields, invalid values.
pub fn read_bed(path: &Path) -> Result<Bed> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    json::read(&bytes).map_err(|reason| Error::Format {
        path: path.into(),
        line: None,
        reason,
    })
}
