use super::{Force, Motion, Se3};
use nalgebra::{Matrix3, Vector3};
use std::ops::{Add, AddAssign};

/// Rigid-body inertia in a body frame: mass, centre of mass and rotational inertia about the
/// centre of mass (Pinocchio's `Inertia(m, c, I_c)`; a URDF `<inertial>`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass \[kg\].
    pub mass: f64,
    /// Centre of mass in the body frame \[m\].
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body-frame axes [kg·m²].
    pub inertia_com: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    /// The inertia of nothing.
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// A body from mass, centre of mass and rotational inertia about the centre of mass.
    pub fn new(mass: f64, com: Vector3<f64>, inertia_com: Matrix3<f64>) -> Self {
        Self {
            mass,
            com,
            inertia_com,
        }
    }

    /// The same body seen from frame a, given `aMb` with `self` expressed in b.
    pub fn transformed(&self, a_m_b: &Se3) -> Inertia {
        Inertia {
            mass: self.mass,
            com: a_m_b.act_point(&self.com),
            inertia_com: a_m_b.rotation * self.inertia_com * a_m_b.rotation.transpose(),
        }
    }

    /// This body expressed in the world, given the world placement `oMb` of its frame.
    #[inline]
    pub fn to_world(&self, o_m_b: &Se3) -> WorldInertia {
        let c = o_m_b.act_point(&self.com);
        let r = &o_m_b.rotation;
        WorldInertia {
            mass: self.mass,
            first_moment: c * self.mass,
            inertia_origin: r * self.inertia_com * r.transpose() + parallel_axis(self.mass, &c),
        }
    }
}

/// `m (|c|² E − c cᵀ)`: Steiner's term moving a rotational inertia from the centre of mass to a
/// point at `−c` from it.
#[inline]
fn parallel_axis(mass: f64, c: &Vector3<f64>) -> Matrix3<f64> {
    (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * mass
}

impl Add for Inertia {
    type Output = Inertia;
    /// The inertia of two bodies rigidly joined (both expressed in the same frame).
    fn add(self, o: Inertia) -> Inertia {
        let mass = self.mass + o.mass;
        if mass <= 0.0 {
            return Inertia {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia_com: self.inertia_com + o.inertia_com,
            };
        }
        let com = (self.com * self.mass + o.com * o.mass) / mass;
        let inertia_com = self.inertia_com
            + parallel_axis(self.mass, &(self.com - com))
            + o.inertia_com
            + parallel_axis(o.mass, &(o.com - com));
        Inertia {
            mass,
            com,
            inertia_com,
        }
    }
}

/// A spatial inertia expressed with world axes at the world origin, in the form whose sum over
/// bodies is the composite inertia: mass `m`, first moment `h = m c`, and rotational inertia about
/// the world origin `I_O = I_c + m(|c|² E − c cᵀ)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WorldInertia {
    /// Mass \[kg\].
    pub mass: f64,
    /// First moment of mass `m c` [kg·m].
    pub first_moment: Vector3<f64>,
    /// Rotational inertia about the world origin [kg·m²].
    pub inertia_origin: Matrix3<f64>,
}

impl WorldInertia {
    /// The momentum `I v` of a body moving with twist `v` (world axes, world origin):
    /// `p = m v − h × ω`, `L = I_O ω + h × v`.
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        Force {
            linear: v.linear * self.mass - self.first_moment.cross(&v.angular),
            angular: self.inertia_origin * v.angular + self.first_moment.cross(&v.linear),
        }
    }
}

impl AddAssign for WorldInertia {
    #[inline]
    fn add_assign(&mut self, o: WorldInertia) {
        self.mass += o.mass;
        self.first_moment += o.first_moment;
        self.inertia_origin += o.inertia_origin;
    }
}
