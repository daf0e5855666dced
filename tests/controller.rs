//! The `Controller`: allocation-free steps, exact snapshot/restore, bad input rejected without a
//! trace, a smooth β ramp, level-1 optimality kept by level 2 on the controller's own problems,
//! and a reliability run over random states (near-singular, at and outside the joint limits):
//! zero solver failures, τ always finite and within the Panda's limits.

mod alloc_counter;
use alloc_counter::allocations;

use preimpact::control::{Controller, DampingDiscretization, Scenario, Targets};
use preimpact::hqp::{DenseHqp, HqpProblem, LevelStatus};

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];

fn impact_targets(request: u64) -> Targets {
    Targets {
        impact_position: [0.5, 0.0, 0.1],
        impact_request: request,
        ..Targets::default()
    }
}

/// A deterministic xorshift generator.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn the_counter_sees_an_allocation() {
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 8]))) > 0);
}

#[test]
fn steps_do_not_allocate() {
    for damping in [
        DampingDiscretization::Explicit,
        DampingDiscretization::Implicit,
    ] {
        steps_do_not_allocate_with(damping);
    }
}

fn steps_do_not_allocate_with(damping_discretization: DampingDiscretization) {
    let scenario = Scenario {
        damping_discretization,
        ..Scenario::default()
    };
    let mut ctl = Controller::new(scenario).unwrap();
    let targets = impact_targets(1);
    let mut q = READY;
    let dq = [0.01; 7];
    ctl.step(0.0, &q, &dq, &targets).unwrap();
    let n = allocations(|| {
        for k in 1..3000 {
            q[1] = READY[1] + 1e-4 * k as f64;
            ctl.step(k as f64 * 1e-3, &q, &dq, &targets).unwrap();
        }
    });
    assert_eq!(
        n, 0,
        "3000 steps through an impact approach made {n} allocations ({damping_discretization:?})"
    );
    assert_ne!(
        ctl.output().diagnostics.phase as u8,
        0,
        "the request was taken"
    );
}

fn run(ctl: &mut Controller, from: usize, to: usize, log: &mut Vec<Vec<f64>>) {
    for k in from..to {
        let t = k as f64 * 1e-3;
        let q: Vec<f64> = READY
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.02 * (t * (i + 1) as f64).sin())
            .collect();
        let dq: Vec<f64> = (0..7)
            .map(|i| 0.02 * (i + 1) as f64 * (t * (i + 1) as f64).cos())
            .collect();
        let out = ctl.step(t, &q, &dq, &impact_targets(1)).unwrap();
        log.push(out.tau.clone());
    }
}

#[test]
fn snapshot_restore_reproduces_the_outputs_bit_for_bit() {
    let scenario = Scenario {
        preconfiguration: preimpact::control::PreconfigurationSettings {
            activate_at: Some(0.1),
            ..Default::default()
        },
        ..Scenario::default()
    };
    let mut a = Controller::new(scenario.clone()).unwrap();
    let mut log_a = Vec::new();
    run(&mut a, 0, 400, &mut log_a);
    let snap = a.state().clone();
    let json = serde_json::to_string(&snap).unwrap();
    run(&mut a, 400, 900, &mut log_a);
    let mut b = Controller::new(scenario).unwrap();
    b.restore(&serde_json::from_str(&json).unwrap()).unwrap();
    let mut log_b = Vec::new();
    run(&mut b, 400, 900, &mut log_b);
    assert_eq!(
        &log_a[400..],
        &log_b[..],
        "a restored controller continues identically"
    );
}

