/* Kinematics of a serial chain of revolute joints, and the controller's per-tick IK and force solve, in C:
   controller._chain (built by setuptools at install; the Python side and its checks: controller/chain.py).

   A chain and its forward kinematics: hardware/chain.h (controller.chain.chain_params packs and checks it).

   dls3 is controller.dls._solve_from for the 3-row task (x, y, z) without orientation, the SVD of the 3 x n Jacobian
   by one-sided Jacobi rotations (Hestenes) instead of LAPACK's: the same iteration, equal to rounding (the
   differences stay around 1e-15 and the golden run, tests/test_golden_tick.py, holds them to 1e-9).
*/
#include "pyfloats.h"
#include <math.h>
#include <string.h>

#define NMAX 16
#include "chain.h"
#include "_observer.h"
#define JACOBI_SWEEPS 40

typedef struct {
    double tol, eps, lam_max, damping_error, max_step, max_err;
    long max_iterations;
} Settings;

/* ---- argument helpers --------------------------------------------------------------------------------------- */

/* n floats from a list of floats or a float64 buffer. */
static int read_vec(PyObject *obj, double *out, Py_ssize_t n, const char *name)
{
    int ok = 0;
    if (PyList_Check(obj)) {
        if (PyList_GET_SIZE(obj) == n)
            return read_list(obj, out, n, name);
    } else {
        Py_buffer v;
        if (PyObject_GetBuffer(obj, &v, PyBUF_RECORDS_RO) < 0)
            return -1;
        ok = v.ndim == 1 && v.format != NULL && strcmp(v.format, "d") == 0 && v.shape[0] == n;
        if (ok)
            for (Py_ssize_t i = 0; i < n; i++)
                out[i] = *(const double *)((const char *)v.buf + i * v.strides[0]);
        PyBuffer_Release(&v);
    }
    if (ok)
        return 0;
    PyErr_Format(PyExc_ValueError, "%s must be %zd floats (a list or a float64 array)", name, n);
    return -1;
}

/* A writable C-contiguous float64 buffer of exactly n doubles (None: out->buf NULL). */
static int get_out(PyObject *obj, Py_buffer *view, Py_ssize_t n, const char *name)
{
    if (obj == Py_None) {
        view->buf = NULL;
        return 0;
    }
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return -1;
    if (view->format == NULL || strcmp(view->format, "d") != 0 || view->len != n * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s must be a writable C-contiguous float64 array of %zd values", name, n);
        return -1;
    }
    return 0;
}

static void release(Py_buffer *view)
{
    if (view->buf != NULL)
        PyBuffer_Release(view);
}

/* ---- kinematics ------------------------------------------------------------------------------------------------ */

/* fk(chain, q, p_out, J_out, R_out) -> None | bytes: the end-effector's position into p_out (3,), its Jacobian into
   J_out (6, n) and its orientation into R_out (3, 3) (each a writable float64 array, or None for J and R); with
   p_out None the position comes back as the bytes of 3 doubles (np.frombuffer makes it a read-only array). */
static PyObject *fk(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "fk takes 5 arguments (chain, q, p_out, J_out, R_out)");
        return NULL;
    }
    Py_buffer cv, pv, Jv, Rv;
    Chain c;
    double q[NMAX], p[3];
    if (get_chain(args[0], &cv, &c))
        return NULL;
    PyObject *result = NULL;
    pv.buf = Jv.buf = Rv.buf = NULL;
    if (read_vec(args[1], q, c.n, "q") || get_out(args[2], &pv, 3, "p_out") || get_out(args[3], &Jv, 6 * c.n, "J_out")
        || get_out(args[4], &Rv, 9, "R_out"))
        goto done;
    chain_fk(&c, q, pv.buf != NULL ? (double *)pv.buf : p, (double *)Jv.buf, (double *)Rv.buf);
    result = pv.buf != NULL ? Py_NewRef(Py_None) : PyBytes_FromStringAndSize((const char *)p, sizeof p);
done:
    release(&pv);
    release(&Jv);
    release(&Rv);
    PyBuffer_Release(&cv);
    return result;
}

/* within(x, lo, hi) -> bool: lo[i] <= x[i] <= hi[i] for every i (n floats each, lists or float64 arrays, n from lo);
   False for a NaN. */
static PyObject *within(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyList_Check(args[1])) {
        PyErr_SetString(PyExc_TypeError, "within takes 3 arguments (x, lo, hi), lo a list");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(args[1]);
    double x[NMAX], lo[NMAX], hi[NMAX];
    if (n > NMAX) {
        PyErr_Format(PyExc_ValueError, "at most %d values", NMAX);
        return NULL;
    }
    if (read_vec(args[0], x, n, "x") || read_vec(args[1], lo, n, "lo") || read_vec(args[2], hi, n, "hi"))
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++)
        if (!(lo[i] <= x[i] && x[i] <= hi[i]))
            Py_RETURN_FALSE;
    Py_RETURN_TRUE;
}

/* ---- damped least squares -------------------------------------------------------------------------------------- */

/* controller.dls._dls_step for a 3-row task: dq (n) for the error e (3) and Jacobian rows J (3 x n, row-major).
   The SVD J = U S V^T by one-sided Jacobi on the rows of J (they end up as s_j v_j^T, the rotations make U): then
   dq = V diag(s / (s^2 + lambda^2)) U^T e = sum_j row_j (u_j . e) / (s_j^2 + lambda^2). */
