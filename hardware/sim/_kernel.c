/* The simulated arm's per-sub-step arithmetic in C: hardware.sim._kernel (built by setuptools at install).

   The law lives in Python: hardware/sim/drive_period.py (DrivePeriod.update: one drive loop update) and
   hardware/sim/dynamics_period.py (DynamicsPeriod.step: friction, hard stops, ABA, integration, bristles), whose
   reference implementations (update_reference, step_reference) tests/test_tick_kernel_sim.py compares with these
   functions bit for bit. Each statement here is the Python statement of the same name, the same IEEE operations
   in the same order (built with -ffp-contract=off and without -ffast-math: no fused multiply-add, no
   reassociation); exp and rint are the C library's, as Python's math.exp and numpy's rint on this platform.
   The state stays in the Python lists of floats the periods hold (updated in place), so nothing else changes.
*/
#include "pyfloats.h"
#include <math.h>

#define NMAX 16
#define RINT_SHIFT 6755399441055744.0 /* 1.5 * 2**52 */
#define RINT_MAX 2251799813685248.0   /* 2**51 */
#define EXP_ZERO_ABOVE 746.0          /* hardware.sim.dynamics_period.EXP_ZERO_ABOVE */
#define DRIVE_COLUMNS 15              /* hardware.sim.drive.DriveBank.loop_constants, per joint */
#define JOINT_COLUMNS 12              /* hardware.sim.dynamics.RigidArm.constants, per joint */
#define SETPOINT_COLUMNS 7             /* hardware.sim.drive.DriveBank.setpoint_constants, per joint */

