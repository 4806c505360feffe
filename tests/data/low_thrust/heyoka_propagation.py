"""One propagation of pykep's case A with heyoka as pykep uses it (udp.ta_var with the
variational equations, udp.ta without), at several Taylor tolerances: the heyoka rows of
docs/benchmarks.md. Run from this folder with pykep's venv (README.md):
    /tmp/pykep-venv/bin/python heyoka_propagation.py
"""
import sys, time, json, os
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.dont_write_bytecode = True
import make_oracles as mo
import numpy as np
c = mo.CASE_A
x = np.array(json.load(open(os.path.join(HERE, "case_a.json")))["x"])
def med(f):
    f(); t = time.perf_counter(); f(); one = time.perf_counter() - t
    reps = max(3, int(0.4 / one)); b = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(reps): f()
        b.append((time.perf_counter() - t) / reps)
    return sorted(b)[2]
out = []
for tt, ttv in ((1e-16, 1e-8), (1e-12, 1e-12), (1e-16, 1e-16)):
    t = time.perf_counter()
    udp = mo.make_mass_udp(c["r0"], c["v0"], c["rf"], c["vf"], c["tof_days"], c["T_max"], c["Isp"], c["m0"], tt=tt, ttv=ttv)
    build = time.perf_counter() - t
    udp.eps = 1e-5
    def var(): udp.set_ta_var_state(x); return udp.ta_var.propagate_until(udp.tof)
    def plain(): udp.set_ta_state(x); return udp.ta.propagate_until(udp.tof)
    sv = med(lambda: udp.set_ta_var_state(x)); tv = med(var); rv = var()
    mv = udp.ta_var.state[6] * udp.MASS
    sp = med(lambda: udp.set_ta_state(x)); tp = med(plain); rp = plain()
    mp = udp.ta.state[6] * udp.MASS
    out.append(dict(taylor_tolerance=tt, taylor_tolerance_var=ttv, build_s=build,
        var_us=tv*1e6, var_set_state_us=sv*1e6, var_m=mv, var_outcome=str(rv[0]), var_steps=rv[3] if len(rv)>3 else None,
        plain_us=tp*1e6, plain_set_state_us=sp*1e6, plain_m=mp, plain_outcome=str(rp[0]), plain_steps=rp[3] if len(rp)>3 else None,
        var_order=udp.ta_var.order, plain_order=udp.ta.order))
    print(json.dumps(out[-1]), flush=True)
sys.stdout.flush(); os._exit(0)