static void dls_step3(const double *J, int n, const double *e, double eps, double lam_max, double err_scale,
                      double *dq)
{
    double B[3][NMAX], U[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (int j = 0; j < 3; j++)
        memcpy(B[j], J + j * n, (size_t)n * sizeof(double));
    static const int pairs[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    for (int sweep = 0; sweep < JACOBI_SWEEPS; sweep++) {
        int rotated = 0;
        for (int k = 0; k < 3; k++) {
            int a = pairs[k][0], b = pairs[k][1];
            double alpha = 0.0, beta = 0.0, gamma = 0.0;
            for (int i = 0; i < n; i++) {
                alpha += B[a][i] * B[a][i];
                beta += B[b][i] * B[b][i];
                gamma += B[a][i] * B[b][i];
            }
            if (gamma == 0.0 || fabs(gamma) <= 1e-15 * sqrt(alpha * beta))
                continue;
            rotated = 1;
            double zeta = (beta - alpha) / (2.0 * gamma);
            double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
            double cs = 1.0 / sqrt(1.0 + t * t), sn = cs * t;
            for (int i = 0; i < n; i++) {
                double x = B[a][i], y = B[b][i];
                B[a][i] = cs * x - sn * y;
                B[b][i] = sn * x + cs * y;
            }
            for (int i = 0; i < 3; i++) { /* U's columns a and b: the same rotation */
                double x = U[i][a], y = U[i][b];
                U[i][a] = cs * x - sn * y;
                U[i][b] = sn * x + cs * y;
            }
        }
        if (!rotated)
            break;
    }
    double s2[3], s_min = INFINITY;
    for (int j = 0; j < 3; j++) {
        double t = 0.0;
        for (int i = 0; i < n; i++)
            t += B[j][i] * B[j][i];
        s2[j] = t;
        double s = sqrt(t);
        s_min = s < s_min ? s : s_min;
    }
    double lam2 = s_min < eps ? (1.0 - (s_min / eps) * (s_min / eps)) * lam_max * lam_max * err_scale : 0.0;
    double y[3];
    for (int j = 0; j < 3; j++) {
        double ue = U[0][j] * e[0] + U[1][j] * e[1] + U[2][j] * e[2];
        if (lam2 > 0.0)
            y[j] = ue / (s2[j] + lam2);
        else
            y[j] = sqrt(s2[j]) > 1e-12 ? ue / s2[j] : 0.0;
    }
    for (int k = 0; k < n; k++)
        dq[k] = B[0][k] * y[0] + B[1][k] * y[1] + B[2][k] * y[2];
}

static void cap_step(double *dq, int n, double max_step)
{
    double peak = 0.0;
    for (int k = 0; k < n; k++)
        peak = fabs(dq[k]) > peak ? fabs(dq[k]) : peak;
    if (peak > max_step) {
        double f = max_step / peak;
        for (int k = 0; k < n; k++)
            dq[k] *= f;
    }
}

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* controller.dls._limited_update: q + dq with the step capped at max_step and joints that would cross a limit locked
   there (the others re-solved with their columns only). J: the task rows (3 x n). */
static void limited_update(double *q, double *dq, const double *J, int n, const double *e, const Settings *s,
                           double scale, const double *lo, const double *hi)
{
    double q_new[NMAX], dq_lock[NMAX], J_free[3 * NMAX], e_free[3], dq_free[NMAX];
    int out[NMAX], any = 0;
    cap_step(dq, n, s->max_step);
    for (int k = 0; k < n; k++) {
        q_new[k] = q[k] + dq[k];
        out[k] = q_new[k] < lo[k] || q_new[k] > hi[k];
        any |= out[k];
    }
    if (!any) {
        memcpy(q, q_new, (size_t)n * sizeof(double));
        return;
    }
    for (int k = 0; k < n; k++)
        dq_lock[k] = out[k] ? clip(q_new[k], lo[k], hi[k]) - q[k] : 0.0;
    for (int r = 0; r < 3; r++) {
        double jd = 0.0;
        for (int k = 0; k < n; k++) {
            J_free[r * n + k] = out[k] ? 0.0 : J[r * n + k];
            jd += J[r * n + k] * dq_lock[k];
        }
        e_free[r] = e[r] - jd;
    }
    dls_step3(J_free, n, e_free, s->eps, s->lam_max, scale, dq_free);
    cap_step(dq_free, n, s->max_step);
    for (int k = 0; k < n; k++)
        q[k] = clip(q[k] + (out[k] ? dq_lock[k] : dq_free[k]), lo[k], hi[k]);
}

/* The iteration of controller.dls._solve_from (3-row task, no orientation): status 0 converged, 1 max_iterations,
   2 stalled; q (n) in/out (the start, then the result), p (3) the position there, *res and *it. start_p / start_J:
   the kinematics at the start (or NULL). */
static int dls_iterate(const Chain *c, const double *goal, double *q, const double *lo, const double *hi,
                       const Settings *s, const double *start_p, const double *start_J, double *p, double *res_out,
                       long *it_out)
{
    int n = c->n;
    double J[6 * NMAX], e[3], dq[NMAX], best = INFINITY;
    int no_progress = 0;
    long it = 0;
    for (int k = 0; k < n; k++)
        q[k] = clip(q[k], lo[k], hi[k]);
    for (;;) {
        if (start_p != NULL) {
            memcpy(p, start_p, 3 * sizeof(double));
            memcpy(J, start_J, 6 * (size_t)n * sizeof(double));
            start_p = NULL;
        } else {
            chain_fk(c, q, p, J, NULL);
        }
        e[0] = goal[0] - p[0];
        e[1] = goal[1] - p[1];
        e[2] = goal[2] - p[2];
        double res = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        *res_out = res;
        *it_out = it;
        if (res < s->tol)
            return 0;
        if (it >= s->max_iterations)
            return 1;
        no_progress = res > best * (1.0 - 1e-9) ? no_progress + 1 : 0;
        best = res < best ? res : best;
        if (no_progress >= 5)
            return 2;
        if (res > s->max_err) {
            double f = s->max_err / res;
            e[0] *= f;
            e[1] *= f;
            e[2] *= f;
        }
        double scale = (res / s->damping_error) * (res / s->damping_error);
        scale = scale > 1.0 ? 1.0 : scale;
        dls_step3(J, n, e, s->eps, s->lam_max, scale, dq);
        limited_update(q, dq, J, n, e, s, scale, lo, hi);
        it++;
    }
}

/* settings: (tol, max_iterations, eps, lam_max, damping_error_m, max_step, max_err). */
static int read_settings(PyObject *t, Settings *s)
{
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 7) {
        PyErr_SetString(PyExc_ValueError, "settings must be a 7-tuple");
        return -1;
    }
    double *fields[7] = {&s->tol, NULL, &s->eps, &s->lam_max, &s->damping_error, &s->max_step, &s->max_err};
    for (int k = 0; k < 7; k++) {
        PyObject *v = PyTuple_GET_ITEM(t, k);
        if (k == 1) {
            s->max_iterations = PyLong_AsLong(v);
            if (s->max_iterations == -1 && PyErr_Occurred())
                return -1;
            continue;
        }
        *fields[k] = PyFloat_AsDouble(v);
        if (*fields[k] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

/* The start kinematics (position (3), J (6, n)) into sp, sJ, or nothing when start_p is None. */
static int read_start(PyObject *start_p, PyObject *start_J, int n, double *sp, double *sJ)
{
    if (start_p == Py_None)
        return 0;
    Py_buffer Jv;
    if (read_vec(start_p, sp, 3, "start_p") || PyObject_GetBuffer(start_J, &Jv, PyBUF_RECORDS_RO) < 0)
        return -1;
    int ok = Jv.ndim == 2 && Jv.format != NULL && strcmp(Jv.format, "d") == 0 && Jv.shape[0] == 6 && Jv.shape[1] == n;
    if (ok)
        for (int r = 0; r < 6; r++)
            for (int k = 0; k < n; k++)
                sJ[r * n + k] = *(const double *)((const char *)Jv.buf + r * Jv.strides[0] + k * Jv.strides[1]);
    PyBuffer_Release(&Jv);
    if (!ok)
        PyErr_Format(PyExc_ValueError, "start_J must be a float64 array of shape (6, %d)", n);
    return ok ? 0 : -1;
}

/* The joints q (n) and the hand's position p (3) as new lists, for dls3's and reach3's results (-1, none made, on
   failure). */
static int q_p_lists(const double *q, int n, const double *p, PyObject **ql, PyObject **pl)
{
    *ql = new_list(q, n);
    *pl = *ql == NULL ? NULL : new_list(p, 3);
    if (*pl == NULL) {
        Py_XDECREF(*ql);
        return -1;
    }
    return 0;
}

/* dls3(chain, target, q_start, lo, hi, settings, start_p, start_J) -> (q, p, status, residual, iterations):
   controller.dls._solve_from for the 3-row task without orientation (module doc). target (3), q_start, lo, hi (n):
   lists or float64 arrays; settings: (tol, max_iterations, eps, lam_max, damping_error_m, max_step, max_err);
   start_p (3,) and start_J (6, n): the kinematics at q_start, or None. q and p come back as lists. */
static PyObject *dls3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "dls3 takes 8 arguments");
        return NULL;
    }
    Py_buffer cv;
    Chain c;
    if (get_chain(args[0], &cv, &c))
        return NULL;
    int n = c.n;
    double goal[3], q[NMAX], lo[NMAX], hi[NMAX], sp[3], sJ[6 * NMAX], p[3], res = 0.0;
    Settings s;
    long it = 0;
    PyObject *result = NULL;
    if (read_vec(args[1], goal, 3, "target") || read_vec(args[2], q, n, "q_start") || read_vec(args[3], lo, n, "lo")
        || read_vec(args[4], hi, n, "hi"))
        goto done;
    if (read_settings(args[5], &s) || read_start(args[6], args[7], n, sp, sJ))
        goto done;
    int has_start = args[6] != Py_None;
    int status = dls_iterate(&c, goal, q, lo, hi, &s, has_start ? sp : NULL, has_start ? sJ : NULL, p, &res, &it);
    PyObject *ql, *pl;
    if (q_p_lists(q, n, p, &ql, &pl) == 0)
        result = Py_BuildValue("(NNidl)", ql, pl, status, res, it);
done:
    PyBuffer_Release(&cv);
    return result;
}

/* reach3(chain, target, q_prev, q_min, q_max, margin, settings, start_p, start_J, max_step)
   -> (q, status, residual, iterations, scale, position): controller.reach.Reach.joints past its workspace guard:
   the IK bounds (controller.safety.ik_limits: the limits shrunk by margin [rad], widened to include q_prev), dls3
   from q_prev within them, then the joint speed limit (controller.safety.limit_joint_step: the step scaled so that
   no joint moves more than max_step (n) [rad]). status as dls3's; q: the limited joints (a list), scale in (0, 1],
   position: the hand's position at q (3, a list). */
static PyObject *reach3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "reach3 takes 10 arguments");
        return NULL;
    }
    Py_buffer cv;
    Chain c;
    if (get_chain(args[0], &cv, &c))
        return NULL;
    int n = c.n;
    double goal[3], q_prev[NMAX], q[NMAX], lo[NMAX], hi[NMAX], max_step[NMAX], sp[3], sJ[6 * NMAX], p[3], res = 0.0;
    Settings s;
    long it = 0;
    PyObject *result = NULL;
    double margin = PyFloat_AsDouble(args[5]);
    if ((margin == -1.0 && PyErr_Occurred()) || read_vec(args[1], goal, 3, "target")
        || read_vec(args[2], q_prev, n, "q_prev") || read_vec(args[3], lo, n, "q_min")
        || read_vec(args[4], hi, n, "q_max") || read_vec(args[9], max_step, n, "max_step")
        || read_settings(args[6], &s) || read_start(args[7], args[8], n, sp, sJ))
        goto done;
    for (int k = 0; k < n; k++) { /* controller.safety.ik_limits */
        double a = lo[k] + margin, b = hi[k] - margin, r = q_prev[k];
        lo[k] = r < a ? r : a;
        hi[k] = r > b ? r : b;
    }
    memcpy(q, q_prev, (size_t)n * sizeof(double));
    int has_start = args[7] != Py_None;
    int status = dls_iterate(&c, goal, q, lo, hi, &s, has_start ? sp : NULL, has_start ? sJ : NULL, p, &res, &it);
    double scale = 1.0;
    if (status == 0) { /* controller.safety.limit_joint_step */
        double ratio = -INFINITY;
        for (int k = 0; k < n; k++) {
            double d = q[k] - q_prev[k], r = (d >= 0.0 ? d : -d) / max_step[k];
            ratio = r > ratio ? r : ratio;
        }
        if (!(ratio <= 1.0)) {
            for (int k = 0; k < n; k++)
                q[k] = q_prev[k] + (q[k] - q_prev[k]) / ratio;
            scale = 1.0 / ratio;
            chain_fk(&c, q, p, NULL, NULL);
        }
    }
    PyObject *ql, *pl;
    if (q_p_lists(q, n, p, &ql, &pl) == 0)
        result = Py_BuildValue("(NidldN)", ql, status, res, it, scale, pl);
