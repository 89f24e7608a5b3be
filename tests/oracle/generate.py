#!/usr/bin/env python3
"""Independent oracle of the QP controller's program (apm-qp-admittance).

Reads the seeded cases that the Rust test `qp_oracle` writes
(tests/oracle/cases.json: the program's fixed data and, per case, the
nominal thrust, desired pose, rate step and the arm linearised at the
previous pose), poses each program in CasADi from those semantics, not from
the crate's matrices, and writes the solutions to tests/oracle/fixture.json:

- exact cones (second-order, as Clarabel takes them): nlpsol 'ipopt';
- polyhedral cones (as OSQP takes them), facets rebuilt here from the
  formulas of the crate's `program` module doc: qpsol 'daqp'.

Variables in physical units: thrust vector L (N), pose q = (z_e, theta_e,
psi_e), torque slack s (N*m). The thrust objective is lexicographic
(vertical priority): level 1 makes |L_z - L_nom,z| least over the thrust
constraints, solved here as its own program by the same CasADi solver (not
from the crate's closed form); level 2 is the whole program with L_z held at
level 1's minimiser and the objective

    1/2 (L - L_nom)' W_L (L - L_nom) + 1/2 (q - q_des)' W_q (q - q_des)
        + sum_i (rho1 s_i + 1/2 rho2 s_i^2)

(each block divided by its largest diagonal weight, which changes no
minimiser). Usage: python generate.py [cases.json] [fixture.json]
"""
import json
import math
import os
import sys

