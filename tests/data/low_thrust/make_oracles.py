#!/usr/bin/env python3
"""Regenerate the low-thrust optimal-control oracles in this folder with pykep 3.

Indirect (Pontryagin) single shooting, Cartesian coordinates, as pykep implements it in
pykep.trajopt.pontryagin_cartesian_mass (minimum propellant, fixed time, log-barrier
regularisation eps) and pykep.trajopt.pontryagin_cartesian_time (minimum time).

Usage (see README.md for the venv):

    /tmp/pykep-venv/bin/python make_oracles.py all
    /tmp/pykep-venv/bin/python make_oracles.py case_a case_c literature grid held_out timing

Each case writes one JSON file next to this script (or into --out).
"""

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import time


# --------------------------------------------------------------------------------------
# pykep 3.0.1 packaging quirk: `import pykep` reads four JSON files of the TOPS gym that
# the wheel does not ship. Create them (each holding `{}`) before importing pykep.
# --------------------------------------------------------------------------------------
def _ensure_gym_files():
    spec = importlib.util.find_spec("pykep")
    if spec is None or spec.origin is None:
        raise SystemExit("pykep is not installed in this interpreter")
    tops = os.path.join(os.path.dirname(spec.origin), "trajopt", "gym", "tops")
    os.makedirs(tops, exist_ok=True)
    created = []
    for name in ("_tops_cr3bp.json", "_tops_twobody.json", "_tops_ss.json", "_tops_mee.json"):
        path = os.path.join(tops, name)
        if not os.path.exists(path):
            with open(path, "w") as f:
                f.write("{}")
            created.append(path)
    return created


_CREATED_GYM_FILES = _ensure_gym_files()

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import root  # noqa: E402
import pykep as pk  # noqa: E402
import heyoka as hy  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))

# ------------------------------- units and constants ---------------------------------
MU = pk.MU_SUN  # 1.32712440041279419e20 m^3/s^2
L = pk.AU  # 149597870700 m
TIME = float(np.sqrt(L**3 / MU))  # s
VEL = L / TIME  # m/s
ACC = VEL / TIME  # m/s^2
G0 = pk.G0  # 9.80665 m/s^2
DAY = pk.DAY2SEC  # 86400 s

EPS_SCHEDULE = [float(e) for e in np.geomspace(1.0, 1e-5, 26)]
ROOT_TOL = 1e-12  # scipy.optimize.root(method="hybr", tol=...)
CONV_RES = 1e-9  # converged: max |residual| (non-dimensional) <= this, and l0 > 0
STEP_ABORT_RES = 1e-6  # continuation abandoned when a step ends above this (or non-finite)
TAYLOR_TOL = 1e-16
TAYLOR_TOL_VAR = 1e-8


def constants_block(m0):
    return {
        "MU_SUN_m3_s2": MU,
        "G0_m_s2": G0,
        "DAY_s": DAY,
        "L_m": L,
        "TIME_s": TIME,
        "VEL_m_s": VEL,
        "ACC_m_s2": ACC,
        "MASS_kg": float(m0),
        "note": "L = pk.AU, TIME = sqrt(L^3/MU_SUN), VEL = L/TIME, ACC = VEL/TIME, MASS = m0. "
        "Non-dimensional quantities are in these units; costates are non-dimensional and "
        "normalised with l0 so that |[lx,ly,lz,lvx,lvy,lvz,lm,l0]| = 1.",
    }


def versions_block():
    return {
        "pykep": pk.__version__,
        "heyoka": getattr(hy, "__version__", "unknown"),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
    }


def machine_block():
    model, ncpu = "unknown", os.cpu_count()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
            if line.startswith("CPU(s):"):
                ncpu = int(line.split(":", 1)[1].strip())
    except Exception:
        pass
    return {"lscpu_model_name": model, "cpus": ncpu, "platform": platform.platform(),
            "loadavg_1_5_15_at_write": list(os.getloadavg()), "nice": os.nice(0)}


def fl(a):
    return [float(v) for v in a]


# ----------------------------------- random starts -----------------------------------
def draw_start(rng):
    """pykep's box for lambda0=None: [-1,1]^6 x [0,1]^2, then normalised to |x| = 1."""
    v = np.concatenate([rng.uniform(-1.0, 1.0, 6), rng.uniform(0.0, 1.0, 2)])
    return v / np.linalg.norm(v)


