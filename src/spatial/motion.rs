use nalgebra::Vector3;
use std::ops::{Add, AddAssign, Mul, Sub};

/// A spatial velocity or acceleration (twist), linear part first, both expressed in one frame at
/// one point (here: world axes, world origin). Pinocchio's `Motion`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// Linear part (velocity of the point the twist is expressed at).
    pub linear: Vector3<f64>,
    /// Angular part.
    pub angular: Vector3<f64>,
}

/// A spatial force (wrench), force first then moment, in the same frame/point convention as
/// [`Motion`]. Pinocchio's `Force`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    /// Linear force.
    pub linear: Vector3<f64>,
    /// Moment about the expression point.
    pub angular: Vector3<f64>,
}

impl Motion {
    /// The zero twist.
    pub fn zero() -> Self {
        Self::default()
    }

    /// `self ×ₘ m` (Featherstone's `crm(v) m`): the derivative of a twist `m` moving with `self`.
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            linear: self.angular.cross(&m.linear) + self.linear.cross(&m.angular),
            angular: self.angular.cross(&m.angular),
        }
    }

    /// `self ×* f` (Featherstone's `crf(v) f`): the derivative of a wrench `f` moving with `self`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            linear: self.angular.cross(&f.linear),
            angular: self.angular.cross(&f.angular) + self.linear.cross(&f.linear),
        }
    }

    /// The power pairing `mᵀ f`.
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.linear.dot(&f.linear) + self.angular.dot(&f.angular)
    }

    /// Velocity, at point `p`, of the rigid-body velocity field this twist describes at the origin.
    #[inline]
    pub fn linear_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.linear + self.angular.cross(p)
    }
}

impl Add for Motion {
    type Output = Motion;
    #[inline]
    fn add(self, o: Motion) -> Motion {
        Motion {
            linear: self.linear + o.linear,
            angular: self.angular + o.angular,
        }
    }
}

impl Sub for Motion {
    type Output = Motion;
    #[inline]
    fn sub(self, o: Motion) -> Motion {
        Motion {
            linear: self.linear - o.linear,
            angular: self.angular - o.angular,
        }
    }
}

impl Mul<f64> for Motion {
    type Output = Motion;
    #[inline]
    fn mul(self, s: f64) -> Motion {
        Motion {
            linear: self.linear * s,
            angular: self.angular * s,
        }
    }
}

impl Force {
    /// The zero wrench.
    pub fn zero() -> Self {
        Self::default()
    }
}

impl Add for Force {
    type Output = Force;
    #[inline]
    fn add(self, o: Force) -> Force {
        Force {
            linear: self.linear + o.linear,
            angular: self.angular + o.angular,
        }
    }
}

impl AddAssign for Force {
    #[inline]
    fn add_assign(&mut self, o: Force) {
        self.linear += o.linear;
        self.angular += o.angular;
    }
}
