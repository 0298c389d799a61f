#!/usr/bin/env python3
"""The baseline of `teleop bench`'s simulation section: a straightforward NumPy
simulation of the paper's nominal case (docs/model.md, sections 1-5 and 10), the
proposed scheme and the delay-free target loop, 20 s at 1 ms, written from the model
document alone: state vectors and matrices as NumPy arrays, one Python loop over the
steps, RK4, both sides' copies of the predictor pair, their histories interpolated
linearly, the delay measured from stamps (`estimate = "measured"`), and a channel that
releases a sample stamped s at the t with t - T(t) = s (arrival convention).

It does the work `teleop sim scenarios/paper-nominal.toml --scheme proposed --trace
csv` does, without writing the trace: it prints one JSON line with its wall time and
the RMS errors, which must equal the Rust simulation's (bench checks them).

    python3 bench/numpy_sim.py
"""

import json
import math
import sys
import time
from collections import deque

import numpy as np

# scenarios/paper-nominal.toml
MM, BM, KM, ALPHA, BETA, XM0 = 0.03, 0.5, 2.0, 0.5, 1.0, 0.1
MS, BS, KS, KF, BW, KW, XS0 = 0.04, 0.5, 4.0, 2.0, 0.2, 0.5, 0.1
MHD, BHD, KHD, MHN, BHN, KHN = 1.0, 3.0, 1.0, 0.5, 0.5, 1.0
SIGMA1, DELTA, FN = 0.2, 0.1, 0.1
STEP_NS, STEPS = 1_000_000, 20_000


def fhext(t):
    return 5.0 * math.sin(t)


def delay_s(t):
    """Both directions: T(t) = 0.4 + 0.2 sin t."""
    return 0.4 + 0.2 * math.sin(t)


def friction(v):
    return SIGMA1 * v + FN * math.atan(v / DELTA)


# Operator filter Gh = d + (n1 s + n0)/(s^2 + bh s + kh) (section 1).
D, BH, KH = MHN / MHD, BHD / MHD, KHD / MHD
N1, N0 = BHN / MHD - D * BH, KHN / MHD - D * KH


def gh_out(w, xm):
    return D * xm + N0 * w[0] + N1 * w[1]


# Closed-loop models in observable canonical form (section 3), ascending powers.
def canonical(den, nums):
    n = len(den) - 1
    lead = den[n]
    a = np.zeros((n, n))
    for i in range(n):
        a[i, n - 1] = -den[i] / lead
        if i > 0:
            a[i, i - 1] = 1.0
    bs = [np.array([num[i] / lead if i < len(num) else 0.0 for i in range(n)]) for num in nums]
    return a, bs


dh, nh, pm = [KHD, BHD, MHD], [KHN, BHN, MHN], [KM, BM, MM]
master_den = np.polynomial.polynomial.polymul(pm, dh)
master_den[: len(nh)] -= (1.0 - ALPHA) * np.array(nh)
AM, (B_M, B_F, B_NM) = canonical(
    master_den,
    [np.polynomial.polynomial.polymul([0.0, 1.0], dh) * BETA * SIGMA1, np.array(dh) * (1.0 - ALPHA), np.array(dh) * BETA * FN],
)
A_S, (B_S, B_NS) = canonical([KS, BS + KF * SIGMA1, MS], [[KW, BW], [-KF * FN]])


def predictor_rates(z, xs_d, xm_d, fhext_d, xshat_h, xmhat_h, fnm_held):
    """Section 4: both predictors' rates, vmhat, vshat and Fehat = friction(vshat)."""
    zm, zs = z[:4], z[4:]
    uss = zm[3] + xm_d - xmhat_h
    as_zs = A_S @ zs
    vshat = as_zs[1] + B_S[1] * uss
    atan_v = math.atan(vshat / DELTA)
    dzs = np.array([as_zs[0] + B_S[0] * uss + B_NS[0] * atan_v, vshat])
    usm = zs[1] + xs_d - xshat_h
    dzm = AM @ zm + B_M * usm + B_F * fhext_d + B_NM * (atan_v + fnm_held)
    return np.concatenate([dzm, dzs]), dzm[3], vshat, SIGMA1 * vshat + FN * atan_v


class History:
    """Values pushed at every grid time from 0; rest before 0, linear between, the
    newest after."""

    def __init__(self, rest):
        self.rest = np.array(rest, dtype=float)
        self.v = np.zeros((STEPS + 1, len(rest)))
        self.n = 0

    def push(self, values):
        self.v[self.n] = values
        self.n += 1

    def at(self, t_ns):
        if t_ns < 0 or self.n == 0:
            return self.rest
        if t_ns >= (self.n - 1) * STEP_NS:
            return self.v[self.n - 1]
        i, r = divmod(t_ns, STEP_NS)
        if r == 0:
            return self.v[i]
        return self.v[i] + (self.v[i + 1] - self.v[i]) * (r / STEP_NS)


def release_ns(stamp_ns):
    """Arrival convention: the t with t - T(t) = s, by Newton from T(s) (section 10)."""
    x = stamp_ns
    u = delay_s(x * 1e-9) * 1e9
    for _ in range(50):
        t = (x + u) * 1e-9
        f = u - delay_s(t) * 1e9
        if abs(f) <= 1e-3:
            break
        u -= f / (1.0 - 0.2 * math.cos(t))
    return stamp_ns + round(u)


