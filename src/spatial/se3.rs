use nalgebra::{Matrix3, Vector3};

/// A rigid transform `aMb`: maps coordinates in frame b to frame a, `p_a = R p_b + t`.
/// Pinocchio's `SE3`; `oMi` / `liMi` fields of [`crate::Data`] hold values of this type.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Se3 {
    /// Rotation `aRb` (orientation of b in a).
    pub rotation: Matrix3<f64>,
    /// Position of b's origin in a.
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// A transform from a rotation and a translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// The URDF `<origin xyz rpy>` convention: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self::new(rpy_to_matrix(rpy), Vector3::from(xyz))
    }

    /// Composition `aMc = aMb * bMc`.
    #[inline]
    pub fn compose(&self, other: &Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// The inverse `bMa`.
    pub fn inverse(&self) -> Se3 {
        let rt = self.rotation.transpose();
        Se3 {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// Maps a point given in b to a.
    #[inline]
    pub fn act_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }
}

/// `Rz(yaw) Ry(pitch) Rx(roll)` as used by URDF.
pub fn rpy_to_matrix([roll, pitch, yaw]: [f64; 3]) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Rotation by `angle` about the unit `axis` (Rodrigues' formula).
#[inline]
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}

/// Rotation by the rotation vector `v` (angle `|v|` about `v/|v|`); identity for `v = 0`.
#[inline]
pub fn axis_angle_vector(v: &Vector3<f64>) -> Matrix3<f64> {
    let angle = v.norm();
    if angle < 1e-300 {
        Matrix3::identity()
    } else {
        axis_angle(&(v / angle), angle)
    }
}

/// The rotation vector of `r` (log map of SO(3)): angle ∈ [0, π] times the unit axis. Robust at
/// 0 (no acos of a cosine rounded past 1) and at π (axis from the symmetric part).
pub fn log3(r: &Matrix3<f64>) -> Vector3<f64> {
    let s = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let sn = s.norm();
    let angle = sn.atan2(c);
    if sn > 1e-6 || c > 0.0 {
        // θ/sin θ → 1 as θ → 0; the series keeps full precision there.
        let k = if angle < 1e-4 {
            1.0 + angle * angle / 6.0
        } else {
            angle / sn
        };
        return s * k;
    }
    // θ near π: R ≈ 2 a aᵀ − I, so the axis is the largest column of (R + I)/2.
    let b = (r + Matrix3::identity()) * 0.5;
    let i = (0..3)
        .max_by(|&x, &y| b[(x, x)].total_cmp(&b[(y, y)]))
        .unwrap_or(0);
    let mut axis = b.column(i).into_owned() / b[(i, i)].max(1e-300).sqrt();
    if axis.dot(&s) < 0.0 {
        axis = -axis;
    }
    axis.normalize() * angle
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log3_inverts_axis_angle_everywhere() {
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        for angle in [
            0.0,
            1e-12,
            1e-7,
            1e-3,
            0.5,
            2.0,
            3.1,
            std::f64::consts::PI - 1e-9,
            std::f64::consts::PI,
        ] {
            let v = log3(&axis_angle(&axis, angle));
            assert!(v.iter().all(|x| x.is_finite()), "angle {angle}");
            // Within 1e-9 of π the skew part (sin θ) is below the symmetric part's rounding: the
            // axis is then good to ~1e-9 relative, and at exactly π ±axis are the same rotation.
            let tol = if angle > 3.1 { 1e-8 } else { 1e-9 };
            assert!(
                (v - axis * angle).norm() < tol || (angle > 3.1 && (v + axis * angle).norm() < tol),
                "angle {angle}: {v}"
            );
        }
        // A rotation whose trace rounds past 3 must not give NaN.
        let mut r = Matrix3::identity();
        r[(0, 0)] = 1.0 + 1e-15;
        assert!(log3(&r).iter().all(|x| x.is_finite()));
    }
}
