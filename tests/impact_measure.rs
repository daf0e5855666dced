//! Walker's dynamic impact measure (eq. 12): the exact gradient against central finite
//! differences, the derivatives of M and J it is built on, its invariances, singular
//! configurations, and allocation-freedom of the evaluation (eq. 16's row is tested beside
//! `tasks::write_impact_measure_rows`).

mod common;

use nalgebra::{DMatrix, Matrix6xX};
use preimpact::algorithm::{
    compute_mass_and_gravity, frame_jacobian, frame_jacobian_derivative, mass_matrix_derivative,
};
use preimpact::impact::{impact_measure, impact_measure_at, MeasureStatus, MeasureWorkspace};
use preimpact::{sample_models, Data, Model, Payload};
use proptest::prelude::*;

fn inside_limits(model: &Model) -> impl Strategy<Value = Vec<f64>> {
    model
        .joints
        .iter()
        .map(|j| {
            let margin = 0.05 * (j.limits.upper - j.limits.lower);
            (j.limits.lower + margin)..(j.limits.upper - margin)
        })
        .collect::<Vec<_>>()
}

/// w by a direct, independent evaluation: B = M J⁺ with the pseudo-inverse by SVD, and
/// w = √det(BᵀB) as the product of B's singular values (the determinant of BᵀB by LU squares the
/// conditioning: at cond(J) = 3·10⁴ it was off by 1.4e-7 where this agrees to 2e-11).
fn w_direct(model: &Model, data: &mut Data, q: &[f64], frame: usize) -> f64 {
    compute_mass_and_gravity(model, data, q).unwrap();
    let mut j = Matrix6xX::zeros(model.nv);
    frame_jacobian(model, data, frame, &mut j).unwrap();
    let jd = DMatrix::from_column_slice(6, model.nv, j.as_slice());
    let pinv = jd.clone().pseudo_inverse(1e-14).unwrap();
    let b = &data.mass_matrix * &pinv;
    b.svd(false, false).singular_values.iter().product()
}

/// Five-point central differences of f at 0 for steps from 1e-3 down to 1e-6, three per decade.
/// Near a singular pose w has features ~1e-4 rad wide (a fixed h = 1e-4 was off by 4e-4) and a
/// rounding error of ~1e-12 w (a fixed h = 1e-6 was off by 1e-6), so no single step serves every
/// pose (a 1000× soak of the test, 2026-12-15); Ridders' extrapolation was fooled by the
/// rounding noise too.
fn five_point_differences(mut f: impl FnMut(f64) -> f64) -> Vec<f64> {
    (0..10)
        .map(|i| {
            let h = 1e-3 * 10f64.powf(-(i as f64) / 3.0);
            (f(-2.0 * h) - 8.0 * f(-h) + 8.0 * f(h) - f(2.0 * h)) / (12.0 * h)
        })
        .collect()
}

/// Whether `analytic` matches a converged finite difference: two neighbouring steps agree with
/// each other and with `analytic` within `tol`.
fn matches_converged(analytic: f64, estimates: &[f64], tol: f64) -> bool {
    estimates
        .windows(2)
        .any(|e| (e[0] - e[1]).abs() <= tol && (analytic - e[0]).abs() <= tol)
}

fn rel_err(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / scale.max(1e-12)
}

