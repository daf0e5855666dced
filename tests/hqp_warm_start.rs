//! The dense HQP's warm start (`DenseHqp::solve_from`) against its cold start (`solve`), the
//! oracle: on random, degenerate and perturbed problems, from the problem's own working sets,
//! a neighbour's and random garbage, the warm solve reaches the cold solve's optimum (same
//! statuses, same level objectives, the same χ where the cascade pins it, otherwise a χ in the
//! cold solve's optimal sets); an empty hint and `warm_start = false` are the cold solve bit for
//! bit; bad working sets are errors.

mod hqp_common;

use hqp_common::*;
use nalgebra::DVector;
use preimpact::hqp::{DenseHqp, HqpProblem, HqpSettings, HqpSolution, LevelStatus, WorkingSets};

/// Warm and cold follow different active-set paths to the same face; they agree to round-off
/// amplified by the hierarchy (a level-1 difference of 1e-15 moves a degenerate level 2 more).
const TOL: f64 = 1e-9;

/// The cold solve of `p` and the solver that made it (for its carried equalities).
fn cold(p: &HqpProblem) -> (HqpSolution, DenseHqp) {
    let mut d = DenseHqp::new(p, HqpSettings::default()).expect("structure");
    let s = d.solve(p).expect("valid problem").clone();
    (s, d)
}

/// Asserts that `warm` is an optimum of `p` as good as the cold one: statuses, every level's
/// objective, and χ (equal if pinned, else on the cold solve's carried equalities and feasible).
fn assert_same_optimum(p: &HqpProblem, cold: &HqpSolution, dense: &DenseHqp, warm: &HqpSolution) {
    assert_eq!(warm.status, cold.status, "statuses differ");
    for k in 0..p.levels.len() {
        let gap = (warm.objective[k] - cold.objective[k]).abs() / scale(p, k);
        assert!(
            gap <= TOL,
            "level {k}: warm objective {} vs cold {} (gap {gap:e})",
            warm.objective[k],
            cold.objective[k]
        );
    }
    let size = 1.0 + cold.chi.amax();
    if dense.free_dimension() == 0 {
        let gap = (&warm.chi - &cold.chi).amax();
        assert!(gap <= TOL * size, "pinned χ differs by {gap:e}");
    } else {
        for k in 0..p.levels.len() {
            let (rows, rhs) = dense.carried_equalities(p, k);
            let r = (&rows * &warm.chi - rhs).amax();
            assert!(
                r <= 1e2 * TOL * size,
                "level {k}: warm χ off the carried equalities by {r:e}"
            );
        }
    }
    if !dense.relaxed() {
        let v = violation(p, &warm.chi);
        assert!(v <= 1e-8, "warm χ violates the constraints by {v:e}");
    }
}

/// The working sets `p`'s own warm solve ends with (from a cold hint).
fn own_sets(p: &HqpProblem) -> WorkingSets {
    let mut d = DenseHqp::new(p, HqpSettings::default()).expect("structure");
    let mut w = WorkingSets::new(&p.structure());
    d.solve_from(p, &mut w).expect("valid problem");
    w
}

fn random_sets(rng: &mut Rng, p: &HqpProblem, density: f64) -> WorkingSets {
    let mut w = WorkingSets::new(&p.structure());
    for level in &mut w.levels {
        for s in level.iter_mut() {
            if rng.chance(density) {
                *s = if rng.chance(0.5) { 1 } else { -1 };
            }
        }
    }
    w
}

/// `p` moved a little, as the next control period's problem is.
fn neighbour(rng: &mut Rng, p: &HqpProblem) -> HqpProblem {
    let mut q = p.clone();
    for level in &mut q.levels {
        level.b += DVector::from_fn(level.b.len(), |_, _| 0.02 * rng.normal());
        level.a += 0.01 * rng.matrix(level.a.nrows(), level.a.ncols());
    }
    q
}

