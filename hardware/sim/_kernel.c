/* The simulated arm's per-sub-step arithmetic in C: hardware.sim._kernel (built by setuptools at install).

   The law lives in Python: hardware/sim/drive_period.py (DrivePeriod.update: one drive loop update) and
   hardware/sim/dynamics_period.py (DynamicsPeriod.step: friction, hard stops, ABA, integration, bristles), whose
   reference implementations (update_reference, step_reference) tests/test_tick_kernel_sim.py compares with these
   functions bit for bit. Each statement here is the Python statement of the same name, the same IEEE operations
   in the same order (built with -ffp-contract=off and without -ffast-math: no fused multiply-add, no
   reassociation); exp and rint are the C library's, as Python's math.exp and numpy's rint on this platform.
   The state stays in the Python lists of floats the periods hold (updated in place), so nothing else changes.
*/
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define NMAX 16
#define RINT_SHIFT 6755399441055744.0 /* 1.5 * 2**52 */
#define RINT_MAX 2251799813685248.0   /* 2**51 */
#define EXP_ZERO_ABOVE 746.0          /* hardware.sim.dynamics_period.EXP_ZERO_ABOVE */
#define DRIVE_COLUMNS 15              /* hardware.sim.drive.DriveBank.loop_constants, per joint */
#define JOINT_COLUMNS 12              /* hardware.sim.dynamics.RigidArm.constants, per joint */

static int read_list(PyObject *obj, double *out, Py_ssize_t n, const char *name)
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

/* list[i] = x[i] (new float objects), the list's length already checked */
static int write_list(PyObject *list, const double *x, Py_ssize_t n)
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

static PyObject *new_list(const double *x, Py_ssize_t n)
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

/* The per-joint constants: a bytes object of n rows of `columns` doubles; n from its size. */
static const double *constants(PyObject *obj, Py_ssize_t columns, Py_ssize_t *n)
{
    if (!PyBytes_Check(obj) || PyBytes_GET_SIZE(obj) % (Py_ssize_t)(columns * sizeof(double)) != 0) {
        PyErr_SetString(PyExc_ValueError, "constants must be bytes of packed doubles");
        return NULL;
    }
    *n = PyBytes_GET_SIZE(obj) / (Py_ssize_t)(columns * sizeof(double));
    if (*n < 1 || *n > NMAX) {
        PyErr_Format(PyExc_ValueError, "1 to %d joints, got %zd", NMAX, *n);
        return NULL;
    }
    return (const double *)PyBytes_AS_STRING(obj);
}