/* np.rint of one double, bit for bit (hardware.sim.scalar.rint): ties to even, a zero result keeps x's sign. */
static inline double rint_np(double x)
{
    if (-RINT_MAX < x && x < RINT_MAX) {
        double r = (x + RINT_SHIFT) - RINT_SHIFT;
        return r != 0.0 ? r : 0.0 * x;
    }
    return rint(x);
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

/* The world's torques added to tau by the callable contact(tau, t, q) (period's argument) on the list q_list
   (filled with q first) and a list of tau, read back into tau. */
static int call_contact(PyObject *contact, double *tau, Py_ssize_t n, double t_s, PyObject *q_list, const double *q)
{
    PyObject *tl = new_list(tau, n), *t = PyFloat_FromDouble(t_s), *got = NULL;
    if (tl != NULL && t != NULL && write_list(q_list, q, n) == 0) {
        PyObject *cargs[3] = {tl, t, q_list};
        got = PyObject_Vectorcall(contact, cargs, 3, NULL);
    }
    Py_XDECREF(got);
    Py_XDECREF(t);
    if (got == NULL || read_list(tl, tau, n, "tau")) {
        Py_XDECREF(tl);
        return -1;
    }
    Py_DECREF(tl);
    return 0;
}

/* The drives' state of one period, as doubles (DrivePeriod's lists). */
typedef struct {
    const double *C; /* DRIVE_COLUMNS per joint */
    Py_ssize_t n;
    double rs[NMAX], dr[NMAX], ff[NMAX], integ[NMAX], i2t[NMAX], limit[NMAX];
    int folded[NMAX], any_fold, limit_changed;
} Drives;

/* DrivePeriod.update_reference on doubles: tau, current, error, enc (n each) out. */
static void drive_core(Drives *d, const double *q, const double *v, double frac, double dt, double *tau,
                       double *current, double *error, double *enc)
{
    for (Py_ssize_t i = 0; i < d->n; i++) {
        const double *c = d->C + i * DRIVE_COLUMNS;
        const double cpr = c[0], rpc = c[1], db = c[2], kp = c[3], ki = c[4], kd = c[5], ls = c[6], icb = c[7];
        const double tpa = c[8], r2 = c[9], budget = c[10], half = c[11], rated = c[12], peak = c[13], free_ = c[14];
        double vi = v[i];
        double q_enc = enc[i] = rint_np(q[i] * cpr) * rpc;
        double e = d->rs[i] + d->dr[i] * frac;
        e -= q_enc;
        double m = e < -db ? -db : e;
        m = m > db ? db : m;
        double ig = d->integ[i] + (e - m) * dt;
        double cur = kp * e;
        cur += ki * ig;
        cur -= kd * vi;
        cur += d->ff[i];
        double lim = d->limit[i], hi, lo;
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
        double heat = d->i2t[i] + (cl * cl - r2) * dt;
        heat = d->i2t[i] = heat < 0.0 ? 0.0 : heat;
        int was = d->folded[i];
        int fold = was ? heat > half : heat >= budget;
        if (fold != was) {
            d->folded[i] = fold;
            d->limit[i] = fold ? rated : peak;
            d->any_fold = d->limit_changed = 1;
        }
        if (cl == cur)
            d->integ[i] = ig;
        tau[i] = tpa * cl;
        current[i] = cl;
        error[i] = e;
    }
}

/* Drives from (constants, ref_start, dref, ff_a, integ, i2t, folded, limit_a) at args[0..7]. */
static int drives_in(Drives *d, PyObject *const *args)
{
    d->C = constants(args[0], DRIVE_COLUMNS, &d->n);
    if (d->C == NULL)
        return -1;
    Py_ssize_t n = d->n;
    if (read_list(args[1], d->rs, n, "ref_start") || read_list(args[2], d->dr, n, "dref")
        || read_list(args[3], d->ff, n, "ff_a") || read_list(args[4], d->integ, n, "integ")
        || read_list(args[5], d->i2t, n, "i2t") || read_list(args[7], d->limit, n, "limit_a"))
        return -1;
    PyObject *folded = args[6];
    if (!PyList_Check(folded) || PyList_GET_SIZE(folded) != n) {
        PyErr_SetString(PyExc_ValueError, "folded must be a list of bools");
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        int f = PyObject_IsTrue(PyList_GET_ITEM(folded, i));
        if (f < 0)
            return -1;
        d->folded[i] = f;
    }
    d->any_fold = d->limit_changed = 0;
    return 0;
}

/* integ, i2t (and folded, limit_a where they changed) back into the lists at args[4..7]. */
static int drives_out(Drives *d, PyObject *const *args)
{
    Py_ssize_t n = d->n;
    if (write_list(args[4], d->integ, n) || write_list(args[5], d->i2t, n))
        return -1;
    if (d->limit_changed) {
        if (write_list(args[7], d->limit, n))
            return -1;
        for (Py_ssize_t i = 0; i < n; i++) {
            PyObject *old = PyList_GET_ITEM(args[6], i);
            PyList_SET_ITEM(args[6], i, PyBool_FromLong(d->folded[i]));
            Py_DECREF(old);
        }
    }
    return 0;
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
    Drives d;
    double q[NMAX], v[NMAX], frac, dt;
    if (drives_in(&d, args) || read_list(args[8], q, d.n, "q") || read_list(args[9], v, d.n, "v")
        || get_double(args[10], &frac) || get_double(args[11], &dt))
        return NULL;
    double tau[NMAX], current[NMAX], error[NMAX], enc[NMAX];
    drive_core(&d, q, v, frac, dt, tau, current, error, enc);
    if (drives_out(&d, args))
        return NULL;
    Py_ssize_t n = d.n;
    PyObject *t = new_list(tau, n), *cu = new_list(current, n), *er = new_list(error, n), *en = new_list(enc, n);
    if (t == NULL || cu == NULL || er == NULL || en == NULL) {
        Py_XDECREF(t);
        Py_XDECREF(cu);
        Py_XDECREF(er);
        Py_XDECREF(en);
        return NULL;
    }
    return Py_BuildValue("(NNNNN)", t, cu, er, en, PyBool_FromLong(d.any_fold));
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

#include "_aba.h" /* chain_aba, aba_py, hand_py, position_py: after read_buffer, which they use */

/* The joints' state of one period, as doubles (DynamicsPeriod's lists), and what ABA needs. */
typedef struct {
    const double *C; /* JOINT_COLUMNS per joint */
    Py_ssize_t n;
    double q[NMAX], v[NMAX], z[NMAX], stop_nm[NMAX], relax[NMAX], fr[NMAX];
    int have_relax, friction, stops, stop_changed;
    PyObject *aba, *aba_args[5], *state; /* aba(*aba_args): RigidArm.aba_call, tau_buffer last; state: q, v first */
    Chain chain; /* chain.n > 0: aba is this module's (hardware.sim.rigid_calls), run as chain_aba directly */
} Joints;

/* The chain behind one of this module's calls (aba, hand) with its arguments: chain->n = 0 when fn is another
   callable. The chain array is held by the caller's arguments for the whole kernel call, so its pointer outlives
   the buffer view released here. */
static int direct_chain(PyObject *fn, PyCFunction own, PyObject *chain_arg, Chain *chain)
{
    chain->n = 0;
    if (!PyCFunction_Check(fn) || PyCFunction_GET_FUNCTION(fn) != own)
        return 0;
    Py_buffer view;
    if (get_chain(chain_arg, &view, chain))
        return -1;
    PyBuffer_Release(&view);
    return 0;
}

/* v += a dt, then q += v dt. */
static void integrate(Joints *j, const double *acc, double dt)
{
    for (Py_ssize_t i = 0; i < j->n; i++) {
        double vi = j->v[i] = j->v[i] + acc[i] * dt;
        j->q[i] += vi * dt;
    }
}

/* DynamicsPeriod.step_reference on doubles (q, v, z, stop_nm, relax, fr in place). */
static int dyn_core(Joints *j, const double *tau_in, double dt)
{
    Py_ssize_t n = j->n;
    const double *C = j->C;
    double tau[NMAX];
    for (Py_ssize_t i = 0; i < n; i++)
        tau[i] = tau_in[i];
    if (j->friction) {
        if (!j->have_relax && relaxation(C, j->v, j->relax, n))
            return -1;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *c = C + i * JOINT_COLUMNS;
            double f = c[1] * j->z[i];
            f += c[4] * j->v[i];
            f -= c[5] * j->relax[i] * j->z[i];
            j->fr[i] = f;
            tau[i] = tau_in[i] - f;
        }
    }
    if (j->stops) { /* DynamicsPeriod._stops */
        double over[NMAX];
        int beyond = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *c = C + i * JOINT_COLUMNS;
            double lo = j->q[i] - c[6], hi = j->q[i] - c[7];
            double o = lo > 0.0 ? 0.0 : lo;
            o += hi < 0.0 ? 0.0 : hi;
            over[i] = o;
            if (o)
                beyond = 1;
        }
        if (!beyond) { /* stop_nm = [0.0] * n when stop_nm != [0.0] * n: signed zeros kept when all are zero */
            int any = 0;
            for (Py_ssize_t i = 0; i < n; i++)
                any |= j->stop_nm[i] != 0.0;
            if (any) {
                j->stop_changed = 1;
                for (Py_ssize_t i = 0; i < n; i++)
                    j->stop_nm[i] = 0.0;
            }
        } else {
            j->stop_changed = 1;
            for (Py_ssize_t i = 0; i < n; i++) {
                const double *c = C + i * JOINT_COLUMNS;
                double o = over[i];
                double push = -c[8] * o - c[9] * j->v[i] * (o != 0.0 ? 1.0 : 0.0);
                double s;
                if (o < 0.0)
                    s = j->stop_nm[i] = push < 0.0 ? 0.0 : push;
                else
                    s = j->stop_nm[i] = push > 0.0 ? 0.0 : push;
                tau[i] = tau[i] + s;
            }
        }
    }
    Py_buffer sb;
    if (j->chain.n > 0) {
        double acc[NMAX];
        if (chain_aba(&j->chain, j->q, j->v, tau, acc))
            return -1;
        integrate(j, acc, dt);
    } else { /* the call reads the torques from its tau_buffer */
        Py_buffer tb, ab;
        if (read_buffer(j->aba_args[4], &tb, n, 1, "tau_buffer"))
            return -1;
        memcpy(tb.buf, tau, (size_t)n * sizeof(double));
        PyBuffer_Release(&tb);
        PyObject *a = PyObject_Vectorcall(j->aba, j->aba_args, 5, NULL);
        if (a == NULL)
            return -1;
        if (read_buffer(a, &ab, n, 0, "aba's result")) {
            Py_DECREF(a);
            return -1;
        }
        integrate(j, (const double *)ab.buf, dt);
        PyBuffer_Release(&ab);
        Py_DECREF(a);
    }
    if (read_buffer(j->state, &sb, 2 * n, 1, "state"))
        return -1;
    memcpy(sb.buf, j->q, (size_t)n * sizeof(double));
    memcpy((double *)sb.buf + n, j->v, (size_t)n * sizeof(double));
    PyBuffer_Release(&sb);
    if (j->friction) {
        if (relaxation(C, j->v, j->relax, n))
            return -1;
        j->have_relax = 1;
        for (Py_ssize_t i = 0; i < n; i++) {
            double den = 1.0 + dt * j->relax[i];
            if (den == 0.0) {
                PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
                return -1;
            }
            j->z[i] = (j->z[i] + j->v[i] * dt) / den;
        }
    } else {
        j->have_relax = 0;
    }
    return 0;
}