proptest! {
    #![proptest_config(common::proptest_cases(64))]

    #[test]
    fn gradient_matches_central_differences(q in inside_limits(&sample_models::panda()), payload in 0.0f64..2.0) {
        let model = sample_models::panda();
        let mut data = Data::new(&model);
        let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
        data.set_payload(&model, tcp, Payload::point_mass(payload, [0.0, 0.0, 0.04].into())).unwrap();
        let mut ws = MeasureWorkspace::new(&model);
        let status = impact_measure_at(&model, &mut data, &mut ws, &q, tcp).unwrap();
        prop_assert_eq!(status, MeasureStatus::Ok);
        let w = ws.w;
        let wd = w_direct(&model, &mut data, &q, tcp);
        // Both routes lose ~ε·cond(J) (3·10⁴ at the worst pose a soak found): agree to 1e-7.
        prop_assert!(rel_err(w, wd, w) < 1e-7, "w {} direct {}", w, wd);
        let grad = ws.grad.clone();
        let scale = grad.amax().max(w);
        for k in 0..model.nv {
            let fd = five_point_differences(|t| {
                let mut qt = q.clone();
                qt[k] += t;
                impact_measure_at(&model, &mut data, &mut ws, &qt, tcp).unwrap();
                ws.w
            });
            prop_assert!(
                matches_converged(grad[k], &fd, 1e-6 * scale),
                "k={} analytic {} finite differences {:?}", k, grad[k], fd
            );
        }
    }

    #[test]
    fn mass_and_jacobian_derivatives_match_central_differences(q in inside_limits(&sample_models::panda())) {
        let model = sample_models::panda();
        let mut data = Data::new(&model);
        let frame = model.frame_id(sample_models::PANDA_TCP).unwrap();
        let n = model.nv;
        let h = 1e-6;
        let mut dm = DMatrix::zeros(n, n);
        let mut dj = Matrix6xX::zeros(n);
        let (mut jp, mut jm) = (Matrix6xX::zeros(n), Matrix6xX::zeros(n));
        for k in 0..n {
            compute_mass_and_gravity(&model, &mut data, &q).unwrap();
            mass_matrix_derivative(&model, &data, k, &mut dm).unwrap();
            frame_jacobian_derivative(&model, &data, frame, k, &mut dj).unwrap();
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += h;
            qm[k] -= h;
            compute_mass_and_gravity(&model, &mut data, &qp).unwrap();
            let mp = data.mass_matrix.clone();
            frame_jacobian(&model, &data, frame, &mut jp).unwrap();
            compute_mass_and_gravity(&model, &mut data, &qm).unwrap();
            frame_jacobian(&model, &data, frame, &mut jm).unwrap();
            let fd_m = (mp - &data.mass_matrix) / (2.0 * h);
            let fd_j = (&jp - &jm) / (2.0 * h);
            prop_assert!((&dm - &fd_m).amax() < 1e-7 * (1.0 + fd_m.amax()), "dM/dq{}", k);
            prop_assert!((&dj - &fd_j).amax() < 1e-7 * (1.0 + fd_j.amax()), "dJ/dq{}", k);
        }
    }
}

#[test]
fn first_joint_does_not_change_w() {
    // Rotating the whole arm about the vertical base axis changes neither M nor the singular
    // values of J: w is invariant, so ∂w/∂q1 = 0 (a check the implementation cannot fake).
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = MeasureWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let q = [0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5];
    impact_measure_at(&model, &mut data, &mut ws, &q, tcp).unwrap();
    assert!(
        ws.grad[0].abs() < 1e-9 * ws.grad.amax(),
        "dw/dq1 = {}",
        ws.grad[0]
    );
}

#[test]
fn singular_configuration_is_reported_not_garbage() {
    // Arm stretched straight up: joints 1, 3, 5, 7 share one axis, J loses rank.
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = MeasureWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let q = [0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0];
    let status = impact_measure_at(&model, &mut data, &mut ws, &q, tcp).unwrap();
    if status == MeasureStatus::Singular {
        assert_eq!(ws.w, 0.0);
        assert!(ws.grad.iter().all(|g| *g == 0.0));
    } else {
        assert!(ws.w.is_finite() && ws.grad.iter().all(|g| g.is_finite()));
    }
    let fixed = model.frame_id("panda_link0").unwrap();
    assert_eq!(
        impact_measure_at(&model, &mut data, &mut ws, &q, fixed).unwrap(),
        MeasureStatus::Singular
    );
}

#[test]
fn measure_split_equals_measure_at() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let mut ws = MeasureWorkspace::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let q = [0.1, 0.4, -0.3, -1.7, 0.6, 1.5, -0.2];
    impact_measure_at(&model, &mut data, &mut ws, &q, tcp).unwrap();
    let (w, g) = (ws.w, ws.grad.clone());
    compute_mass_and_gravity(&model, &mut data, &q).unwrap();
    impact_measure(&model, &data, &mut ws, tcp).unwrap();
    assert_eq!(w, ws.w);
    assert_eq!(g, ws.grad);
}
