//! The hot paths of `Controller.step` and `step_arrays` on CPython's and
//! numpy's C API, where the safe wrappers cost more than the step: a
//! frame dict walked once with borrowed items (no lookup by hash, no
//! reference counting per number), a plain float64 array read in place,
//! and the reply arrays of `step_arrays` written again once the caller has
//! dropped them. Each `unsafe` block says why it is sound; everything
//! else (and every refusal) takes the safe paths of `lib.rs`.
#![allow(unsafe_code)] // CPython's and numpy's C API (module docs).

use numpy::npyffi::{self, npy_intp, PyArrayObject};
use pyo3::ffi;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};

/// Item `i` of `list`, borrowed (no reference counting), if in bounds.
#[inline]
pub(crate) fn list_item<'a, 'py>(
    list: &'a Bound<'py, PyList>,
    i: usize,
) -> Option<Borrowed<'a, 'py, PyAny>> {
    // SAFETY: the GIL is held; the item is borrowed from `list`, which
    // outlives 'a, and the callers run no Python code while they read it
    // (nothing can remove it from the list).
    unsafe {
        let item = ffi::PyList_GetItem(list.as_ptr(), i as ffi::Py_ssize_t);
        if item.is_null() {
            ffi::PyErr_Clear();
            return None;
        }
        Some(Borrowed::from_ptr(list.py(), item))
    }
}

/// Item `i` of `t`, borrowed, if in bounds.
#[inline]
pub(crate) fn tuple_item<'a, 'py>(
    t: &'a Bound<'py, PyTuple>,
    i: usize,
) -> Option<Borrowed<'a, 'py, PyAny>> {
    // SAFETY: as for `list_item` (a tuple cannot change at all).
    unsafe {
        let item = ffi::PyTuple_GetItem(t.as_ptr(), i as ffi::Py_ssize_t);
        if item.is_null() {
            ffi::PyErr_Clear();
            return None;
        }
        Some(Borrowed::from_ptr(t.py(), item))
    }
}

/// numpy's array type and its native float64 descriptor, looked up once
/// (as addresses: both live as long as numpy).
struct Numpy {
    array_type: usize,
    float64: usize,
}

static NUMPY: std::sync::OnceLock<Numpy> = std::sync::OnceLock::new();