done:
    PyBuffer_Release(&cv);
    return result;
}

/* ---- the momentum observer's dynamics --------------------------------------------------------------------------- */

/* A dual number a + b e (e^2 = 0): forward-mode derivative along q(e) = q + e dq. */
typedef struct {
    double a, b;
} Dual;

static inline Dual dd(double a) { return (Dual){a, 0.0}; }
static inline Dual dadd(Dual x, Dual y) { return (Dual){x.a + y.a, x.b + y.b}; }
static inline Dual dsub(Dual x, Dual y) { return (Dual){x.a - y.a, x.b - y.b}; }
static inline Dual dmul(Dual x, Dual y) { return (Dual){x.a * y.a, x.a * y.b + x.b * y.a}; }
static inline Dual dscale(double k, Dual x) { return (Dual){k * x.a, k * x.b}; }

static void dcross(const Dual *x, const Dual *y, Dual *out)
{
    Dual o0 = dsub(dmul(x[1], y[2]), dmul(x[2], y[1]));
    Dual o1 = dsub(dmul(x[2], y[0]), dmul(x[0], y[2]));
    Dual o2 = dsub(dmul(x[0], y[1]), dmul(x[1], y[0]));
    out[0] = o0, out[1] = o1, out[2] = o2;
}

/* out = R^T x (R row-major, 3x3 duals). */
static void dmul_rt(const Dual *R, const Dual *x, Dual *out)
{
    for (int c = 0; c < 3; c++)
        out[c] = dadd(dadd(dmul(R[c], x[0]), dmul(R[3 + c], x[1])), dmul(R[6 + c], x[2]));
}

