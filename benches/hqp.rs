//! The Panda-shaped 2-level HQP of the controller, solved by the dense null-space cascade
//! (`DenseHqp`) and by the literal eq. 1 reference (`ClarabelHqp`) in the same run.
//!
//! Level 1: the Panda's 6 × 7 TCP Jacobian at 64 fixed configurations, with a desired twist that
//! often needs more than the joint velocity limits (box bounds ±v_max), so bounds are active;
//! level 2: 1–8 fixed random rows (cycled). Goal: DenseHqp p50 ≤ 5 µs.
//!
//! `cargo bench --bench hqp` prints p50/p99/min per call for both, measured in batches after a
//! warm-up, and the ratio of the medians.
//!
//! Then the **scaling** section (issue 15): the engine beyond the Panda's size. Seeded random
//! strict 3-level problems with n ∈ {7, 14, 30, 60, 120} variables, level rows n/2, n/3 and n/2
//! (level 3 over-determines what is left, so χ is unique and every method can be compared on
//! it), n/4 general rows and box bounds, targets beyond the bounds so that a realistic share
//! of bounds and rows is active at the optimum (printed). For each n: p50/p99 of the dense
//! path with today's kernels and with faer's (both forced, to show the crossover), Clarabel
//! with QDLDL and with faer's sparse LDLᵀ; then the log-log slope of p50 against n. Every
//! method's χ is checked against the dense native one, so the benchmark fails if they disagree.

use nalgebra::{DMatrix, DVector, Matrix6xX};
use preimpact::algorithm::{forward_kinematics, frame_jacobian};
use preimpact::hqp::{
    ClarabelHqp, DenseHqp, DenseKernels, HqpProblem, HqpSettings, KktSolver, LevelStatus,
    FAER_MIN_VARIABLES,
};
use preimpact::{sample_models, Data};
use std::hint::black_box;
use support::{percentiles, percentiles_after};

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
    scaling(settings);
}

/// Sizes of the scaling section.
const SIZES: [usize; 5] = [7, 14, 30, 60, 120];