/* Joints from (constants, q, v, z, stop_nm, relax, friction, stops, aba and its 5 arguments (RigidArm.aba_call),
   state) at args[0..14]. */
static int joints_in(Joints *j, PyObject *const *args)
{
    j->C = constants(args[0], JOINT_COLUMNS, &j->n);
    if (j->C == NULL)
        return -1;
    Py_ssize_t n = j->n;
    j->friction = PyObject_IsTrue(args[6]);
    j->stops = PyObject_IsTrue(args[7]);
    if (j->friction < 0 || j->stops < 0 || read_list(args[1], j->q, n, "q") || read_list(args[2], j->v, n, "v")
        || read_list(args[3], j->z, n, "z") || read_list(args[4], j->stop_nm, n, "stop_nm"))
        return -1;
    j->have_relax = args[5] != Py_None;
    if (j->have_relax && read_list(args[5], j->relax, n, "relax"))
        return -1;
    j->aba = args[8];
    for (int k = 0; k < 5; k++)
        j->aba_args[k] = args[9 + k];
    j->state = args[14];
    j->stop_changed = 0;
    if (direct_chain(j->aba, (PyCFunction)(void (*)(void))aba_py, args[9], &j->chain))
        return -1;
    if (j->chain.n > 0 && j->chain.n != n) {
        PyErr_SetString(PyExc_ValueError, "the chain's joints differ from the constants'");
        return -1;
    }
    return 0;
}

/* q, v, z back into the lists at args[1..3]; (friction_nm | None, stop_nm | None, relax | None) out. */
static PyObject *joints_out(Joints *j, PyObject *const *args)
{
    Py_ssize_t n = j->n;
    if (write_list(args[1], j->q, n) || write_list(args[2], j->v, n) || (j->friction && write_list(args[3], j->z, n)))
        return NULL;
    PyObject *fr_out = j->friction ? new_list(j->fr, n) : Py_NewRef(Py_None);
    PyObject *stop_out = j->stop_changed ? new_list(j->stop_nm, n) : Py_NewRef(Py_None);
    PyObject *relax_out = j->have_relax ? new_list(j->relax, n) : Py_NewRef(Py_None);
    if (fr_out == NULL || stop_out == NULL || relax_out == NULL) {
        Py_XDECREF(fr_out);
        Py_XDECREF(stop_out);
        Py_XDECREF(relax_out);
        return NULL;
    }
    return Py_BuildValue("(NNN)", fr_out, stop_out, relax_out);
}

/* dynamics_step(constants, q, v, z, stop_nm, relax, friction, stops, aba and its 5 arguments
                 (RigidArm.aba_call), state, tau_nm, dt) -> (friction_nm | None, stop_nm | None, relax | None):
   DynamicsPeriod.step_reference; q, v, z in place; the new friction and stop torques where they changed (None:
   keep), the relaxation rate at the new v (None without friction). q, v also go to state's first 2n floats (the
   arrays pinocchio's calls read), the torques to tau_buffer when ABA is a Python call. */
static PyObject *dynamics_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 17) {
        PyErr_SetString(PyExc_TypeError, "dynamics_step takes 17 arguments");
        return NULL;
    }
    Joints j;
    double tau[NMAX], dt;
    if (joints_in(&j, args) || read_list(args[15], tau, j.n, "tau_nm") || get_double(args[16], &dt))
        return NULL;
    if (dyn_core(&j, tau, dt))
        return NULL;
    return joints_out(&j, args);
}

/* A period's per-joint outputs as new lists, in out[0..5]: current, error, enc, mean, velocity, now (-1 and none made
   on failure). */
static int period_lists(Py_ssize_t n, const double *current, const double *error, const double *enc,
                        const double *mean, const double *velocity, const double *now, PyObject **out)
{
    const double *rows[6] = {current, error, enc, mean, velocity, now};
    for (int r = 0; r < 6; r++) {
        out[r] = new_list(rows[r], n);
        if (out[r] == NULL) {
            while (r > 0)
                Py_DECREF(out[--r]);
            return -1;
        }
    }
    return 0;
}

/* The encoder positions of q (DriveBank.encoder_floats). */
static void encoder_core(const Drives *d, const double *q, double *out)
{
    for (Py_ssize_t i = 0; i < d->n; i++) {
        const double *c = d->C + i * DRIVE_COLUMNS;
        out[i] = rint_np(q[i] * c[0]) * c[1];
    }
}

/* DrivePeriod.new_setpoint on doubles: from ref, v_ff (n each) and q_cmd, the period's ref_start, ref, dref, v_ff, tau_ff
   (out) and the drives' ff_a (d->ff). S: SETPOINT_COLUMNS per joint (DriveBank.setpoint_constants). */