/* out = R x. */
static void dmul_r(const Dual *R, const Dual *x, Dual *out)
{
    for (int r = 0; r < 3; r++)
        out[r] = dadd(dadd(dmul(R[3 * r], x[0]), dmul(R[3 * r + 1], x[1])), dmul(R[3 * r + 2], x[2]));
}

/* R_i = placement.R Rot(axis, q_i) per joint, in duals: Rodrigues on sin, cos of q + e dq. The real parts are those
   of q's rotations alone (a dual's real part never reads its derivative), so one set serves every RNEA pass. */
static void joint_rotations(const Chain *c, const Dual *q, Dual (*R)[9])
{
    for (int i = 0; i < c->n; i++) {
        const double *Mi = c->joint + i * JOINT_STRIDE, *ax = Mi + 12;
        Dual sn = {sin(q[i].a), cos(q[i].a) * q[i].b}, cs = {cos(q[i].a), -sin(q[i].a) * q[i].b};
        Dual one_c = dsub(dd(1.0), cs), Rq[9];
        const double x = ax[0], y = ax[1], z = ax[2];
        Rq[0] = dadd(cs, dscale(x * x, one_c));
        Rq[1] = dsub(dscale(x * y, one_c), dscale(z, sn));
        Rq[2] = dadd(dscale(x * z, one_c), dscale(y, sn));
        Rq[3] = dadd(dscale(y * x, one_c), dscale(z, sn));
        Rq[4] = dadd(cs, dscale(y * y, one_c));
        Rq[5] = dsub(dscale(y * z, one_c), dscale(x, sn));
        Rq[6] = dsub(dscale(z * x, one_c), dscale(y, sn));
        Rq[7] = dadd(dscale(z * y, one_c), dscale(x, sn));
        Rq[8] = dadd(cs, dscale(z * z, one_c));
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 3; k++)
                R[i][3 * r + k] = dadd(dadd(dscale(Mi[3 * r], Rq[k]), dscale(Mi[3 * r + 1], Rq[3 + k])),
                                       dscale(Mi[3 * r + 2], Rq[6 + k]));
    }
}

/* rnea_dual and rnea_real: controller/_rnea.h over duals and over doubles. */
#define RNEA_NAME rnea_dual
#define RNEA_T Dual
#define LIFT dd
#define ADD dadd
#define SUB dsub
#define SCALE dscale
#define CROSS dcross
#define MUL_RT dmul_rt
#define MUL_R dmul_r
#include "_rnea.h"
#undef RNEA_NAME
#undef RNEA_T
#undef LIFT
#undef ADD
#undef SUB
#undef SCALE
#undef CROSS
#undef MUL_RT
#undef MUL_R

#define RNEA_NAME rnea_real
#define RNEA_T double
#define LIFT(x) (x)
#define ADD(x, y) ((x) + (y))
#define SUB(x, y) ((x) - (y))
#define SCALE(k, x) ((k) * (x))
#define CROSS cross3
#define MUL_RT rmul_rt
#define MUL_R rmul_r
#include "_rnea.h"
#undef RNEA_NAME
#undef RNEA_T
#undef LIFT
#undef ADD
#undef SUB
#undef SCALE
#undef CROSS
#undef MUL_RT
#undef MUL_R

