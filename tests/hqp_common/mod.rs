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

/// The degenerate families of DESIGN.md and the issue, by index `kind` (0–6).
pub const DEGENERATE_KINDS: [&str; 7] = [
    "design: bounds active at level 1, 1-D level 2",
    "duplicate rows",
    "zero rows",
    "parallel constraints",
    "lower == upper",
    "start outside the joint limits",
    "all at once",
];

pub fn degenerate_problem(rng: &mut Rng, kind: usize) -> HqpProblem {
    let n = 7;
    let all = kind == 6;
    let general = if kind == 1 || kind == 3 || all { 4 } else { 0 };
    let equalities = if (kind == 1 || kind == 2 || all) && rng.chance(0.5) {
        2
    } else {
        0
    };
    let levels = if kind == 0 { 2 } else { rng.int(2, 3) };
    let mut p = random_problem(
        rng,
        Shape {
            n,
            levels,
            general,
            equalities,
            rank1: 6,
            linear: 0,
        },
    );
    if kind == 0 {
        // Level 1 wants more than the velocity bounds allow; level 2 is one row.
        let vmax = DVector::from_fn(n, |_, _| rng.uniform(0.5, 2.5));
        let qd = DVector::from_fn(n, |i, _| vmax[i] * rng.uniform(-2.0, 2.0));
        p.levels[0].b = &p.levels[0].a * qd;
        let m2 = p.levels[1].a.nrows();
        p.levels[1].a = p.levels[1].a.rows(0, 1.min(m2)).into_owned();
        p.levels[1].b = p.levels[1].b.rows(0, 1).into_owned();
        p = with_level_rows(p, &[6, 1]);
        for i in 0..n {
            p.constraints.lower[i] = -vmax[i];
            p.constraints.upper[i] = vmax[i];
        }
    }
    if kind == 1 || all {
        // Duplicated task rows (same b: consistent; different b: least squares), duplicated
        // general and equality rows.
        let a = &mut p.levels[0].a;
        let r = a.row(0).into_owned();
        a.set_row(3, &r);
        if rng.chance(0.5) {
            p.levels[0].b[3] = p.levels[0].b[0];
        }
        let c = &mut p.constraints;
        let r = c.c.row(0).into_owned();
        c.c.set_row(1, &r);
        c.c_lower[1] = c.c_lower[0];
        c.c_upper[1] = c.c_upper[0] + rng.uniform(0.0, 0.5) * f64::from(u8::from(rng.chance(0.5)));
        if c.e.nrows() == 2 {
            let r = c.e.row(0).into_owned();
            c.e.set_row(1, &r);
            c.f[1] = c.f[0];
        }
    }
    if kind == 2 || all {
        let a = &mut p.levels[0].a;
        a.row_mut(2).fill(0.0);
        let last = p.levels.len() - 1;
        p.levels[last].a.row_mut(0).fill(0.0);
        if p.constraints.e.nrows() == 2 {
            p.constraints.e.row_mut(1).fill(0.0);
            p.constraints.f[1] = 0.0;
        }
    }
    if kind == 3 || all {
        // General rows parallel to box rows and to each other, often active together.
        let c = &mut p.constraints;
        let i = rng.int(0, n - 1);
        c.lower[i] = c.lower[i].max(-1.0);
        c.upper[i] = c.upper[i].min(1.0);
        c.c.row_mut(2).fill(0.0);
        c.c[(2, i)] = rng.uniform(0.5, 2.0);
        let s = c.c[(2, i)];
        // s χ_i ∈ [s lower_i, s upper_i]: the box row again, active whenever it is.
        c.c_lower[2] = s * c.lower[i];
        c.c_upper[2] = s * c.upper[i];
        let r = c.c.row(0).into_owned() * -2.0;
        c.c.set_row(3, &r);
        c.c_lower[3] = -2.0 * c.c_upper[0];
        c.c_upper[3] = -2.0 * c.c_lower[0];
    }
    if kind == 4 || all {
        for _ in 0..rng.int(1, 3) {
            let i = rng.int(0, n - 1);
            let v = p.constraints.lower[i].max(-1.0);
            p.constraints.lower[i] = v;
            p.constraints.upper[i] = v;
        }
    }
    if kind == 5 || all {
        for _ in 0..rng.int(1, 3) {
            let i = rng.int(0, n - 1);
            let (l, u) = if rng.chance(0.5) {
                (rng.uniform(0.05, 0.5), rng.uniform(0.6, 1.5))
            } else {
                (rng.uniform(-1.5, -0.6), rng.uniform(-0.5, -0.05))
            };
            p.constraints.lower[i] = l;
            p.constraints.upper[i] = u;
        }
    }
    if (kind == 3 || kind == 4 || kind == 5 || all)
        && (p.constraints.c.nrows() > 0 || p.constraints.e.nrows() > 0)
    {
        // Keep the general rows and equalities consistent with the new box.
        let c = &mut p.constraints;
        let inside = DVector::from_fn(n, |i, _| {
            let (l, u) = (c.lower[i].max(-2.0), c.upper[i].min(2.0));
            0.5 * (l + u)
        });
        let cx = &c.c * &inside;
        for j in 0..cx.len() {
            c.c_lower[j] = c.c_lower[j].min(cx[j]);
            c.c_upper[j] = c.c_upper[j].max(cx[j]);
        }
        c.f = &c.e * &inside;
    }
    p
}