# ---------------------------------- solver helpers -----------------------------------
def dense_jac_fn(udp, n, nec=None):
    """Dense Jacobian of the nec equality residuals w.r.t. the n decision variables."""
    sp = np.array(udp.gradient_sparsity())
    nec = n if nec is None else nec

    def jac(x):
        G = np.zeros((nec + 1, n))  # row 0 is the (constant) objective
        G[sp[:, 0], sp[:, 1]] = udp.gradient(x)
        return G[1:]

    return jac


def make_mass_udp(r0, v0, rf, vf, tof_days, T_max, Isp, m0, eps=1.0,
                  tt=TAYLOR_TOL, ttv=TAYLOR_TOL_VAR):
    return pk.trajopt.pontryagin_cartesian_mass(
        posvel0=[list(map(float, r0)), list(map(float, v0))],
        posvelf=[list(map(float, rf)), list(map(float, vf))],
        tof=float(tof_days),
        mu=MU,
        lambda0=None,
        eps=eps,
        T_max=T_max,
        Isp=Isp,
        m0=m0,
        L=L,
        MU=MU,
        MASS=m0,
        with_gradient=True,
        taylor_tolerance=tt,
        taylor_tolerance_var=ttv,
    )


def mass_residuals(udp, x):
    return np.asarray(udp.fitness(x)[1:], dtype=float)


def solve_mass_once(udp, x0, use_grad=True):
    f = lambda x: mass_residuals(udp, x)  # noqa: E731
    kw = dict(method="hybr", tol=ROOT_TOL, options={"factor": 1.0, "diag": [1.0] * 8})
    if use_grad:
        kw["jac"] = dense_jac_fn(udp, 8)
    with np.errstate(all="ignore"):
        try:
            res = root(f, np.asarray(x0, dtype=float), **kw)
        except Exception:
            return np.asarray(x0, dtype=float), np.inf, 0, 0
    x = np.asarray(res.x, dtype=float)
    r = mass_residuals(udp, x)
    rmax = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else float("inf")
    return x, rmax, int(res.nfev), int(getattr(res, "njev", 0) or 0)


def solve_mass(udp, x0, schedule=EPS_SCHEDULE, use_grad=True, keep_path=False):
    """eps continuation: each eps starts from the previous eps's solution."""
    x = np.asarray(x0, dtype=float)
    eps_reached, rmax, nfev, njev, path = None, float("inf"), 0, 0, []
    t = time.perf_counter()
    for eps in schedule:
        udp.eps = eps
        x, rmax, a, b = solve_mass_once(udp, x, use_grad)
        nfev += a
        njev += b
        if not np.isfinite(rmax) or rmax > STEP_ABORT_RES:
            break
        if rmax <= CONV_RES:
            eps_reached = eps
        if keep_path:
            path.append({"eps": eps, "x": fl(x), "max_abs_residual": rmax})
    wall = time.perf_counter() - t
    final_eps = schedule[-1]
    converged = bool(eps_reached == final_eps and rmax <= CONV_RES and x[7] > 0.0)
    m_final = float(udp.ta.state[6] * udp.MASS) if converged else None
    out = {
        "converged": converged,
        "m_final_kg": m_final,
        "eps_reached": eps_reached,
        "max_abs_residual": rmax,
        "x": fl(x),
        "wall_s": wall,
        "nfev": nfev,
        "njev": njev,
    }
    if keep_path:
        out["path"] = path
    return out


def mass_solution_details(udp, x, eps):
    """Everything about a converged x, re-evaluated at eps (fitness leaves udp.ta at tf)."""
    udp.eps = eps
    r = mass_residuals(udp, x)
    st = np.array(udp.ta.state, dtype=float)
    H = pk.ta.get_pc_H_cfunc(pk.optimality_type.MASS)
    Hf = float(np.ravel(H(st, pars=np.array(udp.ta.pars, dtype=float)))[0])
    return {
        "x": fl(x),
        "eps": eps,
        "residuals": fl(r),
        "max_abs_residual": float(np.max(np.abs(r))),
        "m_final_kg": float(st[6] * udp.MASS),
        "hamiltonian_final_nd": Hf,
        "final_state_nd": fl(st),
        "final_state_note": "[x,y,z,vx,vy,vz,m,lx,ly,lz,lvx,lvy,lvz,lm] at tf, non-dimensional",
        "rf_reached_m": fl(st[:3] * L),
        "vf_reached_m_s": fl(st[3:6] * VEL),
        "heyoka_pars": fl(udp.ta.pars),
        "heyoka_pars_note": "[mu, c1, c2, eps, l0] non-dimensional: mu=MU/MU, c1=T_max/(MASS*ACC), c2=Isp*g0/VEL",
    }


