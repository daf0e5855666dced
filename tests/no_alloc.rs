//! The real-time path allocates nothing: with a counting global allocator armed per thread, the
//! algorithms a torque controller calls every period (kinematics, Jacobians, M, g, RNEA, Cholesky
//! solve, friction, payload changes) perform zero heap allocations after a warm-up call; and the
//! counter does see an allocation made on purpose while armed.

mod alloc_counter;
use alloc_counter::allocations;

use nalgebra::{DVector, Matrix6xX, Vector3};
use preimpact::algorithm::{
    compute_mass_and_gravity, compute_mass_cholesky, coriolis_torque, forward_kinematics,
    frame_classical_acceleration_bias, frame_jacobian, frame_placement, mass_inverse_mul_mut,
    nonlinear_effects, rnea,
};
use preimpact::{sample_models, Data, GazFriction, Payload};
use std::hint::black_box;
use std::sync::atomic::{AtomicBool, Ordering};

#[test]
fn the_counter_sees_allocations() {
    assert_eq!(allocations(|| black_box(1 + 1)), 0);
    assert!(allocations(|| black_box(vec![0u8; 64])) >= 1);
    assert!(allocations(|| black_box(String::from("x").repeat(100))) >= 1);
    let mut v: Vec<u64> = Vec::with_capacity(1);
    v.push(1);
    assert!(
        allocations(|| {
            v.extend_from_slice(&[2; 64]);
            black_box(v.len())
        }) >= 1,
        "a reallocation counts"
    );
}

#[test]
fn other_threads_are_not_counted() {
    let stop = AtomicBool::new(false);
    let started = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            while !stop.load(Ordering::SeqCst) {
                black_box(vec![0u8; 64]);
                started.store(true, Ordering::SeqCst);
            }
        });
        while !started.load(Ordering::SeqCst) {
            std::hint::spin_loop();
        }
        let n = allocations(|| {
            for _ in 0..10_000 {
                black_box(started.load(Ordering::SeqCst));
            }
        });
        stop.store(true, Ordering::SeqCst);
        assert_eq!(n, 0, "allocations of another thread were counted");
    });
}

#[test]
fn real_time_path_does_not_allocate() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    let hand = model.frame_id("panda_hand").expect("hand frame");
    let friction = GazFriction::panda();
    let mut jac = Matrix6xX::zeros(model.nv);
    let mut x = DVector::from_element(model.nv, 1.0);
    let mut tau_f = vec![0.0; model.nv];
    let payload = Payload {
        mass: 0.75,
        com: Vector3::new(0.0, 0.01, 0.05),
        inertia_com: nalgebra::Matrix3::from_diagonal(&Vector3::new(1e-3, 1e-3, 2e-3)),
    };
    let qs = [
        [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0],
        [0.3, -0.4, 0.5, -1.8, 0.6, 1.9, -0.7],
        [-1.2, 1.1, -2.0, -0.5, 2.1, 0.4, 2.5],
    ];
    let v = [0.5, -0.4, 0.3, -0.6, 0.7, -0.8, 0.9];
    let a = [1.0, -2.0, 3.0, -1.0, 2.0, -3.0, 1.5];

    let mut period = |q: &[f64; 7]| {
        forward_kinematics(&model, &mut data, q).expect("fk");
        black_box(frame_placement(&model, &data, tcp));
        frame_jacobian(&model, &data, tcp, &mut jac).expect("jacobian");
        compute_mass_and_gravity(&model, &mut data, q).expect("M and g");
        compute_mass_cholesky(&mut data).expect("cholesky");
        x.fill(1.0);
        mass_inverse_mul_mut(&data, &mut x).expect("solve");
        rnea(&model, &mut data, q, &v, &a).expect("rnea");
        nonlinear_effects(&model, &mut data, q, &v).expect("nle");
        coriolis_torque(&model, &mut data, q, &v).expect("coriolis");
        black_box(frame_classical_acceleration_bias(&model, &mut data, q, &v, tcp).expect("bias"));
        friction.torque_into(&v, &mut tau_f).expect("friction");
        data.set_payload(&model, tcp, payload).expect("payload");
        data.set_payload(&model, hand, payload).expect("payload");
        compute_mass_and_gravity(&model, &mut data, q).expect("M and g");
        data.clear_payload(&model);
        black_box((&data.mass_matrix, &data.tau, &x, &tau_f));
    };

    period(&qs[0]); // warm-up
    for q in &qs {
        let n = allocations(|| period(q));
        assert_eq!(
            n, 0,
            "{n} heap allocations in one control period at q = {q:?}"
        );
    }
    // Not vacuous: the period computed something.
    assert!(data.mass_matrix.amax() > 0.0);
    assert!(x.iter().all(|x| x.is_finite()) && x.amax() > 0.0);
    assert!(tau_f.iter().any(|&t| t != 0.0));
}

