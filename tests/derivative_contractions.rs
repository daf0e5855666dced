//! The all-k contractions `⟨∂M/∂q_k, P⟩` and `⟨∂J/∂q_k, T⟩` (one O(n²) pass, what the impact
//! measure's gradient uses) and the kinetic energy's gradient `½ q̇ᵀ ∂M/∂q_k q̇` (O(n), the
//! momentum observer's `Cᵀq̇`) against the per-k ones (checked against finite differences in
//! `tests/impact_measure.rs`), on the Panda and on a branched tree with revolute joints about
//! other axes than z and a prismatic joint, so that every case of the tree walk is exercised.

use nalgebra::{DMatrix, Matrix6xX};
use preimpact::algorithm::{
    compute_mass_and_gravity, frame_jacobian_derivative_dot, frame_jacobian_derivative_dot_into,
    kinetic_energy_gradient_into, mass_matrix_derivative_dot, mass_matrix_derivative_dot_into,
};
use preimpact::spatial::{Force, Motion};
use preimpact::{sample_models, Data, Model};
use proptest::prelude::*;

fn link(name: &str, mass: f64, com: &str) -> String {
    format!(
        r#"<link name="{name}"><inertial><origin xyz="{com}" rpy="0.1 -0.2 0.3"/><mass value="{mass}"/>
        <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="-0.002" izz="0.03"/></inertial></link>"#
    )
}

fn joint(
    name: &str,
    ty: &str,
    parent: &str,
    child: &str,
    xyz: &str,
    rpy: &str,
    axis: &str,
) -> String {
    format!(
        r#"<joint name="{name}" type="{ty}"><origin xyz="{xyz}" rpy="{rpy}"/><parent link="{parent}"/>
        <child link="{child}"/><axis xyz="{axis}"/><limit lower="-2" upper="2" effort="10" velocity="1"/></joint>"#
    )
}

/// base → a (z) → b (y) → c (x, y mixed) and a → d (prismatic) → e (z): two branches off `a`.
fn tree() -> Model {
    let xml = format!(
        "<robot name=\"tree\">{}</robot>",
        [
            link("base", 1.0, "0 0 0"),
            link("a", 2.0, "0.05 0 0.1"),
            link("b", 1.5, "0 0.1 0.05"),
            link("c", 0.7, "0.1 0.02 0"),
            link("d", 1.1, "0 0 0.2"),
            link("e", 0.4, "0.03 0.03 0.03"),
            joint("ja", "revolute", "base", "a", "0 0 0.3", "0 0 0", "0 0 1"),
            joint("jb", "revolute", "a", "b", "0.1 0 0.2", "0.3 0 0", "0 1 0"),
            joint(
                "jc",
                "revolute",
                "b",
                "c",
                "0 0.2 0",
                "0 0.4 -0.2",
                "0.6 0.8 0"
            ),
            joint("jd", "prismatic", "a", "d", "0 0.1 0.1", "0 0 0.5", "1 0 0"),
            joint("je", "revolute", "d", "e", "0 0 0.2", "0.2 0.1 0", "0 0 1"),
        ]
        .concat()
    );
    Model::from_urdf_str(&xml).expect("tree URDF")
}

fn check(model: &Model, frame: usize, q: &[f64], seed: &[f64]) -> Result<(), TestCaseError> {
    let n = model.nv;
    let mut data = Data::new(model);
    compute_mass_and_gravity(model, &mut data, q).unwrap();
    let at = |i: usize| seed[i % seed.len()] * (1.0 + (i as f64).sin());
    let p = DMatrix::from_fn(n, n, |i, j| at(i * n + j));
    let t = Matrix6xX::from_fn(n, |i, j| at(7 + i * n + j));
    let (mut dm, mut dj) = (vec![0.0; n], vec![0.0; n]);
    mass_matrix_derivative_dot_into(model, &data, &p, &mut dm).unwrap();
    frame_jacobian_derivative_dot_into(model, &data, frame, &t, &mut dj).unwrap();
    // The kinetic energy's gradient is the contraction with P = ½ q̇ q̇ᵀ.
    let dq: Vec<f64> = (0..n).map(|i| 2.0 * at(3 + i)).collect();
    let half_dqdq = DMatrix::from_fn(n, n, |i, j| 0.5 * dq[i] * dq[j]);
    let (mut v, mut h, mut dt) = (
        vec![Motion::zero(); n],
        vec![Force::zero(); n],
        vec![0.0; n],
    );
    kinetic_energy_gradient_into(model, &data, &dq, &mut v, &mut h, &mut dt).unwrap();
    for k in 0..n {
        let e = mass_matrix_derivative_dot(model, &data, k, &half_dqdq).unwrap();
        prop_assert!(
            (dt[k] - e).abs() <= 1e-12 * (1.0 + e.abs()),
            "dT k={} {} vs {}",
            k,
            dt[k],
            e
        );
        let m = mass_matrix_derivative_dot(model, &data, k, &p).unwrap();
        let j = frame_jacobian_derivative_dot(model, &data, frame, k, &t).unwrap();
        prop_assert!(
            (dm[k] - m).abs() <= 1e-12 * (1.0 + m.abs()),
            "dM k={} {} vs {}",
            k,
            dm[k],
            m
        );
        prop_assert!(
            (dj[k] - j).abs() <= 1e-12 * (1.0 + j.abs()),
            "dJ k={} {} vs {}",
            k,
            dj[k],
            j
        );
    }
    Ok(())
}

proptest! {
    #[test]
    fn panda_contractions_equal_per_joint_ones(
        q in proptest::collection::vec(-2.0f64..2.0, 7),
        seed in proptest::collection::vec(-1.0f64..1.0, 11),
    ) {
        let model = sample_models::panda();
        let frame = model.frame_id(sample_models::PANDA_TCP).unwrap();
        check(&model, frame, &q, &seed)?;
    }

    #[test]
    fn tree_contractions_equal_per_joint_ones(
        q in proptest::collection::vec(-1.5f64..1.5, 5),
        seed in proptest::collection::vec(-1.0f64..1.0, 11),
    ) {
        let model = tree();
        for tip in ["c", "e", "a", "base"] {
            let frame = model.frame_id(tip).unwrap();
            check(&model, frame, &q, &seed)?;
        }
    }
}
