//! End-effector (tool-frame) trajectories for the redundancy resolution (paper Sec. 5):
//! hold a pose, or move along a straight line with a cubic (or quintic) time scaling,
//! position and orientation together.
//!
//! Frames and units: every quantity is in the earth frame (NED, z down), m, rad, s. The
//! orientation is the tool → earth rotation matrix; angular velocities and accelerations
//! are earth-frame vectors. A line turns the tool about one fixed earth-frame axis:
//! `R(t) = Exp(s(t) δ) R₀` with `δ = log(R₁ R₀ᵀ)` (rotation vector, |δ| < π), so that
//! `ω(t) = ṡ(t) δ` and `ω̇(t) = s̈(t) δ` exactly. Sampling never allocates.

use crate::error::ControlError;
use crate::spatial::Pose;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Time scaling s(τ) on τ = (t − t₀)/T ∈ [0, 1], with s(0) = 0, s(1) = 1 and zero
/// velocity at both ends.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TimeScaling {
    /// s = 3τ² − 2τ³ (the paper's "cubic polynomial" profile; acceleration jumps at the
    /// ends).
    #[default]
    Cubic,
    /// s = 10τ³ − 15τ⁴ + 6τ⁵ (also zero acceleration at both ends).
    Quintic,
}

impl TimeScaling {
    /// (s, ds/dτ, d²s/dτ²) at τ, clamped to [0, 1] (constant outside).
    pub fn eval(self, tau: f64) -> (f64, f64, f64) {
        if tau <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if tau >= 1.0 {
            return (1.0, 0.0, 0.0);
        }
        self.interior(tau)
    }

    /// [`Self::eval`] inside (0, 1): its polynomials, for `f64` and lanes alike.
    #[inline(always)]
    pub(crate) fn interior<T: crate::lanes::Arith>(self, tau: T) -> (T, T, T) {
        let t2 = tau * tau;
        match self {
            TimeScaling::Cubic => (
                t2 * 3.0 - t2 * 2.0 * tau,
                tau * 6.0 - t2 * 6.0,
                T::from(6.0) - tau * 12.0,
            ),
            TimeScaling::Quintic => {
                let t3 = t2 * tau;
                (
                    t3 * 10.0 - t3 * 15.0 * tau + t3 * 6.0 * t2,
                    t2 * 30.0 - t3 * 60.0 + t2 * 30.0 * t2,
                    tau * 60.0 - t2 * 180.0 + t3 * 120.0,
                )
            }
        }
    }
}

impl std::str::FromStr for TimeScaling {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, crate::error::UnknownName> {
        match s {
            "cubic" => Ok(Self::Cubic),
            "quintic" => Ok(Self::Quintic),
            _ => Err(crate::error::UnknownName::new(
                "time scaling",
                s,
                "`cubic` or `quintic`",
            )),
        }
    }
}

/// The desired tool frame at one instant, earth frame.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct TipTarget {
    /// Tool-frame origin, m.
    pub position: Vector3<f64>,
    /// Tool → earth rotation.
    pub rotation: Matrix3<f64>,
    /// ṗ, m/s.
    pub linear_velocity: Vector3<f64>,
    /// ω (earth frame), rad/s.
    pub angular_velocity: Vector3<f64>,
    /// p̈, m/s².
    pub linear_acceleration: Vector3<f64>,
    /// ω̇ (earth frame), rad/s².
    pub angular_acceleration: Vector3<f64>,
}

impl TipTarget {
    /// At rest at `pose`.
    pub fn at_rest(pose: &Pose) -> Self {
        Self {
            position: pose.pos,
            rotation: pose.rot,
            linear_velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            linear_acceleration: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        }
    }

    /// The earth-frame twist [ṗ; ω] as a 6-array (linear first).
    pub fn twist(&self) -> [f64; 6] {
        let (v, w) = (self.linear_velocity, self.angular_velocity);
        [v.x, v.y, v.z, w.x, w.y, w.z]
    }
}