static int get_double(PyObject *obj, double *out)
{
    *out = PyFloat_AsDouble(obj);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* drive_update(constants, ref_start, dref, ff_a, integ, i2t, folded, limit_a, q, v, frac, dt)
   -> (tau, current, error, encoder, folds): DrivePeriod.update_reference; integ, i2t, folded, limit_a in place. */
static PyObject *drive_update(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "drive_update takes 12 arguments");
        return NULL;
    }
    Py_ssize_t n;
    const double *C = constants(args[0], DRIVE_COLUMNS, &n);
    if (C == NULL)
        return NULL;
    double rs[NMAX], dr[NMAX], ff[NMAX], integ[NMAX], i2t[NMAX], limit[NMAX], q[NMAX], v[NMAX], frac, dt;
    if (read_list(args[1], rs, n, "ref_start") || read_list(args[2], dr, n, "dref") || read_list(args[3], ff, n, "ff_a")
        || read_list(args[4], integ, n, "integ") || read_list(args[5], i2t, n, "i2t")
        || read_list(args[7], limit, n, "limit_a") || read_list(args[8], q, n, "q")
        || read_list(args[9], v, n, "v") || get_double(args[10], &frac) || get_double(args[11], &dt))
        return NULL;
    PyObject *folded = args[6];
    if (!PyList_Check(folded) || PyList_GET_SIZE(folded) != n) {
        PyErr_SetString(PyExc_ValueError, "folded must be a list of bools");
        return NULL;
    }
    double tau[NMAX], current[NMAX], error[NMAX], enc[NMAX];
    int any_fold = 0, limit_changed = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *c = C + i * DRIVE_COLUMNS;
        const double cpr = c[0], rpc = c[1], db = c[2], kp = c[3], ki = c[4], kd = c[5], ls = c[6], icb = c[7];
        const double tpa = c[8], r2 = c[9], budget = c[10], half = c[11], rated = c[12], peak = c[13], free_ = c[14];
        double vi = v[i];
        double x = q[i] * cpr, q_enc;
        if (-RINT_MAX < x && x < RINT_MAX) {
            double r = (x + RINT_SHIFT) - RINT_SHIFT;
            q_enc = enc[i] = (r != 0.0 ? r : 0.0 * x) * rpc;
        } else {
            q_enc = enc[i] = rint(x) * rpc;
        }
        double e = rs[i] + dr[i] * frac;
        e -= q_enc;
        double m = e < -db ? -db : e;
        m = m > db ? db : m;
        double ig = integ[i] + (e - m) * dt;
        double cur = kp * e;
        cur += ki * ig;
        cur -= kd * vi;
        cur += ff[i];
        double lim = limit[i], hi, lo;
        double speed = vi > 0.0 ? vi : 0.0 - vi;
        if (speed < free_) {
            hi = lim;
            lo = -lim;
        } else {
            double cap = (ls - speed) * icb;
            cap = cap < 0.0 ? 0.0 : cap;
            cap = cap > 1.0 ? 1.0 : cap;
            hi = vi > 0.0 ? lim * cap : lim;
            lo = vi < 0.0 ? -lim * cap : -lim;
        }
        double cl = cur < lo ? lo : cur;
        cl = cl > hi ? hi : cl;
        double heat = i2t[i] + (cl * cl - r2) * dt;
        heat = i2t[i] = heat < 0.0 ? 0.0 : heat;
        int was = PyObject_IsTrue(PyList_GET_ITEM(folded, i));
        if (was < 0)
            return NULL;
        int fold = was ? heat > half : heat >= budget;
        if (fold != was) {
            PyObject *b = PyBool_FromLong(fold);
            PyObject *old = PyList_GET_ITEM(folded, i);
            PyList_SET_ITEM(folded, i, b);
            Py_DECREF(old);
            limit[i] = fold ? rated : peak;
            any_fold = limit_changed = 1;
        }
        if (cl == cur)
            integ[i] = ig;
        tau[i] = tpa * cl;
        current[i] = cl;
        error[i] = e;
    }
    if (write_list(args[4], integ, n) || write_list(args[5], i2t, n) || (limit_changed && write_list(args[7], limit, n)))
        return NULL;
    PyObject *t = new_list(tau, n), *cu = new_list(current, n), *er = new_list(error, n), *en = new_list(enc, n);
    if (t == NULL || cu == NULL || er == NULL || en == NULL) {
        Py_XDECREF(t);
        Py_XDECREF(cu);
        Py_XDECREF(er);
        Py_XDECREF(en);
        return NULL;
    }
    return Py_BuildValue("(NNNNN)", t, cu, er, en, PyBool_FromLong(any_fold));
}

/* DynamicsPeriod._relaxation: |v| sigma0 / (coulomb + stribeck exp(-w w)), w = v / v_s */
static int relaxation(const double *C, const double *v, double *out, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *c = C + i * JOINT_COLUMNS;
        double vi = v[i];
        double w = vi * c[0];
        double ww = w * w;
        double decay = ww < EXP_ZERO_ABOVE ? exp(-ww) : 0.0;
        double den = c[2] + c[3] * decay;
        if (den == 0.0) {
            PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
            return -1;
        }
        out[i] = (vi > 0.0 ? vi : 0.0 - vi) * c[1] / den;
    }
    return 0;
}

static int read_buffer(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable, const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (view->len < (Py_ssize_t)(n * sizeof(double)) || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s must be a contiguous float64 array of at least %zd values", name, n);
        return -1;
    }
    return 0;
}

/* dynamics_step(constants, q, v, z, stop_nm, tau_nm, relax, dt, friction, stops, aba, model, data, q_arr, v_arr,
                 tau_buffer, state) -> (friction_nm | None, stop_nm | None, relax | None): DynamicsPeriod.step_reference;
   q, v, z in place; the new friction and stop torques where they changed (None: keep), the relaxation rate at the new
   v (None without friction). ABA is aba(model, data, q_arr, v_arr, tau_buffer); q, v go to state's first 2n floats. */
