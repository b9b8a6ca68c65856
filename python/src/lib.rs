//! `vs3d._vs3d`: the compiled half of the Python package. Three functions over
//! [`vs3d::cli::api`]: run a command as the CLI does (its printed output returned), the CLI's
//! help text of a command, and the law on numpy arrays. Every call that runs a command releases
//! the GIL, so Python threads run commands in parallel. Errors become `ValueError`,
//! `FileNotFoundError` or `KeyboardInterrupt` with the CLI's message; nothing panics across.

use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use vs3d::cli::api::{self, ApiError};

fn to_py(e: ApiError) -> PyErr {
    match e {
        ApiError::Usage(m) | ApiError::Failed(m) => PyValueError::new_err(m),
        ApiError::NotFound(m) => PyFileNotFoundError::new_err(m),
        ApiError::Interrupted(m, _) => PyKeyboardInterrupt::new_err(m),
    }
}

/// Run `vs3d ARGV…` in this process (`argv` without the program name): returns
/// `(exit_code, stdout, stderr)` of what the command printed. The GIL is released meanwhile.
#[pyfunction]
fn run(py: Python<'_>, argv: Vec<String>) -> PyResult<(i32, String, String)> {
    py.detach(|| api::run(argv))
        .map(|o| (o.code, o.stdout, o.stderr))
        .map_err(to_py)
}

/// The CLI's `--help` text of a command (`["simulate"]`, `["live", "servo"]`).
#[pyfunction]
fn help(command: Vec<String>) -> PyResult<String> {
    let mut argv = command;
    argv.push("--help".into());
    match api::run(argv) {
        Err(ApiError::Usage(text)) => Ok(text),
        Err(e) => Err(to_py(e)),
        Ok(o) => Ok(o.stdout),
    }
}

fn points(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<Vec<[f64; 3]>> {
    let shape = a.shape();
    if shape[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected an (n, 3) array of points in metres, got shape ({}, {})",
            shape[0], shape[1]
        )));
    }
    let v = a.as_array();
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

/// The twist `[v; ω]` (m/s, rad/s) of the law for `current` matched by order to `target`
/// (`(n, 3)` float64 arrays); `flags` are `--lambda`, `--interaction`, `--adaptive-gain` as
/// on the command line.
#[pyfunction]
fn law<'py>(
    py: Python<'py>,
    target: PyReadonlyArray2<'py, f64>,
    current: PyReadonlyArray2<'py, f64>,
    flags: Vec<String>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let t = points(&target, "target")?;
    let c = points(&current, "current")?;
    let tw = py.detach(|| api::law(&t, &c, flags)).map_err(to_py)?;
    Ok(PyArray1::from_slice(py, &tw))
}

#[pymodule]
fn _vs3d(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(help, m)?)?;
    m.add_function(wrap_pyfunction!(law, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
