//! `sac._sac`, the compiled part of the Python package `sac` (python/sac):
//! the registry and model files, the controller and a simulated plant in
//! process (`local`), a client of `sacd` through the Rust SDK (`remote`, and
//! `gateway` for many sessions in one message),
//! the action record both produce (`action`), and the exceptions (`errors`).
//!
//! Like `sac-server`, this crate names both `sac-core` types (in process) and
//! `sac-proto` types (over the network); each module keeps to one side.

mod action;
mod errors;
mod gateway;
mod local;
mod remote;
mod values;

use pyo3::prelude::*;

#[pymodule]
fn _sac(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(local::models, m)?)?;
    m.add_function(wrap_pyfunction!(local::model, m)?)?;
    m.add_function(wrap_pyfunction!(local::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(local::load_model_file, m)?)?;
    m.add_class::<local::Model>()?;
    m.add_class::<local::Controller>()?;
    m.add_class::<local::Plant>()?;
    m.add_class::<action::Action>()?;
    m.add_class::<remote::Client>()?;
    m.add_class::<remote::Session>()?;
    m.add_class::<gateway::Gateway>()?;
    m.add_class::<remote::Listener>()?;
    m.add_class::<remote::ActionIterator>()?;
    m.add_class::<remote::ActionSchedule>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PROTOCOL_VERSION", sac_proto::PROTOCOL_VERSION)?;
    Ok(())
}
