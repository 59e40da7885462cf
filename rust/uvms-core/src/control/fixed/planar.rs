//! The in-plane backend of the fixed-size loop, for planar models (the paper's system):
//! kinematics, task error and Jacobians on the in-plane poses of [`crate::dynamics::planar`], the
//! SMC's terms by `crate::dynamics::planar::rnea_two_velocity` and [`crate::dynamics::planar::crba`]. For a
//! planar model at a pure-pitch attitude these equal the spatial ones exactly (up to
//! rounding): every rotation is about y, so the out-of-plane rows are zero and the
//! in-plane rows need only the in-plane components ([`crate::dynamics::planar`]).

use super::{spatial, Backend, ControlDynamics, PoseError, TaskKinematics, VehiclePose};
use crate::control::trajectory::{rotation_vector, TipTarget};
use crate::dynamics::data::Data;
use crate::dynamics::planar::{self, about_y, Pose2, TwoVelocityOut};
use crate::model::Model;
use nalgebra::{Matrix3, SVector, UnitQuaternion, Vector3};

/// sin and cos of each joint angle, near the angles last computed in full: by the angle
/// addition formulas with a Taylor series for the small difference d (|d| ≤ 1/16, series
/// truncated below 1e-20), equal to `sin_cos` to rounding. The resolutions of one reference
/// period and the controller at the plant state all evaluate joint angles within a few
/// milliradians of each other, so almost every evaluation takes the short path.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
struct TrigCache {
    angle: [f64; planar::MAX_BODIES],
    sin: [f64; planar::MAX_BODIES],
    cos: [f64; planar::MAX_BODIES],
}

impl TrigCache {
    fn new() -> Self {
        Self {
            angle: [f64::NAN; planar::MAX_BODIES],
            sin: [0.0; planar::MAX_BODIES],
            cos: [1.0; planar::MAX_BODIES],
        }
    }

    #[inline]
    fn sin_cos(&mut self, k: usize, x: f64) -> (f64, f64) {
        let d = x - self.angle[k];
        if d.abs() <= 0.0625 {
            let d2 = d * d;
            // sin d to d⁹/9! and cos d to d¹⁰/10! (the next terms are below 2⁻⁶⁰ of the
            // results for |d| ≤ 1/16), by Estrin's scheme in d²: this is where the
            // kinematics of each resolution start, on the reference's critical path.
            let d4 = d2 * d2;
            let d8 = d4 * d4;
            let sd = d
                * ((1.0 - d2 * (1.0 / 6.0))
                    + d4 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))
                    + d8 * (1.0 / 362880.0));
            let cd = (1.0 - d2 * 0.5)
                + d4 * (1.0 / 24.0 - d2 * (1.0 / 720.0))
                + d8 * (1.0 / 40320.0 - d2 * (1.0 / 3628800.0));
            let (sa, ca) = (self.sin[k], self.cos[k]);
            (sa * cd + ca * sd, ca * cd - sa * sd)
        } else {
            let (s, c) = x.sin_cos();
            self.angle[k] = x;
            self.sin[k] = s;
            self.cos[k] = c;
            (s, c)
        }
    }
}

/// In-plane kinematics and dynamics, with the per-model constants precomputed.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct Planar {
    data: Data,
    trig: TrigCache,
    /// The tool frame in the last link's frame.
    tip: Pose2,
    /// The y coordinate of the tool frame relative to the vehicle's (rotations about y do
    /// not change it).
    tip_y: f64,
    /// Per body: mass / M and volume / V (M, V the model's totals; V = 0 gives zeros),
    /// with the in-plane centres of gravity and buoyancy in the body frame.
    mass_frac: [f64; planar::MAX_BODIES],
    volume_frac: [f64; planar::MAX_BODIES],
    com: [(f64, f64); planar::MAX_BODIES],
    cob: [(f64, f64); planar::MAX_BODIES],
    /// The y coordinate of r_CG − r_CB relative to the vehicle (a model constant).
    d_y: f64,
    buoyant: bool,
}

