/* The simulated arm's rigid-body dynamics and hand kinematics on a chain (hardware/chain.h), included by
   hardware/sim/_kernel.c: what RigidArm asked pinocchio for per sub-step (aba, computeFrameJacobian,
   framesForwardKinematics), without a boost.python call each (~1-2 us, most of the simulator's physics time).

   chain_aba is pinocchio's articulated-body algorithm (Featherstone; pinocchio's aba with model.armature) for a chain
   of revolute joints: joint-local spatial vectors (linear, angular), motion transform X_i from the parent to joint i,
   articulated inertias I^A (6 x 6) and bias forces p^A, the armature added to D_i = S^T I^A S. Equal to pinocchio's
   to rounding (~1e-15 relative; RigidArm checks it at seeded states before using it). The includer defines
   read_buffer (hardware/sim/_kernel.c's). */
#ifndef HARDWARE_SIM_ABA_H
#define HARDWARE_SIM_ABA_H
#include "chain.h"

typedef double Mat6[36]; /* row-major: blocks (linear, angular) x (linear, angular) */

/* Motion from the parent's frame to the child's at (R, t) in it: (R^T (v + w x t), R^T w). */
static void motion_to_child(const double *R, const double *t, const double *m, double *out)
{
    double wt[3], l[3];
    cross3(m + 3, t, wt);
    for (int k = 0; k < 3; k++)
        l[k] = m[k] + wt[k];
    rmul_rt(R, l, out);
    rmul_rt(R, m + 3, out + 3);
}

/* Force from the child's frame to the parent's, added to out: (R f, R n + t x R f). */
static void add_force_to_parent(const double *R, const double *t, const double *f, double *out)
{
    double Rf[3], Rn[3], tf[3];
    rmul_r(R, f, Rf);
    rmul_r(R, f + 3, Rn);
    cross3(t, Rf, tf);
    for (int k = 0; k < 3; k++) {
        out[k] += Rf[k];
        out[3 + k] += Rn[k] + tf[k];
    }
}

/* The 3 x 3 block (br, bc) of a Mat6 into / out of a plain 3 x 3. */
static void get_block(const double *I, int br, int bc, double *out)
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = I[6 * (3 * br + r) + 3 * bc + c];
}

/* out = R A R^T (3 x 3). */
static void rotate3(const double *R, const double *A, double *out)
{
    double RA[9];
    mat_mul(R, A, RA);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = RA[3 * r] * R[3 * c] + RA[3 * r + 1] * R[3 * c + 1] + RA[3 * r + 2] * R[3 * c + 2];
}

/* out = [t]x A (3 x 3; column by column t x a). */
static void cross_left(const double *t, const double *A, double *out)
{
    for (int c = 0; c < 3; c++) {
        double a[3] = {A[c], A[3 + c], A[6 + c]}, x[3];
        cross3(t, a, x);
        out[c] = x[0], out[3 + c] = x[1], out[6 + c] = x[2];
    }
}

/* P += X^T I X, X the motion transform to the child at (R, t): the child's articulated inertia I = [[A, B], [B^T, C]]
   in its parent's frame. Rotated, A' = R A R^T (B', C' alike), then moved by t: [[A', B' - A' [t]], [., C' - [t] A' [t]
   + [t] B' - B'^T [t]]] (symmetric: the lower left block is the upper right's transpose). */
static void add_inertia_to_parent(const double *R, const double *t, const double *I, double *P)
{
    double A[9], B[9], C[9], Ar[9], Br[9], Cr[9], tA[9], tAt[9], tB[9], Bo[9], Co[9];
    get_block(I, 0, 0, A);
    get_block(I, 0, 1, B);
    get_block(I, 1, 1, C);
    rotate3(R, A, Ar);
    rotate3(R, B, Br);
    rotate3(R, C, Cr);
    cross_left(t, Ar, tA); /* [t] A'; A' [t] = -([t] A')^T (A' symmetric) */
    cross_left(t, Br, tB); /* [t] B'; B'^T [t] = -([t] B')^T */
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            Bo[3 * r + c] = Br[3 * r + c] + tA[3 * c + r];
    double tAT[9]; /* [t] A' [t] = [t] (-([t] A')^T) */
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            tAT[3 * r + c] = -tA[3 * c + r];
    cross_left(t, tAT, tAt);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            Co[3 * r + c] = Cr[3 * r + c] - tAt[3 * r + c] + tB[3 * r + c] + tB[3 * c + r];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            P[6 * r + c] += Ar[3 * r + c];
            P[6 * r + 3 + c] += Bo[3 * r + c];
            P[6 * (3 + c) + r] += Bo[3 * r + c];
            P[6 * (3 + r) + 3 + c] += Co[3 * r + c];
        }
}

/* The spatial inertia (6 x 6) of mass m with centre c and rotational inertia Ic about it:
   [[m 1, -m [c]x], [m [c]x, Ic - m [c]x [c]x]]. */
