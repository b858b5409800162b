/* The recursive Newton-Euler pass of controller/_chain.c over one scalar type, included once per type (dual numbers
   for derivatives, plain doubles where only values are needed: the same operations in the same order, so a double
   pass gives the real parts of a dual one bit for bit). The includer defines RNEA_NAME, RNEA_T and the operations
   LIFT (a double to RNEA_T), ADD, SUB, SCALE (double times RNEA_T), CROSS, MUL_RT and MUL_R (3-vectors, R row-major).

   tau (n) = M(q) a + C(q, v) v + [gravity] g(q) (pinocchio's RNEA on a revolute chain) over the joints' rotations R
   (joint_rotations). Spatial vectors in each joint's frame: motion (linear, angular), force (force, moment). */
static void RNEA_NAME(const Chain *c, const RNEA_T (*R)[9], const double *v, const double *a, int gravity, RNEA_T *tau)
{
    int n = c->n;
    RNEA_T vl[NMAX][3], vw[NMAX][3], al[NMAX][3], aw[NMAX][3], fl[NMAX][3], fn[NMAX][3];
    for (int i = 0; i < n; i++) {
        const double *Mi = c->joint + i * JOINT_STRIDE, *t = Mi + 9, *ax = Mi + 12, *inert = Mi + 15;
        const double x = ax[0], y = ax[1], z = ax[2];
        /* the parent's motion at this joint's origin, in its frame: (R^T (v + w x t), R^T w) */
        RNEA_T pv[3], pw[3], pa[3], paw[3], tmp[3], td[3] = {LIFT(t[0]), LIFT(t[1]), LIFT(t[2])};
        if (i == 0) {
            for (int k = 0; k < 3; k++) {
                pv[k] = pw[k] = paw[k] = LIFT(0.0);
                pa[k] = LIFT(gravity ? -c->gravity[k] : 0.0);
            }
        } else {
            CROSS(vw[i - 1], td, tmp);
            for (int k = 0; k < 3; k++)
                tmp[k] = ADD(vl[i - 1][k], tmp[k]);
            MUL_RT(R[i], tmp, pv);
            MUL_RT(R[i], vw[i - 1], pw);
            CROSS(aw[i - 1], td, tmp);
            for (int k = 0; k < 3; k++)
                tmp[k] = ADD(al[i - 1][k], tmp[k]);
            MUL_RT(R[i], tmp, pa);
            MUL_RT(R[i], aw[i - 1], paw);
        }
        if (i == 0) { /* the base: R^T of the (zero or gravity) acceleration */
            RNEA_T g0[3] = {pa[0], pa[1], pa[2]};
            MUL_RT(R[i], g0, pa);
        }
        RNEA_T s_v[3] = {LIFT(x * v[i]), LIFT(y * v[i]), LIFT(z * v[i])}, s_a[3] = {LIFT(x * a[i]), LIFT(y * a[i]), LIFT(z * a[i])};
        for (int k = 0; k < 3; k++) {
            vl[i][k] = pv[k];
            vw[i][k] = ADD(pw[k], s_v[k]);
        }
        /* a = X a_parent + S a_i + v x (S v_i): v x (0, w2) = (v_lin x w2, v_ang x w2) */
        RNEA_T c1[3], c2[3];
        CROSS(vl[i], s_v, c1);
        CROSS(vw[i], s_v, c2);
        for (int k = 0; k < 3; k++) {
            al[i][k] = ADD(pa[k], c1[k]);
            aw[i][k] = ADD(ADD(paw[k], s_a[k]), c2[k]);
        }
        /* f = I a + v x* (I v), I at the joint's origin from mass m, com cm, inertia Ic about the com */
        double m = inert[0];
        RNEA_T cm[3] = {LIFT(inert[1]), LIFT(inert[2]), LIFT(inert[3])}, Ic[9];
        for (int k = 0; k < 9; k++)
            Ic[k] = LIFT(inert[4 + k]);
        RNEA_T Iv_l[3], Iv_n[3], Ia_l[3], Ia_n[3];
        for (int pass = 0; pass < 2; pass++) {
            RNEA_T *lin = pass ? al[i] : vl[i], *ang = pass ? aw[i] : vw[i];
            RNEA_T *out_l = pass ? Ia_l : Iv_l, *out_n = pass ? Ia_n : Iv_n, cw[3], lw[3], icw[3], ccl[3];
            CROSS(cm, ang, cw); /* linear: m (v - c x w) */
            for (int k = 0; k < 3; k++)
                lw[k] = SCALE(m, SUB(lin[k], cw[k]));
            MUL_R(Ic, ang, icw); /* angular: Ic w + c x linear */
            CROSS(cm, lw, ccl);
            for (int k = 0; k < 3; k++) {
                out_l[k] = lw[k];
                out_n[k] = ADD(icw[k], ccl[k]);
            }
        }
        RNEA_T wf[3], wn[3], vf[3]; /* v x* (f, n) = (w x f, w x n + v x f) */
        CROSS(vw[i], Iv_l, wf);
        CROSS(vw[i], Iv_n, wn);
        CROSS(vl[i], Iv_l, vf);
        for (int k = 0; k < 3; k++) {
            fl[i][k] = ADD(Ia_l[k], wf[k]);
            fn[i][k] = ADD(ADD(Ia_n[k], wn[k]), vf[k]);
        }
    }
    for (int i = n - 1; i >= 0; i--) {
        const double *Mi = c->joint + i * JOINT_STRIDE, *t = Mi + 9, *ax = Mi + 12;
        tau[i] = ADD(ADD(SCALE(ax[0], fn[i][0]), SCALE(ax[1], fn[i][1])), SCALE(ax[2], fn[i][2]));
        if (i == 0)
            break;
        RNEA_T Rf[3], Rn[3], tf[3], td[3] = {LIFT(t[0]), LIFT(t[1]), LIFT(t[2])}; /* to the parent: (R f, R n + t x R f) */
        MUL_R(R[i], fl[i], Rf);
        MUL_R(R[i], fn[i], Rn);
        CROSS(td, Rf, tf);
        for (int k = 0; k < 3; k++) {
            fl[i - 1][k] = ADD(fl[i - 1][k], Rf[k]);
            fn[i - 1][k] = ADD(ADD(fn[i - 1][k], Rn[k]), tf[k]);
        }
    }
}
