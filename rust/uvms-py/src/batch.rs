//! Binding of `uvms_core::batch::Batch` (`uvms_gym._core.Batch`): task settings from a
//! dict, and a step that writes into caller-preallocated numpy buffers with the GIL
//! released.

use crate::errors::Py;
use crate::PyModel;
use numpy::ndarray::Array3;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyDictMethods};
use uvms_core::batch::{Autoreset, Batch, BatchState, StepBuffers, NINFO};
use uvms_core::control::trajectory::TipTrajectory;
use uvms_core::dynamics::kinematics;
use uvms_core::env::{ActionMode, TaskConfig, INFO_FIELDS};

fn float(key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    if v.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{key}: expected a number, got a bool"
        )));
    }
    v.extract::<f64>().map_err(|_| {
        PyTypeError::new_err(format!("{key}: expected a number, got {}", type_name(v)))
    })
}

fn range(key: &str, v: &Bound<'_, PyAny>) -> PyResult<[f64; 2]> {
    let r: Vec<f64> = v.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{key}: expected a pair [low, high] of numbers, got {}",
            type_name(v)
        ))
    })?;
    if r.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "{key}: expected a pair [low, high], got {} values",
            r.len()
        )));
    }
    Ok([r[0], r[1]])
}

/// An integer ≥ `min`: a Python int or any integral NumPy scalar (anything with
/// `__index__` but a bool), or a clear error naming `key`.
fn count(key: &str, v: &Bound<'_, PyAny>, min: usize) -> PyResult<usize> {
    let bad = || {
        format!(
            "{key}: expected an integer >= {min}, got {}",
            v.repr().map(|r| r.to_string()).unwrap_or_default()
        )
    };
    if v.is_instance_of::<pyo3::types::PyBool>() || v.is_instance_of::<pyo3::types::PyFloat>() {
        return Err(PyTypeError::new_err(bad()));
    }
    let index = v
        .py()
        .import("operator")?
        .call_method1("index", (v,))
        .map_err(|_| PyTypeError::new_err(bad()))?;
    match index.extract::<u64>() {
        Ok(x) if x >= min as u64 => usize::try_from(x).map_err(|_| PyValueError::new_err(bad())),
        _ => Err(PyValueError::new_err(bad())),
    }
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// Names of every task setting accepted as a keyword.
pub const TASK_KEYS: [&str; 40] = [
    "control_dt",
    "substeps",
    "episode_seconds",
    "dx_range",
    "dy_range",
    "dz_range",
    "dpitch_range",
    "duration_range",
    "start_joint_fraction",
    "payload_range",
    "payload_density",
    "randomize_hydrodynamics",
    "max_current",
    "obs_noise",
    "action_mode",
    "residual_scale",
    "nullspace_scale",
    "w_track",
    "w_energy",
    "w_att",
    "w_jl",
    "w_rm",
    "track_scale",
    "power_scale",
    "attitude_scale",
    "jl_buffer",
    "rm_scale",
    "termination_cost",
    "success_position",
    "success_orientation",
    "orientation_scale",
    "max_tip_error",
    "max_speed",
    "controller_dt",
    "controller_substeps",
    "controller",
    "controller_index",
    "limit_buffer_start",
    "limit_buffer_weight",
    "thrust_allocation",
];

/// A string setting (a name that the core then parses), or a TypeError naming `key`.
fn name(key: &str, v: &Bound<'_, PyAny>) -> PyResult<String> {
    v.extract().map_err(|_| {
        PyTypeError::new_err(format!("{key}: expected a string, got {}", type_name(v)))
    })
}

/// TaskConfig from keyword settings; unknown keys and wrong types are errors that name
/// the key.
fn task_config(
    model: &uvms_core::Model,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<TaskConfig> {
    let mut c = TaskConfig::for_model(model);
    let Some(kw) = kwargs else { return Ok(c) };
    for (k, v) in kw.iter() {
        let key: String = k.extract()?;
        match key.as_str() {
            "control_dt" => c.control_dt = float(&key, &v)?,
            "substeps" => c.substeps = count("substeps", &v, 1)?,
            "episode_seconds" => c.episode_seconds = float(&key, &v)?,
            "dx_range" => c.dx_range = range(&key, &v)?,
            "dy_range" => c.dy_range = range(&key, &v)?,
            "dz_range" => c.dz_range = range(&key, &v)?,
            "dpitch_range" => c.dpitch_range = range(&key, &v)?,
            "duration_range" => c.duration_range = range(&key, &v)?,
            "start_joint_fraction" => c.start_joint_fraction = float(&key, &v)?,
            "payload_range" => c.payload_range = range(&key, &v)?,
            "payload_density" => c.payload_density = float(&key, &v)?,
            "randomize_hydrodynamics" => {
                c.randomize_hydrodynamics = v.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "randomize_hydrodynamics: expected a bool, got {}",
                        type_name(&v)
                    ))
                })?
            }
            "max_current" => c.max_current = float(&key, &v)?,
            "obs_noise" => c.obs_noise = float(&key, &v)?,
            "action_mode" => {
                let s: String = v.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "action_mode: expected a string, got {}",
                        type_name(&v)
                    ))
                })?;
                c.action_mode = s.parse::<ActionMode>().py()?;
            }
            "residual_scale" => c.residual_scale = float(&key, &v)?,
            "nullspace_scale" => c.nullspace_scale = float(&key, &v)?,
            "w_track" => c.w_track = float(&key, &v)?,
            "w_energy" => c.w_energy = float(&key, &v)?,
            "w_att" => c.w_att = float(&key, &v)?,
            "w_jl" => c.w_jl = float(&key, &v)?,
            "w_rm" => c.w_rm = float(&key, &v)?,
            "track_scale" => c.track_scale = float(&key, &v)?,
            "power_scale" => {
                c.power_scale = if v.is_none() {
                    None
                } else {
                    Some(float(&key, &v)?)
                }
            }
            "attitude_scale" => c.attitude_scale = float(&key, &v)?,
            "jl_buffer" => c.jl_buffer = float(&key, &v)?,
            "rm_scale" => c.rm_scale = float(&key, &v)?,
            "termination_cost" => c.termination_cost = float(&key, &v)?,
            "success_position" => c.success_position = float(&key, &v)?,
            "success_orientation" => c.success_orientation = float(&key, &v)?,
            "orientation_scale" => c.orientation_scale = float(&key, &v)?,
            "max_tip_error" => c.max_tip_error = float(&key, &v)?,
            "max_speed" => c.max_speed = float(&key, &v)?,
            "controller_dt" => c.controller_dt = float(&key, &v)?,
            "controller_substeps" => c.controller_substeps = count("controller_substeps", &v, 1)?,
            "controller" => {
                c.controller = v.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "controller: expected a bool, got {}",
                        type_name(&v)
                    ))
                })?
            }
            "controller_index" => {
                c.controller_index = name(&key, &v)?.parse().py_field("controller_index")?
            }
            "limit_buffer_start" => c.limit_buffer_start = float(&key, &v)?,
            "limit_buffer_weight" => c.limit_buffer_weight = float(&key, &v)?,
            "thrust_allocation" => {
                c.thrust_allocation = name(&key, &v)?.parse().py_field("thrust_allocation")?
            }
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "unknown keyword argument `{key}`; expected one of: {}",
                    TASK_KEYS.join(", ")
                )))
            }
        }
    }
    c.validate().py()?;
    Ok(c)
}

