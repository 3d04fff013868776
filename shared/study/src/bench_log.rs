//! A researcher's own bench log for `frsba identify`: CSV with a header row and (at least) the
//! columns `time_s,pressure_kpa,angle_deg`, uniformly sampled. Every error names the file, the
//! line, the column and the cell.

use std::path::{Path, PathBuf};

/// The identification input read from a bench log.
#[derive(Debug, Clone)]
pub struct BenchLog {
    pub path: PathBuf,
    pub sample_time_s: f64,
    pub time_s: Vec<f64>,
    pub pressure_kpa: Vec<f64>,
    pub angle_deg: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchLogError {
    #[error("{}: cannot read", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: line {line}", path.display())]
    Csv {
        path: PathBuf,
        line: u64,
        #[source]
        source: csv::Error,
    },
    #[error("{}: missing column `{column}` (the header has: {header})", path.display())]
    MissingColumn {
        path: PathBuf,
        column: &'static str,
        header: String,
    },
    #[error("{}: line {line}, column `{column}`: `{cell}` is not a finite number", path.display())]
    NotANumber {
        path: PathBuf,
        line: u64,
        column: &'static str,
        cell: String,
    },
    #[error(
        "{}: line {line}, column `time_s`: sampling is not uniform: step {step_s} s differs from the first step {first_step_s} s",
        path.display()
    )]
    NonUniform {
        path: PathBuf,
        line: u64,
        step_s: f64,
        first_step_s: f64,
    },
    #[error("{}: {rows} data rows: identification needs at least {needed}", path.display())]
    TooShort {
        path: PathBuf,
        rows: usize,
        needed: usize,
    },
}

const COLUMNS: [&str; 3] = ["time_s", "pressure_kpa", "angle_deg"];
/// Relative tolerance on the sampling step (logging jitter, decimal rounding of time stamps).
const STEP_TOLERANCE: f64 = 0.01;
const MIN_ROWS: usize = 100;

impl BenchLog {
    pub fn read(path: &Path) -> Result<Self, BenchLogError> {
        let file = std::fs::File::open(path).map_err(|source| BenchLogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_reader(file, path)
    }

    /// Parse CSV from any reader; `path` names the source in errors.
    pub fn from_reader(reader: impl std::io::Read, path: &Path) -> Result<Self, BenchLogError> {
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(reader);
        let csv_error = |e: csv::Error| BenchLogError::Csv {
            path: path.to_path_buf(),
            line: e.position().map_or(0, csv::Position::line),
            source: e,
        };
        let header = csv.headers().map_err(csv_error)?.clone();
        let mut index = [0usize; 3];
        for (slot, column) in index.iter_mut().zip(COLUMNS) {
            *slot = header.iter().position(|h| h == column).ok_or_else(|| {
                BenchLogError::MissingColumn {
                    path: path.to_path_buf(),
                    column,
                    header: header.iter().collect::<Vec<_>>().join(","),
                }
            })?;
        }
        let mut columns: [Vec<f64>; 3] = Default::default();
        for record in csv.records() {
            let record = record.map_err(csv_error)?;
            let line = record.position().map_or(0, csv::Position::line);
            for ((values, &i), column) in columns.iter_mut().zip(&index).zip(COLUMNS) {
                let cell = record.get(i).unwrap_or_default();
                match cell.parse::<f64>() {
                    Ok(v) if v.is_finite() => values.push(v),
                    _ => {
                        return Err(BenchLogError::NotANumber {
                            path: path.to_path_buf(),
                            line,
                            column,
                            cell: cell.to_string(),
                        });
                    }
                }
            }
        }
        let [time_s, pressure_kpa, angle_deg] = columns;
        if time_s.len() < MIN_ROWS {
            return Err(BenchLogError::TooShort {
                path: path.to_path_buf(),
                rows: time_s.len(),
                needed: MIN_ROWS,
            });
        }
        let first_step_s = time_s[1] - time_s[0];
        for (i, pair) in time_s.windows(2).enumerate() {
            let step_s = pair[1] - pair[0];
            if first_step_s.is_nan()
                || first_step_s <= 0.0
                || (step_s - first_step_s).abs() > STEP_TOLERANCE * first_step_s
            {
                return Err(BenchLogError::NonUniform {
                    path: path.to_path_buf(),
                    // Header is line 1, the first data row line 2; pair i ends at row i + 1.
                    line: i as u64 + 3,
                    step_s,
                    first_step_s,
                });
            }
        }
        let sample_time_s = (time_s[time_s.len() - 1] - time_s[0]) / (time_s.len() - 1) as f64;
        Ok(Self {
            path: path.to_path_buf(),
            sample_time_s,
            time_s,
            pressure_kpa,
            angle_deg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(rows: usize, f: impl Fn(usize) -> String) -> String {
        let mut s = String::from("time_s,pressure_kpa,angle_deg\n");
        for i in 0..rows {
            s.push_str(&f(i));
            s.push('\n');
        }
        s
    }

    fn parse(text: &str) -> Result<BenchLog, BenchLogError> {
        BenchLog::from_reader(text.as_bytes(), Path::new("bench.csv"))
    }

    #[test]
    fn reads_uniform_log_in_any_column_order() {
        let mut text = String::from("angle_deg,extra,time_s,pressure_kpa\n");
        for i in 0..200 {
            text.push_str(&format!(
                "{},x,{:.3},{}\n",
                i as f64 * 0.1,
                i as f64 * 0.005,
                50.0
            ));
        }
        let log = parse(&text).unwrap();
        assert_eq!(log.time_s.len(), 200);
        assert!((log.sample_time_s - 0.005).abs() < 1e-12);
        assert_eq!(log.angle_deg[10], 1.0);
    }

    #[test]
    fn missing_column_is_named() {
        let err = parse("time_s,angle_deg\n0,1\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "bench.csv: missing column `pressure_kpa` (the header has: time_s,angle_deg)"
        );
    }

    #[test]
    fn non_numeric_cell_is_named_with_line_and_column() {
        let text = log(200, |i| {
            if i == 4 {
                "0.020,abc,1".to_string()
            } else {
                format!("{},50,1", i as f64 * 0.005)
            }
        });
        let err = parse(&text).unwrap_err().to_string();
        assert_eq!(
            err,
            "bench.csv: line 6, column `pressure_kpa`: `abc` is not a finite number"
        );
    }

    #[test]
    fn non_uniform_time_is_rejected_with_its_line() {
        let text = log(200, |i| {
            let t = if i >= 50 {
                i as f64 * 0.005 + 0.002
            } else {
                i as f64 * 0.005
            };
            format!("{t},50,1")
        });
        let err = parse(&text).unwrap_err().to_string();
        assert!(
            err.starts_with("bench.csv: line 52, column `time_s`: sampling is not uniform"),
            "{err}"
        );
    }

    #[test]
    fn too_short_is_rejected() {
        let err = parse(&log(10, |i| format!("{},50,1", i as f64 * 0.005))).unwrap_err();
        assert!(err.to_string().contains("10 data rows"));
    }
}
