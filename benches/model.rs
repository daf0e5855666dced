//! The model terms a torque controller needs each period, for the Panda's TCP frame:
//! forward kinematics + frame Jacobian + M(q) + g(q). Goal ≤ 2 µs, allocation-free.
//!
//! `cargo bench --bench model` prints divan's table, then per-call percentiles (p50, p99) of the
//! set and of each part, measured in batches of 64 calls after a warm-up.

use nalgebra::Matrix6xX;
use preimpact::algorithm::{compute_mass_and_gravity, frame_jacobian, frame_placement, rnea};
use preimpact::{sample_models, Data, Model};
use std::hint::black_box;
use std::time::Instant;

fn main() {
    divan::main();
    percentiles();
}

struct Fixture {
    model: Model,
    data: Data,
    frame: usize,
    jac: Matrix6xX<f64>,
    q: Vec<Vec<f64>>,
}

fn fixture() -> Fixture {
    let model = sample_models::panda();
    let data = Data::new(&model);
    let frame = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    // Deterministic configurations spread over the joint ranges.
    let q = (0..64)
        .map(|k| {
            model
                .joints
                .iter()
                .enumerate()
                .map(|(i, j)| {
                    let s = ((k * 7 + i * 13) % 64) as f64 / 63.0;
                    j.limits.lower + s * (j.limits.upper - j.limits.lower)
                })
                .collect()
        })
        .collect();
    Fixture {
        jac: Matrix6xX::zeros(model.nv),
        model,
        data,
        frame,
        q,
    }
}

fn model_terms(f: &mut Fixture, k: usize) {
    let q = &f.q[k % f.q.len()];
    compute_mass_and_gravity(&f.model, &mut f.data, black_box(q)).expect("valid q");
    black_box(frame_placement(&f.model, &f.data, f.frame));
    frame_jacobian(&f.model, &f.data, f.frame, &mut f.jac).expect("valid frame");
    black_box(&f.jac);
    black_box(&f.data.mass_matrix);
}

#[divan::bench]
fn fk_jacobian_mass_gravity(b: divan::Bencher) {
    let mut f = fixture();
    let mut k = 0;
    b.bench_local(|| {
        k += 1;
        model_terms(&mut f, k)
    });
}

#[divan::bench]
fn rnea_full(b: divan::Bencher) {
    let mut f = fixture();
    let v = vec![0.3; 7];
    let a = vec![-0.5; 7];
    let mut k = 0;
    b.bench_local(|| {
        k += 1;
        let q = &f.q[k % 64];
        rnea(&f.model, &mut f.data, black_box(q), &v, &a).expect("valid state");
        black_box(&f.data.tau);
    });
}

/// Per-call time percentiles over batches, printed as one line per case.
fn percentiles() {
    const BATCH: usize = 64;
    const SAMPLES: usize = 20_000;
    let mut f = fixture();
    let mut times = Vec::with_capacity(SAMPLES);
    let mut run = |name: &str, f: &mut Fixture, op: &dyn Fn(&mut Fixture, usize)| {
        for k in 0..2000 {
            op(f, k);
        }
        times.clear();
        for s in 0..SAMPLES {
            let t0 = Instant::now();
            for k in 0..BATCH {
                op(f, s * BATCH + k);
            }
            times.push(t0.elapsed().as_secs_f64() * 1e9 / BATCH as f64);
        }
        times.sort_by(f64::total_cmp);
        let p = |x: f64| times[((times.len() - 1) as f64 * x) as usize];
        println!(
            "{name:<28} p50 {:>8.1} ns   p99 {:>8.1} ns   min {:>8.1} ns  (per call, batches of {BATCH})",
            p(0.5),
            p(0.99),
            times[0]
        );
    };
    println!("\npercentiles:");
    run("fk+J+M+g (TCP)", &mut f, &|f, k| model_terms(f, k));
    run("forward_kinematics", &mut f, &|f, k| {
        let q = &f.q[k % 64];
        preimpact::algorithm::forward_kinematics(&f.model, &mut f.data, black_box(q))
            .expect("valid q");
    });
    run("frame_jacobian", &mut f, &|f, _| {
        frame_jacobian(&f.model, &f.data, f.frame, &mut f.jac).expect("valid frame");
        black_box(&f.jac);
    });
    run("rnea(q, v, a)", &mut f, &|f, k| {
        let q = &f.q[k % 64];
        rnea(&f.model, &mut f.data, black_box(q), &[0.3; 7], &[-0.5; 7]).expect("valid state");
    });
}
