//! `DenseHqp::solve` performs no heap allocation after construction, on every path: box only,
//! phase 1 (general rows and equalities), the least-violation relaxation of infeasible
//! constraints, linear terms carried as equalities, rank-deficient and unbounded levels; and the
//! counting allocator does see an allocation made on purpose while armed.

mod alloc_counter;
use alloc_counter::allocations;

mod hqp_common;

use hqp_common::*;
use nalgebra::DVector;
use preimpact::hqp::{DenseHqp, HqpProblem, HqpSettings, LevelStatus};
use std::hint::black_box;

#[test]
fn the_counter_sees_allocations() {
    assert_eq!(allocations(|| black_box(1 + 1)), 0);
    assert!(allocations(|| black_box(vec![0u8; 64])) >= 1);
    let mut v: DVector<f64> = DVector::zeros(2);
    assert!(
        allocations(|| {
            v = DVector::zeros(100);
            black_box(v.len())
        }) >= 1
    );
    // A solve that returns an error formats a message: the counter sees that too.
    let mut rng = Rng(1);
    let p = mixed_problem(&mut rng);
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let mut bad = p.clone();
    bad.levels[0].a[(0, 0)] = f64::NAN;
    assert!(allocations(|| d.solve(&bad).is_err()) >= 1);
}

/// Problems of one structure (7 variables, levels 6 + 3 + 2 rows, 3 general rows, 2
/// equalities) exercising every path of the solver.
fn family(rng: &mut Rng, which: usize) -> HqpProblem {
    let shape = Shape {
        n: 7,
        levels: 3,
        general: 3,
        equalities: 2,
        rank1: if which % 2 == 0 { 6 } else { 4 },
        linear: (which % 3) as u8,
    };
    let mut p = random_problem(rng, shape);
    let p = loop {
        let rows: Vec<usize> = p.levels.iter().map(|l| l.a.nrows()).collect();
        if rows == [6, 3, 2] {
            break p;
        }
        p = random_problem(rng, shape);
    };
    let mut p = p;
    match which % 5 {
        1 => {
            // Box only in effect.
            let c = &mut p.constraints;
            c.c_lower.fill(f64::NEG_INFINITY);
            c.c_upper.fill(f64::INFINITY);
            c.e.fill(0.0);
            c.f.fill(0.0);
        }
        2 => {
            // Infeasible: contradicting general rows.
            let r = p.constraints.c.row(0).into_owned();
            p.constraints.c.set_row(1, &r);
            p.constraints.c_lower[0] = 5.0;
            p.constraints.c_upper[0] = 6.0;
            p.constraints.c_lower[1] = -6.0;
            p.constraints.c_upper[1] = -5.0;
        }
        3 => {
            // Inconsistent equalities.
            let r = p.constraints.e.row(0).into_owned();
            p.constraints.e.set_row(1, &r);
            p.constraints.f[1] = p.constraints.f[0] + 2.0;
        }
        4 => {
            // Unbounded level 3: rank 4 + 0 above it leaves 1 flat direction of level 3 (2 rows)
            // along which its linear term decreases, with no bound.
            p.levels[0].a = low_rank(rng, 6, 7, 4);
            p.levels[1].a.fill(0.0);
            p.constraints.e.fill(0.0);
            p.constraints.f.fill(0.0);
            p.constraints.lower.fill(f64::NEG_INFINITY);
            p.constraints.upper.fill(f64::INFINITY);
            p.constraints.c_lower.fill(f64::NEG_INFINITY);
            p.constraints.c_upper.fill(f64::INFINITY);
            p.levels[2].linear = DVector::from_element(7, 1.0);
        }
        _ => {}
    }
    p
}

#[test]
fn dense_solve_does_not_allocate() {
    let mut rng = Rng(42);
    let problems: Vec<HqpProblem> = (0..60).map(|k| family(&mut rng, k)).collect();
    let mut seen = [false; 4];
    // No warm-up: the first solve after construction must not allocate either.
    let mut d = DenseHqp::new(&problems[0], HqpSettings::default()).expect("structure");
    for (k, p) in problems.iter().enumerate() {
        let mut status = Vec::new();
        let n = allocations(|| {
            let s = d.solve(p).expect("valid");
            black_box(&s.chi);
        });
        status.extend_from_slice(&d.solution().status);
        assert_eq!(
            n, 0,
            "problem {k} ({status:?}): {n} heap allocations in solve"
        );
        for s in status {
            seen[match s {
                LevelStatus::Optimal => 0,
                LevelStatus::Infeasible if d.relaxed() => 1,
                LevelStatus::Infeasible => 2,
                _ => 3,
            }] = true;
        }
        assert!(d.solution().chi.iter().all(|x| x.is_finite()));
    }
    // Not vacuous: optimal, relaxed and unbounded paths all ran, failures none.
    assert_eq!(seen, [true, true, true, false], "paths seen: {seen:?}");
}

/// Above the faer crossover `DenseHqp::new` runs on faer's kernels (where they are
/// allocation-free: `faer_is_allocation_free`, true on the x86-64 machines this runs on), and
/// every path stays allocation-free, from the first solve, at n = 2 × FAER_MIN_VARIABLES and
/// at n = 120 (see `src/hqp/kernels.rs`).
#[test]
fn large_dense_solve_does_not_allocate() {
    use preimpact::hqp::{faer_is_allocation_free, FAER_MIN_VARIABLES};
    println!("faer allocation-free here: {}", faer_is_allocation_free());
    for (seed, n) in [(4242, 2 * FAER_MIN_VARIABLES), (4243, 120)] {
        let mut rng = Rng(seed);
        let mut problems: Vec<HqpProblem> = (0..12)
            .map(|k| large_problem(&mut rng, n, 3, k % 2 == 1, (k % 3) as u8))
            .collect();
        // Inconsistent equalities: the relaxation path.
        let r = problems[5].constraints.e.row(0).into_owned();
        problems[5].constraints.e.set_row(1, &r);
        problems[5].constraints.f[1] = problems[5].constraints.f[0] + 2.0;
        let settings = HqpSettings {
            max_iterations: 1_000,
            ..HqpSettings::default()
        };
        let mut d = DenseHqp::new(&problems[0], settings).expect("structure");
        assert_eq!(d.on_faer(), faer_is_allocation_free(), "n = {n}");
        let mut relaxed = false;
        for (k, p) in problems.iter().enumerate() {
            let n_alloc = allocations(|| {
                let s = d.solve(p).expect("valid");
                black_box(&s.chi);
            });
            assert_eq!(
                n_alloc, 0,
                "n = {n}, problem {k}: {n_alloc} heap allocations in solve"
            );
            relaxed |= d.relaxed();
            assert!(d.solution().chi.iter().all(|x| x.is_finite()));
        }
        assert!(relaxed, "n = {n}: the relaxation path did not run");
    }
}
