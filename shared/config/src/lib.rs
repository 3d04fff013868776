//! Typed, validated configuration for frsba.
//!
//! Every configuration struct in the workspace derives `Deserialize` with
//! `#[serde(deny_unknown_fields)]` and implements [`Validate`]. [`load`] reads a TOML file,
//! parses it and validates it; every error it returns names the file, the field and the value,
//! so a researcher can fix a bad config without reading code.
#![cfg_attr(test, allow(clippy::unwrap_used))]

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

pub mod private;

/// A field that failed validation: where it is, what it holds, and why that is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// Dotted path of the field inside the file, e.g. `actuator.a0`.
    pub field: String,
    /// The offending value as the user wrote it (formatted).
    pub value: String,
    /// What the value must be.
    pub reason: String,
}

impl Invalid {
    pub fn new(
        field: impl Into<String>,
        value: impl fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    /// Prefix the field path with a parent table name (`a0` → `actuator.a0`).
    #[must_use]
    pub fn within(mut self, parent: &str) -> Self {
        if !parent.is_empty() {
            self.field = format!("{parent}.{}", self.field);
        }
        self
    }
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "field `{}` = {}: {}",
            self.field, self.value, self.reason
        )
    }
}

impl std::error::Error for Invalid {}

/// A configuration section that can check its own values after parsing.
pub trait Validate {
    /// Check every field; the first bad one is returned with its dotted path.
    fn validate(&self) -> Result<(), Invalid>;
}

/// Why a configuration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: cannot read", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}:{line}:{column}: {message}\n    {line_text}", path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
        line_text: String,
    },
    #[error("{}: {invalid}", path.display())]
    Invalid { path: PathBuf, invalid: Invalid },
}

/// Read, parse and validate a TOML file.
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_str(&text, path)
}

/// Parse and validate TOML text; `path` is used only to name the source in errors.
pub fn from_str<T: DeserializeOwned + Validate>(text: &str, path: &Path) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|e| parse_error(&e, text, path))?;
    value.validate().map_err(|invalid| ConfigError::Invalid {
        path: path.to_path_buf(),
        invalid,
    })?;
    Ok(value)
}

fn parse_error(error: &toml::de::Error, text: &str, path: &Path) -> ConfigError {
    let offset = error.span().map_or(0, |span| span.start);
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = offset - line_start + 1;
    let line_text = text[line_start..]
        .lines()
        .next()
        .unwrap_or_default()
        .trim()
        .to_string();
    ConfigError::Parse {
        path: path.to_path_buf(),
        line,
        column,
        message: error.message().trim().to_string(),
        line_text,
    }
}

/// `value` must be finite and strictly positive.
pub fn positive(field: &str, value: f64) -> Result<(), Invalid> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(field, value, "must be a finite number > 0"))
    }
}

/// `value` must be finite and ≥ 0.
pub fn non_negative(field: &str, value: f64) -> Result<(), Invalid> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(field, value, "must be a finite number >= 0"))
    }
}

/// `value` must be finite.
pub fn finite(field: &str, value: f64) -> Result<(), Invalid> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Invalid::new(field, value, "must be a finite number"))
    }
}

/// `value` must lie in `[low, high]`.
pub fn in_range(field: &str, value: f64, low: f64, high: f64) -> Result<(), Invalid> {
    if value.is_finite() && (low..=high).contains(&value) {
        Ok(())
    } else {
        Err(Invalid::new(
            field,
            value,
            format!("must lie in [{low}, {high}]"),
        ))
    }
}

/// Bounds `[min, max]` must be ordered and contain the nominal value.
pub fn bounds_contain(field: &str, min: f64, nominal: f64, max: f64) -> Result<(), Invalid> {
    if !(min.is_finite() && max.is_finite() && nominal.is_finite()) || min > max {
        return Err(Invalid::new(
            field,
            format!("[{min}, {max}]"),
            "bounds must be finite with min <= max",
        ));
    }
    if !(min..=max).contains(&nominal) {
        return Err(Invalid::new(
            field,
            format!("[{min}, {max}]"),
            format!("bounds must contain the nominal value {nominal}"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        volume_ml: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        chamber: Inner,
    }

    impl Validate for Outer {
        fn validate(&self) -> Result<(), Invalid> {
            positive("volume_ml", self.chamber.volume_ml).map_err(|e| e.within("chamber"))
        }
    }

    #[test]
    fn unknown_field_names_file_line_and_field() {
        let text = "[chamber]\nvolume_ml = 60.0\nvolum_ml = 3.0\n";
        let err = from_str::<Outer>(text, Path::new("plant.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("plant.toml:3:"), "{msg}");
        assert!(msg.contains("volum_ml"), "{msg}");
        assert!(msg.contains("volum_ml = 3.0"), "{msg}");
    }

    #[test]
    fn invalid_value_names_file_field_and_value() {
        let text = "[chamber]\nvolume_ml = -60.0\n";
        let err = from_str::<Outer>(text, Path::new("plant.toml")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "plant.toml: field `chamber.volume_ml` = -60: must be a finite number > 0"
        );
    }

    #[test]
    fn missing_file_names_the_file() {
        let err = load::<Outer>(Path::new("/nonexistent/frsba.toml")).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("/nonexistent/frsba.toml: cannot read")
        );
    }

    #[test]
    fn bounds_must_contain_nominal() {
        assert!(bounds_contain("a0", 280.0, 400.0, 520.0).is_ok());
        let err = bounds_contain("a0", 410.0, 400.0, 520.0).unwrap_err();
        assert!(err.to_string().contains("nominal value 400"));
        assert!(bounds_contain("a0", 520.0, 400.0, 280.0).is_err());
    }
}
