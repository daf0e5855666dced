//! The low level (eq. 5) and the [`Controller`] that ties the stack together: model terms, the
//! planner, the two-level HQP of tasks, integration of q̇* into q*, and the joint impedance law
//! with torque saturation and rate limiting.

mod controller;
mod impedance;
mod observer;
mod scenario;

pub use controller::{BetaRamp, Controller, ControllerState, Diagnostics, StepOutput, Targets};
pub use impedance::{
    DampingDiscretization, ImpedanceGains, ImplicitDampingWorkspace, TorqueLimiter,
};
pub use observer::{contact_force_estimate, MomentumObserver, ObserverSettings, ObserverState};
pub use scenario::{
    CartesianLimits, ClikErrorFrom, ClikSettings, GainPreset, PayloadSpec,
    PreconfigurationFormulation, PreconfigurationMeasure, PreconfigurationSettings, Scenario,
    ScheduledImpact, TorqueSettings,
};