/// Every problem family, warm-started three ways.
#[test]
fn warm_starts_reach_the_cold_optimum() {
    let mut rng = Rng(20261222);
    let (mut problems, mut hinted, mut saved, mut fewer) = (0, 0, 0i64, 0);
    for i in 0..3000 {
        let p = if i % 4 == 3 {
            degenerate_problem(&mut rng, i % 7)
        } else {
            mixed_problem(&mut rng)
        };
        let (c, dense) = cold(&p);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let before = neighbour(&mut rng, &p);
        let garbage = random_sets(&mut rng, &p, 0.3);
        for mut w in [own_sets(&p), own_sets(&before), garbage] {
            hinted += usize::from(!w.is_cold());
            let s = d.solve_from(&p, &mut w).expect("valid problem").clone();
            assert_same_optimum(&p, &c, &dense, &s);
        }
        // From its own working sets, level 1 needs no more iterations than from cold.
        let mut w = own_sets(&p);
        let s = d.solve_from(&p, &mut w).expect("valid problem");
        if c.status.iter().all(|s| *s == LevelStatus::Optimal) {
            saved += c.iterations[0] as i64 - s.iterations[0] as i64;
            fewer += usize::from(s.iterations[0] < c.iterations[0]);
        }
        problems += 1;
    }
    println!(
        "{problems} problems, {hinted} non-empty hints; from their own working sets level 1 took \
         fewer iterations on {fewer}, {saved} iterations saved in all"
    );
    assert!(hinted >= problems, "too few non-empty hints: {hinted}");
    assert!(
        fewer >= problems / 10,
        "the warm start rarely saved anything: {fewer}"
    );
}

/// A sequence of neighbouring problems, each warm-started from the last one's working sets, as
/// the controller does; the cold solve of each is the oracle.
#[test]
fn a_sequence_of_neighbours_tracks_the_cold_solves() {
    let mut rng = Rng(7);
    let mut warm_iters = 0;
    let mut cold_iters = 0;
    for _ in 0..40 {
        let mut p = mixed_problem(&mut rng);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let mut w = WorkingSets::new(&p.structure());
        for _ in 0..50 {
            let (c, dense) = cold(&p);
            let s = d.solve_from(&p, &mut w).expect("valid problem").clone();
            assert_same_optimum(&p, &c, &dense, &s);
            warm_iters += s.iterations[0];
            cold_iters += c.iterations[0];
            p = neighbour(&mut rng, &p);
        }
    }
    println!("level-1 iterations over 2000 periods: warm {warm_iters}, cold {cold_iters}");
    assert!(
        warm_iters <= cold_iters,
        "warm {warm_iters} > cold {cold_iters}"
    );
}

#[test]
fn an_empty_hint_or_warm_start_off_is_the_cold_solve_bit_for_bit() {
    let mut rng = Rng(11);
    let off = HqpSettings {
        warm_start: false,
        ..HqpSettings::default()
    };
    for _ in 0..500 {
        let p = mixed_problem(&mut rng);
        let (c, _) = cold(&p);
        let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
        let mut w = WorkingSets::new(&p.structure());
        assert_eq!(d.solve_from(&p, &mut w).expect("valid"), &c);
        let recorded = w.clone();
        let mut d = DenseHqp::new(&p, off).expect("structure");
        let mut w = random_sets(&mut rng, &p, 0.5);
        assert_eq!(d.solve_from(&p, &mut w).expect("valid"), &c);
        assert_eq!(
            w, recorded,
            "warm_start = false still records the working sets"
        );
    }
}

#[test]
fn bad_working_sets_are_errors_and_change_nothing() {
    let mut rng = Rng(3);
    let p = mixed_problem(&mut rng);
    let (c, _) = cold(&p);
    let mut d = DenseHqp::new(&p, HqpSettings::default()).expect("structure");
    let good = WorkingSets::new(&p.structure());
    let mut fewer_levels = good.clone();
    fewer_levels.levels.pop();
    let mut short_level = good.clone();
    short_level.levels[0].pop();
    let mut bad_side = good.clone();
    bad_side.levels[0][2] = 2;
    for (what, mut w) in [
        ("a level missing", fewer_levels),
        ("a row missing", short_level),
        ("side 2", bad_side),
    ] {
        let before = w.clone();
        let e = d.solve_from(&p, &mut w).expect_err(what);
        assert!(!e.to_string().is_empty(), "{what}");
        assert_eq!(w, before, "{what}: the working sets were changed");
    }
    assert_eq!(d.solve(&p).expect("valid"), &c, "the solver still works");
}
