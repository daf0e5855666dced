use crate::algorithm::{
    compute_mass_and_gravity, frame_jacobian, frame_jacobian_derivative_dot_into,
    mass_matrix_derivative_dot_into,
};
use crate::{check, Data, Error, Model};
use nalgebra::{DMatrix, DVector, Matrix6, Matrix6xX};

/// Whether the measure could be evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum MeasureStatus {
    /// `w` and `∇w` are valid.
    Ok,
    /// The Jacobian lost rank (`J Jᵀ` not positive definite): `J⁺` and hence `w` are undefined;
    /// `w` and `∇w` are set to 0 so that a task built on them does nothing.
    Singular,
}

/// Preallocated buffers of [`impact_measure`], for one model. After [`MeasureWorkspace::new`]
/// evaluations allocate nothing.
#[derive(Clone, Debug)]
pub struct MeasureWorkspace {
    /// The measure `w(q)` of the last evaluation (eq. 12).
    pub w: f64,
    /// Its gradient `∇w(q)`, dim nv.
    pub grad: DVector<f64>,
    /// The frame Jacobian J (6 × nv) of the last evaluation.
    pub jacobian: Matrix6xX<f64>,
    /// `K = J M` (6 × nv).
    jm: Matrix6xX<f64>,
    /// What a QR factorisation overwrites (6 × nv).
    scratch: Matrix6xX<f64>,
    /// `G⁻¹ J` with `G = J Jᵀ` (6 × nv).
    x: Matrix6xX<f64>,
    /// `Y = H⁻¹ K` with `H = K Kᵀ = J M² Jᵀ` (6 × nv).
    y: Matrix6xX<f64>,
    /// `P = Yᵀ J` (nv × nv), paired with `∂M/∂q_k`.
    p: DMatrix<f64>,
    /// `T = Y M − 2 G⁻¹ J` (6 × nv), paired with `∂J/∂q_k`.
    t: Matrix6xX<f64>,
    /// The gradient's M part, `⟨∂M/∂q_k, P⟩` (dim nv).
    dm: DVector<f64>,
}

impl MeasureWorkspace {
    /// Buffers for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.nv;
        Self {
            w: 0.0,
            grad: DVector::zeros(n),
            jacobian: Matrix6xX::zeros(n),
            jm: Matrix6xX::zeros(n),
            scratch: Matrix6xX::zeros(n),
            x: Matrix6xX::zeros(n),
            y: Matrix6xX::zeros(n),
            p: DMatrix::zeros(n, n),
            t: Matrix6xX::zeros(n),
            dm: DVector::zeros(n),
        }
    }
}

/// Relative pivot below which `J Jᵀ` counts as singular.
const SINGULAR_PIVOT: f64 = 1e-10;

/// Walker's dynamic impact measure (eq. 12) at `frame`,
/// `w(q) = sqrt(det(J⁺ᵀ M Mᵀ J⁺))` with `J` the 6 × nv frame Jacobian and `J⁺ = Jᵀ(J Jᵀ)⁻¹`,
/// and its exact gradient, into `ws.w` and `ws.grad`. Allocation-free.
///
/// Assumes [`compute_mass_and_gravity`] (or [`crate::algorithm::crba`]) was last called at the
/// current q (a controller has just done so); [`impact_measure_at`] does it itself.
///
/// Gradient: with `G = J Jᵀ`, `K = J M` and `H = K Kᵀ = J M² Jᵀ`, eq. 12 is
/// `w = sqrt(det H) / det G`, so `∂ ln w = ½ tr(H⁻¹ ∂H) − tr(G⁻¹ ∂G)`, which contracts to
/// `∂w/∂q_k = w (⟨∂M_k, P⟩ + ⟨∂J_k, T⟩)` with `Y = H⁻¹ K`, `P = Yᵀ J`, `T = Y M − 2 G⁻¹ J`.
/// `G` and `H` are never formed: the two QR factorisations that give w, `Jᵀ = Q R` and
/// `Kᵀ = Q₃ R₃`, give `G = RᵀR` and `H = R₃ᵀR₃`, so each solve is two triangular 6 × 6 solves with
/// the conditioning of J and K, not of their squares. `∂M_k` and `∂J_k` are the exact derivatives
/// of [`crate::algorithm::mass_matrix_derivative`] and
/// [`crate::algorithm::frame_jacobian_derivative`], contracted for all k in one pass without being
/// formed ([`mass_matrix_derivative_dot_into`], [`frame_jacobian_derivative_dot_into`]).
pub fn impact_measure(
    model: &Model,
    data: &Data,
    ws: &mut MeasureWorkspace,
    frame: usize,
) -> Result<MeasureStatus, Error> {
    let Some(Factors { r, r3 }) = value(model, data, ws, frame)? else {
        return Ok(singular(ws));
    };
    if r3.diagonal().iter().any(|&d| d == 0.0 || !d.is_finite()) {
        return Ok(singular(ws));
    }
    let (w, m) = (ws.w, &data.mass_matrix);
    ws.x.copy_from(&ws.jacobian);
    gram_solve_mut(&r, &mut ws.x);
    ws.y.copy_from(&ws.jm);
    gram_solve_mut(&r3, &mut ws.y);
    mul_into(&ws.y, m, &mut ws.t);
    for (t, x) in ws.t.iter_mut().zip(ws.x.iter()) {
        *t -= 2.0 * x;
    }
    ws.y.tr_mul_to(&ws.jacobian, &mut ws.p);
    mass_matrix_derivative_dot_into(model, data, &ws.p, ws.dm.as_mut_slice())?;
    frame_jacobian_derivative_dot_into(model, data, frame, &ws.t, ws.grad.as_mut_slice())?;
    for (g, dm) in ws.grad.iter_mut().zip(ws.dm.iter()) {
        *g = w * (*g + dm);
    }
    Ok(MeasureStatus::Ok)
}