static void setpoint_core(Drives *d, const double *S, const double *q_cmd, double period_s, double *ref,
                          double *v_ff, double *tau_ff)
{
    Py_ssize_t n = d->n;
    double v[NMAX];
    int limited = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *c = S + i * SETPOINT_COLUMNS;
        double x = q_cmd[i];
        x = x < c[0] ? c[0] : x;
        x = x > c[1] ? c[1] : x;
        double vi = v[i] = (x - ref[i]) / period_s;
        if ((vi > 0.0 ? vi : 0.0 - vi) >= c[2])
            limited = 1;
    }
    if (limited) { /* DrivePeriod._limit_speed */
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *c = S + i * SETPOINT_COLUMNS;
            double ms = c[2], dv = c[3] * period_s, vi = v[i];
            int lim = (vi > 0.0 ? vi : 0.0 - vi) >= ms;
            vi = vi < -ms ? -ms : vi;
            vi = vi > ms ? ms : vi;
            if (lim) {
                double lo = v_ff[i] - dv, hi = v_ff[i] + dv;
                vi = vi < lo ? lo : vi;
                vi = vi > hi ? hi : vi;
            }
            v[i] = vi;
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *c = S + i * SETPOINT_COLUMNS;
        double vi = v[i];
        double step = vi * period_s;
        d->rs[i] = ref[i];
        ref[i] = ref[i] + step;
        d->dr[i] = step;
        double tf = tau_ff[i] = c[4] * ((vi - v_ff[i]) / period_s);
        d->ff[i] = (c[5] * vi + tf) * c[6];
        v_ff[i] = vi;
    }
}

/* The push-only world of ArmPhysics._add_contact in C: spec = (fixed, hand) with fixed = ((fx, fy, fz, start_s, end_s)
   packed, the Jacobian's call: RigidArm.jacobian_call, a function and its 5 arguments, the second the q array) and
   hand = ArmPhysics._hand_at (q list, position list, J array (3, n)). */
typedef struct {
    double f[3], start, end;
    PyObject *at_q, *at_J, *jac, *jac_args[5];
    Chain chain; /* chain.n > 0: jac is this module's hand (hardware.sim.rigid_calls), run as chain_fk directly */
} Push;

static int push_in(Push *p, PyObject *spec)
{
    PyObject *fixed = PyTuple_Check(spec) && PyTuple_GET_SIZE(spec) == 2 ? PyTuple_GET_ITEM(spec, 0) : NULL;
    PyObject *hand = fixed != NULL ? PyTuple_GET_ITEM(spec, 1) : NULL;
    if (fixed == NULL || !PyTuple_Check(fixed) || PyTuple_GET_SIZE(fixed) != 7 || !PyTuple_Check(hand)
        || PyTuple_GET_SIZE(hand) != 3 || !PyBytes_Check(PyTuple_GET_ITEM(fixed, 0))
        || PyBytes_GET_SIZE(PyTuple_GET_ITEM(fixed, 0)) != 5 * sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "push must be ((5 packed doubles, jacobian, 5 arguments), (q, p, J))");
        return -1;
    }
    const double *x = (const double *)PyBytes_AS_STRING(PyTuple_GET_ITEM(fixed, 0));
    for (int k = 0; k < 3; k++)
        p->f[k] = x[k];
    p->start = x[3];
    p->end = x[4];
    p->jac = PyTuple_GET_ITEM(fixed, 1);
    for (int k = 0; k < 5; k++)
        p->jac_args[k] = PyTuple_GET_ITEM(fixed, 2 + k);
    p->at_q = PyTuple_GET_ITEM(hand, 0);
    p->at_J = PyTuple_GET_ITEM(hand, 2);
    return direct_chain(p->jac, (PyCFunction)(void (*)(void))hand_py, p->jac_args[0], &p->chain);
}

/* tau += J^T (tx, ty, tz) over J's first 3 rows of n (row-major). */
static void add_push_torque(const double *J, Py_ssize_t n, double tx, double ty, double tz, double *tau)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        double s = J[i] * tx;
        s += J[n + i] * ty;
        s += J[2 * n + i] * tz;
        tau[i] += s;
    }
}

/* tau += J^T f of the push at time t (WorldForces.contact with a push alone, then ArmPhysics._add_contact): nothing
   when the push does not act or is zero; J the cached hand's when q is the cache's q, else computed (the q array is
   the joints' present state). J^T f summed over the 3 rows in order, as numpy's matmul does for this layout. */
static int push_core(Push *p, const double *q, Py_ssize_t n, double t, double *tau)
{
    if (!(p->start <= t && t < p->end))
        return 0;
    double tx = 0.0 + p->f[0], ty = 0.0 + p->f[1], tz = 0.0 + p->f[2];
    if (tx == 0.0 && ty == 0.0 && tz == 0.0)
        return 0;
    int cached = PyList_Check(p->at_q) && PyList_GET_SIZE(p->at_q) == n;
    for (Py_ssize_t i = 0; cached && i < n; i++) {
        PyObject *item = PyList_GET_ITEM(p->at_q, i);
        cached = PyFloat_CheckExact(item) && PyFloat_AS_DOUBLE(item) == q[i];
    }
    if (!cached && p->chain.n == n) { /* the compiled hand: its Jacobian here, nothing called */
        double J6[6 * NMAX], pos[3];
        chain_fk(&p->chain, q, pos, J6, NULL);
        add_push_torque(J6, n, tx, ty, tz, tau);
        return 0;
    }
    PyObject *J = NULL;
    if (cached) {
        J = Py_NewRef(p->at_J);
    } else {
        J = PyObject_Vectorcall(p->jac, p->jac_args, 5, NULL);
        if (J == NULL)
            return -1;
    }
    Py_buffer jb;
    if (read_buffer(J, &jb, 3 * n, 0, "the hand's Jacobian")) {
        Py_DECREF(J);
        return -1;
    }
    add_push_torque((const double *)jb.buf, n, tx, ty, tz, tau); /* the first 3 rows (of 3, or of 6 when computed) */
    PyBuffer_Release(&jb);
    Py_DECREF(J);
    return 0;
}

/* A period's sub-steps: each a drive update (drive_core) at its fraction of the period, the world's torques (push:
   the push in C, else contact(tau, t, q) on the joints' list q_list, None: nothing acts), a physics step (dyn_core);
   then the encoders at the end (now), the mean active current over the sub-steps and the velocity estimate (the
   encoder difference over the last sub-step). current, error, enc: the last sub-step's. -1 on a Python error. */
