//! The paper's algorithms against independent checks: centre Jacobians and the J_p gradient
//! against finite differences along the configuration flow, the pseudo-inverse and the
//! null-space projector, the two-velocity RNEA against the plant's RNEA, the skew symmetry
//! of Ṁ − 2C for its Coriolis factorisation, and the reference integrator.

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};
use uvms_core::control::redundancy::{
    center_jacobians, IndexWeights, LimitBuffer, PerformanceIndex, RedundancyResolver,
    ReferenceGenerator, ResolverConfig,
};
use uvms_core::control::trajectory::{TimeScaling, TipTrajectory};
use uvms_core::dynamics::two_velocity::{
    drag_two_velocity, rnea_two_velocity, RneaScratch, TwoVelocityTerms,
};
use uvms_core::dynamics::{self, Terms};
use uvms_core::model::hydro::cylinder_drag;
use uvms_core::{dynamics::kinematics, Data, Model, State};

/// Deterministic pseudo-random numbers in [−1, 1].
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.next()).collect()
    }
}

/// A configuration: vehicle position, attitude, joints.
#[derive(Clone)]
struct Cfg {
    pos: Vector3<f64>,
    att: UnitQuaternion<f64>,
    q: Vec<f64>,
}

impl Cfg {
    fn random(model: &Model, rng: &mut Rng) -> Self {
        let mut e = [0.0; 6];
        for &i in &model.free_vehicle {
            e[i] = if i < 3 { rng.next() } else { 0.5 * rng.next() };
        }
        Cfg {
            pos: Vector3::new(e[0], e[1], e[2]),
            att: UnitQuaternion::from_euler_angles(e[3], e[4], e[5]),
            q: rng.vec(model.njoints(), 1.2),
        }
    }
    fn rot(&self) -> Matrix3<f64> {
        self.att.to_rotation_matrix().into_inner()
    }
    /// The flow of constant ζ for time h: pos += R v h, R ← R exp([ω] h), q += q̇ h (exact
    /// for the attitude; the position to first order is enough for central differences
    /// as the h² terms cancel).
    fn flow(&self, model: &Model, zeta: &[f64], h: f64) -> Cfg {
        let mut full = vec![0.0; 6 + model.njoints()];
        dynamics::expand(model, zeta, &mut full);
        let v = Vector3::new(full[0], full[1], full[2]);
        let w = Vector3::new(full[3], full[4], full[5]);
        Cfg {
            pos: self.pos + self.att * v * h,
            att: self.att * UnitQuaternion::from_scaled_axis(w * h),
            q: self
                .q
                .iter()
                .zip(&full[6..])
                .map(|(q, d)| q + d * h)
                .collect(),
        }
    }
    fn update(&self, model: &Model, data: &mut Data) {
        kinematics::update(model, data, &self.pos, &self.rot(), &self.q);
    }
}

fn models() -> Vec<Model> {
    ["paper-planar", "paper-6dof"]
        .iter()
        .map(|n| Model::preset(n).unwrap())
        .collect()
}

#[test]
fn center_jacobians_match_finite_differences() {
    let mut rng = Rng(7);
    for model in models() {
        let n = model.ndof();
        let mut data = Data::new(&model);
        let (mut jcg, mut jcb) = (DMatrix::zeros(3, n), DMatrix::zeros(3, n));
        for _ in 0..10 {
            let c = Cfg::random(&model, &mut rng);
            c.update(&model, &mut data);
            let (cg, cb) = center_jacobians(&model, &data, &mut jcg, &mut jcb);
            let (cg2, cb2) = kinematics::centers(&model, &data);
            assert!((cg - cg2).norm() < 1e-14 && (cb - cb2).norm() < 1e-14);
            let zeta = rng.vec(n, 1.0);
            let h = 1e-6;
            c.flow(&model, &zeta, h).update(&model, &mut data);
            let (gp, bp) = kinematics::centers(&model, &data);
            c.flow(&model, &zeta, -h).update(&model, &mut data);
            let (gm, bm) = kinematics::centers(&model, &data);
            let z = DVector::from_column_slice(&zeta);
            let fd_g = (gp - gm) / (2.0 * h);
            let fd_b = (bp - bm) / (2.0 * h);
            assert!((&jcg * &z - fd_g).norm() < 1e-8, "{}", model.spec().name);
            assert!((&jcb * &z - fd_b).norm() < 1e-8, "{}", model.spec().name);
        }
    }
}

