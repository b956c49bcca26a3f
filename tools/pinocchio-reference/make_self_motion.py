#!/usr/bin/env python3
"""Write tests/fixtures/paper1_self_motion.json: a Pinocchio reference for experiment 1.

Usage: make_self_motion.py INPUT.json (run it through make_self_motion.sh, which sets up the
pinned venv). INPUT.json is the report.json of `teleimp experiment paper-1 --out DIR`; this
script reads experiment_1.posture_a/b/c, experiment_1.k_s, choices.w, choices.payload_kg and
choices.k_h from it.

It traces the self-motion (the 1-D set of q that holds the full 6-D flange pose) with its own
predictor-corrector: a step of H along the unit null vector of the flange Jacobian, then Newton
steps with the pseudo-inverse until the pose error is below 1e-12. Along it, it computes

* the gravity effort C_g(q) = tau_g^T W tau_g: the basin minimum reached by descent from
  posture_a, and the minimum and maximum over the whole closed loop through posture_a;
* the stiffness error e(q) = ||K_h - k M^-1||_F with M = J K_s^-1 J^T and the best k: its local
  minimum nearest posture_c on the self-motion of posture_c.

The gradient of C_g is 2 (d tau_g / dq)^T W tau_g with d tau_g / dq from
pin.computeGeneralizedGravityDerivatives (checked against central differences). Extrema are
refined as the root (by bisection) of the derivative along the curve. Deterministic: no
randomness.

Arc length is the length of the curve in q (sum of the chords of the steps). Its sign follows
the canonical orientation of the null space: the tangent n with det([J; n^T]) > 0 points to +arc.
Joint limits are checked on q wrapped to (-pi, pi].
"""
import json
import math
import pathlib
import sys

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from make_fixture import GRAVITY, REPO, URDF, build_model  # noqa: E402  (same model building)

OUT = REPO / "tests/fixtures/paper1_self_motion.json"
FLANGE = "lwr_flange_link"
PAYLOAD_COM = [0.0, 0.0, 0.06]  # flange frame, m
H = 0.002  # predictor step, rad of arc in q
NEWTON_TOL = 1e-12  # pose error norm (m and rad stacked)
POSE_HELD_TOL = 1e-9  # m / rad, checked on every traced point
MAX_LOOP_ARC = 2.0 * math.pi * 3.0
CLOSE_TOL = 1e-6
PROFILE_EVERY = 25  # samples, 25 * H = 0.05 rad
C_HALF_RANGE = 0.5  # rad of arc each side of posture_c
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def vec(v):
    return [float(x) for x in np.asarray(v).ravel()]


def wrap(q):
    """Angles wrapped to (-pi, pi]."""
    q = np.asarray(q, dtype=float)
    return np.pi - np.mod(np.pi - q, 2.0 * np.pi)


