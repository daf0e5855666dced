//! The two responders behind [`crate::robot::Stepper`]: the FMU with the robot's parameters and
//! schedule (`run`), and zero torques without an FMU (`echo`, the ping-pong baseline).

use crate::fmu_host::{Causality, FmuError, FmuHost, FmuStatus, Var, VarType};
use crate::protocol::State;
use crate::record::Recorder;
use crate::robot::{Answer, Stepper};
use crate::runfile::Robot;
use crate::schedule::{Action, Schedule};

/// The impact inputs (README, "Run file": `impacts`).
struct ImpactVars {
    position: [Var; 3],
    normal: [Var; 3],
    force: Var,
    repetitions: Var,
    request: Var,
}

/// The FMU answering states: inputs q, dq and the schedule; one `doStep` per accepted state.
pub struct FmuStepper {
    host: FmuHost,
    schedule: Schedule,
    impact: Option<ImpactVars>,
    preconfigure: Option<Var>,
    /// The value `impact.request` has now (read after initialization).
    request: i64,
    /// `run --record`.
    recorder: Option<Recorder>,
    /// Set once the host was terminated.
    finished: bool,
}

fn real_input(host: &FmuHost, name: &str) -> Result<Var, FmuError> {
    host.var_of(name, Causality::Input, VarType::Float64)
}

impl FmuStepper {
    /// Wraps `host` for `robot`: sets its parameters (before initialization) and looks up the
    /// inputs its schedule needs; `damping` must have one value per joint.
    pub fn new(mut host: FmuHost, robot: &Robot, damping: &[f64]) -> Result<Self, String> {
        let n = host.joints();
        if damping.len() != n {
            return Err(format!(
                "safe_hold.damping has {} values, the FMU has {n} joints",
                damping.len()
            ));
        }
        for (name, value) in &robot.parameters {
            host.set_parameter(name, value)
                .map_err(|e| format!("robot {}: parameters.{name}: {e}", robot.id))?;
        }
        let schedule = Schedule::new(robot);
        let at = |e: FmuError| format!("robot {}: {e}", robot.id);
        let impact = if schedule.has_impacts() {
            let r = |i: usize, base: &str| real_input(&host, &format!("{base}[{i}]"));
            Some(ImpactVars {
                position: [
                    r(1, "impact.position").map_err(at)?,
                    r(2, "impact.position").map_err(at)?,
                    r(3, "impact.position").map_err(at)?,
                ],
                normal: [
                    r(1, "impact.normal").map_err(at)?,
                    r(2, "impact.normal").map_err(at)?,
                    r(3, "impact.normal").map_err(at)?,
                ],
                force: real_input(&host, "impact.force").map_err(at)?,
                repetitions: host.integer_input("impact.repetitions").map_err(at)?,
                request: host.integer_input("impact.request").map_err(at)?,
            })
        } else {
            None
        };
        let preconfigure = if schedule.has_preconfigure() {
            Some(
                host.var_of("preconfigure", Causality::Input, VarType::Boolean)
                    .map_err(at)?,
            )
        } else {
            None
        };
        Ok(Self {
            host,
            schedule,
            impact,
            preconfigure,
            request: 0,
            recorder: None,
            finished: false,
        })
    }

    /// Records every step into `file` (README, "Recording"; `path` names it in messages):
    /// writes the header now, so a file that cannot be written fails before the run.
    pub fn record_to(
        &mut self,
        file: std::fs::File,
        path: std::path::PathBuf,
    ) -> Result<(), String> {
        self.recorder = Some(Recorder::new(&self.host, file, path)?);
        Ok(())
    }