static int substeps_core(Drives *d, Joints *j, long substeps, double dt, double t_s, Push *push, PyObject *contact,
                         PyObject *q_list, double *current, double *error, double *enc, double *mean, double *now,
                         double *velocity)
{
    Py_ssize_t n = d->n;
    double tau[NMAX], before[NMAX];
    for (Py_ssize_t i = 0; i < n; i++)
        mean[i] = 0.0;
    for (long k = 0; k < substeps; k++) {
        drive_core(d, j->q, j->v, (double)(k + 1) / (double)substeps, dt, tau, current, error, enc);
        for (Py_ssize_t i = 0; i < n; i++)
            mean[i] += current[i];
        if (push != NULL) {
            if (push_core(push, j->q, n, t_s + (double)k * dt, tau))
                return -1;
        } else if (contact != Py_None) {
            if (call_contact(contact, tau, n, t_s + (double)k * dt, q_list, j->q))
                return -1;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            before[i] = enc[i];
        if (dyn_core(j, tau, dt))
            return -1;
    }
    encoder_core(d, j->q, now);
    for (Py_ssize_t i = 0; i < n; i++) {
        mean[i] /= (double)substeps;
        velocity[i] = (now[i] - before[i]) / dt;
    }
    return 0;
}

/* period(drive args[0..7], joint args[8..22], substeps, dt, t_s, contact)
   -> ((friction_nm | None, stop_nm | None, relax | None), current, error, encoder, folds, mean_current, velocity,
   encoder_end): ArmPhysics._integrate's sub-steps in one call, each a drive update (DrivePeriod.update) at its
   fraction of the period, contact(tau, t, q) (adds the world's J^T f to the list tau; None: nothing acts) with q the
   joints' list, then a physics step (DynamicsPeriod.step); then the mean active current over the sub-steps and the
   velocity estimate (the encoder difference over the last sub-step). The drives' and joints' lists in place. */
static PyObject *period(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 27) {
        PyErr_SetString(PyExc_TypeError, "period takes 27 arguments");
        return NULL;
    }
    Drives d;
    Joints j;
    PyObject *const *ja = args + 8;
    double dt, t_s;
    long substeps = PyLong_AsLong(args[23]);
    if ((substeps == -1 && PyErr_Occurred()) || drives_in(&d, args) || joints_in(&j, ja)
        || get_double(args[24], &dt) || get_double(args[25], &t_s))
        return NULL;
    if (substeps < 1 || d.n != j.n) {
        PyErr_SetString(PyExc_ValueError, "period needs >= 1 sub-step and as many drives as joints");
        return NULL;
    }
    PyObject *contact = args[26];
    Py_ssize_t n = d.n;
    double current[NMAX], error[NMAX], enc[NMAX], mean[NMAX], now[NMAX], velocity[NMAX];
    if (substeps_core(&d, &j, substeps, dt, t_s, NULL, contact, ja[1], current, error, enc, mean, now, velocity))
        return NULL;
    if (drives_out(&d, args))
        return NULL;
    PyObject *joints = joints_out(&j, ja), *L[6];
    if (joints == NULL)
        return NULL;
    if (period_lists(n, current, error, enc, mean, velocity, now, L)) {
        Py_DECREF(joints);
        return NULL;
    }
    return Py_BuildValue("(NNNNNNNN)", joints, L[0], L[1], L[2], PyBool_FromLong(d.any_fold), L[3], L[4], L[5]);
}

/* Readout.sample's floats packed as bytes (readout_reference): q_enc, dq, the noisy quantised currents and, with
   force (NULL: no sensor), the wrench; noise: n + 6 standard normals; spec[0..3] = lsb (list), current_noise_a,
   ft_noise (list of 6), ft_bias (list of 6). */
static PyObject *readout_core(const double *q, const double *dq, const double *mean, const double *noise,
                              PyObject *const *spec, const double *force, Py_ssize_t n)
{
    double out[3 * NMAX + 6], lsb[NMAX], ft_noise[6], ft_bias[6], noise_a;
    if (read_list(spec[0], lsb, n, "lsb") || get_double(spec[1], &noise_a) || read_list(spec[2], ft_noise, 6, "ft_noise")
        || read_list(spec[3], ft_bias, 6, "ft_bias"))
        return NULL;
    memcpy(out, q, (size_t)n * sizeof(double));
    memcpy(out + n, dq, (size_t)n * sizeof(double));
    double *current = out + 2 * n, *wrench = out + 3 * n;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (lsb[i] == 0.0) {
            PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
            return NULL;
        }
        current[i] = rint_np((mean[i] + noise_a * noise[i]) / lsb[i]) * lsb[i];
    }
    if (force != NULL) {
        for (int j = 0; j < 6; j++)
            wrench[j] = noise[n + j] * ft_noise[j] + ft_bias[j];
        for (int j = 0; j < 3; j++)
            wrench[j] += force[j];
    }
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)((3 * n + (force != NULL ? 6 : 0)) * sizeof(double)));
}

/* R^T f of a C-contiguous (3, 3) RT and a (3,) f in the order numpy's matmul (OpenBLAS's gemv) computes it on this
   platform: 0 + fma(A[i][2], x[2], fma(A[i][0], x[0], A[i][1] x[1])) (exact fma: the C library's). Used only where
   hardware.sim.physics found it equal to numpy's, bit for bit, on its check cases (rt_times_matches_numpy). */
static int rt_times(PyObject *RT, PyObject *f, double *out)
{
    Py_buffer rb, fb;
    if (read_buffer(RT, &rb, 9, 0, "R^T"))
        return -1;
    if (read_buffer(f, &fb, 3, 0, "f")) {
        PyBuffer_Release(&rb);
        return -1;
    }
    const double *A = (const double *)rb.buf, *x = (const double *)fb.buf;
    for (int i = 0; i < 3; i++)
        out[i] = 0.0 + fma(A[3 * i + 2], x[2], fma(A[3 * i], x[0], A[3 * i + 1] * x[1])); /* y = 0, y += t */
    PyBuffer_Release(&fb);
    PyBuffer_Release(&rb);
    return 0;
}

/* rt_times(RT, f) -> [3 floats]: rt_times for the check in Python. */
static PyObject *rt_times_py(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "rt_times takes 2 arguments");
        return NULL;
    }
    double out[3];
    if (rt_times(args[0], args[1], out))
        return NULL;
    return new_list(out, 3);
}

/* The next sample's row of noise (Readout.next_noise): the block's (rows x (n + 6) standard normals, held in nb on
   success) row cursor[0], refilled by refill() first when every row was used; cursor[0] moves on. */
