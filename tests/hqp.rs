//! The strict HQP (eq. 1): the dense null-space cascade against the literal Clarabel reference
//! on random, degenerate and infeasible problems; hand-computed cases; the hierarchy's
//! properties (level 1 is not degraded by the levels below, no level can be improved within the
//! optimal sets above); repeat-solve invariance; bad input; settings.

mod common;
mod hqp_common;

use hqp_common::*;
use nalgebra::{DMatrix, DVector};
use preimpact::hqp::{
    faer_is_allocation_free, ClarabelHqp, DenseHqp, DenseKernels, HqpProblem, HqpSettings,
    HqpSolution, KktSolver, LevelStatus, FAER_MIN_VARIABLES,
};
use preimpact::Error;
use proptest::prelude::*;

/// Relative tolerance of the comparisons with Clarabel (its own accuracy, with its tolerances
/// tightened to 1e-12, is ~1e-8 in χ; a strict hierarchy amplifies a tiny level-1 error into
/// a larger one below in degenerate cases, so 1e-6 as asked).
const TOL: f64 = 1e-6;

/// Outcome of one comparison.
#[derive(Debug, Default)]
struct Tally {
    problems: usize,
    /// Clarabel ended some level not `Optimal` although the dense path did (its failure).
    reference_failed: usize,
    /// Clarabel was lexicographically worse than the dense path beyond TOL at some level.
    reference_worse: usize,
    /// χ compared (the cascade pins χ: free dimension 0).
    unique: usize,
    max_objective_gap: f64,
    max_chi_gap: f64,
}

/// Checks one problem against Clarabel: same statuses (unless Clarabel itself failed), the dense
/// path lexicographically at least as good, the same per-level optima, the same χ when the
/// cascade pins it, and otherwise Clarabel's χ inside the dense path's optimal sets.
fn compare(p: &HqpProblem, t: &mut Tally, expected: LevelStatus) {
    let settings = HqpSettings::default();
    let mut dense = DenseHqp::new(p, settings).expect("structure");
    let mut clar = ClarabelHqp::new(p, settings).expect("structure");
    let sd = dense.solve(p).expect("valid problem").clone();
    let sc = clar.solve(p).expect("valid problem").clone();
    t.problems += 1;
    assert!(finite(&sd), "dense χ not finite: {sd:?}");
    assert!(
        sd.status.iter().all(|s| *s == expected),
        "dense statuses {:?}, expected {expected:?}; problem {p:?}",
        sd.status
    );
    let effective = effective_problem(p, &dense);
    let v = violation(&effective, &sd.chi);
    assert!(v <= 1e-8, "dense χ violates the constraints by {v:e}");
    if sc.status != sd.status {
        t.reference_failed += 1;
        return;
    }
    if expected == LevelStatus::Infeasible {
        assert!(clar.relaxed() && dense.relaxed());
    }
    for k in 0..p.levels.len() {
        let gap = (sd.objective[k] - sc.objective[k]) / scale(p, k);
        t.max_objective_gap = t.max_objective_gap.max(gap.abs());
        if gap < -TOL {
            t.reference_worse += 1;
            return;
        }
        assert!(
            gap <= TOL,
            "level {k}: dense objective {} worse than Clarabel's {} (levels above agree); \
             statuses {:?}",
            sd.objective[k],
            sc.objective[k],
            sd.status
        );
    }
    let gap = (&sd.chi - &sc.chi).amax();
    if dense.free_dimension() == 0 {
        t.unique += 1;
        t.max_chi_gap = t.max_chi_gap.max(gap);
        assert!(
            gap <= TOL * (1.0 + sd.chi.amax()),
            "χ differs by {gap:e} although the cascade pins it: dense {} clarabel {}",
            sd.chi.transpose(),
            sc.chi.transpose()
        );
    } else {
        // Not unique: Clarabel's χ must lie in the dense path's optimal set of every level.
        for k in 0..p.levels.len() {
            let (rows, rhs) = dense.carried_equalities(p, k);
            let r = (&rows * &sc.chi - rhs).amax();
            assert!(
                r <= 1e3 * TOL * (1.0 + sc.chi.amax()),
                "level {k}: Clarabel's χ is off the carried equalities by {r:e}"
            );
        }
    }
}

/// `p` with the constraints its levels were solved under (relaxed if inconsistent).
fn effective_problem(p: &HqpProblem, dense: &DenseHqp) -> HqpProblem {
    let mut q = p.clone();
    q.constraints = dense.effective_constraints(p);
    q
}

fn report(name: &str, t: &Tally) {
    println!(
        "{name}: {} problems, Clarabel failed on {}, Clarabel worse on {}, χ compared on {}, \
         max |Δobjective|/scale {:.1e}, max |Δχ| {:.1e}",
        t.problems,
        t.reference_failed,
        t.reference_worse,
        t.unique,
        t.max_objective_gap,
        t.max_chi_gap
    );
}

#[test]
fn dense_matches_clarabel_on_random_problems() {
    let mut rng = Rng(20240501);
    let mut t = Tally::default();
    let mut levels = [0; 4];
    for _ in 0..2400 {
        let p = mixed_problem(&mut rng);
        levels[p.levels.len()] += 1;
        compare(&p, &mut t, LevelStatus::Optimal);
    }
    report("random", &t);
    assert!(levels[2] >= 1000 && levels[3] >= 1000, "{levels:?}");
    assert!(
        t.reference_failed * 100 <= t.problems,
        "Clarabel failed on {} of {}",
        t.reference_failed,
        t.problems
    );
    assert!(
        t.unique >= t.problems / 2,
        "χ compared on only {}",
        t.unique
    );
}

