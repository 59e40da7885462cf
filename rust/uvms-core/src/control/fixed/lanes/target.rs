//! The tool target on lanes: `FixedLoop::sample` (with [`TipTrajectory::sample_with`]
//! and the line's trigonometry cache) for the entries a planar resolution reads, lane by
//! lane, bit for bit.
//!
//! A lane keeps the last sampled values and time as its controller does, and samples
//! again only where the controller would (a new time that is not at rest on the same
//! side of the motion). At the end of a period the controller's full target is rebuilt
//! from the last sample's time and its (sin, cos) ([`LTarget::write`]).

use super::resolve::LaneTrig;
use super::ZERO;
use crate::control::trajectory::{TimeScaling, TipTarget, TipTrajectory};
use crate::lanes::{build, F64s, Mask, LANES};

/// Column-major indices in a 3 x 3 matrix of R₀₀, R₀₂ (read) and R₀₁, R₁₀, R₁₂, R₂₁, R₁₁
/// (`about_y`'s test).
const ENTRIES: [usize; 7] = [0, 6, 3, 1, 7, 5, 4];

/// A group's tool trajectories, lane by lane: a line's constants, or a hold's pose (as a
/// line's start, with `hold` set).
#[derive(Default)]
pub(super) struct LLines {
    hold: Mask,
    quintic: Mask,
    start_time: F64s,
    duration: F64s,
    /// Start origin x, z and end − start x, z.
    start: [F64s; 2],
    delta: [F64s; 2],
    /// The turn's rotation vector, y.
    turn_y: F64s,
    turn_angle: F64s,
    /// [`ENTRIES`] of R₀, K R₀ and K² R₀.
    rot: [F64s; 7],
    cross: [F64s; 7],
    cross2: [F64s; 7],
    /// Lanes whose sampled rotation's `about_y` test is known without its five test
    /// entries: a hold (the test of its pose, in `y_test`), or a line whose R₀, K R₀ and
    /// K² R₀ have ±0 in the four tested off-y entries and K R₀, K² R₀ in R₁₁, with
    /// R₀₁₁ > 0. Such a line's sampled entries are sums of ±0 (R₁₁: R₀₁₁ plus ±0) as long
    /// as sin and cos of the turn are finite, and NaN otherwise: so the test is
    /// `y_test` (true) and both finite.
    y_known: Mask,
    y_test: Mask,
}

impl LLines {
    /// Entry `e` of [`ENTRIES`] of the sampled rotation R₀ + sin θ K R₀ + (1 − cos θ) K² R₀,
    /// from sin θ and 1 − cos θ (`TipTrajectory::sample_with`'s Rodrigues form).
    #[inline(always)]
    fn entry(&self, e: usize, sn: F64s, vers: F64s) -> F64s {
        self.rot[e] + sn * self.cross[e] + vers * self.cross2[e]
    }

    pub fn gather(lines: &[&TipTrajectory; LANES]) -> Self {
        // (A hold's duration 1, not 0: its unused τ stays finite.)
        let mut out = Self {
            duration: F64s::splat(1.0),
            ..Self::default()
        };
        for (l, line) in lines.iter().enumerate() {
            match line {
                TipTrajectory::Hold { pose } => {
                    out.hold.0[l] = true;
                    (out.start[0].0[l], out.start[1].0[l]) = (pose.pos.x, pose.pos.z);
                    for (r, &k) in out.rot.iter_mut().zip(&ENTRIES) {
                        r.0[l] = pose.rot[k];
                    }
                    out.y_known.0[l] = true;
                    out.y_test.0[l] = crate::dynamics::planar::about_y(&pose.rot);
                }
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
                    out.quintic.0[l] = *scaling == TimeScaling::Quintic;
                    out.start_time.0[l] = *start_time;
                    out.duration.0[l] = *duration;
                    let dp = end.pos - start.pos;
                    (out.start[0].0[l], out.start[1].0[l]) = (start.pos.x, start.pos.z);
                    (out.delta[0].0[l], out.delta[1].0[l]) = (dp.x, dp.z);
                    out.turn_y.0[l] = rotation.y;
                    out.turn_angle.0[l] = *turn_angle;
                    for (e, &k) in ENTRIES.iter().enumerate() {
                        out.rot[e].0[l] = start.rot[k];
                        out.cross[e].0[l] = turn_cross[k];
                        out.cross2[e].0[l] = turn_cross2[k];
                    }
                    let zero = |m: &nalgebra::Matrix3<f64>, e: usize| m[ENTRIES[e]] == 0.0;
                    out.y_known.0[l] = (2..7).all(|e| zero(turn_cross, e) && zero(turn_cross2, e))
                        && (2..6).all(|e| zero(&start.rot, e))
                        && start.rot[ENTRIES[6]] > 0.0;
                    out.y_test.0[l] = true;
                }
            }
        }
        out
    }
}

