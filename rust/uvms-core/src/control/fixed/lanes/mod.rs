//! The planar fixed-size loop ([`FixedLoop`] on the [`Planar`] backend) for [`LANES`]
//! environments at once (issue 10), one environment per lane: the SMC at the start of a
//! control period ([`control_group`], in `smc` and `dynamics`), and the period's reference
//! advance at its end ([`end_periods`]: the RK4 steps along ζ_d and the finish), each as
//! one dispatched call on state gathered at its start and written back at its end. The
//! rest of this note is the reference's; `smc` has the SMC's.
//!
//! Each lane's result is [`FixedLoop::advance_reference`]'s for that environment, bit for
//! bit: the same operations in the same order as the scalar code, in `resolve` (the
//! redundancy resolution: `Planar::task` and `FixedLoop::resolve`), `config` (the
//! configuration's arithmetic, the central difference's flow included) and `target` (the
//! tool-target sampling). The trigonometry caches of each lane are kept as the scalar
//! code keeps them: the series where it applies, libm per lane where it does not.
//!
//! The rare paths are not restated: a lane whose resolution needs damping (σ_min below
//! the threshold, or a trace test that fails), LDLᵀ for an ill-scaled J Jᵀ, a tool target
//! that is not a rotation about y, or that fails (singular, not finite), is marked; its
//! controller is left as it was, and at the end of the period the scalar code advances it
//! from there. Nothing of a lane's controller is written before the period ends, so that
//! fallback starts from the same state. Tested here and in `tests/batch.rs` (lanes on
//! and off).

mod config;
mod dynamics;
mod resolve;
mod smc;
mod target;

use super::planar::Planar;
use super::{FixedLoop, C};
use crate::control::redundancy::IndexValue;
use crate::control::trajectory::TipTrajectory;
use crate::control::Controller;
use crate::lanes::{build, unzip, F64s, Mask, LANES};
use crate::model::Model;
use crate::state::State as PlantState;
use config::LCfg;
use nalgebra::SVector;
use resolve::{Core, Inputs, Jacobians, LaneTrig};
use target::{LLines, LTarget};

type Loop<const N: usize, const J: usize> = FixedLoop<Planar, N, 3, 3, J>;

const ZERO: F64s = F64s([0.0; LANES]);

