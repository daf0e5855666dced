//! `run --record DIR` (README, "Recording"): every FMU output at every step, one CSV per robot,
//! `DIR/<robot id>.fmu.csv`.
//!
//! The columns are fixed when the recorder is made, from the parsed modelDescription: `k`, `t`,
//! the schedule's inputs as `in.<name>`, every scalar output of a numeric or Boolean type in
//! modelDescription order, `status`. A row is written after the state's command was published
//! (the step loop calls [`Recorder::record`] then), so the recording sits in the simulator's
//! half of the cycle, not between a state and its command.

use crate::fmu_host::{Causality, FmuHost, FmuStatus, Value, Values, VarType};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

/// The FMU inputs the bridge sets from the run file's schedules (README, "Run file"),
/// recorded as `in.<name>` when the FMU has them.
pub const SCHEDULE_INPUTS: [&str; 3] = ["impact.request", "impact.force", "preconfigure"];

/// Buffer of the file writer: about 60 rows of PreImpact.fmu, one `write` per ~60 ms at 1 kHz.
const BUFFER: usize = 64 * 1024;

/// `DIR/<robot id>.fmu.csv`.
pub fn path(dir: &Path, robot: &str) -> PathBuf {
    dir.join(format!("{robot}.fmu.csv"))
}

/// Creates `dir` (and its parents) and the file of each robot in it (truncated); the error
/// names the path that failed.
pub fn create_files<'a>(
    dir: &Path,
    robots: impl IntoIterator<Item = &'a str>,
) -> Result<Vec<(PathBuf, File)>, String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("--record: cannot create directory {}: {e}", dir.display()))?;
    robots
        .into_iter()
        .map(|id| {
            let p = path(dir, id);
            File::create(&p)
                .map(|f| (p.clone(), f))
                .map_err(|e| format!("--record: cannot create {}: {e}", p.display()))
        })
        .collect()
}

/// A header field, quoted (RFC 4180) if the name holds a comma, quote or line break, as an FMI
/// structured name such as `A[1,2]` can.
fn csv_field(name: &str) -> std::borrow::Cow<'_, str> {
    if name.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", name.replace('"', "\"\"")).into()
    } else {
        name.into()
    }
}

/// The `status` column's word for an FMU status.
fn status_word(s: FmuStatus) -> &'static str {
    match s {
        FmuStatus::Ok => "ok",
        FmuStatus::Warning => "warning",
        FmuStatus::Discard => "discard",
        FmuStatus::Error | FmuStatus::Fatal => "error",
    }
}

/// `,x` in the shortest decimal that reads back as `x` (Rust's `{}` and `{:e}` both print
/// the shortest round-trip digits), with an exponent outside 1e-5 ≤ |x| < 1e16 as ryu and
/// JavaScript do, so that a 1e-18 does not spell out its zeros. `magnitude` is |x|.
fn write_float<T: std::fmt::Display + std::fmt::LowerExp>(
    out: &mut impl std::io::Write,
    x: T,
    magnitude: f64,
) -> std::io::Result<()> {
    if magnitude == 0.0 || !magnitude.is_finite() || (1e-5..1e16).contains(&magnitude) {
        write!(out, ",{x}")
    } else {
        write!(out, ",{x:e}")
    }
}

/// One robot's recording.
pub struct Recorder {
    path: PathBuf,
    out: BufWriter<File>,
    /// The `in.*` inputs, then the outputs, in column order.
    values: Values,
    /// Set after the first write error: nothing more is written.
    failed: bool,
}

impl Recorder {
    /// The recorder of `host`'s variables into `file` (at `path`, for messages); writes and
    /// flushes the header, so a file that cannot be written fails here, before the run.
    pub fn new(host: &FmuHost, file: File, path: PathBuf) -> Result<Self, String> {
        let numeric = |v: &&crate::fmu_host::Var| !matches!(v.ty, VarType::String | VarType::Other);
        let inputs = SCHEDULE_INPUTS.iter().filter_map(|name| {
            host.var(name)
                .ok()
                .filter(|v| v.causality == Causality::Input && numeric(v))
        });
        let outputs = host
            .variables()
            .iter()
            .filter(|v| v.causality == Causality::Output && numeric(v));
        let skipped: Vec<&str> = host
            .variables()
            .iter()
            .filter(|v| v.causality == Causality::Output && !numeric(v))
            .map(|v| v.name.as_str())
            .collect();
        if !skipped.is_empty() {
            log::warn!(
                "--record: String, array and other non-numeric outputs are left out: {}",
                skipped.join(", ")
            );
        }
        let columns: Vec<_> = inputs.chain(outputs).collect();
        let values = Values::new(columns.iter().copied()).map_err(|e| e.to_string())?;
        let mut header = String::from("k,t");
        for v in &columns {
            header.push(',');
            let prefix = if v.causality == Causality::Input {
                "in."
            } else {
                ""
            };
            header.push_str(&csv_field(&format!("{prefix}{}", v.name)));
        }
        header.push_str(",status\n");
        let mut r = Self {
            path,
            out: BufWriter::with_capacity(BUFFER, file),
            values,
            failed: false,
        };
        let written = r
            .out
            .write_all(header.as_bytes())
            .and_then(|()| r.out.flush());
        written.map_err(|e| r.error(None, &e))?;
        Ok(r)
    }