/// The same problem with other level sizes (rows taken from the front).
pub fn with_level_rows(p: HqpProblem, rows: &[usize]) -> HqpProblem {
    let s = p.structure();
    let (mc, me) = (s.general_rows, s.equality_rows);
    let mut q = HqpProblem::new(p.n, rows, mc, me).expect("structure");
    for (k, l) in q.levels.iter_mut().enumerate() {
        let m = rows[k];
        l.a = p.levels[k].a.rows(0, m).into_owned();
        l.b = p.levels[k].b.rows(0, m).into_owned();
        l.linear = p.levels[k].linear.clone();
    }
    q.constraints = p.constraints;
    q
}

/// An infeasible problem: contradicting general rows, general rows against the box, or
/// inconsistent equalities (kind 0–2).
pub fn infeasible_problem(rng: &mut Rng, kind: usize) -> HqpProblem {
    let n = 7;
    let (general, equalities) = match kind {
        0 => (3, 0),
        1 => (2, 0),
        _ => (1, 2),
    };
    let levels = rng.int(2, 3);
    let mut p = random_problem(
        rng,
        Shape {
            n,
            levels,
            general,
            equalities,
            rank1: 6,
            linear: 0,
        },
    );
    let c = &mut p.constraints;
    match kind {
        0 => {
            // c₁ χ ≥ 1 and c₁ χ ≤ −1 (as two rows, the second scaled).
            let r = c.c.row(0).into_owned();
            c.c.set_row(1, &(r * 3.0));
            c.c_lower[0] = 1.0;
            c.c_upper[0] = f64::INFINITY;
            c.c_lower[1] = f64::NEG_INFINITY;
            c.c_upper[1] = -3.0;
        }
        1 => {
            // A row that the box cannot reach.
            for i in 0..n {
                c.lower[i] = -0.5;
                c.upper[i] = 0.5;
            }
            c.c.row_mut(0).fill(1.0);
            c.c_lower[0] = 5.0;
            c.c_upper[0] = 6.0;
        }
        _ => {
            // Two copies of one equality with different right-hand sides.
            let r = c.e.row(0).into_owned();
            c.e.set_row(1, &r);
            c.f[1] = c.f[0] + 1.0;
        }
    }
    p
}