/* g(q), M(q) dq + g(q) and C(q, dq)^T dq of a chain into g, p, ct (n each): observer_terms' arithmetic. */
static void terms_core(const Chain *c, const double *q, const double *dq, double *g, double *p, double *ct)
{
    int n = c->n;
    double zero[NMAX] = {0};
    Dual qd[NMAX] = {{0}}, R[NMAX][9], t_m[NMAX];
    double Rr[NMAX][9], t_g[NMAX], t_c[NMAX];
    for (int k = 0; k < n; k++)
        qd[k] = (Dual){q[k], dq[k]};
    joint_rotations(c, qd, R);
    for (int i = 0; i < n; i++)
        for (int k = 0; k < 9; k++)
            Rr[i][k] = R[i][k].a;
    rnea_real(c, Rr, zero, zero, 1, t_g);  /* g(q) */
    rnea_dual(c, R, zero, dq, 0, t_m);     /* M dq, and dM/dt dq */
    rnea_real(c, Rr, dq, zero, 0, t_c);    /* C dq */
    for (int k = 0; k < n; k++) {
        g[k] = t_g[k];
        p[k] = t_m[k].a + t_g[k];
        ct[k] = t_m[k].b - t_c[k];
    }
}

/* observer_terms(chain, q, dq) -> (g, p, ct): what controller.current_force's momentum observer takes from the
   dynamics at (q, dq): g(q) (pinocchio's computeGeneralizedGravity), M(q) dq + g(q) (pinocchio's rnea(q, 0, dq)) and
   C(q, dq)^T dq (pinocchio's computeCoriolisMatrix, transposed, times dq), each n floats (lists). C^T dq = dM/dt dq -
   C dq (dM/dt = C + C^T): dM/dt dq is the derivative of M(q + e dq) dq along e (dual numbers), C dq the velocity
   terms of the RNEA without gravity. */
static PyObject *observer_terms(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "observer_terms takes 3 arguments (chain, q, dq)");
        return NULL;
    }
    Py_buffer cv;
    Chain c;
    if (get_chain(args[0], &cv, &c))
        return NULL;
    int n = c.n;
    double q[NMAX], dq[NMAX], g[NMAX], p[NMAX], ct[NMAX];
    PyObject *result = NULL;
    if (read_vec(args[1], q, n, "q") || read_vec(args[2], dq, n, "dq"))
        goto done;
    terms_core(&c, q, dq, g, p, ct);
    PyObject *gl = new_list(g, n), *pl = new_list(p, n), *cl = new_list(ct, n);
    if (gl != NULL && pl != NULL && cl != NULL)
        result = PyTuple_Pack(3, gl, pl, cl);
    Py_XDECREF(gl);
    Py_XDECREF(pl);
    Py_XDECREF(cl);
done:
    PyBuffer_Release(&cv);
    return result;
}

/* ---- the force from joint torques ------------------------------------------------------------------------------ */

/* The translational rows of a (6, n) float64 array J into Jr (n from its shape); -1 with ValueError when J is none. */
static int jacobian_rows(PyObject *obj, double (*Jr)[NMAX], int *n_out)
{
    Py_buffer Jv;
    if (PyObject_GetBuffer(obj, &Jv, PyBUF_RECORDS_RO) < 0)
        return -1;
    int n = Jv.ndim == 2 ? (int)Jv.shape[1] : 0;
    if (Jv.ndim != 2 || Jv.format == NULL || strcmp(Jv.format, "d") != 0 || Jv.shape[0] != 6 || n < 1 || n > NMAX) {
        PyBuffer_Release(&Jv);
        PyErr_SetString(PyExc_ValueError, "J must be a float64 array of shape (6, n)");
        return -1;
    }
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < n; k++)
            Jr[r][k] = *(const double *)((const char *)Jv.buf + r * Jv.strides[0] + k * Jv.strides[1]);
    PyBuffer_Release(&Jv);
    *n_out = n;
    return 0;
}

/* A = Jv Jv^T + lam2 I (Jv: the 3 rows J, n columns) by its cofactors: co (3x3) and det, A^-1 = co / det; 0 when
   A is singular (|det| <= 1e-300). Shared by damped_core and residual_core (the same operations in the same order). */
static int gram_cofactors(const double (*J)[NMAX], int n, double lam2, double co[3][3], double *det)
{
    double A[3][3];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            double t = 0.0;
            for (int k = 0; k < n; k++)
                t += J[r][k] * J[c][k];
            A[r][c] = t + (r == c ? lam2 : 0.0);
        }
    co[0][0] = A[1][1] * A[2][2] - A[1][2] * A[2][1];
    co[0][1] = A[0][2] * A[2][1] - A[0][1] * A[2][2];
    co[0][2] = A[0][1] * A[1][2] - A[0][2] * A[1][1];
    co[1][0] = A[1][2] * A[2][0] - A[1][0] * A[2][2];
    co[1][1] = A[0][0] * A[2][2] - A[0][2] * A[2][0];
    co[1][2] = A[0][2] * A[1][0] - A[0][0] * A[1][2];
    co[2][0] = A[1][0] * A[2][1] - A[1][1] * A[2][0];
    co[2][1] = A[0][1] * A[2][0] - A[0][0] * A[2][1];
    co[2][2] = A[0][0] * A[1][1] - A[0][1] * A[1][0];
    *det = A[0][0] * co[0][0] + A[0][1] * co[1][0] + A[0][2] * co[2][0];
    return fabs(*det) > 1e-300;
}