#[test]
fn degenerate_families_solve_optimally_and_match_clarabel() {
    let mut rng = Rng(99);
    for (kind, name) in DEGENERATE_KINDS.iter().enumerate() {
        let mut t = Tally::default();
        for _ in 0..300 {
            let p = degenerate_problem(&mut rng, kind);
            compare(&p, &mut t, LevelStatus::Optimal);
        }
        report(name, &t);
        assert!(t.reference_failed * 50 <= t.problems, "{name}: {t:?}");
    }
}

#[test]
fn degenerate_families_really_are_degenerate() {
    // The DESIGN.md case: after level 1 some bound is active and level 2's carried equalities
    // plus the active bounds are linearly dependent (7 or more rows of rank ≤ 7 with a 1-D
    // level 2 left free), in a good share of the problems.
    let mut rng = Rng(5);
    let mut dependent = 0;
    for _ in 0..200 {
        let p = degenerate_problem(&mut rng, 0);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let s = d.solve(&p).expect("valid").clone();
        assert!(s.all_optimal(), "{:?}", s.status);
        let chi1 = DVector::from_column_slice(d.level_solution(0).expect("level 0"));
        let c = &p.constraints;
        let active: Vec<usize> = (0..7)
            .filter(|&i| (chi1[i] - c.lower[i]).abs() < 1e-9 || (chi1[i] - c.upper[i]).abs() < 1e-9)
            .collect();
        let (rows, _) = d.carried_equalities(&p, 1);
        let mut stacked = DMatrix::zeros(rows.nrows() + active.len(), 7);
        stacked.rows_mut(0, rows.nrows()).copy_from(&rows);
        for (k, &i) in active.iter().enumerate() {
            stacked[(rows.nrows() + k, i)] = 1.0;
        }
        let rank = stacked.rank(1e-9);
        if !active.is_empty() && rank < stacked.nrows() {
            dependent += 1;
        }
    }
    assert!(dependent >= 100, "only {dependent} of 200 were degenerate");
}

/// The DESIGN.md case by hand: level 2 is one-dimensional on the line `χ₁* + t v` (v spanning
/// null(A₁)) cut by the box, so its optimum is a clamped scalar least-squares solution.
#[test]
fn design_case_matches_a_hand_solution() {
    let mut rng = Rng(31);
    let mut checked = 0;
    for _ in 0..300 {
        let p = degenerate_problem(&mut rng, 0);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let s = d.solve(&p).expect("valid").clone();
        assert!(s.all_optimal());
        let chi1 = DVector::from_column_slice(d.level_solution(0).expect("level 0"));
        let a1 = &p.levels[0].a;
        let svd = a1.clone().svd(false, true);
        let v_t = svd.v_t.expect("V");
        if svd.singular_values.min() < 1e-6 {
            continue;
        }
        // v: the 7th right singular vector (null space of the 6 × 7 A₁).
        let full = (a1.transpose() * a1).symmetric_eigen();
        let (imin, _) = full
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .expect("7 eigenvalues");
        let v = full.eigenvectors.column(imin).into_owned();
        assert!((a1 * &v).amax() < 1e-8 && v_t.nrows() == 6);
        // Interval of t keeping the box.
        let c = &p.constraints;
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..7 {
            if v[i].abs() > 1e-12 {
                let (t1, t2) = ((c.lower[i] - chi1[i]) / v[i], (c.upper[i] - chi1[i]) / v[i]);
                lo = lo.max(t1.min(t2));
                hi = hi.min(t1.max(t2));
            }
        }
        let (a2, b2) = (&p.levels[1].a, &p.levels[1].b);
        let av = a2 * &v;
        let r0 = a2 * &chi1 - b2;
        let t_free = if av.norm_squared() > 0.0 {
            -av.dot(&r0) / av.norm_squared()
        } else {
            0.0
        };
        let lo = lo.min(0.0);
        let hi = hi.max(0.0);
        let t = t_free.clamp(lo, hi);
        let expected = &chi1 + &v * t;
        let gap = (&s.chi - &expected).amax();
        assert!(
            gap < 1e-8,
            "χ {} expected {} (gap {gap:e})",
            s.chi.transpose(),
            expected.transpose()
        );
        checked += 1;
    }
    assert!(checked >= 250, "{checked}");
}

#[test]
fn infeasible_constraints_match_clarabel_least_violation() {
    let mut rng = Rng(1234);
    for kind in 0..3 {
        let mut t = Tally::default();
        for _ in 0..300 {
            let p = infeasible_problem(&mut rng, kind);
            compare(&p, &mut t, LevelStatus::Infeasible);
        }
        report(&format!("infeasible family {kind}"), &t);
        assert!(t.reference_failed * 50 <= t.problems, "{t:?}");
    }
}

