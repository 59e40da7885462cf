//! RK4 on lanes: [`crate::Stepper::advance`] with [`crate::Integrator::Rk4`] for the
//! [`LANES`] environments of a lane group at once, each lane equal to the scalar stepper
//! bit for bit.
//!
//! The state of a lane group is gathered from eight [`State`]s, stepped, and scattered
//! back ([`LaneStepper::advance`]). The derivative runs the in-plane lane kernel
//! ([`crate::dynamics::planar_lanes`]) with the kinematics of the state (attitude matrix,
//! body velocity, quaternion rate) in nalgebra's order of operations. A lane whose attitude
//! is not a pure pitch (the in-plane algorithms do not apply; the scalar stepper then takes
//! the spatial ones) gets the scalar derivative instead, so the rule per lane stays the
//! scalar one. A lane that fails (a pivot that is not positive, a value that is not
//! finite) is reported; the others go on.

use super::{F64s, Mask, LANES};
use crate::dynamics::planar_lanes::{self, LaneData, LaneModel, LaneVehicle};
use crate::integrate::{Deriv, State, Stepper};
use crate::model::Model;
use crate::Data;
use nalgebra::{Quaternion, UnitQuaternion, Vector4};

const ZERO: F64s = F64s([0.0; LANES]);

/// A lane group's state: position (earth frame, m), attitude quaternion coordinates
/// [i, j, k, w] (body → earth), q (n) and ζ (ndof).
#[derive(Clone, Debug)]
struct LaneState {
    pos: [F64s; 3],
    att: [F64s; 4],
    q: Vec<F64s>,
    zeta: Vec<F64s>,
}

impl LaneState {
    fn new(nj: usize, nd: usize) -> Self {
        Self {
            pos: [ZERO; 3],
            att: [ZERO; 4],
            q: vec![ZERO; nj],
            zeta: vec![ZERO; nd],
        }
    }

    #[inline(always)]
    fn copy_from(&mut self, o: &LaneState) {
        self.pos = o.pos;
        self.att = o.att;
        self.q.copy_from_slice(&o.q);
        self.zeta.copy_from_slice(&o.zeta);
    }

    /// Lanes with a component that is not finite (`State::is_finite`, negated).
    #[inline(always)]
    fn not_finite(&self) -> Mask {
        F64s::any_not_finite(&self.pos)
            | F64s::any_not_finite(&self.att)
            | F64s::any_not_finite(&self.q)
            | F64s::any_not_finite(&self.zeta)
    }

    /// Lane `l` as a scalar [`State`] into `s`.
    fn lane_into(&self, l: usize, s: &mut State) {
        s.position = nalgebra::Vector3::new(self.pos[0].0[l], self.pos[1].0[l], self.pos[2].0[l]);
        let a = &self.att;
        s.attitude = UnitQuaternion::new_unchecked(Quaternion::from(Vector4::new(
            a[0].0[l], a[1].0[l], a[2].0[l], a[3].0[l],
        )));
        s.q.iter_mut().zip(&self.q).for_each(|(x, v)| *x = v.0[l]);
        s.zeta
            .iter_mut()
            .zip(&self.zeta)
            .for_each(|(x, v)| *x = v.0[l]);
    }

    /// Scalar state `s` into lane `l`.
    fn set_lane(&mut self, l: usize, s: &State) {
        for k in 0..3 {
            self.pos[k].0[l] = s.position[k];
        }
        for k in 0..4 {
            self.att[k].0[l] = s.attitude.coords[k];
        }
        self.q
            .iter_mut()
            .zip(s.q.iter())
            .for_each(|(v, x)| v.0[l] = *x);
        self.zeta
            .iter_mut()
            .zip(s.zeta.iter())
            .for_each(|(v, x)| v.0[l] = *x);
    }
}

/// A lane group's state derivative (as the scalar `Deriv`).
#[derive(Clone, Debug)]
struct LaneDeriv {
    pos: [F64s; 3],
    att: [F64s; 4],
    q: Vec<F64s>,
    zeta: Vec<F64s>,
}

/// The lane stepper's scratch for one structure of model (allocated once; stepping
/// allocates nothing).
#[derive(Clone, Debug)]
pub struct LaneStepper {
    data: LaneData,
    k: [LaneDeriv; 4],
    state: LaneState,
    tmp: LaneState,
    tau: Vec<F64s>,
    /// The scalar fallback of one lane's derivative.
    scalar: ScalarLane,
    /// The instruction set to run on (`None`: the best this machine has).
    isa: Option<&'static str>,
}

#[derive(Clone, Debug)]
struct ScalarLane {
    data: Data,
    state: State,
    deriv: Deriv,
    tau: Vec<f64>,
}

