//! The impact with Coulomb friction (`NormalMass`): μ = 0 is eq. 10 exactly; for every μ the
//! impulse obeys eq. 6 along n̂ and stays in the friction cone; a sticking impact leaves no
//! tangential velocity (checked through the joint-space jump of eq. 8, not through Ω) and has the
//! normal mass n̂ᵀΩ⁻¹n̂; the normal mass grows monotonically with μ between the two limits; bad
//! friction coefficients are errors.

mod common;

use nalgebra::{DMatrix, DVector, Vector3};
use preimpact::impact::{
    approach_speed_for_impulse, compute_contact_terms, impulse, impulse_with_friction,
    normal_effective_mass, velocity_jump_into, ContactTerms, ContactWorkspace, ImpactMaterial,
};
use preimpact::{sample_models, Data, Error, Model};
use proptest::prelude::*;

fn postures(model: &Model) -> impl Strategy<Value = (Vec<f64>, [f64; 3])> {
    let q: Vec<_> = model
        .joints
        .iter()
        .map(|j| j.limits.lower..j.limits.upper)
        .collect();
    (q, [-1.0..1.0f64, -1.0..1.0f64, 0.1..1.0f64])
}

/// Ω at q and a joint velocity whose contact-point velocity is `−speed n̂` (the planner's approach
/// along the normal), with the workspace of that evaluation.
fn approach(
    model: &Model,
    q: &[f64],
    n: &Vector3<f64>,
    speed: f64,
) -> (ContactTerms, ContactWorkspace, Vec<f64>, DMatrix<f64>) {
    let tcp = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let mut data = Data::new(model);
    let mut ws = ContactWorkspace::new(model);
    let t0 = compute_contact_terms(model, &mut data, &mut ws, q, &[0.0; 7], tcp).unwrap();
    // q̇ = J_v⁺ (−speed n̂): minimum-norm joint velocity with that contact-point velocity.
    let jv = DMatrix::from_iterator(3, 7, ws.jacobian.fixed_rows::<3>(0).iter().copied());
    let target = DVector::from_iterator(3, (-speed * n).iter().copied());
    let dq = jv.clone().pseudo_inverse(1e-12).unwrap() * target;
    let dq: Vec<f64> = dq.iter().copied().collect();
    let terms = compute_contact_terms(model, &mut data, &mut ws, q, &dq, tcp).unwrap();
    assert!((terms.omega - t0.omega).amax() == 0.0);
    (terms, ws, dq, jv)
}