static int next_noise(PyObject *refill, PyObject *block, PyObject *cursor, Py_ssize_t n, Py_buffer *nb, Py_ssize_t *row)
{
    PyObject *at = PyList_Check(cursor) && PyList_GET_SIZE(cursor) == 1 ? PyList_GET_ITEM(cursor, 0) : NULL;
    Py_ssize_t k = at != NULL && PyLong_CheckExact(at) ? PyLong_AsSsize_t(at) : -1;
    if (k < 0) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "the noise cursor must be a list of one int >= 0");
        return -1;
    }
    if (read_buffer(block, nb, n + 6, 0, "the noise block"))
        return -1;
    Py_ssize_t rows = nb->len / (Py_ssize_t)((n + 6) * sizeof(double));
    if (k >= rows) {
        PyObject *got = PyObject_CallNoArgs(refill);
        if (got == NULL) {
            PyBuffer_Release(nb);
            return -1;
        }
        Py_DECREF(got);
        k = 0;
    }
    PyObject *next = PyLong_FromSsize_t(k + 1);
    if (next == NULL) {
        PyBuffer_Release(nb);
        return -1;
    }
    PyList_SetItem(cursor, 0, next); /* steals next */
    *row = k;
    return 0;
}

/* The outputs of a period's end (ArmPhysics.outputs) for a world without a spring or a wall: spec = (t_end, push (the
   push_in tuple, or None: no contact), fixed) with fixed = (hand position view (3,), R^T view (3, 3), f_buf (3,),
   weight (3 packed doubles), weight array (3,), ft_sensor, forward kinematics call (RigidArm.fk_call: a function
   and its 3 arguments), readout: None or Readout.kernel_args (refill, block, cursor, lsb, current_noise_a, ft_noise,
   ft_bias), R^T f by rt_times (True) or by numpy's matmul (False)).
   Returns (p, total | None, force_ee | None, J (3, n) | None, sample | None): the hand position, the applied force
   (push + weight, None without contact), the force in end-effector axes (R^T applied by numpy's matmul, as
   ArmPhysics.outputs computes it), the hand's Jacobian with contact (the next period's first sub-step's), and with
   a readout Readout.sample's packed floats of the period's end (the next row of noise, as sample takes it). */
static PyObject *period_outputs(PyObject *spec, Py_ssize_t n, const double *now, const double *velocity,
                                const double *mean)
{
    PyObject *fixed = PyTuple_Check(spec) && PyTuple_GET_SIZE(spec) == 3 ? PyTuple_GET_ITEM(spec, 2) : NULL;
    if (fixed == NULL || !PyTuple_Check(fixed) || PyTuple_GET_SIZE(fixed) != 12) {
        PyErr_SetString(PyExc_ValueError, "outputs must be (t_end, push, a tuple of 12)");
        return NULL;
    }
    double t_end;
    if (get_double(PyTuple_GET_ITEM(spec, 0), &t_end))
        return NULL;
    PyObject *push_spec = PyTuple_GET_ITEM(spec, 1), *pos = PyTuple_GET_ITEM(fixed, 0);
    PyObject *RT = PyTuple_GET_ITEM(fixed, 1), *f_buf = PyTuple_GET_ITEM(fixed, 2);
    PyObject *weight = PyTuple_GET_ITEM(fixed, 3), *weight_arr = PyTuple_GET_ITEM(fixed, 4);
    int sensor = PyObject_IsTrue(PyTuple_GET_ITEM(fixed, 5));
    if (sensor < 0 || !PyBytes_Check(weight) || PyBytes_GET_SIZE(weight) != 3 * sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "outputs: the weight must be 3 packed doubles");
        return NULL;
    }
    PyObject *J6 = NULL, *J = NULL, *total = NULL, *force_ee = NULL, *applied = weight_arr;
    if (push_spec != Py_None) {
        Push p;
        if (push_in(&p, push_spec))
            return NULL;
        J6 = PyObject_Vectorcall(p.jac, p.jac_args, 5, NULL); /* RigidArm.hand: the position comes with it */
        if (J6 == NULL)
            return NULL;
        J = PySequence_GetSlice(J6, 0, 3);
        Py_DECREF(J6);
        if (J == NULL)
            return NULL;
        const double *w = (const double *)PyBytes_AS_STRING(weight);
        double tot[3] = {0.0, 0.0, 0.0};
        if (p.start <= t_end && t_end < p.end) { /* WorldForces.contact: the push alone */
            for (int k = 0; k < 3; k++)
                tot[k] = 0.0 + p.f[k];
        }
        for (int k = 0; k < 3; k++)
            tot[k] = tot[k] + w[k];
        Py_buffer fb;
        if (read_buffer(f_buf, &fb, 3, 1, "f_buf")) {
            Py_DECREF(J);
            return NULL;
        }
        memcpy(fb.buf, tot, sizeof tot);
        PyBuffer_Release(&fb);
        total = new_list(tot, 3);
        if (total == NULL) {
            Py_DECREF(J);
            return NULL;
        }
        applied = f_buf;
    } else {
        PyObject *fk = PyTuple_GET_ITEM(fixed, 6);
        PyObject *fk_args[3] = {PyTuple_GET_ITEM(fixed, 7), PyTuple_GET_ITEM(fixed, 8), PyTuple_GET_ITEM(fixed, 9)};
        PyObject *got = PyObject_Vectorcall(fk, fk_args, 3, NULL); /* RigidArm.hand_position */
        if (got == NULL)
            return NULL;
        Py_DECREF(got);
        J = Py_NewRef(Py_None);
        total = Py_NewRef(Py_None);
    }
    Py_buffer pb;
    double pv[3];
    if (read_buffer(pos, &pb, 3, 0, "the hand position")) {
        Py_DECREF(J);
        Py_DECREF(total);
        return NULL;
    }
    memcpy(pv, pb.buf, sizeof pv);
    PyBuffer_Release(&pb);
    int rt_in_c = PyObject_IsTrue(PyTuple_GET_ITEM(fixed, 11));
    if (rt_in_c < 0) {
        Py_DECREF(J);
        Py_DECREF(total);
        return NULL;
    }
    if (sensor && rt_in_c) {
        double fe[3];
        if (rt_times(RT, applied, fe) == 0)
            force_ee = new_list(fe, 3);
        if (force_ee == NULL) {
            Py_DECREF(J);
            Py_DECREF(total);
            return NULL;
        }
    } else if (sensor) {
        PyObject *f = PyNumber_MatrixMultiply(RT, applied);
        Py_buffer eb;
        if (f != NULL && read_buffer(f, &eb, 3, 0, "R^T f") == 0) {
            force_ee = new_list((const double *)eb.buf, 3);
            PyBuffer_Release(&eb);
        }
        Py_XDECREF(f);
        if (force_ee == NULL) {
            Py_DECREF(J);
            Py_DECREF(total);
            return NULL;
        }
    } else {
        force_ee = Py_NewRef(Py_None);
    }
    PyObject *sample = Py_None, *rd = PyTuple_GET_ITEM(fixed, 10);
    Py_INCREF(sample);
    if (rd != Py_None) { /* Readout.sample: the next row of noise (Readout.next_noise), then the floats packed */
        double fe[3];
        Py_DECREF(sample);
        sample = NULL;
        Py_buffer nb;
        Py_ssize_t row;
        if (!PyTuple_Check(rd) || PyTuple_GET_SIZE(rd) != 7) {
            PyErr_SetString(PyExc_ValueError,
                            "readout must be (refill, block, cursor, lsb, current_noise_a, ft_noise, ft_bias)");
        } else if (next_noise(PyTuple_GET_ITEM(rd, 0), PyTuple_GET_ITEM(rd, 1), PyTuple_GET_ITEM(rd, 2), n, &nb, &row)
                   == 0) {
            const double *noise = (const double *)nb.buf + row * (n + 6);
            if (force_ee == Py_None || read_list(force_ee, fe, 3, "force_ee") == 0)
                sample = readout_core(now, velocity, mean, noise, &PyTuple_GET_ITEM(rd, 3),
                                      force_ee == Py_None ? NULL : fe, n);
            PyBuffer_Release(&nb);
        }
        if (sample == NULL) {
            Py_DECREF(J);
            Py_DECREF(total);
            Py_DECREF(force_ee);
            return NULL;
        }
    }
    PyObject *pl = new_list(pv, 3);
    if (pl == NULL) {
        Py_DECREF(J);
        Py_DECREF(total);
        Py_DECREF(force_ee);
        Py_DECREF(sample);
        return NULL;
    }
    return Py_BuildValue("(NNNNN)", pl, total, force_ee, J, sample);
}