#[test]
fn index_gradient_matches_finite_differences() {
    let mut rng = Rng(11);
    for model in models() {
        let n = model.ndof();
        let nj = model.njoints();
        let mut data = Data::new(&model);
        let weights = [
            IndexWeights::han(nj),
            IndexWeights::han(nj).horizontal_only(),
            IndexWeights {
                w1: [1.0, 2.0, 0.5],
                w2: vec![0.3, 0.2, 0.1],
                w3: [3.0, 5.0],
                limit_buffer: LimitBuffer::OFF,
            },
            // The joint-limit buffer: random joints fall inside and outside it.
            IndexWeights {
                w1: [1.0, 2.0, 0.5],
                w2: vec![0.3, 0.2, 0.1],
                w3: [3.0, 5.0],
                limit_buffer: LimitBuffer {
                    start: 0.3,
                    weight: 2.0,
                },
            },
        ];
        for w in weights {
            let mut index = PerformanceIndex::new(&model, w).unwrap();
            for _ in 0..10 {
                let c = Cfg::random(&model, &mut rng);
                c.update(&model, &mut data);
                let mut g = vec![0.0; n];
                let v0 = index.evaluate(&model, &data, &c.q, Some(&mut g));
                let v1 = index.evaluate(&model, &data, &c.q, None);
                assert_eq!(v0, v1);
                let zeta = rng.vec(n, 1.0);
                let h = 1e-6;
                let cp = c.flow(&model, &zeta, h);
                cp.update(&model, &mut data);
                let jp = index.evaluate(&model, &data, &cp.q, None).total();
                let cm = c.flow(&model, &zeta, -h);
                cm.update(&model, &mut data);
                let jm = index.evaluate(&model, &data, &cm.q, None).total();
                let fd = (jp - jm) / (2.0 * h);
                let an: f64 = g.iter().zip(&zeta).map(|(a, b)| a * b).sum();
                assert!(
                    (fd - an).abs() < 1e-7 * (1.0 + an.abs()),
                    "{}: dJ/dt {an} vs finite difference {fd}",
                    model.spec().name
                );
            }
        }
    }
}

#[test]
fn pseudo_inverse_and_projector() {
    let mut rng = Rng(3);
    for model in models() {
        let n = model.ndof();
        let cfg = ResolverConfig {
            kappa: 100.0,
            task_gain: 5.0,
            weights: IndexWeights {
                w1: [1.0; 3],
                w2: vec![0.01; model.njoints()],
                w3: [5.0, 5.0],
                limit_buffer: LimitBuffer::OFF,
            },
            dls: Default::default(),
            task_rows: Vec::new(),
            kappa_ramp: 0.0,
        };
        let mut res = RedundancyResolver::new(&model, cfg).unwrap();
        let m = res.task_rows().len();
        let mut tested = 0;
        for _ in 0..20 {
            let c = Cfg::random(&model, &mut rng);
            let mut zeta = vec![0.0; n];
            let mut data = Data::new(&model);
            c.update(&model, &mut data);
            let target = TipTrajectory::hold(kinematics::end_effector(&model, &data)).at(0.0);
            let info = res
                .resolve(&model, &c.pos, &c.rot(), &c.q, &target, &mut zeta)
                .unwrap();
            if info.damping > 0.0 {
                continue; // near a singularity DLS trades exactness for bounded rates
            }
            tested += 1;
            let j = res.jacobian().clone();
            let jp = res.pinv().clone();
            let eye = DMatrix::<f64>::identity(m, m);
            assert!((&j * &jp - eye).norm() < 1e-10, "J J+ = I");
            let mut p = DMatrix::zeros(n, n);
            res.projector(&mut p);
            assert!((&j * &p).norm() < 1e-10, "J (I - J+ J) = 0");
            assert!((&p * &p - &p).norm() < 1e-10, "projector idempotent");
            assert!((&p - p.transpose()).norm() < 1e-10, "projector symmetric");
            // Holding the tool: the commanded task velocity is zero, so J ζ_d = 0 and the
            // index decreases at the rate −κ gᵀ P g.
            let z = DVector::from_column_slice(&zeta);
            assert!((&j * &z).norm() < 1e-10);
            let g = res.gradient().clone();
            let rate = g.dot(&z);
            let want = -100.0 * g.dot(&(&p * &g));
            assert!((rate - want).abs() < 1e-9 * (1.0 + want.abs()));
            assert!(rate <= 1e-15);
        }
        assert!(
            tested >= 10,
            "{}: too few regular configurations",
            model.spec().name
        );
    }
}