/// A tool-frame trajectory in the earth frame. `Copy` (under 400 bytes): store one per
/// environment.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
// The line's precomputed turn makes it larger than a hold; both stay inline (one per
// environment, sampled on the controller's hot path), so no box.
#[allow(clippy::large_enum_variant)]
pub enum TipTrajectory {
    /// Hold one pose for all t.
    Hold { pose: Pose },
    /// Straight line from `start` to `end`, position and orientation with the same time
    /// scaling, over [t₀, t₀ + T]; holds `start` before and `end` after.
    Line {
        start: Pose,
        end: Pose,
        /// δ = log(R₁ R₀ᵀ), earth-frame rotation vector, rad.
        rotation: Vector3<f64>,
        start_time: f64,
        duration: f64,
        scaling: TimeScaling,
        /// |δ| (rad) and, with u = δ/|δ| and K = u× (the cross-product matrix), K R₀ and
        /// K² R₀ (zeros without a turn): Exp(s δ) R₀ = R₀ + sin(s|δ|) K R₀ +
        /// (1 − cos(s|δ|)) K² R₀ (Rodrigues), so that sampling needs no matrix product.
        turn_angle: f64,
        turn_cross: Matrix3<f64>,
        turn_cross2: Matrix3<f64>,
    },
}

/// Rotation vector (axis · angle, rad) of a rotation matrix (log map), |angle| ≤ π.
/// Robust for angles near 0 and π and for matrices a few ulps from orthonormal (via the
/// quaternion of Shepperd's method and atan2, no acos).
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    rotation_vector_with(r, f64::atan2)
}

/// [`rotation_vector`] with its angle atan2(s, w) taken from `atan2(s, w)` (s ≥ 0, w ≥ 0),
/// e.g. [`crate::trig::angle`]'s series for the small rotations of a tracking error.
#[inline]
pub fn rotation_vector_with(r: &Matrix3<f64>, atan2: impl Fn(f64, f64) -> f64) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let (w, v) = (q.scalar(), q.imag());
    let (w, v) = if w < 0.0 { (-w, -v) } else { (w, v) };
    let s = v.norm();
    if s < 1e-12 {
        // θ ≈ 2 s: φ = 2 v (1 + O(θ²)).
        return v * (2.0 / w.max(1e-300));
    }
    v * (2.0 * atan2(s, w) / s)
}

/// Rotation matrix of a rotation vector (exp map).
pub fn rotation_exp(v: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::from_scaled_axis(*v).matrix()
}

impl TipTrajectory {
    /// Hold `pose` (tool frame → earth).
    pub fn hold(pose: Pose) -> Self {
        TipTrajectory::Hold { pose }
    }

    /// A straight line from `start` to `end` over `duration` s beginning at `start_time`.
    /// Errors when the duration is not a finite positive number or the turn is a half
    /// revolution (axis undefined).
    pub fn line(
        start: Pose,
        end: Pose,
        start_time: f64,
        duration: f64,
        scaling: TimeScaling,
    ) -> Result<Self, ControlError> {
        if !(duration.is_finite() && duration > 0.0) {
            return Err(ControlError::config(
                "duration",
                format!("expected a finite time > 0 s, got {duration}"),
            ));
        }
        if !start_time.is_finite() {
            return Err(ControlError::config(
                "start_time",
                format!("expected a finite time, got {start_time}"),
            ));
        }
        let rotation = rotation_vector(&(end.rot * start.rot.transpose()));
        if rotation.norm() > std::f64::consts::PI - 1e-9 {
            return Err(ControlError::config(
                "end rotation",
                "a half turn from the start has no unique axis",
            ));
        }
        let turn_angle = rotation.norm();
        let cross = if turn_angle > 0.0 {
            (rotation / turn_angle).cross_matrix()
        } else {
            Matrix3::zeros()
        };
        Ok(TipTrajectory::Line {
            start,
            end,
            rotation,
            start_time,
            duration,
            scaling,
            turn_angle,
            turn_cross: cross * start.rot,
            turn_cross2: cross * (cross * start.rot),
        })
    }

    /// A line that moves the tool by `delta_position` (earth frame, m) and turns it by the
    /// earth-frame rotation vector `delta_rotation` (rad): `R₁ = Exp(δ) R₀`.
    pub fn line_by(
        start: Pose,
        delta_position: Vector3<f64>,
        delta_rotation: Vector3<f64>,
        start_time: f64,
        duration: f64,
        scaling: TimeScaling,
    ) -> Result<Self, ControlError> {
        let end = Pose::new(
            rotation_exp(&delta_rotation) * start.rot,
            start.pos + delta_position,
        );
        Self::line(start, end, start_time, duration, scaling)
    }

    /// The time after which the target is at rest.
    pub fn end_time(&self) -> f64 {
        match self {
            TipTrajectory::Hold { .. } => 0.0,
            TipTrajectory::Line {
                start_time,
                duration,
                ..
            } => start_time + duration,
        }
    }

