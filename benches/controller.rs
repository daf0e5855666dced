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

/// [`held_scenario`] with the HQP solved cold every period ([`HqpSettings::warm_start`] off).
///
/// [`HqpSettings::warm_start`]: preimpact::hqp::HqpSettings::warm_start
fn cold_scenario() -> Scenario {
    let mut s = held_scenario();
    s.hqp.warm_start = false;
    s
}

/// Steps `ctl` with q = q* (perfect tracking) `steps` times; prints and returns the p50 [µs].
fn tracking(ctl: &mut Controller, name: &str, steps: usize, targets: &Targets) -> f64 {
    let mut q = READY;
    let mut t = 0.0;
    let (p50, _) = percentiles(name, 1, steps, |_| {
        let out = ctl
            .step(t, black_box(&q), &[0.0; 7], targets)
            .expect("valid state");
        q.copy_from_slice(&out.diagnostics.q_star);
        t += 1e-3;
    });
    p50
}

fn main() {
    let targets = Targets {
        impact_position: [0.5, 0.0, 0.1],
        impact_request: 1,
        impact_repetitions: 1000,
        ..Targets::default()
    };
    // A perfectly tracking robot (q = q*), so the planner runs its sequence during the bench.
    let mut ctl = Controller::new(held_scenario()).expect("default scenario");
    let p50 = tracking(&mut ctl, "controller step", 200_000, &targets);
    println!(
        "  (phase at the end: {:?}, impacts {:?})",
        ctl.output().diagnostics.phase,
        ctl.output().diagnostics.impacts
    );
    // The same with every period's HQP solved cold (no warm start): the baseline of this run.
    let mut cold = Controller::new(cold_scenario()).expect("default scenario");
    let c50 = tracking(&mut cold, "  step, HQP cold (baseline)", 200_000, &targets);
    println!("  ratio cold / warm (p50): {:.2}×", c50 / p50);

    // The FMU benchmark's operating point (scripts/bench_fmu.py): q held at its READY pose with
    // q̇ = 0 while q* follows the plan, so the FMU's "ours − passthrough" can be told apart into
    // the controller's work at that point and the FMU's own overhead. Bounds stay active here,
    // which is where the warm start saves iterations.
    for (name, scenario) in [
        ("  step, q held at the FMU bench's pose", held_scenario()),
        ("  step, q held, HQP cold (baseline)", cold_scenario()),
    ] {
        let mut held = Controller::new(scenario).expect("default scenario");
        let fmu_targets = Targets {
            impact_position: [0.5, 0.0, 0.0],
            impact_request: 1,
            ..Targets::default()
        };
        let mut t = 0.0;
        let (mut iterations, mut steps) = (0, 0);
        percentiles(name, 1, 50_000, |_| {
            black_box(
                held.step(t, black_box(&FMU_READY), &[0.0; 7], &fmu_targets)
                    .expect("valid state"),
            );
            iterations += held.hqp_solver().solution().iterations[0];
            steps += 1;
            t += 1e-3;
        });
        println!(
            "    level-1 active-set iterations per step: {:.2}",
            iterations as f64 / steps as f64
        );
    }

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