#[test]
fn damped_least_squares_bounds_the_rates_at_a_singularity() {
    // The free vehicle alone spans the planar task [x, z, θ_y], so the UVMS task Jacobian
    // never loses rank there. Ask also for the y row, which no DOF of the planar model
    // reaches: σ_min = 0, and DLS must give bounded rates that still do the reachable rows.
    let model = Model::preset("paper-planar").unwrap();
    let n = model.ndof();
    let q = [0.3, 1.2, -1.0];
    let (pos, rot) = (Vector3::zeros(), Matrix3::identity());
    let mut data = Data::new(&model);
    kinematics::update(&model, &mut data, &pos, &rot, &q);
    let mut target = TipTrajectory::hold(kinematics::end_effector(&model, &data)).at(0.0);
    target.linear_velocity = Vector3::new(0.1, 0.05, -0.1);
    target.angular_velocity = Vector3::new(0.0, 0.2, 0.0);
    let mut cfg = ResolverConfig::inverse_kinematics(&model, 0.0);
    cfg.task_rows = vec![0, 1, 2, 4];
    let mut res = RedundancyResolver::new(&model, cfg.clone()).unwrap();
    let mut zeta = vec![0.0; n];
    let info = res
        .resolve(&model, &pos, &rot, &q, &target, &mut zeta)
        .unwrap();
    assert!(info.sigma_min < 1e-12);
    assert!((info.damping - 0.05f64.powi(2)).abs() < 1e-15);
    let z = DVector::from_column_slice(&zeta);
    assert!(z.norm() < 1.0, "bounded: {z}");
    let done = res.jacobian() * &z;
    for (r, want) in [(0, 0.1), (2, -0.1), (3, 0.2)] {
        assert!(
            (done[r] - want).abs() < 0.01 * want.abs(),
            "row {r}: {}",
            done[r]
        );
    }
    assert!(done[1].abs() < 1e-12, "the unreachable row stays undone");
    // Without damping the same request is an error, not a NaN.
    cfg.dls.max_damping = 0.0;
    let mut res = RedundancyResolver::new(&model, cfg).unwrap();
    let err = res.resolve(&model, &pos, &rot, &q, &target, &mut zeta);
    assert!(err.is_err());
}

fn random_state(model: &Model, rng: &mut Rng) -> (Cfg, Vec<f64>, Vec<f64>) {
    let c = Cfg::random(model, rng);
    (c, rng.vec(model.ndof(), 0.8), rng.vec(model.ndof(), 2.0))
}