/// (eta, q, zeta, time) of one environment.
type EnvState<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    f64,
);

/// N environments stepped natively. See `uvms_gym/_core.pyi`.
#[pyclass(name = "Batch", module = "uvms_gym._core")]
pub struct PyBatch {
    batch: Batch,
}

fn check_buffer<T: numpy::Element>(
    name: &str,
    a: &Bound<'_, numpy::PyArrayDyn<T>>,
    shape: &[usize],
) -> PyResult<()> {
    if a.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a buffer of shape {shape:?}, got {:?}",
            a.shape()
        )));
    }
    if !a.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a C-contiguous buffer"
        )));
    }
    Ok(())
}

/// Borrow a buffer for writing, or raise ValueError naming it (read-only, or the same
/// array passed twice).
fn writable<'py, T: numpy::Element>(
    name: &str,
    a: &Bound<'py, numpy::PyArrayDyn<T>>,
) -> PyResult<numpy::PyReadwriteArrayDyn<'py, T>> {
    a.try_readwrite().map_err(|e| {
        PyValueError::new_err(format!(
            "{name}: expected a writable buffer not passed elsewhere in the call ({e})"
        ))
    })
}

/// A saved batch state (`Batch.get_state`): live in this process, or bytes (from pickling
/// or `from_bytes`), decoded by the `Batch.set_state` that receives them.
enum Saved {
    Live(Box<BatchState>),
    Encoded(Vec<u8>),
}