static void body_inertia(const double *inert, double *I)
{
    double m = inert[0];
    const double *c = inert + 1, *Ic = inert + 4;
    double cx[9] = {0.0, -c[2], c[1], c[2], 0.0, -c[0], -c[1], c[0], 0.0};
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++) {
            double cc = cx[3 * r] * cx[k] + cx[3 * r + 1] * cx[3 + k] + cx[3 * r + 2] * cx[6 + k];
            I[6 * r + k] = r == k ? m : 0.0;
            I[6 * r + k + 3] = -m * cx[3 * r + k];
            I[6 * (r + 3) + k] = m * cx[3 * r + k];
            I[6 * (r + 3) + k + 3] = Ic[3 * r + k] - m * cc;
        }
}

static void mat6_vec(const double *A, const double *x, double *y)
{
    for (int r = 0; r < 6; r++) {
        double s = 0.0;
        for (int k = 0; k < 6; k++)
            s += A[6 * r + k] * x[k];
        y[r] = s;
    }
}

/* ddq (n) = M(q)^-1 (tau - C(q, v) v - g(q)) with the armature on M's diagonal (module doc). 0, or -1 (ValueError)
   when a joint's D_i is not positive (no inertia about its axis). */
static int chain_aba(const Chain *c, const double *q, const double *v, const double *tau, double *ddq)
{
    int n = c->n;
    Mat6 IA[NMAX];
    double R[NMAX][9], vel[NMAX][6], bias[NMAX][6], pA[NMAX][6], U[NMAX][6], Dinv[NMAX], u[NMAX];
    for (int i = 0; i < n; i++) {
        const double *Mi = c->joint + i * JOINT_STRIDE, *ax = Mi + 12;
        double Rq[9];
        axis_rotation(ax, q[i], Rq);
        mat_mul(Mi, Rq, R[i]); /* the joint's frame in its parent's: (M.R Rot(axis, q), M.t) */
        double sv[3] = {ax[0] * v[i], ax[1] * v[i], ax[2] * v[i]}, *vi = vel[i];
        if (i == 0)
            memset(vi, 0, 6 * sizeof(double));
        else
            motion_to_child(R[i], Mi + 9, vel[i - 1], vi);
        for (int k = 0; k < 3; k++)
            vi[3 + k] += sv[k];
        cross3(vi, sv, bias[i]); /* c = v x (0, S v_i) = (v_lin x w_i, w x w_i) */
        cross3(vi + 3, sv, bias[i] + 3);
        body_inertia(Mi + 15, IA[i]);
        double h[6], a[3], b[3], *p = pA[i]; /* p = v x* (I v) = (w x h_lin, w x h_ang + v_lin x h_lin) */
        mat6_vec(IA[i], vi, h);
        cross3(vi + 3, h, p);
        cross3(vi + 3, h + 3, a);
        cross3(vi, h, b);
        for (int k = 0; k < 3; k++)
            p[3 + k] = a[k] + b[k];
    }
    for (int i = n - 1; i >= 0; i--) {
        const double *ax = c->joint + i * JOINT_STRIDE + 12;
        double *Ui = U[i], *I = IA[i];
        for (int r = 0; r < 6; r++)
            Ui[r] = I[6 * r + 3] * ax[0] + I[6 * r + 4] * ax[1] + I[6 * r + 5] * ax[2];
        double D = Ui[3] * ax[0] + Ui[4] * ax[1] + Ui[5] * ax[2] + (c->armature != NULL ? c->armature[i] : 0.0);
        if (!(D > 0.0)) {
            PyErr_Format(PyExc_ValueError, "joint %d has no inertia about its axis", i + 1);
            return -1;
        }
        Dinv[i] = 1.0 / D;
        u[i] = tau[i] - (pA[i][3] * ax[0] + pA[i][4] * ax[1] + pA[i][5] * ax[2]);
        if (i == 0)
            break;
        double UD[6], pa[6], Ic[6];
        for (int r = 0; r < 6; r++)
            UD[r] = Ui[r] * Dinv[i];
        for (int r = 0; r < 6; r++) /* I^a = I^A - U D^-1 U^T, in place (I^A_i is not read again) */
            for (int k = 0; k < 6; k++)
                I[6 * r + k] -= UD[r] * Ui[k];
        mat6_vec(I, bias[i], Ic);
        for (int r = 0; r < 6; r++)
            pa[r] = pA[i][r] + Ic[r] + UD[r] * u[i];
        const double *t = c->joint + i * JOINT_STRIDE + 9;
        add_inertia_to_parent(R[i], t, I, IA[i - 1]);
        add_force_to_parent(R[i], t, pa, pA[i - 1]);
    }
    double a_parent[6] = {-c->gravity[0], -c->gravity[1], -c->gravity[2], 0.0, 0.0, 0.0}, acc[6];
    for (int i = 0; i < n; i++) {
        const double *Mi = c->joint + i * JOINT_STRIDE, *ax = Mi + 12;
        motion_to_child(R[i], Mi + 9, a_parent, acc);
        double Ua = 0.0;
        for (int r = 0; r < 6; r++) {
            acc[r] += bias[i][r];
            Ua += U[i][r] * acc[r];
        }
        ddq[i] = (u[i] - Ua) * Dinv[i];
        for (int k = 0; k < 3; k++)
            acc[3 + k] += ax[k] * ddq[i];
        memcpy(a_parent, acc, sizeof acc);
    }
    return 0;
}