/* damped_force3's arithmetic: f[0..2] = (Jv Jv^T + lam2 I)^-1 Jv tau, f[3] the length of tau2's; 0 when singular. */
static int damped_core(const double (*J)[NMAX], int n, const double *tau, const double *tau2, double lam2, double *f)
{
    double b[3], b2[3], co[3][3], det;
    for (int r = 0; r < 3; r++) {
        b[r] = b2[r] = 0.0;
        for (int k = 0; k < n; k++) {
            b[r] += J[r][k] * tau[k];
            b2[r] += J[r][k] * tau2[k];
        }
    }
    if (!gram_cofactors(J, n, lam2, co, &det))
        return 0;
    double x[3];
    for (int r = 0; r < 3; r++) {
        f[r] = (co[r][0] * b[0] + co[r][1] * b[1] + co[r][2] * b[2]) / det;
        x[r] = (co[r][0] * b2[0] + co[r][1] * b2[1] + co[r][2] * b2[2]) / det;
    }
    f[3] = sqrt((x[0] * x[0] + x[1] * x[1]) + x[2] * x[2]);
    return 1;
}

/* damped_force3(J, tau, lam2[, tau2]) -> [f0, f1, f2] or None: (Jv Jv^T + lam2 I)^-1 Jv tau with Jv the translational
   rows of J (6, n) (controller.current_force._solve for the 3 task rows), by cofactors; None when the system is
   singular (the caller solves it with numpy). tau, tau2: n floats (list or float64 array). With tau2 the list has a
   fourth item: the length of tau2's solution, sqrt((x0 x0 + x1 x1) + x2 x2) (CurrentForce.blind_force_n's sum). */
static PyObject *damped_force3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 && nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "damped_force3 takes 3 or 4 arguments (J, tau, lam2[, tau2])");
        return NULL;
    }
    double J[3][NMAX], tau[NMAX], tau2[NMAX] = {0}, f[4];
    int n;
    if (jacobian_rows(args[0], J, &n))
        return NULL;
    double lam2 = PyFloat_AsDouble(args[2]);
    int second = nargs == 4;
    if ((lam2 == -1.0 && PyErr_Occurred()) || read_vec(args[1], tau, n, "tau")
        || (second && read_vec(args[3], tau2, n, "tau2")))
        return NULL;
    if (!damped_core((const double (*)[NMAX])J, n, tau, tau2, lam2, f))
        Py_RETURN_NONE;
    return new_list(f, second ? 4 : 3);
}

/* current_force(chain, q, dq, current, J, lists, w, va, inv, gain, dt, moving, started, lam2, alpha, force)
   -> (detectable, (f0, f1, f2, blind_n) | None): controller.current_force.CurrentForce.update for the 3 task rows of
   a chain in one call, the same operations in the same order as its steps (observer_terms, observer_joints,
   damped_force3 with the band, the low-pass):
   - q, dq, current (n): float64 arrays; J (6, n) at q; lists: (k_pos, k_neg | None, offset | None, refl, coulomb,
     viscous, band, memory, play, d, anchor, blind, tau, integral, p0, r, v_f), lists of n floats (the last eight
     the observer's state, updated in place); k_neg None: the same k for both signs; offset None: no current offset;
   - w: the payload's weight (3 floats) or None; va, inv, gain, dt, moving, started: observer_joints' scalars;
   - lam2: lambda^2 of the damped pseudo-inverse; alpha: the low-pass gain; force: the last estimate (3 floats).
   The second item is the new estimate and the band's force, or None when the damped system is singular (the state
   is then updated; the caller solves for r itself). */
static PyObject *current_force(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    enum { LISTS = 17 };
    if (nargs != 16) {
        PyErr_SetString(PyExc_TypeError, "current_force takes 16 arguments");
        return NULL;
    }
    PyObject *lists = args[5];
    if (!PyTuple_Check(lists) || PyTuple_GET_SIZE(lists) != LISTS) {
        PyErr_SetString(PyExc_ValueError, "lists must be a tuple of 17 lists (see controller._chain.current_force)");
        return NULL;
    }
    Py_buffer cv;
    Chain c;
    if (get_chain(args[0], &cv, &c))
        return NULL;
    Py_ssize_t n = c.n;
    double a[O_VF + 1][NMAX], Jr[3][NMAX], k_neg[NMAX], offset[NMAX], force[3], w[3] = {0.0, 0.0, 0.0};
    double va, inv, gain, dt, moving, lam2, alpha;
    int nj = 0, started = PyObject_IsTrue(args[12]);
    PyObject *item = NULL, *k_neg_l = PyTuple_GET_ITEM(lists, 1), *offset_l = PyTuple_GET_ITEM(lists, 2);
    int payload = args[6] != Py_None;
    int ok = started >= 0 && read_vec(args[1], a[O_Q], n, "q") == 0 && read_vec(args[2], a[O_DQ], n, "dq") == 0
             && read_vec(args[3], a[O_CUR], n, "current") == 0 && jacobian_rows(args[4], Jr, &nj) == 0
             && read_list(PyTuple_GET_ITEM(lists, 0), a[O_K], n, "k_pos") == 0
             && (k_neg_l == Py_None || read_list(k_neg_l, k_neg, n, "k_neg") == 0)
             && (offset_l == Py_None || read_list(offset_l, offset, n, "offset") == 0)
             && (!payload || read_list(args[6], w, 3, "w") == 0) && get_double(args[7], &va) == 0
             && get_double(args[8], &inv) == 0 && get_double(args[9], &gain) == 0 && get_double(args[10], &dt) == 0
             && get_double(args[11], &moving) == 0 && get_double(args[13], &lam2) == 0
             && get_double(args[14], &alpha) == 0 && read_vec(args[15], force, 3, "force") == 0;
    static const char *names[] = {"refl", "coulomb", "viscous", "band", "memory", "play", "d", "anchor", "blind",
                                  "tau", "integral", "p0", "r", "v_f"};
    for (int j = O_REFL; ok && j <= O_VF; j++)
        ok = read_list(PyTuple_GET_ITEM(lists, 3 + (j - O_REFL)), a[j], n, names[j - O_REFL]) == 0;
    if (ok && nj != n) {
        PyErr_SetString(PyExc_ValueError, "J's columns differ from the chain's joints");
        ok = 0;
    }
    if (!ok)
        goto done;
    for (Py_ssize_t i = 0; i < n; i++) { /* the current without its offset, and k by its sign (CurrentForce.update) */
        if (offset_l != Py_None)
            a[O_CUR][i] = a[O_CUR][i] - offset[i];
        if (k_neg_l != Py_None && !(a[O_CUR][i] >= 0.0))
            a[O_K][i] = k_neg[i];
    }
    terms_core(&c, a[O_Q], a[O_DQ], a[O_G], a[O_P], a[O_CT]);
    if (payload)
        for (Py_ssize_t i = 0; i < n; i++)
            a[O_JX][i] = Jr[0][i], a[O_JY][i] = Jr[1][i], a[O_JZ][i] = Jr[2][i];
    int detectable;
    if (observer_core(n, a, payload, w[0], w[1], w[2], va, inv, gain, dt, moving, started, &detectable))
        goto done;
    for (int j = O_D; j <= O_VF; j++)
        if (write_list(PyTuple_GET_ITEM(lists, 3 + (j - O_REFL)), a[j], n))
            goto done;
    double f[4];
    PyObject *solved;
    if (damped_core((const double (*)[NMAX])Jr, (int)n, a[O_R], a[O_BLIND], lam2, f)) {
        for (int k = 0; k < 3; k++)
            f[k] = force[k] + alpha * (f[k] - force[k]); /* CurrentForce._filtered */
        solved = new_list(f, 4);
        if (solved == NULL)
            goto done;
    } else {
        solved = Py_NewRef(Py_None);
    }
    item = Py_BuildValue("(NN)", PyBool_FromLong(detectable), solved);
done:
    PyBuffer_Release(&cv);
    return item;
}

