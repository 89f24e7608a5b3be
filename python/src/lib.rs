//! # apm-python
//!
//! `import apm`: the controllers, kinematics and scenarios of the workspace
//! as a CPython extension module (stable ABI, CPython 3.9 and later), built
//! by maturin (`maturin build --release`, as `scripts/setup` does).
//!
//! Every call goes through the same library functions as the `apm` command
//! line, so that both stay one interface:
//!
//! | Python | `apm` | library function |
//! | --- | --- | --- |
//! | `apm.controllers()`, `scenarios()`, `faults()`, `presets()` | `apm list` | [`experiment::list_sections`] |
//! | `apm.Controller(name, config)` | `apm config --controller --config` | [`registry::Entry::build`] (a dict as a table, [`BuildOptions::config_table`], no text) |
//! | `Controller.config()` | `apm config --controller` | [`registry::Built::config`] (the configuration serialised to a table, converted to a dict, no text) |
//! | `apm.sweep(...)` | `apm sweep --grid` | [`Grid::plan`], [`Run::execute`] (each run's levels as typed values, laid over the configuration as a table, no text) |
//! | `Controller.step(frame)` | one `apm step` line | [`protocol::frame_inputs`] (a frame `apm step` would refuse: [`protocol::parse_frame`] of its line), [`protocol::step_inputs`], the reply as [`protocol::command_json`] |
//! | `Controller.step_arrays(...)` | (the same numbers) | [`protocol::frame_inputs`], [`protocol::step_inputs`], the reply as [`protocol::command_json`] |
//! | `apm.ik`, `apm.fk` | `apm ik --json`, `apm fk --json` | [`kinematics::ik`], [`kinematics::fk`], [`kinematics::IkReport::to_json`], [`kinematics::FkReport::to_json`] |
//! | `apm.scenario(name, controller, seed, **options)` | `apm scenario --json` | [`experiment::ScenarioRequest::run`] (the keyword options are its fields), [`Outcome::to_json`](apm_sim::scenarios::Outcome::to_json) |
//!
//! The frame and reply of `step` and `step_arrays` are read and made on
//! CPython's and numpy's C API where that is what costs (`fast.rs`, the
//! crate's one module with `unsafe`).
//!
//! The exceptions (`apm.StepRejected`, `apm.ConfigError`, `apm.ScenarioError`,
//! `apm.KinematicsError`) are defined in Python (`apm/_errors.py`); each
//! carries the message `apm` prints and the field it names.
//!
//! The crate links `apm-sim`'s typed API and `apm-core`, not the command
//! line (`apm-benches`, clap, plotting, the serial stack).

use apm_core::interface::{ActiveSet, Command, Faults, Status};
use apm_core::kinematics::ArmPose;
use apm_core::vehicle::VehicleDescription;
use apm_plant::Realism;
use apm_sim::experiment::{self, ExperimentError, ScenarioRequest};
use apm_sim::faults::FaultName;
use apm_sim::kinematics::{self, KinematicsQueryError};
use apm_sim::protocol::{self, FrameArrays, Rejected};
use apm_sim::registry::{self, BoxedController, BuildError, BuildOptions, Compliance};
use apm_sim::run::{csv_row, CSV_COLUMNS};
use apm_sim::scenarios::moves::Move;
use apm_sim::sweep::{Grid, Level, LevelKind, Param, Row, Run, SweepError};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use std::sync::{Mutex, MutexGuard};

mod fast;

// ---------------------------------------------------------------------------
// Errors

/// The Python exception classes of `apm/_errors.py`, looked up once.
struct ErrorClasses {
    step: Py<PyAny>,
    config: Py<PyAny>,
    scenario: Py<PyAny>,
    kinematics: Py<PyAny>,
    sweep: Py<PyAny>,
}

static ERRORS: PyOnceLock<ErrorClasses> = PyOnceLock::new();

/// Which exception to raise.
#[derive(Clone, Copy)]
enum Kind {
    Step,
    Config,
    Scenario,
    Kinematics,
    Sweep,
}

/// `message` in Python terms: a command-line flag (`--k-psi 0.5`,
/// `--fault-at`) as the keyword argument it is here (`k_psi=0.5`,
/// `fault_at=`).
fn python_terms(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(at) = rest.find("--") {
        let (before, flag) = rest.split_at(at);
        out.push_str(before);
        let name_len = flag[2..]
            .find(|c: char| !(c.is_ascii_lowercase() || c == '-'))
            .unwrap_or(flag.len() - 2);
        let name = &flag[2..2 + name_len];
        if name.is_empty() || !(before.is_empty() || before.ends_with([' ', '(', '\'', '`'])) {
            out.push_str("--");
            rest = &flag[2..];
            continue;
        }
        out.push_str(&name.replace('-', "_"));
        out.push('=');
        rest = &flag[2 + name_len..];
        // `--k-psi 0.5`: the value joins the keyword.
        if let Some(value) = rest.strip_prefix(' ') {
            if value.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '.') {
                rest = value;
            }
        }
    }
    out.push_str(rest);
    out
}

/// The exception class of `kind`; a `RuntimeError` if `apm._errors`
/// cannot be imported (a broken installation).
fn class(py: Python<'_>, kind: Kind) -> PyResult<&Bound<'_, PyAny>> {
    let classes = ERRORS.get_or_try_init(py, || -> PyResult<ErrorClasses> {
        let m = py.import("apm._errors")?;
        Ok(ErrorClasses {
            step: m.getattr("StepRejected")?.unbind(),
            config: m.getattr("ConfigError")?.unbind(),
            scenario: m.getattr("ScenarioError")?.unbind(),
            kinematics: m.getattr("KinematicsError")?.unbind(),
            sweep: m.getattr("SweepError")?.unbind(),
        })
    })?;
    Ok(match kind {
        Kind::Step => classes.step.bind(py),
        Kind::Config => classes.config.bind(py),
        Kind::Scenario => classes.scenario.bind(py),
        Kind::Kinematics => classes.kinematics.bind(py),
        Kind::Sweep => classes.sweep.bind(py),
    })
}

/// The exception `kind(message, field)`, its message in Python terms
/// ([`python_terms`]).
fn error(py: Python<'_>, kind: Kind, message: &str, field: Option<&str>) -> PyErr {
    match class(py, kind).and_then(|c| c.call1((python_terms(message), field))) {
        Ok(instance) => PyErr::from_value(instance),
        Err(e) => e,
    }
}

/// `apm.ConfigError(message, key, value)`: `key` the dotted path of the
/// entry at fault, `value` the value given there (where one was).
fn config_error(
    py: Python<'_>,
    message: &str,
    key: Option<&str>,
    value: Option<Bound<'_, PyAny>>,
) -> PyErr {
    let made = class(py, Kind::Config).and_then(|c| {
        c.call1((
            python_terms(message),
            key,
            value.unwrap_or(py.None().into_bound(py)),
        ))
    });
    match made {
        Ok(instance) => PyErr::from_value(instance),
        Err(e) => e,
    }
}

fn step_error(py: Python<'_>, r: &Rejected) -> PyErr {
    error(py, Kind::Step, &r.message, r.field.as_deref())
}

// ---------------------------------------------------------------------------
// JSON and TOML values to and from Python objects

/// A JSON value as Python objects: objects become dicts (in the map's key
/// order, which is `apm step`'s), arrays lists, or with `numeric_arrays`
/// an array of numbers a float64 numpy array.
fn json_to_py<'py>(
    py: Python<'py>,
    v: &Value,
    numeric_arrays: bool,
) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            _ if n.is_f64() => PyFloat::new(py, n.as_f64().unwrap_or(f64::NAN)).into_any(),
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            (None, None) => PyFloat::new(py, n.as_f64().unwrap_or(f64::NAN)).into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(items) => {
            if numeric_arrays && !items.is_empty() && items.iter().all(Value::is_number) {
                let xs: Vec<f64> = items.iter().filter_map(Value::as_f64).collect();
                PyArray1::from_vec(py, xs).into_any()
            } else {
                let list = PyList::empty(py);
                for item in items {
                    list.append(json_to_py(py, item, numeric_arrays)?)?;
                }
                list.into_any()
            }
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, json_to_py(py, item, numeric_arrays)?)?;
            }
            dict.into_any()
        }
    })
}

/// Why a Python object has no JSON or TOML form: the dotted path of the
/// offending entry and the reason.
struct Unrepresentable {
    path: String,
    reason: String,
}

