//! Eq. 5's damping sampled explicitly or implicitly (`DampingDiscretization`), in closed loop
//! against the built-in simulator: at a posture of experiment 2 (1.5 kg rotor, Franka's gains,
//! 1 kHz) the explicit law has eig(M⁻¹K_d)·Δt > 2 and oscillates at half the control rate, held
//! only by the torque rate limit; the implicit law holds the same posture without it. The implicit
//! torque satisfies its backward-Euler equation exactly and tends to the explicit one as Δt → 0.

mod common;

use nalgebra::{DMatrix, DVector};
use preimpact::algorithm::compute_mass_and_gravity;
use preimpact::control::{
    DampingDiscretization, ImpedanceGains, ImplicitDampingWorkspace, PayloadSpec, Scenario,
};
use preimpact::Data;

/// Experiment 2's posture at its first impact (results/experiment_2/panda0.csv, t = 6.37 s).
const POSTURE: [f64; 7] = [0.1055, 0.2416, -0.1002, -2.4005, 0.0497, 2.6404, 0.7507];
const MASS: f64 = 1.5;

fn scenario(discretization: DampingDiscretization) -> Scenario {
    Scenario {
        payload: Some(PayloadSpec {
            mass: MASS,
            com: [0.0; 3],
            inertia: [[0.0; 3]; 3],
        }),
        damping_discretization: discretization,
        ..Scenario::default()
    }
}

/// Holds `POSTURE` for 0.6 s; the mean |second difference| / 4 of each joint's torque over the
/// last 0.3 s (a period-2 oscillation of amplitude A gives A) and the tool's largest distance
/// over them from where it was at their start [m].
fn hold(discretization: DampingDiscretization) -> ([f64; 7], f64) {
    let sc = scenario(discretization);
    let dt = sc.control_period;
    let (mut ctl, mut sim) = common::closed_loop_rig(sc, MASS, &POSTURE, None);
    let mut taus = Vec::new();
    let mut error: f64 = 0.0;
    for k in 0..600 {
        let out = ctl
            .step(k as f64 * dt, &sim.q, &sim.dq, &Default::default())
            .unwrap();
        let tau = out.tau.clone();
        if k >= 300 {
            taus.push(tau.clone());
            for (q, q0) in sim.q.iter().zip(POSTURE) {
                error = error.max((q - q0).abs());
            }
        }
        sim.advance(&tau, dt).unwrap();
    }
    let mut alternation = [0.0; 7];
    for (j, a) in alternation.iter_mut().enumerate() {
        let d2: f64 = taus
            .windows(3)
            .map(|w| (w[2][j] - 2.0 * w[1][j] + w[0][j]).abs())
            .sum();
        *a = d2 / (taus.len() - 2) as f64 / 4.0;
    }
    (alternation, error)
}

#[test]
fn explicit_damping_is_unstable_at_1_khz_here_and_implicit_damping_is_not() {
    // The premise, from the controller's own model: some eigenvalue of M⁻¹K_d·Δt exceeds 2.
    let ctl =
        preimpact::control::Controller::new(scenario(DampingDiscretization::Explicit)).unwrap();
    let model = ctl.model();
    let mut data = Data::new(model);
    let tcp = model.frame_id(preimpact::sample_models::PANDA_TCP).unwrap();
    data.set_payload(
        model,
        tcp,
        preimpact::Payload::point_mass(MASS, [0.0; 3].into()),
    )
    .unwrap();
    compute_mass_and_gravity(model, &mut data, &POSTURE).unwrap();
    let kd = DMatrix::from_diagonal(&DVector::from_vec(ImpedanceGains::precise().damping));
    let a = data.mass_matrix.clone().try_inverse().unwrap() * kd * 0.001;
    let largest = a
        .complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(0.0, f64::max);
    println!("max eig(M⁻¹K_d)·Δt = {largest:.3}");
    assert!(
        largest > 2.0,
        "the posture no longer shows the instability: {largest}"
    );

    let (explicit, e_err) = hold(DampingDiscretization::Explicit);
    let (implicit, i_err) = hold(DampingDiscretization::Implicit);
    println!("period-2 torque amplitude, explicit: {explicit:.4?} N·m; implicit: {implicit:?} N·m");
    println!("largest tool excursion: explicit {e_err:.2e} m, implicit {i_err:.2e} m");
    let worst = |a: &[f64; 7]| a.iter().copied().fold(0.0, f64::max);
    assert!(worst(&explicit) > 0.1, "explicit: {explicit:?}");
    assert!(worst(&implicit) < 1e-4, "implicit: {implicit:?}");
    // The tool's slow motion (the reference's, the same for both laws) is not changed by it.
    assert!(
        (i_err - e_err).abs() < 1e-4,
        "tool excursion: implicit {i_err} m, explicit {e_err} m"
    );
}

#[test]
fn implicit_torque_solves_its_backward_euler_step_and_tends_to_eq_5() {
    let ctl =
        preimpact::control::Controller::new(scenario(DampingDiscretization::Implicit)).unwrap();
    let model = ctl.model();
    let mut data = Data::new(model);
    compute_mass_and_gravity(model, &mut data, &POSTURE).unwrap();
    let m = data.mass_matrix.clone();
    let g: Vec<f64> = data.gravity_torque.iter().copied().collect();
    let gains = ImpedanceGains::precise();
    let q_star: Vec<f64> = POSTURE.iter().map(|q| q + 0.01).collect();
    let dq_star = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.4];
    let dq = [0.05, -0.1, 0.0, 0.2, 0.3, -0.2, 0.1];
    let mut ws = ImplicitDampingWorkspace::new(7);
    let mut explicit = [0.0; 7];
    gains.torque_into(&q_star, &dq_star, &POSTURE, &dq, &g, &mut explicit);
    let mut gaps = Vec::new();
    for dt in [1e-3, 1e-4, 1e-5, 1e-6] {
        let mut tau = [0.0; 7];
        gains
            .implicit_torque_into(
                &mut ws,
                &m,
                dt,
                (&q_star, &dq_star),
                (&POSTURE, &dq),
                &g,
                &mut tau,
            )
            .unwrap();
        // q̇⁺ = q̇ + Δt M⁻¹ (τ − g), and τ − g is eq. 5 at q̇⁺.
        let rhs = DVector::from_iterator(7, (0..7).map(|i| tau[i] - g[i]));
        let dq_plus = DVector::from_column_slice(&dq) + m.clone().lu().solve(&rhs).unwrap() * dt;
        for i in 0..7 {
            let eq5 = gains.damping[i] * (dq_star[i] - dq_plus[i])
                + gains.stiffness[i] * (q_star[i] - POSTURE[i]);
            assert!((tau[i] - g[i] - eq5).abs() < 1e-9, "joint {i}, Δt {dt}");
        }
        gaps.push(
            (0..7)
                .map(|i| (tau[i] - explicit[i]).abs())
                .fold(0.0, f64::max),
        );
    }
    // Decreasing with Δt, and first order once Δt K_d M⁻¹ ≪ 1: a tenth of Δt, a tenth of the gap.
    for w in gaps.windows(2) {
        assert!(w[1] < 0.5 * w[0], "differences to eq. 5 {gaps:?}");
    }
    assert!(gaps[3] < 0.12 * gaps[2], "differences to eq. 5 {gaps:?}");
}