/// `p` with its tasks scaled by 10^±3 and its box by 10^±2 (general rows and equalities follow
/// the box, so feasibility is kept).
pub fn rescaled(rng: &mut Rng, mut p: HqpProblem) -> HqpProblem {
    let task = 10f64.powf(rng.uniform(-3.0, 3.0));
    let space = 10f64.powf(rng.uniform(-2.0, 2.0));
    for l in &mut p.levels {
        l.a *= task;
        l.b *= task * space;
        l.linear *= task * task * space;
    }
    let c = &mut p.constraints;
    c.lower *= space;
    c.upper *= space;
    c.c_lower *= space;
    c.c_upper *= space;
    c.f *= space;
    p
}

/// One problem of the reliability mix and whether it is infeasible by construction:
/// Panda-shaped random (35 %), degenerate (30 %), rescaled (15 %), other sizes n = 2–12 with
/// 1–4 levels (10 %), infeasible (10 %).
pub fn reliability_problem(rng: &mut Rng) -> (HqpProblem, bool) {
    let u = rng.unit();
    if u < 0.35 {
        (mixed_problem(rng), false)
    } else if u < 0.65 {
        let kind = rng.int(0, 6);
        (degenerate_problem(rng, kind), false)
    } else if u < 0.80 {
        let p = mixed_problem(rng);
        (rescaled(rng, p), false)
    } else if u < 0.90 {
        let n = rng.int(2, 12);
        let shape = Shape {
            n,
            levels: rng.int(1, 4),
            general: rng.int(0, 3),
            equalities: rng.int(0, 2.min(n - 1)),
            rank1: rng.int(1, 6),
            linear: rng.int(0, 1) as u8,
        };
        (random_problem(rng, shape), false)
    } else {
        let kind = rng.int(0, 2);
        (infeasible_problem(rng, kind), true)
    }
}

/// A feasible random strict 3-level problem of n variables beyond the Panda's size (issue 15):
/// level rows n/2, n/3 and n/2 (level 1 rank deficient when `rank_deficient`), n/4 general
/// rows, `equalities` equality rows, linear terms as in [`Shape::linear`]; box and rows through
/// a point inside the box, the targets beyond it so that bounds are active.
pub fn large_problem(
    rng: &mut Rng,
    n: usize,
    equalities: usize,
    rank_deficient: bool,
    linear: u8,
) -> HqpProblem {
    let rows = [n.div_ceil(2), n.div_ceil(3), n.div_ceil(2)];
    let mc = n.div_ceil(4);
    let mut p = HqpProblem::new(n, &rows, mc, equalities).expect("valid structure");
    for (k, level) in p.levels.iter_mut().enumerate() {
        let m = level.a.nrows();
        level.a = if k == 0 && rank_deficient {
            low_rank(rng, m, n, m / 2)
        } else {
            rng.matrix(m, n)
        };
        level.b = &level.a * rng.vector(n, 1.5);
        level.linear = match linear {
            1 => level.a.transpose() * rng.vector(m, 0.5),
            2 if rng.chance(0.5) => rng.vector(n, 0.3),
            _ => DVector::zeros(n),
        };
    }
    let c = &mut p.constraints;
    for i in 0..n {
        let w = rng.uniform(0.3, 1.5);
        let center = rng.uniform(-0.3, 0.3);
        c.lower[i] = center - w;
        c.upper[i] = center + w;
    }
    let inside = DVector::from_fn(n, |i, _| {
        let (l, u) = (c.lower[i], c.upper[i]);
        l + (u - l) * rng.uniform(0.2, 0.8)
    });
    c.c = rng.matrix(mc, n);
    let cx = &c.c * &inside;
    for j in 0..mc {
        c.c_lower[j] = cx[j] - rng.uniform(0.1, 2.0);
        c.c_upper[j] = cx[j] + rng.uniform(0.1, 2.0);
    }
    c.e = rng.matrix(equalities, n);
    c.f = &c.e * &inside;
    p
}
