//! The one error adapter: every core error becomes a Python exception here, with the
//! core's message (which names the field or key and the expected form).

use pyo3::exceptions::PyValueError;
use pyo3::PyErr;
use uvms_core::error::{
    ArgumentError, ControlError, DynamicsError, ModelError, TaskError, UnknownName,
};

/// Any error of the core.
pub(crate) enum CoreError {
    Model(ModelError),
    Dynamics(DynamicsError),
    Control(ControlError),
    Task(TaskError),
    Name(UnknownName),
    Argument(ArgumentError),
}

macro_rules! from {
    ($($t:ident => $v:ident),*) => {$(
        impl From<$t> for CoreError {
            fn from(e: $t) -> Self {
                CoreError::$v(e)
            }
        }
    )*};
}
from!(
    ModelError => Model,
    DynamicsError => Dynamics,
    ControlError => Control,
    TaskError => Task,
    UnknownName => Name,
    ArgumentError => Argument
);

impl CoreError {
    /// The message the Python user reads.
    fn message(&self) -> String {
        match self {
            // The core names the setting; in Python it is a make kwarg.
            CoreError::Task(TaskError::NeedsController) => {
                "controller actions need the environments made with controller=True".into()
            }
            CoreError::Model(e) => e.to_string(),
            CoreError::Dynamics(e) => e.to_string(),
            CoreError::Control(e) => e.to_string(),
            CoreError::Task(e) => e.to_string(),
            CoreError::Name(e) => e.to_string(),
            CoreError::Argument(e) => e.to_string(),
        }
    }
}

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        PyValueError::new_err(e.message())
    }
}

/// `result.py()?`: a core result as a Python one.
pub(crate) trait Py<T> {
    fn py(self) -> Result<T, PyErr>;
    /// The same, with the message prefixed by `field: `.
    fn py_field(self, field: &str) -> Result<T, PyErr>;
}

impl<T, E: Into<CoreError>> Py<T> for Result<T, E> {
    fn py(self) -> Result<T, PyErr> {
        self.map_err(|e| PyErr::from(e.into()))
    }
    fn py_field(self, field: &str) -> Result<T, PyErr> {
        self.map_err(|e| PyValueError::new_err(format!("{field}: {}", e.into().message())))
    }
}