fn child(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// A step of the path to an entry that has no JSON form, innermost first
/// (built only on the way out of a failure: a good frame allocates no
/// path).
enum Segment {
    Key(String),
    Index(usize),
}

/// The failure of [`py_to_json_at`]: the reason and the path, innermost
/// segment first.
struct Failure {
    reason: String,
    segments: Vec<Segment>,
}

impl Failure {
    fn new(reason: String) -> Self {
        Self {
            reason,
            segments: Vec::new(),
        }
    }

    fn within(mut self, segment: Segment) -> Self {
        self.segments.push(segment);
        self
    }

    fn finish(self) -> Unrepresentable {
        let mut path = String::new();
        for segment in self.segments.iter().rev() {
            match segment {
                Segment::Key(k) => path = child(&path, k),
                Segment::Index(i) => path.push_str(&format!("[{i}]")),
            }
        }
        Unrepresentable {
            path,
            reason: self.reason,
        }
    }
}

fn py_to_json_at(obj: &Bound<'_, PyAny>) -> Result<Value, Failure> {
    if let Ok(f) = obj.cast_exact::<PyFloat>() {
        let x = f.value();
        return serde_json::Number::from_f64(x)
            .map(Value::Number)
            .ok_or_else(|| Failure::new(format!("{x} is not a JSON number")));
    }
    if let Ok(list) = obj.cast_exact::<PyList>() {
        let mut items = Vec::with_capacity(list.len());
        for (i, item) in list.iter().enumerate() {
            items.push(py_to_json_at(&item).map_err(|f| f.within(Segment::Index(i)))?);
        }
        return Ok(Value::Array(items));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, item) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| Failure::new(format!("a key that is not a str: {k}")))?;
            match py_to_json_at(&item) {
                Ok(value) => {
                    map.insert(key, value);
                }
                Err(f) => return Err(f.within(Segment::Key(key))),
            }
        }
        return Ok(Value::Object(map));
    }
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return py_to_json_at(&PyFloat::new(obj.py(), f.value()).into_any());
    }
    if obj.cast::<PyInt>().is_ok() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        if let Ok(u) = obj.extract::<u64>() {
            return Ok(Value::from(u));
        }
        return Err(Failure::new("integer out of the 64-bit range".into()));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        let text = s.to_cow().map_err(|e| Failure::new(e.to_string()))?;
        return Ok(Value::String(text.into_owned()));
    }
    if obj.cast::<PyList>().is_ok() || obj.cast::<PyTuple>().is_ok() {
        let mut items = Vec::new();
        let iter = obj.try_iter().map_err(|e| Failure::new(e.to_string()))?;
        for (i, item) in iter.enumerate() {
            let item = item.map_err(|e| Failure::new(e.to_string()))?;
            items.push(py_to_json_at(&item).map_err(|f| f.within(Segment::Index(i)))?);
        }
        return Ok(Value::Array(items));
    }
    // numpy arrays and scalars (np.float32, np.int64, ...): their plain
    // Python form.
    if obj.hasattr("tolist").unwrap_or(false) {
        let plain = obj
            .call_method0("tolist")
            .map_err(|e| Failure::new(e.to_string()))?;
        if !plain.is(obj) {
            return py_to_json_at(&plain);
        }
    }
    let type_name = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    Err(Failure::new(format!("a {type_name} has no JSON form")))
}

/// Appends a scalar as serde_json writes it (shortest round-trip floats,
/// escaped strings).
fn write_scalar<T: serde::Serialize + ?Sized>(x: &T, out: &mut Vec<u8>) -> Result<(), Failure> {
    serde_json::to_writer(out, x).map_err(|e| Failure::new(e.to_string()))
}

/// Writes a Python object as JSON text, the same text as serde_json writes
/// [`py_to_json`]'s value but in the dict's own key order, without
/// building the value first (`Controller.step`'s hot path: floats, lists
/// and dicts with str keys; anything else goes through [`py_to_json`]).
fn write_json(obj: &Bound<'_, PyAny>, out: &mut Vec<u8>) -> Result<(), Failure> {
    if let Ok(f) = obj.cast_exact::<PyFloat>() {
        let x = f.value();
        if !x.is_finite() {
            return Err(Failure::new(format!("{x} is not a JSON number")));
        }
        return write_scalar(&x, out);
    }
    if let Ok(list) = obj.cast_exact::<PyList>() {
        out.push(b'[');
        for (i, item) in list.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            write_json(&item, out).map_err(|f| f.within(Segment::Index(i)))?;
        }
        out.push(b']');
        return Ok(());
    }
    if let Ok(d) = obj.cast_exact::<PyDict>() {
        out.push(b'{');
        for (i, (k, item)) in d.iter().enumerate() {
            let Ok(key) = k.cast_exact::<PyString>() else {
                return Err(Failure::new(format!("a key that is not a str: {k}")));
            };
            let key = key.to_cow().map_err(|e| Failure::new(e.to_string()))?;
            if i > 0 {
                out.push(b',');
            }
            write_scalar(key.as_ref(), out)?;
            out.push(b':');
            write_json(&item, out).map_err(|f| f.within(Segment::Key(key.into_owned())))?;
        }
        out.push(b'}');
        return Ok(());
    }
    let value = py_to_json_at(obj)?;
    write_scalar(&value, out)
}

/// A TOML table as a Python dict, its keys in the table's order.
fn table_to_py<'py>(py: Python<'py>, t: &toml::Table) -> PyResult<Bound<'py, PyAny>> {
    let dict = PyDict::new(py);
    for (k, item) in t {
        dict.set_item(k, toml_to_py(py, item)?)?;
    }
    Ok(dict.into_any())
}

/// A TOML value as Python objects (a controller's configuration).
fn toml_to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => PyString::new(py, s).into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(x) => PyFloat::new(py, *x).into_any(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        toml::Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(toml_to_py(py, item)?)?;
            }
            list.into_any()
        }
        toml::Value::Table(t) => table_to_py(py, t)?,
    })
}

// ---------------------------------------------------------------------------
// Frames and replies, natively

/// A number of a frame as `apm step`'s parser reads it: a finite float
/// (or a subclass: `numpy.float64`), or an int (not a bool) in the 64-bit
/// range. `None` for anything else (the text path then says why).
#[inline]
fn frame_number(obj: &Bound<'_, PyAny>) -> Option<f64> {
    if let Ok(f) = obj.cast::<PyFloat>() {
        let x = f.value();
        return x.is_finite().then_some(x);
    }
    if obj.cast_exact::<PyInt>().is_ok() {
        // serde_json reads an integer as i64 / u64, then `as f64`.
        if let Ok(i) = obj.extract::<i64>() {
            return Some(i as f64);
        }
        return obj.extract::<u64>().ok().map(|u| u as f64);
    }
    None
}

/// `N` numbers of a frame: a list or tuple of `N` [`frame_number`]s, or a
/// 1-D float64 numpy array of `N` finite numbers.
#[inline]
fn frame_vector<const N: usize>(obj: &Bound<'_, PyAny>) -> Option<[f64; N]> {
    let mut out = [0.0; N];
    if let Ok(list) = obj.cast_exact::<PyList>() {
        if list.len() != N {
            return None;
        }
        // By index, borrowed (no reference counting per item): the
        // list's iterator asks its length at every item.
        for (i, o) in out.iter_mut().enumerate() {
            *o = frame_number(&*fast::list_item(list, i)?)?;
        }
        return Some(out);
    }
    if let Ok(t) = obj.cast_exact::<PyTuple>() {
        if t.len() != N {
            return None;
        }
        for (i, o) in out.iter_mut().enumerate() {
            *o = frame_number(&*fast::tuple_item(t, i)?)?;
        }
        return Some(out);
    }
    let out = match fast::plain_array::<N>(obj) {
        Some(out) => out,
        None => array_numbers::<N>(obj.cast::<PyArray1<f64>>().ok()?)?,
    };
    out.iter().all(|x| x.is_finite()).then_some(out)
}

/// The `N` numbers of a float64 array, copied out (contiguous or not);
/// `None` if it has another length.
#[inline]
fn array_numbers<const N: usize>(a: &Bound<'_, PyArray1<f64>>) -> Option<[f64; N]> {
    if a.len() != N {
        return None;
    }
    let mut out = [0.0; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = a.get_owned(i)?;
    }
    Some(out)
}