    /// The final pose.
    pub fn final_pose(&self) -> Pose {
        match self {
            TipTrajectory::Hold { pose } => *pose,
            TipTrajectory::Line { end, .. } => *end,
        }
    }

    /// Whether the target is at rest at time `t` (s), and on which side of the motion:
    /// `Some(false)` before it starts (and always for a hold), `Some(true)` after it ends,
    /// `None` while moving (or for a NaN time). Two times with the same `Some` side give
    /// bit-identical [`Self::sample`]s.
    pub fn rest_side(&self, t: f64) -> Option<bool> {
        if t.is_nan() {
            return None;
        }
        match self {
            TipTrajectory::Hold { .. } => Some(false),
            TipTrajectory::Line {
                start_time,
                duration,
                ..
            } => {
                // The same τ and the same tests as `sample` and `TimeScaling::eval`.
                let tau = (t - start_time) / duration;
                if tau <= 0.0 {
                    Some(false)
                } else if tau >= 1.0 {
                    Some(true)
                } else {
                    None
                }
            }
        }
    }

    /// The target at time `t` (s) into `out`.
    pub fn sample(&self, t: f64, out: &mut TipTarget) {
        self.sample_with(t, out, f64::sin_cos);
    }

    /// [`Self::sample`] with (sin, cos) of the turn's angle from `sin_cos` (which must equal
    /// `f64::sin_cos` to rounding; e.g. a [`crate::trig::TrigCache`]).
    pub fn sample_with(
        &self,
        t: f64,
        out: &mut TipTarget,
        sin_cos: impl FnOnce(f64) -> (f64, f64),
    ) {
        match self {
            TipTrajectory::Hold { pose } => *out = TipTarget::at_rest(pose),
            TipTrajectory::Line {
                start,
                end,
                rotation,
                start_time,
                duration,
                scaling,
                turn_angle,
                turn_cross,
                turn_cross2,
            } => {
                let tau = (t - start_time) / duration;
                let (s, ds, dds) = scaling.eval(tau);
                let (sd, sdd) = (ds / duration, dds / (duration * duration));
                let dp = end.pos - start.pos;
                out.position = start.pos + dp * s;
                let (sn, cs) = sin_cos(s * turn_angle);
                let vers = 1.0 - cs;
                for k in 0..9 {
                    out.rotation[k] = start.rot[k] + sn * turn_cross[k] + vers * turn_cross2[k];
                }
                out.linear_velocity = dp * sd;
                out.angular_velocity = rotation * sd;
                out.linear_acceleration = dp * sdd;
                out.angular_acceleration = rotation * sdd;
            }
        }
    }

