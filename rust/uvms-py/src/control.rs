//! Bindings of the paper's algorithms (uvms-core `trajectory`, `redundancy`, `smc`,
//! `energy`, `paper`): conversion and validation only. See `uvms_gym/_core.pyi`.

use crate::convert::*;
use crate::errors::Py;
use crate::paper::{method_arg, setup_from};
use crate::PyModel;
use nalgebra::{DMatrix, UnitQuaternion, Vector3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use uvms_core::control::redundancy::{
    self, DlsConfig, IndexWeights, PerformanceIndex, RedundancyResolver, ReferenceGenerator,
    ResolverConfig,
};
use uvms_core::control::smc::{
    K2Rule, PayloadBound, SlidingModeController, SmcConfig, SmcOutput, SmcTuning,
};
use uvms_core::control::trajectory::TipTrajectory;

use uvms_core::model::Model;
use uvms_core::paper::Method;
use uvms_core::spatial::Pose;
use uvms_core::{dynamics::kinematics, Data, State};

fn weights_from(
    model: &Model,
    w1: &Bound<'_, PyAny>,
    w2: Option<&Bound<'_, PyAny>>,
    w3: &Bound<'_, PyAny>,
) -> PyResult<IndexWeights> {
    let w1 = vec_arg(
        w1,
        "w1",
        &[3],
        "diag(W1) on r_CG - r_CB (earth x, y, z), 1/m^2",
    )?;
    let w2 = match w2 {
        Some(o) => vec_arg(
            o,
            "w2",
            &[model.njoints()],
            "diag(W2), one weight per joint",
        )?,
        None => vec![0.0; model.njoints()],
    };
    let w3 = vec_arg(w3, "w3", &[2], "diag(W3) on [roll, pitch], 1/rad^2")?;
    let w = IndexWeights {
        w1: [w1[0], w1[1], w1[2]],
        w2,
        w3: [w3[0], w3[1]],
        limit_buffer: Default::default(),
    };
    w.validate(model).py()?;
    Ok(w)
}

// ---------------------------------------------------------------------------------------
// Trajectories

/// A tool-frame trajectory (earth frame): hold, or straight line with cubic/quintic time
/// scaling.
#[pyclass(name = "TipTrajectory", module = "uvms_gym._core", from_py_object)]
#[derive(Clone)]
pub(crate) struct PyTipTrajectory {
    pub(crate) traj: TipTrajectory,
}

#[pymethods]
impl PyTipTrajectory {
    /// Hold the pose (position (3,), rotation (3, 3) tool → earth).
    #[staticmethod]
    fn hold(position: &Bound<'_, PyAny>, rotation: &Bound<'_, PyAny>) -> PyResult<Self> {
        let p = v3(position, "position", "tool position, earth frame, m")?;
        let r = rot_arg(rotation, "rotation")?;
        Ok(Self {
            traj: TipTrajectory::hold(Pose::new(r, p)),
        })
    }

    /// Straight line from one pose to another over `duration` s from `start_time`.
    #[staticmethod]
    #[pyo3(signature = (start_position, start_rotation, end_position, end_rotation, duration, start_time = 0.0, scaling = "cubic"))]
    fn line(
        start_position: &Bound<'_, PyAny>,
        start_rotation: &Bound<'_, PyAny>,
        end_position: &Bound<'_, PyAny>,
        end_rotation: &Bound<'_, PyAny>,
        duration: f64,
        start_time: f64,
        scaling: &str,
    ) -> PyResult<Self> {
        let p0 = v3(start_position, "start_position", "m, earth frame")?;
        let r0 = rot_arg(start_rotation, "start_rotation")?;
        let p1 = v3(end_position, "end_position", "m, earth frame")?;
        let r1 = rot_arg(end_rotation, "end_rotation")?;
        TipTrajectory::line(
            Pose::new(r0, p0),
            Pose::new(r1, p1),
            start_time,
            duration,
            scaling_arg(scaling)?,
        )
        .map(|traj| Self { traj })
        .py()
    }

    /// Straight line that moves the tool by `delta_position` (earth frame, m) and turns it
    /// by the earth-frame rotation vector `delta_rotation` (rad).
    #[staticmethod]
    #[pyo3(signature = (start_position, start_rotation, delta_position, delta_rotation, duration, start_time = 0.0, scaling = "cubic"))]
    fn line_by(
        start_position: &Bound<'_, PyAny>,
        start_rotation: &Bound<'_, PyAny>,
        delta_position: &Bound<'_, PyAny>,
        delta_rotation: &Bound<'_, PyAny>,
        duration: f64,
        start_time: f64,
        scaling: &str,
    ) -> PyResult<Self> {
        let p0 = v3(start_position, "start_position", "m, earth frame")?;
        let r0 = rot_arg(start_rotation, "start_rotation")?;
        let dp = v3(delta_position, "delta_position", "m, earth frame")?;
        let dr = v3(
            delta_rotation,
            "delta_rotation",
            "rotation vector, rad, earth frame",
        )?;
        TipTrajectory::line_by(
            Pose::new(r0, p0),
            dp,
            dr,
            start_time,
            duration,
            scaling_arg(scaling)?,
        )
        .map(|traj| Self { traj })
        .py()
    }

    /// The target at time `t`: dict of position (3,), rotation (3, 3), linear_velocity,
    /// angular_velocity, linear_acceleration, angular_acceleration (3,) (earth frame).
    fn sample<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyDict>> {
        if !t.is_finite() {
            return Err(PyValueError::new_err(format!(
                "t: expected a finite time, got {t}"
            )));
        }
        let s = self.traj.at(t);
        let d = PyDict::new(py);
        d.set_item("position", vout(py, s.position.as_slice()))?;
        d.set_item("rotation", m3out(py, &s.rotation))?;
        d.set_item("linear_velocity", vout(py, s.linear_velocity.as_slice()))?;
        d.set_item("angular_velocity", vout(py, s.angular_velocity.as_slice()))?;
        d.set_item(
            "linear_acceleration",
            vout(py, s.linear_acceleration.as_slice()),
        )?;
        d.set_item(
            "angular_acceleration",
            vout(py, s.angular_acceleration.as_slice()),
        )?;
        Ok(d)
    }

    /// Time after which the target is at rest, s.
    #[getter]
    fn end_time(&self) -> f64 {
        self.traj.end_time()
    }

    fn __repr__(&self) -> String {
        match self.traj {
            TipTrajectory::Hold { pose } => format!("TipTrajectory.hold(position={:?})", pose.pos.as_slice()),
            TipTrajectory::Line {
                start,
                end,
                duration,
                start_time,
                scaling,
                ..
            } => format!(
                "TipTrajectory.line({:?} -> {:?}, start_time={start_time}, duration={duration}, scaling={scaling:?})",
                start.pos.as_slice(),
                end.pos.as_slice()
            ),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Performance index and resolver

/// The performance index J_p = J_p1 + J_p2 + J_p3 (paper Eq. 23) and its ζ-gradient.
#[pyclass(name = "PerformanceIndex", module = "uvms_gym._core")]
pub(crate) struct PyPerformanceIndex {
    model: Model,
    data: Data,
    index: PerformanceIndex,
}

impl PyPerformanceIndex {
    fn configure(&mut self, eta: &[f64; 6], q: &[f64]) {
        kinematics::update_eta(&self.model, &mut self.data, eta, q);
    }
}

#[pymethods]
impl PyPerformanceIndex {
    #[new]
    #[pyo3(signature = (model, w1 = None, w2 = None, w3 = None))]
    fn new(
        py: Python<'_>,
        model: &PyModel,
        w1: Option<&Bound<'_, PyAny>>,
        w2: Option<&Bound<'_, PyAny>>,
        w3: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let m = model.model.clone();
        let one = vec![1.0; 3].into_pyobject(py)?.into_any();
        let zero2 = vec![0.0; 2].into_pyobject(py)?.into_any();
        let w = weights_from(&m, w1.unwrap_or(&one), w2, w3.unwrap_or(&zero2))?;
        Ok(Self {
            data: Data::new(&m),
            index: PerformanceIndex::new(&m, w).py()?,
            model: m,
        })
    }

    /// (J_p1, J_p2, J_p3) at the configuration (eta, q).
    fn value(&mut self, eta: &Bound<'_, PyAny>, q: &Bound<'_, PyAny>) -> PyResult<(f64, f64, f64)> {
        let e = eta_arg(&self.model, eta, "eta")?;
        let q = q_arg(&self.model, q, "q")?;
        self.configure(&e, &q);
        let v = self.index.evaluate(&self.model, &self.data, &q, None);
        Ok((v.j1, v.j2, v.j3))
    }

    /// g (ndof,) with dJ_p/dt = g · zeta along the motion.
    fn gradient<'py>(
        &mut self,
        py: Python<'py>,
        eta: &Bound<'py, PyAny>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Arr1<'py>> {
        let e = eta_arg(&self.model, eta, "eta")?;
        let q = q_arg(&self.model, q, "q")?;
        self.configure(&e, &q);
        let mut g = vec![0.0; self.model.ndof()];
        self.index
            .evaluate(&self.model, &self.data, &q, Some(g.as_mut_slice()));
        Ok(vout(py, &g))
    }

    /// {"w1": [3], "w2": [n], "w3": [2]}.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let w = &self.index.weights;
        d.set_item("w1", w.w1.to_vec())?;
        d.set_item("w2", w.w2.clone())?;
        d.set_item("w3", w.w3.to_vec())?;
        Ok(d)
    }
}

/// (r_CG (3,), r_CB (3,), J_CG (3, ndof), J_CB (3, ndof)): whole-system centres (earth
/// frame) and their ζ-Jacobians.
#[pyfunction]
fn center_jacobians<'py>(
    py: Python<'py>,
    model: &PyModel,
    eta: &Bound<'py, PyAny>,
    q: &Bound<'py, PyAny>,
) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr2<'py>, Arr2<'py>)> {
    let m = &model.model;
    let e = eta_arg(m, eta, "eta")?;
    let q = q_arg(m, q, "q")?;
    let mut data = Data::new(m);
    kinematics::update_eta(m, &mut data, &e, &q);
    let (mut jg, mut jb) = (DMatrix::zeros(3, m.ndof()), DMatrix::zeros(3, m.ndof()));
    let (cg, cb) = redundancy::center_jacobians(m, &data, &mut jg, &mut jb);
    Ok((
        vout(py, cg.as_slice()),
        vout(py, cb.as_slice()),
        mout(py, &jg),
        mout(py, &jb),
    ))
}

/// T(Θ) (3, 3): [phi_dot, theta_dot, psi_dot] = T omega_body (ZYX Euler rates).
#[pyfunction]
fn euler_rate_matrix<'py>(py: Python<'py>, roll: f64, pitch: f64) -> Arr2<'py> {
    m3out(py, &redundancy::euler_rate_matrix(roll, pitch))
}

