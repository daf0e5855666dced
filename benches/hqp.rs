//! The Panda-shaped 2-level HQP of the controller, solved by the dense null-space cascade
//! (`DenseHqp`) and by the literal eq. 1 reference (`ClarabelHqp`) in the same run.
//!
//! Level 1: the Panda's 6 × 7 TCP Jacobian at 64 fixed configurations, with a desired twist that
//! often needs more than the joint velocity limits (box bounds ±v_max), so bounds are active;
//! level 2: 1–8 fixed random rows (cycled). Goal: DenseHqp p50 ≤ 5 µs.
//!
//! `cargo bench --bench hqp` prints p50/p99/min per call for both, measured in batches after a
//! warm-up, and the ratio of the medians.

use nalgebra::{DMatrix, DVector, Matrix6xX};
use preimpact::algorithm::{forward_kinematics, frame_jacobian};
use preimpact::hqp::{ClarabelHqp, DenseHqp, HqpProblem, HqpSettings, LevelStatus};
use preimpact::{sample_models, Data};
use std::hint::black_box;
use support::percentiles;

mod support;

fn main() {
    let problems = fixtures();
    let settings = HqpSettings::default();
    println!(
        "\nPanda 2-level HQP ({} fixed problems, level 2 with 1–8 rows):",
        problems.len()
    );
    for (label, sizes) in [("1", 1..=1), ("8", 8..=8), ("1-8", 1..=8)] {
        let set: Vec<&HqpProblem> = problems
            .iter()
            .filter(|p| sizes.contains(&p.levels[1].a.nrows()))
            .collect();
        // One solver per structure, as a controller holds one.
        let mut dense: Vec<DenseHqp> = (0..=8)
            .map(|m| {
                let p = HqpProblem::new(7, &[6, m.max(1)], 0, 0).expect("structure");
                DenseHqp::new(&p, settings).expect("structure")
            })
            .collect();
        let mut active = 0.0;
        let mut iters = [0.0; 2];
        for p in &set {
            let s = dense[p.levels[1].a.nrows()].solve(p).expect("valid");
            for (it, &n) in iters.iter_mut().zip(&s.iterations) {
                *it += n as f64 / set.len() as f64;
            }
            assert!(s.all_optimal(), "{:?}", s.status);
            let c = &p.constraints;
            active += (0..7)
                .filter(|&i| {
                    (s.chi[i] - c.lower[i]).abs() < 1e-9 || (s.chi[i] - c.upper[i]).abs() < 1e-9
                })
                .count() as f64
                / set.len() as f64;
        }
        println!(
            "  level 2 with {label} row(s): {active:.2} bounds active, {:.2} + {:.2} active-set iterations on average",
            iters[0], iters[1]
        );
        let (d50, _) = percentiles(&format!("DenseHqp    (m2 = {label})"), 64, 20_000, |k| {
            let p = set[k % set.len()];
            let d = &mut dense[p.levels[1].a.nrows()];
            black_box(&d.solve(black_box(p)).expect("valid").chi);
        });
        let mut clar: Vec<ClarabelHqp> = (0..=8)
            .map(|m| {
                let p = HqpProblem::new(7, &[6, m.max(1)], 0, 0).expect("structure");
                ClarabelHqp::new(&p, settings).expect("structure")
            })
            .collect();
        for p in &set {
            let s = clar[p.levels[1].a.nrows()].solve(p).expect("valid");
            assert!(s.status.iter().all(|s| *s == LevelStatus::Optimal));
        }
        let (c50, _) = percentiles(&format!("ClarabelHqp (m2 = {label})"), 4, 2_000, |k| {
            let p = set[k % set.len()];
            let c = &mut clar[p.levels[1].a.nrows()];
            black_box(&c.solve(black_box(p)).expect("valid").chi);
        });
        println!("  ratio Clarabel / dense (p50): {:.1}×", c50 / d50);
    }
}

/// SplitMix64, so that the fixtures are the same on every run.
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn sym(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }
}

/// 64 Panda problems per level-2 size in 1..=8: J(q) at configurations spread over the joint
/// ranges, a desired twist `J q̇_d` with `q̇_d` up to 1.6 × the velocity limits (so that bounds
/// are often active), box ±v_max; level 2 rows random.
fn fixtures() -> Vec<HqpProblem> {
    let model = sample_models::panda();
    let mut data = Data::new(&model);
    let tcp = model.frame_id(sample_models::PANDA_TCP).expect("TCP frame");
    let mut jac = Matrix6xX::zeros(model.nv);
    let mut rng = Rng(2024);
    let mut out = Vec::new();
    for m2 in 1..=8 {
        for _ in 0..64 {
            let q: Vec<f64> = model
                .joints
                .iter()
                .map(|j| {
                    let (l, u) = (j.limits.lower, j.limits.upper);
                    l + (0.1 + 0.8 * rng.unit()) * (u - l)
                })
                .collect();
            forward_kinematics(&model, &mut data, &q).expect("valid q");
            frame_jacobian(&model, &data, tcp, &mut jac).expect("valid frame");
            let mut p = HqpProblem::new(7, &[6, m2], 0, 0).expect("structure");
            let vmax: Vec<f64> = model.joints.iter().map(|j| j.limits.velocity).collect();
            let qd = DVector::from_fn(7, |i, _| 1.6 * vmax[i] * rng.sym());
            p.levels[0].a = DMatrix::from_column_slice(6, 7, jac.as_slice());
            p.levels[0].b = &p.levels[0].a * qd;
            p.levels[1].a = DMatrix::from_fn(m2, 7, |_, _| rng.sym());
            p.levels[1].b = DVector::from_fn(m2, |_, _| rng.sym());
            for (i, v) in vmax.iter().enumerate() {
                p.constraints.lower[i] = -v;
                p.constraints.upper[i] = *v;
            }
            out.push(p);
        }
    }
    out
}