proptest! {
    #![proptest_config(common::proptest_cases(128))]

    #[test]
    fn friction_keeps_eq_6_and_the_cone_and_sticking_stops_the_slip(
        (q, n) in postures(&sample_models::panda()),
        e in 0.0f64..=1.0,
        mu in 0.0f64..3.0,
    ) {
        let model = sample_models::panda();
        let n = Vector3::from(n).normalize();
        let (terms, ws, dq, jv) = approach(&model, &q, &n, 0.02);
        prop_assert!((terms.velocity + 0.02 * n).amax() < 1e-9);
        let imp = impulse_with_friction(&terms, &n, e, mu).unwrap();
        let nm = normal_effective_mass(&terms, &n, mu).unwrap();
        prop_assert!(imp.approaching && imp.magnitude > 0.0);
        let f = imp.direction - n;
        prop_assert!(f.dot(&n).abs() < 1e-9, "the friction part is tangential");
        prop_assert!(f.norm() <= mu * (1.0 + 1e-12) + 1e-15, "inside the cone: ‖f‖ = {} > μ = {mu}", f.norm());
        // The contact point's velocity after the jump of eq. 8, through the joints.
        let mut jump = vec![0.0; 7];
        velocity_jump_into(&ws, &imp, &mut jump).unwrap();
        let dq_after = DVector::from_iterator(7, dq.iter().zip(&jump).map(|(a, b)| a + b));
        let v_after = &jv * dq_after;
        let v_after = Vector3::new(v_after[0], v_after[1], v_after[2]);
        // Eq. 6 along n̂, whatever μ.
        prop_assert!((v_after.dot(&n) - e * 0.02).abs() < 1e-9 * (1.0 + imp.magnitude));
        let slip = v_after - n * v_after.dot(&n);
        let lambda = terms.omega.try_inverse().unwrap();
        let m_free = 1.0 / n.dot(&(terms.omega * n));
        let m_stick = n.dot(&(lambda * n));
        if nm.sticking {
            prop_assert!(slip.norm() < 1e-9, "a sticking impact leaves slip {}", slip.norm());
            prop_assert!((nm.mass - m_stick).abs() < 1e-9 * m_stick);
        } else {
            prop_assert!(mu == 0.0 || (f.norm() - mu).abs() < 1e-12 * mu, "sliding is on the cone");
        }
        prop_assert!(nm.mass >= m_free * (1.0 - 1e-12) && nm.mass <= m_stick * (1.0 + 1e-12));
        prop_assert!((imp.magnitude + (1.0 + e) * imp.normal_velocity * nm.mass).abs() < 1e-12 * imp.magnitude);
        // Eq. 10 inverted with the same μ gives back the approach speed.
        let speed = approach_speed_for_impulse(&terms, &n, e, mu, imp.magnitude).unwrap();
        prop_assert!((speed + imp.normal_velocity).abs() < 1e-12);
    }

    #[test]
    fn the_normal_mass_grows_with_friction_from_eq_10_to_sticking(
        (q, n) in postures(&sample_models::panda()),
        mu in 0.0f64..2.0,
        dmu in 0.0f64..1.0,
    ) {
        let model = sample_models::panda();
        let n = Vector3::from(n).normalize();
        let (terms, _, _, _) = approach(&model, &q, &n, 0.01);
        let lo = normal_effective_mass(&terms, &n, mu).unwrap();
        let hi = normal_effective_mass(&terms, &n, mu + dmu).unwrap();
        prop_assert!(hi.mass >= lo.mass * (1.0 - 1e-12));
        // μ = 0 is eq. 10 (to rounding: n̂ is normalised again inside).
        let free = normal_effective_mass(&terms, &n, 0.0).unwrap();
        let eq10 = 1.0 / n.dot(&(terms.omega * n));
        prop_assert!((free.mass - eq10).abs() <= 1e-14 * eq10);
        prop_assert_eq!(impulse_with_friction(&terms, &n, 0.3, 0.0).unwrap(), impulse(&terms, &n, 0.3).unwrap());
        // Continuity where sliding turns into sticking: at μ = ‖f_s‖ both give n̂ᵀΩ⁻¹n̂.
        let stick = normal_effective_mass(&terms, &n, 1e6).unwrap();
        prop_assert!(stick.sticking);
        let edge = stick.friction_ratio.norm();
        let below = normal_effective_mass(&terms, &n, edge * (1.0 - 1e-9)).unwrap();
        prop_assert!(!below.sticking || edge == 0.0);
        prop_assert!((below.mass - stick.mass).abs() < 1e-6 * stick.mass);
    }
}

#[test]
fn bad_friction_is_an_error() {
    let model = sample_models::panda();
    let q = [0.2, -0.5, 0.1, -2.1, 0.3, 1.7, 0.6];
    let (terms, _, _, _) = approach(&model, &q, &Vector3::z(), 0.01);
    for mu in [-0.1, f64::NAN, f64::INFINITY] {
        for r in [
            normal_effective_mass(&terms, &Vector3::z(), mu).map(|m| m.mass),
            impulse_with_friction(&terms, &Vector3::z(), 0.2, mu).map(|i| i.magnitude),
            approach_speed_for_impulse(&terms, &Vector3::z(), 0.2, mu, 0.1),
        ] {
            assert!(
                matches!(
                    r,
                    Err(Error::OutOfRange {
                        what: "friction coefficient",
                        ..
                    })
                ),
                "μ = {mu}: {r:?}"
            );
        }
        let m = ImpactMaterial {
            friction: mu,
            ..ImpactMaterial::wood()
        };
        assert!(m.validate().is_err(), "μ = {mu}");
    }
}
