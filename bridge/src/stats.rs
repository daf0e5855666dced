//! The bridge's statistics (README, "Statistics"): preallocated duration samples summarised as
//! p50 / p99 / max, and the per-robot counters and report.

use serde::Serialize;

/// At most this many duration samples are kept per series (≈ 80 MB for all of one robot's
/// series); later ones are counted in the maximum only.
pub const MAX_SAMPLES: usize = 10_000_000;

/// A series of durations in ns, preallocated for the run's length.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    ns: Vec<u64>,
    max: u64,
}

/// p50 / p99 / max of a series, µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Samples {
    /// Room for `n` samples without reallocation (capped at [`MAX_SAMPLES`]).
    pub fn with_capacity(n: usize) -> Self {
        Self {
            ns: Vec::with_capacity(n.min(MAX_SAMPLES)),
            max: 0,
        }
    }

    /// Adds one duration.
    pub fn push(&mut self, ns: u64) {
        self.max = self.max.max(ns);
        if self.ns.len() < MAX_SAMPLES {
            self.ns.push(ns);
        }
    }

    /// Number of kept samples.
    pub fn len(&self) -> usize {
        self.ns.len()
    }

    /// Whether no sample was added.
    pub fn is_empty(&self) -> bool {
        self.ns.is_empty()
    }

    /// Nearest-rank percentiles in µs (all 0 for an empty series).
    pub fn percentiles(&self) -> Percentiles {
        if self.ns.is_empty() {
            return Percentiles::default();
        }
        let mut v = self.ns.clone();
        v.sort_unstable();
        let rank = |p: f64| {
            let r = (p / 100.0 * v.len() as f64).ceil() as usize;
            v[r.clamp(1, v.len()) - 1]
        };
        let us = |ns: u64| ns as f64 / 1000.0;
        Percentiles {
            p50: us(rank(50.0)),
            p99: us(rank(99.0)),
            max: us(self.max),
        }
    }
}

/// A robot's result (README, "Statistics").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Every step ran and the simulator stopped.
    Completed,
    /// NACK, FMU Error/Fatal, protocol violation.
    Failed,
    /// The simulator's token vanished or it stopped sending states.
    Lost,
    /// Ctrl-C / SIGTERM.
    Interrupted,
}

impl Outcome {
    /// The process exit status of this outcome (README, "The bridge").
    pub fn exit_code(self) -> u8 {
        match self {
            Self::Completed => 0,
            Self::Failed => 2,
            Self::Lost => 3,
            Self::Interrupted => 130,
        }
    }

    /// The outcome of several robots: interrupted, then failed, then lost, else completed.
    pub fn combine(all: impl IntoIterator<Item = Outcome>) -> Outcome {
        let rank = |o: Outcome| match o {
            Self::Interrupted => 3,
            Self::Failed => 2,
            Self::Lost => 1,
            Self::Completed => 0,
        };
        all.into_iter()
            .max_by_key(|o| rank(*o))
            .unwrap_or(Self::Completed)
    }
}

/// Counts of FMU statuses, one per command sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Statuses {
    /// OK.
    pub ok: u64,
    /// Warning.
    pub warning: u64,
    /// Discard.
    pub discard: u64,
    /// Error or Fatal.
    pub error: u64,
}

/// Messages the bridge discarded (PROTOCOL.md, "Exactly one command per state").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Discarded {
    /// `k` below the last accepted one (or a state outside RUNNING), or `t_ns` not increasing.
    pub stale: u64,
    /// `k` equal to the last accepted one.
    pub duplicate: u64,
    /// Wrong length, magic, version, kind, non-finite numbers, `k` ≥ steps; unparsable events.
    pub malformed: u64,
    /// Wrong schema hash.
    pub schema: u64,
    /// A reply whose `seq` is not the outstanding one (or none is outstanding).
    pub unexpected_reply: u64,
}

/// One robot's statistics, as printed in the final JSON.
#[derive(Debug, Clone, Serialize)]
pub struct RobotReport {
    /// Robot id.
    pub id: String,
    /// Its result.
    pub result: Outcome,
    /// Why, if not completed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Accepted states (= commands published).
    pub steps: u64,
    /// `doStep` calls (the first state only sets inputs).
    pub fmu_steps: u64,
    /// The FMU status of each command.
    pub statuses: Statuses,
    /// State received → command published, µs.
    pub service_us: Percentiles,
    /// Command published → next state received, µs.
    pub cycle_us: Percentiles,
    /// Writing one `--record` row (after the command is published), µs; only with `--record`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record_us: Option<Percentiles>,
    /// Discarded messages.
    pub discarded: Discarded,
    /// States skipped over (a `k` beyond the next expected one), counted per missing state.
    pub gaps: u64,
    /// State waits that timed out.
    pub state_timeouts: u64,
    /// The simulator's statistics from its stop ACK or `stopped` event (null if none came).
    pub sim: serde_json::Value,
}

