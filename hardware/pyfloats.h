/* Python lists of floats to and from C doubles: the helpers every C kernel of the project shares
   (controller/_kernel.c, controller/_chain.c, hardware/sim/_kernel.c; pyproject's ext-modules put this folder on
   their include path). Each returns -1 (or NULL) with a Python exception set on failure. */
#ifndef WPCONSOLE_PYFLOATS_H
#define WPCONSOLE_PYFLOATS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* out[i] = float(obj[i]) for a list of exactly n numbers. */
static inline int read_list(PyObject *obj, double *out, Py_ssize_t n, const char *name)
{
    if (!PyList_Check(obj) || PyList_GET_SIZE(obj) != n) {
        PyErr_Format(PyExc_ValueError, "%s must be a list of %zd floats", name, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyList_GET_ITEM(obj, i);
        double x = PyFloat_CheckExact(item) ? PyFloat_AS_DOUBLE(item) : PyFloat_AsDouble(item);
        if (x == -1.0 && PyErr_Occurred())
            return -1;
        out[i] = x;
    }
    return 0;
}

/* list[i] = x[i] (new float objects), the list's length already checked. */
static inline int write_list(PyObject *list, const double *x, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(x[i]);
        if (f == NULL)
            return -1;
        PyObject *old = PyList_GET_ITEM(list, i);
        PyList_SET_ITEM(list, i, f);
        Py_DECREF(old);
    }
    return 0;
}

/* A new list of the n doubles x. */
static inline PyObject *new_list(const double *x, Py_ssize_t n)
{
    PyObject *list = PyList_New(n);
    if (list == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(x[i]);
        if (f == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, f);
    }
    return list;
}

/* *out = float(obj). */
static inline int get_double(PyObject *obj, double *out)
{
    *out = PyFloat_AsDouble(obj);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

#endif