/// The scaling table and the log-log slopes (see the module docs).
fn scaling(settings: HqpSettings) {
    // Level 1 alone can have up to n active constraints: room for that many active-set steps.
    let settings = HqpSettings {
        max_iterations: 1_000,
        ..settings
    };
    println!(
        "\nScaling: random strict 3-level problems (rows n/2, n/3, n/2; n/4 general rows; box), \
         p50/p99 per solve in µs (single solves, cycling through the problems); max_iterations 1000; \
         Auto uses faer from n = {FAER_MIN_VARIABLES}:"
    );
    println!(
        "{:>4} {:>5} {:>9} | {:>19} | {:>19} | {:>19} | {:>19}",
        "n", "rows", "active", "dense native", "dense faer", "Clarabel QDLDL", "Clarabel faer"
    );
    let mut p50 = [[0.0; 4]; SIZES.len()];
    for (row, &n) in SIZES.iter().enumerate() {
        let problems: Vec<HqpProblem> = {
            let mut rng = Rng(15 + n as u64);
            (0..if n <= 30 { 16 } else { 8 })
                .map(|_| scaled_problem(&mut rng, n))
                .collect()
        };
        let mut native = DenseHqp::with_kernels(&problems[0], settings, DenseKernels::Native)
            .expect("structure");
        let mut faer =
            DenseHqp::with_kernels(&problems[0], settings, DenseKernels::Faer).expect("structure");
        let mut qdldl = ClarabelHqp::with_kkt_solver(&problems[0], settings, KktSolver::Qdldl)
            .expect("structure");
        let mut cfaer = ClarabelHqp::with_kkt_solver(&problems[0], settings, KktSolver::Faer)
            .expect("structure");
        let (mut bounds, mut general) = (0.0, 0.0);
        let mut failed = [0usize; 2];
        for p in &problems {
            let s = native.solve(p).expect("valid").clone();
            assert!(s.all_optimal(), "n = {n}: {:?}", s.status);
            assert_eq!(native.free_dimension(), 0, "n = {n}: χ not unique");
            let scale = 1.0 + s.chi.amax();
            let gap = (&faer.solve(p).expect("valid").chi - &s.chi).amax();
            assert!(gap <= 1e-8 * scale, "n = {n}: dense faer off by {gap:e}");
            for (f, (name, c)) in [("QDLDL", &mut qdldl), ("faer", &mut cfaer)]
                .into_iter()
                .enumerate()
            {
                let sc = c.solve(p).expect("valid");
                // Clarabel can stop short (iteration limit, almost-infeasible) on the larger
                // degenerate levels: counted and printed, not compared.
                if !sc.status.iter().all(|s| *s == LevelStatus::Optimal) {
                    failed[f] += 1;
                    continue;
                }
                let gap = (&sc.chi - &s.chi).amax();
                assert!(
                    gap <= 1e-5 * scale,
                    "n = {n}: Clarabel {name} off by {gap:e}"
                );
            }
            let c = &p.constraints;
            let near = |v: f64, b: f64| (v - b).abs() <= 1e-9 * (1.0 + b.abs());
            bounds += (0..n)
                .filter(|&i| near(s.chi[i], c.lower[i]) || near(s.chi[i], c.upper[i]))
                .count() as f64;
            let cx = &c.c * &s.chi;
            general += (0..cx.len())
                .filter(|&j| near(cx[j], c.c_lower[j]) || near(cx[j], c.c_upper[j]))
                .count() as f64;
        }
        let count = problems.len() as f64;
        let rows: usize = problems[0].levels.iter().map(|l| l.a.nrows()).sum();
        let quiet = |name: &str| format!("  n = {n:>3} {name}");
        // Samples (single solves) shrink with n so that the whole section stays near a minute;
        // every method sees the problems in the same order.
        let dense_samples = (2_000_000 / (n * n * n)).clamp(16, 2_000);
        let clar_samples = (100_000 / (n * n * n)).clamp(8, 300);
        let time = |name: &str, samples: usize, f: &mut dyn FnMut(&HqpProblem)| {
            let warm_up = problems.len();
            percentiles_after(&quiet(name), warm_up, 1, samples, |k| {
                f(&problems[k % problems.len()])
            })
        };
        let t = [
            time("dense native", dense_samples, &mut |p| {
                black_box(&native.solve(black_box(p)).expect("valid").chi);
            }),
            time("dense faer", dense_samples, &mut |p| {
                black_box(&faer.solve(black_box(p)).expect("valid").chi);
            }),
            time("Clarabel QDLDL", clar_samples, &mut |p| {
                black_box(&qdldl.solve(black_box(p)).expect("valid").chi);
            }),
            time("Clarabel faer", clar_samples, &mut |p| {
                black_box(&cfaer.solve(black_box(p)).expect("valid").chi);
            }),
        ];
        println!(
            "{n:>4} {rows:>5} {:>4.1}+{:<4.1} | {}   (Clarabel not optimal on {} / {} of {})",
            bounds / count,
            general / count,
            t.iter()
                .map(|(a, b)| format!("{a:>8.1} / {b:>8.1}"))
                .collect::<Vec<_>>()
                .join(" | "),
            failed[0],
            failed[1],
            problems.len()
        );
        for (dst, (a, _)) in p50[row].iter_mut().zip(t) {
            *dst = a;
        }
    }
    // Least-squares slope of log p50 against log n.
    let names = [
        "dense native",
        "dense faer",
        "Clarabel QDLDL",
        "Clarabel faer",
    ];
    let x: Vec<f64> = SIZES.iter().map(|&n| (n as f64).ln()).collect();
    let xm = x.iter().sum::<f64>() / x.len() as f64;
    for (m, name) in names.iter().enumerate() {
        let y: Vec<f64> = p50.iter().map(|r| r[m].ln()).collect();
        let ym = y.iter().sum::<f64>() / y.len() as f64;
        let num: f64 = x.iter().zip(&y).map(|(a, b)| (a - xm) * (b - ym)).sum();
        let den: f64 = x.iter().map(|a| (a - xm) * (a - xm)).sum();
        println!("  log-log slope of p50 vs n, {name:<15}: {:.2}", num / den);
    }
    let ratios: Vec<String> = SIZES
        .iter()
        .zip(&p50)
        .map(|(n, r)| format!("n = {n}: {:.2}", r[1] / r[0]))
        .collect();
    println!("  dense faer / native (p50): {}", ratios.join(", "));
}

/// One strict 3-level problem of n variables (see the module docs): level rows n/2, n/3, n/2,
/// n/4 general rows, box ±(0.5..1.5); level targets `A χ_d` with χ_d up to twice the box, so
/// that bounds are active; general rows with bounds ±(0.2..1) · ‖row‖, so 0 is feasible.
fn scaled_problem(rng: &mut Rng, n: usize) -> HqpProblem {
    let rows = [n.div_ceil(2), n.div_ceil(3), n.div_ceil(2)];
    let mc = n.div_ceil(4);
    let mut p = HqpProblem::new(n, &rows, mc, 0).expect("structure");
    let c = &mut p.constraints;
    for i in 0..n {
        let w = 0.5 + rng.unit();
        c.lower[i] = -w;
        c.upper[i] = w;
    }
    c.c = DMatrix::from_fn(mc, n, |_, _| rng.sym());
    for j in 0..mc {
        let w = (0.2 + 0.8 * rng.unit()) * c.c.row(j).norm();
        c.c_lower[j] = -w;
        c.c_upper[j] = w;
    }
    for level in p.levels.iter_mut() {
        let m = level.a.nrows();
        level.a = DMatrix::from_fn(m, n, |_, _| rng.sym());
        let target = DVector::from_fn(n, |_, _| 2.0 * rng.sym());
        level.b = &level.a * target;
    }
    p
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