impl RobotReport {
    /// An empty report of robot `id` with `result`.
    pub fn new(id: &str, result: Outcome) -> Self {
        Self {
            id: id.to_owned(),
            result,
            reason: None,
            steps: 0,
            fmu_steps: 0,
            statuses: Statuses::default(),
            service_us: Percentiles::default(),
            cycle_us: Percentiles::default(),
            record_us: None,
            discarded: Discarded::default(),
            gaps: 0,
            state_timeouts: 0,
            sim: serde_json::Value::Null,
        }
    }
}

/// The whole run's statistics: the JSON on stdout.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// [`Outcome::combine`] of the robots'.
    pub result: Outcome,
    /// Per robot.
    pub robots: Vec<RobotReport>,
}

impl RunReport {
    /// The report of `robots`.
    pub fn new(robots: Vec<RobotReport>) -> Self {
        Self {
            result: Outcome::combine(robots.iter().map(|r| r.result)),
            robots,
        }
    }

    /// The human-readable table for stderr.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<12} {:<11} {:>8} {:>8} {:>6} {:>6} {:>6} {:>21} {:>21} {:>6} {:>5} {:>5} {:>5} {:>5}",
            "robot", "result", "steps", "fmu", "warn", "disc", "err", "service us p50/p99/max",
            "cycle us p50/p99/max", "stale", "dup", "malf", "schem", "gaps"
        );
        for r in &self.robots {
            let p = |p: &Percentiles| format!("{:.0}/{:.0}/{:.0}", p.p50, p.p99, p.max);
            let _ = writeln!(
                s,
                "{:<12} {:<11} {:>8} {:>8} {:>6} {:>6} {:>6} {:>21} {:>21} {:>6} {:>5} {:>5} {:>5} {:>5}",
                r.id,
                serde_json::to_value(r.result)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned))
                    .unwrap_or_default(),
                r.steps,
                r.fmu_steps,
                r.statuses.warning,
                r.statuses.discard,
                r.statuses.error,
                p(&r.service_us),
                p(&r.cycle_us),
                r.discarded.stale,
                r.discarded.duplicate,
                r.discarded.malformed,
                r.discarded.schema,
                r.gaps
            );
            if let Some(reason) = &r.reason {
                let _ = writeln!(s, "  {}: {reason}", r.id);
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let mut s = Samples::with_capacity(100);
        for i in (1..=100).rev() {
            s.push(i * 1000);
        }
        let p = s.percentiles();
        assert_eq!(p.p50, 50.0);
        assert_eq!(p.p99, 99.0);
        assert_eq!(p.max, 100.0);
        assert_eq!(s.len(), 100);
    }

    #[test]
    fn one_sample_and_none() {
        let mut s = Samples::with_capacity(0);
        assert_eq!(s.percentiles(), Percentiles::default());
        assert!(s.is_empty());
        s.push(1500);
        let p = s.percentiles();
        assert_eq!((p.p50, p.p99, p.max), (1.5, 1.5, 1.5));
    }

    #[test]
    fn capacity_is_preallocated() {
        let s = Samples::with_capacity(5000);
        assert!(s.ns.capacity() >= 5000);
    }

    #[test]
    fn outcomes_combine_and_map_to_exit_codes() {
        use Outcome::*;
        assert_eq!(Outcome::combine([]), Completed);
        assert_eq!(Outcome::combine([Completed, Lost]), Lost);
        assert_eq!(Outcome::combine([Lost, Failed, Completed]), Failed);
        assert_eq!(Outcome::combine([Failed, Interrupted]), Interrupted);
        assert_eq!(
            [Completed, Failed, Lost, Interrupted].map(Outcome::exit_code),
            [0, 2, 3, 130]
        );
    }

    #[test]
    fn report_serializes_with_the_documented_fields() {
        let r = RunReport::new(vec![RobotReport::new("panda0", Outcome::Completed)]);
        let v = serde_json::to_value(&r).expect("json");
        assert_eq!(v["result"], "completed");
        let robot = &v["robots"][0];
        for key in [
            "id",
            "result",
            "steps",
            "fmu_steps",
            "statuses",
            "service_us",
            "cycle_us",
            "discarded",
            "gaps",
            "state_timeouts",
            "sim",
        ] {
            assert!(robot.get(key).is_some(), "missing {key}");
        }
        assert_eq!(robot["discarded"]["unexpected_reply"], 0);
        assert_eq!(robot["service_us"]["p99"], 0.0);
        assert!(r.table().contains("panda0"));
    }
}