/// Redundancy resolution (paper Eqs. 16–24): zeta_d = J⁺(xdot_d + K_t e_t) + (I − J⁺J)γ.
#[pyclass(name = "RedundancyResolver", module = "uvms_gym._core")]
pub(crate) struct PyResolver {
    model: Model,
    resolver: RedundancyResolver,
    info: redundancy::ResolveInfo,
}

#[pymethods]
impl PyResolver {
    #[new]
    #[pyo3(signature = (model, kappa = 0.0, task_gain = 0.0, w1 = None, w2 = None, w3 = None, dls_threshold = 0.05, dls_max_damping = 0.05, task_rows = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: &PyModel,
        kappa: f64,
        task_gain: f64,
        w1: Option<&Bound<'_, PyAny>>,
        w2: Option<&Bound<'_, PyAny>>,
        w3: Option<&Bound<'_, PyAny>>,
        dls_threshold: f64,
        dls_max_damping: f64,
        task_rows: Option<Vec<usize>>,
    ) -> PyResult<Self> {
        let m = model.model.clone();
        let zero3 = vec![0.0; 3].into_pyobject(py)?.into_any();
        let zero2 = vec![0.0; 2].into_pyobject(py)?.into_any();
        let weights = weights_from(&m, w1.unwrap_or(&zero3), w2, w3.unwrap_or(&zero2))?;
        let cfg = ResolverConfig {
            kappa,
            task_gain,
            weights,
            dls: DlsConfig {
                threshold: dls_threshold,
                max_damping: dls_max_damping,
            },
            task_rows: task_rows.unwrap_or_default(),
            kappa_ramp: 0.0,
        };
        Ok(Self {
            resolver: RedundancyResolver::new(&m, cfg).py()?,
            model: m,
            info: Default::default(),
        })
    }

    /// zeta_d (ndof,) at configuration (eta, q) for `trajectory` at time `t`; `gamma`
    /// (ndof,) adds an external null-space velocity.
    #[pyo3(signature = (eta, q, trajectory, t, kappa_scale = 1.0, gamma = None))]
    #[allow(clippy::too_many_arguments)]
    fn resolve<'py>(
        &mut self,
        py: Python<'py>,
        eta: &Bound<'py, PyAny>,
        q: &Bound<'py, PyAny>,
        trajectory: &PyTipTrajectory,
        t: f64,
        kappa_scale: f64,
        gamma: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Arr1<'py>> {
        let e = eta_arg(&self.model, eta, "eta")?;
        let q = q_arg(&self.model, q, "q")?;
        let gamma = gamma
            .map(|g| zeta_arg(&self.model, g, "gamma"))
            .transpose()?;
        if !t.is_finite() || !kappa_scale.is_finite() {
            return Err(PyValueError::new_err("t and kappa_scale must be finite"));
        }
        let s = State::from_eta(&e, &q, &vec![0.0; self.model.ndof()]);
        let rot = s.attitude.to_rotation_matrix().into_inner();
        let target = trajectory.traj.at(t);
        let mut z = vec![0.0; self.model.ndof()];
        self.info = self
            .resolver
            .resolve_with(
                &self.model,
                &s.position,
                &rot,
                &q,
                &target,
                kappa_scale,
                gamma.as_deref(),
                &mut z,
            )
            .py()?;
        Ok(vout(py, &z))
    }

    /// Task Jacobian J (m, ndof) of the last resolve (earth frame rows `task_rows`).
    #[getter]
    fn jacobian<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        mout(py, self.resolver.jacobian())
    }

    /// J⁺ (ndof, m) of the last resolve.
    #[getter]
    fn pinv<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        mout(py, self.resolver.pinv())
    }

    /// I − J⁺J (ndof, ndof) of the last resolve.
    #[getter]
    fn projector<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        let n = self.model.ndof();
        let mut p = DMatrix::zeros(n, n);
        self.resolver.projector(&mut p);
        mout(py, &p)
    }

    /// ∇J_p (ndof,) of the last resolve.
    #[getter]
    fn gradient<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        vout(py, self.resolver.gradient().as_slice())
    }

    #[getter]
    fn task_rows(&self) -> Vec<usize> {
        self.resolver.task_rows().to_vec()
    }

    /// What the last resolve saw: j1, j2, j3, task errors, sigma_min, damping.
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let i = &self.info;
        d.set_item("j1", i.index.j1)?;
        d.set_item("j2", i.index.j2)?;
        d.set_item("j3", i.index.j3)?;
        d.set_item("task_position_error", i.task_position_error)?;
        d.set_item("task_orientation_error", i.task_orientation_error)?;
        d.set_item("sigma_min", i.sigma_min)?;
        d.set_item("damping", i.damping)?;
        Ok(d)
    }
}