class Arm:
    def __init__(self, payload_kg, w_choice, k_s, k_h):
        self.model = build_model(payload_kg, PAYLOAD_COM)
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(FLANGE)
        self.lo = self.model.lowerPositionLimit.copy()
        self.hi = self.model.upperPositionLimit.copy()
        self.tau_max = self.model.effortLimit.copy()
        if w_choice == "identity":
            self.w = np.eye(7)
        elif w_choice == "inverse-torque-squared":
            self.w = np.diag(1.0 / self.tau_max**2)
        else:
            raise ValueError(f"unknown choices.w {w_choice!r}")
        self.k_s_inv = np.diag(1.0 / np.asarray(k_s, dtype=float))
        self.k_h = np.asarray(k_h, dtype=float)
        assert self.k_h.shape == (6, 6)

    # kinematics
    def pose(self, q):
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.fid].copy()

    def jac(self, q):
        return pin.computeFrameJacobian(self.model, self.data, q, self.fid, LWA).copy()

    def pose_err(self, q, target):
        """Target minus current: position (world) and rotation vector (world), as LWA twists."""
        m = self.pose(q)
        dp = target.translation - m.translation
        dw = pin.log3(target.rotation @ m.rotation.T)
        return np.concatenate([dp, dw])

    def correct(self, q, target):
        """Newton with the Jacobian pseudo-inverse (minimum-norm steps, orthogonal to the null space)."""
        q = np.array(q, dtype=float)
        for _ in range(30):
            e = self.pose_err(q, target)
            if np.linalg.norm(e) < NEWTON_TOL:
                return q
            q = q + np.linalg.lstsq(self.jac(q), e, rcond=None)[0]
        raise RuntimeError(f"Newton corrector did not converge: |e| = {np.linalg.norm(e):.3e}")

    def tangent(self, q, ref=None):
        """Unit null vector of J; sign: along ref if given, else canonical (det([J; n]) > 0)."""
        j = self.jac(q)
        _, s, vt = np.linalg.svd(j)
        n = vt[-1].copy()
        if ref is not None:
            if n @ ref < 0.0:
                n = -n
        elif np.linalg.det(np.vstack([j, n])) < 0.0:
            n = -n
        return n, float(s[-1])

    def orientation(self, q, n):
        """+1 if n is the canonical (+arc) orientation of the null space at q, else -1."""
        return 1 if np.linalg.det(np.vstack([self.jac(q), n])) > 0.0 else -1

    def inside(self, q):
        qw = wrap(q)
        return bool(np.all(qw >= self.lo) and np.all(qw <= self.hi))

    # costs
    def tau_g(self, q):
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def c_g(self, q):
        g = self.tau_g(q)
        return float(g @ self.w @ g)

    def grad_c_g(self, q):
        g = self.tau_g(q)
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q).copy()
        return 2.0 * dg.T @ self.w @ g

    def stiffness(self, q):
        j = self.jac(q)
        m_inv = np.linalg.inv(j @ self.k_s_inv @ j.T)
        k = float(np.sum(self.k_h * m_inv) / np.sum(m_inv * m_inv))
        e = float(np.linalg.norm(self.k_h - k * m_inv, "fro"))
        return e, k


