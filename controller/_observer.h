/* The momentum observer's joint-wise law (controller.observer.observer_joints, statement for statement) on doubles,
   included by controller/_kernel.c (observer_joints on Python lists) and controller/_chain.c (current_force, the whole
   estimate from currents in one call). The includer includes pyfloats.h first and defines NMAX. */
#ifndef CONTROLLER_OBSERVER_H
#define CONTROLLER_OBSERVER_H

/* observer_joints' arguments, in its order: the rows of a[] (O_W and the scalars after O_VF are not rows). */
enum { O_Q, O_DQ, O_CUR, O_K, O_G, O_P, O_CT, O_JX, O_JY, O_JZ, O_W, O_REFL, O_COUL, O_VISC, O_BAND, O_MEM,
       O_PLAY, O_D, O_ANCHOR, O_BLIND, O_TAU, O_INTEG, O_P0, O_R, O_VF, O_VA, O_INV, O_GAIN, O_DT, O_MOVING,
       O_STARTED, O_NARGS };

/* One tick over the rows a[O_Q..O_VF] of n joints (O_D..O_VF updated in place); payload: the weight (w0, w1, w2)
   [N] acts through a[O_JX..O_JZ]. *detectable set; -1 with ZeroDivisionError when a start meets gain 0. */
static int observer_core(Py_ssize_t n, double (*a)[NMAX], int payload, double w0, double w1, double w2, double va,
                         double inv, double gain, double dt, double moving, int started, int *detectable_out)
{
    double *q = a[O_Q], *dq = a[O_DQ], *cur = a[O_CUR], *k = a[O_K], *g = a[O_G], *p = a[O_P], *ct = a[O_CT];
    double *Jx = a[O_JX], *Jy = a[O_JY], *Jz = a[O_JZ], *refl = a[O_REFL], *coulomb = a[O_COUL], *viscous = a[O_VISC];
    double *band = a[O_BAND], *memory = a[O_MEM], *play = a[O_PLAY], *d = a[O_D], *anchor = a[O_ANCHOR];
    double *blind = a[O_BLIND];
    double *tau = a[O_TAU], *integral = a[O_INTEG], *p0 = a[O_P0], *r = a[O_R], *v_f = a[O_VF];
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
                return -1;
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
    *detectable_out = detectable;
    return 0;
}

#endif