// ---------------------------------------------------------------------------------------
// Setup (the paper's parameters) from keywords

fn smc_dict<'py>(py: Python<'py>, o: &SmcOutput) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("tau_command", vout(py, o.tau_command.as_slice()))?;
    d.set_item("tau_applied", vout(py, o.tau_applied.as_slice()))?;
    d.set_item("thrust", vout(py, o.thrust.as_slice()))?;
    d.set_item("thrust_scale", o.thrust_scale)?;
    d.set_item("joints_clipped", o.joints_clipped)?;
    d.set_item("e", vout(py, o.e.as_slice()))?;
    d.set_item("e_dot", vout(py, o.e_dot.as_slice()))?;
    d.set_item("s", vout(py, o.s.as_slice()))?;
    d.set_item("zeta_r", vout(py, o.zeta_r.as_slice()))?;
    d.set_item("zeta_r_dot", vout(py, o.zeta_r_dot.as_slice()))?;
    d.set_item("k2", vout(py, o.k2.as_slice()))?;
    d.set_item("phi", vout(py, o.phi.as_slice()))?;
    d.set_item("eq34_bound", o.eq34_bound)?;
    Ok(d)
}

/// The sliding-mode controller (paper Eqs. 25–26, 34–35) on a nominal model.
#[pyclass(name = "SlidingModeController", module = "uvms_gym._core")]
pub(crate) struct PySmc {
    model: Model,
    smc: SlidingModeController,
    out: SmcOutput,
}