class Tracer:
    """Predictor-corrector on the self-motion of `target`, with pose-held checks on every point."""

    def __init__(self, arm, target):
        self.arm = arm
        self.target = target
        self.max_pose_err = (0.0, 0.0)
        self.min_sv = math.inf
        self.max_chord = 0.0

    def check(self, q):
        m = self.arm.pose(q)
        dp = float(np.linalg.norm(m.translation - self.target.translation))
        dr = float(np.linalg.norm(pin.log3(self.target.rotation @ m.rotation.T)))
        assert dp < POSE_HELD_TOL and dr < POSE_HELD_TOL, (dp, dr)
        self.max_pose_err = (max(self.max_pose_err[0], dp), max(self.max_pose_err[1], dr))

    def at(self, q, t, sigma):
        """The curve point reached from (q, t) by a predictor of length sigma; with its tangent."""
        qn = self.arm.correct(q + sigma * t, self.target)
        tn, sv = self.arm.tangent(qn, t)
        self.min_sv = min(self.min_sv, sv)
        return qn, tn

    def step(self, q, t, h=H):
        qn, tn = self.at(q, t, h)
        d = qn - q
        # No branch jump: the step goes forward and the tangent turns by far less than 90 deg.
        assert d @ t > 0.9 * h and tn @ t > 0.99, (d @ t, tn @ t)
        self.check(qn)
        self.max_chord = max(self.max_chord, float(np.linalg.norm(d)))
        return qn, tn, float(np.linalg.norm(d))

    def refine_root(self, q, t, f, lo, hi, iters=60):
        """Bisection for f(q(sigma), t(sigma)) = 0, sigma in [lo, hi] from (q, t); f changes sign."""
        flo = f(*self.at(q, t, lo))
        fhi = f(*self.at(q, t, hi))
        assert flo * fhi <= 0.0, (lo, hi, flo, fhi)
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            fm = f(*self.at(q, t, mid))
            if (fm <= 0.0) == (flo <= 0.0):
                lo, flo = mid, fm
            else:
                hi = mid
            if hi - lo < 1e-14:
                break
        sigma = 0.5 * (lo + hi)
        qs, ts = self.at(q, t, sigma)
        self.check(qs)
        offset = math.copysign(float(np.linalg.norm(qs - q)), sigma)
        return qs, ts, offset

    def refine_extremum(self, q, t, dfun):
        """Stationary point of a function along the curve near q (within about one step)."""
        d0 = dfun(q, t)
        dp = dfun(*self.at(q, t, 1.5 * H))
        dm = dfun(*self.at(q, t, -1.5 * H))
        if d0 * dp <= 0.0:
            return self.refine_root(q, t, dfun, 0.0, 1.5 * H)
        assert d0 * dm <= 0.0, (dm, d0, dp)
        return self.refine_root(q, t, dfun, -1.5 * H, 0.0)

    def limit_crossing(self, q, t, h):
        """Between q (one side of the limits) and the step h from it: where a joint limit is crossed."""
        arm = self.arm
        q1, _ = self.at(q, t, h)
        qw0, qw1 = wrap(q), wrap(q1)
        for j in range(7):
            for bound, name in ((arm.lo[j], "lower"), (arm.hi[j], "upper")):
                if (qw0[j] - bound) * (qw1[j] - bound) < 0.0 and abs(qw0[j] - qw1[j]) < 1.0:
                    f = lambda qq, tt, j=j, b=bound: float(wrap(qq)[j] - b)  # noqa: E731
                    qs, ts, off = self.refine_root(q, t, f, 0.0, h)
                    return {"joint": j + 1, "bound": name, "q": vec(wrap(qs))}, qs, ts, off
        raise AssertionError("limit status changed but no crossing found")


def c_g_slope(arm):
    return lambda q, t: float(arm.grad_c_g(q) @ t)


def e_slope(arm, tracer, delta=1e-5):
    def f(q, t):
        ep = arm.stiffness(tracer.at(q, t, delta)[0])[0]
        em = arm.stiffness(tracer.at(q, t, -delta)[0])[0]
        return (ep - em) / (2.0 * delta)
    return f


def check_gradient(arm, q):
    """Analytic grad C_g against central differences in each joint."""
    g = arm.grad_c_g(q)
    fd = np.zeros(7)
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = 1e-6
        fd[i] = (arm.c_g(q + dq) - arm.c_g(q - dq)) / 2e-6
    assert np.allclose(g, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(g))), (g, fd)


def descend(arm, q_a):
    """From posture_a, downhill in C_g along the self-motion until C_g stops decreasing."""
    tr = Tracer(arm, arm.pose(q_a))
    n0, _ = arm.tangent(q_a)  # canonical, +arc
    slope = float(arm.grad_c_g(q_a) @ n0)
    # The same slope by central differences of C_g along the curve.
    fd = (arm.c_g(tr.at(q_a, n0, 1e-5)[0]) - arm.c_g(tr.at(q_a, n0, -1e-5)[0])) / 2e-5
    assert abs(fd - slope) < 1e-6 * max(1.0, abs(slope)), (fd, slope)
    sign = -1 if slope > 0.0 else 1
    t = sign * n0
    q, c, arc = q_a.copy(), arm.c_g(q_a), 0.0
    assert arm.inside(q)
    limit = None
    steps = 0
    while True:
        qn, tn, ds = tr.step(q, t)
        steps += 1
        if not arm.inside(qn):
            limit, q, t, off = tr.limit_crossing(q, t, H)
            arc += off
            c = arm.c_g(q)
            break
        cn = arm.c_g(qn)
        if cn >= c:
            # q is the lowest sample; the minimum lies within one step of it.
            q, t, off = tr.refine_extremum(q, t, c_g_slope(arm))
            arc += off
            c = arm.c_g(q)
            break
        q, t, c, arc = qn, tn, cn, arc + ds
        assert steps * H < MAX_LOOP_ARC, "descent did not stop"
    return {
        "downhill_direction": sign,
        "slope_at_a": slope,
        "c_g_basin_min": c,
        "q_basin_min": vec(q),
        "arc_travelled": arc,
        "stopped_by_joint_limit": limit is not None,
        "joint_limit_event": limit,
        "max_pose_error_m": tr.max_pose_err[0],
        "max_pose_error_rad": tr.max_pose_err[1],
    }