#[test]
fn two_velocity_rnea_reduces_to_the_plant_rnea() {
    let mut rng = Rng(5);
    for mut model in models() {
        for current in [Vector3::zeros(), Vector3::new(0.3, -0.2, 0.1)] {
            model.env.current = current;
            let n = model.ndof();
            let mut data = Data::new(&model);
            let mut sc = RneaScratch::new(&model);
            for _ in 0..10 {
                let (c, zeta, zd) = random_state(&model, &mut rng);
                c.update(&model, &mut data);
                let mut a = vec![0.0; n];
                let mut b = vec![0.0; n];
                dynamics::rnea(&model, &mut data, &zeta, &zd, Terms::ALL, &mut a);
                rnea_two_velocity(
                    &model,
                    &data,
                    &mut sc,
                    &zeta,
                    &zeta,
                    &zd,
                    TwoVelocityTerms::ALL,
                    &mut b,
                );
                for k in 0..n {
                    assert!(
                        (a[k] - b[k]).abs() < 1e-9 * (1.0 + a[k].abs()),
                        "{} dof {k}: {} vs {}",
                        model.spec().name,
                        a[k],
                        b[k]
                    );
                }
            }
        }
    }
}

/// The unit-payload terms (M₁ζ̇_r, C₁(ζ)ζ_r, G₁ for 1 kg at the tool origin) are what a
/// 1 kg point mass at the tool adds to the two-velocity RNEA: the difference of two full
/// evaluations, with and without the mass, in still water and in a current.
#[test]
fn unit_payload_terms_are_what_a_kilogram_at_the_tool_adds() {
    let mut rng = Rng(21);
    for mut model in models() {
        for current in [Vector3::zeros(), Vector3::new(0.3, -0.2, 0.1)] {
            model.env.current = current;
            let mut loaded = model.clone();
            let last = loaded.bodies.len() - 1;
            loaded.bodies[last] = model.bodies[last].with_point_load(1.0, 0.0, &model.tip.pos);
            let n = model.ndof();
            let mut data = Data::new(&model);
            let (mut sc, mut sc_loaded) = (RneaScratch::new(&model), RneaScratch::new(&model));
            for _ in 0..10 {
                let (c, zeta, zd) = random_state(&model, &mut rng);
                let zr = rng.vec(n, 0.8);
                c.update(&model, &mut data);
                let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
                let t = TwoVelocityTerms::ALL;
                rnea_two_velocity(&model, &data, &mut sc, &zeta, &zr, &zd, t, &mut a);
                rnea_two_velocity(&loaded, &data, &mut sc_loaded, &zeta, &zr, &zd, t, &mut b);
                for k in 0..n {
                    let unit = sc.unit_mass[k] + sc.unit_coriolis[k] + sc.unit_gravity[k];
                    let added = b[k] - a[k];
                    assert!(
                        (unit - added).abs() < 1e-9 * (1.0 + a[k].abs()),
                        "{} dof {k}: unit terms {unit} vs added {added}",
                        model.spec().name
                    );
                }
                // Each term alone: G₁ with ζ = ζ_r = ζ̇_r = 0, M₁ζ̇_r with ζ = ζ_r = 0.
                let zero = vec![0.0; n];
                rnea_two_velocity(&model, &data, &mut sc, &zero, &zero, &zero, t, &mut a);
                rnea_two_velocity(
                    &loaded,
                    &data,
                    &mut sc_loaded,
                    &zero,
                    &zero,
                    &zero,
                    t,
                    &mut b,
                );
                for k in 0..n {
                    assert!((sc.unit_gravity[k] - (b[k] - a[k])).abs() < 1e-9 * (1.0 + a[k].abs()));
                    assert_eq!(sc.unit_mass[k], 0.0);
                    assert_eq!(sc.unit_coriolis[k], 0.0);
                }
                rnea_two_velocity(&model, &data, &mut sc, &zero, &zero, &zd, t, &mut a);
                rnea_two_velocity(&loaded, &data, &mut sc_loaded, &zero, &zero, &zd, t, &mut b);
                for k in 0..n {
                    let added = b[k] - a[k] - sc.unit_gravity[k];
                    assert!((sc.unit_mass[k] - added).abs() < 1e-9 * (1.0 + a[k].abs()));
                    assert_eq!(sc.unit_coriolis[k], 0.0);
                }
            }
        }
    }
}

