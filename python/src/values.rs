//! Python values in and out: arrays, parameter values and overrides.
//!
//! A parameter value is a `bool`, a number, a `str`, or a sequence of numbers
//! (a list, a tuple, a NumPy array of any shape: matrices are read row-major,
//! as every other client writes them).

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString};

use crate::errors;

/// What a Python parameter value is, before it becomes one of the two `Value`
/// types (the registry's, the wire's) that share its four kinds.
pub enum Kind {
    Num(f64),
    List(Vec<f64>),
    Text(String),
    Bool(bool),
}

/// Reads one parameter value; `key` names it in errors.
pub fn kind(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Kind> {
    // bool before numbers: True is an int in Python.
    if v.is_instance_of::<PyBool>() {
        return Ok(Kind::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() || v.is_instance_of::<PyInt>() {
        return Ok(Kind::Num(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Kind::Text(v.extract()?));
    }
    if v.cast::<numpy::PyUntypedArray>().is_ok() {
        // Any dtype and shape: NumPy converts to float64 and flattens in C order.
        let flat = v.call_method1("astype", ("float64",))?.call_method0("ravel")?;
        return Ok(Kind::List(flat.call_method0("tolist")?.extract()?));
    }
    if let Ok(list) = v.extract::<Vec<f64>>() {
        return Ok(Kind::List(list));
    }
    if let Ok(rows) = v.extract::<Vec<Vec<f64>>>() {
        return Ok(Kind::List(rows.into_iter().flatten().collect()));
    }
    Err(errors::parameter(
        format!(
            "parameter {key:?}: expected a number, a bool, a str or a sequence of numbers, got {}",
            v.get_type().name()?
        ),
        Some(key),
    ))
}

/// Overrides from a `dict` of dotted keys (or `None`), in the dict's order.
pub fn overrides(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, Kind)>> {
    let mut out = Vec::new();
    if let Some(d) = d {
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| errors::parameter("override keys are str, like \"sac.horizon\"".into(), None))?;
            let value = kind(&key, &v)?;
            out.push((key, value));
        }
    }
    Ok(out)
}

/// The registry's value.
pub fn to_models(k: Kind) -> sac_models::Value {
    match k {
        Kind::Num(v) => sac_models::Value::Num(v),
        Kind::List(v) => sac_models::Value::List(v),
        Kind::Text(v) => sac_models::Value::Text(v),
        Kind::Bool(v) => sac_models::Value::Bool(v),
    }
}

/// The wire's value.
pub fn to_proto(k: Kind) -> sac_proto::Value {
    match k {
        Kind::Num(v) => sac_proto::Value::Num(v),
        Kind::List(v) => sac_proto::Value::List(v),
        Kind::Text(v) => sac_proto::Value::Text(v),
        Kind::Bool(v) => sac_proto::Value::Bool(v),
    }
}

/// A registry value as a Python object.
pub fn from_models<'py>(py: Python<'py>, v: &sac_models::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        sac_models::Value::Num(x) => x.into_pyobject(py)?.into_any(),
        sac_models::Value::List(x) => PyList::new(py, x)?.into_any(),
        sac_models::Value::Text(x) => x.into_pyobject(py)?.into_any(),
        sac_models::Value::Bool(x) => PyBool::new(py, *x).to_owned().into_any(),
    })
}

/// A wire value as a Python object.
pub fn from_proto<'py>(py: Python<'py>, v: &sac_proto::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        sac_proto::Value::Num(x) => x.into_pyobject(py)?.into_any(),
        sac_proto::Value::List(x) => PyList::new(py, x)?.into_any(),
        sac_proto::Value::Text(x) => x.into_pyobject(py)?.into_any(),
        sac_proto::Value::Bool(x) => PyBool::new(py, *x).to_owned().into_any(),
    })
}

/// Copies a state (a 1-D float64 array without conversion, else any sequence
/// of numbers) into `out`, checking its length.
pub fn read_vector(what: &str, v: &Bound<'_, PyAny>, n: usize, out: &mut Vec<f64>) -> PyResult<()> {
    out.clear();
    if let Ok(a) = v.cast::<PyArray1<f64>>() {
        let r = a
            .try_readonly()
            .map_err(|e| errors::dimension(format!("{what}: {e}")))?;
        match r.as_slice() {
            Ok(s) => out.extend_from_slice(s),
            Err(_) => out.extend(r.as_array().iter().copied()),
        }
    } else {
        let list: Vec<f64> = v.extract().map_err(|_| {
            errors::dimension(format!(
                "{what}: expected a 1-D sequence of {n} numbers, got {}",
                v.get_type().name().map(|n| n.to_string()).unwrap_or_default()
            ))
        })?;
        out.extend(list);
    }
    if out.len() != n {
        return Err(errors::dimension(format!(
            "{what} has {} entries, the model needs {n}",
            out.len()
        )));
    }
    Ok(())
}

/// A new 1-D float64 array.
pub fn array<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}