def problem_block(r0, v0, rf, vf, tof_days, T_max, Isp, m0):
    return {
        "r0_m": fl(r0),
        "v0_m_s": fl(v0),
        "rf_m": fl(rf),
        "vf_m_s": fl(vf),
        "tof_days": float(tof_days),
        "tof_s": float(tof_days) * DAY,
        "tof_nd": float(tof_days) * DAY / TIME,
        "T_max_N": float(T_max),
        "Isp_s": float(Isp),
        "m0_kg": float(m0),
        "mu_m3_s2": MU,
        "c1_nd": float(T_max / (m0 * ACC)),
        "c2_nd": float(Isp * G0 / VEL),
        "r0_nd": fl(np.array(r0) / L),
        "v0_nd": fl(np.array(v0) / VEL),
        "rf_nd": fl(np.array(rf) / L),
        "vf_nd": fl(np.array(vf) / VEL),
    }


def solver_block():
    return {
        "method": "scipy.optimize.root(method='hybr', tol=%g, options={'factor': 1.0, 'diag': [1]*8}, "
        "jac=dense 8x8 from udp.gradient/gradient_sparsity)" % ROOT_TOL,
        "eps_schedule": EPS_SCHEDULE,
        "continuation": "for eps in np.geomspace(1, 1e-5, 26): udp.eps = eps; x = root(..., x).x. "
        "The continuation of a start stops at the first step that ends non-finite or with "
        "max|residual| > %g." % STEP_ABORT_RES,
        "converged_if": "reached eps=1e-5 with max|residual| <= %g (non-dimensional) and l0 = x[7] > 0"
        % CONV_RES,
        "taylor_tolerance": TAYLOR_TOL,
        "taylor_tolerance_var": TAYLOR_TOL_VAR,
        "random_start": "rng = numpy.random.default_rng(seed); for each start: "
        "v = concatenate([rng.uniform(-1,1,6), rng.uniform(0,1,2)]); x0 = v/|v|",
        "residuals": "udp.fitness(x)[1:] = [x-xf, y-yf, z-zf, vx-vxf, vy-vyf, vz-vzf, lm(tf), |x|^2-1], non-dimensional",
    }


def multistart_mass(udp, n, seed, label=""):
    rng = np.random.default_rng(seed)
    starts = []
    for i in range(n):
        x0 = draw_start(rng)
        r = solve_mass(udp, x0)
        starts.append({"index": i, "x0": fl(x0), **r})
        print(f"  {label} start {i:2d}: conv={r['converged']!s:5} m={r['m_final_kg']} "
              f"eps={r['eps_reached']} res={r['max_abs_residual']:.1e} t={r['wall_s']:.2f}s", flush=True)
    return starts


def best_of(starts):
    conv = [s for s in starts if s["converged"]]
    if not conv:
        return None
    return max(conv, key=lambda s: s["m_final_kg"])


def distinct_masses(starts, tol=1e-3):
    ms = sorted((s["m_final_kg"] for s in starts if s["converged"]), reverse=True)
    out = []
    for m in ms:
        if not out or abs(out[-1]["m_final_kg"] - m) > tol:
            out.append({"m_final_kg": m, "count": 1})
        else:
            out[-1]["count"] += 1
    return out


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)
    print(f"wrote {path} ({os.path.getsize(path)} bytes)", flush=True)


# ----------------------------------------- cases --------------------------------------
CASE_A = dict(
    r0=[34110913367.783306, -139910016918.87585, -14037825669.025244],
    v0=[29090.9902134693, 10000.390168313803, 1003.3858682643288],
    rf=[-159018773159.22266, -18832495968.945133, 15781467087.350443],
    vf=[2781.182556622003, -28898.40730995848, -483.4533989771214],
    tof_days=250.0, T_max=0.6, Isp=3000.0, m0=1500.0,
)

CASE_LIT = dict(
    r0=[v * 1e3 for v in (-140699693.0, -51614428.0, 980.0)],
    v0=[v * 1e3 for v in (9.774596, -28.07828, 4.337725e-4)],
    rf=[v * 1e3 for v in (-172682023.0, 176959469.0, 7948912.0)],
    vf=[v * 1e3 for v in (-16.427384, -14.860506, 9.21486e-2)],
    tof_days=348.795, T_max=0.5, Isp=2000.0, m0=1000.0,
)