#[pyclass(name = "BatchState", module = "uvms_gym._core", frozen)]
pub(crate) struct PyBatchState(Saved);

#[pymethods]
impl PyBatchState {
    fn __repr__(&self) -> String {
        match &self.0 {
            Saved::Live(s) => format!("{s:?}"),
            Saved::Encoded(b) => format!("BatchState({} encoded bytes)", b.len()),
        }
    }

    /// The state as bytes (`from_bytes` takes them back, in any process).
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        match &self.0 {
            Saved::Live(s) => {
                let bytes = py.detach(|| s.to_bytes()).py()?;
                Ok(PyBytes::new(py, &bytes))
            }
            Saved::Encoded(b) => Ok(PyBytes::new(py, b)),
        }
    }

    /// A state from `to_bytes`; it is checked when a `Batch.set_state` decodes it.
    #[staticmethod]
    fn from_bytes(data: &Bound<'_, PyAny>) -> PyResult<Self> {
        let data = data.cast::<PyBytes>().map_err(|_| {
            PyTypeError::new_err(format!(
                "data: expected bytes from BatchState.to_bytes(), got {}",
                data.get_type().name().map_or("?".into(), |n| n.to_string())
            ))
        })?;
        Ok(Self(Saved::Encoded(data.as_bytes().to_vec())))
    }

    /// Pickling: a state travels as its bytes.
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let ctor = slf.get_type().getattr("from_bytes")?;
        Ok((ctor, (slf.get().to_bytes(slf.py())?,)))
    }
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (model, num_envs, num_threads = None, autoreset = "next_step", **kwargs))]
    fn new(
        model: &PyModel,
        num_envs: &Bound<'_, PyAny>,
        num_threads: Option<&Bound<'_, PyAny>>,
        autoreset: &str,
        kwargs: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let num_envs = count("num_envs", num_envs, 1)?;
        let num_threads = match num_threads {
            Some(t) => count("num_threads", t, 0)?,
            None => 0,
        };
        let cfg = task_config(&model.model, kwargs)?;
        let autoreset = match autoreset {
            "next_step" => Autoreset::NextStep,
            "same_step" => Autoreset::SameStep,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "autoreset: expected \"next_step\" or \"same_step\", got \"{autoreset}\""
                )))
            }
        };
        let batch = Batch::new(model.model.clone(), cfg, num_envs, num_threads, autoreset).py()?;
        Ok(Self { batch })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.num_envs()
    }

    /// A copy of every environment's state (physics, controller, RNG, episode).
    fn get_state(&self) -> PyBatchState {
        PyBatchState(Saved::Live(Box::new(self.batch.state())))
    }

    /// Restore a state from `get_state` (or its bytes) of a batch of the same model, size
    /// and task settings.
    fn set_state(&mut self, py: Python<'_>, state: &PyBatchState) -> PyResult<()> {
        match &state.0 {
            Saved::Live(s) => self.batch.set_state(s).py(),
            Saved::Encoded(b) => {
                let batch = &mut self.batch;
                py.detach(|| batch.state_from_bytes(b).and_then(|s| batch.set_state(&s)))
                    .py()
            }
        }
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.batch.obs_dim()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.batch.action_dim()
    }
    #[getter]
    fn num_threads(&self) -> usize {
        self.batch.num_threads()
    }
    #[getter]
    fn control_dt(&self) -> f64 {
        self.batch.config().control_dt
    }
    #[getter]
    fn max_steps(&self) -> u64 {
        self.batch.config().max_steps()
    }
    /// P_s of the reward's energy term, W.
    #[getter]
    fn power_scale(&self) -> f64 {
        self.batch.power_scale()
    }
    #[getter]
    fn action_mode(&self) -> String {
        format!("{:?}", self.batch.config().action_mode).to_lowercase()
    }
    /// [(name, start, length)] of the observation blocks.
    #[getter]
    fn obs_layout(&self) -> Vec<(String, usize, usize)> {
        uvms_core::env::obs_layout(self.batch.model(), self.batch.action_dim())
            .into_iter()
            .map(|(n, a, l)| (n.to_string(), a, l))
            .collect()
    }
    /// Random payload mass (kg) of environment `i`'s episode.
    fn payload(&self, i: usize) -> PyResult<f64> {
        self.check_index(i)?;
        Ok(self.batch.env_payload(i))
    }

    /// (low, high) float32 bounds of the observation (obs_dim each).
    #[getter]
    fn obs_bounds<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>) {
        let (lo, hi) = uvms_core::env::obs_bounds(
            self.batch.model(),
            self.batch.config(),
            self.batch.action_dim(),
        );
        (lo.into_pyarray(py), hi.into_pyarray(py))
    }
    #[getter]
    fn info_fields(&self) -> Vec<&'static str> {
        INFO_FIELDS.to_vec()
    }
    #[getter]
    fn model(&self) -> PyModel {
        PyModel::wrap(self.batch.model().clone())
    }

    /// Reset (all, or where `mask` is True), reseeding from `seeds` (list of int or None,
    /// one per environment; or None). Writes obs (N, obs_dim) float32 and info
    /// (N, NINFO) float64 rows of the reset environments.
    #[pyo3(signature = (obs, info, seeds = None, mask = None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        obs: &Bound<'_, numpy::PyArrayDyn<f32>>,
        info: &Bound<'_, numpy::PyArrayDyn<f64>>,
        seeds: Option<Vec<Option<u64>>>,
        mask: Option<&Bound<'_, numpy::PyArrayDyn<bool>>>,
    ) -> PyResult<()> {
        let n = self.batch.num_envs();
        check_buffer("obs", obs, &[n, self.batch.obs_dim()])?;
        check_buffer("info", info, &[n, NINFO])?;
        let mask: Option<Vec<bool>> = match mask {
            Some(m) => {
                check_buffer("reset_mask", m, &[n])?;
                Some(
                    m.try_readonly()
                        .map_err(|e| PyValueError::new_err(format!("reset_mask: {e}")))?
                        .as_slice()?
                        .to_vec(),
                )
            }
            None => None,
        };
        let seeds = seeds.unwrap_or_default();
        let mut obs = writable("obs", obs)?;
        let mut info = writable("info", info)?;
        let (o, i) = (obs.as_slice_mut()?, info.as_slice_mut()?);
        let batch = &mut self.batch;
        py.detach(|| batch.reset(&seeds, mask.as_deref(), o, i))
            .py()
    }

    /// One batched step: `actions` (N, action_dim) float32; results are written into the
    /// given buffers. Raises (changing nothing) on a bad shape or non-finite action.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f32>,
        obs: &Bound<'_, numpy::PyArrayDyn<f32>>,
        reward: &Bound<'_, numpy::PyArrayDyn<f64>>,
        terminated: &Bound<'_, numpy::PyArrayDyn<bool>>,
        truncated: &Bound<'_, numpy::PyArrayDyn<bool>>,
        info: &Bound<'_, numpy::PyArrayDyn<f64>>,
        final_obs: &Bound<'_, numpy::PyArrayDyn<f32>>,
        final_info: &Bound<'_, numpy::PyArrayDyn<f64>>,
        ended: &Bound<'_, numpy::PyArrayDyn<bool>>,
    ) -> PyResult<()> {
        let (n, od, na) = (
            self.batch.num_envs(),
            self.batch.obs_dim(),
            self.batch.action_dim(),
        );
        if actions.shape() != [n, na] {
            return Err(PyValueError::new_err(format!(
                "actions: expected shape ({n}, {na}), got {:?}",
                actions.shape()
            )));
        }
        check_buffer("obs", obs, &[n, od])?;
        check_buffer("reward", reward, &[n])?;
        check_buffer("terminated", terminated, &[n])?;
        check_buffer("truncated", truncated, &[n])?;
        check_buffer("info", info, &[n, NINFO])?;
        check_buffer("final_obs", final_obs, &[n, od])?;
        check_buffer("final_info", final_info, &[n, NINFO])?;
        check_buffer("ended", ended, &[n])?;
        let acts = actions.as_slice()?;
        let mut o = writable("obs", obs)?;
        let mut r = writable("reward", reward)?;
        let mut te = writable("terminated", terminated)?;
        let mut tr = writable("truncated", truncated)?;
        let mut i = writable("info", info)?;
        let mut fo = writable("final_obs", final_obs)?;
        let mut fi = writable("final_info", final_info)?;
        let mut e = writable("ended", ended)?;
        let bufs = StepBuffers {
            obs: o.as_slice_mut()?,
            reward: r.as_slice_mut()?,
            terminated: te.as_slice_mut()?,
            truncated: tr.as_slice_mut()?,
            info: i.as_slice_mut()?,
            final_obs: fo.as_slice_mut()?,
            final_info: fi.as_slice_mut()?,
            ended: e.as_slice_mut()?,
        };
        let batch = &mut self.batch;
        py.detach(|| batch.step(acts, bufs)).py()
    }

    /// State of environment `i`: (eta (6,), q (n,), zeta (ndof,), time s).
    fn env_state<'py>(&self, py: Python<'py>, i: usize) -> PyResult<EnvState<'py>> {
        self.check_index(i)?;
        let (s, t, _) = self.batch.env_state(i);
        Ok((
            s.eta().to_vec().into_pyarray(py),
            s.q.as_slice().to_vec().into_pyarray(py),
            s.zeta.as_slice().to_vec().into_pyarray(py),
            t,
        ))
    }

    /// Step `steps` times with zero actions entirely in Rust (GIL released); returns the
    /// seconds spent: the Rust-only throughput baseline of `uvms-gym bench`.
    fn bench_native(&mut self, py: Python<'_>, steps: usize) -> f64 {
        let batch = &mut self.batch;
        py.detach(|| batch.bench(steps))
    }

    /// Thrusts (k,) applied to environment `i` in its last step, N.
    fn thrust<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.check_index(i)?;
        Ok(self.batch.env_thrust(i).to_vec().into_pyarray(py))
    }

    /// Earth-frame (nbodies + 1, 4, 4) frames of environment `i` (vehicle, links, tool).
    fn frames<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray3<f64>>> {
        self.check_index(i)?;
        let (s, _, _) = self.batch.env_state(i);
        let model = self.batch.env_model(i);
        let mut data = uvms_core::Data::new(model);
        let rot = s.attitude.to_rotation_matrix().into_inner();
        kinematics::update(model, &mut data, &s.position, &rot, s.q.as_slice());
        let mut poses = data.world.clone();
        poses.push(kinematics::end_effector(model, &data));
        Ok(
            Array3::from_shape_fn((poses.len(), 4, 4), |(b, r, c)| match (r, c) {
                (3, 3) => 1.0,
                (3, _) => 0.0,
                (_, 3) => poses[b].pos[r],
                _ => poses[b].rot[(r, c)],
            })
            .into_pyarray(py),
        )
    }

    /// The current episode of environment `i` as a dict: `start_position` (3,),
    /// `start_rotation` (3, 3) (earth frame), `offset` (3,) m, `rotation_offset` (3,)
    /// rotation vector rad, `duration` s, `payload_mass` kg, `time` s.
    fn episode<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        self.check_index(i)?;
        let (_, t, line) = self.batch.env_state(i);
        let (start, end, rotation, duration) = line_parts(&line);
        let d = PyDict::new(py);
        d.set_item(
            "start_position",
            start.pos.as_slice().to_vec().into_pyarray(py),
        )?;
        let r = start.rot;
        let rot = numpy::ndarray::Array2::from_shape_fn((3, 3), |(a, b)| r[(a, b)]);
        d.set_item("start_rotation", rot.into_pyarray(py))?;
        let offset = end.pos - start.pos;
        d.set_item("offset", offset.as_slice().to_vec().into_pyarray(py))?;
        d.set_item(
            "rotation_offset",
            rotation.as_slice().to_vec().into_pyarray(py),
        )?;
        d.set_item("duration", duration)?;
        d.set_item("payload_mass", self.batch.env_payload(i))?;
        d.set_item("time", t)?;
        Ok(d)
    }

    /// Desired tip path of environment `i`: (start (3,), goal (3,), desired now (3,)),
    /// earth frame, m.
    fn tip_path<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.check_index(i)?;
        let (_, t, line) = self.batch.env_state(i);
        let (start, end, _, _) = line_parts(&line);
        let rows = [start.pos, end.pos, line.at(t).position];
        Ok(numpy::ndarray::Array2::from_shape_fn((3, 3), |(r, c)| rows[r][c]).into_pyarray(py))
    }

    /// The paper's controller (SMC + redundancy resolution, at the control period) as
    /// actions of the `torque` mode, written into `out` (N, action_dim) float32: what
    /// `uvms_gym.policies.SMCPolicy` returns. Needs `controller=True`.
    fn controller_actions(
        &mut self,
        py: Python<'_>,
        out: &Bound<'_, numpy::PyArrayDyn<f32>>,
    ) -> PyResult<()> {
        check_buffer(
            "out",
            out,
            &[self.batch.num_envs(), self.batch.action_dim()],
        )?;
        let mut o = writable("out", out)?;
        let o = o.as_slice_mut()?;
        let batch = &mut self.batch;
        py.detach(|| batch.controller_actions(o)).py()
    }
}

/// (start pose, end pose, rotation vector, duration) of a tip trajectory.
fn line_parts(
    line: &TipTrajectory,
) -> (
    uvms_core::spatial::Pose,
    uvms_core::spatial::Pose,
    nalgebra::Vector3<f64>,
    f64,
) {
    match *line {
        TipTrajectory::Line {
            start,
            end,
            rotation,
            duration,
            ..
        } => (start, end, rotation, duration),
        TipTrajectory::Hold { pose } => (pose, pose, nalgebra::Vector3::zeros(), 0.0),
    }
}

impl PyBatch {
    fn check_index(&self, i: usize) -> PyResult<()> {
        if i < self.batch.num_envs() {
            Ok(())
        } else {
            Err(PyValueError::new_err(format!(
                "env index: expected 0 <= i < {}, got {i}",
                self.batch.num_envs()
            )))
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatch>()?;
    m.add_class::<PyBatchState>()?;
    m.add("TASK_KEYS", TASK_KEYS.to_vec())?;
    m.add("INFO_FIELDS", INFO_FIELDS.to_vec())?;
    Ok(())
}