/// Two contradicting rows: `x₁ + x₂ ≥ 2` and `x₁ + x₂ ≤ 0`. The least violation is at
/// `x₁ + x₂ = 1` (each row violated by 1/√2); level 1, `½‖χ − (3, −1)‖²`, then lands on the
/// projection of (3, −1) onto that line, (2.5, −1.5).
#[test]
fn hand_computed_infeasible_case() {
    let mut p = HqpProblem::new(2, &[2], 2, 0).expect("structure");
    p.levels[0].a = DMatrix::identity(2, 2);
    p.levels[0].b = DVector::from_vec(vec![3.0, -1.0]);
    let c = &mut p.constraints;
    c.lower.fill(-10.0);
    c.upper.fill(10.0);
    c.c = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
    c.c_lower = DVector::from_vec(vec![2.0, f64::NEG_INFINITY]);
    c.c_upper = DVector::from_vec(vec![f64::INFINITY, 0.0]);
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let s = d.solve(&p).expect("valid").clone();
    assert_eq!(s.status, vec![LevelStatus::Infeasible]);
    assert!(
        (s.chi[0] - 2.5).abs() < 1e-12 && (s.chi[1] + 1.5).abs() < 1e-12,
        "{}",
        s.chi
    );
    let eff = d.effective_constraints(&p);
    assert!((eff.c_lower[0] - 1.0).abs() < 1e-12 && (eff.c_upper[1] - 1.0).abs() < 1e-12);
    assert_eq!(eff.c_upper[0], f64::INFINITY);
    // The reference agrees.
    let mut c = ClarabelHqp::new(&p, HqpSettings::default()).expect("structure");
    let sc = c.solve(&p).expect("valid");
    assert_eq!(sc.status, vec![LevelStatus::Infeasible]);
    assert!((&sc.chi - &s.chi).amax() < 1e-6);

    // A row the box cannot reach: x₁ + x₂ ≥ 3 in [0, 1]²: least violation at (1, 1).
    let mut p = HqpProblem::new(2, &[1], 1, 0).expect("structure");
    p.levels[0].a = DMatrix::from_row_slice(1, 2, &[1.0, -1.0]);
    let c = &mut p.constraints;
    c.lower.fill(0.0);
    c.upper.fill(1.0);
    c.c = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
    c.c_lower[0] = 3.0;
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let s = d.solve(&p).expect("valid");
    assert_eq!(s.status, vec![LevelStatus::Infeasible]);
    assert!(
        (s.chi[0] - 1.0).abs() < 1e-12 && (s.chi[1] - 1.0).abs() < 1e-12,
        "{}",
        s.chi
    );

    // Inconsistent equalities x₁ = 0 and x₁ = 1: relaxed to x₁ = ½; level 1 picks x₂.
    let mut p = HqpProblem::new(2, &[2], 0, 2).expect("structure");
    p.levels[0].a = DMatrix::identity(2, 2);
    p.levels[0].b = DVector::from_vec(vec![5.0, 0.25]);
    let c = &mut p.constraints;
    c.e = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 2.0, 0.0]);
    c.f = DVector::from_vec(vec![0.0, 2.0]);
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let s = d.solve(&p).expect("valid");
    assert_eq!(s.status, vec![LevelStatus::Infeasible]);
    assert!(
        (s.chi[0] - 0.5).abs() < 1e-12 && (s.chi[1] - 0.25).abs() < 1e-12,
        "{}",
        s.chi
    );
    let eff = d.effective_constraints(&p);
    assert!(
        (eff.f[0] - 0.5).abs() < 1e-12 && (eff.f[1] - 1.0).abs() < 1e-12,
        "{}",
        eff.f
    );
}

/// A level whose linear term decreases along a direction with no curvature and no bound has
/// no optimum: `Infeasible`, χ finite; Clarabel calls it dual infeasible.
#[test]
fn unbounded_level_is_reported_not_returned_as_garbage() {
    let mut p = HqpProblem::new(2, &[1, 1], 0, 0).expect("structure");
    p.levels[0].a = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    p.levels[0].b[0] = 1.0;
    p.levels[0].linear = DVector::from_vec(vec![0.0, 1.0]);
    p.constraints.lower[1] = -3.0;
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let s = d.solve(&p).expect("valid").clone();
    // Bounded below by the box: optimal at x₂ = −3 and ℓ_⊥ = e₂ is carried.
    assert!(s.all_optimal(), "{:?}", s.status);
    assert!((s.chi[0] - 1.0).abs() < 1e-12 && (s.chi[1] + 3.0).abs() < 1e-12);
    assert!(d.linear_equality(0).is_some());
    // Without the bound it is unbounded.
    p.constraints.lower[1] = f64::NEG_INFINITY;
    let s = d.solve(&p).expect("valid").clone();
    assert_eq!(s.status[0], LevelStatus::Infeasible);
    assert!(finite(&s));
    let mut c = ClarabelHqp::new(&p, HqpSettings::default()).expect("structure");
    assert_eq!(
        c.solve(&p).expect("valid").status[0],
        LevelStatus::Infeasible
    );
}

fn solve(p: &HqpProblem) -> (HqpSolution, DenseHqp) {
    let mut d = DenseHqp::new(p, HqpSettings::default()).expect("structure");
    let s = d.solve(p).expect("valid").clone();
    (s, d)
}

/// Level 1 of a K-level problem alone.
fn first_level_only(p: &HqpProblem) -> HqpProblem {
    let s = p.structure();
    let (mc, me) = (s.general_rows, s.equality_rows);
    let mut q = HqpProblem::new(p.n, &[p.levels[0].a.nrows()], mc, me).expect("structure");
    q.levels[0] = p.levels[0].clone();
    q.constraints = p.constraints.clone();
    q
}