/// A frame dict read straight into the controller's inputs: the same
/// numbers `apm step` reads from the frame's line (the same defaults: an
/// absent `reference.v` / `a` is zero, an absent yaw 0, a `None` yaw holds
/// the present one), or `None` if the frame is not one `apm step` takes
/// as it is (then the line is parsed, for `apm step`'s own refusal).
fn native_frame(frame: &Bound<'_, PyAny>) -> Option<(FrameArrays, f64, Option<[f64; 3]>)> {
    let py = frame.py();
    let d = frame.cast_exact::<PyDict>().ok()?;
    let [dt, state, accel, reference, ee, torques] = fast::entries(
        d,
        [
            intern!(py, "dt"),
            intern!(py, "state"),
            intern!(py, "accel_body"),
            intern!(py, "reference"),
            intern!(py, "ee_desired"),
            intern!(py, "servo_torques_nm"),
        ],
    )?;
    let dt = frame_number(&*dt?)?;
    let state = state?;
    let state = state.cast_exact::<PyDict>().ok()?;
    let [p, v, q, omega] = fast::entries(
        &state,
        [
            intern!(py, "p"),
            intern!(py, "v"),
            intern!(py, "q"),
            intern!(py, "omega"),
        ],
    )?;
    let reference = reference?;
    let reference = reference.cast_exact::<PyDict>().ok()?;
    let [ref_p, ref_v, ref_a, yaw] = fast::entries(
        &reference,
        [
            intern!(py, "p"),
            intern!(py, "v"),
            intern!(py, "a"),
            intern!(py, "yaw"),
        ],
    )?;
    let ref_yaw = match yaw {
        None => 0.0,
        Some(y) if y.is_none() => f64::NAN,
        Some(y) => frame_number(&y)?,
    };
    let ee_desired = match ee {
        None => None,
        Some(e) if e.is_none() => None,
        Some(e) => {
            let e = e.cast_exact::<PyDict>().ok()?;
            let [z_e, theta_e, psi_e] = fast::entries(
                &e,
                [
                    intern!(py, "z_e"),
                    intern!(py, "theta_e"),
                    intern!(py, "psi_e"),
                ],
            )?;
            Some([
                frame_number(&*z_e?)?,
                frame_number(&*theta_e?)?,
                frame_number(&*psi_e?)?,
            ])
        }
    };
    let torques = match torques {
        None => None,
        Some(t) if t.is_none() => None,
        Some(t) => Some(frame_vector::<3>(&t)?),
    };
    let zero = |v: Option<Borrowed<'_, '_, PyAny>>| match v {
        None => Some([0.0; 3]),
        Some(v) => frame_vector::<3>(&v),
    };
    Some((
        FrameArrays {
            p: frame_vector(&*p?)?,
            v: frame_vector(&*v?)?,
            q: frame_vector(&*q?)?,
            omega: frame_vector(&*omega?)?,
            accel_body: frame_vector(&*accel?)?,
            ref_p: frame_vector(&*ref_p?)?,
            ref_v: zero(ref_v)?,
            ref_a: zero(ref_a)?,
            ref_yaw,
            ee_desired,
        },
        dt,
        torques,
    ))
}

/// Numbers as a list of floats, or with `arrays` a float64 numpy array.
#[inline]
fn numbers<'py>(py: Python<'py>, xs: &[f64], arrays: bool) -> PyResult<Bound<'py, PyAny>> {
    if arrays {
        Ok(PyArray1::from_slice(py, xs).into_any())
    } else {
        Ok(PyList::new(py, xs)?.into_any())
    }
}

/// [`Status::as_str`] as a str made once (a status added later: made on
/// each call).
fn status_name(py: Python<'_>, status: Status) -> Bound<'_, PyString> {
    let made = match status {
        Status::Nominal => intern!(py, "nominal"),
        Status::Saturated => intern!(py, "saturated"),
        Status::ArmHeld => intern!(py, "arm-held"),
        Status::Constrained => intern!(py, "constrained"),
        Status::Fallback => intern!(py, "fallback"),
        other => return PyString::intern(py, other.as_str()),
    };
    made.clone()
}

/// The names of the bits of `bits` among `names` (made once, in
/// `cache`), as a list of str.
fn bit_names<'py>(
    py: Python<'py>,
    cache: &'static PyOnceLock<Vec<Py<PyString>>>,
    names: &[&str],
    bits: u32,
) -> PyResult<Bound<'py, PyAny>> {
    let list = PyList::empty(py);
    fill_bit_names(py, &list, cache, names, bits)?;
    Ok(list.into_any())
}

/// Appends to `list` the names of the bits of `bits` among `names`.
fn fill_bit_names(
    py: Python<'_>,
    list: &Bound<'_, PyList>,
    cache: &'static PyOnceLock<Vec<Py<PyString>>>,
    names: &[&str],
    bits: u32,
) -> PyResult<()> {
    let made = cache.get_or_init(py, || {
        names
            .iter()
            .map(|n| PyString::intern(py, n).unbind())
            .collect()
    });
    for (i, n) in made.iter().enumerate() {
        if bits & (1 << i) != 0 {
            list.append(n.bind(py))?;
        }
    }
    Ok(())
}

/// The keys of a reply, sorted: the order `apm step` prints them in
/// ([`protocol::command_json`]'s object).
const REPLY_KEYS: [&str; 13] = [
    "active",
    "arm_pose",
    "attitude_rpy",
    "faults",
    "force_estimate",
    "reference_p",
    "reference_yaw",
    "servo_angles_rad",
    "status",
    "thrust_n",
    "thrust_vector",
    "torque_caps_nm",
    "torque_estimate",
];

/// The reply dict of one command: [`protocol::command_json`]'s object,
/// key for key and in its order (sorted, as `apm step` prints it), built
/// without the JSON value; with `arrays`, every vector a numpy array.
/// With `pool`, the vectors are the last replies' lists or arrays written
/// again where the caller has dropped them ([`fast::ReplyPool`]).
fn command_dict<'py>(
    py: Python<'py>,
    cmd: &Command<f64>,
    arrays: bool,
    pool: Option<&mut fast::ReplyPool>,
) -> PyResult<Bound<'py, PyAny>> {
    fn v3(x: impl Into<[f64; 3]>) -> [f64; 3] {
        x.into()
    }
    static KEYS: PyOnceLock<Vec<Py<PyString>>> = PyOnceLock::new();
    let keys = KEYS.get_or_init(py, || {
        REPLY_KEYS
            .iter()
            .map(|k| PyString::intern(py, k).unbind())
            .collect()
    });
    // A copy of a dict with the keys already in place: no resizing as the
    // items are set.
    static TEMPLATE: PyOnceLock<Py<PyDict>> = PyOnceLock::new();
    let template = TEMPLATE.get_or_try_init(py, || -> PyResult<Py<PyDict>> {
        let t = PyDict::new(py);
        for key in keys {
            t.set_item(key.bind(py), py.None())?;
        }
        Ok(t.unbind())
    })?;
    let mut slot = pool.map(|p| if arrays { &mut p.arrays } else { &mut p.lists });
    // The last reply, if the pool's is its only reference and it still has
    // its keys alone (a dict of 13 keys among which a reply's are found is
    // exactly them).
    let reused = slot
        .as_deref()
        .and_then(Option::as_ref)
        .map(|d| d.bind(py).clone())
        // Two references: the pool's and this clone.
        .filter(|d| fast::refcount(d.as_any()) == 2 && d.len() == REPLY_KEYS.len());
    let reusing = reused.is_some();
    let d = match reused {
        Some(d) => d,
        None => template.bind(py).copy()?,
    };
    let key = |i: usize| keys[i].bind(py);
    // The value at key `i` of a reused reply that no one else holds.
    let spare = |i: usize| {
        reusing
            .then(|| fast::entry(&d, key(i)))
            .flatten()
            .filter(|v| fast::alone(v))
    };
    let vector = |i: usize, xs: &[f64]| -> PyResult<()> {
        if let Some(v) = spare(i) {
            let refilled = if arrays {
                fast::refill_array(&v, xs)
            } else {
                fast::refill_list(&v, xs)?
            };
            if refilled {
                return Ok(());
            }
        }
        d.set_item(key(i), numbers(py, xs, arrays)?)
    };
    static ACTIVE: PyOnceLock<Vec<Py<PyString>>> = PyOnceLock::new();
    static FAULTS: PyOnceLock<Vec<Py<PyString>>> = PyOnceLock::new();
    let names = |i: usize,
                 cache: &'static PyOnceLock<Vec<Py<PyString>>>,
                 all: &[&str],
                 bits: u32|
     -> PyResult<()> {
        if let Some(v) = spare(i) {
            if let Ok(list) = v.cast_exact::<PyList>() {
                // (Most replies name no bit: nothing to clear.)
                if !list.is_empty() {
                    list.del_slice(0, list.len())?;
                }
                return fill_bit_names(py, &list, cache, all, bits);
            }
        }
        d.set_item(key(i), bit_names(py, cache, all, bits)?)
    };
    names(0, &ACTIVE, &ActiveSet::NAMES, cmd.active.0.into())?;
    let arm = [cmd.arm_pose.z_e, cmd.arm_pose.theta_e, cmd.arm_pose.psi_e];
    vector(1, &arm)?;
    vector(2, &cmd.attitude_rpy)?;
    names(3, &FAULTS, &Faults::NAMES, cmd.faults.0.into())?;
    vector(4, &v3(cmd.force_estimate_world))?;
    vector(5, &v3(cmd.reference_position_world))?;
    d.set_item(key(6), cmd.reference_yaw)?;
    vector(7, &cmd.servo_angles_rad)?;
    d.set_item(key(8), status_name(py, cmd.status))?;
    d.set_item(key(9), cmd.thrust_n)?;
    vector(10, &v3(cmd.thrust_vector_world))?;
    vector(11, &cmd.torque_caps_nm)?;
    vector(12, &v3(cmd.torque_estimate_world))?;
    if reusing && d.len() != REPLY_KEYS.len() {
        // Keys of the caller's own among a reused reply's: a fresh one.
        if let Some(slot) = slot.as_deref_mut() {
            *slot = None;
        }
        return command_dict(py, cmd, arrays, None);
    }
    if let Some(slot) = slot {
        *slot = Some(d.clone().unbind());
    }
    Ok(d.into_any())
}

