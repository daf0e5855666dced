//! The full control period, `Controller::step`: model terms at q and q*, w and its exact
//! gradient, the planner, the 2-level HQP (eq. 1), q* integration and the impedance law (eq. 5).
//! Goals: median ≤ 20 µs, p99 ≤ 100 µs. Also the parts, measured in the same run.
//!
//! `cargo bench --bench controller`; `bash scripts/bench_controller.sh` adds the Python baseline.

mod support;

use preimpact::algorithm::compute_mass_and_gravity;
use preimpact::control::{
    Controller, PreconfigurationFormulation, PreconfigurationSettings, Scenario, Targets,
};
use preimpact::impact::{impact_measure, MeasureWorkspace};
use preimpact::{sample_models, Data};
use std::hint::black_box;
use std::time::Instant;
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

/// [`held_scenario`] with the paper's eq. 16 at level 2 instead of the Newton step.
fn paper_scenario() -> Scenario {
    let mut s = held_scenario();
    s.preconfiguration.formulation = PreconfigurationFormulation::Paper;
    s
}

/// [`held_scenario`] with the HQP solved cold every period ([`HqpSettings::warm_start`] off).
///
/// [`HqpSettings::warm_start`]: preimpact::hqp::HqpSettings::warm_start
fn cold_scenario() -> Scenario {
    let mut s = held_scenario();
    s.hqp.warm_start = false;
    s
}

/// One controller in a loop: q = q* (perfect tracking) or q held at [`FMU_READY`].
struct Loop {
    ctl: Controller,
    targets: Targets,
    held: bool,
    q: [f64; 7],
    t: f64,
    steps: usize,
    level1_iterations: usize,
}

impl Loop {
    fn new(scenario: Scenario, held: bool) -> Self {
        let targets = Targets {
            impact_position: [0.5, 0.0, if held { 0.0 } else { 0.1 }],
            impact_request: 1,
            impact_repetitions: if held { 1 } else { 1000 },
            ..Targets::default()
        };
        let ctl = Controller::new(scenario).expect("default scenario");
        let q = if held { FMU_READY } else { READY };
        Self {
            ctl,
            targets,
            held,
            q,
            t: 0.0,
            steps: 0,
            level1_iterations: 0,
        }
    }

    fn step(&mut self) {
        let out = self
            .ctl
            .step(self.t, black_box(&self.q), &[0.0; 7], &self.targets)
            .expect("valid state");
        if !self.held {
            self.q.copy_from_slice(&out.diagnostics.q_star);
        }
        self.level1_iterations += self.ctl.hqp_solver().solution().iterations[0];
        self.steps += 1;
        self.t += 1e-3;
    }
}

/// Steps `a` and `b` alternately (which goes first alternates too), timing every call, so that
/// load changes during the run hit both alike; prints p50/p99 of each, returns both p50s [µs].
fn interleaved(names: [&str; 2], loops: [&mut Loop; 2], samples: usize) -> [f64; 2] {
    let [a, b] = loops;
    for _ in 0..5000 {
        a.step();
        b.step();
    }
    let mut times = [Vec::with_capacity(samples), Vec::with_capacity(samples)];
    for s in 0..samples {
        for i in [s % 2, 1 - s % 2] {
            let l = if i == 0 { &mut *a } else { &mut *b };
            let t0 = Instant::now();
            l.step();
            times[i].push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    let mut p50s = [0.0; 2];
    for (i, t) in times.iter_mut().enumerate() {
        t.sort_by(f64::total_cmp);
        let p = |x: f64| t[((t.len() - 1) as f64 * x) as usize];
        p50s[i] = p(0.5);
        println!(
            "{:<36} p50 {:>9.3} µs   p99 {:>9.3} µs   (per call, interleaved with the other)",
            names[i],
            p(0.5),
            p(0.99)
        );
    }
    p50s
}

fn main() {
    // A perfectly tracking robot (q = q*), so the planner runs its sequence during the bench;
    // beside it, in the same run, the same with every period's HQP solved cold.
    let (mut warm, mut cold) = (
        Loop::new(held_scenario(), false),
        Loop::new(cold_scenario(), false),
    );
    let [p50, c50] = interleaved(
        ["controller step", "  step, HQP cold (baseline)"],
        [&mut warm, &mut cold],
        200_000,
    );
    println!(
        "  (phase at the end: {:?}, impacts {:?}); ratio cold / warm (p50): {:.2}×",
        warm.ctl.output().diagnostics.phase,
        warm.ctl.output().diagnostics.impacts,
        c50 / p50
    );

    // Level 2's Newton step (the default: one more evaluation of w and its gradient, at the
    // curvature probe) against the paper's eq. 16 row, in the same run.
    let (mut newton, mut paper) = (
        Loop::new(held_scenario(), false),
        Loop::new(paper_scenario(), false),
    );
    let [n50, e50] = interleaved(
        [
            "  step, level 2 Newton (default)",
            "  step, level 2 eq. 16 (baseline)",
        ],
        [&mut newton, &mut paper],
        100_000,
    );
    println!("    ratio Newton / eq. 16 (p50): {:.2}×", n50 / e50);

    // The FMU benchmark's operating point (scripts/bench_fmu.py): q held at its READY pose with
    // q̇ = 0 while q* follows the plan, so the FMU's "ours − passthrough" can be told apart into
    // the controller's work at that point and the FMU's own overhead. Bounds stay active here,
    // which is where the warm start saves iterations.
    let (mut hw, mut hc) = (
        Loop::new(held_scenario(), true),
        Loop::new(cold_scenario(), true),
    );
    let [h50, hc50] = interleaved(
        [
            "  step, q held at the FMU bench's pose",
            "  step, q held, HQP cold (baseline)",
        ],
        [&mut hw, &mut hc],
        50_000,
    );
    println!(
        "    level-1 active-set iterations per step: warm {:.2}, cold {:.2}; ratio cold / warm (p50): {:.2}×",
        hw.level1_iterations as f64 / hw.steps as f64,
        hc.level1_iterations as f64 / hc.steps as f64,
        hc50 / h50
    );
    let ctl = warm.ctl;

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
