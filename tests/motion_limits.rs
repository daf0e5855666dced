//! The hard level's motion limits (`tasks::limits`) and the smooth level 2
//! (`tasks::newton_step`): q̇* never breaks its acceleration bounds, the bounds keep a joint
//! inside its position limits, and the reconfiguration after t_m is smooth in closed loop where
//! the paper's eq. 16 (still selectable) runs on the velocity bounds and stops abruptly.

mod common;
use preimpact::control::{
    Controller, PayloadSpec, PreconfigurationFormulation, Scenario, ScheduledImpact,
};
use preimpact::sample_models;
use preimpact::sim::Table;
use preimpact::tasks::{
    motion_bounds_into, velocity_bounds_into, PreviousMotion, VelocityBoundSettings,
    PANDA_MAX_ACCELERATION, PANDA_MAX_JERK,
};
use proptest::prelude::*;

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];
const DT: f64 = 0.001;

fn panda_ranges(margin: f64) -> Vec<std::ops::Range<f64>> {
    sample_models::panda()
        .joints
        .iter()
        .map(|j| j.limits.lower - margin..j.limits.upper + margin)
        .collect()
}

proptest! {
    #![proptest_config(common::proptest_cases(64))]

    /// Over random states (inside and up to 0.3 rad outside the position limits), previous
    /// velocities (up to 3× the velocity bound) and accelerations, with and without the
    /// pre-configuration, a step's q̇* stays within one period's acceleration of the last one.
    #[test]
    fn q_dot_star_never_breaks_the_acceleration_bounds(
        q in panda_ranges(0.3),
        v in proptest::collection::vec(-3.0f64..3.0, 7),
        a in proptest::collection::vec(-20.0f64..20.0, 7),
        preconfigure in any::<bool>(),
        paper in any::<bool>(),
    ) {
        let mut scenario = Scenario::default();
        scenario.preconfiguration.active = preconfigure;
        if paper {
            scenario.preconfiguration.formulation = PreconfigurationFormulation::Paper;
        }
        let mut ctl = Controller::new(scenario).unwrap();
        ctl.step(0.0, &READY, &[0.0; 7], &Default::default()).unwrap();
        let mut state = ctl.state().clone();
        state.q_star.copy_from_slice(&q);
        state.dq_star.copy_from_slice(&v);
        state.ddq_star.copy_from_slice(&a);
        ctl.restore(&state).unwrap();
        let out = ctl.step(DT, &q, &[0.0; 7], &Default::default()).unwrap();
        for i in 0..7 {
            let dq = out.diagnostics.dq_star[i];
            prop_assert!(dq.is_finite());
            let step = (dq - v[i]).abs();
            let bound = PANDA_MAX_ACCELERATION[i] * DT;
            prop_assert!(step <= bound * (1.0 + 1e-12), "joint {}: |Δq̇*| {step} > {bound}", i + 1);
        }
    }

    /// The bounds are ordered and inside the acceleration band for any state, and a joint driven
    /// on its upper bound (the worst case: as fast as allowed towards a limit) from anywhere
    /// inside its range never crosses its position limit, never breaks the acceleration band,
    /// and — once it started inside the bounds — stays within the velocity interval.
    #[test]
    fn bounds_are_viable(
        q0 in panda_ranges(-0.011),
        towards_upper in any::<bool>(),
    ) {
        let model = sample_models::panda();
        let settings = VelocityBoundSettings::default();
        let (mut q, mut v, mut a) = (q0.clone(), vec![0.0; 7], vec![0.0; 7]);
        let (mut lo, mut hi) = (vec![0.0; 7], vec![0.0; 7]);
        let (mut vlo, mut vhi) = (vec![0.0; 7], vec![0.0; 7]);
        for _ in 0..3000 {
            motion_bounds_into(
                &model,
                &settings,
                &q,
                &PreviousMotion { velocity: &v, acceleration: &a, period: DT },
                &mut lo,
                &mut hi,
            );
            velocity_bounds_into(&model, &settings, &q, &mut vlo, &mut vhi);
            for i in 0..7 {
                prop_assert!(lo[i] <= hi[i]);
                let band = PANDA_MAX_ACCELERATION[i] * DT * (1.0 + 1e-12);
                prop_assert!(lo[i] >= v[i] - band && hi[i] <= v[i] + band);
                prop_assert!(lo[i] >= vlo[i] - 1e-12 && hi[i] <= vhi[i] + 1e-12,
                    "joint {}: [{}, {}] leaves the velocity interval [{}, {}]", i + 1, lo[i], hi[i], vlo[i], vhi[i]);
                let next = if towards_upper { hi[i] } else { lo[i] };
                a[i] = (next - v[i]) / DT;
                v[i] = next;
                q[i] += DT * v[i];
                let j = &model.joints[i];
                prop_assert!(q[i] <= j.limits.upper && q[i] >= j.limits.lower,
                    "joint {} left its range: {}", i + 1, q[i]);
            }
        }
    }
}