// ---------------------------------------------------------------------------
// Configurations

/// A `config=` argument as the registry takes it: TOML text as it is
/// (the command line's `--config` path, with its lines), or a dict (as
/// `Controller.config()` returns it, or an `apm.Config`'s values) as a
/// table, converted from the Python objects with no text in between.
#[derive(Clone)]
enum GivenConfig {
    Text(String),
    Table(toml::Table),
}

impl GivenConfig {
    /// Sets `options`' configuration to this one.
    fn apply(&self, config_toml: &mut Option<String>, config_table: &mut Option<toml::Table>) {
        match self {
            GivenConfig::Text(t) => *config_toml = Some(t.clone()),
            GivenConfig::Table(t) => *config_table = Some(t.clone()),
        }
    }

    /// The configuration as a table, where it is one (TOML text that
    /// parses).
    fn table(&self) -> Option<std::borrow::Cow<'_, toml::Table>> {
        match self {
            GivenConfig::Table(t) => Some(std::borrow::Cow::Borrowed(t)),
            GivenConfig::Text(text) => toml::from_str(text).ok().map(std::borrow::Cow::Owned),
        }
    }
}

fn config_arg(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<GivenConfig> {
    if let Ok(s) = config.cast::<PyString>() {
        return Ok(GivenConfig::Text(s.to_cow()?.into_owned()));
    }
    // An `apm.Config`: its values.
    let owned;
    let config = if config.cast::<PyDict>().is_err() && config.hasattr(intern!(py, "values"))? {
        owned = config.getattr(intern!(py, "values"))?;
        &owned
    } else {
        config
    };
    if config.cast::<PyDict>().is_err() {
        return Err(PyTypeError::new_err(
            "config must be a dict, an apm.Config or TOML text (str)",
        ));
    }
    match config_table(py, config)? {
        toml::Value::Table(t) => Ok(GivenConfig::Table(t)),
        _ => Err(PyTypeError::new_err("config must be a dict")),
    }
}

/// A dict as a TOML table ([`py_to_toml`]); an entry that has no TOML form
/// is an `apm.ConfigError` naming it and its value.
fn config_table(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    py_to_toml(config).map_err(|f| {
        let u = f.finish();
        config_error(
            py,
            &format!("{}: {}", subscripts(u.path.split('.')), u.reason),
            Some(&u.path),
            given_at(config, &u.path),
        )
    })
}

/// The entry of a (nested) dict at the dotted `path` (`a.b[1]`).
fn given_at<'py>(obj: &Bound<'py, PyAny>, path: &str) -> Option<Bound<'py, PyAny>> {
    let mut v = obj.clone();
    for segment in path.split('.') {
        let (name, index) = match segment.find('[') {
            Some(i) => segment.split_at(i),
            None => (segment, ""),
        };
        if !name.is_empty() {
            v = v.get_item(name).ok()?;
        }
        for i in index.split(['[', ']']).filter(|s| !s.is_empty()) {
            v = v.get_item(i.parse::<usize>().ok()?).ok()?;
        }
    }
    Some(v)
}

/// A configuration dict as a TOML value, straight from the Python objects:
/// dicts with str keys, lists, tuples, numpy arrays and scalars, finite
/// floats, ints, bools and str; `None` and non-finite numbers are refused
/// with the path of the entry.
fn py_to_toml(obj: &Bound<'_, PyAny>) -> Result<toml::Value, Failure> {
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        let x = f.value();
        if !x.is_finite() {
            return Err(Failure::new(format!("{x} is not a finite number")));
        }
        return Ok(toml::Value::Float(x));
    }
    if obj.cast::<PyInt>().is_ok() {
        return obj
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|_| Failure::new("integer out of the 64-bit range".into()));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        let text = s.to_cow().map_err(|e| Failure::new(e.to_string()))?;
        return Ok(toml::Value::String(text.into_owned()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, item) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| Failure::new(format!("a key that is not a str: {k}")))?;
            match py_to_toml(&item) {
                Ok(value) => {
                    table.insert(key, value);
                }
                Err(f) => return Err(f.within(Segment::Key(key))),
            }
        }
        return Ok(toml::Value::Table(table));
    }
    if obj.is_none() {
        return Err(Failure::new(
            "None is not a value (leave the key out for its default)".into(),
        ));
    }
    if obj.cast::<PyList>().is_ok() || obj.cast::<PyTuple>().is_ok() {
        let mut items = Vec::new();
        let iter = obj.try_iter().map_err(|e| Failure::new(e.to_string()))?;
        for (i, item) in iter.enumerate() {
            let item = item.map_err(|e| Failure::new(e.to_string()))?;
            items.push(py_to_toml(&item).map_err(|f| f.within(Segment::Index(i)))?);
        }
        return Ok(toml::Value::Array(items));
    }
    // numpy arrays and scalars: their plain Python form.
    if obj.hasattr("tolist").unwrap_or(false) {
        let plain = obj
            .call_method0("tolist")
            .map_err(|e| Failure::new(e.to_string()))?;
        if !plain.is(obj) {
            return py_to_toml(&plain);
        }
    }
    Err(Failure::new(format!(
        "a {} is not a value a configuration takes",
        type_name(obj)
    )))
}

/// `vehicle=`: a preset's name or a file (str), or a description (dict),
/// checked whole; a bad one is a `ConfigError` naming the field.
fn vehicle_option(py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<VehicleDescription<f64>> {
    let refuse = |e: apm_sim::vehicle::VehicleArgError| {
        config_error(
            py,
            &e.to_string().replace("--vehicle", "vehicle="),
            Some("vehicle"),
            Some(v.clone()),
        )
    };
    if let Ok(s) = v.cast::<PyString>() {
        return apm_sim::vehicle::resolve(&s.to_cow()?).map_err(refuse);
    }
    if v.cast::<PyDict>().is_err() {
        return Err(PyTypeError::new_err(
            "vehicle must be a preset name or a path (str), or a description (dict)",
        ));
    }
    match config_table(py, v)? {
        toml::Value::Table(t) => apm_sim::vehicle::from_table(t, "vehicle=").map_err(refuse),
        _ => Err(PyTypeError::new_err("vehicle must be a description (dict)")),
    }
}

/// The configuration key a [`BuildError`] is about, as a dotted path
/// (`translational_admittance.params.stiffness`), where it can be told:
/// for a TOML error, the key the error names
/// ([`apm_sim::config_text::ConfigError::field`]); for a refused
/// configuration, the first key of the given `table` that its message
/// names.
fn config_field(e: &BuildError, table: Option<&toml::Table>) -> Option<String> {
    match e {
        BuildError::Config(e) => e.field(),
        BuildError::Invalid(message) => {
            let table = table?;
            // A dotted key the message names (`thrust.min_thrust_n = 1 N
            // is not below ...`) that the configuration sets.
            let mut dotted = Vec::new();
            flatten("", table, &mut dotted);
            let named = message
                .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
                .map(|w| w.trim_matches('.'))
                .find(|w| w.contains('.') && dotted.iter().any(|k| k == w));
            if let Some(key) = named {
                return Some(key.to_string());
            }
            // Else a key's own name: a top-level key, or a key of a value
            // anywhere below.
            let mut keys = Vec::new();
            key_names(table, true, &mut keys);
            message
                .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .find(|w| !w.is_empty() && keys.contains(w))
                .map(str::to_string)
        }
        BuildError::Unsupported { option, .. } => Some((*option).to_string()),
    }
}

/// The names of the top-level keys of `table` (with `top`) and of every
/// key below that holds a value rather than a table (in arrays of tables
/// too).
fn key_names<'a>(table: &'a toml::Table, top: bool, out: &mut Vec<&'a str>) {
    for (k, v) in table {
        if top || !v.is_table() {
            out.push(k);
        }
        match v {
            toml::Value::Table(t) => key_names(t, false, out),
            toml::Value::Array(items) => {
                for item in items {
                    if let toml::Value::Table(t) = item {
                        key_names(t, false, out);
                    }
                }
            }
            _ => {}
        }
    }
}

