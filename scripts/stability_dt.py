"""Measure the largest stable time step against the stability estimate, for several Y/gamma.

For each gamma/Y, a small film (all smooth terms plus the indenter pressing on it) is perturbed
and integrated with undamped velocity Verlet (the Langevin scheme with zero friction) for a
fixed number of steps at ``dt = f * 2/omega_bound``; a run is *stable* when its total energy
stays within 10 % of the initial value (an unstable mode grows exponentially, so the verdict is
sharp). ``f`` is bisected to 1 %. Reported: the estimate ``2/omega_bound`` (what mdfilm uses:
the terms' bounds on omega^2 added, ``System.omega_max``), the true ``2/omega_max`` from the
largest Hessian eigenvalue (Lanczos on finite-difference Hessian-vector products), and the
measured largest stable step.

    python scripts/stability_dt.py [--steps 3000] [--out docs/stability_dt.csv]
"""
from __future__ import annotations

import argparse
import csv
import sys

import numpy as np
from scipy.sparse.linalg import LinearOperator, eigsh

from mdfilm.forces import Bending, GravityLinear, Indenter, LiquidSprings, Stretch
from mdfilm.integrate import Langevin
from mdfilm.lattice import build_lattice
from mdfilm.system import System


def film(gamma_over_Y: float, nx: int = 24, radius: float = 7.0) -> tuple[System, np.ndarray]:
    lat = build_lattice(nx, None, radius)
    Y = 1.0 / gamma_over_Y
    B = 1e-3 * Y  # a thin film: B/(Y a^2) = 1e-3
    plateau = 2 * np.pi * radius
    K = plateau / 0.05**2
    terms = [Stretch(lat.sheet_bonds, Y), Bending(lat.hinges, B), LiquidSprings(lat.liquid_bonds),
             GravityLinear(np.arange(lat.n), 0.0625),
             Indenter(2.0, K, depth=0.05, max_force=1.5 * plateau)]
    s = System(lat.positions, lat.box, terms, is_sheet=lat.is_sheet)
    rng = np.random.default_rng(0)
    x0 = s.pos.copy()
    x0[:, 2] += 1e-3 * rng.standard_normal(len(x0))
    return s, x0


def omega_true(s: System, x0: np.ndarray) -> float:
    def hv(v):
        v = v.reshape(-1, 3)
        f1, f2 = np.zeros_like(x0), np.zeros_like(x0)
        eps = 1e-7
        s.compute(x0 + eps * v, f1)
        s.compute(x0 - eps * v, f2)
        return (-(f1 - f2) / (2 * eps)).ravel()

    op = LinearOperator((x0.size, x0.size), matvec=hv, dtype=float)
    lam = eigsh(op, k=1, which="LA", tol=1e-4, return_eigenvectors=False)[0]
    return float(np.sqrt(lam / s.mass))


def stable(s: System, x0: np.ndarray, dt: float, steps: int) -> bool:
    pos = x0.copy()
    vel = np.zeros_like(pos)
    it = Langevin(s.compute, pos, vel, dt=dt)
    e0 = it.energy
    for _ in range(steps // 100):
        it.step(100)
        e = it.energy + it.kinetic_energy()
        if not np.isfinite(e) or abs(e - e0) > 0.1 * abs(e0):
            return False
    return True


def largest_stable(s, x0, dt_est, steps):
    lo, hi = 0.2, 2.0  # in units of the estimate
    while not stable(s, x0, lo * dt_est, steps):
        lo /= 2
    while stable(s, x0, hi * dt_est, steps):
        hi *= 2
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(s, x0, mid * dt_est, steps) else (lo, mid)
    return lo * dt_est


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    rows = []
    print(f"{'gamma/Y':>8} {'2/w_bound':>10} {'2/w_true':>10} {'dt_stable':>10} "
          f"{'stable/est':>10} {'stable/true':>11}")
    for g in (1e-2, 1e-3, 1e-4, 1e-5):
        s, x0 = film(g)
        est = 2.0 / s.omega_max()
        true = 2.0 / omega_true(s, x0)
        meas = largest_stable(s, x0, est, args.steps)
        rows.append({"gamma_over_Y": g, "dt_estimate": est, "dt_true_limit": true,
                     "dt_largest_stable": meas})
        print(f"{g:8.0e} {est:10.4g} {true:10.4g} {meas:10.4g} {meas / est:10.3f} "
              f"{meas / true:11.3f}", flush=True)
    if args.out:
        with open(args.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
