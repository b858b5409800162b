/* The controller's per-tick joint-wise arithmetic in C: controller._kernel (built by setuptools at install).

   The law lives in Python: controller/observer.py (observer_joints, the momentum observer's joints), the reference
   tests/test_tick_kernel_controller.py compares with this function bit for bit. Each statement here is the Python
   statement of the same name: the same IEEE operations in the same order (built with -ffp-contract=off and without
   -ffast-math: no fused multiply-add, no reassociation). The state stays in the Python lists of floats the caller
   holds (updated in place).
*/
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define NMAX 16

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

static int get_double(PyObject *obj, double *out)
{
    *out = PyFloat_AsDouble(obj);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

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


/* A float64 array's element (i, j) through its buffer's strides (1-D: j ignored). */
#define AT2(v, i, j) (*(const double *)((const char *)(v).buf + (i) * (v).strides[0] + (j) * (v).strides[1]))
#define AT1(v, i) (*(const double *)((const char *)(v).buf + (i) * (v).strides[0]))

static int get_array(PyObject *obj, Py_buffer *view, int ndim, Py_ssize_t rows, Py_ssize_t cols, const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_RECORDS_RO) < 0)
        return -1;
    if (view->ndim != ndim || view->format == NULL || strcmp(view->format, "d") != 0 || view->shape[0] != rows
        || (ndim == 2 && view->shape[1] != cols)) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s must be a float64 array of shape (%zd%s)", name, rows, ndim == 2 ? ", n" : ",");
        return -1;
    }
    return 0;
}

static PyObject *list_of(const double *x, Py_ssize_t n)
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

/* controller.dls._dls_step for a 3-row task and a 3-row J: dq (n) from the SVD (U, s, Vt) of J. */
static int dls_step3(PyObject *svd, PyObject *J, const double *e, double eps, double lam_max, double err_scale,
                     double *dq, Py_ssize_t n)
{
    PyObject *usv = PyObject_CallOneArg(svd, J);
    if (usv == NULL)
        return -1;
    if (!PyTuple_Check(usv) || PyTuple_GET_SIZE(usv) != 3) {
        Py_DECREF(usv);
        PyErr_SetString(PyExc_ValueError, "the SVD must give (U, s, Vt)");
        return -1;
    }
    Py_buffer U, S, V;
    if (get_array(PyTuple_GET_ITEM(usv, 0), &U, 2, 3, 3, "U")) {
        Py_DECREF(usv);
        return -1;
    }
    if (get_array(PyTuple_GET_ITEM(usv, 1), &S, 1, 3, 0, "s")) {
        PyBuffer_Release(&U);
        Py_DECREF(usv);
        return -1;
    }
    if (get_array(PyTuple_GET_ITEM(usv, 2), &V, 2, 3, n, "Vt")) {
        PyBuffer_Release(&U);
        PyBuffer_Release(&S);
        Py_DECREF(usv);
        return -1;
    }
    double s[3] = {AT1(S, 0), AT1(S, 1), AT1(S, 2)};
    double s_min = s[2];
    double lam2 = s_min < eps ? (1.0 - pow(s_min / eps, 2.0)) * lam_max * lam_max * err_scale : 0.0;
    double w[3];
    for (int j = 0; j < 3; j++) {
        double v = s[j];
        if (lam2 > 0.0) {
            double den = v * v + lam2;
            w[j] = v / den;
        } else {
            w[j] = v > 1e-12 ? 1.0 / v : 0.0;
        }
    }
    double e0 = e[0], e1 = e[1], e2 = e[2];
    double y0 = w[0] * (AT2(U, 0, 0) * e0 + AT2(U, 1, 0) * e1 + AT2(U, 2, 0) * e2);
    double y1 = w[1] * (AT2(U, 0, 1) * e0 + AT2(U, 1, 1) * e1 + AT2(U, 2, 1) * e2);
    double y2 = w[2] * (AT2(U, 0, 2) * e0 + AT2(U, 1, 2) * e1 + AT2(U, 2, 2) * e2);
    for (Py_ssize_t k = 0; k < n; k++)
        dq[k] = AT2(V, 0, k) * y0 + AT2(V, 1, k) * y1 + AT2(V, 2, k) * y2;
    PyBuffer_Release(&U);
    PyBuffer_Release(&S);
    PyBuffer_Release(&V);
    Py_DECREF(usv);
    return 0;
}