/// The dotted paths of every key of `table` (tables and their keys).
fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<String>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if let toml::Value::Table(t) = v {
            flatten(&path, t, out);
        }
        out.push(path);
    }
}

/// A dotted key (`translational_admittance.params.stiffness`,
/// `servos[1].id`) as Python subscripts of `config`:
/// `config["translational_admittance"]["params"]["stiffness"]`,
/// `config["servos"][1]["id"]`.
fn subscripts<'a>(segments: impl IntoIterator<Item = &'a str>) -> String {
    let mut out = String::from("config");
    for segment in segments {
        let (name, index) = match segment.find('[') {
            Some(i) => segment.split_at(i),
            None => (segment, ""),
        };
        if !name.is_empty() {
            out.push_str(&format!("[{name:?}]"));
        }
        out.push_str(index);
    }
    out
}

/// `"a"`, `"a" or "b"`, `"a", "b" or "c"`.
fn quoted(names: &[String]) -> String {
    let mut out = String::new();
    for (i, n) in names.iter().enumerate() {
        if i > 0 {
            out.push_str(if i + 1 == names.len() { " or " } else { ", " });
        }
        out.push_str(&format!("{n:?}"));
    }
    out
}

/// A refused configuration text, said in Python terms: the entry as
/// `config[...]` subscripts, the nearest known key for a misspelt one
/// ([`apm_sim::config_text::nearest`], as the command line finds it).
fn config_message(e: &apm_sim::config_text::ConfigError) -> String {
    use apm_sim::config_text::Problem;
    let table = subscripts(e.table.iter().map(String::as_str));
    let key = e.key.as_deref().unwrap_or("?");
    let hint = |suggestions: &[String], expected: &[String]| {
        if !suggestions.is_empty() {
            format!("; did you mean {}?", quoted(suggestions))
        } else if !expected.is_empty() {
            format!("; expected {}", quoted(expected))
        } else {
            String::new()
        }
    };
    match &e.problem {
        Problem::UnknownField {
            suggestions,
            expected,
        } => format!("{table} has no key {key:?}{}", hint(suggestions, expected)),
        Problem::UnknownVariant {
            name,
            suggestions,
            expected,
        } => format!(
            "{table}[{key:?}] = {name:?} is not a known value{}",
            hint(suggestions, expected)
        ),
        Problem::MissingField => format!("{table} is missing key {key:?}"),
        Problem::Other(message) => {
            let at = match &e.key {
                Some(k) => format!(
                    "{}{}",
                    subscripts(e.table.iter().map(String::as_str).chain([k.as_str()])),
                    e.index
                ),
                None if e.table.is_empty() => "config".to_string(),
                None => table,
            };
            match e.line {
                Some(line) if e.key.is_none() => format!("{at}: {message} (line {line})"),
                _ => format!("{at}: {message}"),
            }
        }
    }
}

fn build_error(py: Python<'_>, e: &BuildError, given: Option<&GivenConfig>) -> PyErr {
    let table = given.and_then(GivenConfig::table);
    let key = given.and_then(|_| config_field(e, table.as_deref()));
    let message = match (e, &key) {
        (BuildError::Config(c), _) => config_message(c),
        (BuildError::Invalid(m), Some(k)) => {
            format!("invalid {}: {m}", subscripts(k.split('.')))
        }
        (BuildError::Invalid(m), None) => format!("invalid config: {m}"),
        (BuildError::Unsupported { .. }, _) => e.to_string(),
    };
    // The value given at the key, as Python objects.
    let value = match (&key, &table) {
        (Some(k), Some(t)) => {
            apm_sim::config_text::value_at(t, k).and_then(|v| toml_to_py(py, v).ok())
        }
        _ => None,
    };
    config_error(py, &message, key.as_deref(), value)
}

/// The `ConfigError` of a controller name the registry does not know:
/// `field` is the argument that named it (`name`, `controller`), with the
/// nearest known name.
fn unknown_controller(py: Python<'_>, name: &str, field: &str) -> PyErr {
    let known: Vec<String> = registry::names().iter().map(|n| n.to_string()).collect();
    let near = apm_sim::config_text::nearest(name, &known);
    let hint = if near.is_empty() {
        String::new()
    } else {
        format!("; did you mean {}?", quoted(&near))
    };
    let message = format!(
        "unknown controller {field}={name:?}{hint} (known: {})",
        known.join(", ")
    );
    config_error(
        py,
        &message,
        Some(field),
        Some(PyString::new(py, name).into_any()),
    )
}

// ---------------------------------------------------------------------------
// Controller

/// A controller of the registry with its state: `apm step` in-process.
#[pyclass(frozen, module = "apm", name = "Controller")]
struct Controller {
    entry: &'static registry::Entry,
    config_toml: String,
    /// The same configuration as a table, serialised with no text in
    /// between ([`registry::Built::config`]).
    config: toml::Table,
    given_config: Option<GivenConfig>,
    /// The `vehicle=` it was derived for (`apm.scenario` flies it too).
    vehicle: Option<VehicleDescription<f64>>,
    inner: Mutex<BoxedController>,
    /// The vectors of the last replies, written again once the caller
    /// has dropped them ([`fast::ReplyPool`]).
    reply_pool: Mutex<fast::ReplyPool>,
}

/// `warnings` (a build's start warnings) as Python `UserWarning`s.
fn warn(py: Python<'_>, warnings: &[String]) -> PyResult<()> {
    let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
    for w in warnings {
        let message = std::ffi::CString::new(w.as_str())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        PyErr::warn(py, category.as_any(), &message, 1)?;
    }
    Ok(())
}

/// The numbers of one argument of `step_arrays`: a float64 numpy array of
/// length `N`, or any sequence of `N` floats.
fn fixed<const N: usize>(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; N]> {
    // A plain float64 array of `N`: read in place.
    if let Some(out) = fast::plain_array::<N>(obj) {
        return Ok(out);
    }
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        // Copied out at once (no borrow of the array to track); any
        // stride (a column of a matrix, a[::2]) through an owned copy.
        if let Some(out) = array_numbers(a) {
            return Ok(out);
        }
        return Err(error(
            py,
            Kind::Step,
            &format!("bad frame: {name} has {} numbers, not {N}", a.len()),
            Some(name),
        ));
    }
    obj.extract::<[f64; N]>().map_err(|e| {
        error(
            py,
            Kind::Step,
            &format!("bad frame: {name} must be {N} numbers ({e})"),
            Some(name),
        )
    })
}

impl Controller {
    fn lock(&self) -> PyResult<MutexGuard<'_, BoxedController>> {
        self.inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("controller lock poisoned"))
    }
}

#[pymethods]
impl Controller {
    /// Builds the registered controller `name` (see `apm.controllers()`), with
    /// `config` (a dict as `config()` returns it, or TOML text as `apm
    /// config` prints it) in place of its defaults. `vehicle` (a preset's
    /// name, a path to a TOML description, or a dict of one) is the
    /// vehicle the defaults are derived for (default: the paper's).
    #[new]
    #[pyo3(signature = (name, config = None, vehicle = None))]
    fn new(
        py: Python<'_>,
        name: &str,
        config: Option<&Bound<'_, PyAny>>,
        vehicle: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let entry = registry::find(name).ok_or_else(|| unknown_controller(py, name, "name"))?;
        let given_config = config.map(|c| config_arg(py, c)).transpose()?;
        let mut options = BuildOptions {
            vehicle: vehicle.map(|v| vehicle_option(py, v)).transpose()?,
            ..BuildOptions::default()
        };
        if let Some(c) = &given_config {
            c.apply(&mut options.config_toml, &mut options.config_table);
        }
        let built = entry
            .build(&options)
            .map_err(|e| build_error(py, &e, given_config.as_ref()))?;
        warn(py, &built.warnings)?;
        Ok(Self {
            entry,
            config_toml: built.config_toml,
            config: built.config,
            given_config,
            vehicle: options.vehicle,
            inner: Mutex::new(built.controller),
            reply_pool: Mutex::new(Default::default()),
        })
    }

