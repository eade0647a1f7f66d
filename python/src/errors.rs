//! The package's exceptions: one class per kind of mistake, all under
//! `sac.SacError`, each also under the built-in class a Python user would
//! catch (`ValueError`, `LookupError`, `TimeoutError`, `ConnectionError`).
//! The classes are Python (`sac/_errors.py`: multiple bases are plain there);
//! this module picks the class and fills it.
//!
//! Every instance carries `code` (the wire's error code name, or the model
//! file error's code; `None` for in-process errors without one) and `field`
//! (the parameter a parameter error is about, else `None`), and its message is
//! the Rust error's.

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use sac_client::ClientError;
use sac_core::SacError;
use sac_models::PresetError;
use sac_proto::ErrorCode;

/// An exception of class `sac.<kind>` with `message`, `code` and `field`.
fn raise(kind: &str, message: String, code: Option<&str>, field: Option<&str>) -> PyErr {
    Python::attach(|py| {
        let made = py
            .import("sac._errors")
            .and_then(|m| m.getattr(kind))
            .and_then(|class| class.call1((message.as_str(), code, field)));
        match made {
            Ok(v) => PyErr::from_value(v),
            // Only if the package's Python half is missing.
            Err(_) => PyRuntimeError::new_err(message),
        }
    })
}

/// Whether `e` is a `sac.<kind>`.
pub fn is(py: Python<'_>, e: &PyErr, kind: &str) -> bool {
    py.import("sac._errors")
        .and_then(|m| m.getattr(kind))
        .is_ok_and(|class| e.value(py).is_instance(&class).unwrap_or(false))
}

/// A preset or registry error.
pub fn preset(e: &PresetError) -> PyErr {
    let msg = e.to_string();
    match e {
        PresetError::UnknownModel(_) => raise("UnknownModel", msg, Some("unknown_model"), None),
        PresetError::UnknownPreset { .. } => raise("UnknownPreset", msg, Some("unknown_preset"), None),
        _ => raise("ParameterError", msg, Some("invalid_params"), e.field()),
    }
}

/// An error of one step or of the plant.
pub fn step(e: &SacError) -> PyErr {
    let msg = e.to_string();
    match e {
        SacError::NonFiniteState { .. } | SacError::NonFiniteTime => {
            raise("NonFiniteState", msg, Some("non_finite"), None)
        }
        SacError::StateDimension { .. } | SacError::UnknownLocation(_) => {
            raise("DimensionError", msg, Some("dimension_mismatch"), None)
        }
        _ => raise("StepError", msg, None, None),
    }
}

/// A model file that does not load.
pub fn model_file(e: &sac_modelfile::ModelError) -> PyErr {
    raise("ModelFileError", e.to_string(), Some(e.code()), None)
}

/// A wrong dimension found on the Python side.
pub fn dimension(message: String) -> PyErr {
    raise("DimensionError", message, Some("dimension_mismatch"), None)
}

/// A bad argument found on the Python side.
pub fn parameter(message: String, field: Option<&str>) -> PyErr {
    raise("ParameterError", message, Some("invalid_params"), field)
}

/// A timeout found on the Python side (a wait that ran out).
pub fn timeout(message: String) -> PyErr {
    raise("Timeout", message, None, None)
}

/// A client error: the server's refusals map to the class of their kind
/// (`invalid_params` is a `ParameterError`, as it is in process).
pub fn client(e: &ClientError) -> PyErr {
    let msg = e.to_string();
    match e {
        ClientError::Rejected(r) => {
            let code = Some(r.code.name());
            let field = r.field.as_deref();
            match r.code {
                ErrorCode::InvalidParams => raise("ParameterError", msg, code, field),
                ErrorCode::UnknownModel => raise("UnknownModel", msg, code, field),
                ErrorCode::UnknownPreset => raise("UnknownPreset", msg, code, field),
                ErrorCode::DimensionMismatch => raise("DimensionError", msg, code, field),
                ErrorCode::NonFinite => raise("NonFiniteState", msg, code, field),
                ErrorCode::BadModel => raise("ModelFileError", msg, code, field),
                ErrorCode::UnknownSession | ErrorCode::ShuttingDown => raise("ServerGone", msg, code, field),
                ErrorCode::Timeout => raise("Timeout", msg, code, field),
                _ => raise("Rejected", msg, code, field),
            }
        }
        ClientError::Timeout { .. } => raise("Timeout", msg, None, None),
        ClientError::NoServer => raise("NoServer", msg, None, None),
        ClientError::ServerGone { .. } | ClientError::UnknownSession { .. } => raise("ServerGone", msg, None, None),
        ClientError::InvalidId { .. } => raise("ParameterError", msg, None, None),
        ClientError::Closed => raise("ClientError", msg, None, None),
        _ => raise("ClientError", msg, None, None),
    }
}