    fn error(&self, k: Option<u64>, e: &std::io::Error) -> String {
        match k {
            Some(k) => format!("--record: writing k = {k} to {}: {e}", self.path.display()),
            None => format!("--record: cannot write {}: {e}", self.path.display()),
        }
    }

    /// Reads the outputs of the step that answered state `k` at `t_ns` (not after Fatal) and
    /// writes its row with `status`, the step's status (the worse of it and the reads'). A
    /// type whose read fails leaves its fields empty. Allocation-free; the error names the
    /// file and `k`.
    pub fn record(
        &mut self,
        host: &mut FmuHost,
        k: u64,
        t_ns: i64,
        status: FmuStatus,
    ) -> Result<(), String> {
        if self.failed {
            return Ok(());
        }
        let status = if status == FmuStatus::Fatal {
            self.values.invalidate();
            status
        } else {
            status.max(host.read(&mut self.values))
        };
        let written = self.write_row(k, t_ns, status);
        written.map_err(|e| {
            self.failed = true;
            self.error(Some(k), &e)
        })
    }

    fn write_row(&mut self, k: u64, t_ns: i64, status: FmuStatus) -> std::io::Result<()> {
        // ns → s by one correctly rounded division: printed, that is t_ns's own decimal (up
        // to 15 significant digits, i.e. t < 10⁶ s).
        write!(self.out, "{k},{}", t_ns as f64 / 1e9)?;
        for i in 0..self.values.len() {
            match self.values.get(i) {
                Some(Value::Float64(x)) => write_float(&mut self.out, x, x.abs())?,
                Some(Value::Float32(x)) => write_float(&mut self.out, x, x.abs().into())?,
                Some(Value::Int(x)) => write!(self.out, ",{x}")?,
                Some(Value::UInt(x)) => write!(self.out, ",{x}")?,
                Some(Value::Boolean(b)) => write!(self.out, ",{}", u8::from(b))?,
                None => self.out.write_all(b",")?,
            }
        }
        writeln!(self.out, ",{}", status_word(status))
    }

    /// Flushes the file (every exit path of a run ends here); the error names the file.
    /// After a write error during the run it does nothing (that error was reported).
    pub fn flush(&mut self) -> Result<(), String> {
        if self.failed {
            return Ok(());
        }
        let flushed = self.out.flush();
        flushed.map_err(|e| {
            self.failed = true;
            self.error(None, &e)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_words_are_the_four_of_the_readme() {
        assert_eq!(
            [
                FmuStatus::Ok,
                FmuStatus::Warning,
                FmuStatus::Discard,
                FmuStatus::Error,
                FmuStatus::Fatal
            ]
            .map(status_word),
            ["ok", "warning", "discard", "error", "error"]
        );
    }

    fn float(x: f64) -> String {
        let mut v = Vec::new();
        write_float(&mut v, x, x.abs()).expect("write to a Vec");
        String::from_utf8(v).expect("ASCII")
    }

    #[test]
    fn floats_are_shortest_round_trip_with_an_exponent_only_at_the_extremes() {
        assert_eq!(float(0.001), ",0.001");
        assert_eq!(float(20.0), ",20");
        assert_eq!(float(-0.0), ",-0");
        assert_eq!(float(0.1 + 0.2), ",0.30000000000000004");
        assert_eq!(float(2.281144785284388e-18), ",2.281144785284388e-18");
        assert_eq!(float(1e-5), ",0.00001");
        assert_eq!(float(9.999999999999999e-6), ",9.999999999999999e-6");
        assert_eq!(float(1e16), ",1e16");
        assert_eq!(float(f64::NAN), ",NaN");
        // Round trip, bit for bit, over a spread of magnitudes and signs.
        let mut x = 1.234_567_890_123_456_7e-300_f64;
        while x < 1e300 {
            for y in [x, -x, x * (1.0 + f64::EPSILON)] {
                let back: f64 = float(y)[1..].parse().expect("parses");
                assert_eq!(back.to_bits(), y.to_bits(), "{y:e} → {}", float(y));
            }
            x *= 7.389_056_098_930_65;
        }
        let mut v = Vec::new();
        write_float(&mut v, 1.5e-7_f32, 1.5e-7).expect("write");
        assert_eq!(v, b",1.5e-7");
    }

    #[test]
    fn header_names_are_quoted_only_when_they_must_be() {
        assert_eq!(csv_field("tau[1]"), "tau[1]");
        assert_eq!(csv_field("in.impact.force"), "in.impact.force");
        assert_eq!(csv_field("A[1,2]"), "\"A[1,2]\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }

    #[test]
    fn an_uncreatable_directory_is_named() {
        let file = std::env::temp_dir().join(format!("preimpact-record-{}", std::process::id()));
        std::fs::write(&file, "a file, not a directory").expect("write");
        let dir = file.join("sub");
        let e = create_files(&dir, ["r"]).expect_err("a file is in the way");
        let _ = std::fs::remove_file(&file);
        assert!(
            e.contains("cannot create directory") && e.contains(&dir.display().to_string()),
            "{e}"
        );
    }
}