def trace_loop(arm, q_a):
    """The whole closed self-motion loop through posture_a, in the +arc direction."""
    tr = Tracer(arm, arm.pose(q_a))
    t, _ = arm.tangent(q_a)
    pts = [(0.0, q_a.copy(), t.copy())]
    q, arc = q_a.copy(), 0.0
    closed = False
    while arc < MAX_LOOP_ARC:
        q, t, ds = tr.step(q, t)
        arc += ds
        dist = float(np.linalg.norm(wrap(q - q_a)))
        if arc > 10 * H and dist < 1.5 * H:
            # Close on posture_a: move along the curve by the tangential offset to it.
            for _ in range(8):
                sigma = float(wrap(q_a - q) @ t)
                qn, t = tr.at(q, t, sigma)
                arc += math.copysign(float(np.linalg.norm(qn - q)), sigma)
                q = qn
                dist = float(np.linalg.norm(wrap(q - q_a)))
                if dist < 1e-12:
                    break
            closed = dist < CLOSE_TOL
            break
        pts.append((arc, q.copy(), t.copy()))
    assert closed, f"self-motion loop did not close within {MAX_LOOP_ARC} rad (dist {dist})"
    tr.check(q)
    length = arc
    winding = [int(round(x)) for x in (q - q_a) / (2.0 * math.pi)]
    # The tangent at the end must match the one at the start.
    assert t @ pts[0][2] > 1.0 - 1e-9

    cs = [arm.c_g(p[1]) for p in pts]
    ins = [arm.inside(p[1]) for p in pts]
    n = len(pts)

    # Joint-limit crossings (closed loop: segment n-1 -> 0 included).
    events, candidates = [], []
    for k in range(n):
        k1 = (k + 1) % n
        if ins[k] != ins[k1]:
            arc_k, qk, tk = pts[k]
            h = (pts[k1][0] if k1 else length) - arc_k
            ev, qs, _, off = tr.limit_crossing(qk, tk, h)
            ev["arc"] = arc_k + off
            ev["entering_limits"] = not ins[k]
            ev["c_g"] = arm.c_g(qs)
            events.append(ev)
            candidates.append((arm.c_g(qs), arc_k + off, qs, "joint limit"))

    # Interior local extrema of C_g among the samples inside the limits, refined.
    slope = c_g_slope(arm)
    extrema = []
    for k in range(n):
        cm, c0, cp = cs[k - 1], cs[k], cs[(k + 1) % n]
        if not ins[k]:
            continue
        if (c0 < cm and c0 <= cp) or (c0 > cm and c0 >= cp):
            kind = "min" if c0 < cm else "max"
            arc_k, qk, tk = pts[k]
            qs, _, off = tr.refine_extremum(qk, tk, slope)
            if not arm.inside(qs):
                continue
            a = (arc_k + off) % length
            extrema.append({"kind": kind, "arc": a, "c_g": arm.c_g(qs), "q": vec(wrap(qs))})
            candidates.append((arm.c_g(qs), a, qs, kind))
    assert candidates, "no point of the loop inside the joint limits"
    cmin = min(candidates, key=lambda x: x[0])
    cmax = max(candidates, key=lambda x: x[0])
    # The refined extrema bound every sample inside the limits.
    cin = [c for c, i in zip(cs, ins) if i]
    assert cmin[0] <= min(cin) + 1e-9 and cmax[0] >= max(cin) - 1e-9

    profile = [[pts[k][0], cs[k]] for k in range(0, n, PROFILE_EVERY)]
    return {
        "length": length,
        "closure_error": dist,
        "winding": winding,
        "samples": n,
        "all_inside_limits": all(ins) and not events,
        "joint_limit_events": events,
        "c_g_min": cmin[0], "arc_min": cmin[1], "q_min": vec(wrap(cmin[2])), "min_at": cmin[3],
        "c_g_max": cmax[0], "arc_max": cmax[1], "q_max": vec(wrap(cmax[2])), "max_at": cmax[3],
        "local_extrema": extrema,
        "min_singular_value": tr.min_sv,
        "max_step_chord": tr.max_chord,
        "max_pose_error_m": tr.max_pose_err[0],
        "max_pose_error_rad": tr.max_pose_err[1],
        "profile_every_rad": PROFILE_EVERY * H,
        "profile": profile,
    }