/* follow(drive args[0..7], ref, v_ff, tau_ff, setpoint constants, q_cmd, period_s, joint args[14..28] (stops: the
   arm's stops_enabled), substeps, dt, t_s, stop_margin, contact, drive state array, folded array, following_error,
   outputs) -> (what ``period`` returns, no_fault, period_outputs' tuple | None): ArmPhysics._follow in one call:
   DrivePeriod.new_setpoint, the hard-stop check of ArmPhysics._integrate (near_limits(2 period max|v| + margin)),
   its sub-steps as ``period`` runs them (contact: None, a callable contact(tau, t, q) as for ``period``, or a push
   alone as push_in takes it), DrivePeriod.store (the drive state array, rows as DriveBank.state, and folded where it
   changed), DynamicsPeriod.store's rows (the joints' state array), ArmPhysics._fault's tests (no_fault: neither
   fault can be; else the caller runs _fault) and, with no fault and an outputs spec, period_outputs. The drives' and
   joints' lists in place. */
static PyObject *follow(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 38) {
        PyErr_SetString(PyExc_TypeError, "follow takes 38 arguments");
        return NULL;
    }
    Drives d;
    Joints j;
    PyObject *const *ja = args + 14;
    double period_s, dt, t_s, margin, ref[NMAX], v_ff[NMAX], tau_ff[NMAX], q_cmd[NMAX];
    long substeps = PyLong_AsLong(args[29]);
    if ((substeps == -1 && PyErr_Occurred()) || drives_in(&d, args) || joints_in(&j, ja)
        || get_double(args[13], &period_s) || get_double(args[30], &dt) || get_double(args[31], &t_s)
        || get_double(args[32], &margin))
        return NULL;
    Py_ssize_t n = d.n;
    if (substeps < 1 || n != j.n || !PyBytes_Check(args[11])
        || PyBytes_GET_SIZE(args[11]) != (Py_ssize_t)(n * SETPOINT_COLUMNS * sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "follow needs >= 1 sub-step, as many drives as joints, setpoint constants");
        return NULL;
    }
    if (read_list(args[8], ref, n, "ref") || read_list(args[9], v_ff, n, "v_ff")
        || read_list(args[10], tau_ff, n, "tau_ff") || read_list(args[12], q_cmd, n, "q_cmd"))
        return NULL;
    setpoint_core(&d, (const double *)PyBytes_AS_STRING(args[11]), q_cmd, period_s, ref, v_ff, tau_ff);
    if (j.stops) { /* DynamicsPeriod.near_limits(2 period max_abs(v) + margin); max_abs is NaN for a NaN v */
        double top = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            double a = j.v[i] > 0.0 ? j.v[i] : 0.0 - j.v[i];
            if (a > top) {
                top = a;
            } else if (a != a) {
                top = NAN;
                break;
            }
        }
        double m = 2.0 * period_s * top + margin;
        int near = 0;
        for (Py_ssize_t i = 0; i < n && !near; i++) {
            const double *c = j.C + i * JOINT_COLUMNS;
            double dd = j.q[i] - c[10];
            near = (dd > 0.0 ? dd : 0.0 - dd) > c[11] - m;
        }
        j.stops = near;
    }
    PyObject *contact = args[33];
    Push push;
    int is_push = contact != Py_None && PyTuple_Check(contact);
    if (is_push && push_in(&push, contact))
        return NULL;
    double current[NMAX], error[NMAX], enc[NMAX], mean[NMAX], now[NMAX], velocity[NMAX];
    if (substeps_core(&d, &j, substeps, dt, t_s, is_push ? &push : NULL, contact, ja[1], current, error, enc, mean,
                      now, velocity))
        return NULL;
    /* DrivePeriod.store: the drives' rows (STATE_ROWS order) and folded where a drive folded or restored */
    Py_buffer db, fb, sb;
    if (read_buffer(args[34], &db, 11 * n, 1, "the drives' state"))
        return NULL;
    double *row = (double *)db.buf;
    const double *rows[11] = {ref, d.rs, d.dr, v_ff, tau_ff, d.ff, d.integ, d.i2t, d.limit, current, error};
    for (int r = 0; r < 11; r++)
        memcpy(row + r * n, rows[r], (size_t)n * sizeof(double));
    PyBuffer_Release(&db);
    if (d.any_fold) {
        if (PyObject_GetBuffer(args[35], &fb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
            return NULL;
        if (fb.len != n || fb.itemsize != 1) {
            PyBuffer_Release(&fb);
            PyErr_SetString(PyExc_ValueError, "folded must be a bool array of one byte per joint");
            return NULL;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            ((unsigned char *)fb.buf)[i] = (unsigned char)(d.folded[i] != 0);
        PyBuffer_Release(&fb);
    }
    /* DynamicsPeriod.store: q, v (already there), z, friction_nm, stop_nm */
    if (read_buffer(j.state, &sb, 5 * n, 1, "state"))
        return NULL;
    double *srow = (double *)sb.buf;
    if (j.friction) {
        memcpy(srow + 2 * n, j.z, (size_t)n * sizeof(double));
        memcpy(srow + 3 * n, j.fr, (size_t)n * sizeof(double));
    }
    memcpy(srow + 4 * n, j.stop_nm, (size_t)n * sizeof(double));
    PyBuffer_Release(&sb);
    /* the lists of the periods (DrivePeriod's, DynamicsPeriod's) in place */
    if (drives_out(&d, args) || write_list(args[1], d.rs, n) || write_list(args[2], d.dr, n)
        || write_list(args[3], d.ff, n) || write_list(args[8], ref, n) || write_list(args[9], v_ff, n)
        || write_list(args[10], tau_ff, n))
        return NULL;
    /* ArmPhysics._fault's tests: no fault when sum(q) + sum(v) is finite and max_abs(error) is within the window */
    double following;
    if (get_double(args[36], &following))
        return NULL;
    double sq = 0.0, sv = 0.0, top = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        sq += j.q[i];
        sv += j.v[i];
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double a = error[i] > 0.0 ? error[i] : 0.0 - error[i];
        if (a > top) {
            top = a;
        } else if (a != a) {
            top = NAN;
            break;
        }
    }
    int ok = isfinite(sq + sv) && !(top > following);
    PyObject *outputs = (ok && args[37] != Py_None) ? period_outputs(args[37], n, now, velocity, mean)
                                                     : Py_NewRef(Py_None);
    if (outputs == NULL)
        return NULL;
    PyObject *joints = joints_out(&j, ja), *L[6];
    if (joints == NULL || period_lists(n, current, error, enc, mean, velocity, now, L)) {
        Py_XDECREF(joints);
        Py_DECREF(outputs);
        return NULL;
    }
    return Py_BuildValue("(NNNNNNNNNN)", joints, L[0], L[1], L[2], PyBool_FromLong(d.any_fold), L[3], L[4], L[5],
                         PyBool_FromLong(ok), outputs);
}

/* readout(q_enc, dq, mean_current, noise, lsb, current_noise_a, ft_noise, ft_bias, force_ee) -> bytes:
   hardware.sim.readout.readout_reference (the sample's floats packed: q, dq, the noisy quantised currents and, with
   force_ee (None: no sensor), the wrench = noise * ft_noise + ft_bias + (force_ee, 0, 0, 0)). noise: a float64 array
   of n + 6 standard normals. */
static PyObject *readout(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "readout takes 9 arguments");
        return NULL;
    }
    if (!PyList_Check(args[0])) {
        PyErr_SetString(PyExc_ValueError, "q_enc must be a list of floats");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(args[0]);
    if (n < 1 || n > NMAX) {
        PyErr_Format(PyExc_ValueError, "1 to %d joints, got %zd", NMAX, n);
        return NULL;
    }
    double q[NMAX], dq[NMAX], mean[NMAX], force[3];
    int sensor = args[8] != Py_None;
    if (read_list(args[0], q, n, "q_enc") || read_list(args[1], dq, n, "dq")
        || read_list(args[2], mean, n, "mean_current") || (sensor && read_list(args[8], force, 3, "force_ee")))
        return NULL;
    Py_buffer nb;
    if (read_buffer(args[3], &nb, n + 6, 0, "noise"))
        return NULL;
    PyObject *packed = readout_core(q, dq, mean, (const double *)nb.buf, args + 4, sensor ? force : NULL, n);
    PyBuffer_Release(&nb);
    return packed;
}