/// Snapshots may come from untrusted bytes (an FMU's serialized state): a tampered one is
/// refused before anything changes, so the controller cannot panic or jump its torque later.
#[test]
fn tampered_snapshots_are_refused_and_change_nothing() {
    let mut ctl = Controller::new(Scenario::default()).unwrap();
    let mut log = Vec::new();
    run(&mut ctl, 0, 300, &mut log);
    let good = serde_json::to_value(ctl.state()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit); 10] = [
        ("tau beyond the limit", |v| v["tau"][0] = 87.5.into()),
        ("huge tau", |v| v["tau"][6] = (-1e300).into()),
        ("beta ramp outside [0, beta]", |v| {
            v["beta_ramp"][1] = 2.0.into()
        }),
        ("negative w_ref", |v| v["w_ref"] = (-1.0).into()),
        ("negative duration", |v| {
            v["planner"]["segment"]["timing"]["duration"] = (-1.0).into()
        }),
        ("min > max approach speed", |v| {
            v["planner"]["settings"]["min_approach_speed"] = 1.0.into()
        }),
        ("not a rotation", |v| {
            v["planner"]["segment"]["start"]["rotation"][4] = 2.0.into()
        }),
        ("zero move duration", |v| {
            v["planner"]["settings"]["move_duration"] = 0.0.into()
        }),
        ("working set side 3", |v| {
            v["hqp_working_sets"]["levels"][0][1] = 3.into()
        }),
        ("working set of the wrong size", |v| {
            v["hqp_working_sets"]["levels"][1] = serde_json::json!([1, 0])
        }),
    ];
    for (what, edit) in cases {
        let mut v = good.clone();
        edit(&mut v);
        let state = serde_json::from_value(v).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert!(ctl.restore(&state).is_err(), "{what} was accepted");
        assert_eq!(serde_json::to_value(ctl.state()).unwrap(), good, "{what}");
    }
    ctl.restore(&serde_json::from_value(good).unwrap()).unwrap();
    run(&mut ctl, 300, 310, &mut log);
}

/// A snapshot from before the HQP kept its working sets restores, with a cold start.
#[test]
fn a_snapshot_without_working_sets_restores_cold() {
    let mut ctl = Controller::new(Scenario::default()).unwrap();
    let mut log = Vec::new();
    run(&mut ctl, 0, 300, &mut log);
    let mut v = serde_json::to_value(ctl.state()).unwrap();
    v.as_object_mut().unwrap().remove("hqp_working_sets");
    ctl.restore(&serde_json::from_value(v).unwrap()).unwrap();
    let sets = &ctl.state().hqp_working_sets;
    assert!(sets.is_cold() && sets.levels.len() == 2, "{sets:?}");
    run(&mut ctl, 300, 310, &mut log);
}

/// The controller's warm-started HQP (the previous period's working sets) against the cold
/// solve of every period, the oracle: the same τ and q* to round-off over a planned impact with
/// the robot tracking, and with the robot held still (the FMU benchmark's operating point, where
/// bounds stay active), and fewer level-1 iterations there. Each period the cold controller
/// starts from the warm one's state, so both solve the same problem: run side by side from the
/// start instead, the two trajectories part by round-off that the smooth null-space motion
/// (tasks::newton_step) lets grow, as neighbouring paths of a flow do (2.6e-7 after 1.8 s).
#[test]
fn warm_and_cold_hqp_controllers_agree() {
    let scenario = Scenario {
        preconfiguration: preimpact::control::PreconfigurationSettings {
            active: true,
            ..Default::default()
        },
        ..Scenario::default()
    };
    let mut cold_scenario = scenario.clone();
    cold_scenario.hqp.warm_start = false;
    let mut warm = Controller::new(scenario).unwrap();
    let mut cold = Controller::new(cold_scenario).unwrap();
    let held = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let (mut q, mut worst, mut iters, mut planned) = (READY, 0.0_f64, [0usize; 2], 0);
    for k in 0..6000 {
        let t = k as f64 * 1e-3;
        let tracking = k < 4000;
        let pose = if tracking { q } else { held };
        cold.restore(warm.state()).unwrap();
        let a = warm
            .step(t, &pose, &[0.0; 7], &impact_targets(1))
            .unwrap()
            .clone();
        let b = cold.step(t, &pose, &[0.0; 7], &impact_targets(1)).unwrap();
        for (x, y) in a
            .tau
            .iter()
            .zip(&b.tau)
            .chain(a.diagnostics.q_star.iter().zip(&b.diagnostics.q_star))
        {
            worst = worst.max((x - y).abs() / (1.0 + y.abs()));
        }
        assert_eq!(
            a.diagnostics.hqp_status, b.diagnostics.hqp_status,
            "step {k}"
        );
        if tracking {
            q.copy_from_slice(&a.diagnostics.q_star);
            planned += usize::from(a.diagnostics.phase as u8 != 0);
        } else {
            iters[0] += warm.hqp_solver().solution().iterations[0];
            iters[1] += cold.hqp_solver().solution().iterations[0];
        }
    }
    println!(
        "worst relative difference {worst:e}; level-1 iterations held: warm {}, cold {}",
        iters[0], iters[1]
    );
    assert!(worst <= 1e-9, "warm and cold differ by {worst:e}");
    assert!(iters[0] < iters[1], "{iters:?}");
    assert!(planned > 1000, "the planner ran for only {planned} steps");
}

