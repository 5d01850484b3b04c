"""Truncated-Newton trust-region relaxation for the quasi-static protocol
(``[protocol] solver = "newton"``).

Minimises the total energy at a fixed depth from a warm start (the protocol's secant
predictor). Each outer iteration solves the trust-region subproblem

    min_p  m(p) = g.p + 1/2 p.H p   subject to  ||p||_W <= Delta

by Steihaug's preconditioned conjugate gradients: it stops at the boundary along a direction
of negative curvature (``d.Hd <= 0``) -- wrinkling and folding are instabilities the path must
cross, so such a direction is followed, not avoided -- or when it would leave the region, or
when the linear residual is small enough (inexact Newton). The step is accepted when the
actual energy decrease is at least a fraction of the predicted one.

* ``g`` is minus the protocol's force function (the forces with the sheet's and the bath's
  mean in-plane force removed: constraints holding both centres of mass, so ``g`` and every
  product ``H v`` live in the constrained subspace and the steps never move those centres).
* ``H v`` by finite differences of that force function, exact for every term (contact,
  tilted gravity included): forward from the current force, ``-(F(x + h v) - F(x)) / h``,
  one evaluation per product (``fd = "forward"``, the default), or central, two.
* The preconditioner (:class:`mdfilm.precondition.StiffPreconditioner`) approximately
  inverts ``M``, :func:`mdfilm.hessian.stiff_hessian` (an SPD approximation of the stiff
  terms' Hessian plus a small shift), by one V-cycle of ``pyamg`` smoothed aggregation with
  the rigid modes as near-null space (``preconditioner = "amg"``), by the inverse of its
  3x3 diagonal blocks (``"jacobi"``: no assembly, no hierarchy; ``M`` is then those blocks), or
  by ``scipy.sparse.linalg.spilu`` (``"ilu"``), or exactly by its sparse factorisation
  (``"direct"``: :func:`mdfilm.precondition.direct_backend`). It is rebuilt at each depth's
  start and after ``rebuild_every`` trial steps (``reuse_precond``: kept across depths
  instead); ``"direct"`` also after :data:`DIRECT_PAY_BACK` Hessian-vector products. The
  trust-region norm ``W`` is ``M`` (``tr_norm = "M"``) or the preconditioner's own
  (``"cg"``, carried by the CG recurrences: no matrix products).
* ``reuse_precond``, ``tr_norm = "cg"`` and ``max_coarse`` are options, off by default
  (why, and the solvers' costs: docs/PERFORMANCE.md, "History of the code's choices").

Convergence is judged exactly as FIRE judges it: the largest per-particle force below
``ftol`` and the protocol's ``extra_stop`` (the Archimedes residual). ``n_iter`` of the
result counts force evaluations (the initial one, every trial step and the evaluations of
every Hessian-vector product), the meaning FIRE's iteration count has (one evaluation each).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from .forces import bath_stiffness
from .precondition import StiffPreconditioner
from .protocols import FireRelax


@dataclass
class NewtonResult:
    converged: bool
    n_iter: int          #: force evaluations (same meaning as FIRE's n_iter)
    fmax: float
    energy: float
    reason: str = ""     #: why it stopped
    n_newton: int = 0    #: outer (trust-region) iterations
    n_cg: int = 0        #: Hessian-vector products
    n_precond: int = 0   #: preconditioner builds
    t_precond: float = 0.0  #: wall time of the preconditioner builds [s]


@dataclass
class _State:
    """One :meth:`NewtonTR.minimize` call's iterate bookkeeping (``x_old``, ``f_try``: (N, 3)
    scratch for a trial step)."""
    energy: float
    x_old: np.ndarray
    f_try: np.ndarray
    fmax: float = np.inf
    it: int = 0          #: accepted or rejected trial steps
    n_reject: int = 0    #: consecutive rejections


def _boundary(zz: float, zd: float, dd: float, delta: float) -> float:
    """tau >= 0 with ||z + tau d|| = delta, from ``z.Wz``, ``z.Wd``, ``d.Wd``."""
    disc = max(zd * zd - dd * (zz - delta * delta), 0.0)
    return (-zd + np.sqrt(disc)) / dd


def _fmax(f: np.ndarray) -> float:
    return float(np.sqrt(np.einsum("ij,ij->i", f, f).max()))


#: ``preconditioner = "direct"``: the factor is rebuilt after this many Hessian-vector
#: products (``StiffPreconditioner.pay_back``): on the paper's film (68k unknowns) a build
#: took 5.6-7.0 s, a preconditioned product 31 ms (4 ms for the forces, 27 ms for the
#: solve), so ~200 products cost one build; or after this many trial steps
DIRECT_PAY_BACK = 200
DIRECT_REBUILD_EVERY = 50


class NewtonTR:
    """Truncated-Newton trust-region minimiser with the call shape of :class:`FIRE`.

    Parameters
    ----------
    force_fn : callable
        ``force_fn(pos, out) -> energy`` (the protocol's constrained forces).
    system : System
        Supplies the terms for the preconditioner.
    pos : (N, 3) float64
        Relaxed in place (normally ``system.pos``).
    ftol : float
        Converged when the largest per-particle force is below this (``gamma a``) and
        ``extra_stop()`` holds.
    max_evals : int
        Force-evaluation budget per :meth:`minimize` call; beyond it the call fails.
    preconditioner : "amg" | "jacobi" | "ilu" | "direct"
    fd : "forward" | "central"
        Finite differences of the Hessian-vector products (1 or 2 evaluations each).
    rebuild_every, reuse_precond, max_coarse, cycle
        The preconditioner's rebuild interval (trial steps; default 5, and
        :data:`DIRECT_REBUILD_EVERY` for ``"direct"``), whether it is kept from one
        :meth:`minimize` call to the next, the coarsest level's size and the V-cycle
        (:class:`~mdfilm.precondition.StiffPreconditioner`).
    tr_norm : "cg" | "M"
        The trust-region norm: the preconditioner's own (no matrix products) or ``M``.
    max_move : float
        Largest displacement of any particle in one step (``a``): a step is scaled down to
        it (the contact barrier of a fold is finite; a long step could carry two layers
        through each other).
    """

    def __init__(self, force_fn, system, pos, ftol=1e-5, max_evals=200_000, extra_stop=None,
                 preconditioner="amg", max_move=0.2, shift=None, fd_step=1e-6,
                 max_cg=300, rebuild_every=None, forcing=0.1, reuse_precond=False,
                 fd="forward", max_coarse=500, cycle="own", tr_norm="M"):
        self.force_fn = force_fn
        self.system = system
        self.pos = pos
        self.ftol = float(ftol)
        self.max_evals = int(max_evals)
        self.extra_stop = extra_stop
        self.max_move = float(max_move)
        k_liq = bath_stiffness(system.terms)
        # the shift keeps M definite (the free in-plane translations of a periodic bath);
        # small against every stiffness the film has, so low modes stay well preconditioned
        shift = 1e-2 * k_liq if shift is None else float(shift)
        direct = preconditioner == "direct"
        if rebuild_every is None:
            rebuild_every = DIRECT_REBUILD_EVERY if direct else 5
        # a factorisation costs ~10^3 force evaluations: kept for DIRECT_PAY_BACK products
        self.pc = StiffPreconditioner(system, preconditioner, shift, rebuild_every,
                                      max_coarse=max_coarse, cycle=cycle,
                                      pay_back=DIRECT_PAY_BACK if direct else None)
        self.fd_step = float(fd_step)
        if fd not in ("central", "forward"):
            raise ValueError(f"fd must be 'central' or 'forward', not {fd!r}")
        self.fd = fd
        #: the trust-region norm: "M" (the stiff Hessian) or "cg" (the preconditioner's own)
        if tr_norm not in ("cg", "M"):
            raise ValueError(f"tr_norm must be 'cg' or 'M', not {tr_norm!r}")
        self.tr_norm = tr_norm
        self.max_cg = int(max_cg)
        #: inexact Newton: CG stops when the largest residual is this fraction of the force
        self.forcing = float(forcing)
        #: keep the preconditioner from one call (depth) to the next instead of rebuilding it
        #: at the start of each (``rebuild_every``: trial steps between rebuilds)
        self.reuse_precond = bool(reuse_precond)
        self.delta = None  # trust radius (M-norm), kept from one call to the next
        #: per step ``(why, H.v so far, rho, scale, largest move, delta, fmax)`` when a list
        self.trace = None
        self.total_iter = 0
        self.f = np.zeros_like(pos)
        self._fa = np.zeros_like(pos)
        self._fb = np.zeros_like(pos)
        self._xp = np.zeros_like(pos)

    # ------------------------------------------------------------------ pieces
    def _precond(self, r: np.ndarray) -> np.ndarray:
        """``P M^-1 r`` (flat (3N,)); P removes the groups' mean in-plane part, as the force
        function does, so the direction stays in the constrained subspace."""
        y = self.pc.apply(r)
        self.system.remove_held_means(y)
        return y.reshape(-1)

    def _hvp(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``H d`` (flat (3N,)) by finite differences of the force function along ``d``
        scaled so that the largest particle moves ``fd_step`` (a): central (2 evaluations,
        error O(h^2)) or forward from the force at ``x`` itself (``self.f``, always the
        current iterate's: 1 evaluation, error O(h))."""
        d3 = d.reshape(-1, 3)
        dmax = float(np.sqrt(np.einsum("ij,ij->i", d3, d3).max()))
        if dmax == 0.0:
            return np.zeros_like(d)
        h = self.fd_step / dmax
        xp = self._xp
        np.add(x, h * d3, out=xp)
        self.force_fn(xp, self._fa)
        self._n_hvp += 1
        self._stale = True
        if self.fd == "forward":
            self._evals += 1
            return ((self.f - self._fa) / h).reshape(-1)
        np.subtract(x, h * d3, out=xp)
        self.force_fn(xp, self._fb)
        self._evals += 2
        return ((self._fb - self._fa) / (2.0 * h)).reshape(-1)

    def _norms(self, z, d, nrm):
        """``(z.Wz, z.Wd, d.Wd)`` in the trust-region norm W: the stiff Hessian M
        (``tr_norm = "M"``, three sparse products) or the preconditioner's own ``P^-1``
        (``"cg"``: ``nrm``, the values the CG recurrences carry, no products)."""
        if self.tr_norm == "cg":
            return nrm
        mn = self.pc.mnorm2
        return mn(z, z), mn(z, d), mn(d, d)

    def _steihaug(self, x, g, delta, rtol):
        """Approximate minimiser of the model in the ball; returns (p, Hp, why, ||p||^2).

        The ``P^-1``-norm recurrences (Conn, Gould & Toint, Trust-Region Methods, 7.5.1):
        with ``y = P r`` and CG's orthogonality ``z_k . r_k = 0``, ``d_0.Wd_0 = r.y``,
        ``z.Wz += 2 alpha z.Wd + alpha^2 d.Wd``, ``z.Wd <- beta (z.Wd + alpha d.Wd)``,
        ``d.Wd <- r.y + beta^2 d.Wd``."""
        z = np.zeros_like(g)
        Hz = np.zeros_like(g)
        r = g.copy()
        y = self._precond(r)
        d = -y
        ry = float(r @ y)
        nrm = (0.0, 0.0, ry)  # z.Wz, z.Wd, d.Wd
        for _ in range(self.max_cg):
            if self._evals + (1 if self.fd == "forward" else 2) > self.max_evals:
                return z, Hz, "budget", self._norms(z, z, nrm)[0]
            Hd = self._hvp(x, d)
            kappa = float(d @ Hd)
            if kappa <= 0.0:
                tau = _boundary(*self._norms(z, d, nrm), delta)
                return z + tau * d, Hz + tau * Hd, "negative curvature", delta * delta
            alpha = ry / kappa
            zn = z + alpha * d
            zz, zd, dd = nrm
            if self.tr_norm == "cg":
                zzn = zz + 2.0 * alpha * zd + alpha * alpha * dd
            else:
                zzn = self.pc.mnorm2(zn, zn)
            if zzn >= delta * delta:
                tau = _boundary(*self._norms(z, d, nrm), delta)
                return z + tau * d, Hz + tau * Hd, "boundary", delta * delta
            z = zn
            Hz += alpha * Hd
            r += alpha * Hd
            r3 = r.reshape(-1, 3)
            if float(np.sqrt(np.einsum("ij,ij->i", r3, r3).max())) <= rtol:
                return z, Hz, "converged", zzn
            y = self._precond(r)
            ryn = float(r @ y)
            beta = ryn / ry
            d = -y + beta * d
            # (carried in both modes, used in "cg" only)
            nrm = (zzn, beta * (zd + alpha * dd), ryn + beta * beta * dd)
            ry = ryn
        return z, Hz, "cg cap", self._norms(z, z, nrm)[0]

    # ------------------------------------------------------------------ driver
    def _done(self, x, f, fmax: float) -> bool:
        if fmax >= self.ftol:
            return False
        if self._stale and self.extra_stop is not None:
            # the last evaluation was not at x (a product H v, a rejected step): the
            # indenter's reaction that extra_stop reads must be the state's own
            self.force_fn(x, f)
            self._evals += 1
            self._stale = False
        return self.extra_stop is None or self.extra_stop()

    def minimize(self, max_evals: int | None = None) -> NewtonResult:
        """Relax ``pos`` in place; ``max_evals``: this call's budget (default the solver's)."""
        saved_max = self.max_evals
        self.max_evals = self.max_evals if max_evals is None else int(max_evals)
        self._evals = self._n_hvp = 0
        if not self.reuse_precond:
            self.pc.discard()
        self._pc0 = (self.pc.n_builds, self.pc.t_builds)  # this call's builds: the difference
        try:
            with threadpool_limits(1, "blas"):
                # one BLAS thread: the vector operations are tiny, and BLAS threads would
                # compete with numba's
                return self._minimize(self.pos, self.f)
        finally:
            self.max_evals = saved_max
            self.total_iter += self._evals

    def _result(self, ok, st, why):
        return NewtonResult(ok, self._evals, st.fmax, st.energy, why, st.it, self._n_hvp,
                            self.pc.n_builds - self._pc0[0], self.pc.t_builds - self._pc0[1])

    def _minimize(self, x, f) -> NewtonResult:
        """The outer loop: a trust-region step per iteration until converged or failed."""
        st = _State(energy=self.force_fn(x, f), x_old=np.empty_like(x), f_try=np.empty_like(f))
        self._evals += 1
        self._stale = False
        st.fmax = _fmax(f)
        while True:
            stop = self._check(x, f, st)
            if stop is not None:
                return stop
            if self.pc.stale:
                self.pc.build(x)
            g = -f.reshape(-1)
            if st.it == 0 and st.n_reject == 0:
                self._initial_radius(g)
            n0 = self._n_hvp
            p, Hp, why, pn2 = self._steihaug(x, g, self.delta, self._rtol(st))
            self.pc.spent += self._n_hvp - n0
            if why == "budget":
                return self._result(False, st, f"evaluation budget ({self.max_evals}) spent")
            stop = self._take_step(x, f, g, p, Hp, why, pn2, st)
            if stop is not None:
                return stop

    def _check(self, x, f, st) -> NewtonResult | None:
        """The result when the state ends the call (converged, non-finite, budget)."""
        if not (np.isfinite(st.energy) and np.isfinite(st.fmax)):
            return self._result(False, st, "non-finite force or energy")
        if self._done(x, f, st.fmax):
            return self._result(True, st, "converged")
        if self._evals + 3 > self.max_evals:
            return self._result(False, st, f"evaluation budget ({self.max_evals}) spent")
        return None

    def _initial_radius(self, g: np.ndarray) -> None:
        """Each depth starts from a new predicted state: the radius left by the last depth's
        end game is far too small for it. Twice the M-norm of the preconditioned gradient
        step (~ the Newton step)."""
        y = self._precond(g)
        self.delta = 2.0 * np.sqrt(max(float(g @ y), 1e-300))

    def _rtol(self, st) -> float:
        """Inexact Newton: CG stops when the largest per-particle linear residual (gamma a)
        is ``forcing`` times the force, never below a little under the tolerance (so that an
        accepted step can converge); when only the Archimedes residual is left, further.
        (Eisenstat-Walker's adaptive forcing was tried: 1.5x the Newton steps and builds
        for the same V-cycles on the quickstart, not kept.)"""
        if st.fmax < self.ftol:
            return 0.1 * st.fmax
        return max(self.forcing * st.fmax, 0.3 * self.ftol)

    def _take_step(self, x, f, g, p, Hp, why, pn2, st) -> NewtonResult | None:
        """Try ``x + s p`` (``s`` caps the largest move at ``max_move``), update the radius,
        accept or reject; a result when the trust region collapsed. ``pn2``: ``||p||^2`` in
        the trust-region norm."""
        p3 = p.reshape(-1, 3)
        pmax = float(np.sqrt(np.einsum("ij,ij->i", p3, p3).max()))
        s = self.max_move / pmax if pmax > self.max_move else 1.0
        pred = -(s * float(g @ p) + 0.5 * s * s * float(p @ Hp))
        if pred <= 0.0:
            # only rounding in the finite-difference curvature can do this: shrink
            self.delta *= 0.25
            return self._rejected(st, "trust region collapsed (no predicted decrease)")
        st.x_old[:] = x
        x += s * p3
        e_try = self.force_fn(x, st.f_try)
        self._evals += 1
        st.it += 1
        self.pc.age += 1
        # the energy difference is swamped by rounding near convergence (a sum of ~N
        # terms); there the trapezoid rule on the forces measures the decrease
        ared = st.energy - e_try
        if abs(pred) < 1e-9 * (abs(st.energy) + 1.0):
            ared = 0.5 * s * float((f.reshape(-1) + st.f_try.reshape(-1)) @ p)
        rho = ared / pred if np.isfinite(e_try) else -np.inf
        self._update_radius(rho, s * np.sqrt(max(pn2, 0.0)), why)
        if self.trace is not None:
            self.trace.append((why, self._n_hvp, rho, s, s * pmax, self.delta, st.fmax))
        if rho > 1e-4:
            self._stale = False
            st.energy = e_try
            f[:] = st.f_try
            st.fmax = _fmax(f)
            st.n_reject = 0
            return None
        x[:] = st.x_old
        self._stale = True
        return self._rejected(st, "trust region collapsed (30 rejected steps)")

    def _rejected(self, st, why: str) -> NewtonResult | None:
        st.n_reject += 1
        return self._result(False, st, why) if st.n_reject > 30 else None

    def _update_radius(self, rho: float, pm: float, why: str) -> None:
        """Standard trust-region update from the ratio ``rho`` and the M-norm ``pm`` of the
        step actually taken."""
        if rho < 0.25:
            self.delta = 0.25 * pm
        elif rho > 0.75 and (why in ("boundary", "negative curvature")
                             or pm >= 0.8 * self.delta):
            # from the step actually taken: a step cut to max_move must not let the
            # radius grow without bound (seen: 1e7 after a run of capped steps)
            self.delta = 2.0 * min(self.delta, pm)