#[test]
fn two_velocity_drag_reduces_to_strip_theory_and_dissipates() {
    let model = Model::preset("paper-planar").unwrap();
    let mut rng = Rng(9);
    for c in &model.cylinders {
        for _ in 0..50 {
            let v = nalgebra::Vector6::from_iterator(rng.vec(6, 1.5));
            let w = nalgebra::Vector6::from_iterator(rng.vec(6, 1.5));
            let a = cylinder_drag(c, &v, 1025.0);
            let b = drag_two_velocity(c, &v, &v, 1025.0);
            assert!((a - b).norm() < 1e-12 * (1.0 + a.norm()));
            // D(v) is positive semidefinite: wᵀ D(v) w ≥ 0, i.e. the drag opposes w.
            assert!(drag_two_velocity(c, &v, &w, 1025.0).dot(&w) <= 1e-12);
        }
    }
}

/// C(q, ζ) column by column: C e_j from the two-velocity RNEA with ζ̇_r = 0, no damping,
/// no restoring forces.
fn coriolis_matrix(model: &Model, data: &Data, sc: &mut RneaScratch, zeta: &[f64]) -> DMatrix<f64> {
    let n = model.ndof();
    let mut c = DMatrix::zeros(n, n);
    let zero = vec![0.0; n];
    let mut col = vec![0.0; n];
    let terms = TwoVelocityTerms {
        inertial: true,
        damping: false,
        restoring: false,
    };
    for j in 0..n {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        rnea_two_velocity(model, data, sc, zeta, &e, &zero, terms, &mut col);
        for i in 0..n {
            c[(i, j)] = col[i];
        }
    }
    c
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let mut rng = Rng(13);
    for model in models() {
        let n = model.ndof();
        let mut data = Data::new(&model);
        let mut sc = RneaScratch::new(&model);
        for _ in 0..10 {
            let (c, zeta, _) = random_state(&model, &mut rng);
            c.update(&model, &mut data);
            let cm = coriolis_matrix(&model, &data, &mut sc, &zeta);
            // C(q, ζ) ζ is the plant's velocity-product term.
            let z = DVector::from_column_slice(&zeta);
            let mut h = vec![0.0; n];
            let inertial = Terms {
                motion: true,
                restoring: false,
            };
            let mut nodamp = model.clone();
            nodamp.linear_damping.fill(0.0);
            nodamp.quadratic_damping.fill(0.0);
            for cyl in nodamp.cylinders.iter_mut() {
                cyl.drag_coefficient = 0.0;
                cyl.skin_friction_coefficient = 0.0;
            }
            let mut d2 = Data::new(&nodamp);
            c.update(&nodamp, &mut d2);
            dynamics::rnea(&nodamp, &mut d2, &zeta, &vec![0.0; n], inertial, &mut h);
            assert!((&cm * &z - DVector::from_column_slice(&h)).norm() < 1e-9);
            // Ṁ along the flow by central differences.
            let step = 1e-6;
            c.flow(&model, &zeta, step).update(&model, &mut data);
            dynamics::crba(&model, &mut data);
            let mp = data.mass.clone();
            c.flow(&model, &zeta, -step).update(&model, &mut data);
            dynamics::crba(&model, &mut data);
            let mm = data.mass.clone();
            let mdot = (mp - mm) / (2.0 * step);
            let n2c = &mdot - &cm * 2.0;
            let sym = (&n2c + n2c.transpose()).norm();
            assert!(
                sym < 1e-6 * (1.0 + mdot.norm()),
                "{}: |N + Nᵀ| = {sym}",
                model.spec().name
            );
        }
    }
}