/* sensor_force(R, wrench, bias, weight, force, alpha) -> bytes of 3 doubles: controller.force.SensorForce.update past
   its tare, the same operations in the same order: x = wrench[:3] - bias, y += alpha ((R x - weight) - y) per axis.
   R (3, 3) and wrench (6,) float64 arrays, bias and weight lists of 3 floats, force (3): the last estimate. */
static PyObject *sensor_force(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "sensor_force takes 6 arguments (R, wrench, bias, weight, force, alpha)");
        return NULL;
    }
    Py_buffer Rv;
    if (PyObject_GetBuffer(args[0], &Rv, PyBUF_RECORDS_RO) < 0)
        return NULL;
    double R[3][3], f[6], b[3], w[3], y[3], alpha;
    int ok = Rv.ndim == 2 && Rv.format != NULL && strcmp(Rv.format, "d") == 0 && Rv.shape[0] == 3 && Rv.shape[1] == 3;
    for (int r = 0; ok && r < 3; r++)
        for (int c = 0; c < 3; c++)
            R[r][c] = *(const double *)((const char *)Rv.buf + r * Rv.strides[0] + c * Rv.strides[1]);
    PyBuffer_Release(&Rv);
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "R must be a float64 array of shape (3, 3)");
        return NULL;
    }
    if (read_vec(args[1], f, 6, "wrench") || read_vec(args[2], b, 3, "bias") || read_vec(args[3], w, 3, "weight")
        || read_vec(args[4], y, 3, "force") || get_double(args[5], &alpha))
        return NULL;
    double x0 = f[0] - b[0], x1 = f[1] - b[1], x2 = f[2] - b[2];
    for (int r = 0; r < 3; r++)
        y[r] += alpha * (((R[r][0] * x0 + R[r][1] * x1 + R[r][2] * x2) - w[r]) - y[r]);
    return PyBytes_FromStringAndSize((const char *)y, sizeof y);
}

/* state_usable(q, dq, current, wrench, nq, t_s) -> bool: controller.safety.state_problem's test of a usable state past
   its type checks: q, dq, current 1-D float64 arrays of nq values, wrench None or one of 6, each with a finite sum of
   squares (NaN and inf propagate through it, as through a @ a), and t_s finite. */
static PyObject *state_usable(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "state_usable takes 6 arguments (q, dq, current, wrench, nq, t_s)");
        return NULL;
    }
    Py_ssize_t nq = PyLong_AsSsize_t(args[4]);
    double t_s;
    if ((nq == -1 && PyErr_Occurred()) || get_double(args[5], &t_s))
        return NULL;
    int usable = isfinite(t_s);
    for (int k = 0; usable && k < 4; k++) {
        if (args[k] == Py_None && k == 3)
            continue;
        Py_buffer v;
        if (PyObject_GetBuffer(args[k], &v, PyBUF_RECORDS_RO) < 0) {
            PyErr_Clear(); /* not an array: not usable (the caller says why) */
            usable = 0;
            break;
        }
        usable = v.ndim == 1 && v.format != NULL && strcmp(v.format, "d") == 0 && v.shape[0] == (k == 3 ? 6 : nq);
        double t = 0.0;
        for (Py_ssize_t i = 0; usable && i < v.shape[0]; i++) {
            double x = *(const double *)((const char *)v.buf + i * v.strides[0]);
            t += x * x;
        }
        PyBuffer_Release(&v);
        usable = usable && isfinite(t);
    }
    return PyBool_FromLong(usable);
}

/* ---- whole-arm contact (controller.collision) ----------------------------------------------------------------- */

static PyObject *new_tuple(const double *x, Py_ssize_t n)
{
    PyObject *t = PyTuple_New(n);
    for (Py_ssize_t i = 0; t != NULL && i < n; i++) {
        PyObject *v = PyFloat_FromDouble(x[i]);
        if (v == NULL) {
            Py_CLEAR(t);
            break;
        }
        PyTuple_SET_ITEM(t, i, v);
    }
    return t;
}

/* collision_residual's arithmetic (controller.collision.residual_reference, statement for statement): res, thr (n);
   the index of the most distal joint with |res| > thr, or -1; -2 when the damped system is singular. */