    /// The registry name.
    #[getter]
    fn name(&self) -> &'static str {
        self.entry.name
    }

    /// One control step: `frame` is the dict of one `apm step` line, the
    /// result the dict of its reply line. A frame that `apm step` answers
    /// `rejected` raises `apm.StepError` with the same message and its
    /// field, and leaves the controller as it was.
    fn step<'py>(&self, py: Python<'py>, frame: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        // An `apm.Frame` (or anything with `to_dict`): its frame dict.
        let owned;
        let frame = if frame.cast::<PyDict>().is_err() && frame.hasattr(intern!(py, "to_dict"))? {
            owned = frame.call_method0(intern!(py, "to_dict"))?;
            &owned
        } else {
            frame
        };
        // A well-formed frame is read straight from the dict; anything
        // else (a missing or unknown key, a wrong type, a non-finite
        // number) takes the line `apm step` would read, through its own
        // parser, for its message and field.
        let (m, sp, dt) = match native_frame(frame) {
            Some((arrays, dt, torques)) => {
                let (m, sp) = protocol::frame_inputs(&arrays, torques);
                (m, sp, dt)
            }
            None => {
                let line = frame_line(py, frame)?;
                protocol::parse_frame(&line).map_err(|r| step_error(py, &r))?
            }
        };
        let cmd = {
            let mut c = self.lock()?;
            protocol::step_inputs(c.as_mut(), &m, &sp, dt)
        }
        .map_err(|r| step_error(py, &r))?;
        // The reply's lists from the pool, unless another call holds it.
        let mut pool = self.reply_pool.try_lock().ok();
        command_dict(py, &cmd, false, pool.as_deref_mut())
    }

    /// One control step from numbers: positions m, velocities m/s, `q` the
    /// attitude quaternion `[w, x, y, z]` body→world, `omega` body rates
    /// rad/s, `accel` the accelerometer's specific force in the body frame
    /// m/s², the reference `ref_p`, `ref_v`, `ref_a`, `yaw` (rad) in the
    /// world frame, `ee` the desired arm pose `[z_e, theta_e, psi_e]`,
    /// `dt` s. Returns `step`'s dict with every vector a float64 numpy
    /// array.
    #[pyo3(signature = (p, v, q, omega, accel, ref_p, ref_v, ref_a, yaw, ee = None, dt = 0.01, servo_torques_nm = None))]
    fn step_arrays<'py>(
        &self,
        py: Python<'py>,
        p: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        q: &Bound<'py, PyAny>,
        omega: &Bound<'py, PyAny>,
        accel: &Bound<'py, PyAny>,
        ref_p: &Bound<'py, PyAny>,
        ref_v: &Bound<'py, PyAny>,
        ref_a: &Bound<'py, PyAny>,
        yaw: f64,
        ee: Option<&Bound<'py, PyAny>>,
        dt: f64,
        servo_torques_nm: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let frame = FrameArrays {
            p: fixed(py, "state.p", p)?,
            v: fixed(py, "state.v", v)?,
            q: fixed(py, "state.q", q)?,
            omega: fixed(py, "state.omega", omega)?,
            accel_body: fixed(py, "accel_body", accel)?,
            ref_p: fixed(py, "reference.p", ref_p)?,
            ref_v: fixed(py, "reference.v", ref_v)?,
            ref_a: fixed(py, "reference.a", ref_a)?,
            ref_yaw: yaw,
            ee_desired: ee.map(|e| fixed(py, "ee_desired", e)).transpose()?,
        };
        let torques = servo_torques_nm
            .map(|t| fixed(py, "servo_torques_nm", t))
            .transpose()?;
        let (m, sp) = protocol::frame_inputs(&frame, torques);
        let cmd = {
            let mut c = self.lock()?;
            protocol::step_inputs(c.as_mut(), &m, &sp, dt)
        }
        .map_err(|r| step_error(py, &r))?;
        // The reply's arrays from the pool, unless another call holds it
        // (a step from a finaliser run while this one makes its reply).
        let mut pool = self.reply_pool.try_lock().ok();
        command_dict(py, &cmd, true, pool.as_deref_mut())
    }

    /// Back to the state of a freshly built controller.
    fn reset(&self) -> PyResult<()> {
        self.lock()?.reset();
        Ok(())
    }

    /// The full effective configuration as a dict (`Controller(name,
    /// config=c.config())` builds the same controller).
    /// Converted from the serialised table ([`registry::Built::config`]),
    /// with no text in between.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        table_to_py(py, &self.config)
    }

    /// The full effective configuration as TOML, as `apm config` prints it.
    fn config_toml(&self) -> &str {
        &self.config_toml
    }

    fn __repr__(&self) -> String {
        format!("apm.Controller('{}')", self.entry.name)
    }
}

// ---------------------------------------------------------------------------
// Module functions

/// The `apm step` line of a frame dict (compact JSON, no newline): what
/// `Controller.step` parses, and what the positions in its `bad frame`
/// messages count in. Feeding these lines to `apm step` gives the replies
/// `Controller.step` returns or raises.
#[pyfunction]
fn frame_line(py: Python<'_>, frame: &Bound<'_, PyAny>) -> PyResult<String> {
    let mut line = Vec::with_capacity(512);
    write_json(frame, &mut line).map_err(|f| {
        let u = f.finish();
        let field = (!u.path.is_empty()).then_some(u.path.as_str());
        let at = if u.path.is_empty() {
            String::new()
        } else {
            format!("{}: ", u.path)
        };
        error(
            py,
            Kind::Step,
            &format!("bad frame: {at}{}", u.reason),
            field,
        )
    })?;
    // serde_json writes UTF-8 only.
    String::from_utf8(line).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// One section of `apm list` (`presets`, `scenarios`, `controllers`,
/// `faults`) as a dict: {name: one-line description}, in the registry's
/// order.
fn section<'py>(py: Python<'py>, title: &str) -> PyResult<Bound<'py, PyDict>> {
    let items = PyDict::new(py);
    for s in experiment::list_sections()
        .iter()
        .filter(|s| s.title == title)
    {
        for (name, description) in &s.items {
            items.set_item(name, description)?;
        }
    }
    Ok(items)
}

/// `apm list`'s controllers: {registry name: description}.
#[pyfunction]
fn controllers(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    section(py, "controllers")
}

/// `apm list`'s scenarios: {name: description}.
#[pyfunction]
fn scenarios(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    section(py, "scenarios")
}

/// `apm list`'s faults: {name: description}.
#[pyfunction]
fn faults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    section(py, "faults")
}

/// `apm list`'s link presets of the arm: {name: description}.
#[pyfunction]
fn presets(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    section(py, "presets")
}

fn kinematics_error(py: Python<'_>, e: &KinematicsQueryError) -> PyErr {
    let field = match e {
        KinematicsQueryError::UnknownPreset { .. } => Some("preset".to_string()),
        // The flag `z-e` is the argument `z_e`.
        KinematicsQueryError::NonFinite { name, .. } => Some(name.replace('-', "_")),
        _ => None,
    };
    error(py, Kind::Kinematics, &e.to_string(), field.as_deref())
}

/// `apm ik --json` as a dict: servo angles (rad) and parasitic x_e (m) for
/// the arm pose z_e (m), theta_e, psi_e (rad).
#[pyfunction]
#[pyo3(signature = (z_e, theta_e, psi_e, preset = "default"))]
fn ik<'py>(
    py: Python<'py>,
    z_e: f64,
    theta_e: f64,
    psi_e: f64,
    preset: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let report = kinematics::parse_preset(preset)
        .and_then(|p| kinematics::ik(ArmPose::new(z_e, theta_e, psi_e), p))
        .map_err(|e| kinematics_error(py, &e))?;
    json_to_py(py, &report.to_json(), false)
}