#[pymethods]
impl PySmc {
    /// Gains from the default rates for `control_dt` (SmcTuning::for_control_period);
    /// `lambda_`, `k1_rate`, `layer_rate`, `k2`, `phi_min` (ndof each) override them.
    #[new]
    #[pyo3(signature = (model, control_dt = 1e-3, payload_mass_bound = 0.0, payload_volume_bound = 0.0, k2_rule = "eq34_componentwise", k2_margin = 0.1, lambda_ = None, k1_rate = None, layer_rate = None, k2 = None, phi_min = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &PyModel,
        control_dt: f64,
        payload_mass_bound: f64,
        payload_volume_bound: f64,
        k2_rule: &str,
        k2_margin: f64,
        lambda_: Option<&Bound<'_, PyAny>>,
        k1_rate: Option<&Bound<'_, PyAny>>,
        layer_rate: Option<&Bound<'_, PyAny>>,
        k2: Option<&Bound<'_, PyAny>>,
        phi_min: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        if !(control_dt.is_finite() && control_dt > 0.0) {
            return Err(PyValueError::new_err(format!(
                "control_dt: expected a time step > 0 s, got {control_dt}"
            )));
        }
        let m = model.model.clone();
        let n = m.ndof();
        let rule: K2Rule = k2_rule.parse().py_field("k2_rule")?;
        let mut tuning = SmcTuning::for_control_period(control_dt);
        tuning.k2_margin = k2_margin;
        let mut cfg = SmcConfig::from_tuning(
            &m,
            &tuning,
            rule,
            PayloadBound {
                mass: payload_mass_bound,
                volume: payload_volume_bound,
            },
        )
        .py()?;
        let vec_n = |o: Option<&Bound<'_, PyAny>>, f: &str, what: &str, dst: &mut Vec<f64>| {
            if let Some(o) = o {
                *dst = vec_arg(o, f, &[n], what)?;
            }
            PyResult::Ok(())
        };
        vec_n(lambda_, "lambda_", "Λ per DOF, 1/s", &mut cfg.lambda)?;
        vec_n(k1_rate, "k1_rate", "Γ per DOF, 1/s", &mut cfg.k1_rate)?;
        vec_n(
            layer_rate,
            "layer_rate",
            "layer rate per DOF, 1/s",
            &mut cfg.layer_rate,
        )?;
        vec_n(k2, "k2", "constant K2 per DOF, N or N m", &mut cfg.k2)?;
        vec_n(phi_min, "phi_min", "Φ_min per DOF", &mut cfg.phi_min)?;
        Ok(Self {
            smc: SlidingModeController::new(&m, cfg).py()?,
            out: SmcOutput::new(&m),
            model: m,
        })
    }

    /// τ (Eq. 25) at plant state (eta, q, zeta) for the desired (eta_d, q_d, zeta_d,
    /// zeta_dot_d); returns a dict (tau_command, tau_applied, thrust, s, e, phi, k2, ...).
    #[allow(clippy::too_many_arguments)]
    fn compute<'py>(
        &mut self,
        py: Python<'py>,
        eta: &Bound<'py, PyAny>,
        q: &Bound<'py, PyAny>,
        zeta: &Bound<'py, PyAny>,
        eta_d: &Bound<'py, PyAny>,
        q_d: &Bound<'py, PyAny>,
        zeta_d: &Bound<'py, PyAny>,
        zeta_dot_d: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let m = &self.model;
        let st = State::from_eta(
            &eta_arg(m, eta, "eta")?,
            &q_arg(m, q, "q")?,
            &zeta_arg(m, zeta, "zeta")?,
        );
        let ed = eta_arg(m, eta_d, "eta_d")?;
        let mut d = redundancy::DesiredState::new(m);
        d.position = Vector3::new(ed[0], ed[1], ed[2]);
        d.attitude = UnitQuaternion::from_euler_angles(ed[3], ed[4], ed[5]);
        d.q.copy_from_slice(&q_arg(m, q_d, "q_d")?);
        d.zeta.copy_from_slice(&zeta_arg(m, zeta_d, "zeta_d")?);
        d.zeta_dot
            .copy_from_slice(&zeta_arg(m, zeta_dot_d, "zeta_dot_d")?);
        self.smc.compute(m, &st, &d, &mut self.out).py()?;
        smc_dict(py, &self.out)
    }

    /// K1 (ndof, ndof) of the last compute.
    #[getter]
    fn k1<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        mout(py, self.smc.k1())
    }

    /// The per-DOF gains in use.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.smc.config;
        let d = PyDict::new(py);
        d.set_item("lambda", c.lambda.clone())?;
        d.set_item("k1_rate", c.k1_rate.clone())?;
        d.set_item("layer_rate", c.layer_rate.clone())?;
        d.set_item("k2", c.k2.clone())?;
        d.set_item("phi_min", c.phi_min.clone())?;
        d.set_item("k2_margin", c.k2_margin)?;
        d.set_item("payload_mass_bound", c.payload_bound.mass)?;
        d.set_item("payload_volume_bound", c.payload_bound.volume)?;
        Ok(d)
    }
}