/// What a closed-loop run of the reconfiguration left: per period q̇*, τ, the tool's distance
/// from its reference, the planner phase and the contact force.
struct Run {
    dq_star: Vec<[f64; 7]>,
    tau: Vec<[f64; 7]>,
    tool_error: Vec<f64>,
    phase: Vec<u8>,
    force: Vec<f64>,
}

const T_M: f64 = 8.5;

/// The paper's pre-configuration in the built-in simulator, the Panda holding experiment 1's
/// 0.75 kg rotor, as in the experiments: one 20 N impact (requested at 0.5 s) and its retreat,
/// the switch at t_m = 8.5 s, the next 20 N impact requested 2 s later (a 3 s move to the
/// pre-impact pose, then the approach), 16 s in all.
fn reconfiguration(formulation: PreconfigurationFormulation, limits: bool) -> Run {
    let mut scenario = Scenario {
        payload: Some(PayloadSpec {
            mass: 0.75,
            com: [0.0; 3],
            inertia: [[0.0; 3]; 3],
        }),
        schedule: [0.5, T_M + 2.0]
            .map(|t| ScheduledImpact {
                t,
                position: [0.5, 0.0, 0.1],
                normal: [0.0, 0.0, 1.0],
                force: 20.0,
                repetitions: 1,
            })
            .to_vec(),
        ..Scenario::default()
    };
    scenario.preconfiguration.activate_at = Some(T_M);
    scenario.preconfiguration.formulation = formulation;
    if !limits {
        scenario.bounds.acceleration = None;
        scenario.bounds.jerk = None;
    }
    let table = Table {
        height: 0.1,
        ..Table::default()
    };
    let (mut ctl, mut sim) = common::closed_loop_rig(scenario, 0.75, &READY, Some(table));
    let mut run = Run {
        dq_star: vec![],
        tau: vec![],
        tool_error: vec![],
        phase: vec![],
        force: vec![],
    };
    for k in 0..16_000 {
        let out = ctl
            .step(k as f64 * DT, &sim.q, &sim.dq, &Default::default())
            .unwrap();
        let d = &out.diagnostics;
        let err = (0..3)
            .map(|i| (d.tool_position[i] - d.reference_position[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        run.dq_star.push(d.dq_star.clone().try_into().unwrap());
        run.tau.push(out.tau.clone().try_into().unwrap());
        run.tool_error.push(err);
        run.phase.push(d.phase as u8);
        let tau = out.tau.clone();
        sim.advance(&tau, DT).unwrap();
        run.force.push(sim.take_peak_force());
    }
    run
}

/// Max over periods k (excluding those within 3 periods of a contact force) of |Δⁿq̇*| / Δtⁿ
/// per joint over `limits`: n = 1 acceleration, n = 2 jerk.
fn worst_ratio(run: &Run, order: usize, limits: &[f64; 7], range: std::ops::Range<usize>) -> f64 {
    let near_contact =
        |k: usize| (k.saturating_sub(3)..(k + 4).min(run.force.len())).any(|j| run.force[j] > 0.0);
    let mut worst = 0.0f64;
    for k in range.start.max(order)..range.end {
        if near_contact(k) {
            continue;
        }
        for (i, limit) in limits.iter().enumerate() {
            let d = match order {
                1 => (run.dq_star[k][i] - run.dq_star[k - 1][i]) / DT,
                _ => {
                    (run.dq_star[k][i] - 2.0 * run.dq_star[k - 1][i] + run.dq_star[k - 2][i])
                        / (DT * DT)
                }
            };
            worst = worst.max(d.abs() / limit);
        }
    }
    worst
}

/// The first period of the approach after t_m: the end of the transition.
fn first_approach(run: &Run) -> usize {
    let start = (T_M / DT) as usize;
    (start..run.phase.len())
        .find(|&k| run.phase[k] == preimpact::plan::Phase::Approach as u8)
        .expect("an approach after t_m")
}

#[test]
fn the_reconfiguration_is_smooth_and_quasi_static() {
    let run = reconfiguration(PreconfigurationFormulation::Newton, true);
    let (start, end) = ((T_M / DT) as usize, first_approach(&run));
    let all = 0..run.dq_star.len();
    let acc = worst_ratio(&run, 1, &PANDA_MAX_ACCELERATION, all.clone());
    let jerk = worst_ratio(&run, 2, &PANDA_MAX_JERK, all);
    assert!(acc <= 1.0 + 1e-9, "max |q̈*| / limit = {acc}");
    assert!(jerk <= 1.0 + 1e-9, "max |q⃛*| / limit = {jerk}");
    // The transition itself stays far from the limits: quasi-static.
    let acc_t = worst_ratio(&run, 1, &PANDA_MAX_ACCELERATION, start..end);
    assert!(acc_t < 0.2, "max |q̈*| / limit in the transition = {acc_t}");
    let dev = run.tool_error[start..end]
        .iter()
        .fold(0.0f64, |m, &e| m.max(e));
    assert!(
        dev <= 0.5e-3,
        "tool deviation {dev} m during the reconfiguration"
    );
    for k in 1..run.tau.len() {
        for i in 0..7 {
            let rate = (run.tau[k][i] - run.tau[k - 1][i]).abs() / DT;
            assert!(
                rate <= 1000.0 * (1.0 + 1e-9),
                "torque rate {rate} at period {k}"
            );
        }
    }
    // Every joint's transition peak is within 1.1 × its holding torques (before t_m and before
    // the approach) + 2 N·m.
    let hold =
        |k: usize, i: usize| run.tau[k - 100..k].iter().map(|t| t[i].abs()).sum::<f64>() / 100.0;
    for i in 0..7 {
        let peak = run.tau[start..end]
            .iter()
            .fold(0.0f64, |m, t| m.max(t[i].abs()));
        let bound = 1.1 * hold(start, i).max(hold(end, i)) + 2.0;
        assert!(peak <= bound, "joint {}: peak |τ| {peak} > {bound}", i + 1);
    }
    // And it moved: the null-space motion reached its budget.
    let fastest = run.dq_star[start..end]
        .iter()
        .fold(0.0f64, |m, v| v.iter().fold(m, |m, x| m.max(x.abs())));
    assert!(
        fastest > 0.1,
        "the reconfiguration did not move ({fastest} rad/s)"
    );
}

#[test]
fn the_papers_eq_16_still_runs_on_the_velocity_bounds_and_stops_abruptly() {
    // Without acceleration limits, as before they existed: the motion sits on joint 2's
    // velocity bound (velocity_scale × 2.175 rad/s) and stops far above its acceleration limit.
    let run = reconfiguration(PreconfigurationFormulation::Paper, false);
    let (start, end) = ((T_M / DT) as usize, first_approach(&run));
    // Periods in which joint 2 sits on its velocity bound (velocity_scale × 2.175 rad/s).
    let on_bound = |run: &Run, end: usize| {
        run.dq_star[start..end]
            .iter()
            .filter(|v| (v[1].abs() - 0.5 * 2.175).abs() < 1e-9)
            .count()
    };
    let periods = on_bound(&run, end);
    assert!(
        periods > 100,
        "joint 2 on its velocity bound for {periods} periods"
    );
    let acc = worst_ratio(&run, 1, &PANDA_MAX_ACCELERATION, start..end);
    assert!(acc > 5.0, "the paper's stop: max |q̈*| / limit = {acc}");
    // With the limits the same formulation keeps them (it still rides the velocity bound).
    let limited = reconfiguration(PreconfigurationFormulation::Paper, true);
    let end = first_approach(&limited);
    let acc = worst_ratio(&limited, 1, &PANDA_MAX_ACCELERATION, start..end);
    assert!(acc <= 1.0 + 1e-9, "max |q̈*| / limit = {acc}");
    let periods = on_bound(&limited, end);
    assert!(
        periods > 100,
        "joint 2 on its velocity bound for {periods} periods"
    );
}