impl Planar {
    /// Whether `model` is planar in the exact sense of [`planar::model_is_planar`], with
    /// a tool frame rotated about y and at most [`planar::MAX_BODIES`] bodies.
    pub fn applies(model: &Model) -> bool {
        planar::model_is_planar(model)
            && about_y(&model.tip.rot)
            && model.bodies.len() <= planar::MAX_BODIES
    }

    pub fn new(model: &Model) -> Self {
        // The y coordinate of each body frame relative to the vehicle's.
        let mut body_y = vec![0.0; model.bodies.len()];
        for (k, j) in model.joints.iter().enumerate() {
            body_y[k + 1] = body_y[k] + j.origin.pos.y;
        }
        let last = body_y[body_y.len() - 1];
        let m_tot: f64 = model.bodies.iter().map(|b| b.mass).sum();
        let v_tot: f64 = model.bodies.iter().map(|b| b.volume).sum();
        let buoyant = v_tot > 0.0;
        let mut mass_frac = [0.0; planar::MAX_BODIES];
        let mut volume_frac = [0.0; planar::MAX_BODIES];
        let mut com = [(0.0, 0.0); planar::MAX_BODIES];
        let mut cob = [(0.0, 0.0); planar::MAX_BODIES];
        let (mut gy, mut by) = (0.0, 0.0);
        for (k, (b, y)) in model.bodies.iter().zip(&body_y).enumerate() {
            mass_frac[k] = b.mass / m_tot;
            volume_frac[k] = if buoyant { b.volume / v_tot } else { 0.0 };
            com[k] = (b.com.x, b.com.z);
            cob[k] = (b.cob.x, b.cob.z);
            gy += (y + b.com.y) * mass_frac[k];
            by += (y + b.cob.y) * volume_frac[k];
        }
        Self {
            data: Data::new(model),
            trig: TrigCache::new(),
            tip: Pose2::of(&model.tip),
            tip_y: last + model.tip.pos.y,
            mass_frac,
            volume_frac,
            com,
            cob,
            // Without volume r_CB is the vehicle origin (y offset 0).
            d_y: gy - if buoyant { by } else { 0.0 },
            buoyant,
        }
    }

    /// In-plane poses of every body for (`pose`, `q`) (the attitude must be a pure pitch:
    /// the planar reference and plant keep it one exactly); returns the attitude matrix.
    fn update(&mut self, model: &Model, pose: VehiclePose<'_>, q: &[f64]) -> Matrix3<f64> {
        let rot = pose.attitude.to_rotation_matrix().into_inner();
        debug_assert!(
            about_y(&rot),
            "the planar backend needs a pure-pitch attitude"
        );
        let trig = &mut self.trig;
        planar::update_with(model, &mut self.data, pose.position, &rot, |k| {
            trig.sin_cos(k, model.joints[k].axis.y * q[k])
        });
        rot
    }
}

/// The rotation angle about y of a rotation about y from its (cos, sin) = (R₀₀, R₀₂), as
/// the rotation vector of [`rotation_vector`] gives it (in (−π, π]).
///
/// Small angles (|s| ≤ c/16, i.e. |angle| < 3.6°, which the controller's tracking errors
/// almost always are) take the odd series of atan(s/c) to x¹³ (the next term is below
/// 2⁻⁵⁹ of the result), equal to `atan2` to rounding and several times cheaper.
#[inline]
fn angle(c: f64, s: f64) -> f64 {
    if c > 0.0 && s.abs() <= 0.0625 * c {
        let x = s / c;
        let x2 = x * x;
        // Estrin's scheme in x² (depth 3 multiplications instead of Horner's 6: this sits
        // on the resolver's critical path, task error → ζ_d).
        let x4 = x2 * x2;
        let x8 = x4 * x4;
        let p01 = 1.0 - x2 * (1.0 / 3.0);
        let p23 = 1.0 / 5.0 - x2 * (1.0 / 7.0);
        let p45 = 1.0 / 9.0 - x2 * (1.0 / 11.0);
        let q0 = p01 + x4 * p23;
        let q1 = p45 + x4 * (1.0 / 13.0);
        x * (q0 + x8 * q1)
    } else {
        s.atan2(c)
    }
}