/// The paper's controller as a policy: redundancy resolution → reference → SMC, on the
/// nominal model (the given model without payload). `act` returns the actuator command
/// for the plant state and advances the reference by `control_dt`.
#[pyclass(name = "PaperController", module = "uvms_gym._core")]
pub(crate) struct PyPaperController {
    nominal: Model,
    reference: ReferenceGenerator,
    smc: SlidingModeController,
    out: SmcOutput,
    traj: Option<TipTrajectory>,
    dt: f64,
}

#[pymethods]
impl PyPaperController {
    #[new]
    #[pyo3(signature = (model, method = "proposed", **settings))]
    fn new(model: &PyModel, method: &str, settings: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let nominal = model
            .model
            .with_payload(0.0, 0.0)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let setup = setup_from(&nominal, settings)?;
        let m = method_arg(method)?;
        setup.validate(&nominal).py()?;
        let smc = setup.controller.smc_config(&nominal).py()?;
        Ok(Self {
            reference: ReferenceGenerator::new(&nominal, setup.resolver(&nominal, m)).py()?,
            smc: SlidingModeController::new(&nominal, smc).py()?,
            out: SmcOutput::new(&nominal),
            traj: None,
            dt: setup.controller.loop_config.control_dt,
            nominal,
        })
    }

    /// Start the reference at configuration (eta, q) at time `t0` for `trajectory`.
    #[pyo3(signature = (eta, q, trajectory, t0 = 0.0))]
    fn reset(
        &mut self,
        eta: &Bound<'_, PyAny>,
        q: &Bound<'_, PyAny>,
        trajectory: &PyTipTrajectory,
        t0: f64,
    ) -> PyResult<()> {
        let m = &self.nominal;
        let st = State::from_eta(
            &eta_arg(m, eta, "eta")?,
            &q_arg(m, q, "q")?,
            &vec![0.0; m.ndof()],
        );
        self.traj = Some(trajectory.traj);
        self.reference.reset(m, &st, &trajectory.traj, t0).py()
    }