def run_mass_case(name, case, n_starts, seed, expected, outdir, extra_note=""):
    print(f"[{name}] building UDP (heyoka JIT)...", flush=True)
    t = time.perf_counter()
    udp = make_mass_udp(case["r0"], case["v0"], case["rf"], case["vf"], case["tof_days"],
                        case["T_max"], case["Isp"], case["m0"])
    build_s = time.perf_counter() - t
    starts = multistart_mass(udp, n_starts, seed, name)
    best = best_of(starts)
    obj = {
        "description": f"minimum-propellant fixed-time rendezvous ({name}), pykep "
        "pontryagin_cartesian_mass, lambda0=None (l0 in the decision vector)" + extra_note,
        "versions": versions_block(),
        "constants": constants_block(case["m0"]),
        "problem": problem_block(case["r0"], case["v0"], case["rf"], case["vf"], case["tof_days"],
                                 case["T_max"], case["Isp"], case["m0"]),
        "solver": solver_block(),
        "expected_m_final_kg_from_brief": expected,
        "seed": seed,
        "n_starts": n_starts,
        "n_converged": sum(s["converged"] for s in starts),
        "udp_build_s": build_s,
        "distinct_converged_m_final_kg": distinct_masses(starts),
    }
    if best is not None:
        rr = solve_mass(udp, best["x0"], keep_path=True)  # re-run the best start for its path
        obj["best_start_index"] = best["index"]
        obj["best"] = mass_solution_details(udp, np.array(best["x"]), EPS_SCHEDULE[-1])
        obj["best"]["x0"] = best["x0"]
        obj["best"]["eps_reached"] = best["eps_reached"]
        obj["best"]["continuation_path"] = rr["path"]
        obj["m_final_kg"] = obj["best"]["m_final_kg"]
        obj["x"] = obj["best"]["x"]
        obj["eps_reached"] = best["eps_reached"]
        obj["max_abs_residual"] = obj["best"]["max_abs_residual"]
    obj["starts"] = starts
    write_json(os.path.join(outdir, f"{name}.json"), obj)
    return obj


def case_a(args):
    return run_mass_case("case_a", CASE_A, args.starts_a, 1, 1259.9008822, args.out)


def case_literature(args):
    return run_mass_case("case_literature", CASE_LIT, args.starts_lit, 2, 603.9325, args.out)


