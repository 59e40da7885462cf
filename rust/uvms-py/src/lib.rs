//! Python bindings of uvms-core (`uvms_gym._core`): conversion and validation of inputs
//! only; every computation lives in uvms-core.

mod batch;
mod control;
mod convert;
mod errors;
mod model;
mod paper;

pub(crate) use model::PyModel;

use pyo3::prelude::*;
use pyo3::types::PyModule;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyModel>()?;
    batch::register(m)?;
    control::register(m)?;
    paper::register(m)?;
    m.add(
        "PRESETS",
        uvms_core::model::presets::PRESETS
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>(),
    )?;
    Ok(())
}
