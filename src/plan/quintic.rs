use crate::spatial::Se3;
use nalgebra::{Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A scalar quintic `p(t) = Σ c_k t^k` on `[0, T]` meeting position, velocity and acceleration
/// at both ends; evaluated outside `[0, T]` it is held at the nearest end (velocity kept).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quintic {
    c: [f64; 6],
    duration: f64,
}

impl Quintic {
    /// The quintic from `(p0, v0, a0)` at 0 to `(p1, v1, a1)` at `duration` (> 0).
    pub fn new(start: [f64; 3], end: [f64; 3], duration: f64) -> Self {
        let t = duration.max(1e-9);
        let [p0, v0, a0] = start;
        let [p1, v1, a1] = end;
        let (t2, t3, t4, t5) = (t * t, t * t * t, t.powi(4), t.powi(5));
        let c3 =
            (20.0 * (p1 - p0) - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3);
        let c4 = (30.0 * (p0 - p1) + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2)
            / (2.0 * t4);
        let c5 = (12.0 * (p1 - p0) - 6.0 * (v1 + v0) * t - (a0 - a1) * t2) / (2.0 * t5);
        Self {
            c: [p0, v0, 0.5 * a0, c3, c4, c5],
            duration: t,
        }
    }

    /// Duration \[s\].
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Whether the duration is finite and > 0 and the coefficients finite (a restored
    /// snapshot's quintic must be).
    pub fn is_valid(&self) -> bool {
        self.duration.is_finite() && self.duration > 0.0 && self.c.iter().all(|c| c.is_finite())
    }

    /// Position, velocity and acceleration at `t` (clamped to `[0, T]`; never panics, also
    /// for a restored quintic with a bad duration).
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let t = t.min(self.duration).max(0.0);
        let c = &self.c;
        let p = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let v = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
        let a = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        [p, v, a]
    }
}

/// A straight-line tool motion between two poses, timed by a quintic in the path parameter
/// `s ∈ [0, 1]`; the orientation turns about one fixed axis with the same timing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    start: Se3,
    end: Se3,
    /// World-frame rotation vector from the start to the end orientation.
    turn: Vector3<f64>,
    timing: Quintic,
    t0: f64,
}

impl Segment {
    /// From `start` at time `t0` to `end` at `t0 + duration`, at rest at the start and ending with
    /// linear speed `end_speed` along the line (m/s; 0 for rest-to-rest), zero accelerations.
    pub fn new(start: Se3, end: Se3, t0: f64, duration: f64, end_speed: f64) -> Self {
        let length = (end.translation - start.translation).norm();
        let ds_end = if length > 1e-12 {
            end_speed / length
        } else {
            0.0
        };
        let turn = crate::spatial::log3(&(end.rotation * start.rotation.transpose()));
        Self {
            start,
            end,
            turn,
            timing: Quintic::new([0.0, 0.0, 0.0], [1.0, ds_end, 0.0], duration),
            t0,
        }
    }

    /// A segment that holds `pose` from `t0` on.
    pub fn hold(pose: Se3, t0: f64) -> Self {
        Self::new(pose, pose, t0, 1.0, 0.0)
    }

    /// Checks a restored segment: finite times, a valid timing, proper rotations, finite
    /// positions and turn.
    pub fn validate(&self) -> Result<(), crate::Error> {
        let bad = |what: &str| {
            Err(crate::Error::InvalidProblem(format!(
                "planner segment: {what}"
            )))
        };
        if !self.t0.is_finite() || !self.timing.is_valid() {
            return bad("its timing is not finite with a duration > 0");
        }
        for pose in [&self.start, &self.end] {
            if !pose.translation.iter().all(|x| x.is_finite()) {
                return bad("a position is not finite");
            }
            let r = &pose.rotation;
            if (r.transpose() * r - nalgebra::Matrix3::identity()).amax() > 1e-6
                || r.determinant() < 0.0
            {
                return bad("a rotation is not a rotation matrix");
            }
        }
        if !self.turn.iter().all(|x| x.is_finite()) {
            return bad("the turn is not finite");
        }
        Ok(())
    }

    /// Start time \[s\].
    pub fn t0(&self) -> f64 {
        self.t0
    }

    /// End time \[s\].
    pub fn t_end(&self) -> f64 {
        self.t0 + self.timing.duration()
    }

    /// The end pose.
    pub fn end(&self) -> Se3 {
        self.end
    }

    /// Pose and world twist (linear, angular) at time `t`; before `t0` the start, after the end
    /// the end pose at rest (use [`Segment::end_velocity`] to continue a moving end).
    pub fn eval(&self, t: f64) -> (Se3, Vector6<f64>) {
        let [s, ds, _] = self.timing.eval(t - self.t0);
        let dp = self.end.translation - self.start.translation;
        let position = self.start.translation + dp * s;
        let rotation = crate::spatial::axis_angle_vector(&(self.turn * s)) * self.start.rotation;
        let moving = (t - self.t0) >= 0.0 && (t - self.t0) <= self.timing.duration();
        let ds = if moving { ds } else { 0.0 };
        let v = dp * ds;
        let w = self.turn * ds;
        (
            Se3::new(rotation, position),
            Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z),
        )
    }

    /// Linear velocity at the end of the segment [m/s].
    pub fn end_velocity(&self) -> Vector3<f64> {
        let [_, ds, _] = self.timing.eval(self.timing.duration());
        (self.end.translation - self.start.translation) * ds
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_meets_its_boundary_conditions() {
        let q = Quintic::new([0.1, -0.2, 0.3], [1.0, 0.5, -0.4], 2.0);
        let a = q.eval(0.0);
        let b = q.eval(2.0);
        for (x, y) in a.iter().zip([0.1, -0.2, 0.3]) {
            assert!((x - y).abs() < 1e-12);
        }
        for (x, y) in b.iter().zip([1.0, 0.5, -0.4]) {
            assert!((x - y).abs() < 1e-12);
        }
        // v and a are the derivatives of p (central differences).
        let h = 1e-6;
        for t in [0.3, 1.0, 1.7] {
            let [_, v, acc] = q.eval(t);
            let (pp, pm) = (q.eval(t + h), q.eval(t - h));
            assert!(((pp[0] - pm[0]) / (2.0 * h) - v).abs() < 1e-7);
            assert!(((pp[1] - pm[1]) / (2.0 * h) - acc).abs() < 1e-7);
        }
    }

    #[test]
    fn segment_ends_moving_at_the_requested_speed() {
        let a = Se3::new(nalgebra::Matrix3::identity(), Vector3::new(0.5, 0.0, 0.3));
        let b = Se3::new(nalgebra::Matrix3::identity(), Vector3::new(0.5, 0.0, 0.25));
        let seg = Segment::new(a, b, 1.0, 2.0, 0.03);
        assert!((seg.end_velocity() - Vector3::new(0.0, 0.0, -0.03)).norm() < 1e-12);
        let (p, v) = seg.eval(3.0);
        assert!((p.translation - b.translation).norm() < 1e-12);
        assert!((v[2] + 0.03).abs() < 1e-12);
        let (p0, v0) = seg.eval(0.5);
        assert_eq!(p0.translation, a.translation);
        assert_eq!(v0, Vector6::zeros());
    }
}