#[test]
fn each_call_alone_does_not_allocate() {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    let friction = GazFriction::panda();
    let mut jac = Matrix6xX::zeros(model.nv);
    let mut x = DVector::from_element(model.nv, 1.0);
    let mut tau_f = vec![0.0; model.nv];
    let q = [0.3, -0.4, 0.5, -1.8, 0.6, 1.9, -0.7];
    let v = [0.5, -0.4, 0.3, -0.6, 0.7, -0.8, 0.9];
    let p = Payload::point_mass(1.5, Vector3::new(0.0, 0.0, 0.1));

    // Warm-up, so that anything lazily initialised on first use is not counted.
    compute_mass_and_gravity(&model, &mut data, &q).expect("M and g");
    compute_mass_cholesky(&mut data).expect("cholesky");

    let counts = [
        (
            "forward_kinematics",
            allocations(|| forward_kinematics(&model, &mut data, &q).expect("fk")),
        ),
        (
            "frame_jacobian",
            allocations(|| frame_jacobian(&model, &data, tcp, &mut jac).expect("J")),
        ),
        (
            "compute_mass_and_gravity",
            allocations(|| compute_mass_and_gravity(&model, &mut data, &q).expect("M, g")),
        ),
        (
            "compute_mass_cholesky",
            allocations(|| compute_mass_cholesky(&mut data).expect("L")),
        ),
        (
            "mass_inverse_mul_mut",
            allocations(|| mass_inverse_mul_mut(&data, &mut x).expect("solve")),
        ),
        (
            "rnea",
            allocations(|| rnea(&model, &mut data, &q, &v, &v).expect("rnea")),
        ),
        (
            "nonlinear_effects",
            allocations(|| nonlinear_effects(&model, &mut data, &q, &v).expect("nle")),
        ),
        (
            "coriolis_torque",
            allocations(|| coriolis_torque(&model, &mut data, &q, &v).expect("C")),
        ),
        (
            "frame_classical_acceleration_bias",
            allocations(|| {
                frame_classical_acceleration_bias(&model, &mut data, &q, &v, tcp).expect("bias")
            }),
        ),
        (
            "GazFriction::torque_into",
            allocations(|| friction.torque_into(&v, &mut tau_f).expect("f")),
        ),
        (
            "Data::set_payload",
            allocations(|| data.set_payload(&model, tcp, p).expect("payload")),
        ),
        (
            "Data::clear_payload",
            allocations(|| data.clear_payload(&model)),
        ),
    ];
    for (name, n) in counts {
        assert_eq!(n, 0, "{name} made {n} heap allocations");
    }
}

#[test]
fn impact_physics_does_not_allocate() {
    use preimpact::algorithm::{frame_jacobian_derivative, mass_matrix_derivative};
    use preimpact::impact::{
        approach_speed_for_impulse, compute_contact_terms, impact_measure, impact_measure_at,
        impulse, impulse_with_friction, velocity_jump_into, ContactWorkspace, MeasureWorkspace,
    };
    use preimpact::tasks::write_impact_measure_rows;
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    let mut cws = ContactWorkspace::new(&model);
    let mut mws = MeasureWorkspace::new(&model);
    let mut dm = nalgebra::DMatrix::zeros(model.nv, model.nv);
    let mut dj = Matrix6xX::zeros(model.nv);
    let mut a = nalgebra::DMatrix::zeros(1, model.nv);
    let mut b = DVector::zeros(1);
    let mut jump = [0.0; 7];
    let q = [0.3, -0.4, 0.5, -1.8, 0.6, 1.9, -0.7];
    let v = [0.0, 0.1, 0.0, -0.1, 0.0, 0.05, 0.0];
    let n = Vector3::new(0.0, 0.0, 1.0);
    // Warm-up.
    compute_contact_terms(&model, &mut data, &mut cws, &q, &v, tcp).expect("terms");
    impact_measure_at(&model, &mut data, &mut mws, &q, tcp).expect("w");

    let mut terms = compute_contact_terms(&model, &mut data, &mut cws, &q, &v, tcp).expect("terms");
    let mut imp = impulse(&terms, &n, 0.22).expect("impulse");
    let counts = [
        (
            "compute_contact_terms",
            allocations(|| {
                terms =
                    compute_contact_terms(&model, &mut data, &mut cws, &q, &v, tcp).expect("terms")
            }),
        ),
        (
            "impulse",
            allocations(|| imp = impulse(&terms, &n, 0.22).expect("impulse")),
        ),
        (
            "impulse_with_friction",
            allocations(|| imp = impulse_with_friction(&terms, &n, 0.22, 0.5).expect("impulse")),
        ),
        (
            "velocity_jump_into",
            allocations(|| velocity_jump_into(&cws, &imp, &mut jump).expect("jump")),
        ),
        (
            "approach_speed_for_impulse",
            allocations(|| {
                black_box(approach_speed_for_impulse(&terms, &n, 0.22, 0.5, 0.2).expect("speed"))
            }),
        ),
        (
            "impact_measure_at",
            allocations(|| impact_measure_at(&model, &mut data, &mut mws, &q, tcp).expect("w")),
        ),
        (
            "impact_measure",
            allocations(|| impact_measure(&model, &data, &mut mws, tcp).expect("w")),
        ),
        (
            "mass_matrix_derivative",
            allocations(|| mass_matrix_derivative(&model, &data, 2, &mut dm).expect("dM")),
        ),
        (
            "frame_jacobian_derivative",
            allocations(|| frame_jacobian_derivative(&model, &data, tcp, 2, &mut dj).expect("dJ")),
        ),
        (
            "write_impact_measure_rows",
            allocations(|| {
                write_impact_measure_rows(&mut a, &mut b, 0, mws.w, &mws.grad, 1e-3, 0.7)
            }),
        ),
    ];
    for (name, n_alloc) in counts {
        assert_eq!(n_alloc, 0, "{name} made {n_alloc} heap allocations");
    }
    assert!(mws.w > 0.0 && mws.grad.amax() > 0.0 && jump.iter().any(|&x| x != 0.0));
}
