//! The impulsive contact model (eq. 6–11): Ω against its definition and physics (symmetric
//! positive definite; a point mass at the contact adds exactly m·I₃ to Ω⁻¹), the impulse
//! satisfying Newton's restitution law (eq. 6) after the jump of eq. 8, the inverse of eq. 10,
//! the force⇄impulse map, and bad input as errors.

mod common;

use nalgebra::{DMatrix, DVector, Vector3};
use preimpact::impact::{
    approach_speed_for_impulse, compute_contact_terms, impulse, velocity_jump_into, ContactTerms,
    ContactWorkspace, ImpactMaterial,
};
use preimpact::{sample_models, Data, Error, Model, Payload};
use proptest::prelude::*;

fn states(model: &Model) -> impl Strategy<Value = (Vec<f64>, Vec<f64>, [f64; 3])> {
    let q: Vec<_> = model
        .joints
        .iter()
        .map(|j| j.limits.lower..j.limits.upper)
        .collect();
    let v: Vec<_> = model
        .joints
        .iter()
        .map(|j| -j.limits.velocity..j.limits.velocity)
        .collect();
    (q, v, [-1.0..1.0f64, -1.0..1.0f64, 0.1..1.0f64])
}

fn terms_at(data: &mut Data, q: &[f64], dq: &[f64]) -> (ContactTerms, ContactWorkspace) {
    let model = sample_models::panda();
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let mut ws = ContactWorkspace::new(&model);
    let t = compute_contact_terms(&model, data, &mut ws, q, dq, tcp).unwrap();
    (t, ws)
}

proptest! {
    #![proptest_config(common::proptest_cases(128))]

    #[test]
    fn restitution_law_holds_after_the_jump(
        (q, dq, n) in states(&sample_models::panda()),
        e in 0.0f64..=1.0,
    ) {
        let model = sample_models::panda();
        let mut data = Data::new(&model);
        let (terms, ws) = terms_at(&mut data, &q, &dq);
        let mut normal = Vector3::from(n);
        if terms.velocity.dot(&normal) > 0.0 {
            normal = -normal;
        }
        let imp = impulse(&terms, &normal, e).unwrap();
        prop_assume!(imp.approaching);
        prop_assert!(imp.magnitude >= 0.0);
        let mut jump = vec![0.0; 7];
        velocity_jump_into(&ws, &imp, &mut jump).unwrap();
        // Eq. 8 against a direct solve of M Δq̇ = J_vᵀ F̂.
        let jv = ws.jacobian.fixed_rows::<3>(0).clone_owned();
        let rhs = jv.transpose() * (imp.normal * imp.magnitude);
        let m = DMatrix::from_iterator(7, 7, data.mass_matrix.iter().copied());
        let direct = m.lu().solve(&DVector::from_iterator(7, rhs.iter().copied())).unwrap();
        for k in 0..7 {
            prop_assert!((jump[k] - direct[k]).abs() <= 1e-10 * (1.0 + direct.amax()));
        }
        // Eq. 6 with a fixed environment: v⁺ᵀn̂ = −e v⁻ᵀn̂.
        let dq_after: Vec<f64> = dq.iter().zip(&jump).map(|(a, b)| a + b).collect();
        let v_after: f64 = (0..7).map(|k| (jv.transpose() * imp.normal)[k] * dq_after[k]).sum();
        prop_assert!((v_after + e * imp.normal_velocity).abs() <= 1e-10 * (1.0 + imp.normal_velocity.abs()));
        // Eq. 10 inverted gives back the approach speed.
        let speed = approach_speed_for_impulse(&terms, &normal, e, 0.0, imp.magnitude).unwrap();
        prop_assert!((speed + imp.normal_velocity).abs() <= 1e-12 * (1.0 + speed));
    }

    #[test]
    fn omega_is_symmetric_positive_definite((q, dq, _) in states(&sample_models::panda())) {
        let model = sample_models::panda();
        let mut data = Data::new(&model);
        let (terms, _) = terms_at(&mut data, &q, &dq);
        prop_assert_eq!(terms.omega, terms.omega.transpose());
        prop_assert!(terms.omega.symmetric_eigenvalues().min() > 0.0);
    }
}

