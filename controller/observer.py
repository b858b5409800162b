"""The joint-wise arithmetic of the momentum observer of ``controller.current_force`` (thesis section 4.4), one tick.

``observer_joints`` is the law as written, on plain floats (the reference); ``CurrentForce.update`` runs the same
function compiled (``controller/_kernel.c``: the same IEEE operations in the same order, bit for bit;
tests/test_tick_kernel_controller.py compares the two). Per joint i, with tau_m = k I:

- the direction of the last motion d_i: the velocity's sign while |dq_i| > ``moving``, else a play operator on q_i
  (width ``play_i`` around its anchor), which also sees motions too slow for the readout;
- once a joint moved, the play operator's anchor follows q and the blind band becomes the memory band;
- at_rest_i in [0, 1] from the low-passed velocity readout (a continuous blend: a switch on the noisy readout
  flips the dead zone on and off, a relay);
- the friction: sliding c sign(dq) + b dq, at rest the sliding friction of the last motion (a joint turning
  slowly against its last direction already slides the other way);
- the observer r = K_O (p - p(0) - int(tau_m - tau_f - g + C^T dq + r) dt), started where the statics put it;
- the soft dead zone of the blind band, scaled by at_rest, on r.
"""

from __future__ import annotations


def observer_joints(
    q: list[float], dq: list[float], cur: list[float], k: list[float], g: list[float], p: list[float],
    ct: list[float], Jx: list[float], Jy: list[float], Jz: list[float], w: tuple[float, float, float] | None,
    refl: list[float], coulomb: list[float], viscous: list[float], band: list[float], memory: list[float],
    play: list[float], d: list[float], anchor: list[float], blind: list[float], tau: list[float],
    integral: list[float], p0: list[float], r: list[float], v_f: list[float],
    va: float, inv: float, gain: float, dt_s: float, moving: float, started: bool,
) -> bool:  # fmt: skip
    """One tick of every joint: updates d, anchor, blind, tau, integral, p0, r (the residual after the dead zone) and
    v_f in place; True when the external torque is detectable (a joint slides, or its residual is outside its band).

    q, dq, cur: measured [rad, rad/s, A]; k: torque per amp [N m/A]; g: gravity torque; p: RNEA(q, 0, dq) = M dq + g
    (rigid bodies); ct: C^T dq [N m]; Jx, Jy, Jz: the Jacobian's translational rows, w: the payload's weight [N]
    (None: no payload); refl: rotor inertias; coulomb, viscous: sliding friction; band, memory: the dead zone's width
    before and after the first motion; play: the play operator's width [rad]; va: the velocity low-pass gain; inv:
    1 / moving; gain: K_O [1/s]; moving [rad/s]; started: False on the first update (then anchor = q)."""
    n = len(q)
    if not started:
        anchor[:] = q
    moved = False
    for i in range(n):
        over, v, wi = q[i] - anchor[i], dq[i], play[i]
        if over < -wi or v < -moving:
            d[i] = -1.0
            moved = True
        elif over > wi or v > moving:
            d[i] = 1.0
            moved = True
    detectable = False
    for i in range(n):
        v, gi = dq[i], g[i]
        pi = (p[i] - gi) + refl[i] * v
        if w is not None:  # the payload's gravity torque joins the arm's (not its momentum: a point mass)
            gi -= Jx[i] * w[0] + Jy[i] * w[1] + Jz[i] * w[2]
        if moved:
            qi, wi, ai = q[i], play[i], anchor[i]
            ai = qi - wi if qi - wi > ai else ai
            anchor[i] = qi + wi if qi + wi < ai else ai
            blind[i] = band[i] if d[i] == 0.0 else memory[i]
        vf = v_f[i] = v_f[i] + va * (v - v_f[i])
        at_rest = 1.0 - (vf if vf >= 0.0 else -vf) * inv
        at_rest = at_rest if at_rest > 0.0 else 0.0
        di = d[i]
        sign = (1.0 if v > 0.0 else -1.0) if v * di < 0.0 else di
        dp = ((k[i] * cur[i] - gi + ct[i]) - coulomb[i] * sign) - viscous[i] * v
        if started:
            integral[i] += (dp + tau[i]) * dt_s
            t = tau[i] = gain * (pi - p0[i] - integral[i])
        else:  # start where the statics put it: r = g - tau_m (+ friction), no transient
            t = tau[i] = -dp
            integral[i] = -t / gain
            p0[i] = pi
        width = blind[i]
        mag = t if t >= 0.0 else -t
        detectable = detectable or at_rest == 0.0 or mag > width
        shrink = (mag if mag < width else width) * at_rest
        r[i] = t - shrink if t > 0.0 else t + shrink if t < 0.0 else t - 0.0 * shrink
    return detectable