/// asin x: for |x| ≤ 1/16 (pitch within 3.6°) the series to x¹³ (the next term is below
/// 2⁻⁶¹ of the result), equal to `asin` to rounding; else `asin`.
#[inline]
fn asin(x: f64) -> f64 {
    if x.abs() <= 0.0625 {
        let x2 = x * x;
        let x4 = x2 * x2;
        let x8 = x4 * x4;
        // Coefficients (2n)! / (4ⁿ (n!)² (2n + 1)), by Estrin's scheme in x².
        let p01 = 1.0 + x2 * (1.0 / 6.0);
        let p23 = 3.0 / 40.0 + x2 * (5.0 / 112.0);
        let p45 = 35.0 / 1152.0 + x2 * (63.0 / 2816.0);
        let q0 = p01 + x4 * p23;
        let q1 = p45 + x4 * (231.0 / 13312.0);
        x * (q0 + x8 * q1)
    } else {
        x.asin()
    }
}

impl<const N: usize> Backend<N> for Planar {
    fn task(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
        target: &TipTarget,
        out: &mut TaskKinematics<N>,
    ) {
        let rot = self.update(model, pose, q);
        let bodies = &self.data.planar.bodies;
        let nb = model.bodies.len();
        let base = bodies[0].world;
        let y0 = pose.position.y;
        let tip = bodies[nb - 1].world.compose(&self.tip);
        let tip_y = y0 + self.tip_y;
        // Task error: the target rotation is about y in the planar tasks; otherwise the
        // general log map of R_d Rᵀ.
        let eo_y = if about_y(&target.rotation) {
            let (cd, sd) = (target.rotation[(0, 0)], target.rotation[(0, 2)]);
            let (ct, st) = (tip.r00, tip.r02);
            [0.0, angle(cd * ct + sd * st, sd * ct - cd * st), 0.0]
        } else {
            let r = Matrix3::new(tip.r00, 0.0, tip.r02, 0.0, 1.0, 0.0, tip.r20, 0.0, tip.r22);
            rotation_vector(&(target.rotation * r.transpose())).into()
        };
        out.error = [
            target.position.x - tip.px,
            target.position.y - tip_y,
            target.position.z - tip.pz,
            eo_y[0],
            eo_y[1],
            eo_y[2],
        ];
        // Centres of gravity and buoyancy (each body's mass and volume as fractions of the
        // totals, so r_CG and r_CB need no division), and the centre Jacobian's columns
        // from the sums over each joint's subtree: the same terms as the general
        // `centre_jacobians`, in a different order of rounding.
        // (N ≥ nb: the bodies are the joints and the vehicle; sized N, not MAX_BODIES, so
        // that no large array is zeroed per call.)
        let mut pts = [(0.0, 0.0, 0.0, 0.0); N];
        let (mut dx, mut dz) = (0.0, 0.0);
        for (k, (s, p)) in bodies.iter().zip(pts.iter_mut()).enumerate().take(nb) {
            let (gx, gz) = s.world.transform_point(self.com[k].0, self.com[k].1);
            let (bx, bz) = s.world.transform_point(self.cob[k].0, self.cob[k].1);
            *p = (gx, gz, bx, bz);
            dx += gx * self.mass_frac[k] - bx * self.volume_frac[k];
            dz += gz * self.mass_frac[k] - bz * self.volume_frac[k];
        }
        if !self.buoyant {
            dx -= pose.position.x;
            dz -= pose.position.z;
        }
        let d = Vector3::new(dx, self.d_y, dz);
        // Tool Jacobian rows x, z, ω_y and centre Jacobian rows x, z (the others are zero).
        let (rx, rz) = (tip.px - base.px, tip.pz - base.pz);
        out.jac[(0, 0)] = base.r00;
        out.jac[(2, 0)] = base.r20;
        out.jac[(0, 1)] = base.r02;
        out.jac[(2, 1)] = base.r22;
        out.jac[(0, 2)] = rz;
        out.jac[(2, 2)] = -rx;
        out.jac[(4, 2)] = 1.0;
        out.jd[(0, 2)] = d.z;
        out.jd[(2, 2)] = -d.x;
        // Σ over the subtree of (m/M) p_G − (V/V_tot) p_B and of m/M − V/V_tot.
        let (mut sx, mut sz, mut sw) = (0.0, 0.0, 0.0);
        for i in (1..nb).rev() {
            let w = &bodies[i].world;
            let (gx, gz, bx, bz) = pts[i];
            let (fm, fv) = (self.mass_frac[i], self.volume_frac[i]);
            sx += gx * fm - bx * fv;
            sz += gz * fm - bz * fv;
            sw += fm - fv;
            let a = model.joints[i - 1].axis.y;
            let col = 3 + i - 1;
            // axis × (p − p_w) with axis = a e_y: a (Δz, ·, −Δx).
            out.jac[(0, col)] = a * (tip.pz - w.pz);
            out.jac[(2, col)] = -a * (tip.px - w.px);
            out.jac[(4, col)] = a;
            out.jd[(0, col)] = a * (sz - w.pz * sw);
            out.jd[(2, col)] = -a * (sx - w.px * sw);
        }
        out.d = d;
        if !out.attitude {
            return;
        }
        // Roll and pitch as `redundancy::roll_pitch` gives them for a rotation about y by θ:
        // roll 0 (π past ±90°, with the ZYX pitch then π − θ), and the Euler-rate map at
        // them from the matrix entries (sin roll = 0, cos roll = ±1, cos pitch = |R₂₂|).
        // atan2(±0, r22) without the call: ±0 for r22 > 0 (or +0), ±π for r22 < 0 (or −0).
        let (r21, r22) = (rot[(2, 1)], rot[(2, 2)]);
        out.roll = if r21 == 0.0 && !r22.is_nan() {
            if r22 > 0.0 || (r22 == 0.0 && r22.is_sign_positive()) {
                r21
            } else {
                std::f64::consts::PI.copysign(r21)
            }
        } else {
            r21.atan2(r22)
        };
        out.pitch = -asin(rot[(2, 0)].clamp(-1.0, 1.0));
        let c_roll = if rot[(2, 2)] < 0.0 { -1.0 } else { 1.0 };
        let (c_pitch, s_pitch) = (rot[(2, 2)].abs(), -rot[(2, 0)]);
        out.euler_rate = Matrix3::new(
            1.0,
            0.0,
            c_roll * s_pitch / c_pitch,
            0.0,
            c_roll,
            0.0,
            0.0,
            0.0,
            c_roll / c_pitch,
        );
    }