    /// Applies the actions due at `t_ns`; the worst status of their calls.
    fn apply_due(&mut self, t_ns: i64) -> FmuStatus {
        let mut worst = FmuStatus::Ok;
        let due = self.schedule.due(t_ns).to_vec();
        for item in due {
            match item.action {
                Action::Preconfigure(on) => {
                    if let Some(v) = &self.preconfigure {
                        worst = worst.max(self.host.set_boolean(v, on));
                    }
                }
                Action::Impact {
                    position,
                    normal,
                    force,
                    repetitions,
                } => {
                    let Some(vars) = &self.impact else { continue };
                    for (v, x) in vars.position.iter().zip(position) {
                        worst = worst.max(self.host.set_real(v, x));
                    }
                    for (v, x) in vars.normal.iter().zip(normal) {
                        worst = worst.max(self.host.set_real(v, x));
                    }
                    worst = worst.max(self.host.set_real(&vars.force, force));
                    let s = self
                        .host
                        .set_integer(&vars.repetitions, repetitions.into())
                        .unwrap_or(FmuStatus::Error);
                    worst = worst.max(s);
                    self.request += 1;
                    let s = self
                        .host
                        .set_integer(&vars.request, self.request)
                        .unwrap_or(FmuStatus::Error);
                    worst = worst.max(s);
                }
            }
        }
        worst
    }
}

impl Stepper for FmuStepper {
    fn joints(&self) -> usize {
        self.host.joints()
    }

    fn initialize(&mut self, t_ns: i64, q: &[f64], dq: &[f64]) -> Result<(), String> {
        self.host
            .initialize(t_ns as f64 * 1e-9, q, dq)
            .map_err(|e| e.to_string())?;
        if let Some(v) = self.impact.as_ref().map(|i| i.request.clone()) {
            self.request = self.host.get_integer(&v).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn step(&mut self, state: &State, t_prev_ns: i64, tau: &mut [f64]) -> Answer {
        let mut status = self.host.set_inputs(&state.q, &state.dq);
        status = status.max(self.apply_due(state.t_ns));
        let mut stepped = false;
        if !status.is_error() && state.t_ns > t_prev_ns {
            let t = t_prev_ns as f64 * 1e-9;
            let h = (state.t_ns - t_prev_ns) as f64 * 1e-9;
            status = status.max(self.host.do_step(t, h));
            stepped = true;
        }
        // On Error the FMU has moved τ to its hold torque (PROTOCOL.md, bridge 3); after
        // Fatal nothing may be called.
        let read = if status == FmuStatus::Fatal {
            FmuStatus::Fatal
        } else {
            self.host.get_tau(tau)
        };
        let publish = read <= FmuStatus::Warning && tau.iter().all(|x| x.is_finite());
        if !status.is_error() {
            status = status.max(read);
        }
        Answer {
            status,
            stepped,
            publish,
        }
    }

    fn records(&self) -> bool {
        self.recorder.is_some()
    }

    fn record(&mut self, state: &State, status: FmuStatus) -> Result<(), String> {
        match &mut self.recorder {
            Some(r) => r.record(&mut self.host, state.k, state.t_ns, status),
            None => Ok(()),
        }
    }

    fn finish(&mut self) -> Result<(), String> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        let flushed = self.recorder.as_mut().map_or(Ok(()), Recorder::flush);
        let s = self.host.terminate();
        if s > FmuStatus::Warning {
            log::warn!("fmiTerminate returned {s:?}");
        }
        flushed
    }
}

/// Zero torques without an FMU: `echo`'s responder (same message sizes, same zenoh path).
pub struct ZeroStepper {
    /// Joint count.
    pub joints: usize,
}

impl Stepper for ZeroStepper {
    fn joints(&self) -> usize {
        self.joints
    }

    fn initialize(&mut self, _t_ns: i64, _q: &[f64], _dq: &[f64]) -> Result<(), String> {
        Ok(())
    }

    fn step(&mut self, _state: &State, _t_prev_ns: i64, tau: &mut [f64]) -> Answer {
        tau.fill(0.0);
        Answer {
            status: FmuStatus::Ok,
            stepped: false,
            publish: true,
        }
    }

    fn finish(&mut self) -> Result<(), String> {
        Ok(())
    }
}