#[test]
fn reference_integrator_holds_the_tool_and_differentiates_zeta() {
    let model = Model::preset("paper-planar").unwrap();
    let q0 = [20f64.to_radians(), 70f64.to_radians(), -60f64.to_radians()];
    let start = State::from_eta(&[0.0; 6], &q0, &[0.0; 6]);
    let mut data = Data::new(&model);
    kinematics::update(
        &model,
        &mut data,
        &start.position,
        &Matrix3::identity(),
        &q0,
    );
    let tip = kinematics::end_effector(&model, &data);
    for traj in [
        TipTrajectory::hold(tip),
        TipTrajectory::line_by(
            tip,
            Vector3::new(3.0, 0.0, 2.0),
            Vector3::new(0.0, 20f64.to_radians(), 0.0),
            0.0,
            6.0,
            TimeScaling::Cubic,
        )
        .unwrap(),
    ] {
        let cfg = ResolverConfig {
            kappa: 120.0,
            task_gain: 0.0,
            weights: IndexWeights {
                w1: [1.0; 3],
                w2: vec![0.005; 3],
                w3: [5.0, 5.0],
                limit_buffer: LimitBuffer::OFF,
            },
            dls: Default::default(),
            task_rows: Vec::new(),
            kappa_ramp: 0.0,
        };
        let mut gen = ReferenceGenerator::new(&model, cfg).unwrap();
        gen.reset(&model, &start, &traj, 0.0).unwrap();
        let dt = 0.002;
        let mut prev = gen.reference.desired.zeta.clone();
        let mut max_err: f64 = 0.0;
        for k in 0..1500 {
            gen.advance(&model, &traj, dt).unwrap();
            let r = &gen.reference;
            max_err = max_err.max(r.info.task_position_error);
            // ζ̇_d against the difference of successive ζ_d (midpoint, O(dt²)).
            if k > 10 && (r.t - 6.0).abs() > 0.01 {
                let fd = (&r.desired.zeta - &prev) / dt;
                let mid = &r.desired.zeta_dot; // at t; fd is at t − dt/2
                let tol = 0.02 * (1.0 + mid.norm());
                assert!((fd - mid).norm() < tol, "t = {}", r.t);
            }
            prev = r.desired.zeta.clone();
        }
        // Without task feedback (K_t = 0) RK4 alone keeps the tool on the target.
        assert!(max_err < 1e-6, "task error {max_err}");
    }
}

#[test]
fn reference_integrator_substeps_the_stiff_null_space_flow() {
    // κ W3 = 675/s: one RK4 step of 20 ms would be unstable; `max_step` sub-steps it, so
    // 20 ms and 1 ms control periods give the same reference.
    let model = Model::preset("paper-planar").unwrap();
    let q0 = [20f64.to_radians(), 70f64.to_radians(), -60f64.to_radians()];
    let start = State::from_eta(&[0.0; 6], &q0, &[0.0; 6]);
    let mut data = Data::new(&model);
    kinematics::update(
        &model,
        &mut data,
        &start.position,
        &Matrix3::identity(),
        &q0,
    );
    let traj = TipTrajectory::hold(kinematics::end_effector(&model, &data));
    let cfg = ResolverConfig {
        kappa: 135.0,
        task_gain: 5.0,
        weights: IndexWeights {
            w1: [1.0; 3],
            w2: vec![0.005; 3],
            w3: [5.0, 5.0],
            limit_buffer: LimitBuffer::OFF,
        },
        dls: Default::default(),
        task_rows: Vec::new(),
        kappa_ramp: 1.0,
    };
    let run = |dt: f64| {
        let mut gen = ReferenceGenerator::new(&model, cfg.clone()).unwrap();
        gen.reset(&model, &start, &traj, 0.0).unwrap();
        for _ in 0..(2.0 / dt).round() as usize {
            gen.advance(&model, &traj, dt).unwrap();
        }
        gen.reference.desired.clone()
    };
    let (a, b) = (run(0.02), run(0.001));
    assert!((a.q.clone() - &b.q).norm() < 1e-6, "{} vs {}", a.q, b.q);
    assert!((a.position - b.position).norm() < 1e-6);
    assert!(a.eta()[4].abs() < 2f64.to_radians());
}