    fn pose_error(
        &self,
        actual: VehiclePose<'_>,
        desired: VehiclePose<'_>,
        (v, w): (&Vector3<f64>, &Vector3<f64>),
        (vd, wd): (&Vector3<f64>, &Vector3<f64>),
    ) -> PoseError {
        let pitch_only = |a: &UnitQuaternion<f64>| a.i == 0.0 && a.k == 0.0;
        if !(pitch_only(actual.attitude) && pitch_only(desired.attitude)) {
            return spatial::pose_error(actual, desired, (v, w), (vd, wd));
        }
        let r = actual.attitude.to_rotation_matrix().into_inner();
        let rd = desired.attitude.to_rotation_matrix().into_inner();
        let (c, s) = (r[(0, 0)], r[(0, 2)]);
        let (cd, sd) = (rd[(0, 0)], rd[(0, 2)]);
        // R_e = Rᵀ R_d, a rotation about y by θ_d − θ.
        let (ce, se) = (c * cd + s * sd, c * sd - s * cd);
        let dp = desired.position - actual.position;
        let ep = Vector3::new(c * dp.x - s * dp.z, dp.y, s * dp.x + c * dp.z);
        let wy = w.y;
        PoseError {
            position: ep,
            orientation: Vector3::new(0.0, angle(ce, se), 0.0),
            // −ω × e_p + R_e v_d − v with ω = ω_y e_y.
            position_rate: Vector3::new(
                -wy * ep.z + ce * vd.x + se * vd.z - v.x,
                vd.y - v.y,
                wy * ep.x - se * vd.x + ce * vd.z - v.z,
            ),
            // J_r⁻¹(e_o) is the identity on the y axis.
            orientation_rate: Vector3::new(0.0, wd.y - wy, 0.0),
        }
    }