/// The triangular factors of [`value`]'s two QR factorisations: `Jᵀ = Q R`, `(J M)ᵀ = Q₃ R₃`.
struct Factors {
    r: Matrix6<f64>,
    r3: Matrix6<f64>,
}

/// `b ← (Rᵀ R)⁻¹ b` for an upper triangular R with a non-zero diagonal.
fn gram_solve_mut(r: &Matrix6<f64>, b: &mut Matrix6xX<f64>) {
    r.tr_solve_upper_triangular_mut(b);
    r.solve_upper_triangular_mut(b);
}

/// The R (6 × 6, upper triangular) of the QR factorisation of `aᵀ` (n × 6, n ≥ 6) by Householder
/// reflections on the rows of `a`, which it overwrites. `|R_jj|` is the norm of what is left of
/// column j at step j; after step j, `a[(r, j)]` (r > j) holds `R_jr`. A zero column ends the
/// factorisation with the rest of R zero.
fn householder_r(a: &mut Matrix6xX<f64>) -> Matrix6<f64> {
    let n = a.ncols();
    let mut r = Matrix6::zeros();
    for j in 0..6 {
        let norm = (j..n).map(|c| a[(j, c)] * a[(j, c)]).sum::<f64>().sqrt();
        if norm == 0.0 {
            return r;
        }
        let sign = if a[(j, j)] > 0.0 { 1.0 } else { -1.0 };
        r[(j, j)] = -sign * norm;
        a[(j, j)] += sign * norm;
        let v2: f64 = (j..n).map(|c| a[(j, c)] * a[(j, c)]).sum();
        for row in j + 1..6 {
            let f = 2.0 * (j..n).map(|c| a[(j, c)] * a[(row, c)]).sum::<f64>() / v2;
            for c in j..n {
                a[(row, c)] -= f * a[(j, c)];
            }
            r[(j, row)] = a[(row, j)];
        }
    }
    r
}

fn abs_det(r: &Matrix6<f64>) -> f64 {
    r.diagonal().iter().map(|d| d.abs()).product()
}

/// `out = a m` for a 6 × n and an n × n matrix. nalgebra's `gemm` hands dynamic sizes to
/// `matrixmultiply`, which allocates packing buffers on every call; these sizes need none.
fn mul_into(a: &Matrix6xX<f64>, m: &DMatrix<f64>, out: &mut Matrix6xX<f64>) {
    for c in 0..m.ncols() {
        let col = a * m.column(c);
        out.set_column(c, &col);
    }
}

/// `w` alone (eq. 12) into `ws.w`, from the same assumptions as [`impact_measure`]; what a
/// finite-difference gradient would evaluate 2n times. Allocation-free.
pub fn impact_measure_value(
    model: &Model,
    data: &Data,
    ws: &mut MeasureWorkspace,
    frame: usize,
) -> Result<MeasureStatus, Error> {
    Ok(match value(model, data, ws, frame)? {
        Some(_) => MeasureStatus::Ok,
        None => singular(ws),
    })
}

/// Jacobian, `K = J M`, `w` into `ws.w`, and the factors R, R₃ (`None`: J is rank deficient, a
/// pivot `R_jj² = L_jj²` of `G = J Jᵀ` below [`SINGULAR_PIVOT`] times G's largest diagonal entry).
fn value(
    model: &Model,
    data: &Data,
    ws: &mut MeasureWorkspace,
    frame: usize,
) -> Result<Option<Factors>, Error> {
    check::size("measure workspace", ws.grad.len(), model.nv)?;
    if model.nv < 6 {
        return Ok(None);
    }
    frame_jacobian(model, data, frame, &mut ws.jacobian)?;
    let scale = (0..6)
        .map(|r| ws.jacobian.row(r).norm_squared())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    ws.scratch.copy_from(&ws.jacobian);
    let r = householder_r(&mut ws.scratch);
    if !r.diagonal().iter().all(|&l| l * l > SINGULAR_PIVOT * scale) {
        return Ok(None);
    }
    // w from two QR factorisations, which keeps the conditioning of J and M unsquared: with
    // Jᵀ = Q R and M Jᵀ = Q₃ R₃, det(J⁺ᵀ M² J⁺) = det(R₃)² / det(R)⁴, so w = |det R₃| / det(R)².
    mul_into(&ws.jacobian, &data.mass_matrix, &mut ws.jm);
    ws.scratch.copy_from(&ws.jm);
    let r3 = householder_r(&mut ws.scratch);
    let det_r = abs_det(&r);
    ws.w = abs_det(&r3) / (det_r * det_r);
    Ok(Some(Factors { r, r3 }))
}

fn singular(ws: &mut MeasureWorkspace) -> MeasureStatus {
    ws.w = 0.0;
    ws.grad.fill(0.0);
    MeasureStatus::Singular
}

/// [`impact_measure`] at configuration `q`, computing the kinematics and M(q) first. Allocation-free.
pub fn impact_measure_at(
    model: &Model,
    data: &mut Data,
    ws: &mut MeasureWorkspace,
    q: &[f64],
    frame: usize,
) -> Result<MeasureStatus, Error> {
    compute_mass_and_gravity(model, data, q)?;
    impact_measure(model, data, ws, frame)
}