#[test]
fn a_point_mass_at_the_contact_adds_its_mass_to_the_operational_inertia() {
    let model = sample_models::panda();
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let q = [0.2, -0.5, 0.1, -2.1, 0.3, 1.7, 0.6];
    let mut data = Data::new(&model);
    let (t0, _) = terms_at(&mut data, &q, &[0.0; 7]);
    for m in [0.75, 1.5] {
        data.set_payload(&model, tcp, Payload::point_mass(m, Vector3::zeros()))
            .unwrap();
        let (t1, _) = terms_at(&mut data, &q, &[0.0; 7]);
        let shift = t1.omega.try_inverse().unwrap() - t0.omega.try_inverse().unwrap();
        let err = (shift - nalgebra::Matrix3::identity() * m).amax();
        assert!(err < 1e-9, "m = {m}: Ω⁻¹ shift off by {err}");
        // A heavier tool needs a faster approach for the same impulse.
        let n = Vector3::z();
        let s0 = approach_speed_for_impulse(&t0, &n, 0.22, 0.0, 0.2).unwrap();
        let s1 = approach_speed_for_impulse(&t1, &n, 0.22, 0.0, 0.2).unwrap();
        assert!(s1 < s0);
    }
}

#[test]
fn separating_contact_has_no_impulse() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let q = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8];
    let dq = [0.0, 0.1, 0.0, -0.1, 0.0, 0.05, 0.0];
    let (terms, _) = terms_at(&mut data, &q, &dq);
    let n = Vector3::z();
    let toward = impulse(&terms, &n, 0.22).unwrap();
    let away = impulse(&terms, &-n, 0.22).unwrap();
    assert!(toward.approaching != away.approaching);
    let (hit, miss) = if toward.approaching {
        (toward, away)
    } else {
        (away, toward)
    };
    assert!(hit.magnitude > 0.0);
    assert_eq!(miss.magnitude, 0.0);
}

#[test]
fn bad_inputs_are_errors() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let (terms, ws) = terms_at(&mut data, &[0.1; 7], &[0.1; 7]);
    let n = Vector3::z();
    for e in [-0.1, 1.1, f64::NAN] {
        assert!(matches!(
            impulse(&terms, &n, e),
            Err(Error::OutOfRange {
                what: "restitution",
                ..
            })
        ));
    }
    for bad in [
        Vector3::zeros(),
        Vector3::new(f64::NAN, 0.0, 1.0),
        Vector3::new(f64::INFINITY, 0.0, 0.0),
    ] {
        assert!(matches!(
            impulse(&terms, &bad, 0.2),
            Err(Error::OutOfRange { what: "normal", .. })
        ));
    }
    for p in [-1.0, f64::NAN] {
        assert!(approach_speed_for_impulse(&terms, &n, 0.2, 0.0, p).is_err());
    }
    let imp = impulse(&terms, &n, 0.2).unwrap();
    assert!(velocity_jump_into(&ws, &imp, &mut [0.0; 6]).is_err());
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let mut ws2 = ContactWorkspace::new(&model);
    let r = compute_contact_terms(&model, &mut data, &mut ws2, &[0.1; 7], &[f64::NAN; 7], tcp);
    assert!(matches!(r, Err(Error::NotFinite { what: "dq", .. })));
}

