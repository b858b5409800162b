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

enum { Q, DQ, CUR, K, G, P, CT, JX, JY, JZ, W, REFL, COUL, VISC, BAND, MEM, PLAY,
       D, ANCHOR, BLIND, TAU, INTEG, P0, R, VF, VA, INV, GAIN, DT, MOVING, STARTED, NARGS };

/* observer_joints(...) -> detectable: controller.observer.observer_joints (its arguments, in its order). */
static PyObject *observer_joints(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != NARGS) {
        PyErr_Format(PyExc_TypeError, "observer_joints takes %d arguments", (int)NARGS);
        return NULL;
    }
    if (!PyList_Check(args[Q])) {
        PyErr_SetString(PyExc_ValueError, "q must be a list of floats");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(args[Q]);
    if (n < 1 || n > NMAX) {
        PyErr_Format(PyExc_ValueError, "1 to %d joints, got %zd", NMAX, n);
        return NULL;
    }
    static const char *names[] = {"q", "dq", "cur", "k", "g", "p", "ct", "Jx", "Jy", "Jz", "w", "refl", "coulomb",
                                  "viscous", "band", "memory", "play", "d", "anchor", "blind", "tau", "integral",
                                  "p0", "r", "v_f"};
    double a[VF + 1][NMAX];
    int payload = args[W] != Py_None;
    double w0 = 0.0, w1 = 0.0, w2 = 0.0;
    for (int j = Q; j <= VF; j++) {
        if (j == W || ((j == JX || j == JY || j == JZ) && !payload))
            continue;
        if (read_list(args[j], a[j], n, names[j]))
            return NULL;
    }
    if (payload) {
        PyObject *w = args[W];
        if (!PyTuple_Check(w) || PyTuple_GET_SIZE(w) != 3 || get_double(PyTuple_GET_ITEM(w, 0), &w0)
            || get_double(PyTuple_GET_ITEM(w, 1), &w1) || get_double(PyTuple_GET_ITEM(w, 2), &w2)) {
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "w must be a tuple of 3 floats or None");
            return NULL;
        }
    }
    double va, inv, gain, dt, moving;
    int started = PyObject_IsTrue(args[STARTED]);
    if (started < 0 || get_double(args[VA], &va) || get_double(args[INV], &inv) || get_double(args[GAIN], &gain)
        || get_double(args[DT], &dt) || get_double(args[MOVING], &moving))
        return NULL;
    double *q = a[Q], *dq = a[DQ], *cur = a[CUR], *k = a[K], *g = a[G], *p = a[P], *ct = a[CT];
    double *Jx = a[JX], *Jy = a[JY], *Jz = a[JZ], *refl = a[REFL], *coulomb = a[COUL], *viscous = a[VISC];
    double *band = a[BAND], *memory = a[MEM], *play = a[PLAY], *d = a[D], *anchor = a[ANCHOR], *blind = a[BLIND];
    double *tau = a[TAU], *integral = a[INTEG], *p0 = a[P0], *r = a[R], *v_f = a[VF];
    if (!started)
        for (Py_ssize_t i = 0; i < n; i++)
            anchor[i] = q[i];
    int moved = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double over = q[i] - anchor[i], v = dq[i], wi = play[i];
        if (over < -wi || v < -moving) {
            d[i] = -1.0;
            moved = 1;
        } else if (over > wi || v > moving) {
            d[i] = 1.0;
            moved = 1;
        }
    }
    int detectable = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double v = dq[i], gi = g[i];
        double pi = (p[i] - gi) + refl[i] * v;
        if (payload)
            gi -= Jx[i] * w0 + Jy[i] * w1 + Jz[i] * w2;
        if (moved) {
            double qi = q[i], wi = play[i], ai = anchor[i];
            ai = qi - wi > ai ? qi - wi : ai;
            anchor[i] = qi + wi < ai ? qi + wi : ai;
            blind[i] = d[i] == 0.0 ? band[i] : memory[i];
        }
        double vf = v_f[i] = v_f[i] + va * (v - v_f[i]);
        double at_rest = 1.0 - (vf >= 0.0 ? vf : -vf) * inv;
        at_rest = at_rest > 0.0 ? at_rest : 0.0;
        double di = d[i];
        double sign = v * di < 0.0 ? (v > 0.0 ? 1.0 : -1.0) : di;
        double dp = ((k[i] * cur[i] - gi + ct[i]) - coulomb[i] * sign) - viscous[i] * v;
        double t;
        if (started) {
            integral[i] += (dp + tau[i]) * dt;
            t = tau[i] = gain * (pi - p0[i] - integral[i]);
        } else {
            t = tau[i] = -dp;
            if (gain == 0.0) {
                PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
                return NULL;
            }
            integral[i] = -t / gain;
            p0[i] = pi;
        }
        double width = blind[i];
        double mag = t >= 0.0 ? t : -t;
        detectable = detectable || at_rest == 0.0 || mag > width;
        double shrink = (mag < width ? mag : width) * at_rest;
        r[i] = t > 0.0 ? t - shrink : t < 0.0 ? t + shrink : t - 0.0 * shrink;
    }
    for (int j = D; j <= VF; j++)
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