proptest! {
    #![proptest_config(common::proptest_cases(512))]

    /// Level 1's objective in the K-level solution equals level 1 solved alone.
    #[test]
    fn lower_levels_do_not_degrade_level_one(seed in any::<u64>(), family in 0usize..3) {
        let mut rng = Rng(seed);
        let p = match family {
            0 => mixed_problem(&mut rng),
            1 => {
                let kind = rng.int(0, 6);
                degenerate_problem(&mut rng, kind)
            }
            _ => {
                let kind = rng.int(0, 2);
                infeasible_problem(&mut rng, kind)
            }
        };
        let (full, _) = solve(&p);
        let (alone, _) = solve(&first_level_only(&p));
        prop_assert_eq!(full.status[0], alone.status[0]);
        let gap = (full.objective[0] - alone.objective[0]).abs() / scale(&p, 0);
        prop_assert!(gap <= 1e-9, "level 1: {} in the cascade, {} alone", full.objective[0], alone.objective[0]);
    }

    /// No feasible move inside the optimal sets of the levels above improves a level: sampled
    /// directions in the null space of the carried equalities, both along the active
    /// constraints (±, first-order) and into the feasible set (one-sided, finite steps).
    #[test]
    fn no_level_improves_within_the_optimal_sets_above(seed in any::<u64>(), degenerate in any::<bool>()) {
        let mut rng = Rng(seed);
        let kind = rng.int(0, 6);
        let p = if degenerate { degenerate_problem(&mut rng, kind) } else { mixed_problem(&mut rng) };
        let (s, d) = solve(&p);
        prop_assert!(s.all_optimal());
        let chi = &s.chi;
        let c = &p.constraints;
        for k in 0..p.levels.len() {
            let (rows, _) = d.carried_equalities(&p, k);
            let f0 = objective(&p, k, chi);
            let tol = 1e-9 * scale(&p, k);
            // Active rows at χ (box and general), as constraints that directions must keep.
            let mut active: Vec<DVector<f64>> = Vec::new();
            for i in 0..p.n {
                if (chi[i] - c.lower[i]).abs() < 1e-9 || (chi[i] - c.upper[i]).abs() < 1e-9 {
                    let mut e = DVector::zeros(p.n);
                    e[i] = 1.0;
                    active.push(e);
                }
            }
            let cx = &c.c * chi;
            for j in 0..cx.len() {
                let nrm = c.c.row(j).norm().max(1e-300);
                if (cx[j] - c.c_lower[j]).abs() / nrm < 1e-9 || (cx[j] - c.c_upper[j]).abs() / nrm < 1e-9 {
                    active.push(c.c.row(j).transpose());
                }
            }
            let null_eq = null_space(&rows, p.n);
            let mut with_active = DMatrix::zeros(rows.nrows() + active.len(), p.n);
            with_active.rows_mut(0, rows.nrows()).copy_from(&rows);
            for (i, a) in active.iter().enumerate() {
                with_active.row_mut(rows.nrows() + i).copy_from(&a.transpose());
            }
            let null_act = null_space(&with_active, p.n);
            for _ in 0..10 {
                // Along the active set: both signs, small steps (first-order stationarity).
                if null_act.ncols() > 0 {
                    let dir = &null_act * DVector::from_fn(null_act.ncols(), |_, _| rng.normal());
                    let dir = dir.normalize();
                    for sgn in [1.0, -1.0] {
                        let x = chi + &dir * (1e-5 * sgn);
                        if violation(&p, &x) <= 1e-12 {
                            prop_assert!(objective(&p, k, &x) >= f0 - tol, "level {} improves along the active set", k);
                        }
                    }
                }
                // Into the feasible set: the largest feasible step along a random direction.
                // The violation allowed grows with the step (1e-12 per unit), not by a fixed
                // 1e-12: a fixed allowance admits tiny steps through an active bound the
                // direction leaves at a slope of 1e-4, and the gain such a step buys exceeds
                // `tol` although χ is exactly optimal (CI soak, 2026-12-15).
                if null_eq.ncols() > 0 {
                    let dir = &null_eq * DVector::from_fn(null_eq.ncols(), |_, _| rng.normal());
                    let dir = dir.normalize();
                    let v0 = violation(&p, chi);
                    let mut t = 1.0;
                    while t > 1e-9 && violation(&p, &(chi + &dir * t)) > v0 + 1e-12 * t {
                        t *= 0.5;
                    }
                    if t > 1e-9 {
                        let x = chi + &dir * t;
                        prop_assert!(objective(&p, k, &x) >= f0 - tol, "level {} improves by a feasible step {}", k, t);
                    }
                }
            }
        }
    }
}

/// Orthonormal basis of the null space of `rows` (n columns), by SVD.
fn null_space(rows: &DMatrix<f64>, n: usize) -> DMatrix<f64> {
    if rows.nrows() == 0 {
        return DMatrix::identity(n, n);
    }
    let mut padded = DMatrix::zeros(rows.nrows().max(n), n);
    padded.rows_mut(0, rows.nrows()).copy_from(rows);
    let svd = padded.svd(false, true);
    let v_t = svd.v_t.expect("V");
    let smax = svd.singular_values.max().max(1e-300);
    let cols: Vec<DVector<f64>> = (0..n)
        .filter(|&i| svd.singular_values[i] <= 1e-9 * smax)
        .map(|i| v_t.row(i).transpose())
        .collect();
    if cols.is_empty() {
        DMatrix::zeros(n, 0)
    } else {
        DMatrix::from_columns(&cols)
    }
}