#[test]
fn bad_input_is_rejected_and_changes_nothing() {
    let mut ctl = Controller::new(Scenario::default()).unwrap();
    ctl.step(0.0, &READY, &[0.0; 7], &Targets::default())
        .unwrap();
    let before = ctl.state().clone();
    let mut q = READY;
    q[3] = f64::NAN;
    assert!(ctl.step(0.001, &q, &[0.0; 7], &Targets::default()).is_err());
    assert!(ctl
        .step(0.001, &READY[..6], &[0.0; 7], &Targets::default())
        .is_err());
    assert!(ctl
        .step(f64::INFINITY, &READY, &[0.0; 7], &Targets::default())
        .is_err());
    let bad = Targets {
        impact_force: f64::NAN,
        ..Targets::default()
    };
    assert!(ctl.step(0.001, &READY, &[0.0; 7], &bad).is_err());
    assert_eq!(&before, ctl.state());
    let hold = ctl.hold_torque().to_vec();
    assert!(hold.iter().all(|t| t.is_finite()));
}

#[test]
fn beta_ramps_smoothly_and_torque_has_no_jump() {
    let scenario = Scenario {
        preconfiguration: preimpact::control::PreconfigurationSettings {
            activate_at: Some(0.2),
            ramp_time: 0.5,
            ..Default::default()
        },
        ..Scenario::default()
    };
    let mut ctl = Controller::new(scenario).unwrap();
    let mut betas = vec![];
    let mut taus: Vec<Vec<f64>> = vec![];
    let mut q = READY.to_vec();
    for k in 0..1000 {
        let out = ctl
            .step(k as f64 * 1e-3, &q, &[0.0; 7], &Targets::default())
            .unwrap();
        betas.push(out.diagnostics.beta);
        taus.push(out.tau.clone());
        // A perfectly stiff robot: q follows q*.
        q.copy_from_slice(&out.diagnostics.q_star);
    }
    assert_eq!(betas[199], 0.0);
    assert!(
        (betas[999] - 0.7).abs() < 1e-12,
        "β reaches its value after the ramp"
    );
    for w in betas.windows(2) {
        assert!(
            w[1] >= w[0] && w[1] - w[0] <= 0.7 * 1.5 / 500.0 + 1e-12,
            "smooth: {} → {}",
            w[0],
            w[1]
        );
    }
    for w in taus.windows(2) {
        for (a, b) in w[0].iter().zip(&w[1]) {
            assert!((b - a).abs() <= 1.0 + 1e-9, "τ rate within 1000 N·m/s");
        }
    }
}

#[test]
fn level_two_keeps_level_one_optimal_on_the_controllers_problems() {
    let mut ctl = Controller::new(Scenario {
        preconfiguration: preimpact::control::PreconfigurationSettings {
            active: true,
            ..Default::default()
        },
        ..Scenario::default()
    })
    .unwrap();
    let mut rng = Rng(99);
    for k in 0..300 {
        let model = ctl.model().clone();
        let q: Vec<f64> = model
            .joints
            .iter()
            .map(|j| j.limits.lower + rng.uniform() * (j.limits.upper - j.limits.lower))
            .collect();
        let dq: Vec<f64> = (0..7).map(|_| rng.uniform() - 0.5).collect();
        let out = ctl
            .step(k as f64 * 1e-3, &q, &dq, &impact_targets(k / 50))
            .unwrap()
            .clone();
        let problem = ctl.hqp_problem();
        let chi = &out.diagnostics.dq_star;
        // Level 1 alone, same constraints.
        let mut alone = HqpProblem::new(7, &[6], problem.constraints.c.nrows(), 0).unwrap();
        alone.levels[0] = problem.levels[0].clone();
        alone.constraints = problem.constraints.clone();
        let mut solver = DenseHqp::new(&alone, Default::default()).unwrap();
        let sol = solver.solve(&alone).unwrap();
        let l1 = &problem.levels[0];
        let res = |x: &[f64]| -> f64 {
            let x = nalgebra::DVector::from_column_slice(x);
            0.5 * (&l1.a * &x - &l1.b).norm_squared()
        };
        let best = res(sol.chi.as_slice());
        let ours = res(chi);
        assert!(
            ours - best <= 1e-9 * (1.0 + best),
            "step {k}: level 1 {ours} in the cascade vs {best} alone"
        );
    }
}