#[test]
fn force_impulse_map_round_trips_and_validates() {
    let wood = ImpactMaterial::wood();
    wood.validate().unwrap();
    assert_eq!(wood.restitution, 0.22);
    for f in [20.0, 25.0, 30.0] {
        for m in [0.5, 2.0] {
            let p = wood.impulse_for_force(f, m);
            assert!((wood.force_for_impulse(p, m) - f).abs() < 1e-12);
            assert!((p - f * wood.effective_duration).abs() < 1e-15);
        }
    }
    // A power-law map: the impulse solves its defining equation ‖F̂‖ = T(m, v(‖F̂‖)) F.
    let hertz = ImpactMaterial {
        mass_exponent: 0.4,
        speed_exponent: -0.2,
        reference_mass: 2.0,
        reference_speed: 0.05,
        ..wood
    };
    hertz.validate().unwrap();
    for (f, m) in [(20.0, 1.0), (30.0, 3.5), (5.0, 0.3)] {
        let p = hertz.impulse_for_force(f, m);
        let v = p / ((1.0 + hertz.restitution) * m);
        assert!(
            (p - hertz.duration(m, v) * f).abs() < 1e-12 * p,
            "{f} N, {m} kg"
        );
        assert!((hertz.force_for_impulse(p, m) - f).abs() < 1e-9 * f);
    }
    for bad in [
        ImpactMaterial {
            restitution: 1.5,
            ..wood
        },
        ImpactMaterial {
            effective_duration: 0.0,
            ..wood
        },
        ImpactMaterial {
            effective_duration: f64::NAN,
            ..wood
        },
        ImpactMaterial {
            speed_exponent: 1.0,
            ..wood
        },
        ImpactMaterial {
            reference_mass: 0.0,
            ..wood
        },
        ImpactMaterial {
            mass_exponent: f64::INFINITY,
            ..wood
        },
    ] {
        assert!(bad.validate().is_err());
    }
    let parsed: Result<ImpactMaterial, _> =
        serde_json::from_str(r#"{"restitution": 0.2, "effective_duration": 0.01, "typo": 1}"#);
    assert!(parsed.is_err(), "unknown fields are rejected");
}

/// Impulse / peak force of a point mass `m` hitting the contact law `force(δ, δ̇)` at speed `v`
/// (fine explicit integration until it lets go).
fn simulated_duration(m: f64, v: f64, force: impl Fn(f64, f64) -> f64) -> f64 {
    let (mut x, mut xd, mut impulse, mut peak) = (0.0_f64, v, 0.0, 0.0_f64);
    let h = 1e-7;
    loop {
        let f = force(x, xd).max(0.0);
        impulse += f * h;
        peak = peak.max(f);
        xd -= f / m * h;
        x += xd * h;
        if x <= 0.0 && xd < 0.0 {
            return impulse / peak;
        }
    }
}

#[test]
fn the_maps_exponents_are_those_of_the_contact_laws() {
    // The derivation in `ImpactMaterial`'s doc: T = impulse/peak ∝ m^½ for a linear spring-damper,
    // m^{2/5} v^{-1/5} for Hertz, checked by integrating each law (an oracle sharing no code).
    let linear = |x: f64, xd: f64| 2e4 * x + 20.0 * xd;
    let hertz = |x: f64, _: f64| 2e6 * x.max(0.0).powf(1.5);
    let slope = |t1: f64, t2: f64, r: f64| (t2 / t1).ln() / r.ln();
    let a_lin = slope(
        simulated_duration(1.0, 0.05, linear),
        simulated_duration(4.0, 0.05, linear),
        4.0,
    );
    let b_lin = slope(
        simulated_duration(1.0, 0.05, linear),
        simulated_duration(1.0, 0.2, linear),
        4.0,
    );
    let a_hz = slope(
        simulated_duration(1.0, 0.05, hertz),
        simulated_duration(4.0, 0.05, hertz),
        4.0,
    );
    let b_hz = slope(
        simulated_duration(1.0, 0.05, hertz),
        simulated_duration(1.0, 0.2, hertz),
        4.0,
    );
    // The linear law's damping makes √m only asymptotic (ζ ∝ 1/√m): within 0.05.
    assert!((a_lin - 0.5).abs() < 0.05, "linear: mass exponent {a_lin}");
    assert!(b_lin.abs() < 1e-3, "linear: speed exponent {b_lin}");
    assert!((a_hz - 0.4).abs() < 2e-3, "Hertz: mass exponent {a_hz}");
    assert!((b_hz + 0.2).abs() < 2e-3, "Hertz: speed exponent {b_hz}");
}
