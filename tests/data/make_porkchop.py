"""Departure C3 and arrival v-infinity of the direct Earth->Mars Lambert arc with pykep, the
oracle of `traj porkchop` (pykep_porkchop.csv).

The problem is the dataset's: Earth (jpl_lp("earth")) and Mars (jpl_lp("mars")) states in
the ecliptic plane (z of position and velocity dropped), pykep's zero-revolution prograde
Lambert arc (cw=False) with mu_sun = 1.32712440018e20 m^3/s^2 (the paper's, as
pykep_earth_mars_grid.csv), C3 = |v1 - v_earth|^2 and v_inf = |v - v_planet|.

    python make_porkchop.py        # with pykep 3 installed (pip install pykep==3.0.1)
"""
import csv
import os

import numpy as np
import pykep as pk

MU = 1.32712440018e20
DAY = 86400.0
# A few cells of the default grid (departures 2005, 100-400 d), across its regions.
POINTS = [(1827.0, 200.0), (1900.0, 150.0), (1950.0, 250.0), (2000.0, 300.0),
          (2050.0, 180.0), (2100.0, 360.0), (2160.0, 120.0), (1880.0, 390.0)]


def planar(body, mjd):
    r, v = pk.planet(pk.udpla.jpl_lp(body)).eph(pk.epoch(mjd))
    return np.array([r[0], r[1], 0.0]), np.array([v[0], v[1], 0.0])


def main():
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pykep_porkchop.csv")
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["dep_mjd2000", "tof_days", "c3_km2_s2", "v_inf_depart_km_s", "v_inf_arrive_km_s"])
        for dep, tof in POINTS:
            r1, ve = planar("earth", dep)
            r2, vm = planar("mars", dep + tof)
            lp = pk.lambert_problem(r1, r2, tof * DAY, MU, False, 0)
            vd = np.linalg.norm(np.array(lp.v0[0]) - ve) / 1e3
            va = np.linalg.norm(np.array(lp.v1[0]) - vm) / 1e3
            w.writerow([dep, tof, repr(vd * vd), repr(vd), repr(va)])
    print("wrote", out, "with pykep", pk.__version__)


if __name__ == "__main__":
    main()