static int residual_core(const double (*J)[NMAX], int n, const double *tau, const double *blind, const double *f,
                         double lam2, double margin, double floor_nm, const double *override, double *filt,
                         double alpha, double *res, double *thr)
{
    if (f != NULL) {
        for (int i = 0; i < n; i++) {
            res[i] = tau[i] - ((J[0][i] * f[0] + J[1][i] * f[1]) + J[2][i] * f[2]);
            double b = margin * blind[i];
            thr[i] = b > floor_nm ? b : floor_nm;
        }
    } else {
        double co[3][3], det;
        if (!gram_cofactors(J, n, lam2, co, &det))
            return -2;
        double G[3][NMAX]; /* (Jv Jv^T + lam2 I)^-1 Jv */
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < n; k++)
                G[r][k] = ((co[r][0] * J[0][k] + co[r][1] * J[1][k]) + co[r][2] * J[2][k]) / det;
        for (int i = 0; i < n; i++) {
            double x = 0.0, bi = 0.0;
            for (int j = 0; j < n; j++) {
                double h = (J[0][i] * G[0][j] + J[1][i] * G[1][j]) + J[2][i] * G[2][j];
                double pij = (i == j ? 1.0 : 0.0) - h;
                x += h * tau[j];
                bi += (pij >= 0.0 ? pij : -pij) * blind[j];
            }
            res[i] = tau[i] - x;
            double b = margin * bi;
            thr[i] = b > floor_nm ? b : floor_nm;
        }
    }
    int hit = -1;
    for (int i = 0; i < n; i++) {
        res[i] = filt[i] = filt[i] + alpha * (res[i] - filt[i]);
        if (override != NULL)
            thr[i] = override[i];
        double m = res[i] >= 0.0 ? res[i] : -res[i];
        if (m > thr[i])
            hit = i;
    }
    return hit;
}

/* collision_residual(J, tau, blind, f, lam2, margin, floor, override, filt, alpha) -> (residual, threshold, hit) | None: the
   external joint torque no hand force explains and each joint's threshold (tuples of n floats) and the most distal
   joint over its threshold (-1: none). J (6, n); tau, blind: n floats (the observer's estimate and its friction band);
   f: the hand's force (3 floats, base axes), residual tau - Jv^T f and threshold margin blind; or None, residual the
   part of tau outside the range of Jv^T, (I - Jv^T (Jv Jv^T + lam2 I)^-1 Jv) tau, and threshold margin |P| blind
   (the band through the same projection); thresholds at least floor; override (n floats or None) replaces them.
   The residual is low-passed: filt (a list of n floats, updated in place) += alpha (residual - filt).
   None when the damped system is singular (filt unchanged). */
static PyObject *collision_residual(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "collision_residual takes 10 arguments");
        return NULL;
    }
    double J[3][NMAX], tau[NMAX], blind[NMAX], f[3], over[NMAX], res[NMAX], thr[NMAX], filt[NMAX];
    int n;
    if (jacobian_rows(args[0], J, &n) || read_vec(args[1], tau, n, "tau") || read_vec(args[2], blind, n, "blind"))
        return NULL;
    int with_f = args[3] != Py_None, with_over = args[7] != Py_None;
    if ((with_f && read_vec(args[3], f, 3, "f")) || (with_over && read_vec(args[7], over, n, "override")))
        return NULL;
    double lam2 = PyFloat_AsDouble(args[4]), margin = PyFloat_AsDouble(args[5]), floor_nm = PyFloat_AsDouble(args[6]);
    double alpha = PyFloat_AsDouble(args[9]);
    if (PyErr_Occurred() || read_list(args[8], filt, n, "filt"))
        return NULL;
    int hit = residual_core((const double (*)[NMAX])J, n, tau, blind, with_f ? f : NULL, lam2, margin, floor_nm,
                            with_over ? over : NULL, filt, alpha, res, thr);
    if (hit == -2)
        Py_RETURN_NONE;
    if (write_list(args[8], filt, n))
        return NULL;
    PyObject *rt = new_tuple(res, n), *tt = rt == NULL ? NULL : new_tuple(thr, n);
    if (tt == NULL) {
        Py_XDECREF(rt);
        return NULL;
    }
    return Py_BuildValue("(NNi)", rt, tt, hit);
}

static PyMethodDef methods[] = {
    {"fk", (PyCFunction)(void (*)(void))fk, METH_FASTCALL, "Position, Jacobian and orientation of a chain at q."},
    {"within", (PyCFunction)(void (*)(void))within, METH_FASTCALL, "Whether every value lies within its bounds."},
    {"sensor_force", (PyCFunction)(void (*)(void))sensor_force, METH_FASTCALL,
     "One low-passed update of the force from the wrist sensor (SensorForce.update)."},
    {"dls3", (PyCFunction)(void (*)(void))dls3, METH_FASTCALL, "The controller's DLS iteration (3-row task)."},
    {"reach3", (PyCFunction)(void (*)(void))reach3, METH_FASTCALL, "IK bounds, the DLS iteration, joint speed limit."},
    {"state_usable", (PyCFunction)(void (*)(void))state_usable, METH_FASTCALL,
     "Whether a state's arrays have their shapes and finite values."},
    {"observer_terms", (PyCFunction)(void (*)(void))observer_terms, METH_FASTCALL,
     "g(q), M(q) dq + g(q) and C(q, dq)^T dq of a chain."},
    {"damped_force3", (PyCFunction)(void (*)(void))damped_force3, METH_FASTCALL,
     "The damped pseudo-inverse force from joint torques."},
    {"collision_residual", (PyCFunction)(void (*)(void))collision_residual, METH_FASTCALL,
     "The external joint torque no hand force explains, the thresholds, the joint over one."},
    {"current_force", (PyCFunction)(void (*)(void))current_force, METH_FASTCALL,
     "One update of the force from motor currents (CurrentForce.update) for a chain's 3 task rows."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_chain", "Serial-chain kinematics, IK and force solve.",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__chain(void) { return PyModule_Create(&module); }
