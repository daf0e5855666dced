//! The run file of `preimpact-bridge run` (README, "Run file"): serde structs with documented
//! defaults, unknown fields rejected, and a validation whose errors name the field.

use crate::protocol::{valid_robot_id, Pacing};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A run file that cannot be used, naming the field (`robots[0].impacts[1].t`).
#[derive(Debug, thiserror::Error)]
pub enum RunFileError {
    /// The file could not be read.
    #[error("cannot read run file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not JSON of the run file's shape (unknown fields included).
    #[error("run file {path}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// serde's message, with line and column.
        source: serde_json::Error,
    },
    /// A value out of its range.
    #[error("run file: {field}: {message}")]
    Invalid {
        /// The field's path.
        field: String,
        /// What is wrong.
        message: String,
    },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> RunFileError {
    RunFileError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// Timeouts (README, "Run file"); every field optional.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timeouts {
    /// Bound on the wait for the simulator's token and for each control reply, ns.
    pub connect_ns: u64,
    /// The simulator's bound on its wait for a command, ns (sent in `configure`).
    pub command_ns: u64,
    /// The bridge's bound on its wait for a state, ns.
    pub state_ns: u64,
    /// Consecutive missed commands after which the simulator goes to ERROR.
    pub max_misses: u32,
    /// Consecutive state timeouts after which the bridge declares the simulator lost.
    pub max_state_timeouts: u32,
}

impl Default for Timeouts {
    fn default() -> Self {
        Self {
            connect_ns: 20_000_000_000,
            command_ns: 200_000_000,
            state_ns: 1_000_000_000,
            max_misses: 10,
            max_state_timeouts: 5,
        }
    }
}

/// The simulator's safe hold.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafeHold {
    /// D per joint, N·m·s/rad (length = the FMU's joint count).
    pub damping: Vec<f64>,
}

impl Default for SafeHold {
    fn default() -> Self {
        Self {
            damping: vec![10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0],
        }
    }
}

fn default_normal() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

fn default_repetitions() -> i64 {
    1
}

/// One scheduled impact request.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Impact {
    /// Simulated time of the request, s.
    pub t: f64,
    /// `impact.position[1..3]`, m, world frame.
    pub position: [f64; 3],
    /// `impact.normal[1..3]` (default `[0, 0, 1]`).
    #[serde(default = "default_normal")]
    pub normal: [f64; 3],
    /// `impact.force`, N.
    pub force: f64,
    /// `impact.repetitions` (default 1).
    #[serde(default = "default_repetitions")]
    pub repetitions: i64,
}

/// One scheduled change of the `preconfigure` input.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preconfigure {
    /// Simulated time, s.
    pub t: f64,
    /// The new value.
    pub on: bool,
}

fn empty_object() -> serde_json::Value {
    serde_json::Value::Object(serde_json::Map::new())
}

/// One robot of the run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Robot id: the `<robot>` chunk of the key expressions.
    pub id: String,
    /// FMU parameters by name, set before initialization.
    #[serde(default)]
    pub parameters: serde_json::Map<String, serde_json::Value>,
    /// Passed to the simulator in `configure`.
    #[serde(default = "empty_object")]
    pub scene: serde_json::Value,
    /// Scheduled impacts.
    #[serde(default)]
    pub impacts: Vec<Impact>,
    /// Scheduled `preconfigure` changes.
    #[serde(default)]
    pub preconfigure: Vec<Preconfigure>,
}

/// The run file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunFile {
    /// The FMU, relative to the run file's directory (optional if `--fmu` is given).
    #[serde(default)]
    pub fmu: Option<PathBuf>,
    /// The step, ns.
    pub step_ns: u64,
    /// Length of the run, s (exactly one of this and `steps`).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Exchanges of the run (exactly one of this and `duration_s`).
    #[serde(default)]
    pub steps: Option<u64>,
    /// Pacing (default `afap`).
    #[serde(default)]
    pub pacing: Pacing,
    /// Timeouts.
    #[serde(default)]
    pub timeouts: Timeouts,
    /// Safe hold.
    #[serde(default)]
    pub safe_hold: SafeHold,
    /// The robots, one simulator each.
    pub robots: Vec<Robot>,
}