    /// The command for plant state (eta, q, zeta) at the reference's current time; then
    /// the reference advances by control_dt. Dict as `SlidingModeController.compute`.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        eta: &Bound<'py, PyAny>,
        q: &Bound<'py, PyAny>,
        zeta: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let Some(traj) = self.traj else {
            return Err(PyValueError::new_err(
                "act: call reset(eta, q, trajectory) first",
            ));
        };
        let m = &self.nominal;
        let st = State::from_eta(
            &eta_arg(m, eta, "eta")?,
            &q_arg(m, q, "q")?,
            &zeta_arg(m, zeta, "zeta")?,
        );
        self.smc
            .compute(m, &st, &self.reference.reference.desired, &mut self.out)
            .py()?;
        let d = smc_dict(py, &self.out)?;
        self.reference.advance(m, &traj, self.dt).py()?;
        Ok(d)
    }

    /// The current reference: t, eta_d (6,), q_d, zeta_d, zeta_dot_d, and the index terms.
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.reference.reference;
        let d = PyDict::new(py);
        d.set_item("t", r.t)?;
        d.set_item("eta_d", r.desired.eta().to_vec())?;
        d.set_item("q_d", vout(py, r.desired.q.as_slice()))?;
        d.set_item("zeta_d", vout(py, r.desired.zeta.as_slice()))?;
        d.set_item("zeta_dot_d", vout(py, r.desired.zeta_dot.as_slice()))?;
        d.set_item("j1", r.info.index.j1)?;
        d.set_item("j2", r.info.index.j2)?;
        d.set_item("j3", r.info.index.j3)?;
        d.set_item("task_position_error", r.info.task_position_error)?;
        Ok(d)
    }

    #[getter]
    fn control_dt(&self) -> f64 {
        self.dt
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTipTrajectory>()?;
    m.add_class::<PyPerformanceIndex>()?;
    m.add_class::<PyResolver>()?;
    m.add_class::<PySmc>()?;
    m.add_class::<PyPaperController>()?;
    m.add_function(wrap_pyfunction!(center_jacobians, m)?)?;
    m.add_function(wrap_pyfunction!(euler_rate_matrix, m)?)?;
    m.add(
        "PAPER_METHODS",
        Method::ALL.iter().map(|m| m.name()).collect::<Vec<_>>(),
    )?;
    Ok(())
}