impl LaneStepper {
    /// Scratch for lane groups of `model`'s structure (`model` is any member).
    pub fn new(model: &Model, lanes: &LaneModel) -> Self {
        let (nj, nd) = (model.njoints(), model.ndof());
        let deriv = || LaneDeriv {
            pos: [ZERO; 3],
            att: [ZERO; 4],
            q: vec![ZERO; nj],
            zeta: vec![ZERO; nd],
        };
        Self {
            data: LaneData::new(lanes),
            k: std::array::from_fn(|_| deriv()),
            state: LaneState::new(nj, nd),
            tmp: LaneState::new(nj, nd),
            tau: vec![ZERO; nd],
            scalar: ScalarLane {
                data: Data::new(model),
                state: State::zeros(model),
                deriv: Deriv::new(model),
                tau: vec![0.0; nd],
            },
            isa: None,
        }
    }

    /// Run on instruction set `isa` (one of [`super::instruction_sets`]) instead of the
    /// best one, for tests and benchmarks that compare them.
    pub fn on_instruction_set(mut self, isa: &'static str) -> Self {
        self.isa = Some(isa);
        self
    }

    /// `substeps` RK4 steps of `dt / substeps` each, for the eight environments with
    /// models `models` (packed as `lanes`), states `states` (advanced in place) and
    /// generalised forces `taus` (ndof each, held). Returns per lane whether its
    /// integration failed, where the scalar `Stepper::advance` returns an error (its
    /// state is then not meaningful, as the scalar one's is not).
    pub fn advance(
        &mut self,
        models: [&Model; LANES],
        lanes: &LaneModel,
        states: [&mut State; LANES],
        taus: [&[f64]; LANES],
        dt: f64,
        substeps: usize,
    ) -> Mask {
        let mut states = states;
        for (l, s) in states.iter().enumerate() {
            self.state.set_lane(l, s);
        }
        for (k, t) in self.tau.iter_mut().enumerate() {
            *t = F64s::from_fn(|l| taus[l][k]);
        }
        let h = dt / substeps as f64;
        let mut failed = Mask::default();
        for _ in 0..substeps {
            let isa = self.isa;
            let op = Rk4 {
                st: self,
                models,
                lanes,
                h,
            };
            failed = failed
                | match isa {
                    None => super::dispatch(op),
                    Some(isa) => {
                        super::dispatch_as(isa, op).expect("an instruction set of this machine")
                    }
                };
        }
        for (l, s) in states.iter_mut().enumerate() {
            self.state.lane_into(l, s);
        }
        failed
    }
}

/// One RK4 step of the lane group, as a dispatched operation.
struct Rk4<'a> {
    st: &'a mut LaneStepper,
    models: [&'a Model; LANES],
    lanes: &'a LaneModel,
    h: f64,
}

impl pulp::WithSimd for Rk4<'_> {
    type Output = Mask;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Mask {
        self.run()
    }
}

impl Rk4<'_> {
    #[inline(always)]
    fn run(self) -> Mask {
        const A: [&[f64]; 3] = [&[0.5], &[0.0, 0.5], &[0.0, 0.0, 1.0]];
        const B: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];
        let st = self.st;
        let h = self.h;
        let mut failed = derivative(
            self.models,
            self.lanes,
            &mut st.data,
            &mut st.scalar,
            &st.state,
            &st.tau,
            &mut st.k[0],
        );
        for (stage, row) in A.iter().enumerate() {
            let (done, next) = st.k.split_at_mut(stage + 1);
            st.tmp.copy_from(&st.state);
            add_stages(&mut st.tmp, done, row, h);
            failed = failed
                | derivative(
                    self.models,
                    self.lanes,
                    &mut st.data,
                    &mut st.scalar,
                    &st.tmp,
                    &st.tau,
                    &mut next[0],
                );
        }
        add_stages(&mut st.state, &st.k, &B, h);
        failed | st.state.not_finite()
    }
}

/// `Stepper::add_stages`: `x += h Σ_j a_j k_j` over the first `a.len()` stages, attitude
/// renormalised (nalgebra's `axpy`, norm and division, lane by lane).
#[inline(always)]
fn add_stages(x: &mut LaneState, k: &[LaneDeriv], a: &[f64], h: f64) {
    let mut att = x.att;
    for (kj, &aj) in k.iter().zip(a) {
        if aj == 0.0 {
            continue;
        }
        let c = h * aj;
        for (p, d) in x.pos.iter_mut().zip(&kj.pos) {
            *p += *d * c;
        }
        for (p, d) in att.iter_mut().zip(&kj.att) {
            *p += *d * c;
        }
        for (p, d) in x.q.iter_mut().zip(&kj.q) {
            *p = c * *d + *p;
        }
        for (p, d) in x.zeta.iter_mut().zip(&kj.zeta) {
            *p = c * *d + *p;
        }
    }
    // |att| as nalgebra's 4-vector dot product: (i² + k²) + (j² + w²).
    let n2 = (att[0] * att[0] + att[2] * att[2]) + (att[1] * att[1] + att[3] * att[3]);
    let n = F64s::from_fn(|l| (0.0 + n2.0[l]).sqrt());
    for (x, v) in x.att.iter_mut().zip(&att) {
        *x = *v / n;
    }
}

