/* The state sample's float run in C: server.ipc._pack (built by setuptools at install).

   What: pack_floats writes the per-tick StateSample's run of float64 (server/ipc/state.py: FLOATS, the one table of
   which field takes how many slots, in order; the units are the fields' own, rad, N, s, ...) into the sample's
   buffer. Each field's value goes in as the snapshot holds it: a 1-D float64 array (read through the buffer
   protocol, its doubles memcpy'd), a tuple or list of numbers, a number, or None (the field absent: zeros); a value
   shorter than its slots (joints below MAX_JOINTS) is padded with zeros.

   Why: the control process packs one sample a tick (1 kHz). The pure-struct packing (StatePacker.pack_reference)
   hands struct.pack_into ~90 plain arguments, and building them (a tolist per array, star-unpacking) cost more than
   struct's conversion itself; here one call takes the ~30 values as they are.

   Byte for byte the reference's bytes (tests/test_state_pack_kernel.py): a double lands as struct's native 'd' writes
   it, the bits of PyFloat_AsDouble's result memcpy'd (an array's doubles as they lie, NaN payloads and -0.0 kept);
   no arithmetic on the values, so no rounding to agree on. An array of another dtype (int64, float32) is refused
   (TypeError), not converted: every producer's arrays are float64 (hardware.base.frozen_array, frozen3), and a
   refusal shows a wrong one at once. So are a non-contiguous or 2-D array, and a value that is not a number.
   Nothing is written out of bounds or half: the values are staged first, the run's end is checked against the
   buffer's size, and only then is the whole run copied; a refused call leaves the buffer as it was.
*/
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

/* Most slots (and fields) one call packs: its staging arrays live on the stack (8 KiB); the sample has 77. */
#define MAX_SLOTS 512

/* 1 for a buffer format that means a native float64 ("d", "@d", "=d": numpy's float64 exports "d"). */
static int is_float64(const char *format)
{
    if (format == NULL)
        return 0; /* the exporter gave unsigned bytes */
    if (format[0] == '@' || format[0] == '=')
        format++;
    return format[0] == 'd' && format[1] == '\0';
}

/* *out = float(value) as struct's 'd' converts it (PyFloat_AsDouble: a float, an int, a numpy scalar, a 0-d array);
   0, or -1 with the exception, named by the field: TypeError (not a number), ValueError (an int too large). */
static int to_double(PyObject *value, double *out, PyObject *name)
{
    double x = PyFloat_CheckExact(value) ? PyFloat_AS_DOUBLE(value) : PyFloat_AsDouble(value);
    if (x == -1.0 && PyErr_Occurred()) {
        if (PyErr_ExceptionMatches(PyExc_TypeError)) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "%U: a float, a tuple or list of floats, a float64 array or None, not %s",
                         name, Py_TYPE(value)->tp_name);
        } else if (PyErr_ExceptionMatches(PyExc_OverflowError)) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "%U: a number out of a double's range", name);
        }
        return -1;
    }
    *out = x;
    return 0;
}

/* dst[0..len) = the doubles of a 1-D C-contiguous float64 buffer of len <= n items; returns len, or -1 with
   TypeError (another dtype or shape, or not contiguous: then the exporter refuses the view) or ValueError (too
   long). A 0-d buffer (a numpy scalar, a 0-d array) is a number: returns -2, nothing written. */
