#!/usr/bin/env python3
"""Time pykep 3's indirect minimum-propellant solver per random start, in process.

The UDP (pk.trajopt.pontryagin_cartesian_mass) is built once per Taylor-tolerance set and
warmed up outside the timing (heyoka's JIT); each random start is then solved with
scipy.optimize.root(method="hybr") in one of these configurations:

    fd-direct-notebook      finite differences (MINPACK hybrd), directly at eps 1e-5, Taylor 1e-6/1e-4
    grad-direct-notebook    udp.gradient as the Jacobian, directly at eps 1e-5, Taylor 1e-6/1e-4
    fd-direct-oracle        finite differences, directly at eps 1e-5, Taylor 1e-16/1e-8
    grad-direct-oracle      udp.gradient, directly at eps 1e-5, Taylor 1e-16/1e-8
    grad-cont26-notebook    udp.gradient, 26-step continuation eps 1 -> 1e-5, Taylor 1e-6/1e-4
    grad-cont26-oracle      udp.gradient, 26-step continuation eps 1 -> 1e-5, Taylor 1e-16/1e-8

Converged: max |residual| <= 1e-9 (non-dimensional; --conv to change) and l0 > 0 at eps 1e-5,
as in make_oracles.py. Random starts as in make_oracles.py (numpy default_rng(seed)).
Prints one JSON line: per config the converged count, total, per-start and per-converged
seconds, and the best final mass.

    /tmp/pykep-venv/bin/python bench_pykep.py --case a --starts 40 --config fd-direct-notebook
    /tmp/pykep-venv/bin/python bench_pykep.py --case lit --starts 40 --config all --seed 2
"""

import argparse
import json
import os
import sys
import time

sys.dont_write_bytecode = True  # no __pycache__ beside the oracles
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_oracles as mo  # noqa: E402  (creates pykep's missing gym files, imports pykep)

import numpy as np  # noqa: E402

TOLS = {"notebook": (1e-6, 1e-4), "oracle": (mo.TAYLOR_TOL, mo.TAYLOR_TOL_VAR)}
CONFIGS = {
    "fd-direct-notebook": ("notebook", False, "direct"),
    "grad-direct-notebook": ("notebook", True, "direct"),
    "fd-direct-oracle": ("oracle", False, "direct"),
    "grad-direct-oracle": ("oracle", True, "direct"),
    "grad-cont26-notebook": ("notebook", True, "cont26"),
    "grad-cont26-oracle": ("oracle", True, "cont26"),
}
CASES = {"a": (mo.CASE_A, 1259.9008822), "lit": (mo.CASE_LIT, 603.93248)}


def build(case, tol_name):
    tt, ttv = TOLS[tol_name]
    t = time.perf_counter()
    udp = mo.make_mass_udp(case["r0"], case["v0"], case["rf"], case["vf"], case["tof_days"],
                           case["T_max"], case["Isp"], case["m0"], tt=tt, ttv=ttv)
    x = mo.draw_start(np.random.default_rng(12345))
    for _ in range(3):  # first calls after the JIT, outside the timing
        udp.fitness(x)
        udp.gradient(x)
    return udp, time.perf_counter() - t


def run(udp, case, expected, n, seed, use_grad, mode, conv):
    sched = [1e-5] if mode == "direct" else mo.EPS_SCHEDULE
    rng = np.random.default_rng(seed)
    x0s = [mo.draw_start(rng) for _ in range(n)]
    masses = []
    t = time.perf_counter()
    for x0 in x0s:
        x = np.asarray(x0, dtype=float)
        ok = True
        for eps in sched:
            udp.eps = eps
            x, rmax, _, _ = mo.solve_mass_once(udp, x, use_grad)
            if not np.isfinite(rmax) or rmax > (mo.STEP_ABORT_RES if eps != sched[-1] else conv):
                ok = False
                break
        if ok and x[7] > 0.0:
            masses.append(float(udp.ta.state[6] * udp.MASS))  # fitness left udp.ta at tf
    total = time.perf_counter() - t
    best = max(masses) if masses else None
    return {
        "converged": len(masses),
        "converged_at_correct_mass": sum(abs(m - expected) <= 1e-3 for m in masses),
        "total_s": total,
        "per_start_s": total / n,
        "per_converged_s": total / len(masses) if masses else None,
        "best_m_final_kg": best,
        "best_correct_1e-3": best is not None and abs(best - expected) <= 1e-3,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", choices=sorted(CASES), default="a")
    ap.add_argument("--starts", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--config", choices=sorted(CONFIGS) + ["all"], default="all")
    ap.add_argument("--conv", type=float, default=mo.CONV_RES, help="max |residual| of a converged start")
    args = ap.parse_args()
    case, expected = CASES[args.case]
    names = sorted(CONFIGS) if args.config == "all" else [args.config]
    udps, out = {}, {}
    for name in names:
        tol_name, use_grad, mode = CONFIGS[name]
        if tol_name not in udps:
            udps[tol_name] = build(case, tol_name)
        udp, build_s = udps[tol_name]
        r = run(udp, case, expected, args.starts, args.seed, use_grad, mode, args.conv)
        r["taylor_tolerance"], r["taylor_tolerance_var"] = TOLS[tol_name]
        r["udp_build_and_warmup_s_excluded"] = build_s
        out[name] = r
    print(json.dumps({"case": args.case, "expected_m_final_kg": expected, "starts": args.starts,
                      "seed": args.seed, "conv": args.conv, "pykep": mo.pk.__version__,
                      "configs": out}), flush=True)
    sys.stderr.flush()
    os._exit(0)  # heyoka can crash at interpreter exit


if __name__ == "__main__":
    main()