/// `Stepper::derivative` for a lane group: the lane kernel where the attitude is a pure
/// pitch, the scalar derivative in the other lanes. Returns the lanes that failed.
#[inline(always)]
fn derivative(
    models: [&Model; LANES],
    lanes: &LaneModel,
    data: &mut LaneData,
    scalar: &mut ScalarLane,
    s: &LaneState,
    tau: &[F64s],
    d: &mut LaneDeriv,
) -> Mask {
    // UnitQuaternion::to_rotation_matrix, coordinates [i, j, k, w].
    let [i, j, k, w] = s.att;
    let ww = w * w;
    let ii = i * i;
    let jj = j * j;
    let kk = k * k;
    let ij = i * j * 2.0;
    let wk = w * k * 2.0;
    let wj = w * j * 2.0;
    let ik = i * k * 2.0;
    let jk = j * k * 2.0;
    let wi = w * i * 2.0;
    let r = [
        [ww + ii - jj - kk, ij - wk, wj + ik],
        [wk + ij, ww - ii + jj - kk, jk - wi],
        [ik - wj, wi + jk, ww - ii - jj + kk],
    ];
    // planar::about_y per lane; the others take the scalar path below.
    let zero = |x: F64s| x.ne(ZERO);
    let off_plane = zero(r[0][1]) | zero(r[1][0]) | zero(r[1][2]) | zero(r[2][1]);
    let not_upright = Mask(crate::lanes::build(|l| {
        r[1][1].0[l].is_nan() || r[1][1].0[l] <= 0.0
    }));
    let scalar_lanes = off_plane | not_upright;
    let vehicle = LaneVehicle {
        px: s.pos[0],
        pz: s.pos[2],
        r00: r[0][0],
        r02: r[0][2],
        r20: r[2][0],
        r22: r[2][2],
    };
    let mut failed = planar_lanes::Evaluate {
        model: lanes,
        data,
        vehicle: &vehicle,
        q: &s.q,
        zeta: &s.zeta,
        tau,
        out: &mut d.zeta,
    }
    .run();
    // dynamics::expand for the planar DOFs [surge, heave, pitch]: v = (ζ₀, 0, ζ₁),
    // ω = (0, ζ₂, 0); d.pos = R v (nalgebra's matrix-vector order).
    let v = [s.zeta[0], ZERO, s.zeta[1]];
    let om = [ZERO, s.zeta[2], ZERO];
    for (p, row) in d.pos.iter_mut().zip(&r) {
        *p = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
    }
    // (q ⊗ (0, ω)) / 2 in nalgebra's product formula; coordinates [i, j, k, w].
    let (s0, s1, s2, s3) = (i, j, k, w);
    let (r0, r1, r2, r3) = (om[0], om[1], om[2], ZERO);
    let qw = s3 * r3 - s0 * r0 - s1 * r1 - s2 * r2;
    let qi = s3 * r0 + s0 * r3 + s1 * r2 - s2 * r1;
    let qj = s3 * r1 - s0 * r2 + s1 * r3 + s2 * r0;
    let qk = s3 * r2 + s0 * r1 - s1 * r0 + s2 * r3;
    d.att = [qi * 0.5, qj * 0.5, qk * 0.5, qw * 0.5];
    let nf = 3;
    d.q.copy_from_slice(&s.zeta[nf..]);
    if scalar_lanes.any() {
        for (l, model) in models.iter().enumerate() {
            if scalar_lanes.0[l] {
                failed.0[l] = scalar_derivative(model, scalar, s, tau, d, l);
            }
        }
    }
    failed
}

/// The scalar derivative of lane `l` into lane `l` of `d`; whether it failed.
#[inline(never)]
fn scalar_derivative(
    model: &Model,
    sc: &mut ScalarLane,
    s: &LaneState,
    tau: &[F64s],
    d: &mut LaneDeriv,
    l: usize,
) -> bool {
    s.lane_into(l, &mut sc.state);
    sc.tau.iter_mut().zip(tau).for_each(|(x, v)| *x = v.0[l]);
    let planar = crate::dynamics::planar::model_is_planar(model);
    let r = Stepper::derivative(
        model,
        planar,
        &mut sc.data,
        &sc.state,
        &sc.tau,
        &mut sc.deriv,
    );
    for k in 0..3 {
        d.pos[k].0[l] = sc.deriv.pos[k];
    }
    for k in 0..4 {
        d.att[k].0[l] = sc.deriv.att[k];
    }
    d.q.iter_mut()
        .zip(sc.deriv.q.iter())
        .for_each(|(v, x)| v.0[l] = *x);
    d.zeta
        .iter_mut()
        .zip(sc.deriv.zeta.iter())
        .for_each(|(v, x)| v.0[l] = *x);
    r.is_err()
}