    fn dynamics(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
        zeta: &SVector<f64, N>,
        zeta_r: &SVector<f64, N>,
        zeta_r_dot: &SVector<f64, N>,
        out: &mut ControlDynamics<N>,
    ) {
        self.update(model, pose, q);
        planar::rnea_two_velocity(
            model,
            &mut self.data,
            zeta.as_slice(),
            zeta_r.as_slice(),
            zeta_r_dot.as_slice(),
            TwoVelocityOut {
                tau: out.tau.as_mut_slice(),
                unit_mass: out.unit_mass.as_mut_slice(),
                unit_coriolis: out.unit_coriolis.as_mut_slice(),
                unit_gravity: out.unit_gravity.as_mut_slice(),
            },
        );
        planar::crba(model, &mut self.data);
        out.mass.copy_from(&self.data.mass);
    }
}

#[cfg(test)]
mod tests {
    use super::{angle, asin, TrigCache};

    #[test]
    fn the_small_pitch_series_equals_asin_to_rounding() {
        for k in -3000..=3000 {
            let x = k as f64 * (0.1 / 3000.0);
            for v in [x, x * (1.0 + 1e-15), x.next_up()] {
                let (ours, libm) = (asin(v), v.asin());
                assert!(
                    (ours - libm).abs() <= 2.0 * f64::EPSILON * libm.abs(),
                    "asin {v}: {ours} vs {libm}"
                );
            }
        }
        assert_eq!(asin(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(asin(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(asin(1.0), 1.0f64.asin());
        assert!(asin(f64::NAN).is_nan());
    }

    #[test]
    fn the_trig_cache_equals_sin_cos_to_rounding() {
        let mut cache = TrigCache::new();
        // Walk an angle in steps up to 0.05 rad (within and past the series' range) and
        // back, around several bases.
        let mut x = -3.0f64;
        let mut step = 0.0137f64;
        for i in 0..20_000 {
            if i % 997 == 0 {
                step = -step * 1.7;
                if step.abs() > 0.2 {
                    step = 0.0011f64.copysign(step);
                }
            }
            x += step;
            let (s, c) = cache.sin_cos(0, x);
            let (s0, c0) = x.sin_cos();
            assert!(
                (s - s0).abs() <= 3.0 * f64::EPSILON && (c - c0).abs() <= 3.0 * f64::EPSILON,
                "x {x}: ({s}, {c}) vs ({s0}, {c0})"
            );
        }
    }

    #[test]
    fn the_small_angle_series_equals_atan2_to_rounding() {
        // Angles across the series' range and past it, as unit (cos, sin) pairs and scaled.
        for k in -2000..=2000 {
            let a = k as f64 * 1e-4 * std::f64::consts::PI;
            for scale in [1.0, 1.0 + 1e-15, 0.75] {
                let (s, c) = a.sin_cos();
                let (s, c) = (s * scale, c * scale);
                let (ours, libm) = (angle(c, s), s.atan2(c));
                assert!(
                    (ours - libm).abs() <= 4.0 * f64::EPSILON * libm.abs(),
                    "angle {a}: {ours} vs {libm}"
                );
            }
        }
        assert_eq!(angle(1.0, 0.0), 0.0);
        assert_eq!(angle(1.0, -0.0).to_bits(), (-0.0f64).atan2(1.0).to_bits());
        assert_eq!(angle(-1.0, 0.0), std::f64::consts::PI);
        assert!(angle(f64::NAN, 0.1).is_nan() && angle(1.0, f64::NAN).is_nan());
    }
}