class NewtonRelax:
    """What the quasi-static protocol calls at each depth when ``solver = "newton"``:
    :class:`NewtonTR`, and FIRE from where it stopped when it fails (logged with the reason).

    ``minimize()`` returns the last solver's result with ``n_iter`` the force evaluations of
    both (FIRE counts one per iteration)."""

    def __init__(self, newton: NewtonTR, fire, log=None, where=None):
        self.newton = newton
        self.fire = fire
        self.log = log or (lambda s: None)
        self.where = where or (lambda: "")
        self.total_iter = 0
        self.history: list[NewtonResult] = []

    def minimize(self):
        res = self.newton.minimize()
        self.history.append(res)
        msg = (f"newton{self.where()}: {res.n_newton} steps, {res.n_cg} H.v products, "
               f"{res.n_iter} force evaluations, {res.n_precond} preconditioner builds "
               f"({res.t_precond:.2f} s), max force {res.fmax:.2e}")
        if res.converged:
            self.log(msg)
            self.total_iter += res.n_iter
            return res
        self.log(msg + f": not converged ({res.reason}); falling back to FIRE for this depth")
        fres = self.fire.minimize()
        self.log(f"fire fallback{self.where()}: {fres.n_iter} iterations, max force "
                 f"{fres.fmax:.2e} (converged: {fres.converged})")
        fres.n_iter += res.n_iter
        self.total_iter += fres.n_iter
        return fres


def newton_relax(sim, fire, extra_stop) -> NewtonRelax:
    """The Newton relaxer of a :class:`~mdfilm.simulation.Simulation`: the same force
    function, tolerance, evaluation cap (``relax_max_iter``) and Archimedes criterion as its
    FIRE, which is the fallback."""
    p = sim.cfg.protocol
    newton = NewtonTR(sim.forces, sim.system, sim.system.pos, ftol=p.relax_ftol,
                      max_evals=p.relax_max_iter, extra_stop=extra_stop,
                      preconditioner=p.newton_preconditioner)
    return NewtonRelax(newton, fire, log=sim.log,
                       where=lambda: f" at depth {sim.indenter.depth:.4g} a")


class NewtonStrategy(FireRelax):
    """The quasi-static relaxation strategy of ``[protocol] solver = "newton"``
    (:mod:`mdfilm.protocols`): :class:`FireRelax`'s FIRE kept as the fallback, Newton first."""

    def __init__(self, sim):
        super().__init__(sim)
        self.fire = newton_relax(sim, self.fire, self._archimedes_ok)