#[test]
fn carried_equalities_hold_at_every_level() {
    let mut rng = Rng(77);
    for _ in 0..500 {
        let p = mixed_problem(&mut rng);
        let (s, d) = solve(&p);
        let me = p.structure().equality_rows;
        let mut count = me;
        for k in 0..p.levels.len() {
            let (rows, rhs) = d.carried_equalities(&p, k);
            assert_eq!(rows.nrows(), count);
            let r = (&rows * &s.chi - &rhs).amax();
            assert!(r < 1e-9 * (1.0 + rhs.amax()), "level {k}: residual {r:e}");
            let chi_k = DVector::from_column_slice(d.level_solution(k).expect("level"));
            assert!((objective(&p, k, &chi_k) - s.objective[k]).abs() <= 1e-9 * scale(&p, k));
            count += p.levels[k].a.nrows() + usize::from(d.linear_equality(k).is_some());
        }
    }
}

#[test]
fn a_linear_term_outside_the_row_space_is_carried() {
    let mut rng = Rng(3);
    let mut carried = 0;
    for _ in 0..200 {
        let mut shape_rng = Rng(rng.next_u64());
        let p = random_problem(
            &mut shape_rng,
            Shape {
                n: 7,
                levels: 2,
                general: 0,
                equalities: 0,
                rank1: 4,
                linear: 2,
            },
        );
        let (s, d) = solve(&p);
        assert!(s.all_optimal());
        if p.levels[0].linear.norm() > 0.0 {
            // Level 1 has rank 4 in 7 unknowns: a random linear term is not in its row space.
            let row = d.linear_equality(0).expect("ℓ_⊥ carried");
            let l = &p.levels[0].linear;
            let perp = DVector::from_column_slice(row);
            assert!((perp.norm() - 1.0).abs() < 1e-12);
            assert!(
                (&p.levels[0].a * &perp).amax() < 1e-8,
                "ℓ_⊥ is orthogonal to the row space"
            );
            assert!(perp.dot(l).abs() > 1e-6);
            carried += 1;
        } else {
            assert!(d.linear_equality(0).is_none());
        }
    }
    assert!(carried > 50);
}

#[test]
fn repeated_solves_are_identical() {
    let mut rng = Rng(8);
    let p1 = random_problem(
        &mut rng,
        Shape {
            n: 7,
            levels: 3,
            general: 2,
            equalities: 1,
            rank1: 6,
            linear: 1,
        },
    );
    let mut p2 = p1.clone();
    p2.levels[0].b *= -1.5;
    p2.constraints.upper *= 0.5;
    let mut d = DenseHqp::new(&p1, HqpSettings::default()).expect("structure");
    let first = d.solve(&p1).expect("valid").clone();
    let other = d.solve(&p2).expect("valid").clone();
    let again = d.solve(&p1).expect("valid").clone();
    assert_eq!(first, again, "a solve depends on the one before");
    assert_ne!(first.chi, other.chi);
    let mut c = ClarabelHqp::new(&p1, HqpSettings::default()).expect("structure");
    c.solve(&p2).expect("valid");
    let updated = c.solve(&p1).expect("valid").clone();
    let fresh = ClarabelHqp::new(&p1, HqpSettings::default())
        .expect("structure")
        .solve(&p1)
        .expect("valid")
        .clone();
    assert_eq!(updated.status, fresh.status);
    assert!(
        (&updated.chi - &fresh.chi).amax() < 1e-12,
        "Clarabel after update_P/q/A/b differs from a fresh solver"
    );
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut rng = Rng(4);
    let good = random_problem(
        &mut rng,
        Shape {
            n: 7,
            levels: 2,
            general: 2,
            equalities: 1,
            rank1: 6,
            linear: 0,
        },
    );
    let settings = HqpSettings::default();
    let mut d = DenseHqp::new(&good, settings).expect("structure");
    let mut c = ClarabelHqp::new(&good, settings).expect("structure");
    assert!(good.validate().is_ok());
    let mut cases: Vec<(&str, HqpProblem)> = Vec::new();
    let mut p = good.clone();
    p.levels[1].a[(0, 3)] = f64::NAN;
    cases.push(("NaN in A", p));
    let mut p = good.clone();
    p.levels[0].b[2] = f64::INFINITY;
    cases.push(("∞ in b", p));
    let mut p = good.clone();
    p.levels[0].linear[6] = f64::NAN;
    cases.push(("NaN in linear", p));
    let mut p = good.clone();
    p.constraints.c[(1, 1)] = f64::NEG_INFINITY;
    cases.push(("∞ in C", p));
    let mut p = good.clone();
    p.constraints.f[0] = f64::NAN;
    cases.push(("NaN in f", p));
    let mut p = good.clone();
    p.constraints.lower[2] = p.constraints.upper[2] + 0.1;
    cases.push(("lower > upper", p));
    let mut p = good.clone();
    p.constraints.c_lower[0] = f64::NAN;
    cases.push(("NaN bound", p));
    let mut p = good.clone();
    p.constraints.upper[0] = f64::NEG_INFINITY;
    p.constraints.lower[0] = f64::NEG_INFINITY;
    cases.push(("upper = −∞", p));
    let mut p = good.clone();
    p.levels[0].b = DVector::zeros(5);
    cases.push(("b too short", p));
    let mut p = good.clone();
    p.constraints.lower = DVector::zeros(6);
    cases.push(("lower too short", p));
    for (what, p) in &cases {
        assert!(p.validate().is_err(), "{what}: validate accepted it");
        assert!(d.solve(p).is_err(), "{what}: DenseHqp solved it");
        assert!(c.solve(p).is_err(), "{what}: ClarabelHqp solved it");
    }
    // Another structure than at construction.
    let other = random_problem(
        &mut rng,
        Shape {
            n: 7,
            levels: 3,
            general: 2,
            equalities: 1,
            rank1: 6,
            linear: 0,
        },
    );
    assert!(matches!(d.solve(&other), Err(Error::SizeMismatch { .. })));
    assert!(matches!(c.solve(&other), Err(Error::SizeMismatch { .. })));
    // The solvers still work after refusing.
    assert!(d.solve(&good).expect("valid").all_optimal());
    assert!(HqpProblem::new(0, &[1], 0, 0).is_err());
    assert!(HqpProblem::new(3, &[], 0, 0).is_err());
    for bad in [
        HqpSettings {
            max_iterations: 0,
            ..settings
        },
        HqpSettings {
            feasibility_tolerance: 0.0,
            ..settings
        },
        HqpSettings {
            rank_tolerance: f64::NAN,
            ..settings
        },
        HqpSettings {
            optimality_tolerance: 2.0,
            ..settings
        },
    ] {
        assert!(bad.validate().is_err());
        assert!(DenseHqp::new(&good, bad).is_err());
        assert!(ClarabelHqp::new(&good, bad).is_err());
    }
}