    /// The target at time `t` (convenience).
    pub fn at(&self, t: f64) -> TipTarget {
        let mut out = TipTarget::at_rest(&Pose::identity());
        self.sample(t, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalings_have_their_boundary_conditions() {
        for sc in [TimeScaling::Cubic, TimeScaling::Quintic] {
            assert_eq!(sc.eval(0.0), (0.0, 0.0, 0.0));
            assert_eq!(sc.eval(1.0), (1.0, 0.0, 0.0));
            let (s, ds, _) = sc.eval(0.5);
            assert!((s - 0.5).abs() < 1e-15 && ds > 0.0);
            // Derivatives by central differences.
            for tau in [0.1, 0.37, 0.8] {
                let h = 1e-6;
                let (a, da, dda) = sc.eval(tau);
                let (p, dp, _) = sc.eval(tau + h);
                let (m, dm, _) = sc.eval(tau - h);
                assert!(((p - m) / (2.0 * h) - da).abs() < 1e-8);
                assert!(((dp - dm) / (2.0 * h) - dda).abs() < 1e-6);
                assert!((0.0..=1.0).contains(&a));
            }
        }
        let (_, _, a) = TimeScaling::Quintic.eval(1e-9);
        assert!(a.abs() < 1e-6);
    }

    /// A turning line from t = 0.5 s to 6.5 s, and its start.
    fn test_line() -> (Pose, TipTrajectory) {
        let start = Pose::from_xyz_rpy([0.2, 0.0, 1.0], [0.1, 0.5, -0.3]);
        let traj = TipTrajectory::line_by(
            start,
            Vector3::new(3.0, 0.5, 2.0),
            Vector3::new(0.1, 0.35, 0.2),
            0.5,
            6.0,
            TimeScaling::Cubic,
        )
        .unwrap();
        (start, traj)
    }

    #[test]
    fn samples_on_one_rest_side_are_identical() {
        let (start, traj) = test_line();
        let bits = |t: f64| {
            let p = traj.at(t);
            let mut v: Vec<u64> = p.position.iter().map(|x| x.to_bits()).collect();
            v.extend(p.rotation.iter().map(|x| x.to_bits()));
            v.extend(p.twist().iter().map(|x| x.to_bits()));
            v.extend(p.linear_acceleration.iter().map(|x| x.to_bits()));
            v.extend(p.angular_acceleration.iter().map(|x| x.to_bits()));
            v
        };
        // The edges are τ = 0 and τ = 1 as `sample` computes τ.
        let end = 0.5 + 6.0;
        for (side, times) in [
            (Some(false), [-3.0, 0.0, 0.5]),
            (Some(true), [end, end + 1e-3, 40.0]),
        ] {
            for t in times {
                assert_eq!(traj.rest_side(t), side, "t {t}");
                assert_eq!(bits(t), bits(times[0]), "t {t}");
            }
        }
        for t in [0.5f64.next_up(), 3.0, end.next_down()] {
            assert_eq!(traj.rest_side(t), None, "t {t}");
        }
        assert_eq!(traj.rest_side(f64::NAN), None);
        // Just inside the motion the target differs from the rest on either side.
        assert_ne!(bits(0.5 + 1e-3), bits(0.5));
        assert_ne!(bits(end - 1e-3), bits(end));
        let hold = TipTrajectory::hold(start);
        assert_eq!(hold.rest_side(-1e9), Some(false));
        assert_eq!(hold.rest_side(f64::NAN), None);
    }

    #[test]
    fn line_rotation_is_the_exponential_of_the_scaled_turn() {
        let (start, traj) = test_line();
        let delta = Vector3::new(0.1, 0.35, 0.2);
        for t in [0.6, 1.7, 3.5, 5.0, 6.4] {
            let p = traj.at(t);
            let s = TimeScaling::Cubic.eval((t - 0.5) / 6.0).0;
            let want = rotation_exp(&(delta * s)) * start.rot;
            assert!((p.rotation - want).amax() < 4.0 * f64::EPSILON, "t {t}");
            let ortho = p.rotation.transpose() * p.rotation - Matrix3::identity();
            assert!(ortho.amax() < 4.0 * f64::EPSILON, "t {t}");
        }
        // No turn: the start rotation exactly.
        let flat = TipTrajectory::line_by(
            start,
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::zeros(),
            0.0,
            2.0,
            TimeScaling::Quintic,
        )
        .unwrap();
        assert_eq!(flat.at(0.7).rotation, start.rot);
    }

    #[test]
    fn line_velocity_matches_differences() {
        let (start, traj) = test_line();
        let p0 = traj.at(0.0);
        assert!((p0.position - start.pos).norm() < 1e-15);
        let p1 = traj.at(10.0);
        assert!((p1.position - Vector3::new(3.2, 0.5, 3.0)).norm() < 1e-14);
        let want = rotation_exp(&Vector3::new(0.1, 0.35, 0.2)) * start.rot;
        assert!((p1.rotation - want).norm() < 1e-12);
        for t in [0.9, 2.0, 4.4] {
            let h = 1e-6;
            let (a, b, c) = (traj.at(t - h), traj.at(t), traj.at(t + h));
            let v = (c.position - a.position) / (2.0 * h);
            assert!((v - b.linear_velocity).norm() < 1e-7);
            // ω from Ṙ Rᵀ = [ω]×.
            let w = (c.rotation - a.rotation) / (2.0 * h) * b.rotation.transpose();
            let w = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            assert!((w - b.angular_velocity).norm() < 1e-7);
            let acc = (c.linear_velocity - a.linear_velocity) / (2.0 * h);
            assert!((acc - b.linear_acceleration).norm() < 1e-6);
        }
    }

    #[test]
    fn bad_lines_are_rejected() {
        let p = Pose::identity();
        assert!(TipTrajectory::line(p, p, 0.0, 0.0, TimeScaling::Cubic).is_err());
        assert!(TipTrajectory::line(p, p, 0.0, f64::NAN, TimeScaling::Cubic).is_err());
        let half = Pose::new(
            rotation_exp(&Vector3::new(0.0, std::f64::consts::PI, 0.0)),
            p.pos,
        );
        assert!(TipTrajectory::line(p, half, 0.0, 1.0, TimeScaling::Cubic).is_err());
    }
}