/// `apm fk --json` as a dict: the arm pose for servo angles theta1..3 (rad).
#[pyfunction]
#[pyo3(signature = (theta1, theta2, theta3, preset = "default"))]
fn fk<'py>(
    py: Python<'py>,
    theta1: f64,
    theta2: f64,
    theta3: f64,
    preset: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let report = kinematics::parse_preset(preset)
        .and_then(|p| kinematics::fk([theta1, theta2, theta3], p))
        .map_err(|e| kinematics_error(py, &e))?;
    json_to_py(py, &report.to_json(), false)
}

/// `apm.scenario`'s keyword options: `apm scenario`'s flags with `_` for
/// `-` (`--k-psi` is `k_psi`), and `config`.
const SCENARIO_OPTIONS: [&str; 9] = [
    "base", "arm", "k_psi", "realism", "fault", "fault_at", "move", "config", "vehicle",
];

/// The `ScenarioError` of a keyword option, naming it as the field.
fn option_error(py: Python<'_>, key: &str, message: &str) -> PyErr {
    error(py, Kind::Scenario, message, Some(key))
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn repr(v: &Bound<'_, PyAny>) -> String {
    v.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| type_name(v))
}

/// A named option's value (`base="stiff"`, `fault="accel-spike"`): a str
/// the option's own parser accepts.
fn named_option<T, E: std::fmt::Display>(
    py: Python<'_>,
    key: &str,
    v: &Bound<'_, PyAny>,
    parse: impl Fn(&str) -> Result<T, E>,
) -> PyResult<T> {
    let Ok(s) = v.cast::<PyString>() else {
        return Err(option_error(
            py,
            key,
            &format!(
                "invalid value {} for '{key}': a name (str), not a {}",
                repr(v),
                type_name(v)
            ),
        ));
    };
    let text = s.to_cow()?;
    parse(&text).map_err(|reason| {
        option_error(
            py,
            key,
            &format!("invalid value '{text}' for '{key}': {reason}"),
        )
    })
}

/// A numeric option's value (`k_psi=2.5`, `fault_at=12`): a float or an
/// int (not a bool, not text).
fn number_option(py: Python<'_>, key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    let refuse = || {
        option_error(
            py,
            key,
            &format!(
                "invalid value {} for '{key}': a number (float or int), not a {}",
                repr(v),
                type_name(v)
            ),
        )
    };
    if v.cast::<PyBool>().is_ok() || v.cast::<PyString>().is_ok() {
        return Err(refuse());
    }
    v.extract::<f64>().map_err(|_| refuse())
}

/// The request of `apm.scenario(name, controller, seed, **options)`: each
/// keyword option sets its field of [`ScenarioRequest`] (`None` or `False`
/// leaves it at its default); an unknown keyword or a value of the wrong kind is a
/// `ScenarioError` naming the keyword. `config` (a dict or TOML text)
/// replaces `config`, the configuration of the controller passed; the
/// configuration used is returned beside the request (for its errors).
fn scenario_request(
    py: Python<'_>,
    name: &str,
    controller: &str,
    seed: u64,
    options: Option<&Bound<'_, PyDict>>,
    mut config: Option<GivenConfig>,
) -> PyResult<(ScenarioRequest, Option<GivenConfig>)> {
    let mut request = ScenarioRequest::new(name, controller);
    request.seed = seed;
    for (k, v) in options.into_iter().flat_map(|o| o.iter()) {
        let key: String = k.extract()?;
        let known = SCENARIO_OPTIONS.contains(&key.as_str());
        if !known {
            return Err(option_error(
                py,
                &key,
                &format!(
                    "unexpected argument '{key}' (known: {})",
                    SCENARIO_OPTIONS.join(", ")
                ),
            ));
        }
        // `None` (and, as before, `False`) leave the option at its default.
        if v.is_none() || v.cast::<PyBool>().is_ok_and(|b| !b.is_true()) {
            continue;
        }
        match key.as_str() {
            "base" => request.base = Some(named_option(py, &key, &v, Compliance::parse)?),
            "arm" => request.arm = Some(named_option(py, &key, &v, Compliance::parse)?),
            "k_psi" => request.k_psi = Some(number_option(py, &key, &v)?),
            "realism" => request.realism = named_option(py, &key, &v, experiment::parse_realism)?,
            "fault" => request.fault = Some(named_option(py, &key, &v, FaultName::parse)?),
            "fault_at" => request.fault_at = Some(number_option(py, &key, &v)?),
            "move" => request.motion = Some(named_option(py, &key, &v, Move::parse)?),
            "vehicle" => request.vehicle = Some(vehicle_option(py, &v)?),
            _ => config = Some(config_arg(py, &v)?),
        }
    }
    if let Some(c) = &config {
        c.apply(&mut request.config_toml, &mut request.config_table);
    }
    Ok((request, config))
}

/// The keyword option a refused request is about, where one is.
fn request_field(e: &ExperimentError) -> Option<&'static str> {
    match e {
        ExperimentError::UnknownScenario { .. } => Some("name"),
        ExperimentError::MoveNotForScenario { .. } => Some("move"),
        ExperimentError::UnknownController { .. } => Some("controller"),
        ExperimentError::KPsi(_) => Some("k_psi"),
        ExperimentError::FaultAtWithoutFault | ExperimentError::FaultAt(_) => Some("fault_at"),
        _ => None,
    }
}

/// `apm scenario NAME --controller C --seed S --json` in-process: the
/// `--json` object as a dict, plus `series`: {run label: {column: float64
/// numpy array}} with the columns of the scenario's CSV. `options` are
/// `apm scenario`'s other flags (`base="stiff"`, `arm=...`, `k_psi=2.0`,
/// `realism="ideal"`, `fault="accel-spike"`, `fault_at=12.0`,
/// `move="descend-3m"`), and `config` a dict or TOML text. `controller` is
/// a registry name or an `apm.Controller` (its name and configuration; the
/// scenario builds its own instance). The GIL is released while the
/// scenario runs.
#[pyfunction]
#[pyo3(signature = (name, controller, seed = 1, **options))]
fn scenario<'py>(
    py: Python<'py>,
    name: &str,
    controller: &Bound<'py, PyAny>,
    seed: u64,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (controller_name, config, vehicle) = match controller.cast::<Controller>() {
        Ok(c) => (
            c.get().entry.name.to_string(),
            c.get().given_config.clone(),
            c.get().vehicle,
        ),
        Err(_) => (
            controller.extract::<String>().map_err(|_| {
                PyTypeError::new_err("controller must be a name or an apm.Controller")
            })?,
            None,
            None,
        ),
    };
    let (mut request, config) =
        scenario_request(py, name, &controller_name, seed, options, config)?;
    // A Controller's vehicle, unless `vehicle=` names another.
    if request.vehicle.is_none() {
        request.vehicle = vehicle;
    }
    // A controller name or configuration the registry refuses is a
    // ConfigError, as for `apm.Controller`; an option the controller lacks
    // is left to the scenario (a ScenarioError, as `apm scenario` says it).
    let entry = registry::find(&request.controller)
        .ok_or_else(|| unknown_controller(py, &request.controller, "controller"))?;
    match entry.build(&request.controller_options()) {
        Ok(built) => warn(py, &built.warnings)?,
        Err(BuildError::Unsupported { .. }) => {}
        Err(e) => return Err(build_error(py, &e, config.as_ref())),
    }
    let outcome = py
        .detach(|| request.run())
        .map_err(|e| error(py, Kind::Scenario, &e.to_string(), request_field(&e)))?;
    let result = json_to_py(py, &outcome.to_json(), false)?;
    let series = PyDict::new(py);
    for trace in &outcome.traces {
        let rows: Vec<Vec<f64>> = trace.records.iter().map(csv_row).collect();
        let columns = PyDict::new(py);
        for (j, column) in CSV_COLUMNS.iter().enumerate() {
            let xs: Vec<f64> = rows
                .iter()
                .map(|r| r.get(j).copied().unwrap_or(f64::NAN))
                .collect();
            columns.set_item(*column, PyArray1::from_vec(py, xs))?;
        }
        series.set_item(&trace.label, columns)?;
    }
    result.set_item("series", series)?;
    Ok(result)
}

// ---------------------------------------------------------------------------
// Sweeps (`apm.sweep`, python/apm/_sweep.py)

/// `apm.SweepError(message, field, key, value)`: `field` the argument of
/// `apm.sweep` at fault, `key` the grid key (where the error is about
/// one), `value` the level given there.
fn sweep_error(
    py: Python<'_>,
    message: &str,
    field: &str,
    key: Option<&str>,
    value: Option<Bound<'_, PyAny>>,
) -> PyErr {
    let made = class(py, Kind::Sweep).and_then(|c| {
        c.call1((
            python_terms(message),
            field,
            key,
            value.unwrap_or(py.None().into_bound(py)),
        ))
    });
    match made {
        Ok(instance) => PyErr::from_value(instance),
        Err(e) => e,
    }
}