fn numpy_types(py: Python<'_>) -> &'static Numpy {
    NUMPY.get_or_init(|| Numpy {
        // SAFETY: numpy's C API, imported by the numpy crate.
        array_type: unsafe { npyffi::get_type_object(py, npyffi::NpyTypes::PyArray_Type) } as usize,
        // The builtin descriptor: a singleton numpy keeps alive.
        float64: numpy::dtype::<f64>(py).as_ptr() as usize,
    })
}

/// The fields of `obj` if it is exactly a 1-D `numpy.ndarray` of `N`
/// native float64 numbers (numpy's own descriptor, as `np.array(x)` and
/// `np.zeros` make them).
#[inline]
fn plain_array_fields<const N: usize>(
    obj: &Bound<'_, PyAny>,
) -> Option<*const npyffi::PyArrayObject_fields> {
    let np = numpy_types(obj.py());
    let p = obj.as_ptr();
    // SAFETY: the GIL is held; an object of exactly numpy's array type is
    // a PyArrayObject.
    unsafe {
        if ffi::Py_TYPE(p) as usize != np.array_type {
            return None;
        }
        let a = &(*(p as *const PyArrayObject)).fields;
        (a.nd == 1 && *a.dimensions == N as npy_intp && a.descr as usize == np.float64)
            .then_some(a as *const _)
    }
}

/// The `N` numbers of a plain float64 array ([`plain_array_fields`]), any
/// stride, read in place: `None` for anything else (then numpy's own
/// checks and reads, `array_numbers` in `lib.rs`).
#[inline]
pub(crate) fn plain_array<const N: usize>(obj: &Bound<'_, PyAny>) -> Option<[f64; N]> {
    let a = plain_array_fields::<N>(obj)?;
    let mut out = [0.0; N];
    // SAFETY: `N` elements of the array's `stride`, from its data (the GIL
    // is held: the array cannot change while it is read).
    unsafe {
        let (data, stride) = ((*a).data as *const u8, *(*a).strides);
        for (i, o) in out.iter_mut().enumerate() {
            *o = (data.offset(i as isize * stride) as *const f64).read_unaligned();
        }
    }
    Some(out)
}

/// The entries `keys` of `d` (`None` for an absent one), borrowed, or
/// `None` if `d` has a key that is not among them. One pass over the
/// dict's items, each key matched by identity first (a literal key in
/// Python source is the same interned str), then by value; nothing is
/// looked up by hash or reference-counted.
#[inline]
pub(crate) fn entries<'a, 'py, const N: usize>(
    d: &'a Bound<'py, PyDict>,
    keys: [&Bound<'py, PyString>; N],
) -> Option<[Option<Borrowed<'a, 'py, PyAny>>; N]> {
    let mut out: [Option<Borrowed<'a, 'py, PyAny>>; N] = [None; N];
    let mut pos: ffi::Py_ssize_t = 0;
    let mut key: *mut ffi::PyObject = std::ptr::null_mut();
    let mut value: *mut ffi::PyObject = std::ptr::null_mut();
    // SAFETY: the GIL is held and no Python code runs while the dict is
    // walked or its borrowed values are read (the frame's numbers are
    // read without calling into Python), so `d` cannot change under them.
    while unsafe { ffi::PyDict_Next(d.as_ptr(), &mut pos, &mut key, &mut value) } != 0 {
        let i = match keys.iter().position(|k| k.as_ptr() == key) {
            Some(i) => i,
            None => keys.iter().position(|k| unsafe {
                ffi::PyUnicode_Check(key) != 0 && ffi::PyUnicode_Compare(key, k.as_ptr()) == 0
            })?,
        };
        out[i] = Some(unsafe { Borrowed::from_ptr(d.py(), value) });
    }
    Some(out)
}

/// The last reply dicts, kept for the next call (`command_dict` in
/// `lib.rs`): one of `step` (lists) and one of `step_arrays` (numpy
/// arrays). A reply dict that no one but the pool holds any longer (the
/// caller dropped it) is filled again in place, and with it each of its
/// lists and arrays that no one else holds ([`refill_list`],
/// [`refill_array`]); no one can see them change.
#[derive(Default)]
pub(crate) struct ReplyPool {
    pub(crate) lists: Option<Py<PyDict>>,
    pub(crate) arrays: Option<Py<PyDict>>,
}

/// The reference count of `obj`.
#[inline]
pub(crate) fn refcount(obj: &Bound<'_, PyAny>) -> ffi::Py_ssize_t {
    // SAFETY: reading the reference count of a live object, GIL held.
    unsafe { ffi::Py_REFCNT(obj.as_ptr()) }
}

/// Whether `obj`'s only reference is the one its container holds (a
/// value borrowed from a dict).
#[inline]
pub(crate) fn alone(obj: &Bound<'_, PyAny>) -> bool {
    refcount(obj) == 1
}

/// The value of `d` at `key`, borrowed (its reference count as the dict
/// holds it), if there is one.
#[inline]
pub(crate) fn entry<'a, 'py>(
    d: &'a Bound<'py, PyDict>,
    key: &Bound<'py, PyString>,
) -> Option<Borrowed<'a, 'py, PyAny>> {
    // SAFETY: the GIL is held; the value is borrowed from `d`, which
    // outlives 'a; the caller replaces it in `d` only after its last use.
    unsafe {
        let v = ffi::PyDict_GetItemWithError(d.as_ptr(), key.as_ptr());
        if v.is_null() {
            ffi::PyErr_Clear();
            return None;
        }
        Some(Borrowed::from_ptr(d.py(), v))
    }
}

/// Writes `xs` into the list `obj` if it is exactly a list of
/// `xs.len()` items (new floats in place of its items); the caller has
/// checked that no one else holds it.
#[inline]
pub(crate) fn refill_list(obj: &Bound<'_, PyAny>, xs: &[f64]) -> PyResult<bool> {
    let Ok(list) = obj.cast_exact::<PyList>() else {
        return Ok(false);
    };
    if list.len() != xs.len() {
        return Ok(false);
    }
    for (i, x) in xs.iter().enumerate() {
        list.set_item(i, *x)?;
    }
    Ok(true)
}

/// The numpy flags of a fresh 1-D array that owns its data.
const FRESH_FLAGS: std::os::raw::c_int = npyffi::NPY_ARRAY_C_CONTIGUOUS
    | npyffi::NPY_ARRAY_F_CONTIGUOUS
    | npyffi::NPY_ARRAY_OWNDATA
    | npyffi::NPY_ARRAY_ALIGNED
    | npyffi::NPY_ARRAY_WRITEABLE;

/// Writes `xs` into the numpy array `obj` if it is still as a reply makes
/// it (exactly an ndarray of `xs.len()` native float64, its own data,
/// contiguous and writeable, with no base and no weak reference); the
/// caller has checked that no one else holds it (so no view of it exists:
/// a view holds a reference to its base).
#[inline]
pub(crate) fn refill_array(obj: &Bound<'_, PyAny>, xs: &[f64]) -> bool {
    let p = obj.as_ptr();
    let np = numpy_types(obj.py());
    // SAFETY: the GIL is held; an object of exactly numpy's array type is
    // a PyArrayObject, and one no one else holds is written unseen.
    unsafe {
        if ffi::Py_TYPE(p) as usize != np.array_type {
            return false;
        }
        let f = &(*(p as *const PyArrayObject)).fields;
        let fit = f.nd == 1
            && *f.dimensions == xs.len() as npy_intp
            && *f.strides == std::mem::size_of::<f64>() as npy_intp
            && f.descr as usize == np.float64
            && f.base.is_null()
            && f.weakreflist.is_null()
            && f.flags & FRESH_FLAGS == FRESH_FLAGS;
        if fit {
            std::ptr::copy_nonoverlapping(xs.as_ptr(), f.data as *mut f64, xs.len());
        }
        fit
    }
}