def case_c(args):
    """Minimum time Earth -> Mars, as pykep's pontryagin_cartesian_time notebook solves it."""
    print("[case_c] building UDP...", flush=True)
    earth = pk.planet(pk.udpla.jpl_lp("earth"))
    mars = pk.planet(pk.udpla.jpl_lp("mars"))
    t0 = pk.epoch(400.0)
    T_max, Isp, m0, tof_guess = 0.6, 3000.0, 1500.0, 250.0
    udp = pk.trajopt.pontryagin_cartesian_time(
        source=earth, target=mars, t0=t0, tof_guess=tof_guess, lambda0=None,
        T_max=T_max, Isp=Isp, m0=m0, L=L, MU=MU, MASS=m0, with_gradient=True,
        taylor_tolerance=TAYLOR_TOL, taylor_tolerance_var=TAYLOR_TOL_VAR)
    lb, ub = udp.get_bounds()
    # pykep 3.0.1 bug (with heyoka 7.x): pontryagin_cartesian_time.gradient calls
    # self.dyn_func(state, pars=self.ta_var.pars[:2]), but pk.ta.get_pc_dyn_cfunc(TIME) takes 3
    # parameters [mu, c1, c2] (ValueError) and returns all 14 state/costate derivatives, while
    # gradient() reads dyn[0..5] and dyn[6] as d(lm)/dt (index 13 in the 14-vector). Wrap
    # dyn_func so it gets 3 parameters and returns [dx..dvz, dlm]: the d/dtof column is then right.
    _dyn14 = udp.dyn_func
    udp.dyn_func = lambda s, pars: np.asarray(
        _dyn14(np.asarray(s, float), pars=np.asarray(udp.ta_var.pars[:3], float)))[[0, 1, 2, 3, 4, 5, 13]]
    jac8 = dense_jac_fn(udp, 9, 8)  # 8 x 9

    def f(x):
        return np.array([0.0] + list(udp.fitness(x)[1:]))

    def jac(x):
        return np.vstack([np.zeros((1, 9)), jac8(x)])

    rng = np.random.default_rng(args.seed_c)
    starts = []
    for i in range(args.starts_c):
        lam = draw_start(rng)
        tof0 = rng.uniform(lb[8], ub[8])
        x0 = np.concatenate([lam, [tof0]])
        t = time.perf_counter()
        with np.errstate(all="ignore"):
            try:
                res = root(f, x0, method="hybr", tol=ROOT_TOL,
                           options={"factor": 1.0, "diag": [1.0] * 9}, jac=jac)
                x = np.asarray(res.x, float)
                nfev = int(res.nfev)
            except Exception as e:  # noqa: BLE001
                print("  root raised:", repr(e), flush=True)
                x, nfev = x0, 0
        wall = time.perf_counter() - t
        r = f(x)[1:]
        rmax = float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else float("inf")
        conv = bool(rmax <= CONV_RES and x[7] > 0 and x[8] > 0)
        m_final = float(udp.ta.state[6] * m0) if conv else None
        starts.append({"index": i, "x0": fl(x0), "converged": conv, "m_final_kg": m_final,
                       "tof_days": float(x[8] * TIME / DAY), "max_abs_residual": rmax,
                       "x": fl(x), "wall_s": wall, "nfev": nfev})
        print(f"  case_c start {i}: conv={conv} m={m_final} tof={x[8]*TIME/DAY:.4f} res={rmax:.1e}", flush=True)
    conv = [s for s in starts if s["converged"]]
    # check the patched analytic Jacobian against central finite differences (h = 1e-6)
    xc = np.array(conv[0]["x"]) if conv else np.array(starts[0]["x0"])
    Ja, Jf = jac8(xc), np.zeros((8, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = 1e-6
        Jf[:, j] = (f(xc + e)[1:] - f(xc - e)[1:]) / 2e-6
    jac_check = {"max_abs_diff_analytic_vs_central_fd": float(np.max(np.abs(Ja - Jf))),
                 "max_abs_diff_per_column": fl(np.max(np.abs(Ja - Jf), axis=0)),
                 "max_abs_entry": float(np.max(np.abs(Jf)))}
    obj = {
        "jacobian_check": jac_check,
        "n_roots_any_l0_sign": sum(s["max_abs_residual"] <= CONV_RES for s in starts),
        "n_roots_any_l0_sign_note": "starts whose residual reached <= 1e-9 whatever the sign of l0: l0 enters "
        "only the norm constraint here, so l0 <= 0 roots give the same trajectory; they are not counted as converged",
        "pykep_patch": "pontryagin_cartesian_time.gradient in pykep 3.0.1 fails (dyn_func called with 2 "
        "parameters, needs 3) and would read d(m)/dt where it needs d(lm)/dt for the d/dtof entry of the lm "
        "row; make_oracles.py wraps udp.dyn_func to pass [mu,c1,c2] and return components [0..5, 13]",
        "description": "minimum-time Earth->Mars rendezvous, pykep pontryagin_cartesian_time "
        "(lambda0=None), Earth/Mars from jpl_lp, t0 = MJD2000 400; decision vector "
        "[lx,ly,lz,lvx,lvy,lvz,lm,l0,tof_nd]",
        "versions": versions_block(),
        "constants": constants_block(m0),
        "solver": {
            "method": "scipy.optimize.root(method='hybr', tol=%g, options={'factor':1.0,'diag':[1]*9}) "
            "on the 9 residuals [0, x-xf, y-yf, z-zf, vx-vxf, vy-vyf, vz-vzf, lm(tf), |lambda,l0|^2-1] "
            "(the leading 0 squares the system, as pykep's notebook does), jac = dense 9x9 from "
            "udp.gradient/gradient_sparsity with a zero first row" % ROOT_TOL,
            "converged_if": "max|residual| <= %g, l0 > 0, tof > 0" % CONV_RES,
            "random_start": "rng = default_rng(seed); lam = draw as in the mass cases (8 values, "
            "normalised); then tof0 = rng.uniform(tof_guess/2, 2*tof_guess) (non-dimensional)",
            "taylor_tolerance": TAYLOR_TOL, "taylor_tolerance_var": TAYLOR_TOL_VAR,
            "note": "l0 does not enter the time-optimal dynamics (only the norm constraint), so "
            "different converged starts give different l0 and costate scalings, but the same tof and m_final",
        },
        "problem": {
            "t0_mjd2000": 400.0, "t0_iso": str(t0), "T_max_N": T_max, "Isp_s": Isp, "m0_kg": m0,
            "tof_guess_days": tof_guess, "tof_bounds_nd": [lb[8], ub[8]],
            "mu_central_body_m3_s2": earth.get_mu_central_body(),
            "c1_nd": float(T_max / (m0 * ACC)), "c2_nd": float(Isp * G0 / VEL),
        },
        "expected_m_final_kg_from_brief": 1049.4338612,
        "seed": args.seed_c, "n_starts": args.starts_c, "n_converged": len(conv),
    }
    if conv:
        best = max(conv, key=lambda s: s["m_final_kg"])
        x = np.array(best["x"])
        r = f(x)[1:]
        st = np.array(udp.ta.state, float)
        tof_days = float(x[8] * TIME / DAY)
        r0, v0 = earth.eph(t0)
        rf, vf = mars.eph(t0 + tof_days)
        obj.update({
            "best_start_index": best["index"],
            "x": fl(x), "tof_nd": float(x[8]), "tof_days": tof_days, "tof_s": tof_days * DAY,
            "m_final_kg": float(st[6] * m0), "residuals": fl(r),
            "max_abs_residual": float(np.max(np.abs(r))),
            "final_state_nd": fl(st),
            "r0_m": fl(r0), "v0_m_s": fl(v0), "rf_m": fl(rf), "vf_m_s": fl(vf),
            "tf_mjd2000": 400.0 + tof_days,
            "all_converged_tof_days": [s["tof_days"] for s in conv],
            "all_converged_m_final_kg": [s["m_final_kg"] for s in conv],
        })
    obj["starts"] = starts
    write_json(os.path.join(args.out, "case_c.json"), obj)


def grid(args, reqs=None, file="grid.json", n_starts=None, seed0=100, what="grid"):
    earth = pk.planet(pk.udpla.jpl_lp("earth"))
    mars = pk.planet(pk.udpla.jpl_lp("mars"))
    T_max, Isp, m0 = 0.6, 3000.0, 1500.0
    deps = [float(d) for d in args.grid_deps]
    tofs = [float(t) for t in args.grid_tofs]
    if reqs is None:
        reqs = [(d, t) for d in deps for t in tofs]
    else:
        deps = sorted({d for d, _ in reqs})
        tofs = sorted({t for _, t in reqs})
    n_starts = n_starts or args.starts_grid
    udp = None
    out_reqs = []
    path = os.path.join(args.out, file)
    for idx, (dep, tof) in enumerate(reqs):
        r0, v0 = earth.eph(pk.epoch(dep))
        rf, vf = mars.eph(pk.epoch(dep + tof))
        if udp is None:
            udp = make_mass_udp(r0, v0, rf, vf, tof, T_max, Isp, m0)
        # reuse the compiled integrators: reset the boundary data in place (what __init__ does)
        udp.posvel0 = [[v / L for v in r0], [v / VEL for v in v0]]
        udp.posvelf = [[v / L for v in rf], [v / VEL for v in vf]]
        udp.tof = tof * DAY / TIME
        seed = seed0 + idx
        lam = pk.lambert_problem(r0, rf, tof * DAY, MU)  # context only: zero-rev prograde Lambert
        dv_lambert = float(np.linalg.norm(np.array(lam.v0[0]) - v0) + np.linalg.norm(np.array(lam.v1[0]) - vf))
        mdot = T_max / (Isp * G0)
        dv_cap = float(Isp * G0 * np.log(m0 / (m0 - mdot * tof * DAY)))
        t = time.perf_counter()
        starts = multistart_mass(udp, n_starts, seed, f"{what}[{idx}] dep={dep} tof={tof}")
        best = best_of(starts)
        item = {
            "index": idx, "dep_mjd2000": dep, "tof_days": tof, "arr_mjd2000": dep + tof,
            "dep_iso": str(pk.epoch(dep)), "seed": seed,
            "r0_m": fl(r0), "v0_m_s": fl(v0), "rf_m": fl(rf), "vf_m_s": fl(vf),
            "lambert_dv_m_s": dv_lambert,
            "full_thrust_dv_capacity_m_s": dv_cap,
            "n_starts": n_starts,
            "n_converged": sum(s["converged"] for s in starts),
            "best_m_final_kg": best["m_final_kg"] if best else None,
            "best_start_index": best["index"] if best else None,
            "best_x": best["x"] if best else None,
            "distinct_converged_m_final_kg": distinct_masses(starts),
            "wall_s": time.perf_counter() - t,
            "starts": [{k: s[k] for k in ("index", "x0", "converged", "m_final_kg", "eps_reached",
                                         "max_abs_residual", "wall_s", "x")} for s in starts],
        }
        if best:
            d = mass_solution_details(udp, np.array(best["x"]), EPS_SCHEDULE[-1])
            item["best_residuals"] = d["residuals"]
            item["best_max_abs_residual"] = d["max_abs_residual"]
        out_reqs.append(item)
        obj = {
            "description": f"minimum-propellant fixed-time Earth->Mars rendezvous {what} (pykep "
            "pontryagin_cartesian_mass, lambda0=None); Earth/Mars states from "
            "pk.planet(pk.udpla.jpl_lp(...)).eph(pk.epoch(mjd2000)), 3-D, SI",
            "versions": versions_block(), "constants": constants_block(m0),
            "solver": solver_block(),
            "spacecraft": {"T_max_N": T_max, "Isp_s": Isp, "m0_kg": m0},
            "context_keys": "lambert_dv_m_s = |v1_lambert - v_earth| + |v2_lambert - v_mars| of pykep's "
            "zero-revolution prograde Lambert arc (impulsive, for context); full_thrust_dv_capacity_m_s = "
            "Isp*g0*ln(m0/(m0 - T_max/(Isp*g0)*tof)), the delta-v of thrusting the whole tof. Requests "
            "with n_converged = 0 had no start converge (most likely no rendezvous exists at 0.6 N "
            "for that tof; not proven)",
            "departures_mjd2000": deps, "tofs_days": tofs,
            "n_requests_done": len(out_reqs), "n_requests_planned": len(reqs),
            "requests": out_reqs,
        }
        write_json(path, obj)  # rewritten after every request, so a cut-short run keeps its data


# Held-out requests for the low-thrust model's tests: departures and times of flight inside the
# dataset's window (2005-01-01 to 2006-12-31, 250-500 d) but off its daily / 2.5-day grid.
HELD_OUT = [(1900.4, 401.3), (2000.6, 301.2), (2000.6, 398.7), (2400.3, 401.3)]


def held_out(args):
    grid(args, reqs=HELD_OUT, file="held_out.json", n_starts=args.starts_held_out, seed0=200, what="held-out requests")


def timing(args):
    """Wall time of pykep on case A for several solver configurations (JIT excluded)."""
    c = CASE_A
    n = args.starts_timing
    configs = []
    load_start = list(os.getloadavg())
    for tol_name, tt, ttv in (("oracle", TAYLOR_TOL, TAYLOR_TOL_VAR), ("notebook", 1e-6, 1e-4)):
        t = time.perf_counter()
        udp = make_mass_udp(c["r0"], c["v0"], c["rf"], c["vf"], c["tof_days"], c["T_max"],
                            c["Isp"], c["m0"], tt=tt, ttv=ttv)
        build_s = time.perf_counter() - t
        # warm up (first calls after the JIT)
        x = draw_start(np.random.default_rng(0))
        for _ in range(3):
            udp.fitness(x)
            udp.gradient(x)
        # cost of single calls
        K = 200
        t = time.perf_counter()
        for _ in range(K):
            udp.fitness(x)
        f_s = (time.perf_counter() - t) / K
        t = time.perf_counter()
        for _ in range(K):
            udp.gradient(x)
        g_s = (time.perf_counter() - t) / K
        for use_grad in (True, False):
            for mode in ("direct_eps_1e-5", "continuation_26"):
                sched = [1e-5] if mode.startswith("direct") else EPS_SCHEDULE
                rng = np.random.default_rng(1)
                rows = []
                for i in range(n):
                    x0 = draw_start(rng)
                    r = solve_mass(udp, x0, schedule=sched, use_grad=use_grad)
                    conv_loose = bool(np.isfinite(r["max_abs_residual"]) and r["max_abs_residual"] <= 1e-6
                                      and r["x"][7] > 0 and (mode.startswith("direct") or r["eps_reached"] is not None))
                    m_final = r["m_final_kg"]
                    if m_final is None and conv_loose:
                        udp.eps = sched[-1]
                        udp.fitness(r["x"])
                        m_final = float(udp.ta.state[6] * udp.MASS)
                    rows.append({"converged": r["converged"], "converged_ctol_1e-6": conv_loose,
                                 "m_final_kg": m_final, "wall_s": r["wall_s"], "nfev": r["nfev"],
                                 "njev": r["njev"], "eps_reached": r["eps_reached"],
                                 "max_abs_residual": r["max_abs_residual"]})
                total = sum(rw["wall_s"] for rw in rows)
                nc = sum(rw["converged"] for rw in rows)
                ncl = sum(rw["converged_ctol_1e-6"] for rw in rows)
                cfg = {
                    "taylor_tolerances": tol_name, "taylor_tolerance": tt, "taylor_tolerance_var": ttv,
                    "jacobian": "udp.gradient" if use_grad else "finite differences (MINPACK hybrd)",
                    "mode": mode, "n_starts": n, "seed": 1,
                    "n_converged": nc, "n_converged_ctol_1e-6": ncl,
                    "total_wall_s": total,
                    "per_start_s": total / n,
                    "per_converged_s": (total / nc) if nc else None,
                    "per_converged_ctol_1e-6_s": (total / ncl) if ncl else None,
                    "converged_m_final_kg": sorted({round(rw["m_final_kg"], 7) for rw in rows if rw["converged"]}),
                    "udp_build_s_excluded": build_s,
                    "fitness_call_s": f_s, "gradient_call_s": g_s,
                    "starts": rows,
                }
                configs.append(cfg)
                print(f"[timing] tol={tol_name} grad={use_grad} {mode}: conv {nc}/{n} (ctol1e-6 {ncl}) "
                      f"total {total:.3f}s per-start {total/n*1e3:.1f} ms", flush=True)
    ok = [c_ for c_ in configs if c_["taylor_tolerances"] == "oracle" and c_["n_converged"] > 0]
    fastest = min(ok, key=lambda c_: c_["per_converged_s"]) if ok else None
    ok_nb = [c_ for c_ in configs if c_["n_converged_ctol_1e-6"] > 0]
    fastest_any = min(ok_nb, key=lambda c_: c_["per_converged_ctol_1e-6_s"]) if ok_nb else None

    def summary(c_):
        return None if c_ is None else {k: c_[k] for k in c_ if k != "starts"}

    obj = {
        "description": "wall time of pykep (heyoka Taylor integrators + scipy MINPACK hybr) on case A "
        "(minimum propellant, 250 d). Timings exclude the heyoka JIT (UDP built once per "
        "Taylor-tolerance set and warmed up); time.perf_counter around each scipy root call(s) per start.",
        "versions": versions_block(), "machine": dict(machine_block(), loadavg_1_5_15_at_start=load_start),
        "criteria": {"converged": "max|res| <= %g and l0 > 0 (and eps 1e-5 reached)" % CONV_RES,
                     "converged_ctol_1e-6": "max|res| <= 1e-6 and l0 > 0 (pygmo c_tol = 1e-6, as in pykep's notebook)"},
        "solver": solver_block(),
        "pykep_notebook_reference": "doc/notebooks/pontryagin_cartesian_mass.ipynb: MINPACK hybr + gradient "
        "directly at eps=1e-5, taylor_tolerance=1e-6, taylor_tolerance_var=1e-4, root tol=1e-8, c_tol=1e-6: "
        "21 of 40 converged, 0.574 s total (their machine)",
        "fastest_oracle_tolerances_per_converged": summary(fastest),
        "fastest_any_tolerances_per_converged_ctol_1e-6": summary(fastest_any),
        "configs": configs,
    }
    write_json(os.path.join(args.out, "pykep_timing.json"), obj)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="+",
                    choices=["all", "case_a", "case_c", "literature", "grid", "held_out", "timing"])
    ap.add_argument("--out", default=HERE)
    ap.add_argument("--starts-a", type=int, default=40)
    ap.add_argument("--starts-lit", type=int, default=30)
    ap.add_argument("--starts-c", type=int, default=20)
    ap.add_argument("--seed-c", type=int, default=3)
    ap.add_argument("--starts-grid", type=int, default=20)
    ap.add_argument("--grid-deps", type=float, nargs="+", default=[1900, 2000, 2100, 2200, 2300, 2400])
    ap.add_argument("--grid-tofs", type=float, nargs="+", default=[300, 400])
    ap.add_argument("--starts-timing", type=int, default=40)
    ap.add_argument("--starts-held-out", type=int, default=60)
    args = ap.parse_args()
    if _CREATED_GYM_FILES:
        print("created missing pykep gym files:", *_CREATED_GYM_FILES, sep="\n  ")
    todo = ["case_a", "case_c", "literature", "grid", "held_out", "timing"] if "all" in args.cases else args.cases
    fns = {"case_a": case_a, "case_c": case_c, "literature": case_literature, "grid": grid,
           "held_out": held_out, "timing": timing}
    for name in todo:
        t = time.perf_counter()
        fns[name](args)
        print(f"[{name}] done in {time.perf_counter() - t:.1f} s", flush=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # heyoka can crash at interpreter exit; all files are written and closed


if __name__ == "__main__":
    main()