/* aba(chain, out, q, v, tau) -> out: chain_aba into the float64 array out (n), from float64 arrays q, v, tau (the
   arguments in the order of pinocchio's aba(model, data, q, v, tau), so that a period calls either the same way). */
static PyObject *aba_py(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "aba takes 5 arguments (chain, out, q, v, tau)");
        return NULL;
    }
    static const char *names[4] = {"out", "q", "v", "tau"};
    Py_buffer cv, b[4];
    Chain c;
    if (get_chain(args[0], &cv, &c))
        return NULL;
    int held = 0;
    while (held < 4 && read_buffer(args[1 + held], &b[held], c.n, held == 0, names[held]) == 0)
        held++;
    PyObject *result = NULL;
    if (held == 4 && chain_aba(&c, b[1].buf, b[2].buf, b[3].buf, b[0].buf) == 0)
        result = Py_NewRef(args[1]);
    while (held > 0)
        PyBuffer_Release(&b[--held]);
    PyBuffer_Release(&cv);
    return result;
}

/* The hand's position into p (3) and the transpose of its orientation into RT (3 x 3 row-major), and with J its
   Jacobian (6 x n, LOCAL_WORLD_ALIGNED), at q. */
static void chain_hand(const Chain *c, const double *q, double *p, double *RT, double *J)
{
    double R[9];
    chain_fk(c, q, p, J, R);
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++)
            RT[3 * r + k] = R[3 * k + r];
}

/* hand(chain, q, p_out, RT_out, J_like) -> J | None: chain_hand at the float64 array q into p_out (3,) and RT_out
   (3, 3, C order); with J_like (a float64 (6, n) array, not None) its copy with the Jacobian written in is returned
   (the arguments and the result of pinocchio's computeFrameJacobian(model, data, q, frame, LOCAL_WORLD_ALIGNED) as
   RigidArm calls it: a new array each call; the pose then in the arrays RigidArm.ee_views gives). */
static PyObject *hand_py(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "hand takes 5 arguments (chain, q, p_out, RT_out, J_like)");
        return NULL;
    }
    Py_buffer cv, qv, pv, rv, jv;
    Chain c;
    if (get_chain(args[0], &cv, &c))
        return NULL;
    PyObject *J = NULL, *result = NULL;
    if (read_buffer(args[1], &qv, c.n, 0, "q"))
        goto done_chain;
    if (read_buffer(args[2], &pv, 3, 1, "p_out"))
        goto done_q;
    if (read_buffer(args[3], &rv, 9, 1, "RT_out"))
        goto done_p;
    jv.buf = NULL;
    if (args[4] != Py_None) {
        static PyObject *copy_name;
        if (copy_name == NULL && (copy_name = PyUnicode_InternFromString("copy")) == NULL)
            goto done;
        J = PyObject_CallMethodNoArgs(args[4], copy_name);
        if (J == NULL || read_buffer(J, &jv, 6 * (Py_ssize_t)c.n, 1, "J_like's copy"))
            goto done;
        if (jv.len != 6 * c.n * (Py_ssize_t)sizeof(double)) {
            PyBuffer_Release(&jv);
            PyErr_SetString(PyExc_ValueError, "J_like must be a (6, n) float64 array");
            goto done;
        }
    }
    chain_hand(&c, qv.buf, pv.buf, rv.buf, jv.buf);
    if (jv.buf != NULL)
        PyBuffer_Release(&jv);
    result = J != NULL ? Py_NewRef(J) : Py_NewRef(Py_None);
done:
    Py_XDECREF(J);
    PyBuffer_Release(&rv);
done_p:
    PyBuffer_Release(&pv);
done_q:
    PyBuffer_Release(&qv);
done_chain:
    PyBuffer_Release(&cv);
    return result;
}

/* position(chain, q, (p_out, RT_out)) -> None: hand without the Jacobian (the arguments' count of pinocchio's
   framesForwardKinematics(model, data, q), as RigidArm calls it). */
static PyObject *position_py(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3 || !PyTuple_Check(args[2]) || PyTuple_GET_SIZE(args[2]) != 2) {
        PyErr_SetString(PyExc_TypeError, "position takes 3 arguments (chain, q, (p_out, RT_out))");
        return NULL;
    }
    PyObject *hand_args[5] = {args[0], args[1], PyTuple_GET_ITEM(args[2], 0), PyTuple_GET_ITEM(args[2], 1), Py_None};
    return hand_py(self, hand_args, 5);
}

#endif