static PyMethodDef methods[] = {
    {"aba", (PyCFunction)(void (*)(void))aba_py, METH_FASTCALL, "Joint accelerations of a chain (pinocchio's aba)."},
    {"hand", (PyCFunction)(void (*)(void))hand_py, METH_FASTCALL, "The hand's pose and Jacobian of a chain."},
    {"position", (PyCFunction)(void (*)(void))position_py, METH_FASTCALL, "The hand's pose of a chain."},
    {"drive_update", (PyCFunction)(void (*)(void))drive_update, METH_FASTCALL,
     "One drive loop update of every joint (hardware.sim.drive_period.DrivePeriod.update)."},
    {"dynamics_step", (PyCFunction)(void (*)(void))dynamics_step, METH_FASTCALL,
     "One physics sub-step (hardware.sim.dynamics_period.DynamicsPeriod.step)."},
    {"readout", (PyCFunction)(void (*)(void))readout, METH_FASTCALL,
     "One sample's floats, packed (hardware.sim.readout.Readout.sample)."},
    {"period", (PyCFunction)(void (*)(void))period, METH_FASTCALL,
     "A control period's sub-steps (hardware.sim.physics.ArmPhysics._integrate)."},
    {"rt_times", (PyCFunction)(void (*)(void))rt_times_py, METH_FASTCALL,
     "R^T f as the kernel computes it where numpy's matmul does the same (hardware.sim.physics)."},
    {"follow", (PyCFunction)(void (*)(void))follow, METH_FASTCALL,
     "A following control period: set-point, sub-steps, store (hardware.sim.physics.ArmPhysics._follow)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel", "The simulated arm's per-sub-step arithmetic.",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