static PyObject *dynamics_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 17) {
        PyErr_SetString(PyExc_TypeError, "dynamics_step takes 17 arguments");
        return NULL;
    }
    Py_ssize_t n;
    const double *C = constants(args[0], JOINT_COLUMNS, &n);
    if (C == NULL)
        return NULL;
    double q[NMAX], v[NMAX], z[NMAX], stop_nm[NMAX], tau_in[NMAX], relax[NMAX], dt;
    int friction = PyObject_IsTrue(args[8]), stops = PyObject_IsTrue(args[9]);
    if (friction < 0 || stops < 0 || read_list(args[1], q, n, "q") || read_list(args[2], v, n, "v")
        || read_list(args[3], z, n, "z") || read_list(args[4], stop_nm, n, "stop_nm")
        || read_list(args[5], tau_in, n, "tau_nm") || get_double(args[7], &dt))
        return NULL;
    double tau[NMAX], fr[NMAX];
    for (Py_ssize_t i = 0; i < n; i++)
        tau[i] = tau_in[i];
    if (friction) {
        if (args[6] != Py_None) {
            if (read_list(args[6], relax, n, "relax"))
                return NULL;
        } else if (relaxation(C, v, relax, n)) {
            return NULL;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *c = C + i * JOINT_COLUMNS;
            double f = c[1] * z[i];
            f += c[4] * v[i];
            f -= c[5] * relax[i] * z[i];
            fr[i] = f;
            tau[i] = tau_in[i] - f;
        }
    }
    int stop_changed = 0;
    double stop[NMAX];
    if (stops) { /* DynamicsPeriod._stops */
        double over[NMAX];
        int beyond = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *c = C + i * JOINT_COLUMNS;
            double lo = q[i] - c[6], hi = q[i] - c[7];
            double o = lo > 0.0 ? 0.0 : lo;
            o += hi < 0.0 ? 0.0 : hi;
            over[i] = o;
            if (o)
                beyond = 1;
        }
        if (!beyond) {
            for (Py_ssize_t i = 0; i < n; i++) {
                if (stop_nm[i] != 0.0)
                    stop_changed = 1;
                stop[i] = 0.0;
            }
        } else {
            stop_changed = 1;
            for (Py_ssize_t i = 0; i < n; i++) {
                const double *c = C + i * JOINT_COLUMNS;
                double o = over[i];
                double push = -c[8] * o - c[9] * v[i] * (o != 0.0 ? 1.0 : 0.0);
                double s;
                if (o < 0.0)
                    s = stop[i] = push < 0.0 ? 0.0 : push;
                else
                    s = stop[i] = push > 0.0 ? 0.0 : push;
                tau[i] = tau[i] + s;
            }
        }
    }
    Py_buffer tb, sb, ab;
    if (read_buffer(args[15], &tb, n, 1, "tau_buffer"))
        return NULL;
    memcpy(tb.buf, tau, (size_t)n * sizeof(double));
    PyBuffer_Release(&tb);
    PyObject *a = PyObject_Vectorcall(args[10], args + 11, 5, NULL); /* aba(model, data, q_arr, v_arr, tau_buffer) */
    if (a == NULL)
        return NULL;
    if (read_buffer(a, &ab, n, 0, "aba's result")) {
        Py_DECREF(a);
        return NULL;
    }
    const double *acc = (const double *)ab.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        double vi = v[i] = v[i] + acc[i] * dt;
        q[i] += vi * dt;
    }
    PyBuffer_Release(&ab);
    Py_DECREF(a);
    if (read_buffer(args[16], &sb, 2 * n, 1, "state"))
        return NULL;
    memcpy(sb.buf, q, (size_t)n * sizeof(double));
    memcpy((double *)sb.buf + n, v, (size_t)n * sizeof(double));
    PyBuffer_Release(&sb);
    if (friction) {
        if (relaxation(C, v, relax, n))
            return NULL;
        for (Py_ssize_t i = 0; i < n; i++) {
            double den = 1.0 + dt * relax[i];
            if (den == 0.0) {
                PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
                return NULL;
            }
            z[i] = (z[i] + v[i] * dt) / den;
        }
    }
    if (write_list(args[1], q, n) || write_list(args[2], v, n) || (friction && write_list(args[3], z, n)))
        return NULL;
    PyObject *fr_out = friction ? new_list(fr, n) : Py_NewRef(Py_None);
    PyObject *stop_out = stop_changed ? new_list(stop, n) : Py_NewRef(Py_None);
    PyObject *relax_out = friction ? new_list(relax, n) : Py_NewRef(Py_None);
    if (fr_out == NULL || stop_out == NULL || relax_out == NULL) {
        Py_XDECREF(fr_out);
        Py_XDECREF(stop_out);
        Py_XDECREF(relax_out);
        return NULL;
    }
    return Py_BuildValue("(NNN)", fr_out, stop_out, relax_out);
}

static PyMethodDef methods[] = {
    {"drive_update", (PyCFunction)(void (*)(void))drive_update, METH_FASTCALL,
     "One drive loop update of every joint (hardware.sim.drive_period.DrivePeriod.update)."},
    {"dynamics_step", (PyCFunction)(void (*)(void))dynamics_step, METH_FASTCALL,
     "One physics sub-step (hardware.sim.dynamics_period.DynamicsPeriod.step)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel", "The simulated arm's per-sub-step arithmetic.",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