/// [`Controller::end_period`] of the lane group's controllers whose `ok` is set, with
/// `ok` cleared where it fails: on lanes when every one of them is a planar
/// [`FixedLoop`] of one size and the same settings, else one by one. Returns, when the
/// lanes ran, the lanes that the scalar code advanced instead (a rare path).
pub(crate) fn end_periods(
    nominal: &Model,
    lanes: [(&mut (dyn Controller + 'static), &TipTrajectory); LANES],
    ok: &mut [bool; LANES],
) -> Option<Mask> {
    let (mut controllers, lines) = unzip(lanes);
    macro_rules! sizes {
        ($(($j:literal, $n:literal)),*) => {
            $(if let Some(rare) = laned::<$n, $j>(nominal, &mut controllers, &lines, ok) {
                return Some(rare);
            })*
        };
    }
    sizes!((1, 4), (2, 5), (3, 6), (4, 7), (5, 8), (6, 9));
    for ((cl, line), ok) in controllers.iter_mut().zip(lines).zip(ok.iter_mut()) {
        if *ok {
            *ok = cl.end_period(nominal, line).is_ok();
        }
    }
    None
}

/// [`Controller::control`] of the lane group's controllers whose `ok` is set, at their
/// plant states, with `ok` cleared where it fails: on lanes ([`smc`]) when every one of
/// them is a planar [`FixedLoop`] of one size and the same settings, else one by one.
/// Returns, when the lanes ran, the lanes that the scalar code computed instead.
pub(crate) fn control_group(
    nominal: &Model,
    lanes: [(&mut (dyn Controller + 'static), &PlantState); LANES],
    ok: &mut [bool; LANES],
) -> Option<Mask> {
    let (mut controllers, states) = unzip(lanes);
    macro_rules! sizes {
        ($(($j:literal, $n:literal)),*) => {
            $(if let Some(mut loops) = loops::<$n, $j>(nominal, &mut controllers, ok) {
                if smc::agree(nominal, &loops) {
                    let (done, rare) = smc::control(nominal, &mut loops, &states);
                    for (ok, done) in ok.iter_mut().zip(done) {
                        *ok &= done;
                    }
                    return Some(rare);
                }
            })*
        };
    }
    sizes!((1, 4), (2, 5), (3, 6), (4, 7), (5, 8), (6, 9));
    for ((cl, state), ok) in controllers.iter_mut().zip(states).zip(ok.iter_mut()) {
        if *ok {
            *ok = cl.control(nominal, state).is_ok();
        }
    }
    None
}

/// The lane path for `Loop<N, J>`, if every controller to advance is one and they agree;
/// returns its rare lanes if it ran.
fn laned<const N: usize, const J: usize>(
    nominal: &Model,
    controllers: &mut [&mut (dyn Controller + 'static); LANES],
    lines: &[&TipTrajectory; LANES],
    ok: &mut [bool; LANES],
) -> Option<Mask> {
    let mut loops = loops::<N, J>(nominal, controllers, ok)?;
    let (done, rare) = advance(nominal, &mut loops, lines);
    for (ok, done) in ok.iter_mut().zip(done) {
        *ok &= done;
    }
    Some(rare)
}

/// The controllers whose `ok` is set as `Loop<N, J>`s (`None` in the other lanes), if
/// every one of them is one, there is at least one, and they [`agree`].
fn loops<'c, const N: usize, const J: usize>(
    nominal: &Model,
    controllers: &'c mut [&mut (dyn Controller + 'static); LANES],
    ok: &[bool; LANES],
) -> Option<[Option<&'c mut Loop<N, J>>; LANES]> {
    let mut it = controllers.iter_mut().zip(ok.iter());
    // No downcast after the first that fails: the group is then not of this size, which
    // the callers' tries of the other sizes find out in one downcast each.
    let mut all = true;
    let loops: [Option<&mut Loop<N, J>>; LANES] = std::array::from_fn(|_| {
        let (cl, &ok) = it.next().expect("a lane");
        if ok && all {
            let lp = cl.as_any_mut().and_then(|a| a.downcast_mut::<Loop<N, J>>());
            all = lp.is_some();
            lp
        } else {
            None
        }
    });
    (all && ok.contains(&true) && agree(nominal, &loops)).then_some(loops)
}

/// Whether the loops share every setting the lanes take from the first one, and the
/// model's shape is the one they are written for.
fn agree<const N: usize, const J: usize>(
    nominal: &Model,
    loops: &[Option<&mut Loop<N, J>>; LANES],
) -> bool {
    let mut present = loops.iter().flatten();
    let Some(first) = present.next() else {
        return false;
    };
    let r = &first.resolver;
    let b = &first.backend;
    let shape = nominal.bodies.len() == J + 1
        && nominal.joints.len() == J
        && r.rows == [0, 2, 4]
        && r.free[..3] == [0, 2, 4];
    shape
        && present.all(|l| {
            // (Clones of one compiled loop have the same settings.)
            l.template == first.template
                || (l.resolver == *r
                    && l.config == first.config
                    && l.max_step == first.max_step
                    && l.substeps == first.substeps
                    && l.fd_step == first.fd_step
                    && l.kin.attitude == first.kin.attitude
                    && l.backend.same_constants(b, J + 1))
        })
}

/// The first lane with a loop, and the lanes with one (panics if there is none).
fn present<const N: usize, const J: usize>(
    loops: &[Option<&mut Loop<N, J>>; LANES],
) -> (usize, Mask) {
    let first = loops
        .iter()
        .position(Option::is_some)
        .expect("a loop to run");
    (first, Mask(build(|l| loops[l].is_some())))
}

/// Each lane's loop, or the `first` one's where the lane has none (such lanes carry its
/// values through the lane code; they are never written back).
fn sources<'a, const N: usize, const J: usize>(
    loops: &'a [Option<&mut Loop<N, J>>; LANES],
    first: usize,
) -> [&'a Loop<N, J>; LANES] {
    std::array::from_fn(|l| {
        loops[l]
            .as_deref()
            .or(loops[first].as_deref())
            .expect("the first loop")
    })
}

/// A period's reference advance of up to [`LANES`] planar loops (`None`: a lane not to
/// advance); returns per lane whether it succeeded, and the lanes the scalar code
/// advanced.
fn advance<const N: usize, const J: usize>(
    model: &Model,
    loops: &mut [Option<&mut Loop<N, J>>; LANES],
    lines: &[&TipTrajectory; LANES],
) -> ([bool; LANES], Mask) {
    let (first, run) = present(loops);
    // (`s` is not moved out of the block that builds it: the move was a `memcpy` of the
    // whole state per period.)
    let mut s;
    let (dt, out) = {
        let src = sources(loops, first);
        let line_of: [&TipTrajectory; LANES] =
            std::array::from_fn(|l| if run.0[l] { lines[l] } else { lines[first] });
        let lp = src[first];
        let dt = lp.config.control_dt;
        s = State {
            x: LCfg::gather(&src.map(|l| &l.x)),
            t: F64s::from_fn(|l| src[l].t),
            t0: F64s::from_fn(|l| src[l].t0),
            gamma: build(|c| F64s::from_fn(|l| src[l].gamma[c])),
            zeta_d: build(|c| F64s::from_fn(|l| src[l].zeta_d[c])),
            fresh: Mask(build(|l| src[l].zeta_d_fresh)),
            target: LTarget::gather(
                &src.map(|l| (&l.target, l.target_t)),
                LaneTrig::gather(src.map(|l| Some(&l.line_trig))),
            ),
            trig: LaneTrig::gather(src.map(|l| Some(&l.backend.trig))),
            rare: Mask::default(),
        };
        let out = crate::lanes::dispatch(Period {
            core: Core {
                model,
                backend: &lp.backend,
                r: &lp.resolver,
                has_att: lp.resolver.w3 != [0.0; 2],
            },
            steps: lp.reference_steps(dt),
            fd: lp.fd_step,
            attitude: lp.kin.attitude,
            run,
            lines: &LLines::gather(&line_of),
            s: &mut s,
        });
        (dt, out)
    };
    let mut done = [false; LANES];
    for (l, lp) in loops.iter_mut().enumerate() {
        let Some(lp) = lp else { continue };
        if s.rare.0[l] {
            done[l] = FixedLoop::advance_reference(&mut **lp, model, lines[l], dt).is_ok();
            continue;
        }
        lp.x = s.x.lane(l);
        lp.t = s.t.0[l];
        lp.zeta_d = SVector::from_fn(|c, _| out.at.zeta[c].0[l]);
        lp.zeta_d_dot = SVector::from_fn(|c, _| out.zeta_dot[c].0[l]);
        lp.zeta_d_fresh = true;
        lp.index = if lp.resolver.index_active {
            IndexValue {
                j1: out.at.j1.0[l],
                j2: out.at.j2.0[l],
                j3: out.at.j3.0[l],
            }
        } else {
            IndexValue::default()
        };
        s.trig.scatter(l, &mut lp.backend.trig);
        s.target.trig.scatter(l, &mut lp.line_trig);
        s.target
            .write(l, lines[l], &mut lp.target, &mut lp.target_t);
        done[l] = true;
    }
    (done, s.rare & run)
}

/// The lanes' reference state through a period (each lane's controller fields of the
/// same names).
struct State<const N: usize, const J: usize> {
    x: LCfg<J>,
    t: F64s,
    t0: F64s,
    gamma: [F64s; N],
    zeta_d: [F64s; N],
    fresh: Mask,
    target: LTarget,
    trig: LaneTrig<J>,
    /// Lanes that the scalar code will advance instead.
    rare: Mask,
}

/// One resolution's results: ζ and the index terms.
struct Resolution<const N: usize> {
    zeta: [F64s; N],
    j1: F64s,
    j2: F64s,
    j3: F64s,
}

/// A period's results: the resolution at the new reference, and ζ̇_d.
struct Results<const N: usize> {
    at: Resolution<N>,
    zeta_dot: [F64s; N],
}

/// `FixedLoop::advance_reference` on lanes, as one dispatched call.
struct Period<'a, const N: usize, const J: usize> {
    core: Core<'a, N, J>,
    /// RK4 steps and their length (s).
    steps: (usize, f64),
    fd: f64,
    /// Whether the task kinematics evaluate the attitude terms.
    attitude: bool,
    run: Mask,
    lines: &'a LLines,
    s: &'a mut State<N, J>,
}

impl<const N: usize, const J: usize> pulp::WithSimd for Period<'_, N, J> {
    type Output = Results<N>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> Results<N> {
        self.advance(simd)
    }
}

/// One resolution of a period, as its own function of the dispatched instruction set
/// (the period calls it at each of its resolutions; pulp's `vectorize` is only `#[inline]`,
/// and LLVM keeps it out of line: inlined at each call site by `#[inline(always)]`, one
/// release build took over 15 minutes).
struct Resolve<'p, 'a, const N: usize, const J: usize> {
    period: &'p mut Period<'a, N, J>,
    at: &'p LCfg<J>,
    t: F64s,
    active: Mask,
    jacobians: Jacobians<'p, N>,
}

impl<const N: usize, const J: usize> pulp::WithSimd for Resolve<'_, '_, N, J> {
    type Output = Resolution<N>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Resolution<N> {
        self.period
            .resolve(self.at, self.t, self.active, self.jacobians)
    }
}

impl<const N: usize, const J: usize> Period<'_, N, J> {
    /// The RK4 steps along ζ_d, then `FixedLoop::finish`.
    #[inline(always)]
    fn advance<S: pulp::Simd>(mut self, simd: S) -> Results<N> {
        let (mut tool, mut centre) = ([[ZERO; 3]; N], [[ZERO; 3]; N]);
        macro_rules! resolve {
            ($at:expr, $t:expr, $active:expr) => {
                simd.vectorize(Resolve {
                    period: &mut self,
                    at: $at,
                    t: $t,
                    active: $active,
                    jacobians: Jacobians {
                        tool: &mut tool,
                        centre: &mut centre,
                    },
                })
            };
        }
        let (n, h) = self.steps;
        for _ in 0..n {
            let (x, t) = (self.s.x, self.s.t);
            // Stage `stage` at `at`: its rate. (The four rates are not kept in a zeroed
            // array: its 2.5 kB memset per step was 3 % of a residual step's instructions.)
            macro_rules! stage {
                ($stage:expr, $at:expr) => {{
                    let (stage, at) = ($stage, $at);
                    let fresh = if stage == 0 {
                        self.s.fresh
                    } else {
                        Mask::default()
                    };
                    let active = Mask(build(|l| self.run.0[l] & !fresh.0[l]));
                    let z = if active.any() {
                        resolve!(&at, t + C[stage] * h, active).zeta
                    } else {
                        self.s.zeta_d
                    };
                    let z: [F64s; N] = build(|c| F64s::select(fresh, self.s.zeta_d[c], z[c]));
                    at.rate(&z)
                }};
            }
            let k1 = stage!(0, x);
            let k2 = stage!(1, x.add(&k1, C[1] * h));
            let k3 = stage!(2, x.add(&k2, C[2] * h));
            let k4 = stage!(3, x.add(&k3, C[3] * h));
            self.s.fresh = Mask::default();
            self.s.x.rk4_combine([&k1, &k2, &k3, &k4], h);
            self.s.t = t + h;
        }
        let (x, t, fd, run) = (self.s.x, self.s.t, self.fd, self.run);
        let at = resolve!(&x, t, run);
        let (xp, xm) = x.flow_pair(&at.zeta, fd, run);
        let zp = resolve!(&xp, t + fd, run).zeta;
        let zm = resolve!(&xm, t - fd, run).zeta;
        Results {
            zeta_dot: build(|c| (zp[c] - zm[c]) / (2.0 * fd)),
            at,
        }
    }

    /// `FixedLoop::resolve` in the `active` lanes at configurations `at` and times `t`:
    /// ζ and the index terms (the other lanes' values are not read).
    #[inline(always)]
    fn resolve(
        &mut self,
        at: &LCfg<J>,
        t: F64s,
        active: Mask,
        jacobians: Jacobians<'_, N>,
    ) -> Resolution<N> {
        let s = &mut *self.s;
        let r = self.core.r;
        s.target.sample(self.lines, t, active);
        let [r00, r02, r20, r21, r22] = at.rotation();
        let (roll, pitch, c_roll) = if self.attitude {
            config::roll_pitch(r20, r21, r22)
        } else {
            (ZERO, ZERO, F64s::splat(1.0))
        };
        // `Resolver::attitude_term`: J_p3, and ∂J_p3/∂ω_y = (Eᵀ w)_y for the Euler-rate
        // map E (column y: 0, cos roll, 0) and w = (w₃ roll, w₃ pitch, 0).
        let j3 = 0.5 * (roll * r.w3[0] * roll + pitch * r.w3[1] * pitch);
        let (w0, w1) = (roll * r.w3[0], pitch * r.w3[1]);
        let g_att = (0.0 * w0 + c_roll * w1) + 0.0 * ZERO;
        let soft = if r.kappa_ramp <= 0.0 {
            F64s::splat(1.0)
        } else {
            target::scaling((t - s.t0) / r.kappa_ramp, Mask::default()).0
        };
        let inp = Inputs {
            pos: [at.pos[0], at.pos[2]],
            rot: [r00, r02, r20, r22],
            q: &at.q,
            target: &s.target.values,
            soft,
            gamma: &s.gamma,
            g_att,
        };
        let out = self.core.run(&inp, &mut s.trig, active, jacobians);
        s.rare = Mask(build(|l| {
            s.rare.0[l] | (active.0[l] & (out.rare.0[l] | !s.target.about_y.0[l]))
        }));
        Resolution {
            zeta: out.zeta,
            j1: out.j1,
            j2: out.j2,
            j3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::builder::Method;
    use crate::control::trajectory::TimeScaling;
    use crate::dynamics::kinematics;
    use crate::env::{ActionMode, TaskConfig};
    use crate::integrate::State;
    use crate::Data;
    use nalgebra::{UnitQuaternion, Vector3};

    /// Uniform in [−1, 1) from an LCG step of `s`.
    pub(super) fn uniform(s: &mut u64) -> f64 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Eight planar loops (index `method`, σ₀ = `threshold` if given) from different
    /// starts, tool lines, start times and null-space actions, advanced `periods` periods
    /// on lanes and one by one (lane `skip` not at all), with the SMC run at a plant state
    /// 0.1 rad off in between (so that its trigonometry cache and the reference's take
    /// turns). Asserts equal saved states and ζ_d, ζ̇_d bit for bit after every period;
    /// returns the rare lanes of each period.
    fn lanes_against_scalar(
        method: Method,
        threshold: Option<f64>,
        skip: Option<usize>,
        periods: usize,
    ) -> Vec<Mask> {
        let model = Model::preset("paper-planar").unwrap();
        let nominal = model.with_payload(0.0, 0.0).unwrap();
        let cfg = TaskConfig {
            action_mode: ActionMode::Residual,
            controller_index: method,
            ..TaskConfig::default()
        };
        let mut cl = crate::env::controller::general(&model, &cfg).unwrap();
        if let Some(t) = threshold {
            cl.reference.resolver.config.dls.threshold = t;
        }
        let ctl = super::super::compile(cl, &nominal);
        let mut rng = 7u64;
        let mut laned: Vec<Box<dyn Controller>> = Vec::new();
        let mut scalar: Vec<Box<dyn Controller>> = Vec::new();
        let mut lines = Vec::new();
        let mut smc_states = Vec::new();
        for l in 0..LANES {
            let mut state = State::zeros(&model);
            for (q, j) in state.q.iter_mut().zip(model.joints.iter()) {
                let (mid, half) = (0.5 * (j.lower + j.upper), 0.5 * (j.upper - j.lower));
                // Every other lane inside the joint-limit buffer (above 0.8).
                let at = if l % 2 == 0 {
                    0.85 + 0.1 * uniform(&mut rng).abs()
                } else {
                    0.6
                };
                *q = mid + at * half * uniform(&mut rng).signum();
            }
            state.position = Vector3::new(uniform(&mut rng), 0.0, uniform(&mut rng));
            let mut data = Data::new(&model);
            let rot = state.attitude.to_rotation_matrix().into_inner();
            kinematics::update(&model, &mut data, &state.position, &rot, state.q.as_slice());
            let start = kinematics::end_effector(&model, &data);
            let offset = Vector3::new(uniform(&mut rng), 0.0, uniform(&mut rng));
            let turn = Vector3::new(0.0, 0.3 * uniform(&mut rng), 0.0);
            let t0 = 0.01 * l as f64;
            // Long and short lines (the short ones end within 60 ms), a quintic one that
            // starts after the reset, and a hold.
            let (begin, duration, scaling) = match l {
                1 => (t0, 0.03, TimeScaling::Cubic),
                2 => (t0 + 0.01, 0.03, TimeScaling::Quintic),
                _ => (t0, 0.2, TimeScaling::Cubic),
            };
            let line = if l == 4 {
                TipTrajectory::hold(start)
            } else {
                TipTrajectory::line_by(start, offset, turn, begin, duration, scaling).unwrap()
            };
            let gamma: Vec<f64> = (0..model.ndof()).map(|_| 0.2 * uniform(&mut rng)).collect();
            for set in [&mut laned, &mut scalar] {
                let mut c = ctl.boxed_clone();
                c.set_gamma(&gamma);
                c.reset(&nominal, &state, &line, t0).unwrap();
                set.push(c);
            }
            // The SMC's plant state: off the reference in q and pitch, and moving (so
            // that the drag's quadrature splits in some links and not in others).
            let mut off = state.clone();
            off.q.add_scalar_mut(0.1);
            off.attitude = UnitQuaternion::from_euler_angles(0.0, 0.1 * uniform(&mut rng), 0.0);
            for z in off.zeta.iter_mut() {
                *z = 0.4 * uniform(&mut rng);
            }
            smc_states.push(off);
            lines.push(line);
        }
        let mut rare = Vec::new();
        for p in 0..periods {
            let mut ok = [true; LANES];
            if let Some(s) = skip {
                ok[s] = false;
            }
            for l in 0..LANES {
                for c in [&mut laned[l], &mut scalar[l]] {
                    if (p + l) % 3 == 0 {
                        // A new γ clears the fresh first stage in this lane only.
                        let g: Vec<f64> =
                            (0..model.ndof()).map(|k| 0.01 * (p + k) as f64).collect();
                        c.set_gamma(&g);
                    }
                }
                if Some(l) != skip {
                    scalar[l].control(&nominal, &smc_states[l]).unwrap();
                }
            }
            // The SMC on lanes (its own test: `smc::tests`), so that both sets stay equal.
            let mut it = laned.iter_mut().zip(&smc_states);
            let group = std::array::from_fn(|_| {
                let (c, st) = it.next().unwrap();
                (c.as_mut(), st)
            });
            let mut smc_ok = ok;
            let smc_rare = control_group(&nominal, group, &mut smc_ok).expect("the SMC lanes ran");
            assert_eq!(smc_ok, ok, "period {p}");
            assert!(!smc_rare.any(), "period {p}: {smc_rare:?}");
            let mut it = laned.iter_mut().zip(&lines);
            let group = std::array::from_fn(|_| {
                let (c, line) = it.next().unwrap();
                (c.as_mut(), line)
            });
            let mask = end_periods(&nominal, group, &mut ok).expect("the lanes ran");
            rare.push(mask);
            for l in 0..LANES {
                if Some(l) == skip {
                    continue;
                }
                assert!(ok[l], "lane {l} failed in period {p}");
                scalar[l].end_period(&nominal, &lines[l]).unwrap();
                let (a, b) = (laned[l].desired_zeta(), scalar[l].desired_zeta());
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(a.0), bits(b.0), "ζ_d, lane {l}, period {p}");
                assert_eq!(bits(a.1), bits(b.1), "ζ̇_d, lane {l}, period {p}");
                assert!(
                    laned[l].save().unwrap() == scalar[l].save().unwrap(),
                    "saved state, lane {l}, period {p} ({method:?}, σ₀ {threshold:?})"
                );
            }
        }
        rare
    }

    #[test]
    fn the_laned_reference_is_the_scalar_one_bit_for_bit() {
        for method in Method::ALL {
            let rare = lanes_against_scalar(method, None, None, 30);
            // The paper's tasks keep σ_min well above σ₀: the lanes do it all.
            assert!(rare.iter().all(|m| !m.any()), "{method:?}: {rare:?}");
        }
        lanes_against_scalar(Method::Proposed, None, Some(3), 12);
    }

    /// `paper-planar`, its nominal model (no payload) and its compiled residual-mode loop.
    pub(super) fn paper_loop() -> (Model, Model, Box<dyn Controller>) {
        let model = Model::preset("paper-planar").unwrap();
        let nominal = model.with_payload(0.0, 0.0).unwrap();
        let cfg = TaskConfig {
            action_mode: ActionMode::Residual,
            ..TaskConfig::default()
        };
        let general = crate::env::controller::general(&model, &cfg).unwrap();
        let ctl = super::super::compile(general, &nominal);
        (model, nominal, ctl)
    }

    #[test]
    fn the_laned_flow_pair_is_the_scalar_one_bit_for_bit() {
        let (_, _, mut ctl) = paper_loop();
        let lp = ctl
            .as_any_mut()
            .and_then(|a| a.downcast_mut::<Loop<6, 3>>())
            .expect("a planar loop of 3 joints");
        let mut rng = 11u64;
        let mut u = || uniform(&mut rng);
        // Pitch rates: none (±0), below the identity's threshold (|ω h / 2|² ≤ ε²) at the
        // small h, ordinary, large, and NaN.
        let rates = [0.0, -0.0, 1e-11, -1e-11, 0.3, -2.0, f64::NAN, 40.0];
        let mut cfgs: [super::super::Cfg<3>; LANES] = std::array::from_fn(|_| super::super::Cfg {
            pos: Vector3::new(u(), 0.0, u()),
            att: UnitQuaternion::from_euler_angles(0.0, u(), 0.0),
            q: SVector::from_fn(|_, _| u()),
        });
        // Lane 1 (rate −0) from an attitude with −0 in i and k, where the identity turn and
        // its conjugate (−0 imaginary parts) give different products; lanes 2 and 3 (below
        // the identity's threshold at the small h) at zero and small pitch, where a turn
        // of 5e-18 rad would show.
        let (s, c) = (0.2f64.sin(), 0.2f64.cos());
        cfgs[1].att = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c, -0.0, s, -0.0));
        cfgs[2].att = UnitQuaternion::identity();
        cfgs[3].att = UnitQuaternion::from_euler_angles(0.0, 1e-3, 0.0);
        let zetas: [SVector<f64, 6>; LANES] = std::array::from_fn(|l| {
            let mut z = SVector::from_fn(|_, _| u());
            z[2] = rates[l];
            z
        });
        let x = LCfg::gather(&cfgs.each_ref());
        let zeta: [F64s; 6] = build(|c| F64s::from_fn(|l| zetas[l][c]));
        // Bit for bit, every NaN as one (the sign and payload of a NaN depend on which
        // operand the compiled code puts first; a NaN lane fails either way).
        let bits = |c: &super::super::Cfg<3>| {
            let b = |x: &f64| if x.is_nan() { u64::MAX } else { x.to_bits() };
            let mut v: Vec<u64> = c.pos.iter().map(b).collect();
            v.extend(c.att.coords.iter().map(b));
            v.extend(c.q.iter().map(b));
            v
        };
        for h in [1e-6, 0.05] {
            // Lane 5 not run at the small h: it keeps x.
            let run = Mask(build(|l| h > 0.01 || l != 5));
            let (p, m) = x.flow_pair(&zeta, h, run);
            for l in 0..LANES {
                let (sp, sm) = if run.0[l] {
                    lp.flow_pair(&cfgs[l], &zetas[l], h)
                } else {
                    (cfgs[l], cfgs[l])
                };
                assert_eq!(bits(&p.lane(l)), bits(&sp), "x ⊕ h ζ, lane {l}, h {h}");
                assert_eq!(bits(&m.lane(l)), bits(&sm), "x ⊕ (−h) ζ, lane {l}, h {h}");
            }
        }
    }

    #[test]
    fn lanes_on_a_rare_path_fall_back_to_the_scalar_code() {
        // σ₀ above every σ_min: every lane damped, every period.
        let rare = lanes_against_scalar(Method::Proposed, Some(3.0), None, 5);
        assert!(rare.iter().all(|m| m.0 == [true; LANES]));
        // Some σ₀ between the lanes' σ_min (or their trace bounds): a mixed group.
        let mixed = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2]
            .into_iter()
            .any(|t| {
                let rare = lanes_against_scalar(Method::Proposed, Some(t), Some(5), 5);
                rare.iter().any(|m| m.any() && m.0.contains(&false))
            });
        assert!(
            mixed,
            "no threshold gave a group with rare and common lanes"
        );
    }
}