static Py_ssize_t put_array(PyObject *value, double *dst, Py_ssize_t n, PyObject *name)
{
    Py_buffer view;
    if (PyObject_GetBuffer(value, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%U: a %s that is not a C-contiguous buffer", name, Py_TYPE(value)->tp_name);
        return -1;
    }
    Py_ssize_t len = -1;
    if (view.ndim == 0)
        len = -2;
    else if (view.ndim != 1 || view.itemsize != (Py_ssize_t)sizeof(double) || !is_float64(view.format))
        PyErr_Format(PyExc_TypeError, "%U: an array must be 1-D float64, not %d-D of format %s", name, view.ndim,
                     view.format ? view.format : "B");
    else if (view.shape[0] > n)
        PyErr_Format(PyExc_ValueError, "%U: %zd values for %zd slots", name, view.shape[0], n);
    else {
        len = view.shape[0];
        memcpy(dst, view.buf, (size_t)len * sizeof(double));
    }
    PyBuffer_Release(&view);
    return len;
}

/* dst[0..len) = float(item) for a tuple or list of len <= n numbers; returns len, or -1 with an exception. A list
   is copied to a tuple first: an item's __float__ could change the list under the loop. */
static Py_ssize_t put_sequence(PyObject *value, double *dst, Py_ssize_t n, PyObject *name)
{
    PyObject *items = PyList_Check(value) ? PyList_AsTuple(value) : Py_NewRef(value);
    if (items == NULL)
        return -1;
    Py_ssize_t len = PyTuple_GET_SIZE(items);
    int failed = len > n;
    if (failed)
        PyErr_Format(PyExc_ValueError, "%U: %zd values for %zd slots", name, len, n);
    for (Py_ssize_t i = 0; i < len && !failed; i++)
        failed = to_double(PyTuple_GET_ITEM(items, i), dst + i, name) != 0;
    Py_DECREF(items);
    return failed ? -1 : len;
}

/* Writes one field's value into the front of its n slots dst[0..n) (already zero: the rest stays so); 0 or -1. */
static int put_field(PyObject *value, double *dst, Py_ssize_t n, PyObject *name)
{
    if (PyFloat_CheckExact(value)) { /* the commonest */
        dst[0] = PyFloat_AS_DOUBLE(value);
        return 0;
    }
    if (value == Py_None)
        return 0;
    if (PyTuple_Check(value) || PyList_Check(value))
        return put_sequence(value, dst, n, name) < 0 ? -1 : 0;
    Py_ssize_t len = -2; /* a number, unless an array of at least one dimension */
    if (!PyFloat_Check(value) && PyObject_CheckBuffer(value))
        len = put_array(value, dst, n, name);
    if (len == -2)
        return to_double(value, dst, name); /* a numpy float64, an int, another numpy scalar, a 0-d array */
    return len < 0 ? -1 : 0;
}

/* counts[i] = the slot count of layout[i], a (name, count) pair (count at least 1); returns their sum, or -1 with
   an exception. */
static Py_ssize_t read_layout(PyObject *layout, Py_ssize_t *counts, Py_ssize_t nfields)
{
    Py_ssize_t total = 0;
    for (Py_ssize_t i = 0; i < nfields; i++) {
        PyObject *pair = PyTuple_GET_ITEM(layout, i);
        if (!PyTuple_Check(pair) || PyTuple_GET_SIZE(pair) != 2 || !PyUnicode_Check(PyTuple_GET_ITEM(pair, 0))) {
            PyErr_Format(PyExc_TypeError, "layout[%zd] must be a (name, slot count) pair", i);
            return -1;
        }
        Py_ssize_t n = PyLong_AsSsize_t(PyTuple_GET_ITEM(pair, 1));
        if (n == -1 && PyErr_Occurred())
            return -1;
        if (n < 1 || n > MAX_SLOTS - total) {
            PyErr_Format(PyExc_ValueError, "slot counts must be positive and sum to at most %d", MAX_SLOTS);
            return -1;
        }
        counts[i] = n;
        total += n;
    }
    return total;
}

/* pack_floats(out, offset, layout, values) -> None: see the method's doc below. */
static PyObject *pack_floats(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "pack_floats takes 4 arguments (out, offset, layout, values)");
        return NULL;
    }
    PyObject *layout = args[2], *values = args[3];
    Py_ssize_t offset = PyLong_AsSsize_t(args[1]);
    if (offset == -1 && PyErr_Occurred())
        return NULL;
    if (!PyTuple_Check(layout) || !PyTuple_Check(values)) {
        PyErr_SetString(PyExc_TypeError, "layout must be a tuple of (name, slot count) pairs, values a tuple");
        return NULL;
    }
    Py_ssize_t nfields = PyTuple_GET_SIZE(layout);
    if (PyTuple_GET_SIZE(values) != nfields || nfields > MAX_SLOTS) {
        PyErr_Format(PyExc_ValueError, "%zd values for %zd fields", PyTuple_GET_SIZE(values), nfields);
        return NULL;
    }
    Py_ssize_t counts[MAX_SLOTS];
    Py_ssize_t total = read_layout(layout, counts, nfields);
    if (total < 0)
        return NULL;
    /* Staged, then copied whole: a refused value leaves the buffer as it was, not half packed. */
    double stage[MAX_SLOTS];
    memset(stage, 0, (size_t)total * sizeof(double));
    for (Py_ssize_t i = 0, at = 0; i < nfields; at += counts[i], i++) {
        PyObject *name = PyTuple_GET_ITEM(PyTuple_GET_ITEM(layout, i), 0); /* for the error messages */
        if (put_field(PyTuple_GET_ITEM(values, i), stage + at, counts[i], name))
            return NULL;
    }
    Py_buffer out;
    if (PyObject_GetBuffer(args[0], &out, PyBUF_WRITABLE) < 0)
        return NULL;
    int fits = offset >= 0 && offset <= out.len && total <= (out.len - offset) / (Py_ssize_t)sizeof(double);
    if (fits)
        memcpy((char *)out.buf + offset, stage, (size_t)total * sizeof(double));
    else
        PyErr_Format(PyExc_ValueError, "%zd doubles at byte %zd do not fit in a buffer of %zd bytes", total, offset,
                     out.len);
    PyBuffer_Release(&out);
    if (!fits)
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"pack_floats", (PyCFunction)(void (*)(void))pack_floats, METH_FASTCALL,
     "pack_floats(out, offset, layout, values) -> None\n\n"
     "Write the fields' values as native doubles into the writable buffer out from byte offset, field after field:\n"
     "layout is a tuple of (name, slot count) pairs (server.ipc.state.FLOATS), values a tuple of one per field.\n"
     "A value is a float (or any number struct's 'd' takes), a tuple or list of numbers, a 1-D C-contiguous\n"
     "float64 array (its doubles copied as they are), or None; it fills the front of its slots, zeros the rest.\n"
     "Raises TypeError for another kind of value (an array of another dtype or not contiguous among them) and\n"
     "ValueError for a value longer than its slots or a run that does not fit in out; then out is unchanged."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_pack", "The state sample's float run.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__pack(void) { return PyModule_Create(&module); }