/// The entries of a target that a planar resolution reads, in [`LTarget::values`]' order.
fn read(tg: &TipTarget) -> [f64; 7] {
    [
        tg.position.x,
        tg.position.z,
        tg.rotation[(0, 0)],
        tg.rotation[(0, 2)],
        tg.linear_velocity.x,
        tg.linear_velocity.z,
        tg.angular_velocity.y,
    ]
}

/// The last sampled target, lane by lane, as the controllers hold it.
pub(super) struct LTarget {
    /// The controller's `target_t`.
    pub t: F64s,
    /// Origin x, z; R₀₀, R₀₂; ṗ x, z; ω_y (earth frame).
    pub values: [F64s; 7],
    /// Whether the rotation is about y (`about_y`).
    pub about_y: Mask,
    /// Lanes sampled this period, the last sample's time and its turn's (sin, cos).
    sampled: Mask,
    last: [F64s; 3],
    /// The line's trigonometry cache (`FixedLoop::line_trig`).
    pub trig: LaneTrig<1>,
}

impl LTarget {
    /// Lane l from its controller's last target, its time and its line's cache.
    pub fn gather(targets: &[(&TipTarget, f64); LANES], trig: LaneTrig<1>) -> Self {
        let mut values = [ZERO; 7];
        let mut about_y = Mask::default();
        for (l, (tg, _)) in targets.iter().enumerate() {
            for (o, v) in values.iter_mut().zip(read(tg)) {
                o.0[l] = v;
            }
            about_y.0[l] = crate::dynamics::planar::about_y(&tg.rotation);
        }
        Self {
            t: F64s::from_fn(|l| targets[l].1),
            values,
            about_y,
            sampled: Mask::default(),
            last: [ZERO; 3],
            trig,
        }
    }

