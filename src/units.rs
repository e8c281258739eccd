//! Lengths with unit suffixes: `40um`, `0.4mm`, `0.01` (metres).

use crate::error::{Error, Result};

/// Parses a length in metres from `s`; suffixes `m`, `cm`, `mm`, `um`, `µm`, `nm`.
/// `name` is the option being parsed, for the error message.
///
/// # Errors
/// Garbled text, or a value that is not finite (`1e400`, `nan`, `inf`).
pub fn parse_length(name: &str, s: &str) -> Result<f64> {
    let t = s.trim();
    const SUFFIXES: [(&str, f64); 6] = [
        ("um", 1e-6),
        ("µm", 1e-6),
        ("nm", 1e-9),
        ("mm", 1e-3),
        ("cm", 1e-2),
        ("m", 1.0),
    ];
    let (num, scale) = SUFFIXES
        .iter()
        .find_map(|(suf, f)| t.strip_suffix(suf).map(|n| (n.trim_end(), *f)))
        .unwrap_or((t, 1.0));
    let bad = || {
        Error::setting(
            name,
            format!("{s:?} is not a length (e.g. 40um, 0.4mm, 0.01)"),
        )
    };
    // Rust's parser accepts "inf"/"nan"; a length never is.
    if num.is_empty()
        || !num.starts_with(|c: char| c.is_ascii_digit() || c == '.' || c == '-' || c == '+')
    {
        return Err(bad());
    }
    let v: f64 = num.parse().map_err(|_| bad())?;
    let v = v * scale;
    if !v.is_finite() {
        return Err(Error::setting(
            name,
            format!("{s:?} is not a finite length"),
        ));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suffixes_scale_to_metres() {
        for (s, v) in [
            ("40um", 40e-6),
            ("0.4mm", 4e-4),
            ("0.01", 0.01),
            ("2 cm", 0.02),
            ("3m", 3.0),
            ("5µm", 5e-6),
        ] {
            let got = parse_length("--x", s).unwrap();
            assert!((got - v).abs() <= 1e-15 * v, "{s}: {got} != {v}");
        }
    }

    #[test]
    fn garbage_and_non_finite_are_rejected() {
        for s in ["40uu", "1e400", "nan", "inf", "", "um", "4 0um", "-infm"] {
            assert!(parse_length("--rmin", s).is_err(), "{s} accepted");
        }
    }
}