/// A validated run: paths resolved, the step count fixed.
#[derive(Debug, Clone)]
pub struct Run {
    /// The FMU to load (absolute or relative to the current directory).
    pub fmu: PathBuf,
    /// The step, ns.
    pub step_ns: u64,
    /// Exchanges of the run.
    pub steps: u64,
    /// Pacing.
    pub pacing: Pacing,
    /// Timeouts.
    pub timeouts: Timeouts,
    /// Safe hold.
    pub safe_hold: SafeHold,
    /// The robots.
    pub robots: Vec<Robot>,
}

fn check_time(field: String, t: f64) -> Result<(), RunFileError> {
    if t.is_finite() && t >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a finite time >= 0 s, got {t}"),
        ))
    }
}

impl RunFile {
    /// Reads and validates `path`; `fmu_override` (`--fmu`) replaces the `fmu` field.
    pub fn load(path: &Path, fmu_override: Option<&Path>) -> Result<Run, RunFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| RunFileError::Read {
            path: path.to_owned(),
            source,
        })?;
        let file: RunFile = serde_json::from_str(&text).map_err(|source| RunFileError::Parse {
            path: path.to_owned(),
            source,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        file.validate(dir, fmu_override)
    }

    /// Validates the run file; `dir` is its directory (relative `fmu` paths resolve against it).
    pub fn validate(self, dir: &Path, fmu_override: Option<&Path>) -> Result<Run, RunFileError> {
        let fmu = match (fmu_override, &self.fmu) {
            (Some(p), _) => p.to_owned(),
            (None, Some(p)) if p.is_absolute() => p.clone(),
            (None, Some(p)) => dir.join(p),
            (None, None) => return Err(invalid("fmu", "missing (and no --fmu given)")),
        };
        if self.step_ns == 0 {
            return Err(invalid("step_ns", "must be > 0"));
        }
        let steps = match (self.duration_s, self.steps) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "duration_s",
                    "give exactly one of duration_s and steps",
                ))
            }
            (None, None) => {
                return Err(invalid("steps", "give exactly one of duration_s and steps"))
            }
            (None, Some(0)) => return Err(invalid("steps", "must be >= 1")),
            (None, Some(n)) => n,
            (Some(d), None) => {
                if !(d.is_finite() && d > 0.0) {
                    return Err(invalid("duration_s", format!("must be > 0, got {d}")));
                }
                let n = (d * 1e9 / self.step_ns as f64).round();
                if n < 1.0 || n > u64::MAX as f64 / 2.0 {
                    return Err(invalid(
                        "duration_s",
                        format!("{d} s at step_ns {} gives {n} steps", self.step_ns),
                    ));
                }
                n as u64
            }
        };
        let t = &self.timeouts;
        for (name, v) in [
            ("connect_ns", t.connect_ns),
            ("command_ns", t.command_ns),
            ("state_ns", t.state_ns),
            ("max_misses", u64::from(t.max_misses)),
            ("max_state_timeouts", u64::from(t.max_state_timeouts)),
        ] {
            if v == 0 {
                return Err(invalid(format!("timeouts.{name}"), "must be > 0"));
            }
        }
        for (i, d) in self.safe_hold.damping.iter().enumerate() {
            if !(d.is_finite() && *d >= 0.0) {
                return Err(invalid(
                    format!("safe_hold.damping[{i}]"),
                    format!("must be finite and >= 0, got {d}"),
                ));
            }
        }
        if self.robots.is_empty() {
            return Err(invalid("robots", "at least one robot is needed"));
        }
        for (r, robot) in self.robots.iter().enumerate() {
            let at = |f: &str| format!("robots[{r}].{f}");
            if !valid_robot_id(&robot.id) {
                return Err(invalid(
                    at("id"),
                    format!("{:?} is not a single key chunk [A-Za-z0-9_-]+", robot.id),
                ));
            }
            if self.robots[..r].iter().any(|o| o.id == robot.id) {
                return Err(invalid(at("id"), format!("{:?} appears twice", robot.id)));
            }
            if !robot.scene.is_object() {
                return Err(invalid(at("scene"), "must be an object"));
            }
            for (i, imp) in robot.impacts.iter().enumerate() {
                let at = |f: &str| format!("robots[{r}].impacts[{i}].{f}");
                check_time(at("t"), imp.t)?;
                if imp.position.iter().any(|x| !x.is_finite()) {
                    return Err(invalid(at("position"), "must be finite"));
                }
                let norm = imp.normal.iter().map(|x| x * x).sum::<f64>().sqrt();
                if !(norm.is_finite() && norm > 0.0) {
                    return Err(invalid(at("normal"), "must be finite and non-zero"));
                }
                if !(imp.force.is_finite() && imp.force >= 0.0) {
                    return Err(invalid(
                        at("force"),
                        format!("must be >= 0 N, got {}", imp.force),
                    ));
                }
                if imp.repetitions < 1 || imp.repetitions > i64::from(i32::MAX) {
                    return Err(invalid(
                        at("repetitions"),
                        format!("must be >= 1, got {}", imp.repetitions),
                    ));
                }
            }
            for (i, p) in robot.preconfigure.iter().enumerate() {
                check_time(format!("robots[{r}].preconfigure[{i}].t"), p.t)?;
            }
        }
        Ok(Run {
            fmu,
            step_ns: self.step_ns,
            steps,
            pacing: self.pacing,
            timeouts: self.timeouts,
            safe_hold: self.safe_hold,
            robots: self.robots,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<Run, RunFileError> {
        let file: RunFile = serde_json::from_str(json).map_err(|source| RunFileError::Parse {
            path: "run.json".into(),
            source,
        })?;
        file.validate(Path::new("/runs"), None)
    }

    fn field_of(json: &str) -> String {
        match parse(json) {
            Err(RunFileError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        }
    }

    const README_EXAMPLE: &str = r#"{
      "fmu": "../target/fmu/PreImpact.fmu",
      "step_ns": 1000000,
      "duration_s": 5.0,
      "pacing": "afap",
      "timeouts": {"connect_ns": 20000000000, "command_ns": 200000000, "state_ns": 1000000000,
                   "max_misses": 10, "max_state_timeouts": 5},
      "safe_hold": {"damping": [10, 10, 10, 10, 3, 3, 3]},
      "robots": [
        {"id": "panda0",
         "parameters": {"gains": 1, "payload.mass": 0.75},
         "scene": {},
         "impacts": [{"t": 1.0, "position": [0.5, 0.0, 0.1], "normal": [0, 0, 1], "force": 20.0, "repetitions": 1}],
         "preconfigure": [{"t": 40.0, "on": true}]}
      ]
    }"#;

    #[test]
    fn the_readme_example_is_valid() {
        let run = parse(README_EXAMPLE).expect("valid");
        assert_eq!(run.steps, 5000);
        assert_eq!(run.fmu, Path::new("/runs/../target/fmu/PreImpact.fmu"));
        assert_eq!(run.robots[0].impacts[0].force, 20.0);
        assert_eq!(run.robots[0].parameters["gains"], 1);
    }

    #[test]
    fn defaults_apply() {
        let run =
            parse(r#"{"fmu": "/a.fmu", "step_ns": 1000, "steps": 3, "robots": [{"id": "r"}]}"#)
                .expect("valid");
        assert_eq!(run.fmu, Path::new("/a.fmu"));
        assert_eq!(run.pacing, Pacing::Afap);
        assert_eq!(run.timeouts, Timeouts::default());
        assert_eq!(run.safe_hold, SafeHold::default());
        assert!(run.robots[0].scene.is_object());
        let run = parse(
            r#"{"fmu": "a.fmu", "step_ns": 1000, "steps": 3, "timeouts": {"state_ns": 5},
                "robots": [{"id": "r", "impacts": [{"t": 0, "position": [0,0,0], "force": 1}]}]}"#,
        )
        .expect("valid");
        assert_eq!(run.timeouts.state_ns, 5);
        assert_eq!(run.timeouts.connect_ns, Timeouts::default().connect_ns);
        assert_eq!(run.robots[0].impacts[0].normal, [0.0, 0.0, 1.0]);
        assert_eq!(run.robots[0].impacts[0].repetitions, 1);
    }

    #[test]
    fn fmu_override_and_missing_fmu() {
        let file: RunFile =
            serde_json::from_str(r#"{"step_ns": 1, "steps": 1, "robots": [{"id": "r"}]}"#)
                .expect("json");
        assert_eq!(
            file.clone()
                .validate(Path::new("/x"), Some(Path::new("b.fmu")))
                .expect("valid")
                .fmu,
            Path::new("b.fmu")
        );
        assert!(matches!(
            file.validate(Path::new("/x"), None),
            Err(RunFileError::Invalid { field, .. }) if field == "fmu"
        ));
    }

    #[test]
    fn unknown_fields_are_errors() {
        for json in [
            r#"{"fmu": "a", "step_ns": 1, "steps": 1, "robots": [], "extra": 1}"#,
            r#"{"fmu": "a", "step_ns": 1, "steps": 1, "robots": [{"id": "r", "colour": 1}]}"#,
            r#"{"fmu": "a", "step_ns": 1, "steps": 1, "timeouts": {"connect": 1}, "robots": []}"#,
            r#"{"fmu": "a", "step_ns": 1, "steps": 1, "robots": [{"id": "r", "impacts": [{"t": 0, "position": [0,0,0], "force": 1, "x": 0}]}]}"#,
        ] {
            let e = parse(json).expect_err(json);
            assert!(matches!(e, RunFileError::Parse { .. }), "{json}: {e}");
            assert!(e.to_string().contains("unknown field"), "{e}");
        }
    }

    #[test]
    fn invalid_values_name_their_field() {
        let base = |patch: &str| {
            format!(r#"{{"fmu": "a.fmu", "step_ns": 1000000, {patch}, "robots": [{{"id": "r"}}]}}"#)
        };
        assert_eq!(field_of(&base(r#""steps": 0"#)), "steps");
        assert_eq!(
            field_of(&base(r#""steps": 3, "duration_s": 1.0"#)),
            "duration_s"
        );
        assert_eq!(field_of(&base(r#""duration_s": -1.0"#)), "duration_s");
        assert_eq!(field_of(&base(r#""duration_s": 1e-9"#)), "duration_s");
        assert_eq!(
            field_of(&base(r#""steps": 1, "timeouts": {"state_ns": 0}"#)),
            "timeouts.state_ns"
        );
        assert_eq!(
            field_of(&base(r#""steps": 1, "safe_hold": {"damping": [1, -1]}"#)),
            "safe_hold.damping[1]"
        );
        assert_eq!(
            field_of(r#"{"fmu": "a", "step_ns": 0, "steps": 1, "robots": [{"id": "r"}]}"#),
            "step_ns"
        );
        assert_eq!(
            field_of(r#"{"fmu": "a", "step_ns": 1, "robots": [{"id": "r"}]}"#),
            "steps"
        );
        assert_eq!(
            field_of(r#"{"fmu": "a", "step_ns": 1, "steps": 1, "robots": []}"#),
            "robots"
        );
        let robot = |r: &str| {
            field_of(&format!(
                r#"{{"fmu": "a", "step_ns": 1, "steps": 1, "robots": [{{"id": "ok"}}, {r}]}}"#
            ))
        };
        assert_eq!(robot(r#"{"id": "a/b"}"#), "robots[1].id");
        assert_eq!(robot(r#"{"id": "ok"}"#), "robots[1].id");
        assert_eq!(robot(r#"{"id": "b", "scene": 3}"#), "robots[1].scene");
        let imp = |i: &str| robot(&format!(r#"{{"id": "b", "impacts": [{i}]}}"#));
        assert_eq!(
            imp(r#"{"t": -1, "position": [0,0,0], "force": 1}"#),
            "robots[1].impacts[0].t"
        );
        assert_eq!(
            imp(r#"{"t": 1, "position": [0,0,0], "force": -1}"#),
            "robots[1].impacts[0].force"
        );
        assert_eq!(
            imp(r#"{"t": 1, "position": [0,0,0], "normal": [0,0,0], "force": 1}"#),
            "robots[1].impacts[0].normal"
        );
        assert_eq!(
            imp(r#"{"t": 1, "position": [0,0,0], "force": 1, "repetitions": 0}"#),
            "robots[1].impacts[0].repetitions"
        );
        assert_eq!(
            robot(r#"{"id": "b", "preconfigure": [{"t": -2, "on": true}]}"#),
            "robots[1].preconfigure[0].t"
        );
    }

    #[test]
    fn missing_file_and_bad_json_are_errors() {
        let e = RunFile::load(Path::new("/nonexistent/run.json"), None).expect_err("missing");
        assert!(matches!(e, RunFileError::Read { .. }));
        assert!(matches!(
            parse("{not json"),
            Err(RunFileError::Parse { .. })
        ));
    }
}