    /// `FixedLoop::sample` at times `t` in the `active` lanes.
    // (Negated comparisons as in `rest_side`: a NaN time is not at rest.)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    pub fn sample(&mut self, lines: &LLines, t: F64s, active: Mask) {
        let tau = (t - lines.start_time) / lines.duration;
        let prev = (self.t - lines.start_time) / lines.duration;
        let need = needs_sample(lines, t, self.t, tau, prev, active);
        self.t = F64s::select(
            Mask(build(|l| active.0[l] & (t.0[l] != self.t.0[l]))),
            t,
            self.t,
        );
        if !need.any() {
            return;
        }
        // `TipTrajectory::sample_with`.
        let (s, ds) = scaling(tau, lines.quintic);
        let sd = ds / lines.duration;
        let angle = s * lines.turn_angle;
        let turning = Mask(build(|l| need.0[l] & !lines.hold.0[l]));
        let (sn, cs) = self.trig.sin_cos(0, angle, turning);
        let vers = 1.0 - cs;
        // R₀₀, R₀₂ of the sample (the rest only where `about_y` needs them).
        let r: [F64s; 2] = build(|e| lines.entry(e, sn, vers));
        let line = [
            lines.start[0] + lines.delta[0] * s,
            lines.start[1] + lines.delta[1] * s,
            r[0],
            r[1],
            lines.delta[0] * sd,
            lines.delta[1] * sd,
            lines.turn_y * sd,
        ];
        let hold = [
            lines.start[0],
            lines.start[1],
            lines.rot[0],
            lines.rot[1],
            ZERO,
            ZERO,
            ZERO,
        ];
        for ((v, line), hold) in self.values.iter_mut().zip(line).zip(hold) {
            *v = F64s::select(need, F64s::select(lines.hold, hold, line), *v);
        }
        // `about_y` of the sampled rotation.
        let finite = Mask(build(|l| {
            lines.hold.0[l] | (sn.0[l].is_finite() & cs.0[l].is_finite())
        }));
        let known = lines.y_known & need;
        self.about_y = Mask(build(|l| {
            if known.0[l] {
                lines.y_test.0[l] & finite.0[l]
            } else {
                self.about_y.0[l]
            }
        }));
        let unknown = Mask(build(|l| need.0[l] & !lines.y_known.0[l]));
        if unknown.any() {
            let r: [F64s; 5] = build(|i| lines.entry(i + 2, sn, vers));
            for l in 0..LANES {
                if unknown.0[l] {
                    self.about_y.0[l] = (r[0].0[l] == 0.0)
                        & (r[1].0[l] == 0.0)
                        & (r[2].0[l] == 0.0)
                        & (r[3].0[l] == 0.0)
                        & (r[4].0[l] > 0.0);
                }
            }
        }
        self.sampled = self.sampled | need;
        self.last = [
            F64s::select(need, t, self.last[0]),
            F64s::select(need, sn, self.last[1]),
            F64s::select(need, cs, self.last[2]),
        ];
    }

    /// Lane `l`'s full target into its controller's `target` and `target_t`.
    pub fn write(&self, l: usize, line: &TipTrajectory, target: &mut TipTarget, t: &mut f64) {
        if self.sampled.0[l] {
            let (sn, cs) = (self.last[1].0[l], self.last[2].0[l]);
            line.sample_with(self.last[0].0[l], target, |_| (sn, cs));
        }
        *t = self.t.0[l];
    }
}

/// The `active` lanes where `FixedLoop::sample` samples at times `t` after samples at
/// `last`, with `tau` and `prev` their τ on `lines`: where the time changed and either
/// time's `TipTrajectory::rest_side` is `None` (moving, or a NaN time) or the two differ.
// (With `before` and `at_rest` (a side, not `None`) per time, as one branch-free loop over
// the lanes that the compiler vectorises. The same test with the sides as numbers 0, 1, 2
// compiled to a scalar loop of about 60 instructions per lane.)
#[inline(always)]
fn needs_sample(lines: &LLines, t: F64s, last: F64s, tau: F64s, prev: F64s, active: Mask) -> Mask {
    Mask(build(|l| {
        let hold = lines.hold.0[l];
        let (before, before_last) = (hold | (tau.0[l] <= 0.0), hold | (prev.0[l] <= 0.0));
        let at_rest = !t.0[l].is_nan() & (before | (tau.0[l] >= 1.0));
        let at_rest_last = !last.0[l].is_nan() & (before_last | (prev.0[l] >= 1.0));
        active.0[l] & (t.0[l] != last.0[l]) & (!at_rest | !at_rest_last | (before != before_last))
    }))
}

