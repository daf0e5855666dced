//! `preimpact-bridge`: runs PreImpact.fmu in lock-step over Zenoh against remote simulators
//! (README, "The bridge"; the wire contract is PROTOCOL.md).

use std::process::ExitCode;

fn main() -> ExitCode {
    ExitCode::from(preimpact_bridge::app::main_with(std::env::args_os()))
}
