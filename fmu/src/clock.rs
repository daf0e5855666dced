//! An instance's time, kept in one place: the experiment's start and stop time and the
//! communication clock (FMI 2.0 §4.2.1 `fmi2SetupExperiment` / `fmi2DoStep`; FMI 3.0 §4.2.1
//! `fmi3EnterInitializationMode` / `fmi3DoStep`). The [`crate::model::ModelInstance`] owns the
//! one [`Experiment`]; the lifecycle in [`crate::instance`] asks it and never keeps a copy.

use serde::{Deserialize, Serialize};

/// Whether two communication points are the same, relative to their size (1e-9, at least 1e-9 s).
pub fn is_close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * 1f64.max(a.abs()).max(b.abs())
}

/// The communication time: `base + n·h`, exact for constant steps (no accumulated round-off).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clock {
    /// Time at the last change of step size.
    pub base: f64,
    /// The current step size.
    pub h: f64,
    /// Steps of size `h` since `base`.
    pub n: u64,
}

impl Clock {
    /// A clock standing at `t`.
    pub fn start(t: f64) -> Clock {
        Clock {
            base: t,
            h: 0.0,
            n: 0,
        }
    }

    /// The current communication point.
    pub fn time(&self) -> f64 {
        self.base + self.n as f64 * self.h
    }

    /// One step of `h` taken.
    pub fn advance(&mut self, h: f64) {
        if h != self.h {
            *self = Clock {
                base: self.time(),
                h,
                n: 0,
            };
        }
        self.n = self.n.saturating_add(1);
    }

    /// A restored clock must give finite times: finite base, finite h ≥ 0, and n within the
    /// integers an f64 holds exactly.
    fn is_valid(&self) -> bool {
        self.base.is_finite()
            && self.h.is_finite()
            && self.h >= 0.0
            && self.n < 1 << 53
            && self.time().is_finite()
    }
}

/// The experiment: its start time (control tick 0 and the clock's origin), its optional stop
/// time and the communication clock.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// `startTime`.
    pub start: f64,
    /// `stopTime`, if the importer defined one.
    pub stop: Option<f64>,
    /// The communication clock.
    pub clock: Clock,
}

impl Default for Experiment {
    fn default() -> Experiment {
        Experiment {
            start: 0.0,
            stop: None,
            clock: Clock::start(0.0),
        }
    }
}

impl Experiment {
    /// `startTime` and the optional `stopTime`; the clock stands at the start.
    pub fn new(start: f64, stop: Option<f64>) -> Result<Experiment, String> {
        if !start.is_finite() {
            return Err(format!("startTime must be finite, received {start}"));
        }
        if let Some(s) = stop {
            if s.is_nan() || s < start {
                return Err(format!(
                    "stopTime must be >= startTime = {start}, received {s}"
                ));
            }
        }
        Ok(Experiment {
            start,
            stop,
            clock: Clock::start(start),
        })
    }

    /// The current communication point.
    pub fn time(&self) -> f64 {
        self.clock.time()
    }

    /// Whether a step of `h` from `t` may be taken: `h` finite and > 0, `t` the current
    /// communication point, `t + h` not past the stop time. The message says what was
    /// expected and what was received.
    pub fn check_step(&self, t: f64, h: f64) -> Result<(), String> {
        if !(h > 0.0 && h.is_finite()) {
            return Err(format!(
                "communicationStepSize must be finite and > 0, received {h}"
            ));
        }
        let expected = self.time();
        if !is_close(t, expected) {
            return Err(format!(
                "currentCommunicationPoint: expected {expected}, received {t}"
            ));
        }
        if let Some(stop) = self.stop {
            if expected + h > stop && !is_close(expected + h, stop) {
                return Err(format!("step to {} passes stopTime = {stop}", expected + h));
            }
        }
        Ok(())
    }

    /// A restored experiment (from untrusted bytes) must be one [`Experiment::new`] could
    /// have made and stepped: finite start, stop none or ≥ start, a valid clock not before the
    /// start.
    pub fn validate(&self) -> Result<(), String> {
        Experiment::new(self.start, self.stop)?;
        if !(self.clock.is_valid() && self.time() >= self.start) {
            return Err(format!(
                "the communication clock ({:?}) must give a finite time >= startTime = {}",
                self.clock, self.start
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_is_start_plus_n_steps() {
        let mut c = Clock::start(0.1);
        for _ in 0..1000 {
            c.advance(0.001);
        }
        assert_eq!(c.time(), 0.1 + 1000.0 * 0.001);
        c.advance(0.002);
        assert!(is_close(c.time(), 1.102));
        assert!(!is_close(1.0, 1.0 + 1e-6));
        assert!(is_close(1e6, 1e6 + 1e-4));
    }

    #[test]
    fn steps_are_checked_against_the_clock_and_the_stop_time() {
        let mut e = Experiment::new(0.0, Some(0.002)).unwrap();
        let err = e.check_step(0.5, 0.001).unwrap_err();
        assert!(err.contains("expected 0, received 0.5"), "{err}");
        for h in [0.0, -0.001, f64::NAN, f64::INFINITY] {
            let err = e.check_step(0.0, h).unwrap_err();
            assert!(err.contains("communicationStepSize"), "{h}: {err}");
        }
        for _ in 0..2 {
            e.check_step(e.time(), 0.001).unwrap();
            e.clock.advance(0.001);
        }
        let err = e.check_step(0.002, 0.001).unwrap_err();
        assert!(err.contains("stopTime"), "{err}");
        assert!(Experiment::new(1.0, Some(0.5)).is_err());
        assert!(Experiment::new(f64::NAN, None).is_err());
        assert!(Experiment::new(0.0, Some(f64::NAN)).is_err());
    }

    #[test]
    fn restored_experiments_are_validated() {
        let good = Experiment::new(1.0, Some(2.0)).unwrap();
        assert_eq!(good.validate(), Ok(()));
        let clock = |base, h, n| Experiment {
            clock: Clock { base, h, n },
            ..good
        };
        let mut cases = vec![clock(0.5, 0.0, 0), clock(1.0, -1.0, 1)];
        cases.extend([clock(1.0, 1e-3, 1 << 53), clock(1.0, f64::MAX, 3)]);
        cases.push(Experiment {
            start: f64::NAN,
            ..good
        });
        cases.push(Experiment {
            stop: Some(0.5),
            ..good
        });
        for e in cases {
            assert!(e.validate().is_err(), "{e:?}");
        }
    }
}
