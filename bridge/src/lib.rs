//! `preimpact-bridge`: an FMU master that runs PreImpact.fmu (or any FMU with the same variable
//! names) in lock-step over Zenoh against remote simulator nodes. The wire contract is
//! `bridge/PROTOCOL.md`; the command line, run file and statistics are in `bridge/README.md`.
//!
//! - [`protocol`]: layout string, schema hash, binary messages, control messages;
//! - [`runfile`]: the run file; [`schedule`]: its impacts and preconfigure changes;
//! - [`fmu_host`]: FMI 2 / FMI 3 Co-Simulation through rust-fmi; [`stepper`]: what answers a state;
//!   [`record`]: `run --record`, every FMU output at every step;
//! - [`robot`]: one robot's handshake and step loop; [`stats`]: the statistics;
//! - [`zconfig`]: the zenoh configuration; [`app`]: the `run` / `echo` / `layout` commands.

#![warn(missing_docs)]

pub mod app;
pub mod fmu_host;
pub mod protocol;
pub mod record;
pub mod robot;
pub mod runfile;
pub mod schedule;
pub mod stats;
pub mod stepper;
pub mod zconfig;