/* dls_solve3(target, q_start, lo, hi, settings, start, fk_jacobian, to_array, svd, locked_update)
   -> (q_arr, p_arr, status, residual, iterations): controller.dls._solve_from for a 3-row task (x, y, z) without
   orientation, status 0 converged, 1 max_iterations, 2 stalled (p_arr: the position at q_arr). settings: the
   DlsSettings; start: (position, J) at q_start or None; fk_jacobian(q_arr) -> (position, J (6, n));
   to_array(list) -> float64 array; svd(J) -> (U, s, Vt); locked_update(q, dq, J, e, settings, scale, lo, hi) -> q:
   _limited_update, called only when a joint would cross a limit (the locked re-solve stays numpy's). */
static PyObject *dls_solve3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "dls_solve3 takes 10 arguments");
        return NULL;
    }
    PyObject *cfg = args[4], *start = args[5], *fkj = args[6], *to_array = args[7], *svd = args[8];
    PyObject *locked = args[9];
    if (!PyList_Check(args[1])) {
        PyErr_SetString(PyExc_ValueError, "q_start must be a list of floats");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(args[1]);
    if (n < 1 || n > NMAX) {
        PyErr_Format(PyExc_ValueError, "1 to %d joints, got %zd", NMAX, n);
        return NULL;
    }
    double goal[3], q[NMAX], lo[NMAX], hi[NMAX];
    if (read_list(args[0], goal, 3, "target") || read_list(args[1], q, n, "q_start") || read_list(args[2], lo, n, "lo")
        || read_list(args[3], hi, n, "hi"))
        return NULL;
    double c[6]; /* tol, eps, lam_max, damping_error_m, max_step, max_err */
    static const char *fields[] = {"tol", "eps", "lam_max", "damping_error_m", "max_step", "max_err"};
    for (int j = 0; j < 6; j++) {
        PyObject *v = PyObject_GetAttrString(cfg, fields[j]);
        if (v == NULL)
            return NULL;
        int bad = get_double(v, &c[j]);
        Py_DECREF(v);
        if (bad)
            return NULL;
    }
    PyObject *mi = PyObject_GetAttrString(cfg, "max_iterations");
    if (mi == NULL)
        return NULL;
    long max_iterations = PyLong_AsLong(mi);
    Py_DECREF(mi);
    if (max_iterations == -1 && PyErr_Occurred())
        return NULL;
    const double tol = c[0], eps = c[1], lam_max = c[2], damping_error_m = c[3], max_step = c[4], max_err = c[5];
    for (Py_ssize_t i = 0; i < n; i++) { /* np.clip(q_start, lo, hi), as _solve_from writes it */
        q[i] = lo[i] > q[i] ? lo[i] : q[i];
        q[i] = hi[i] < q[i] ? hi[i] : q[i];
    }
    PyObject *three = PyLong_FromLong(3);
    PyObject *rows = three == NULL ? NULL : PySlice_New(NULL, three, NULL); /* J6[:3] */
    Py_XDECREF(three);
    PyObject *q_arr = NULL, *p_arr = NULL, *J6 = NULL, *J = NULL, *result = NULL, *ql = list_of(q, n);
    if (rows == NULL || ql == NULL)
        goto done;
    q_arr = PyObject_CallOneArg(to_array, ql);
    Py_CLEAR(ql);
    if (q_arr == NULL)
        goto done;
    double best_res = INFINITY;
    long no_progress = 0, it = 0;
    int first = start != Py_None;
    for (;;) {
        PyObject *pj = first ? Py_NewRef(start) : PyObject_CallOneArg(fkj, q_arr);
        first = 0;
        if (pj == NULL)
            goto done;
        if (!PyTuple_Check(pj) || PyTuple_GET_SIZE(pj) != 2) {
            Py_DECREF(pj);
            PyErr_SetString(PyExc_ValueError, "the kinematics must give (position, J)");
            goto done;
        }
        Py_XSETREF(p_arr, Py_NewRef(PyTuple_GET_ITEM(pj, 0)));
        Py_XSETREF(J6, Py_NewRef(PyTuple_GET_ITEM(pj, 1)));
        Py_DECREF(pj);
        Py_buffer P;
        if (get_array(p_arr, &P, 1, 3, 0, "position"))
            goto done;
        double p0 = AT1(P, 0), p1 = AT1(P, 1), p2 = AT1(P, 2);
        PyBuffer_Release(&P);
        double e[3] = {goal[0] - p0, goal[1] - p1, goal[2] - p2};
        double res = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        Py_XSETREF(J, PyObject_GetItem(J6, rows));
        if (J == NULL)
            goto done;
        if (res < tol) {
            result = Py_BuildValue("(OOidl)", q_arr, p_arr, 0, res, it);
            goto done;
        }
        if (it >= max_iterations) {
            result = Py_BuildValue("(OOidl)", q_arr, p_arr, 1, res, it);
            goto done;
        }
        no_progress = res > best_res * (1.0 - 1e-9) ? no_progress + 1 : 0;
        best_res = res < best_res ? res : best_res;
        if (no_progress >= 5) {
            result = Py_BuildValue("(OOidl)", q_arr, p_arr, 2, res, it);
            goto done;
        }
        double e_norm = res;
        if (e_norm > max_err) {
            double f = max_err / e_norm;
            for (int j = 0; j < 3; j++)
                e[j] *= f;
        }
        double scale = pow(res / damping_error_m, 2.0);
        scale = scale > 1.0 ? 1.0 : scale;
        double dq[NMAX];
        if (dls_step3(svd, J, e, eps, lam_max, scale, dq, n))
            goto done;
        /* _limited_update: _cap_step, then q + dq unless a joint crosses a limit */
        double mx = dq[0], mn = dq[0];
        for (Py_ssize_t k = 1; k < n; k++) {
            mx = dq[k] > mx ? dq[k] : mx;
            mn = dq[k] < mn ? dq[k] : mn;
        }
        double peak = -mn > mx ? -mn : mx;
        double capped[NMAX], q_new[NMAX];
        double f = peak > max_step ? max_step / peak : 1.0;
        int out = 0;
        for (Py_ssize_t k = 0; k < n; k++) {
            capped[k] = peak > max_step ? dq[k] * f : dq[k];
            q_new[k] = q[k] + capped[k];
            out = out || q_new[k] < lo[k] || q_new[k] > hi[k];
        }
        if (out) {
            PyObject *lq = list_of(q, n), *ld = list_of(dq, n), *le = list_of(e, 3), *sc = PyFloat_FromDouble(scale);
            PyObject *got = NULL;
            if (lq && ld && le && sc) {
                PyObject *cargs[8] = {lq, ld, J, le, cfg, sc, args[2], args[3]};
                got = PyObject_Vectorcall(locked, cargs, 8, NULL);
            }
            Py_XDECREF(lq);
            Py_XDECREF(ld);
            Py_XDECREF(le);
            Py_XDECREF(sc);
            if (got == NULL)
                goto done;
            int bad = read_list(got, q_new, n, "locked_update's q");
            Py_DECREF(got);
            if (bad)
                goto done;
        }
        for (Py_ssize_t k = 0; k < n; k++)
            q[k] = q_new[k];
        ql = list_of(q, n);
        if (ql == NULL)
            goto done;
        Py_XSETREF(q_arr, PyObject_CallOneArg(to_array, ql));
        Py_CLEAR(ql);
        if (q_arr == NULL)
            goto done;
        it += 1;
    }
done:
    Py_XDECREF(rows);
    Py_XDECREF(ql);
    Py_XDECREF(q_arr);
    Py_XDECREF(p_arr);
    Py_XDECREF(J6);
    Py_XDECREF(J);
    return result;
}

static PyMethodDef methods[] = {
    {"observer_joints", (PyCFunction)(void (*)(void))observer_joints, METH_FASTCALL,
     "One tick of the momentum observer's joints (controller.observer.observer_joints)."},
    {"dls_solve3", (PyCFunction)(void (*)(void))dls_solve3, METH_FASTCALL,
     "The DLS iteration for a 3-row task (controller.dls._solve_from)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel", "The controller's per-tick arithmetic.", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
