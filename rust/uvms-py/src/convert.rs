//! Conversion between numpy/Python values and the core's vectors, matrices and poses: the
//! shapes, dtypes and ranges checked, with errors that name the argument.

use crate::errors::Py;

use nalgebra::{DMatrix, Matrix3, Vector3};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use uvms_core::control::trajectory::TimeScaling;

use uvms_core::model::Model;

pub(crate) type Arr1<'py> = Bound<'py, PyArray1<f64>>;

pub(crate) type Arr2<'py> = Bound<'py, PyArray2<f64>>;

pub(crate) fn vout<'py>(py: Python<'py>, v: &[f64]) -> Arr1<'py> {
    Array1::from_vec(v.to_vec()).into_pyarray(py)
}

pub(crate) fn mout<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Arr2<'py> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub(crate) fn m3out<'py>(py: Python<'py>, m: &Matrix3<f64>) -> Arr2<'py> {
    Array2::from_shape_fn((3, 3), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub(crate) fn v3(obj: &Bound<'_, PyAny>, field: &str, what: &str) -> PyResult<Vector3<f64>> {
    let v = vec_arg(obj, field, &[3], what)?;
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// A (3, 3) rotation matrix (orthonormal, det +1 to 1e-6).
pub(crate) fn rot_arg(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Matrix3<f64>> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "float64"))
        .map_err(|_| PyTypeError::new_err(format!("{field}: expected a (3, 3) rotation matrix")))?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    if shape != [3, 3] {
        return Err(PyValueError::new_err(format!(
            "{field}: expected shape (3, 3) (rotation matrix, tool → earth), got {shape:?}"
        )));
    }
    let flat = arr.call_method0("ravel")?;
    let v = vec_arg(&flat, field, &[9], "rotation matrix entries")?;
    let r = Matrix3::from_row_slice(&v);
    if (r.transpose() * r - Matrix3::identity()).norm() > 1e-6 || r.determinant() < 0.0 {
        return Err(PyValueError::new_err(format!(
            "{field}: not a rotation matrix (RᵀR = I and det R = +1 to 1e-6)"
        )));
    }
    Ok(r)
}

/// η as 6-vector from 6 values or the free subset.
pub(crate) fn eta_arg(model: &Model, obj: &Bound<'_, PyAny>, field: &str) -> PyResult<[f64; 6]> {
    let nf = model.nfree_vehicle();
    let lens: Vec<usize> = if nf == 6 { vec![6] } else { vec![6, nf] };
    let v = vec_arg(
        obj,
        field,
        &lens,
        "vehicle pose [x, y, z, phi, theta, psi] (m, rad, earth frame NED) or its free subset",
    )?;
    Ok(model.full_eta(&v, field).py()?.0)
}

pub(crate) fn q_arg(model: &Model, obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Vec<f64>> {
    vec_arg(obj, field, &[model.njoints()], "joint angles, rad")
}

pub(crate) fn zeta_arg(model: &Model, obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Vec<f64>> {
    vec_arg(
        obj,
        field,
        &[model.ndof()],
        "[nu_free (body frame), qdot], m/s and rad/s",
    )
}

pub(crate) fn num(key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    if v.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{key}: expected a number, got a bool"
        )));
    }
    let x: f64 = v
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("{key}: expected a number")))?;
    if !x.is_finite() {
        return Err(PyValueError::new_err(format!(
            "{key}: expected a finite number, got {x}"
        )));
    }
    Ok(x)
}

pub(crate) fn arr3(key: &str, v: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; 3]> {
    let x = vec_arg(v, key, &[3], what)?;
    Ok([x[0], x[1], x[2]])
}
pub(crate) fn scaling_arg(s: &str) -> PyResult<TimeScaling> {
    s.parse().py_field("scaling")
}

/// Convert any array-like to a finite float64 vector of length `len`, or raise an error
/// that names `field`.
pub(crate) fn vec_arg(
    obj: &Bound<'_, PyAny>,
    field: &str,
    lens: &[usize],
    what: &str,
) -> PyResult<Vec<f64>> {
    let np = PyModule::import(obj.py(), "numpy")?;
    let arr = np.call_method1("asarray", (obj,)).map_err(|_| {
        PyTypeError::new_err(format!("{field}: expected an array of numbers ({what})"))
    })?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u" | "b") {
        return Err(PyTypeError::new_err(format!(
            "{field}: expected real numbers ({what}), got dtype {}",
            arr.getattr("dtype")?.str()?
        )));
    }
    let arr = np.call_method1("asarray", (arr, "float64"))?;
    let arr = arr.cast_into::<PyArray1<f64>>().map_err(|_| {
        let shape = obj
            .getattr("shape")
            .and_then(|s| s.str().map(|s| s.to_string()))
            .unwrap_or_else(|_| "not 1-D".into());
        PyValueError::new_err(format!(
            "{field}: expected a 1-D array ({what}), got shape {shape}"
        ))
    })?;
    let v: Vec<f64> = arr.readonly().as_slice()?.to_vec();
    if !lens.contains(&v.len()) {
        let exp: Vec<String> = lens.iter().map(|l| format!("({l},)")).collect();
        return Err(PyValueError::new_err(format!(
            "{field}: expected shape {} ({what}), got ({},)",
            exp.join(" or "),
            v.len()
        )));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{field}: element {i} is {} (all values must be finite)",
            v[i]
        )));
    }
    Ok(v)
}
