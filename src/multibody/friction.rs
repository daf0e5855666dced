use crate::Error;

/// Joint friction of Gaz et al. (RA-L 2019, Table I), one sigmoid per joint:
/// `τ_f,i(q̇_i) = φ1/(1 + exp(−φ2 (q̇_i + φ3))) − φ1/(1 + exp(−φ2 φ3))`, which is zero at rest.
/// It adds to the rigid-body torque: `τ = M q̈ + C q̇ + g + τ_f`.
#[derive(Clone, Debug, PartialEq)]
pub struct GazFriction {
    /// Amplitude φ1 per joint [N·m].
    pub phi1: Vec<f64>,
    /// Slope φ2 per joint [s/rad].
    pub phi2: Vec<f64>,
    /// Offset φ3 per joint [rad/s].
    pub phi3: Vec<f64>,
}

impl GazFriction {
    /// The identified Panda parameters (Gaz et al. 2019, Table I).
    pub fn panda() -> Self {
        Self {
            phi1: vec![0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489],
            phi2: vec![5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336],
            phi3: vec![
                0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526,
            ],
        }
    }

    /// Number of joints the parameters are for.
    pub fn len(&self) -> usize {
        self.phi1.len()
    }

    /// True when there are no joints.
    pub fn is_empty(&self) -> bool {
        self.phi1.is_empty()
    }

    /// Friction torques for joint velocities `dq` into `tau_f`. Allocation-free.
    pub fn torque_into(&self, dq: &[f64], tau_f: &mut [f64]) -> Result<(), Error> {
        let n = self.len();
        crate::check::size("dq", dq.len(), n)?;
        crate::check::size("tau_f", tau_f.len(), n)?;
        for i in 0..n {
            let (p1, p2, p3) = (self.phi1[i], self.phi2[i], self.phi3[i]);
            tau_f[i] = p1 / (1.0 + (-p2 * (dq[i] + p3)).exp()) - p1 / (1.0 + (-p2 * p3).exp());
        }
        Ok(())
    }
}
