"""Issue 21, must-show 1: the springs' edge pull against the bath formula, and F/F_geo in an
infinite bath (analysis of the regime-IV study's data; no new indentation runs).

For every springs-liquid scene of the regime-IV study (``lat_spr``, ``tf_spr``) with a measured
edge pull in ``docs/regime4_budget.csv`` this builds the scene's own lattice from its config
(``examples/regime4/<scene>.toml``), takes the measured retraction at each recorded depth, and
compares the measured pull ``2 pi W T`` (the budget's ``pull_outward``, the horizontal force of
the liquid terms on the sheet, over ``2 pi gamma R``) with

(a)  the continuum formula ``2 pi gamma R [1 + x + 2x/((L/R)^2 - 1)]``
     (:func:`mdfilm.analysis.model_limits.edge_pull_annulus`), ``R`` the lattice film's
     equal-area radius, ``L`` the box's equal-area radius ``sqrt(Lx Ly / pi)``;
(b)  the lattice's own exact network pull on the rigidly shrunk film disc,
     :func:`mdfilm.analysis.model_limits.edge_pull` on the same lattice and periodic box
     (``-dU/dW``, W = (1 - x) R);
(b_rho) the same rigid-disc harmonic map, but the pull taken as the budget takes it: the sum of
     the liquid springs' outward radial forces on the sheet particles, ``sum f . e_rho``
     (:func:`rigid_disc_radial_pull`).

The retraction: ``x = 1 - W/W0``, ``W`` the measured mean radius of the perimeter particles
(the budget's ``edge_radius``) and ``W0`` the same mean on the flat reference lattice. That is
the x at which a rigid shrink of the reference disc puts the perimeter's mean radius at ``W``
(the shrink of ``edge_pull``). The issue's x is ``1 - W/R`` with the nominal R (the config's
film radius); it is shown as ``x_R`` and formula (a) is also evaluated at it (column ``(a)@x_R``).

Springs separate by coordinate (``U = (k/2) sum |dx|^2``), and the liquid particles feel nothing
horizontal but the springs, so the measured horizontal pull is exactly the 2-d network's pull for
the sheet's actual horizontal perimeter; the only difference from (b_rho) is that the measured
perimeter is not a rigidly shrunk copy of the reference one.

Part 2: F/F_geo = (edge pull / 2 pi gamma R) x transmission exactly (the budget's split). With
the transmission and the retraction held at their measured values, the pull is replaced by its
L -> infinity value, see :func:`infinite_bath`.

Usage: ``.venv/bin/python scripts/regime4_bath.py`` (prints the tables; ~1.5 min on the loaded machine);
``--csv PATH`` writes the per-depth table.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ROOT = Path(__file__).resolve().parents[1]
BUDGET = ROOT / "docs" / "regime4_budget.csv"
TABLE = ROOT / "docs" / "regime4_table.csv"
VALIDATION = ROOT / "docs" / "validation_table.csv"
CONFIGS = ROOT / "examples" / "regime4"
SPRINGS = ("lat_spr", "tf_spr")
#: depths (in l_curv) of the regime-IV budget table (docs/REGIME_IV.md)
REPORTED = (0.86, 1.47, 2.5)
#: delta_*** of the paper (l_curv) and the deepest depth of must-show 1
D3, DEEP = 1.37, 2.5
#: the protocol-scatter pairs the issue quotes: the same R8 film in VALIDATION (relax_ftol 1e-5)
#: and REGIME_IV (1e-3), at l_c/a = 3, 4, 6, F/F_geo at 2.5 l_curv
SCATTER_PAIRS = (("R8_g1e-3", "R8_lca3_probe1p00_lat_spr"),
                 ("R8_g1e-3_lca4", "R8_lca4_probe1p00_lat_spr"),
                 ("R8_g1e-3_lca6", "R8_lca6_probe1p00_lat_spr"))


# ---------------------------------------------------------------------------------------------
# core
# ---------------------------------------------------------------------------------------------

def continuum_pull(x, R: float, L: float = math.inf):
    """Formula (a): ``2 pi R [1 + x + 2x/((L/R)^2 - 1)]`` (gamma a); L = inf gives
    ``2 pi R (1 + x)``."""
    x = np.asarray(x, float)
    extra = 0.0 if math.isinf(L) else 2.0 * x / ((L / R) ** 2 - 1.0)
    return 2.0 * np.pi * R * (1.0 + x + extra)


def ring_radius(mesh) -> float:
    """W0: the mean radius of the perimeter particles (``mesh.edge_ring``) on the reference
    lattice, about its centre particle (the budget's W on the flat film)."""
    X = np.asarray(mesh.positions, float)[:, :2]
    c = X[mesh.centre_index]
    return float(np.linalg.norm(X[mesh.edge_ring] - c, axis=1).mean())


def rigid_disc_radial_pull(mesh, retractions) -> tuple:
    """The springs' harmonic map around the film disc shrunk rigidly to ``(1 - x)`` (the
    problem of :func:`~mdfilm.analysis.model_limits.edge_pull`), solved for the free liquid
    particles, and the springs' forces ``f = -k D^T s`` on the sheet. Returns two arrays over
    ``retractions`` (gamma a): ``sum_sheet f . e_rho`` (the budget's ``t_rho``: outward
    radial force, e_rho the reference direction, which a rigid shrink keeps) and
    ``sum_sheet f . (X0 - c) / R`` (the generalised force on the disc, equal to edge_pull's
    ``-dU/dW``; R the film's equal-area radius). Lattice only (uniform k = gamma/sqrt 3)."""
    if not getattr(mesh, "uniform", False):
        raise ValueError("rigid_disc_radial_pull: the uniform lattice only")
    X = np.asarray(mesh.positions, float)[:, :2]
    box = np.asarray(mesh.box, float)
    n = len(X)
    sheet = np.asarray(mesh.is_sheet, bool)
    c = X[mesh.centre_index]
    bonds = np.asarray(mesh.bonds, np.int64)[~np.asarray(mesh.bond_is_sheet, bool)]
    d = X[bonds[:, 1]] - X[bonds[:, 0]]
    d -= box * np.round(d / box)
    nb = len(bonds)
    D = sp.csr_matrix((np.tile([-1.0, 1.0], nb), (np.repeat(np.arange(nb), 2),
                                                   bonds.reshape(-1))), shape=(nb, n))
    free, fixed = np.flatnonzero(~sheet), np.flatnonzero(sheet)
    Df, Dc = D[:, free].tocsc(), D[:, fixed].tocsc()
    lu = spla.splu((Df.T @ Df).tocsc())
    k = 1.0 / math.sqrt(3.0)
    rel = X[fixed] - c
    rad = np.linalg.norm(rel, axis=1)
    e_rho = np.divide(rel, rad[:, None], out=np.zeros_like(rel), where=rad[:, None] > 0)
    R = math.sqrt(sheet.sum() * mesh.area_per_particle / math.pi)
    t_rho, gen = [], []
    for x in np.asarray(retractions, float):
        f = np.zeros((len(fixed), 2))
        for a in range(2):
            r = d[:, a] + Dc @ (-x * rel[:, a])
            s = r + Df @ (-lu.solve(Df.T @ r))
            f[:, a] = -k * (Dc.T @ s)
        t_rho.append(float(np.sum(f * e_rho)))
        gen.append(float(np.sum(f * rel)) / R)
    return np.array(t_rho), np.array(gen)


def scene_mesh(name: str):
    """The scene's config and its own lattice (``Scene.from_config(cfg).mesh``)."""
    from mdfilm.config import load_config
    from mdfilm.scene import Scene

    cfg = load_config(CONFIGS / f"{name}.toml")
    return cfg, Scene.from_config(cfg).mesh


def lattice_pull_infinite(cfg, x, bath_ratios=(2.0, 3.0)) -> dict:
    """(C): the lattice's own rigid-disc pull ``sum f . e_rho`` (over 2 pi gamma R_nominal) at
    retraction(s) x in periodic boxes larger than the scene's (the scene's lattice spacing and
    film, ``half_width`` chosen so that L/R is about each of ``bath_ratios``), and its
    L -> infinity value from the straight line through the two largest boxes in
    ``1/((L/R)^2 - 1)``, the formula's own bath dependence."""
    from mdfilm.lattice import lattice_for_domain

    a = cfg.domain.spacing
    R_nom = cfg.film.radius / a
    xs = np.atleast_1d(np.asarray(x, float))
    pts = []
    for q in bath_ratios:
        hw = 0.5 * q * math.sqrt(math.pi) * cfg.film.radius  # square box of area pi (qR)^2
        lat = lattice_for_domain(hw, a, cfg.film.radius)
        R = math.sqrt(np.asarray(lat.is_sheet, bool).sum() * lat.area_per_particle / math.pi)
        L = math.sqrt(float(lat.box[0] * lat.box[1]) / math.pi)
        t_rho, _ = rigid_disc_radial_pull(lat, xs)
        pts.append((1.0 / ((L / R) ** 2 - 1.0), t_rho / (2.0 * np.pi * R_nom), L / R))
    (u1, p1, _), (u2, p2, _) = pts[-2], pts[-1]
    inf = p2 - u2 * (p1 - p2) / (u1 - u2)
    return {"points": pts, "inf": inf}


def scene_pulls(mesh, R_nominal: float, W, pull_measured) -> dict:
    """All columns for one scene (reduced units: lengths in a, forces in gamma a; every pull
    is returned over ``2 pi gamma R_nominal``, the budget's normalisation).

    W : measured perimeter mean radii (a); pull_measured : measured pull / (2 pi gamma R_nominal).
    """
    from mdfilm.analysis.model_limits import edge_pull

    W = np.asarray(W, float)
    W0 = ring_radius(mesh)
    x = 1.0 - W / W0
    x_R = 1.0 - W / R_nominal
    ep = edge_pull(mesh, retractions=x)
    R, L = ep.radius, ep.bath_radius
    norm = 2.0 * np.pi * R_nominal
    t_rho, gen = rigid_disc_radial_pull(mesh, x)
    a = continuum_pull(x, R, L) / norm
    return {"W0": W0, "R": R, "L": L, "R_nominal": R_nominal, "box": ep.box, "x": x,
            "x_R": x_R, "measured": np.asarray(pull_measured, float),
            "a": a, "a_xR": continuum_pull(x_R, R_nominal, L) / norm,
            "a_inf": continuum_pull(x, R) / norm,
            "b": ep.pull / norm, "b_rho": t_rho / norm, "b_gen": gen / norm}


def infinite_bath(ratio, transmission, x, R, L, R_nominal, offset=1.0):
    """F/F_geo with the edge pull replaced by its L -> infinity value, the transmission and the
    retraction ``x`` held at their measured values (the assumption). Returns ``(A, B, pull)``:
    ``pull = (1 + x) (R / R_nominal) offset`` (formula (a) at L = inf over 2 pi gamma
    R_nominal, times the lattice's offset), ``A = pull x transmission``, and
    ``B = ratio x formula(L = inf) / formula(L)`` (the measured F/F_geo with the pull rescaled by
    the formula's own bath dependence: no offset needed if it is the same factor at L and inf).
    """
    pull = (1.0 + x) * (R / R_nominal) * offset
    B = ratio * float(continuum_pull(x, R) / continuum_pull(x, R, L))
    return pull * transmission, B, pull


# ---------------------------------------------------------------------------------------------
# the study's data
# ---------------------------------------------------------------------------------------------

def read_budget(path=BUDGET) -> dict:
    """{scene: [row, ...]} for the springs scenes with a measured edge pull; each row keeps its
    line number in the CSV (``line``: the header is line 1)."""
    out = {}
    with open(path, newline="") as fh:
        for line, row in enumerate(csv.DictReader(fh), start=2):
            if not row["scene"].endswith(SPRINGS) or not row["edge_pull_over_model"]:
                continue
            row["line"] = line
            out.setdefault(row["scene"], []).append(row)
    return out


def _csv_rows(path):
    with open(path, newline="") as fh:
        return {(i, r["scene"]): r for i, r in enumerate(csv.DictReader(fh), start=2)}


def scatter(pairs=SCATTER_PAIRS) -> list:
    """The protocol scatter: (validation scene, line, value, regime-IV scene, line, value) of
    F/F_geo at 2.5 l_curv (validation: F_max_over_geo, its deepest depth being 2.5)."""
    val = {r["scene"]: (i, r) for (i, _), r in _csv_rows(VALIDATION).items()}
    tab = {r["scene"]: (i, r) for (i, _), r in _csv_rows(TABLE).items()}
    out = []
    for v, s in pairs:
        iv, rv = val[v]
        if abs(float(rv["deepest_over_lcurv"]) - DEEP) > 1e-9:
            raise ValueError(f"{v}: deepest depth {rv['deepest_over_lcurv']} is not {DEEP}")
        it, rt = tab[s]
        out.append((v, iv, float(rv["F_max_over_geo"]), s, it, float(rt["ratio_2.5"])))
    return out


def _interp_lnd(xq, xs, ys):
    """Interpolate in ln(depth) between recorded depths (as the study's tables do)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    if xq < xs.min() - 1e-9 or xq > xs.max() + 1e-9:
        return math.nan
    return float(np.interp(math.log(xq), np.log(xs), ys))


# ---------------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------------

def _f(v, fmt="{:.3f}"):
    return "–" if v is None or not np.isfinite(v) else fmt.format(v)


def run(csv_out=None, log=print) -> dict:
    budget = read_budget()
    results = {}
    for name, rows in budget.items():
        cfg, mesh = scene_mesh(name)
        a_si = cfg.domain.spacing
        W = [float(r["edge_radius"]) / a_si for r in rows]
        meas = [float(r["edge_pull_over_model"]) for r in rows]
        res = scene_pulls(mesh, cfg.film.radius / a_si, W, meas)
        res["rows"] = rows
        res["depth"] = np.array([float(r["x"]) for r in rows])
        res["ratio"] = np.array([float(r["ratio"]) for r in rows])
        res["transmission"] = np.array([float(r["transmission"]) for r in rows])
        res["N"] = len(mesh.positions)
        res["cfg"] = cfg
        results[name] = res

    log("## Scenes: lattice and bath\n")
    log("| scene | N | R_nominal (a) | R equal-area (a) | W0 (a) | box (a) | L (a) | L/R |")
    log("|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        log(f"| {name} | {r['N']} | {r['R_nominal']:.3f} | {r['R']:.3f} | {r['W0']:.3f} | "
            f"{r['box'][0]:.2f} × {r['box'][1]:.2f} | {r['L']:.3f} | {r['L'] / r['R']:.4f} |")

    log("\n## Edge pull at the reported depths (over 2πγR_nominal)\n")
    log("budget line: the row of docs/regime4_budget.csv (header = line 1) giving W and the "
        "measured pull.\n")
    log("| scene | budget line | δ/ℓ_curv | x = 1−W/W0 | x_R = 1−W/R | measured | (a) | "
        "(a)@x_R | (b) edge_pull | (b_ρ) Σf·e_ρ | meas/(a) | meas/(a)@x_R | meas/(b) | "
        "meas/(b_ρ) | (b)/(a) | (b_ρ)/(a) |")
    log("|" + "---|" * 16)
    for name, r in results.items():
        for i, row in enumerate(r["rows"]):
            if not any(abs(r["depth"][i] - q) < 0.01 for q in REPORTED):
                continue
            m = r["measured"][i]
            log(f"| {name} | {row['line']} | {r['depth'][i]:.2f} | {r['x'][i]:.4f} | "
                f"{r['x_R'][i]:.4f} | {m:.4f} | {r['a'][i]:.4f} | {r['a_xR'][i]:.4f} | "
                f"{r['b'][i]:.4f} | {r['b_rho'][i]:.4f} | {m / r['a'][i]:.4f} | "
                f"{m / r['a_xR'][i]:.4f} | {m / r['b'][i]:.4f} | {m / r['b_rho'][i]:.4f} | "
                f"{r['b'][i] / r['a'][i]:.4f} | {r['b_rho'][i] / r['a'][i]:.4f} |")

    log("\n## Over all recorded depths (14 per scene; 11 for ℓc/a = 12)\n")
    log("Worst |measured/pred − 1| over every recorded depth of the scene, and over the "
        "depths with x ≥ 0.05 (W retracted by 5 %).\n")
    log("| scene | depths | (a) all | (a) x≥0.05 | (a)@x_R all | (b) all | (b) x≥0.05 | "
        "(b_ρ) all | (b_ρ) x≥0.05 | (b)/(a) range | (b_ρ)/(a) range |")
    log("|" + "---|" * 11)
    worst = {k: 0.0 for k in ("a", "a_xR", "b", "b_rho")}
    for name, r in results.items():
        m = r["measured"]
        big = r["x"] >= 0.05
        dev = {k: np.abs(m / r[k] - 1.0) for k in worst}
        for k in worst:
            worst[k] = max(worst[k], float(dev[k].max()))
        ba, bra = r["b"] / r["a"], r["b_rho"] / r["a"]
        log(f"| {name} | {len(m)} | {100 * dev['a'].max():.1f} % | "
            f"{100 * dev['a'][big].max():.1f} % | {100 * dev['a_xR'].max():.1f} % | "
            f"{100 * dev['b'].max():.1f} % | {100 * dev['b'][big].max():.1f} % | "
            f"{100 * dev['b_rho'].max():.1f} % | {100 * dev['b_rho'][big].max():.1f} % | "
            f"{ba.min():.4f}–{ba.max():.4f} | {bra.min():.4f}–{bra.max():.4f} |")
    log(f"\nWorst over all springs scenes and depths: (a) {100 * worst['a']:.1f} %, "
        f"(a)@x_R {100 * worst['a_xR']:.1f} %, (b) {100 * worst['b']:.1f} %, "
        f"(b_ρ) {100 * worst['b_rho']:.1f} %.")

    # ---- part 2: infinite bath ----
    sc = scatter()
    rel = [abs(t / v - 1.0) for _, _, v, _, _, t in sc]
    prot = max(rel)
    log("\n## Protocol scatter (F/F_geo at 2.5 ℓ_curv, same R8 film)\n")
    log("| VALIDATION scene (validation_table.csv line) | F_max_over_geo (relax_ftol 1e-5) | "
        "REGIME_IV scene (regime4_table.csv line) | ratio_2.5 (1e-3) | rel. diff |")
    log("|---|---|---|---|---|")
    for (v, iv, fv, s, it, ft), d in zip(sc, rel):
        log(f"| {v} ({iv}) | {fv:.3f} | {s} ({it}) | {ft:.3f} | {100 * d:.1f} % |")
    log(f"\nProtocol scatter taken as the largest relative difference: {100 * prot:.1f} %.")

    log("\n## F/F_geo in an infinite bath (lattice + springs, probe ℓc)\n")
    log("A = (1 + x)(R/R_nominal) × offset × transmission, offset = (b_ρ)/(a) at that x and "
        "box (the pull as the budget measures it); B = F/F_geo × formula(L=∞)/formula(L) (the "
        "measured pull rescaled by the formula's own bath dependence); C = F/F_geo × "
        "(C, lattice)/(b_ρ): the measured F/F_geo with the pull rescaled by the lattice's own "
        "bath dependence, (C, lattice) being the rigid-disc Σf·e_ρ on the same lattice in periodic "
        "boxes with L/R ≈ 2 and 3, extrapolated linearly in 1/((L/R)²−1) to L = ∞ (the quoted "
        "value). Values at 1.37 ℓ_curv interpolated in ln δ between the budget rows shown. "
        f"Error on C: protocol scatter ({100 * prot:.1f} %, relative) ⊕ half the spread of "
        "A, B, C ⊕ the worst measured/(b_ρ) deviation of that scene at x ≥ 0.05 (relative), in "
        "quadrature.\n")
    log("| scene | δ/ℓ_curv | budget lines | x | F/F_geo (box) | pull (meas) | transmission | "
        "pull ∞ (A) | pull ∞ (C, lattice) | F/F_geo ∞ (A) | F/F_geo ∞ (B) | F/F_geo ∞ (C) ± | "
        "pull ∞, no offset | F/F_geo ∞, no offset |")
    log("|" + "---|" * 14)
    extrap = {}
    for name, r in results.items():
        if not name.endswith("probe1p00_lat_spr"):
            continue
        big = r["x"] >= 0.05
        fit = float(np.abs(r["measured"] / r["b_rho"] - 1.0)[big].max())
        for q in (D3, DEEP):
            ds = r["depth"]
            lines = [row["line"] for row, d in zip(r["rows"], ds) if abs(d - q) < 0.01]
            if not lines:
                j = np.searchsorted(ds, q)
                if j == 0 or j >= len(ds):
                    continue
                lines = [r["rows"][j - 1]["line"], r["rows"][j]["line"]]
            g = {k: _interp_lnd(q, ds, r[k]) for k in
                 ("x", "ratio", "transmission", "measured", "a", "b_rho")}
            if not np.isfinite(g["x"]):
                continue
            off = g["b_rho"] / g["a"]
            A, B, pull_inf = infinite_bath(g["ratio"], g["transmission"], g["x"], r["R"],
                                           r["L"], r["R_nominal"], off)
            raw = infinite_bath(g["ratio"], 1.0, g["x"], r["R"], r["L"], r["R_nominal"])[2]
            big_box = lattice_pull_infinite(r["cfg"], g["x"])
            C = g["ratio"] * float(big_box["inf"][0]) / g["b_rho"]
            trio = (A, B, C)
            err = C * math.sqrt(prot ** 2 + (0.5 * (max(trio) - min(trio)) / C) ** 2 + fit ** 2)
            extrap[(name, q)] = (C, err, A, B)
            log(f"| {name} | {q:.2f} | {', '.join(map(str, lines))} | {g['x']:.4f} | "
                f"{g['ratio']:.3f} | {g['measured']:.4f} | {g['transmission']:.4f} | "
                f"{pull_inf:.4f} | {float(big_box['inf'][0]):.4f} | {A:.3f} | {B:.3f} | "
                f"{C:.3f} ± {err:.3f} | {raw:.4f} | {raw * g['transmission']:.3f} |")

    # a -> 0 at R/l_c = 8, probe l_c (the study's extrapolate(): y0 + c h^p, h = a/l_c)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from regime4_study import extrapolate

    log("\n## a → 0 of F/F_geo ∞ (C), R/ℓc = 8, probe ℓc "
        "(`regime4_study.extrapolate`, h = a/ℓc; ± = fit's 1σ, form = half the spread of the "
        "forms)\n")
    log("| δ/ℓ_curv | ℓc/a: F/F_geo ∞ (C) | linear | quadratic | power | fit ± | form ± |")
    log("|---|---|---|---|---|---|---|")
    a0 = {}
    for q in (D3, DEEP):
        pts = sorted(((float(results[n]["cfg"].film.radius / results[n]["cfg"].domain.spacing)
                       / 8.0, v[0]) for (n, qq), v in extrap.items()
                      if qq == q and n.startswith("R8_")), reverse=True)
        if len(pts) < 2:
            continue
        ex = extrapolate([1.0 / lca for lca, _ in pts], [v for _, v in pts])
        a0[q] = ex
        fits = ex["fits"]
        log(f"| {q:.2f} | " + ", ".join(f"{lca:g}: {v:.3f}" for lca, v in pts) + " | "
            + " | ".join(_f(fits.get(k, {}).get("y0")) for k in ("linear", "quadratic", "power"))
            + f" | {_f(ex.get('fit_err'))} | {_f(ex.get('form_spread'))} |")

    if csv_out:
        keys = ("depth", "x", "x_R", "measured", "a", "a_xR", "a_inf", "b", "b_rho", "b_gen",
                "ratio", "transmission")
        with open(csv_out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["scene", "budget_line"] + list(keys))
            for name, r in results.items():
                for i, row in enumerate(r["rows"]):
                    w.writerow([name, row["line"]] + [f"{r[k][i]:.6g}" for k in keys])
    return {"results": results, "extrap": extrap, "a0": a0, "worst": worst, "scatter": prot}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--csv", default=None, help="write the per-depth table here")
    args = ap.parse_args(argv)
    run(args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