import casadi as ca
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def fnv1a64(data: bytes) -> str:
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def polyhedral_rows(spec):
    """(normal, bound) rows n . L <= bound of the inner approximations."""
    t = spec["thrust"]
    alpha = t["max_tilt_rad"]
    lmax = t["max_thrust_n"]
    n = spec["facets"]
    tan_a = math.tan(alpha)
    rows = []
    for k in range(n):
        phi = 2.0 * math.pi * k / n
        rows.append(([math.cos(phi), math.sin(phi), -tan_a * math.cos(math.pi / n)], 0.0))
    m = max(n // 2, 4)
    rings = max(1, math.ceil(m * alpha / math.pi))
    omega = math.sin(alpha) * math.pi / m + alpha / (2.0 * rings)
    h = lmax * math.cos(omega)
    rows.append(([0.0, 0.0, 1.0], h))
    for j in range(1, rings + 1):
        beta = alpha * j / rings
        for k in range(m):
            phi = 2.0 * math.pi * k / m
            rows.append(([math.sin(beta) * math.cos(phi), math.sin(beta) * math.sin(phi), math.cos(beta)], h))
    return rows


def thrust_rows(spec, lam, model, row):
    """The thrust constraints on L (N), other than L_z >= L_min."""
    t = spec["thrust"]
    if model == "exact":
        row(ca.sumsqr(lam) - t["max_thrust_n"] ** 2, -ca.inf, 0.0)
        row(lam[0] ** 2 + lam[1] ** 2 - (math.tan(t["max_tilt_rad"]) * lam[2]) ** 2, -ca.inf, 0.0)
    else:
        for n, b in polyhedral_rows(spec):
            row(n[0] * lam[0] + n[1] * lam[1] + n[2] * lam[2], -ca.inf, b)


def solve(nlp, model, x0, lbx, ubx, lbg, ubg, name):
    if model == "exact":
        opts = {"ipopt.tol": 1e-12, "ipopt.acceptable_tol": 1e-10, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
        solver = ca.nlpsol(name, "ipopt", nlp, opts)
    else:
        opts = {"error_on_fail": False, "print_time": False}
        solver = ca.qpsol(name, "daqp", nlp, opts)
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    return np.array(res["x"]).flatten(), bool(stats.get("success", False)), str(stats.get("return_status", ""))


def vertical_level(spec, case, model):
    """Level 1 of vertical priority: the thrust vertical nearest the
    demand's over the thrust constraints (L_z >= L_min and the cones)."""
    t = spec["thrust"]
    lam_nom = np.array(case["thrust_nominal_n"], dtype=float)
    lam = ca.SX.sym("L", 3)
    g, lbg, ubg = [], [], []

    def row(expr, lo, hi):
        g.append(expr)
        lbg.append(lo)
        ubg.append(hi)

    row(lam[2], t["min_thrust_n"], ca.inf)
    thrust_rows(spec, lam, model, row)
    # Scaled by the hover thrust, as the rest of the program; daqp needs a
    # positive definite Hessian, so L_x, L_y get a tiny weight, which changes
    # no vertical minimiser (L_xy = 0 is feasible at every feasible height).
    lh = spec["thrust_scale_n"]
    f = 0.5 * ((lam[2] - lam_nom[2]) / lh) ** 2 + 0.5e-9 * ((lam[0] / lh) ** 2 + (lam[1] / lh) ** 2)
    nlp = {"x": lam, "f": f, "g": ca.vertcat(*g)}
    x0 = [0.0, 0.0, min(max(lam_nom[2], t["min_thrust_n"] * 1.01), t["max_thrust_n"] * 0.99)]
    x, ok, status = solve(nlp, model, x0, [-ca.inf] * 3, [ca.inf] * 3, lbg, ubg, "oracle_vertical")
    z = x[2]
    # A minimiser within the solver's tolerance of the lowest or highest
    # feasible height is taken there: at the top the slice's radius
    # sqrt(L_max^2 - z^2) turns a 1e-12 error in z into 1e-5 N of
    # horizontal thrust, which level 2 would then be free to use.
    top = t["max_thrust_n"] if model == "exact" else max(b for n, b in polyhedral_rows(spec) if n == [0.0, 0.0, 1.0])
    if abs(z - top) <= 1e-9 * top:
        z = top
    if abs(z - t["min_thrust_n"]) <= 1e-9 * top:
        z = t["min_thrust_n"]
    return z, ok, status


def pose(spec, case, model):
    """Builds and solves one program; returns (L, q, s, status)."""
    w_l = np.array(spec["thrust_weight"], dtype=float)
    w_q = np.array(spec["pose_weight"], dtype=float)
    lh = spec["thrust_scale_n"]
    c_l = 1.0 / np.max(np.diag(w_l) * lh * lh)
    c_q = 1.0 / np.max(np.diag(w_q))
    caps = np.array(spec["torque_cap_nm"], dtype=float)
    rho1, rho2 = spec["slack_linear"], spec["slack_quadratic"]
    t = spec["thrust"]
    box = spec["workspace"]
    smin, smax = spec["servo_range_rad"]
    ms, kmin = spec["servo_margin_rad"], spec["closure_margin"]

    lam_nom = np.array(case["thrust_nominal_n"], dtype=float)
    q_des = np.array(case["pose_desired"], dtype=float)
    step = np.array(case["max_step"], dtype=float)
    qp = np.array(case["pose_previous"], dtype=float)
    th = np.array(case["servo_angles_rad"], dtype=float)
    jac = np.array(case["servo_jacobian"], dtype=float)
    kap = np.array(case["closure"], dtype=float)
    dkap = np.array(case["closure_gradient"], dtype=float)
    if case["torque_valid"]:
        tau = np.array(case["torque_nm"], dtype=float)
        dtau = np.array(case["torque_jacobian"], dtype=float)
    else:
        tau, dtau = np.zeros(3), np.zeros((3, 3))

    # Scaled variables, as the solvers see them: L/lh, q, s/cap.
    x = ca.SX.sym("x", 9)
    lam = x[0:3] * lh
    q = x[3:6]
    s = x[6:9] * caps
    dl = lam - lam_nom
    dq = q - q_des
    f = 0.5 * c_l * ca.mtimes([dl.T, w_l, dl]) + 0.5 * c_q * ca.mtimes([dq.T, w_q, dq])
    f += c_q * ca.sum1(rho1 * s + 0.5 * rho2 * s * s)

    lo_box = [box["z_min"], -box["tilt_max"], -box["tilt_max"]]
    hi_box = [box["z_max"], box["tilt_max"], box["tilt_max"]]
    lbx = [-ca.inf] * 9
    ubx = [ca.inf] * 9
    for i in range(3):
        lbx[3 + i] = max(lo_box[i], qp[i] - step[i])
        ubx[3 + i] = min(hi_box[i], qp[i] + step[i])
        lbx[6 + i] = 0.0

    g, lbg, ubg = [], [], []

    def row(expr, lo, hi):
        g.append(expr)
        lbg.append(lo)
        ubg.append(hi)

    z_star, ok1, status1 = vertical_level(spec, case, model)
    row(lam[2], z_star, z_star)
    if model == "exact":
        # With the vertical held at z*, the ball and the tilt cone are discs
        # about the z axis; posed as such (in hover-thrust units), and as
        # bounds where the disc is a point (the ball's top), where a
        # quadratic constraint would leave ipopt 1e-4 of slack.
        r = min(math.tan(t["max_tilt_rad"]) * z_star, math.sqrt(max(t["max_thrust_n"] ** 2 - z_star ** 2, 0.0)))
        if r == 0.0:
            lbx[0] = ubx[0] = lbx[1] = ubx[1] = 0.0
        else:
            row((lam[0] / lh) ** 2 + (lam[1] / lh) ** 2 - (r / lh) ** 2, -ca.inf, 0.0)
    else:
        thrust_rows(spec, lam, model, row)
    d = q - qp
    for i in range(3):
        theta = th[i] + ca.dot(jac[i], d)
        row(theta, min(smin + ms, th[i]), max(smax - ms, th[i]))
        row(kap[i] + ca.dot(dkap[i], d), min(kmin, kap[i]), ca.inf)
        torque = tau[i] + ca.dot(dtau[i], d)
        row(torque - s[i], -ca.inf, caps[i])
        row(torque + s[i], -caps[i], ca.inf)

    nlp = {"x": x, "f": f, "g": ca.vertcat(*g)}
    x0 = np.concatenate([np.clip(lam_nom / lh, -10, 10), np.clip(q_des, lbx[3:6], ubx[3:6]), np.zeros(3)])
    x0[2] = z_star / lh
    xs, ok, status = solve(nlp, model, x0, lbx, ubx, lbg, ubg, "oracle")
    ok = ok and ok1
    status = f"{status1} / {status}"
    return {
        "thrust_n": list(xs[0:3] * lh),
        "pose": list(xs[3:6]),
        "slack_nm": list(xs[6:9] * caps),
        "success": bool(ok),
        "status": str(status),
    }


def main():
    cases_path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "cases.json")
    out_path = sys.argv[2] if len(sys.argv) > 2 else os.path.join(HERE, "fixture.json")
    with open(cases_path, "rb") as fh:
        raw = fh.read()
    data = json.loads(raw)
    spec = data["spec"]
    solutions = []
    for case in data["cases"]:
        solutions.append({"exact": pose(spec, case, "exact"), "polyhedral": pose(spec, case, "polyhedral")})
    failed = sum(1 for s in solutions for m in ("exact", "polyhedral") if not s[m]["success"])
    fixture = {
        "cases_fnv1a64": fnv1a64(raw),
        "casadi_version": ca.__version__,
        "solvers": {"exact": "nlpsol ipopt", "polyhedral": "qpsol daqp"},
        "solutions": solutions,
    }
    with open(out_path, "w") as fh:
        json.dump(fixture, fh, indent=1)
        fh.write("\n")
    print(f"oracle: {len(solutions)} cases, {failed} solver failures -> {out_path}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
