#!/usr/bin/env python3
"""Write tests/fixtures/lwr4plus_pinocchio.json: Pinocchio reference values for the LWR 4+ URDF.

Run through make_fixture.sh (it sets up the pinned venv). Deterministic: fixed seed.
"""
import json
import pathlib
import sys

import numpy as np
import pinocchio as pin

REPO = pathlib.Path(__file__).resolve().parents[2]
URDF = "configs/robot/kuka_lwr4plus.urdf"
OUT = REPO / "tests/fixtures/lwr4plus_pinocchio.json"
GRAVITY = [0.0, 0.0, -9.81]


def build_model(mass, com_flange):
    """Fixed-base model; a point payload of `mass` at `com_flange` (flange frame) on joint 7."""
    model = pin.buildModelFromUrdf(str(REPO / URDF))
    model.gravity.linear = np.array(GRAVITY)
    if mass > 0.0:
        flange = model.frames[model.getFrameId("lwr_flange_link")]
        assert flange.parentJoint == model.getJointId("lwr_7_joint")
        lever = flange.placement.act(np.array(com_flange, dtype=float))
        model.appendBodyToJoint(
            flange.parentJoint, pin.Inertia(mass, lever, np.zeros((3, 3))), pin.SE3.Identity()
        )
    return model


def mat(m):
    return [[float(x) for x in row] for row in np.asarray(m)]


def vec(v):
    return [float(x) for x in np.asarray(v).ravel()]


def compute_case(q, v, a, mass, com_flange):
    model = build_model(mass, com_flange)
    data = model.createData()
    flange = model.getFrameId("lwr_flange_link")
    link4 = model.getFrameId("lwr_4_joint")  # the joint frame of lwr_4_joint (= lwr_4_link frame)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    pin.framesForwardKinematics(model, data, q)
    pose = data.oMf[flange].homogeneous.copy()
    jac = pin.computeFrameJacobian(model, data, q, flange, lwa).copy()
    jac4 = pin.computeFrameJacobian(model, data, q, link4, lwa).copy()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    m = pin.crba(model, data, q).copy()
    m = np.triu(m) + np.triu(m, 1).T
    nle = pin.nonLinearEffects(model, data, q, v).copy()
    tau = pin.rnea(model, data, q, v, a).copy()
    com = pin.centerOfMass(model, data, q).copy()
    total_mass = float(data.mass[0])

    # Sanity checks on every case.
    assert np.allclose(m, m.T, atol=0.0) and np.all(np.linalg.eigvalsh(m) > 0.0)
    z = np.zeros(model.nv)
    assert np.allclose(g, pin.rnea(model, data, q, z, z), atol=1e-12, rtol=0.0)
    assert abs(total_mass - pin.computeTotalMass(model)) < 1e-12

    return {
        "q": vec(q), "v": vec(v), "a": vec(a),
        "payload": {"mass": float(mass), "com": vec(com_flange)},
        "flange_pose": mat(pose),
        "jacobian": mat(jac),
        "jacobian_link4": mat(jac4),
        "gravity_torque": vec(g),
        "mass_matrix": mat(m),
        "nonlinear_effects": vec(nle),
        "rnea": vec(tau),
        "com": vec(com),
        "total_mass": total_mass,
    }


def main():
    rng = np.random.default_rng(20261213)
    base = build_model(0.0, [0.0, 0.0, 0.0])
    lo, hi = base.lowerPositionLimit, base.upperPositionLimit
    qs = [rng.uniform(lo, hi) for _ in range(12)]

    specs = [(q, 0.0, [0.0, 0.0, 0.0]) for q in qs]
    specs += [(q, 1.0, [0.0, 0.0, 0.06]) for q in qs]
    specs.append((np.zeros(7), 0.0, [0.0, 0.0, 0.0]))
    specs.append((np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]), 2.5, [0.01, -0.02, 0.08]))

    cases = []
    for q, mass, com in specs:
        v = rng.uniform(-1.0, 1.0, 7)
        a = rng.uniform(-2.0, 2.0, 7)
        cases.append(compute_case(q, v, a, mass, com))

    # Global checks on the q = 0 case (index 24).
    zero = cases[24]
    assert max(abs(x) for x in zero["q"]) == 0.0
    p = np.array(zero["flange_pose"])[:3, 3]
    assert np.allclose(p, [0.0, 0.0, 1.1785], atol=1e-12, rtol=0.0), p
    j1 = [row[0] for row in zero["jacobian"]]
    assert np.allclose(j1, [0, 0, 0, 0, 0, 1], atol=1e-12, rtol=0.0), j1

    fixture = {
        "generator": f"pinocchio {pin.__version__}, make_fixture.py",
        "urdf": URDF,
        "gravity": GRAVITY,
        "cases": cases,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with open(OUT, "w") as f:
        json.dump(fixture, f, indent=1)
        f.write("\n")
    print(f"wrote {OUT} ({len(cases)} cases, pinocchio {pin.__version__})", file=sys.stderr)


if __name__ == "__main__":
    main()