#[test]
fn settings_deserialise_with_defaults_and_refuse_unknown_fields() {
    let s: HqpSettings = serde_json::from_str("{}").expect("defaults");
    assert_eq!(s, HqpSettings::default());
    let s: HqpSettings = serde_json::from_str(r#"{"max_iterations": 50}"#).expect("one field");
    assert_eq!(s.max_iterations, 50);
    assert_eq!(s.rank_tolerance, HqpSettings::default().rank_tolerance);
    assert!(serde_json::from_str::<HqpSettings>(r#"{"regularisation": 1e-9}"#).is_err());
    assert!(HqpSettings::default().validate().is_ok());
}

/// Reliability: 100 000 problems of all families through `DenseHqp`. No `NumericalError` or
/// `IterationLimit`, χ always finite, the box always holds within 1e-9, feasible problems are
/// never relaxed and infeasible ones always are (~5 s with the dev profile).
#[test]
fn reliability_100k() {
    let mut rng = Rng(0xC0FFEE);
    let mut counts = std::collections::BTreeMap::new();
    let mut max_iterations = 0;
    for i in 0..100_000 {
        let (p, infeasible) = reliability_problem(&mut rng);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let s = d.solve(&p).expect("valid problem").clone();
        assert!(finite(&s), "problem {i}: χ not finite");
        for st in &s.status {
            *counts.entry(format!("{st:?}")).or_insert(0usize) += 1;
            assert!(
                !matches!(
                    st,
                    LevelStatus::NumericalError | LevelStatus::IterationLimit
                ),
                "problem {i}: {:?}: {p:?}",
                s.status
            );
        }
        assert_eq!(d.relaxed(), infeasible, "problem {i}: {:?}", s.status);
        let c = &p.constraints;
        for j in 0..p.n {
            let v = (c.lower[j] - s.chi[j]).max(s.chi[j] - c.upper[j]);
            assert!(v <= 1e-9, "problem {i}: bound {j} violated by {v:e}");
        }
        if infeasible {
            assert!(s.status.iter().all(|s| *s == LevelStatus::Infeasible));
        } else {
            let v = violation(&p, &s.chi) / (1.0 + s.chi.amax());
            assert!(v <= 1e-8, "problem {i}: constraints violated by {v:e}");
        }
        max_iterations = max_iterations.max(*s.iterations.iter().max().unwrap_or(&0));
    }
    println!("reliability: level statuses {counts:?}, most iterations of a level {max_iterations}");
}

/// Many constraints through one point: 12 general rows active at x*, only some with a positive
/// multiplier (the others redundant or weakly active), so the active-set method meets
/// zero-length steps at a degenerate vertex. Level 1 `½‖χ − b‖²` with `b = x* + Σ μ_j c_j`
/// (μ ≥ 0) has the unique optimum x*.
#[test]
fn degenerate_vertex_is_solved_without_cycling() {
    let mut rng = Rng(2718);
    let mut zero_steps_possible = 0;
    for _ in 0..300 {
        let n = rng.int(2, 7);
        let m = 12;
        let mut p = HqpProblem::new(n, &[n], m, 0).expect("structure");
        let x = rng.vector(n, 0.5);
        let c = &mut p.constraints;
        c.lower.fill(-3.0);
        c.upper.fill(3.0);
        c.c = rng.matrix(m, n);
        if rng.chance(0.5) {
            // Duplicates and parallel copies of the active rows.
            let r = c.c.row(0).into_owned();
            c.c.set_row(1, &(r * 2.0));
        }
        let cx = &c.c * &x;
        let mut b = x.clone();
        for j in 0..m {
            c.c_upper[j] = cx[j];
            c.c_lower[j] = if rng.chance(0.3) {
                cx[j] - 1.0
            } else {
                f64::NEG_INFINITY
            };
            if rng.chance(0.4) {
                b += c.c.row(j).transpose() * rng.uniform(0.0, 1.0);
            }
        }
        p.levels[0].a = DMatrix::identity(n, n);
        p.levels[0].b = b;
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let s = d.solve(&p).expect("valid").clone();
        assert_eq!(s.status, vec![LevelStatus::Optimal]);
        let gap = (&s.chi - &x).amax();
        assert!(
            gap < 1e-8,
            "n = {n}: χ {} expected {} ({gap:e})",
            s.chi.transpose(),
            x.transpose()
        );
        if m > n {
            zero_steps_possible += 1;
        }
    }
    assert_eq!(zero_steps_possible, 300);
}

#[test]
fn iteration_limit_is_reported_with_a_feasible_point() {
    let mut rng = Rng(10);
    let settings = HqpSettings {
        max_iterations: 1,
        ..HqpSettings::default()
    };
    let mut limited = 0;
    for _ in 0..200 {
        let p = degenerate_problem(&mut rng, 0);
        let mut d = DenseHqp::new(&p, settings).expect("structure");
        let s = d.solve(&p).expect("valid").clone();
        assert!(finite(&s));
        assert!(violation(&p, &s.chi) <= 1e-9);
        assert!(!s.status.contains(&LevelStatus::NumericalError));
        if s.status[0] == LevelStatus::IterationLimit {
            limited += 1;
            // Still no worse than the start (the clamped origin) for level 1.
            let start = DVector::from_fn(p.n, |i, _| {
                0.0f64
                    .max(p.constraints.lower[i])
                    .min(p.constraints.upper[i])
            });
            assert!(s.objective[0] <= objective(&p, 0, &start) + 1e-12);
        }
    }
    assert!(limited > 100, "{limited}");
}

#[test]
fn solution_serialises() {
    let mut rng = Rng(12);
    let p = mixed_problem(&mut rng);
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let json = serde_json::to_value(d.solve(&p).expect("valid")).expect("serialises");
    assert_eq!(json["status"][0], "Optimal");
    assert_eq!(json["chi"].as_array().map(Vec::len), Some(7));
}

/// Levels without rows are linear programs (only `ℓ`): the dense path reaches their vertex by
/// ray steps; Clarabel solves them with P = 0.
#[test]
fn linear_levels_match_clarabel() {
    let mut rng = Rng(555);
    let mut t = Tally::default();
    for _ in 0..400 {
        let levels = rng.int(2, 3);
        let shape = Shape {
            n: 7,
            levels,
            general: rng.int(0, 2),
            equalities: 0,
            rank1: rng.int(3, 6),
            linear: 0,
        };
        let base = random_problem(&mut rng, shape);
        let mut rows: Vec<usize> = base.levels.iter().map(|l| l.a.nrows()).collect();
        let lp = rng.int(1, levels - 1);
        rows[lp] = 0;
        let mut p = with_level_rows(base, &rows);
        p.levels[lp].linear = rng.vector(7, 1.0);
        // Box everywhere finite, so that the linear level is bounded.
        for i in 0..7 {
            p.constraints.lower[i] = p.constraints.lower[i].max(-2.0);
            p.constraints.upper[i] = p.constraints.upper[i].min(2.0);
        }
        let c = &mut p.constraints;
        let inside = DVector::from_fn(7, |i, _| 0.5 * (c.lower[i] + c.upper[i]));
        let cx = &c.c * &inside;
        for j in 0..cx.len() {
            c.c_lower[j] = c.c_lower[j].min(cx[j]);
            c.c_upper[j] = c.c_upper[j].max(cx[j]);
        }
        compare(&p, &mut t, LevelStatus::Optimal);
    }
    report("linear levels", &t);
    assert!(t.reference_failed * 50 <= t.problems, "{t:?}");
}

/// Dense solves of one problem with native and faer kernels: the same statuses, free dimension
/// and relaxation, and χ equal to round-off (the kernels are different floating-point
/// factorisations of the same matrices).
fn compare_kernels(p: &HqpProblem) -> f64 {
    // Room for the active-set steps of levels with up to n active constraints.
    let settings = HqpSettings {
        max_iterations: 1_000,
        ..HqpSettings::default()
    };
    let mut native = DenseHqp::with_kernels(p, settings, DenseKernels::Native).expect("structure");
    let mut faer = DenseHqp::with_kernels(p, settings, DenseKernels::Faer).expect("structure");
    let sn = native.solve(p).expect("valid").clone();
    let sf = faer.solve(p).expect("valid").clone();
    assert_eq!(sn.status, sf.status, "n = {}", p.n);
    assert_eq!(
        native.free_dimension(),
        faer.free_dimension(),
        "n = {}",
        p.n
    );
    assert_eq!(native.relaxed(), faer.relaxed());
    let size = 1.0 + sn.chi.amax();
    for k in 0..p.levels.len() {
        let gap = (sn.objective[k] - sf.objective[k]).abs() / scale(p, k);
        assert!(
            gap <= 1e-9,
            "n = {}, level {k}: objectives differ by {gap:e}",
            p.n
        );
    }
    let gap = (&sn.chi - &sf.chi).amax() / size;
    if native.free_dimension() == 0 {
        assert!(gap <= 1e-8, "n = {}: χ differs by {gap:e}", p.n);
    }
    gap
}

/// faer's kernels give today's results, below the crossover (forced, on the Panda-shaped
/// families) and above it (random large problems with equalities, rank-deficient levels, linear
/// terms, and inconsistent constraints).
#[test]
fn faer_kernels_match_native_kernels() {
    let mut rng = Rng(1515);
    let mut worst: f64 = 0.0;
    for _ in 0..300 {
        worst = worst.max(compare_kernels(&mixed_problem(&mut rng)));
    }
    for kind in 0..DEGENERATE_KINDS.len() {
        for _ in 0..20 {
            worst = worst.max(compare_kernels(&degenerate_problem(&mut rng, kind)));
        }
    }
    for &n in &[14, 30, 45, 60, 90] {
        for case in 0..12 {
            let eq = if case % 3 == 1 { n / 10 } else { 0 };
            let mut p = large_problem(&mut rng, n, eq, case % 2 == 1, (case % 3) as u8);
            if case == 11 {
                // Inconsistent general rows: the relaxation path.
                let r = p.constraints.c.row(0).into_owned();
                p.constraints.c.set_row(1, &r);
                p.constraints.c_lower[1] = p.constraints.c_upper[0] + 1.0;
                p.constraints.c_upper[1] = p.constraints.c_upper[0] + 2.0;
            }
            worst = worst.max(compare_kernels(&p));
        }
    }
    println!("faer vs native kernels: max |Δχ|/(1 + |χ|∞) {worst:.1e}");
}

/// `DenseKernels::Auto` picks faer from FAER_MIN_VARIABLES variables up (where faer's products
/// are allocation-free) and today's kernels below, bit for bit the forced choice in each case;
/// `DenseHqp::new` is `Auto`.
#[test]
fn auto_kernels_switch_at_the_crossover() {
    let mut rng = Rng(16);
    let settings = HqpSettings {
        max_iterations: 1_000,
        ..HqpSettings::default()
    };
    for n in [FAER_MIN_VARIABLES - 1, FAER_MIN_VARIABLES, 7] {
        let p = large_problem(&mut rng, n, 0, false, 0);
        let solve = |k: DenseKernels| {
            DenseHqp::with_kernels(&p, settings, k)
                .expect("structure")
                .solve(&p)
                .expect("valid")
                .clone()
        };
        let forced = if n >= FAER_MIN_VARIABLES && faer_is_allocation_free() {
            DenseKernels::Faer
        } else {
            DenseKernels::Native
        };
        assert_eq!(solve(DenseKernels::Auto), solve(forced), "n = {n}");
        let new = DenseHqp::new(&p, settings)
            .expect("structure")
            .solve(&p)
            .expect("valid")
            .clone();
        assert_eq!(new, solve(DenseKernels::Auto), "n = {n}");
    }
}

/// Above the crossover the dense path on faer's kernels matches the Clarabel reference: the same
/// level optima, and the same χ where the cascade pins it.
#[test]
fn large_problems_on_faer_match_clarabel() {
    let mut rng = Rng(60);
    let settings = HqpSettings {
        max_iterations: 1_000,
        ..HqpSettings::default()
    };
    let mut compared = 0;
    for case in 0..8 {
        let n = if case < 4 { 40 } else { 60 };
        let eq = if case % 2 == 1 { 3 } else { 0 };
        let p = large_problem(&mut rng, n, eq, case % 4 == 2, (case % 3) as u8);
        let mut dense =
            DenseHqp::with_kernels(&p, settings, DenseKernels::Faer).expect("structure");
        let sd = dense.solve(&p).expect("valid").clone();
        assert!(sd.all_optimal(), "{:?}", sd.status);
        let sc = ClarabelHqp::new(&p, settings)
            .expect("structure")
            .solve(&p)
            .expect("valid")
            .clone();
        if !sc.status.iter().all(|s| *s == LevelStatus::Optimal) {
            continue;
        }
        compared += 1;
        for k in 0..p.levels.len() {
            let gap = (sd.objective[k] - sc.objective[k]) / scale(&p, k);
            assert!(
                gap <= TOL,
                "level {k}: dense {} Clarabel {}",
                sd.objective[k],
                sc.objective[k]
            );
        }
        if dense.free_dimension() == 0 {
            let gap = (&sd.chi - &sc.chi).amax();
            assert!(
                gap <= 1e2 * TOL * (1.0 + sd.chi.amax()),
                "χ differs by {gap:e}"
            );
        }
    }
    assert!(compared >= 6, "Clarabel optimal on only {compared} of 8");
}

/// Clarabel with faer's sparse LDLᵀ solves the same QPs as with QDLDL: the same statuses and
/// the same solution to the comparisons' tolerance (where both end optimal).
#[test]
fn clarabel_faer_kkt_matches_qdldl() {
    let mut rng = Rng(1516);
    let settings = HqpSettings::default();
    let mut problems: Vec<HqpProblem> = (0..60).map(|_| mixed_problem(&mut rng)).collect();
    problems.extend((0..4).map(|k| large_problem(&mut rng, 30, k % 2, k == 2, (k % 3) as u8)));
    problems.push(infeasible_problem(&mut rng, 0));
    let mut differing = 0;
    for p in &problems {
        let a = ClarabelHqp::with_kkt_solver(p, settings, KktSolver::Qdldl)
            .expect("structure")
            .solve(p)
            .expect("valid")
            .clone();
        let mut faer =
            ClarabelHqp::with_kkt_solver(p, settings, KktSolver::Faer).expect("structure");
        let b = faer.solve(p).expect("valid").clone();
        if a.status != b.status {
            // Round-off can move an interior-point method across its iteration limit.
            differing += 1;
            continue;
        }
        for k in 0..p.levels.len() {
            let gap = (a.objective[k] - b.objective[k]).abs() / scale(p, k);
            assert!(gap <= TOL, "level {k}: objectives differ by {gap:e}");
        }
        let gap = (&a.chi - &b.chi).amax();
        assert!(
            gap <= 1e2 * TOL * (1.0 + a.chi.amax()),
            "χ differs by {gap:e}"
        );
    }
    assert!(
        differing <= 2,
        "statuses differ on {differing} of {}",
        problems.len()
    );
}
