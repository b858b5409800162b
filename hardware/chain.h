/* A serial chain of revolute joints as the C kernels take it, and its forward kinematics: included by
   controller/_chain.c (the controller's kinematics, IK and force solve) and hardware/sim/_kernel.c (the simulated
   arm's dynamics). The includer includes pyfloats.h (Python.h) first and may define NMAX (most joints).

   A chain is a float64 array (hardware.chain.pack_chain): n, then per joint its placement in the previous joint's
   frame (R row-major 9, t 3), its unit axis in its own frame (3) and its body's inertia (mass 1, centre of mass 3,
   rotational inertia about it 9, in the joint's frame), then the end-effector frame's placement in the last joint's
   frame (R 9, t 3) and gravity (3, base axes), optionally followed by each joint's armature (n, the rotor inertia
   reflected through the gear [kg m^2], which only the simulator's ABA reads). Forward kinematics composes
   oM_i = oM_(i-1) M_i Rot(axis_i, q_i) as pinocchio does; the Jacobian is pinocchio's LOCAL_WORLD_ALIGNED one at the
   end-effector's origin (column i: z_i x (p - o_i) over z_i); both agree with pinocchio's to rounding (~1e-16). */
#ifndef HARDWARE_CHAIN_H
#define HARDWARE_CHAIN_H
#include <math.h>
#include <string.h>

#ifndef NMAX
#define NMAX 16
#endif
#define JOINT_STRIDE 28 /* R 9, t 3, axis 3, mass 1, lever 3, inertia about the com 9 */

typedef struct {
    int n;
    const double *joint;    /* n x JOINT_STRIDE */
    const double *ee;       /* R 9, t 3 */
    const double *gravity;  /* 3 [m/s^2], base axes */
    const double *armature; /* n [kg m^2], or NULL when the array has none */
} Chain;

/* The chain of a float64 buffer (module doc), its view held (release it when done); -1 with ValueError when the
   buffer is not one. */
static int get_chain(PyObject *obj, Py_buffer *view, Chain *c)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    const double *d = (const double *)view->buf;
    Py_ssize_t len = view->len / (Py_ssize_t)sizeof(double);
    int n = len > 0 && d[0] >= 1.0 && d[0] <= NMAX ? (int)d[0] : 0;
    Py_ssize_t bare = 1 + (Py_ssize_t)n * JOINT_STRIDE + 15;
    if (view->format == NULL || strcmp(view->format, "d") != 0 || n < 1 || (len != bare && len != bare + n)) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_ValueError, "chain must be the float64 array of hardware.chain.pack_chain");
        return -1;
    }
    c->n = n;
    c->joint = d + 1;
    c->ee = d + 1 + n * JOINT_STRIDE;
    c->gravity = c->ee + 12;
    c->armature = len == bare + n ? c->gravity + 3 : NULL;
    return 0;
}

/* out = x x y (out may be x or y). */
static void cross3(const double *x, const double *y, double *out)
{
    double o0 = x[1] * y[2] - x[2] * y[1], o1 = x[2] * y[0] - x[0] * y[2], o2 = x[0] * y[1] - x[1] * y[0];
    out[0] = o0, out[1] = o1, out[2] = o2;
}

/* out = R^T x (R 3 x 3 row-major; out must not be x). */
static void rmul_rt(const double *R, const double *x, double *out)
{
    for (int c = 0; c < 3; c++)
        out[c] = (R[c] * x[0] + R[3 + c] * x[1]) + R[6 + c] * x[2];
}

/* out = R x (out must not be x). */
static void rmul_r(const double *R, const double *x, double *out)
{
    for (int r = 0; r < 3; r++)
        out[r] = (R[3 * r] * x[0] + R[3 * r + 1] * x[1]) + R[3 * r + 2] * x[2];
}

/* out = A B, 3x3 row-major. */
static void mat_mul(const double *A, const double *B, double *out)
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = A[3 * r] * B[c] + A[3 * r + 1] * B[3 + c] + A[3 * r + 2] * B[6 + c];
}

/* The rotation by angle q about the unit axis a (Rodrigues; the exact sin/cos matrix for a coordinate axis). */
static void axis_rotation(const double *a, double q, double *R)
{
    double s = sin(q), c = cos(q), v = 1.0 - c;
    R[0] = c + v * a[0] * a[0];
    R[1] = v * a[0] * a[1] - s * a[2];
    R[2] = v * a[0] * a[2] + s * a[1];
    R[3] = v * a[1] * a[0] + s * a[2];
    R[4] = c + v * a[1] * a[1];
    R[5] = v * a[1] * a[2] - s * a[0];
    R[6] = v * a[2] * a[0] - s * a[1];
    R[7] = v * a[2] * a[1] + s * a[0];
    R[8] = c + v * a[2] * a[2];
}

/* Position p (3), Jacobian J (6 x n row-major, or NULL) and orientation R (9, or NULL) of the end-effector at q. */
static void chain_fk(const Chain *c, const double *q, double *p, double *J, double *R)
{
    double oR[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, ot[3] = {0, 0, 0}, tmp[9], Rq[9];
    double z[NMAX][3], o[NMAX][3];
    for (int i = 0; i < c->n; i++) {
        const double *Mi = c->joint + i * JOINT_STRIDE, *ti = Mi + 9, *ai = Mi + 12;
        for (int r = 0; r < 3; r++)
            ot[r] += oR[3 * r] * ti[0] + oR[3 * r + 1] * ti[1] + oR[3 * r + 2] * ti[2];
        mat_mul(oR, Mi, tmp);
        for (int r = 0; r < 3; r++) {
            z[i][r] = tmp[3 * r] * ai[0] + tmp[3 * r + 1] * ai[1] + tmp[3 * r + 2] * ai[2];
            o[i][r] = ot[r];
        }
        axis_rotation(ai, q[i], Rq);
        mat_mul(tmp, Rq, oR);
    }
    const double *te = c->ee + 9;
    for (int r = 0; r < 3; r++)
        p[r] = ot[r] + oR[3 * r] * te[0] + oR[3 * r + 1] * te[1] + oR[3 * r + 2] * te[2];
    if (R != NULL)
        mat_mul(oR, c->ee, R);
    if (J == NULL)
        return;
    int n = c->n;
    for (int i = 0; i < n; i++) {
        double d0 = p[0] - o[i][0], d1 = p[1] - o[i][1], d2 = p[2] - o[i][2];
        J[i] = z[i][1] * d2 - z[i][2] * d1;
        J[n + i] = z[i][2] * d0 - z[i][0] * d2;
        J[2 * n + i] = z[i][0] * d1 - z[i][1] * d0;
        J[3 * n + i] = z[i][0];
        J[4 * n + i] = z[i][1];
        J[5 * n + i] = z[i][2];
    }
}

#endif
