//! The impact-load measure (beyond the paper, `tasks::impact_load`): its exact gradient against
//! central differences, and in closed loop with the built-in simulator it lowers the impact's own
//! joint torques per newton where Walker's measure does not have to.

mod common;

use nalgebra::{Matrix6xX, Vector3};
use preimpact::algorithm::{compute_mass_and_gravity, frame_jacobian};
use preimpact::control::{PayloadSpec, PreconfigurationMeasure, Scenario, ScheduledImpact};
use preimpact::sim::Table;
use preimpact::tasks::{impact_load, ImpactLoadWorkspace};
use preimpact::{sample_models, Data, Model};

fn load_at(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    n: &Vector3<f64>,
    ws: &mut ImpactLoadWorkspace,
) {
    let tool = model.frame_id(sample_models::PANDA_TCP).unwrap();
    compute_mass_and_gravity(model, data, q).unwrap();
    let mut j = Matrix6xX::zeros(model.nv);
    frame_jacobian(model, data, tool, &mut j).unwrap();
    impact_load(model, data, &j, tool, n, &model.effort_limit(), ws).unwrap();
}

#[test]
fn the_gradient_is_exact() {
    let model = Model::from_urdf_str(sample_models::PANDA_URDF).unwrap();
    let mut data = Data::new(&model);
    let mut ws = ImpactLoadWorkspace::new(&model);
    let n = Vector3::new(0.2, -0.1, 1.0).normalize();
    for q in [
        [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785],
        [0.4, 0.3, -0.5, -1.5, 0.7, 1.2, -0.3],
    ] {
        load_at(&model, &mut data, &q, &n, &mut ws);
        let (value, grad) = (ws.value, ws.grad.clone());
        assert!(value > 0.0);
        let h = 1e-6;
        for k in 0..7 {
            let (mut a, mut b) = (q, q);
            a[k] += h;
            b[k] -= h;
            load_at(&model, &mut data, &a, &n, &mut ws);
            let up = ws.value;
            load_at(&model, &mut data, &b, &n, &mut ws);
            let fd = (up - ws.value) / (2.0 * h);
            assert!(
                (fd - grad[k]).abs() < 1e-7 * (1.0 + value),
                "q{}: ∂ℓ = {} but central differences give {fd}",
                k + 1,
                grad[k]
            );
        }
    }
}

/// Mean over the contact's substeps (force > 5 N) of ℓ = ½ Σ (|J_vᵀ ẑ|_i / τ_max,i)² and of joint
/// 2's torque per newton, at the simulated q, with pre-configuration on from the start.
fn loads_at_contact(measure: PreconfigurationMeasure, beta: f64) -> (f64, f64) {
    let mut sc = Scenario {
        payload: Some(PayloadSpec {
            mass: 0.75,
            com: [0.0; 3],
            inertia: [[0.0; 3]; 3],
        }),
        schedule: vec![ScheduledImpact {
            t: 4.0,
            position: [0.5, 0.0, 0.1],
            normal: [0.0, 0.0, 1.0],
            force: 20.0,
            repetitions: 2,
        }],
        ..Scenario::default()
    };
    sc.preconfiguration.measure = measure;
    sc.preconfiguration.beta = beta;
    sc.preconfiguration.active = true;
    let dt = sc.control_period;
    let table = Table {
        height: 0.1,
        ..Table::default()
    };
    let q0 = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];
    let (mut ctl, mut sim) = common::closed_loop_rig(sc, 0.75, &q0, Some(table));
    let model = ctl.model().clone();
    let tool = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let limits = model.effort_limit();
    let mut check = Data::new(&model);
    let mut j = Matrix6xX::zeros(7);
    let (mut ell, mut j2, mut samples) = (0.0, 0.0, 0usize);
    for k in 0..14_000 {
        let t = k as f64 * dt;
        let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
        let tau = out.tau.clone();
        sim.advance(&tau, dt).unwrap();
        if sim.take_peak_force() > 5.0 {
            compute_mass_and_gravity(&model, &mut check, &sim.q).unwrap();
            frame_jacobian(&model, &check, tool, &mut j).unwrap();
            ell += (0..7)
                .map(|i| 0.5 * (j[(2, i)] / limits[i]).powi(2))
                .sum::<f64>();
            j2 += j[(2, 1)].abs();
            samples += 1;
        }
    }
    assert!(samples > 0, "no impact");
    (ell / samples as f64, j2 / samples as f64)
}

#[test]
fn the_impact_load_task_lowers_the_load_per_newton() {
    let none = loads_at_contact(PreconfigurationMeasure::Walker, 0.0);
    let load = loads_at_contact(PreconfigurationMeasure::ImpactLoad, 0.7);
    println!(
        "at contact: ℓ {:.4e} (β = 0) → {:.4e} (impact load, β = 0.7); joint 2 {:.4} → {:.4} N·m/N",
        none.0, load.0, none.1, load.1
    );
    // The wrist (joint 6, 12 N·m) carries the largest limit-weighted share and the self-motion
    // cannot change it with the tool's pose fixed: ℓ moves by a few per cent only.
    assert!(load.0 < 0.98 * none.0, "ℓ {} → {}", none.0, load.0);
    assert!(load.1 < none.1, "joint 2: {} → {}", none.1, load.1);
}
