/* The controller's per-tick joint-wise arithmetic in C: controller._kernel (built by setuptools at install).

   The law lives in Python: controller/observer.py (observer_joints, the momentum observer's joints), the reference
   tests/test_tick_kernel_controller.py compares with this function bit for bit. Each statement here is the Python
   statement of the same name: the same IEEE operations in the same order (built with -ffp-contract=off and without
   -ffast-math: no fused multiply-add, no reassociation). The state stays in the Python lists of floats the caller
   holds (updated in place).
*/
#include "pyfloats.h"
#include <math.h>

#define NMAX 16

#include "_observer.h"

/* observer_joints(...) -> detectable: controller.observer.observer_joints (its arguments, in its order). */
static PyObject *observer_joints(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != O_NARGS) {
        PyErr_Format(PyExc_TypeError, "observer_joints takes %d arguments", (int)O_NARGS);
        return NULL;
    }
    if (!PyList_Check(args[O_Q])) {
        PyErr_SetString(PyExc_ValueError, "q must be a list of floats");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(args[O_Q]);
    if (n < 1 || n > NMAX) {
        PyErr_Format(PyExc_ValueError, "1 to %d joints, got %zd", NMAX, n);
        return NULL;
    }
    static const char *names[] = {"q", "dq", "cur", "k", "g", "p", "ct", "Jx", "Jy", "Jz", "w", "refl", "coulomb",
                                  "viscous", "band", "memory", "play", "d", "anchor", "blind", "tau", "integral",
                                  "p0", "r", "v_f"};
    double a[O_VF + 1][NMAX];
    int payload = args[O_W] != Py_None;
    double w0 = 0.0, w1 = 0.0, w2 = 0.0;
    for (int j = O_Q; j <= O_VF; j++) {
        if (j == O_W || ((j == O_JX || j == O_JY || j == O_JZ) && !payload))
            continue;
        if (read_list(args[j], a[j], n, names[j]))
            return NULL;
    }
    if (payload) {
        PyObject *w = args[O_W];
        if (!PyTuple_Check(w) || PyTuple_GET_SIZE(w) != 3 || get_double(PyTuple_GET_ITEM(w, 0), &w0)
            || get_double(PyTuple_GET_ITEM(w, 1), &w1) || get_double(PyTuple_GET_ITEM(w, 2), &w2)) {
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "w must be a tuple of 3 floats or None");
            return NULL;
        }
    }
    double va, inv, gain, dt, moving;
    int started = PyObject_IsTrue(args[O_STARTED]);
    if (started < 0 || get_double(args[O_VA], &va) || get_double(args[O_INV], &inv) || get_double(args[O_GAIN], &gain)
        || get_double(args[O_DT], &dt) || get_double(args[O_MOVING], &moving))
        return NULL;
    int detectable;
    if (observer_core(n, a, payload, w0, w1, w2, va, inv, gain, dt, moving, started, &detectable))
        return NULL;
    for (int j = O_D; j <= O_VF; j++)
        if (write_list(args[j], a[j], n))
            return NULL;
    return PyBool_FromLong(detectable);
}


static PyMethodDef methods[] = {
    {"observer_joints", (PyCFunction)(void (*)(void))observer_joints, METH_FASTCALL,
     "One tick of the momentum observer's joints (controller.observer.observer_joints)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel", "The controller's per-tick arithmetic.", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
