//! The full control period, `Controller::step`: model terms at q and q*, w and its exact
//! gradient, the planner, the 2-level HQP (eq. 1), q* integration and the impedance law (eq. 5).
//! Goals: median ≤ 20 µs, p99 ≤ 100 µs. Also the parts, measured in the same run.
//!
//! `cargo bench --bench controller`; `bash scripts/bench_controller.sh` adds the Python baseline.

mod support;

use preimpact::algorithm::compute_mass_and_gravity;
use preimpact::control::{Controller, PreconfigurationSettings, Scenario, Targets};
use preimpact::impact::{impact_measure, MeasureWorkspace};
use preimpact::{sample_models, Data};
use std::hint::black_box;
use support::percentiles;

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];
/// scripts/bench_fmu.py's READY (its inputs' values, held for the whole run).
const FMU_READY: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

fn held_scenario() -> Scenario {
    Scenario {
        preconfiguration: PreconfigurationSettings {
            active: true,
            ..Default::default()
        },
        ..Scenario::default()
    }
}

fn main() {
    let mut ctl = Controller::new(held_scenario()).expect("default scenario");
    let targets = Targets {
        impact_position: [0.5, 0.0, 0.1],
        impact_request: 1,
        impact_repetitions: 1000,
        ..Targets::default()
    };
    // A perfectly tracking robot (q = q*), so the planner runs its sequence during the bench.
    let mut q = READY;
    let mut t = 0.0;
    let (p50, _) = percentiles("controller step", 1, 200_000, |_| {
        let out = ctl
            .step(t, black_box(&q), &[0.0; 7], &targets)
            .expect("valid state");
        q.copy_from_slice(&out.diagnostics.q_star);
        t += 1e-3;
    });
    println!(
        "  (phase at the end: {:?}, impacts {:?})",
        ctl.output().diagnostics.phase,
        ctl.output().diagnostics.impacts
    );

    // The FMU benchmark's operating point (scripts/bench_fmu.py): q held at its READY pose with
    // q̇ = 0 while q* follows the plan, so the FMU's "ours − passthrough" can be told apart into
    // the controller's work at that point and the FMU's own overhead.
    let mut held = Controller::new(held_scenario()).expect("default scenario");
    let fmu_targets = Targets {
        impact_position: [0.5, 0.0, 0.0],
        impact_request: 1,
        ..Targets::default()
    };
    let mut t = 0.0;
    percentiles("  step, q held at the FMU bench's pose", 1, 50_000, |_| {
        black_box(
            held.step(t, black_box(&FMU_READY), &[0.0; 7], &fmu_targets)
                .expect("valid state"),
        );
        t += 1e-3;
    });

    // The parts.
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = MeasureWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP");
    let (terms, _) = percentiles("  model terms (FK, M, g)", 16, 20_000, |_| {
        compute_mass_and_gravity(&model, &mut data, black_box(&READY)).expect("valid q");
    });
    let (measure, _) = percentiles("  impact measure w + exact grad", 16, 20_000, |_| {
        impact_measure(&model, &data, &mut ws, tcp).expect("valid frame");
        black_box(&ws.grad);
    });
    let problem = ctl.hqp_problem().clone();
    let mut hqp = preimpact::hqp::DenseHqp::new(&problem, Default::default()).expect("structure");
    let (solve, _) = percentiles("  2-level HQP (dense)", 16, 20_000, |_| {
        black_box(hqp.solve(black_box(&problem)).expect("valid problem"));
    });
    println!(
        "  step p50 {p50:.2} µs ≈ 2 × model terms {:.2} + measure {measure:.2} + HQP {solve:.2} + rest",
        2.0 * terms
    );
}