/// A [`SweepError`] of `grid` in Python terms: the argument of `apm.sweep`
/// it is about, the grid key and the level given there.
fn plan_error(py: Python<'_>, e: &SweepError, grid: &Grid) -> PyErr {
    let field = match e {
        SweepError::UnknownScenario { .. } => "scenario",
        SweepError::UnknownController { .. }
        | SweepError::Empty("controllers")
        | SweepError::Repeated {
            what: "controller", ..
        } => "controllers",
        SweepError::Empty(_) | SweepError::Repeated { what: "seed", .. } => "seeds",
        SweepError::Realism(_) => "realism",
        _ => "grid",
    };
    let message = match e {
        SweepError::Level {
            key,
            level,
            controller,
            error: BuildError::Config(c),
        } => format!(
            "grid[{key:?}] = {level} for {controller}: {}",
            config_message(c)
        ),
        SweepError::Level {
            key,
            level,
            controller,
            error,
        } => format!("grid[{key:?}] = {level} for {controller}: {error}"),
        other => other.to_string(),
    };
    // The level at fault, as it was given.
    let level = match e {
        SweepError::Level { key, level, .. } => Some((key, level)),
        SweepError::MixedLevels { key, level, .. } => Some((key, level)),
        _ => None,
    };
    let value = level.and_then(|(key, text)| {
        let p = grid.params.iter().find(|p| &p.key == key)?;
        let v = p.levels.iter().find(|v| &v.to_string() == text)?;
        toml_to_py(py, v).ok()
    });
    sweep_error(py, &message, field, e.key(), value)
}

/// A grid level as a column holds it: int, float, bool or str.
fn level_to_py<'py>(py: Python<'py>, level: &Level) -> PyResult<Bound<'py, PyAny>> {
    Ok(match level {
        Level::Int(i) => i.into_pyobject(py)?.into_any(),
        Level::Float(x) => PyFloat::new(py, *x).into_any(),
        Level::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Level::Text(s) => PyString::new(py, s).into_any(),
    })
}

fn kind_name(kind: LevelKind) -> &'static str {
    match kind {
        LevelKind::Int => "int",
        LevelKind::Float => "float",
        LevelKind::Bool => "bool",
        LevelKind::Text => "str",
    }
}

/// The realism of a sweep by name (`lab`, `ideal`).
fn sweep_realism(py: Python<'_>, realism: &str) -> PyResult<Realism> {
    experiment::parse_realism(realism).map_err(|e| {
        sweep_error(
            py,
            &e.to_string(),
            "realism",
            None,
            Some(PyString::new(py, realism).into_any()),
        )
    })
}

/// One run as plain data: `(index, controller, set, levels, seed)`, `set`
/// the run's `(grid key, level)` pairs with each level a plain Python value
/// (int, float, bool, str, list), converted natively on either side
/// ([`Run::set`]): it pickles, and no text stands in between.
type RunTuple<'py> = (
    usize,
    String,
    Vec<(String, Bound<'py, PyAny>)>,
    Vec<usize>,
    u64,
);

/// The plan of `apm.sweep` ([`Grid::plan`]): every name and every level
/// checked against every controller, nothing run. `grid` is a list of
/// `(key, [level, ...])` pairs, in order (the first key varies slowest).
/// Returns `(scenario, columns, runs)`: the columns `(key, kind, levels)`
/// with `kind` one of `int`, `float`, `bool`, `str` and the levels as such
/// Python values, and the runs as [`RunTuple`]s, plain data that pickles
/// (for [`sweep_rows`] in another process). A refusal is an
/// `apm.SweepError`.
#[pyfunction]
#[pyo3(signature = (scenario, controllers, grid, seeds, realism = "lab"))]
fn sweep_plan<'py>(
    py: Python<'py>,
    scenario: &str,
    controllers: Vec<String>,
    grid: &Bound<'py, PyAny>,
    seeds: Vec<u64>,
    realism: &str,
) -> PyResult<Bound<'py, PyTuple>> {
    let realism = sweep_realism(py, realism)?;
    let mut params = Vec::new();
    for pair in grid.try_iter()? {
        let (key, levels): (String, Bound<'py, PyAny>) = pair?.extract()?;
        let mut values = Vec::new();
        for (i, level) in levels.try_iter()?.enumerate() {
            let level = level?;
            let value = py_to_toml(&level).map_err(|f| {
                let u = f.finish();
                let at = if u.path.is_empty() {
                    String::new()
                } else {
                    format!(" at {}", u.path)
                };
                sweep_error(
                    py,
                    &format!("grid[{key:?}] level {i}{at}: {}", u.reason),
                    "grid",
                    Some(&key),
                    Some(level.clone()),
                )
            })?;
            values.push(value);
        }
        params.push(Param {
            key,
            levels: values,
        });
    }
    let grid = Grid {
        scenario: scenario.to_string(),
        controllers,
        params,
        seeds,
        realism,
    };
    let plan = py
        .detach(|| grid.plan())
        .map_err(|e| plan_error(py, &e, &grid))?;
    let columns = PyList::empty(py);
    for (key, kind, levels) in &plan.columns {
        let values = PyList::empty(py);
        for level in levels {
            values.append(level_to_py(py, level)?)?;
        }
        columns.append((key, kind_name(*kind), values))?;
    }
    let runs = PyList::empty(py);
    for r in &plan.runs {
        let set = PyList::empty(py);
        for (key, value) in &r.set {
            set.append((key, toml_to_py(py, value)?))?;
        }
        runs.append((r.index, &r.controller, set, &r.levels, r.seed))?;
    }
    PyTuple::new(
        py,
        [
            PyString::new(py, plan.scenario).into_any(),
            columns.into_any(),
            runs.into_any(),
        ],
    )
}

/// A row as plain data: `(index, {metric: value}, crashed, rejected_steps,
/// nonfinite_commands, sim_s, error)`.
fn row_to_py<'py>(py: Python<'py>, row: &Row) -> PyResult<Bound<'py, PyTuple>> {
    let metrics = PyDict::new(py);
    for (name, value) in &row.metrics {
        metrics.set_item(*name, *value)?;
    }
    (
        row.index,
        metrics,
        row.crashed,
        row.rejected_steps,
        row.nonfinite_commands,
        row.sim_s,
        row.error.as_deref(),
    )
        .into_pyobject(py)
}

/// Runs of a [`sweep_plan`] ([`Run::execute`] each) on up to `threads`
/// threads, with the GIL released; the rows in the runs' order. A row
/// depends on its run alone, so it is bit-identical in any process.
#[pyfunction]
#[pyo3(signature = (scenario, realism, runs, threads = 1))]
fn sweep_rows<'py>(
    py: Python<'py>,
    scenario: &str,
    realism: &str,
    runs: Vec<RunTuple<'py>>,
    threads: usize,
) -> PyResult<Bound<'py, PyList>> {
    let realism = sweep_realism(py, realism)?;
    let runs: Vec<Run> = runs
        .into_iter()
        .map(|(index, controller, set, levels, seed)| {
            let set = set
                .into_iter()
                .map(|(key, level)| match py_to_toml(&level) {
                    Ok(value) => Ok((key, value)),
                    Err(f) => Err(PyTypeError::new_err(format!(
                        "run {index}: grid key {key:?}: {}",
                        f.finish().reason
                    ))),
                })
                .collect::<PyResult<Vec<_>>>()?;
            Ok(Run {
                index,
                scenario: scenario.to_string(),
                controller,
                set,
                levels,
                seed,
                realism,
            })
        })
        .collect::<PyResult<_>>()?;
    let rows = py.detach(|| apm_sim::pool::map(&runs, threads, Run::execute));
    let out = PyList::empty(py);
    for row in &rows {
        out.append(row_to_py(py, row)?)?;
    }
    Ok(out)
}

/// The extension module `apm._apm` (re-exported by `apm/__init__.py`).
#[pymodule]
fn _apm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Controller>()?;
    m.add_function(wrap_pyfunction!(controllers, m)?)?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add_function(wrap_pyfunction!(faults, m)?)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(frame_line, m)?)?;
    m.add_function(wrap_pyfunction!(ik, m)?)?;
    m.add_function(wrap_pyfunction!(fk, m)?)?;
    m.add_function(wrap_pyfunction!(scenario, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_plan, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_rows, m)?)?;
    Ok(())
}