#[test]
fn sigma_min_on_demand_gives_the_same_rates() {
    // The batch's controllers compute σ_min only where the DLS damping needs it (a
    // Cholesky test of J Jᵀ − σ₀² I decides). The rates and the damping must be those of
    // the resolver that always computes it, for the paper's proposed resolver, plain IK
    // and a singular task, at random configurations, with the threshold σ₀ swept around
    // each configuration's own σ_min (far below, just below, just above, far above).
    let model = Model::preset("paper-planar").unwrap();
    let setup = uvms_core::paper::PaperSetup::new(&model);
    let mut rng = Rng(11);
    let (mut undamped, mut damped) = (0, 0);
    let mut singular = ResolverConfig::inverse_kinematics(&model, 0.0);
    singular.task_rows = vec![0, 1, 2, 4];
    let configs = [
        setup.resolver(&model, uvms_core::paper::Method::Proposed),
        ResolverConfig::inverse_kinematics(&model, 0.0),
        singular,
    ];
    for cfg in configs {
        let mut always = RedundancyResolver::new(&model, cfg.clone()).unwrap();
        for _ in 0..20 {
            let (c, _, _) = random_state(&model, &mut rng);
            let rot = c.att.to_rotation_matrix().into_inner();
            let mut data = Data::new(&model);
            kinematics::update(&model, &mut data, &c.pos, &rot, &c.q);
            let mut target = TipTrajectory::hold(kinematics::end_effector(&model, &data)).at(0.0);
            target.position += Vector3::new(0.05, 0.0, -0.03);
            target.linear_velocity = Vector3::new(0.1, 0.0, -0.1);
            let mut z = vec![0.0; model.ndof()];
            let sigma = always
                .resolve(&model, &c.pos, &rot, &c.q, &target, &mut z)
                .unwrap()
                .sigma_min;
            assert!(sigma.is_finite() && sigma >= 0.0);
            for (threshold, below) in [
                (0.0, false),
                (0.5 * sigma, false),
                (sigma * (1.0 - 1e-9), false),
                (sigma * (1.0 + 1e-9), true),
                (2.0 * sigma, true),
                (0.9, sigma < 0.9),
            ] {
                if sigma == 0.0 && threshold == 0.0 {
                    continue; // σ_min = σ₀ = 0: no damping, either way
                }
                let mut cfg = cfg.clone();
                cfg.dls.threshold = threshold;
                let mut a = RedundancyResolver::new(&model, cfg.clone()).unwrap();
                let mut b = RedundancyResolver::new(&model, cfg).unwrap();
                b.sigma_min_always = false;
                let (mut z1, mut z2) = (vec![0.0; model.ndof()], vec![0.0; model.ndof()]);
                let ra = a.resolve(&model, &c.pos, &rot, &c.q, &target, &mut z1);
                let rb = b.resolve(&model, &c.pos, &rot, &c.q, &target, &mut z2);
                let (ra, rb) = match (ra, rb) {
                    (Ok(ra), Ok(rb)) => (ra, rb),
                    (Err(_), Err(_)) => continue, // singular and undamped: an error both ways
                    (ra, rb) => panic!("σ₀ {threshold}: {ra:?} vs {rb:?}"),
                };
                assert_eq!(z1, z2, "σ_min {sigma}, σ₀ {threshold}");
                assert_eq!(ra.damping, rb.damping, "σ_min {sigma}, σ₀ {threshold}");
                assert_eq!(ra.damping > 0.0, below, "σ_min {sigma}, σ₀ {threshold}");
                if below {
                    damped += 1;
                    assert_eq!(ra.sigma_min, rb.sigma_min);
                } else {
                    undamped += 1;
                    assert!(rb.sigma_min.is_nan(), "not computed: {}", rb.sigma_min);
                }
            }
        }
    }
    assert!(
        undamped >= 100 && damped >= 100,
        "{undamped} undamped, {damped} damped"
    );
}
