use crate::Error;
use std::path::Path;

/// A joint-space recording: one row per sample, time stamps strictly increasing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// Number of joints.
    pub nv: usize,
    /// Time stamps \[s\].
    pub t: Vec<f64>,
    /// Joint positions, one `Vec` of length nv per sample \[rad\].
    pub q: Vec<Vec<f64>>,
    /// Joint velocities per sample [rad/s].
    pub dq: Vec<Vec<f64>>,
    /// Measured joint torques per sample [N·m].
    pub tau: Vec<Vec<f64>>,
}

impl Recording {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Reads a CSV with header `t,q1..qn,dq1..dqn,tau1..taun`; errors name the line.
    pub fn from_csv_file(path: &Path) -> Result<Recording, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Recording {
            path: path.to_owned(),
            line: 0,
            message: e.to_string(),
        })?;
        Self::from_csv_str(&text, path)
    }

    /// Parses CSV text; `path` only names the source in errors.
    pub fn from_csv_str(text: &str, path: &Path) -> Result<Recording, Error> {
        let err = |line: usize, message: String| Error::Recording {
            path: path.to_owned(),
            line,
            message,
        };
        let mut lines = text.lines().enumerate();
        let (_, header) = lines
            .next()
            .ok_or_else(|| err(1, "empty file: expected a header line".into()))?;
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        if cols.len() < 4 || (cols.len() - 1) % 3 != 0 || cols[0] != "t" {
            return Err(err(
                1,
                format!("header must be t,q1..qn,dq1..dqn,tau1..taun; got '{header}'"),
            ));
        }
        let nv = (cols.len() - 1) / 3;
        for (k, prefix) in ["q", "dq", "tau"].iter().enumerate() {
            for i in 0..nv {
                let want = format!("{prefix}{}", i + 1);
                if cols[1 + k * nv + i] != want {
                    return Err(err(
                        1,
                        format!(
                            "column {} must be '{want}', got '{}'",
                            2 + k * nv + i,
                            cols[1 + k * nv + i]
                        ),
                    ));
                }
            }
        }
        let mut rec = Recording {
            nv,
            ..Default::default()
        };
        let mut row = Vec::with_capacity(cols.len());
        for (idx, line) in lines {
            let n = idx + 1;
            if line.trim().is_empty() {
                continue;
            }
            row.clear();
            for (c, field) in line.split(',').enumerate() {
                let v: f64 = field.trim().parse().map_err(|_| {
                    err(
                        n,
                        format!(
                            "column {} ('{}'): '{}' is not a number",
                            c + 1,
                            cols.get(c).unwrap_or(&"?"),
                            field.trim()
                        ),
                    )
                })?;
                if !v.is_finite() {
                    return Err(err(
                        n,
                        format!(
                            "column {} ('{}') is not finite ({v})",
                            c + 1,
                            cols.get(c).unwrap_or(&"?")
                        ),
                    ));
                }
                row.push(v);
            }
            if row.len() != cols.len() {
                return Err(err(
                    n,
                    format!("expected {} fields, got {}", cols.len(), row.len()),
                ));
            }
            if let Some(&last) = rec.t.last() {
                if row[0] <= last {
                    return Err(err(
                        n,
                        format!("time {} does not increase (previous {last})", row[0]),
                    ));
                }
            }
            rec.t.push(row[0]);
            rec.q.push(row[1..1 + nv].to_vec());
            rec.dq.push(row[1 + nv..1 + 2 * nv].to_vec());
            rec.tau.push(row[1 + 2 * nv..].to_vec());
        }
        if rec.is_empty() {
            return Err(err(0, "no samples after the header".into()));
        }
        Ok(rec)
    }
}