#[test]
fn random_states_never_fail_and_torques_stay_safe() {
    let n_states: usize = std::env::var("PREIMPACT_RELIABILITY_STATES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let mut ctl = Controller::new(Scenario {
        preconfiguration: preimpact::control::PreconfigurationSettings {
            active: true,
            ..Default::default()
        },
        ..Scenario::default()
    })
    .unwrap();
    let model = ctl.model().clone();
    let limits = model.effort_limit();
    let mut rng = Rng(2026);
    let mut failures = 0;
    for k in 0..n_states {
        let family = k % 4;
        let q: Vec<f64> = model
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let (lo, hi) = (j.limits.lower, j.limits.upper);
                match family {
                    // Inside the limits.
                    0 => lo + rng.uniform() * (hi - lo),
                    // At a limit.
                    1 => {
                        if rng.uniform() < 0.5 {
                            lo
                        } else {
                            hi
                        }
                    }
                    // Outside the limits by up to 0.2 rad.
                    2 => {
                        if rng.uniform() < 0.5 {
                            lo - 0.2 * rng.uniform()
                        } else {
                            hi + 0.2 * rng.uniform()
                        }
                    }
                    // Near the stretched singularity (joints 2, 4, 6 near 0 / their limit).
                    _ => match i {
                        1 | 5 => 0.02 * (rng.uniform() - 0.5),
                        3 => hi - 0.01 * rng.uniform(),
                        _ => lo + rng.uniform() * (hi - lo),
                    },
                }
            })
            .collect();
        let dq: Vec<f64> = model
            .joints
            .iter()
            .map(|j| (2.0 * rng.uniform() - 1.0) * j.limits.velocity)
            .collect();
        let out = ctl
            .step(k as f64 * 1e-3, &q, &dq, &impact_targets((k / 500) as u64))
            .unwrap();
        for (i, t) in out.tau.iter().enumerate() {
            assert!(
                t.is_finite() && t.abs() <= limits[i] + 1e-12,
                "state {k}: τ{} = {t}",
                i + 1
            );
        }
        if out
            .diagnostics
            .hqp_status
            .iter()
            .any(|s| matches!(s, LevelStatus::NumericalError | LevelStatus::IterationLimit))
        {
            failures += 1;
        }
    }
    assert_eq!(
        failures, 0,
        "{failures} of {n_states} states had a solver failure"
    );
}

#[test]
fn the_initial_output_is_the_first_steps_starting_torque_and_changes_nothing() {
    let mut ctl = Controller::new(Scenario::default()).unwrap();
    let before = ctl.state().clone();
    let dq = [0.1; 7];
    let init = ctl.initial_output(&READY, &dq).unwrap().clone();
    assert_eq!(&before, ctl.state(), "the state is untouched");
    assert_eq!(init.diagnostics.q_star, READY.to_vec());
    assert!(init.diagnostics.w > 0.0);
    // τ = g(q): gravity compensation from the model, independently of the controller.
    let model = preimpact::sample_models::panda();
    let mut data = preimpact::Data::new(&model);
    preimpact::algorithm::compute_mass_and_gravity(&model, &mut data, &READY).unwrap();
    for i in 0..7 {
        assert!(
            (init.tau[i] - data.gravity_torque[i]).abs() < 1e-12,
            "joint {i}"
        );
    }
    // The first step starts from that torque: with q* = q and no motion it changes it little.
    let first = ctl
        .step(0.0, &READY, &[0.0; 7], &Targets::default())
        .unwrap();
    for i in 0..7 {
        assert!(
            (first.tau[i] - init.tau[i]).abs() <= 1.0 + 1e-12,
            "joint {i}"
        );
    }
    let mut q = READY;
    q[2] = f64::NAN;
    assert!(ctl.initial_output(&q, &dq).is_err());
    assert!(ctl.initial_output(&READY[..5], &dq).is_err());
}