/// `TimeScaling::eval`'s (s, ds/dτ) at τ, lane by lane: cubic, or quintic where
/// `quintic` is set.
// (As `eval`'s tests: a NaN τ takes the polynomials.)
#[allow(clippy::neg_cmp_op_on_partial_ord)]
#[inline(always)]
pub(super) fn scaling(tau: F64s, quintic: Mask) -> (F64s, F64s) {
    let (mut s, mut ds, _) = TimeScaling::Cubic.interior(tau);
    if quintic.any() {
        let (sq, dsq, _) = TimeScaling::Quintic.interior(tau);
        s = F64s::select(quintic, sq, s);
        ds = F64s::select(quintic, dsq, ds);
    }
    let before = Mask(build(|l| tau.0[l] <= 0.0));
    let after = Mask(build(|l| !(tau.0[l] <= 0.0) & (tau.0[l] >= 1.0)));
    let s = F64s::select(before, ZERO, F64s::select(after, F64s::splat(1.0), s));
    (s, F64s::select(before | after, ZERO, ds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::trajectory::rotation_exp;
    use crate::dynamics::planar::about_y;
    use crate::spatial::Pose;
    use crate::trig::TrigCache;
    use nalgebra::Vector3;

    /// `FixedLoop::sample`, the scalar code the lanes restate.
    fn scalar_sample(
        line: &TipTrajectory,
        target: &mut TipTarget,
        target_t: &mut f64,
        trig: &mut TrigCache<1>,
        t: f64,
    ) {
        if t != *target_t {
            let side = line.rest_side(t);
            if side.is_none() || side != line.rest_side(*target_t) {
                line.sample_with(t, target, |x| trig.sin_cos(0, x));
            }
            *target_t = t;
        }
    }

    #[test]
    fn the_lanes_resample_where_the_scalar_rest_sides_say() {
        let start = Pose::new(rotation_exp(&Vector3::new(0.0, 0.4, 0.0)), Vector3::zeros());
        let d = Vector3::new(0.3, 0.0, -0.2);
        let lines: [TipTrajectory; LANES] = std::array::from_fn(|l| match l {
            0 | 4 => TipTrajectory::hold(start),
            _ => TipTrajectory::line_by(
                start,
                d,
                Vector3::zeros(),
                0.1 * l as f64 - 0.2,
                0.5 + 0.25 * l as f64,
                TimeScaling::Cubic,
            )
            .unwrap(),
        });
        let refs: [&TipTrajectory; LANES] = std::array::from_fn(|l| &lines[l]);
        let ll = LLines::gather(&refs);
        let times = [
            f64::NAN,
            f64::NEG_INFINITY,
            -1.0,
            -0.2,
            -0.0,
            0.0,
            0.1,
            0.3,
            0.7,
            1.0,
            1.3,
            2.5,
            f64::INFINITY,
        ];
        let tau = |t: F64s| (t - ll.start_time) / ll.duration;
        for (i, &a) in times.iter().enumerate() {
            for (j, &b) in times.iter().enumerate() {
                // Lane l's two times are shifted by l along the list.
                let t = F64s::from_fn(|l| times[(i + l) % times.len()]);
                let last = F64s::from_fn(|l| times[(j + 2 * l) % times.len()]);
                let active = Mask(build(|l| (i + j + l) % 5 != 0));
                let got = needs_sample(&ll, t, last, tau(t), tau(last), active);
                for (l, line) in lines.iter().enumerate() {
                    let (t, last) = (t.0[l], last.0[l]);
                    let side = line.rest_side(t);
                    let want = active.0[l]
                        && t != last
                        && (side.is_none() || side != line.rest_side(last));
                    assert_eq!(got.0[l], want, "lane {l}, t {t}, last {last} ({a}, {b})");
                }
            }
        }
    }

    #[test]
    fn the_laned_target_and_its_about_y_test_are_the_scalar_ones() {
        let turned = |v: Vector3<f64>, p: Vector3<f64>| Pose::new(rotation_exp(&v), p);
        let y = turned(Vector3::new(0.0, 0.4, 0.0), Vector3::new(1.0, 0.0, 2.0));
        // The same start with −0 in its off-y entries (equal to +0 for `y_known`).
        let y_neg0 = {
            let mut p = y;
            for k in [1, 3, 5, 7] {
                p.rot[k] = -0.0;
            }
            p
        };
        let off_x = turned(Vector3::new(0.2, 0.4, 0.0), Vector3::new(1.0, 0.0, 2.0));
        let off_z = turned(Vector3::new(0.0, 0.4, 0.1), Vector3::new(-1.0, 0.0, 0.5));
        let dp = Vector3::new(0.3, 0.0, -0.2);
        let turn_y = Vector3::new(0.0, 0.3, 0.0);
        let line = |start: Pose, turn: Vector3<f64>, t0: f64, d: f64, s: TimeScaling| {
            TipTrajectory::line_by(start, dp, turn, t0, d, s).unwrap()
        };
        // Lanes 0, 1, 2, 3, 6, 7 have their `about_y` test known without the tested entries
        // (`y_known`): lines about y (lane 1 from a start with −0 off-y entries), a hold on
        // y (2) and one off it (3, known to fail). Lanes 4 and 5 need the tested entries (an
        // oblique turn, a start off y).
        let lines = [
            line(y, turn_y, 0.0, 1.0, TimeScaling::Cubic),
            line(y_neg0, turn_y, 0.2, 1.0, TimeScaling::Quintic),
            TipTrajectory::hold(y),
            TipTrajectory::hold(off_x),
            line(
                y,
                Vector3::new(0.1, 0.3, 0.05),
                0.0,
                1.0,
                TimeScaling::Cubic,
            ),
            line(off_z, turn_y, 0.0, 0.6, TimeScaling::Cubic),
            line(y, Vector3::zeros(), 0.0, 1.0, TimeScaling::Quintic),
            line(
                y,
                Vector3::new(0.0, -0.5, 0.0),
                0.5,
                0.3,
                TimeScaling::Cubic,
            ),
        ];
        let refs: [&TipTrajectory; LANES] = std::array::from_fn(|l| &lines[l]);
        let ll = LLines::gather(&refs);
        assert_eq!(
            ll.y_known.0,
            [true, true, true, true, false, false, true, true]
        );
        let mut targets: Vec<TipTarget> = lines
            .iter()
            .map(|l| TipTarget::at_rest(&l.final_pose()))
            .collect();
        let mut times = [-1.0; LANES];
        let mut trigs: [TrigCache<1>; LANES] = std::array::from_fn(|_| TrigCache::new());
        let mut lt = {
            let tg: [(&TipTarget, f64); LANES] = std::array::from_fn(|l| (&targets[l], times[l]));
            LTarget::gather(&tg, LaneTrig::gather(trigs.each_ref().map(Some)))
        };
        let samples = [
            0.0,
            0.1,
            0.1,
            0.25,
            0.5,
            0.55,
            f64::NAN,
            0.9,
            1.5,
            f64::NAN,
            2.0,
            0.3,
            f64::INFINITY,
            0.4,
            f64::NEG_INFINITY,
            0.6,
        ];
        for (i, &t) in samples.iter().enumerate() {
            // Every third sample leaves one lane out.
            let active = Mask(build(|l| i % 3 != 0 || l != i % LANES));
            lt.sample(&ll, F64s::splat(t), active);
            for l in 0..LANES {
                if active.0[l] {
                    scalar_sample(&lines[l], &mut targets[l], &mut times[l], &mut trigs[l], t);
                }
                let tg = &targets[l];
                let want = read(tg);
                let got: [f64; 7] = std::array::from_fn(|e| lt.values[e].0[l]);
                assert_eq!(
                    got.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "lane {l}, sample {i}"
                );
                assert_eq!(
                    lt.about_y.0[l],
                    about_y(&tg.rotation),
                    "lane {l}, sample {i}"
                );
                assert_eq!(
                    lt.t.0[l].to_bits(),
                    times[l].to_bits(),
                    "lane {l}, sample {i}"
                );
            }
        }
        // The off-y lanes were tested off y, the others about y (NaN samples aside).
        assert_eq!(
            lt.about_y.0,
            [true, true, true, false, false, false, true, true]
        );
    }
}
