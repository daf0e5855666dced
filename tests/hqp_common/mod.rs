//! Random and degenerate HQP problems shared by the HQP test crates, from a deterministic RNG.
#![allow(dead_code)] // reason: each test crate uses its own subset of the helpers

use nalgebra::{DMatrix, DVector};
use preimpact::hqp::{HqpProblem, HqpSolution};

/// SplitMix64: small, deterministic, good enough for test data.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.unit().max(1e-300);
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
    /// Integer in [a, b].
    pub fn int(&mut self, a: usize, b: usize) -> usize {
        a + (self.next_u64() % (b - a + 1) as u64) as usize
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    pub fn matrix(&mut self, m: usize, n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(m, n, |_, _| self.normal())
    }
    pub fn vector(&mut self, m: usize, scale: f64) -> DVector<f64> {
        DVector::from_fn(m, |_, _| scale * self.normal())
    }
}

/// A random m × n matrix of rank `rank` (≤ min(m, n)).
pub fn low_rank(rng: &mut Rng, m: usize, n: usize, rank: usize) -> DMatrix<f64> {
    if rank >= m.min(n) {
        return rng.matrix(m, n);
    }
    rng.matrix(m, rank) * rng.matrix(rank, n)
}

/// Options of [`random_problem`].
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    pub n: usize,
    pub levels: usize,
    pub general: usize,
    pub equalities: usize,
    /// Rank of level 1's 6 × n matrix (6: full).
    pub rank1: usize,
    /// Linear terms: 0 none, 1 in the row space of A, 2 arbitrary.
    pub linear: u8,
}

/// A feasible random problem: level 1 is a 6-row task, the levels below have 1–7 rows; box
/// bounds tight enough to be active often; general rows and equalities through a point inside
/// the box.
pub fn random_problem(rng: &mut Rng, s: Shape) -> HqpProblem {
    let n = s.n;
    let mut rows = vec![6];
    for _ in 1..s.levels {
        rows.push(rng.int(1, 7));
    }
    let mut p = HqpProblem::new(n, &rows, s.general, s.equalities).expect("valid structure");
    for (k, level) in p.levels.iter_mut().enumerate() {
        let m = level.a.nrows();
        level.a = if k == 0 {
            low_rank(rng, m, n, s.rank1)
        } else if rng.chance(0.2) {
            let rank = rng.int(1, m.min(n));
            low_rank(rng, m, n, rank)
        } else {
            rng.matrix(m, n)
        };
        let size = rng.uniform(0.5, 3.0);
        level.b = rng.vector(m, size);
        level.linear = match s.linear {
            1 => level.a.transpose() * rng.vector(m, 0.5),
            2 if rng.chance(0.5) => rng.vector(n, 0.3),
            _ => DVector::zeros(n),
        };
    }
    let c = &mut p.constraints;
    for i in 0..n {
        let w = rng.uniform(0.05, 1.5);
        let center = rng.uniform(-0.5, 0.5);
        c.lower[i] = center - w * rng.uniform(0.2, 1.0);
        c.upper[i] = center + w * rng.uniform(0.2, 1.0);
        if rng.chance(0.05) {
            c.lower[i] = f64::NEG_INFINITY;
        }
        if rng.chance(0.05) {
            c.upper[i] = f64::INFINITY;
        }
    }
    let inside = DVector::from_fn(n, |i, _| {
        let (l, u) = (c.lower[i].max(-2.0), c.upper[i].min(2.0));
        l + (u - l) * rng.uniform(0.1, 0.9)
    });
    c.c = rng.matrix(s.general, n);
    let cx = &c.c * &inside;
    for j in 0..s.general {
        c.c_lower[j] = if rng.chance(0.15) {
            f64::NEG_INFINITY
        } else {
            cx[j] - rng.uniform(0.0, 1.0)
        };
        c.c_upper[j] = if rng.chance(0.15) {
            f64::INFINITY
        } else {
            cx[j] + rng.uniform(0.0, 1.0)
        };
    }
    c.e = rng.matrix(s.equalities, n);
    c.f = &c.e * &inside;
    p
}

/// Panda-shaped random problem of the main comparison: n = 7, 2 or 3 levels, often rank
/// deficient, sometimes with general rows, equalities and linear terms.
pub fn mixed_problem(rng: &mut Rng) -> HqpProblem {
    let shape = Shape {
        n: 7,
        levels: rng.int(2, 3),
        general: if rng.chance(0.4) { rng.int(1, 4) } else { 0 },
        equalities: if rng.chance(0.2) { rng.int(1, 2) } else { 0 },
        rank1: if rng.chance(0.3) { rng.int(3, 5) } else { 6 },
        linear: match rng.int(0, 9) {
            0..=5 => 0,
            6..=7 => 1,
            _ => 2,
        },
    };
    random_problem(rng, shape)
}

/// The level objective `½‖A χ − b‖² + ℓᵀχ`.
pub fn objective(p: &HqpProblem, k: usize, chi: &DVector<f64>) -> f64 {
    let l = &p.levels[k];
    0.5 * (&l.a * chi - &l.b).norm_squared() + l.linear.dot(chi)
}

/// Largest violation of the problem's constraints at χ (box, general rows, equalities), in the
/// problem's units.
pub fn violation(p: &HqpProblem, chi: &DVector<f64>) -> f64 {
    let c = &p.constraints;
    let mut v: f64 = 0.0;
    for i in 0..p.n {
        v = v.max(c.lower[i] - chi[i]).max(chi[i] - c.upper[i]);
    }
    let cx = &c.c * chi;
    for j in 0..cx.len() {
        v = v.max(c.c_lower[j] - cx[j]).max(cx[j] - c.c_upper[j]);
    }
    let ex = &c.e * chi;
    for i in 0..ex.len() {
        v = v.max((ex[i] - c.f[i]).abs());
    }
    v
}

/// Scale of level k's objective, for relative comparisons.
pub fn scale(p: &HqpProblem, k: usize) -> f64 {
    let l = &p.levels[k];
    1.0 + 0.5 * l.b.norm_squared() + l.linear.norm() + l.a.norm()
}

pub fn finite(s: &HqpSolution) -> bool {
    s.chi.iter().all(|x| x.is_finite()) && s.objective.iter().all(|x| x.is_finite())
}
