use crate::algorithm::{
    compute_mass_and_gravity, frame_jacobian, frame_jacobian_derivative_dot,
    mass_matrix_derivative_dot,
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
    x: Matrix6xX<f64>,
    bt: Matrix6xX<f64>,
    ct: Matrix6xX<f64>,
    p: DMatrix<f64>,
    q: Matrix6xX<f64>,
    t: Matrix6xX<f64>,
}

impl MeasureWorkspace {
    /// Buffers for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.nv;
        Self {
            w: 0.0,
            grad: DVector::zeros(n),
            jacobian: Matrix6xX::zeros(n),
            x: Matrix6xX::zeros(n),
            bt: Matrix6xX::zeros(n),
            ct: Matrix6xX::zeros(n),
            p: DMatrix::zeros(n, n),
            q: Matrix6xX::zeros(n),
            t: Matrix6xX::zeros(n),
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
/// Gradient: with `X = J⁺ᵀ = G⁻¹J`, `G = J Jᵀ`, `B = M Xᵀ`, `A = BᵀB` (so `w = sqrt(det A)`),
/// `∂w/∂q_k = w tr(A⁻¹ Bᵀ ∂B_k)`, which contracts to `w (⟨∂M_k, P⟩ + ⟨∂J_k, T⟩)` with
/// `C = B A⁻¹`, `P = C X`, `R = G⁻¹ Cᵀ M`, `S = R Xᵀ`, `T = R − (S + Sᵀ) J`; `∂M_k` and `∂J_k` are
/// the exact derivatives of [`crate::algorithm::mass_matrix_derivative`] and
/// [`crate::algorithm::frame_jacobian_derivative`], contracted without being formed.
pub fn impact_measure(
    model: &Model,
    data: &Data,
    ws: &mut MeasureWorkspace,
    frame: usize,
) -> Result<MeasureStatus, Error> {
    let Some(chol_g) = value(model, data, ws, frame)? else {
        return Ok(singular(ws));
    };
    let (w, m) = (ws.w, &data.mass_matrix);
    ws.x.copy_from(&ws.jacobian);
    chol_g.solve_mut(&mut ws.x);
    // Bᵀ = X M (M is symmetric), kept as 6 × nv.
    mul_into(&ws.x, m, &mut ws.bt);
    let Some(chol_a) = nalgebra::Cholesky::new(mul_transpose(&ws.bt, &ws.bt)) else {
        return Ok(singular(ws));
    };
    ws.ct.copy_from(&ws.bt);
    chol_a.solve_mut(&mut ws.ct);
    ws.ct.tr_mul_to(&ws.x, &mut ws.p);
    mul_into(&ws.ct, m, &mut ws.q);
    chol_g.solve_mut(&mut ws.q);
    let s = mul_transpose(&ws.q, &ws.x);
    let sym = s + s.transpose();
    for c in 0..model.nv {
        let col = ws.q.column(c) - sym * ws.jacobian.column(c);
        ws.t.set_column(c, &col);
    }
    for k in 0..model.nv {
        ws.grad[k] = w
            * (mass_matrix_derivative_dot(model, data, k, &ws.p)?
                + frame_jacobian_derivative_dot(model, data, frame, k, &ws.t)?);
    }
    Ok(MeasureStatus::Ok)
}

/// `|det R|` of the QR factorisation of `aᵀ` (n × 6, n ≥ 6) by Householder reflections on the
/// rows of `a`, which it overwrites. `|R_jj|` is the norm of what is left of column j at step j.
fn abs_det_r(a: &mut Matrix6xX<f64>) -> f64 {
    let n = a.ncols();
    let mut det = 1.0;
    for j in 0..6 {
        let norm = (j..n).map(|c| a[(j, c)] * a[(j, c)]).sum::<f64>().sqrt();
        det *= norm;
        if norm == 0.0 {
            return 0.0;
        }
        a[(j, j)] += if a[(j, j)] > 0.0 { norm } else { -norm };
        let v2: f64 = (j..n).map(|c| a[(j, c)] * a[(j, c)]).sum();
        for r in j + 1..6 {
            let f = 2.0 * (j..n).map(|c| a[(j, c)] * a[(r, c)]).sum::<f64>() / v2;
            for c in j..n {
                a[(r, c)] -= f * a[(j, c)];
            }
        }
    }
    det
}

/// `out = a m` for a 6 × n and an n × n matrix. nalgebra's `gemm` hands dynamic sizes to
/// `matrixmultiply`, which allocates packing buffers on every call; these sizes need none.
fn mul_into(a: &Matrix6xX<f64>, m: &DMatrix<f64>, out: &mut Matrix6xX<f64>) {
    for c in 0..m.ncols() {
        let col = a * m.column(c);
        out.set_column(c, &col);
    }
}

/// `a bᵀ` for two 6 × n matrices, without a temporary.
fn mul_transpose(a: &Matrix6xX<f64>, b: &Matrix6xX<f64>) -> Matrix6<f64> {
    let mut out = Matrix6::zeros();
    for r in 0..6 {
        for c in 0..6 {
            out[(r, c)] = a.row(r).dot(&b.row(c));
        }
    }
    out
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

/// Jacobian, `w` into `ws.w`, and the Cholesky factor of `G = J Jᵀ` (`None`: J is rank deficient).
fn value(
    model: &Model,
    data: &Data,
    ws: &mut MeasureWorkspace,
    frame: usize,
) -> Result<Option<nalgebra::Cholesky<f64, nalgebra::U6>>, Error> {
    check::size("measure workspace", ws.grad.len(), model.nv)?;
    if model.nv < 6 {
        return Ok(None);
    }
    frame_jacobian(model, data, frame, &mut ws.jacobian)?;
    let g = mul_transpose(&ws.jacobian, &ws.jacobian);
    let scale = g.diagonal().amax().max(f64::MIN_POSITIVE);
    let chol_g = match nalgebra::Cholesky::new(g) {
        Some(c)
            if c.l_dirty()
                .diagonal()
                .iter()
                .all(|&l| l * l > SINGULAR_PIVOT * scale) =>
        {
            c
        }
        _ => return Ok(None),
    };
    // w from two QR factorisations, which keeps the conditioning of J and M unsquared: with
    // Jᵀ = Q R and M Jᵀ = Q₃ R₃, det(J⁺ᵀ M² J⁺) = det(R₃)² / det(R)⁴, so w = |det R₃| / det(R)².
    ws.x.copy_from(&ws.jacobian);
    let det_r = abs_det_r(&mut ws.x);
    mul_into(&ws.jacobian, &data.mass_matrix, &mut ws.bt);
    ws.w = abs_det_r(&mut ws.bt) / (det_r * det_r);
    Ok(Some(chol_g))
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