def rk4(f, x, z, t, h):
    k1, l1, aux = f(t, x, z)
    k2, l2, _ = f(t + 0.5 * h, x + 0.5 * h * k1, z + 0.5 * h * l1)
    k3, l3, _ = f(t + 0.5 * h, x + 0.5 * h * k2, z + 0.5 * h * l2)
    k4, l4, _ = f(t + h, x + h * k3, z + h * l3)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), z + h / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4), aux


class Side:
    def __init__(self, master):
        self.master = master
        self.x = np.array([XM0, 0.0, 0.0, 0.0]) if master else np.array([XS0, 0.0])
        self.z = np.zeros(6)
        self.z[3], self.z[5] = XM0, XS0
        self.sent = History([XM0, 0.0, 0.0] if master else [XS0, 0.0, 0.0])
        self.pred = History([XM0, 0.0, XS0, 0.0])
        self.freshest = None  # (stamp_ns, x, v, force)

    def step(self, t_ns, arrived):
        for s in arrived:
            if self.freshest is None or s[0] > self.freshest[0]:
                self.freshest = s
        if self.freshest is None:
            lookup = -1
            rx, rv, rf = (XS0 if self.master else XM0), 0.0, 0.0
        else:
            lookup = t_ns - max(t_ns - self.freshest[0], 0)
            _, rx, rv, rf = self.freshest
        own = self.sent.at(lookup)
        h_pred = self.pred.at(lookup)
        xmhat_h, vmhat_h, xshat_h, vshat_h = h_pred
        if self.master:
            xs_d, vs_d, xm_d, fhext_d = rx, rv, own[0], own[2]
        else:
            xs_d, vs_d, xm_d, fhext_d = own[0], own[1], rx, rf
        fnm_held = math.atan(vs_d / DELTA) - math.atan(vshat_h / DELTA)
        held = (xs_d, xm_d, fhext_d, xshat_h, xmhat_h, fnm_held)
        t = t_ns * 1e-9

        if self.master:
            fehat_h = friction(vshat_h)

            def rates(tt, x, z):
                xm, vm, w = x[0], x[1], x[2:]
                fh = gh_out(w, xm) + fhext(tt)
                dz, vmhat, vshat, fehat = predictor_rates(z, *held)
                um = -ALPHA * fh - BM * vm - KM * xm + BETA * fehat + BETA * (rf - fehat_h)
                dx = np.array([vm, (um + fh) / MM, w[1], -KH * w[0] - BH * w[1] + xm])
                return dx, dz, (vmhat, vshat, fhext(tt))
        else:

            def rates(tt, x, z):
                xs, vs = x[0], x[1]
                fe = friction(vs)
                dz, vmhat, vshat, _ = predictor_rates(z, *held)
                us = (1.0 - KF) * fe - BS * vs - KS * xs + BW * vmhat + KW * z[3]
                us += BW * (rv - vmhat_h) + KW * (rx - xmhat_h)
                return np.array([vs, (us - fe) / MS]), dz, (vmhat, vshat, fe)

        x_next, z_next, (vmhat, vshat, force) = rk4(rates, self.x, self.z, t, STEP_NS * 1e-9)
        sample = (t_ns, self.x[0], self.x[1], force)
        self.sent.push([self.x[0], self.x[1], force])
        self.pred.push([self.z[3], vmhat, self.z[5], vshat])
        self.x, self.z = x_next, z_next
        return sample


def target_loop():
    """The delay-free loop of eqs. (1)-(3) and (5) with direct feedback (section 2)."""

    def rates(t, x):
        xm, vm, w, xs, vs = x[0], x[1], x[2:4], x[4], x[5]
        fh = gh_out(w, xm) + fhext(t)
        fe = friction(vs)
        um = -ALPHA * fh - BM * vm - KM * xm + BETA * fe
        us = (1.0 - KF) * fe - BS * vs - KS * xs + BW * vm + KW * xm
        return np.array([vm, (um + fh) / MM, w[1], -KH * w[0] - BH * w[1] + xm, vs, (us - fe) / MS])

    x = np.array([XM0, 0.0, 0.0, 0.0, XS0, 0.0])
    h = STEP_NS * 1e-9
    out = np.zeros((STEPS + 1, 2))
    for k in range(STEPS + 1):
        out[k] = x[0], x[4]
        t = k * h
        k1 = rates(t, x)
        k2 = rates(t + 0.5 * h, x + 0.5 * h * k1)
        k3 = rates(t + 0.5 * h, x + 0.5 * h * k2)
        k4 = rates(t + h, x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return out


def main():
    started = time.perf_counter()
    target = target_loop()
    master, slave = Side(True), Side(False)
    m2s, s2m = deque(), deque()  # (release_ns, sample), releases increase
    err = np.zeros((STEPS + 1, 2))
    for k in range(STEPS + 1):
        t_ns = k * STEP_NS
        to_master, to_slave = [], []
        while s2m and s2m[0][0] <= t_ns:
            to_master.append(s2m.popleft()[1])
        while m2s and m2s[0][0] <= t_ns:
            to_slave.append(m2s.popleft()[1])
        err[k] = master.x[0] - target[k, 0], slave.x[0] - target[k, 1]
        ms = master.step(t_ns, to_master)
        ss = slave.step(t_ns, to_slave)
        m2s.append((release_ns(t_ns), ms))
        s2m.append((release_ns(t_ns), ss))
    took = time.perf_counter() - started
    rms = np.sqrt(np.mean(err**2, axis=0))
    print(json.dumps({"seconds": took, "steps": STEPS + 1, "rms_exm": rms[0], "rms_exs": rms[1]}))


if __name__ == "__main__":
    sys.exit(main())