def stiffness_near_c(arm, q_c):
    """Local minimum of e nearest posture_c on posture_c's self-motion, within 0.5 rad either side."""
    tr = Tracer(arm, arm.pose(q_c))
    n0, _ = arm.tangent(q_c)
    samples = [(0.0, q_c.copy(), n0.copy())]
    events = []
    for sign in (1, -1):
        q, t, arc = q_c.copy(), sign * n0, 0.0
        while arc < C_HALF_RANGE:
            qn, tn, ds = tr.step(q, t)
            if arm.inside(q) != arm.inside(qn):
                ev, _, _, off = tr.limit_crossing(q, t, H)
                ev["arc"] = sign * (arc + off)
                events.append(ev)
            q, t, arc = qn, tn, arc + ds
            samples.append((sign * arc, q.copy(), sign * t))  # stored tangents point to +arc
    samples.sort(key=lambda s: s[0])
    es = [arm.stiffness(s[1])[0] for s in samples]
    best = None
    for k in range(1, len(samples) - 1):
        if es[k] < es[k - 1] and es[k] <= es[k + 1]:
            if best is None or abs(samples[k][0]) < abs(samples[best][0]):
                best = k
    e_c, k_c = arm.stiffness(q_c)
    out = {
        "e_c": e_c, "k_best_c": k_c,
        "traced_arc": [samples[0][0], samples[-1][0]],
        "joint_limit_events": events,
    }
    if best is None:
        out.update({"e_local_min": None, "q_local_min": None, "arc_offset": None})
    else:
        arc_k, qk, tk = samples[best]
        qs, _, off = tr.refine_extremum(qk, tk, e_slope(arm, tr))
        e_min, k_min = arm.stiffness(qs)
        assert e_min <= es[best] + 1e-9
        out.update({
            "e_local_min": e_min, "k_best_local_min": k_min, "q_local_min": vec(qs),
            "arc_offset": arc_k + off, "local_min_inside_limits": arm.inside(qs),
        })
    out["max_pose_error_m"] = tr.max_pose_err[0]
    out["max_pose_error_rad"] = tr.max_pose_err[1]
    out["min_singular_value"] = tr.min_sv
    return out


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: make_self_motion.py INPUT.json")
    with open(sys.argv[1]) as f:
        inp = json.load(f)
    summ, ch = inp["experiment_1"], inp["choices"]
    q_a = np.array(summ["posture_a"], dtype=float)
    q_b = np.array(summ["posture_b"], dtype=float)
    q_c = np.array(summ["posture_c"], dtype=float)
    k_s = [float(x) for x in summ["k_s"]]
    w_choice = ch["w"]
    payload = float(ch["payload_kg"])
    k_h = [[float(x) for x in row] for row in ch["k_h"]]
    for q in (q_a, q_b, q_c):
        assert q.shape == (7,)

    arm = Arm(payload, w_choice, k_s, k_h)
    for name, q in (("posture_a", q_a), ("posture_b", q_b), ("posture_c", q_c)):
        assert arm.inside(q), f"{name} is outside the joint limits"
    check_gradient(arm, q_a)
    check_gradient(arm, q_c)

    # C_g at posture_a from a fresh model and data, and through RNEA.
    fresh = Arm(payload, w_choice, k_s, k_h)
    c_g_a = arm.c_g(q_a)
    g_rnea = pin.rnea(fresh.model, fresh.data, q_a, np.zeros(7), np.zeros(7))
    assert abs(fresh.c_g(q_a) - c_g_a) < 1e-9 * c_g_a
    assert abs(float(g_rnea @ fresh.w @ g_rnea) - c_g_a) < 1e-9 * c_g_a

    descent = descend(arm, q_a)
    loop = trace_loop(arm, q_a)
    # The descent ends on a point of the loop: the basin minimum is one of its refined minima.
    if not descent["stopped_by_joint_limit"]:
        ok = [x for x in loop["local_extrema"]
              if x["kind"] == "min" and abs(x["c_g"] - descent["c_g_basin_min"]) < 1e-9 * c_g_a
              and np.linalg.norm(wrap(np.array(x["q"]) - np.array(descent["q_basin_min"]))) < 1e-6]
        assert ok, "basin minimum of the descent not found on the loop"
    assert loop["c_g_min"] <= descent["c_g_basin_min"] + 1e-9 * c_g_a

    pa, pb = arm.pose(q_a), arm.pose(q_b)
    stiff = stiffness_near_c(arm, q_c)
    e_a, k_a = arm.stiffness(q_a)
    e_b, k_b = arm.stiffness(q_b)

    fixture = {
        "generator": f"pinocchio {pin.__version__}, make_self_motion.py",
        "pinocchio_version": pin.__version__,
        "urdf": URDF,
        "gravity": GRAVITY,
        "frame": FLANGE,
        "jacobian": "LOCAL_WORLD_ALIGNED",
        "payload_com_flange": PAYLOAD_COM,
        "inputs": {
            "posture_a": vec(q_a), "posture_b": vec(q_b), "posture_c": vec(q_c),
            "k_s": k_s, "w": w_choice, "payload_kg": payload, "k_h": k_h,
        },
        "method": {
            "step_rad": H,
            "newton_tol": NEWTON_TOL,
            "gradient": "pinocchio computeGeneralizedGravityDerivatives",
            "arc_sign": "+arc along the null vector n of J with det([J; n^T]) > 0",
            "joint_limits": "checked on q wrapped to (-pi, pi]",
        },
        "c_g_a": c_g_a,
        "c_g_b": arm.c_g(q_b),
        "flange_a_minus_b": {
            "position_m": float(np.linalg.norm(pa.translation - pb.translation)),
            "rotation_rad": float(np.linalg.norm(pin.log3(pa.rotation @ pb.rotation.T))),
        },
        "reduction_basin_percent": 100.0 * (1.0 - descent["c_g_basin_min"] / c_g_a),
        "reduction_loop_min_percent": 100.0 * (1.0 - loop["c_g_min"] / c_g_a),
        "descent": descent,
        "c_g_basin_min": descent["c_g_basin_min"],
        "q_basin_min": descent["q_basin_min"],
        "loop": loop,
        "stiffness": {"e_a": e_a, "k_best_a": k_a, "e_b": e_b, "k_best_b": k_b, **stiff},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with open(OUT, "w") as f:
        json.dump(fixture, f, indent=1)
        f.write("\n")
    print(f"wrote {OUT} (pinocchio {pin.__version__})", file=sys.stderr)


if __name__ == "__main__":
    main()
