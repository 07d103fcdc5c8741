r"""Linearised stability of a sampled loop: whether a sample period is stable at these gains.

:func:`pmctl.simulate_sampled` and the generated C code run the digital blocks (controller,
observer) at t_k = k Ts, hold their outputs over [t_k, t_k+1) and step their states by
z_k+1 = z_k + Ts phi f(t_k, z_k, u_k) (phi from ``pmctl.blocks._block.hold_factors``),
while the plant and a valve run in continuous time. Linearised at a point of the
reference, one period is a map xi_k+1 = A_d xi_k, stable there when the spectral radius of
A_d is below 1. :func:`sampled_stability` computes it along the reference, with the largest
stable Ts; :func:`check_sampled_stability` refuses an unstable Ts and warns near the limit.

The linearisation assumes:

* *frozen points*: at t_j the reference is held at x_ref, v_ref, a_ref(t_j), the plant sits
  on it at the pressure it needs, P* = ``pressure_for_net_force(M (g + a_ref), x, v, plant)``,
  a valve holds P* (P' = 0), the observer's d_hat is 0 (its rest state at zero error) and a
  PID integrator (an ADRC estimate z3) is set so that the command is P*; nothing is said of
  fast reference changes or of states far from the reference;
* *exogenous friction and disturbances*, held at zero force (their states, such as LuGre's
  bristle, left out), so friction's damping near v = 0 is not seen;
* *no saturation*: a point where P* lies outside the controller's [P_min, P_max] (or a
  valve's), or where the command sits at a limit, has no feedback and is skipped;
* *exact measurement*: the digital blocks read x and v at t_k.

Jacobians are central differences of the blocks' own ``outfcn`` and ``updfcn``, so any
controller law works (PBC, PID, SMC, ADRC); the continuous part is discretised exactly for
the held outputs (zero-order hold, the exponential of the augmented matrix).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..model.coefficients import COEFFICIENT_KEYS
from ..model.laws import pressure_for_net_force
from ._block import check_params, hold_factors
from ._checks import check_positive
from .friction import friction
from .loops import closed_loop
from .plant import muscle_plant
from .reference import reference as reference_block

__all__ = ["SampledStability", "SamplingMarginWarning", "UnanalysableLoop",
           "check_sampled_stability", "sampled_stability"]

#: A map is unstable when its spectral radius exceeds 1 + TOLERANCE: slow modes sit at
#: exp(lambda Ts), just below 1 (1 - 1e-5 for lambda = -1 rad/s at Ts = 10 us), and a state
#: that nothing feeds back (a PID integrator with ki = 0) at exactly 1; rounding in the
#: eigenvalues (about 1e-15) must not make either unstable.
TOLERANCE = 1e-9
#: :func:`check_sampled_stability` refuses a spectral radius above 1 + REFUSAL: a growth of
#: more than 1 % per sample at the worst point of the reference (a factor 2.7 in 100 samples).
#: Between 1 and that, the frozen-point linearisation is not decisive: the paper's PBCNDO loop
#: at Ts = 10 ms has 1.0008 at the reversals of eq. 54 (and below 1 elsewhere), and recovers
#: in simulation from a 10 mm position glitch at any phase; it is warned about.
REFUSAL = 0.01
#: Range [s] of the search for the largest stable Ts: 10 log-spaced values a decade.
TS_SEARCH = (1e-5, 1.0)
#: Time span [s] of the points along a reference that is not a sine (not periodic).
WINDOW = 10.0
#: Relative step of the central differences (about the cube root of machine epsilon).
STEP = 1e-5

_DIGITAL, _CONTINUOUS, _EXOGENOUS = ("controller", "observer"), ("plant", "valve"), (
    "disturbance", "reference")
_ROLES = (*_DIGITAL, *_CONTINUOUS, *_EXOGENOUS, "signal")
#: (role, fewest, most) blocks of each role a loop may have.
_COUNTS = (("controller", 1, 1), ("plant", 1, 1), ("reference", 1, 1), ("observer", 0, 1),
           ("valve", 0, 1))
#: Controller states set so that the command is P*: the PID integrator, the ADRC's estimate.
_TRIM_STATES = ("i", "z3")


class UnanalysableLoop(ValueError):
    """The loop has a block or a structure the linearisation does not handle (named)."""


class SamplingMarginWarning(UserWarning):
    """A stable sample period within the warning margin of the largest stable one."""


@dataclass(frozen=True)
class SampledStability:
    """Outcome of :func:`sampled_stability`.

    Parameters
    ----------
    Ts : float
        Sample period analysed [s].
    spectral_radius : float
        Largest spectral radius of the linearised one-period map over the points
        (dimensionless); nan when every point was skipped.
    worst_time : float
        Time along the reference of the point with that radius [s]; nan when none.
    largest_stable_Ts : float
        Largest sample period found stable at every point [s]: the first unstable one of
        the search (log grid from 1e-5 s to 1 s, then bisection) is at most 1 % above it;
        ``math.inf`` when none up to 1 s is unstable, 0 when even 1e-5 s is.
    points : tuple of float
        Times of the points linearised [s].
    skipped : tuple of float, optional
        Times skipped as saturated [s].
    eigenvalues : tuple of complex, optional
        Eigenvalues of the map at ``worst_time``, largest modulus first.
    loop : str, optional
        Name of the loop (controller and observer names for a controller block).
    """

    Ts: float
    spectral_radius: float
    worst_time: float
    largest_stable_Ts: float
    points: tuple
    skipped: tuple = ()
    eigenvalues: tuple = ()
    loop: str = "loop"

    @property
    def stable(self) -> bool:
        """Whether the spectral radius is at most 1 + ``TOLERANCE`` (True with no point)."""
        return not self.spectral_radius > 1.0 + TOLERANCE

    @property
    def margin(self) -> float:
        """Ts / largest_stable_Ts (dimensionless): below 1 stable; 0 if no Ts is unstable."""
        return self.Ts / self.largest_stable_Ts if self.largest_stable_Ts > 0 else math.inf

    def describe(self) -> str:
        """One line naming Ts, the spectral radius (and where) and the largest stable Ts.

        Returns
        -------
        str
            Such as ``"loop 'pbc', Ts = 0.01 s: spectral radius 0.992 at t = 2 s (16
            points, 0 saturated); largest stable Ts 0.0789 s"``.
        """
        radius = ("no unsaturated point to linearise" if math.isnan(self.spectral_radius) else
                  f"spectral radius {self.spectral_radius:.3g} at t = {self.worst_time:.3g} s "
                  f"({len(self.points)} points, {len(self.skipped)} saturated)")
        return (f"loop {self.loop!r}, Ts = {self.Ts:.3g} s: {radius}; "
                f"largest stable Ts {_limit_text(self.largest_stable_Ts)}")


def _limit_text(value):
    if value == math.inf:
        return f"above {TS_SEARCH[1]:g} s"
    if value == 0.0:        # unstable at every Ts searched: so, most likely, in continuous time
        return f"below {TS_SEARCH[0]:g} s (the loop linearised is unstable at every Ts tried)"
    return f"{value:.3g} s"


def _role(block):
    return getattr(getattr(block, "pmctl_block", None), "role", None)


def _as_loop(system, observer, params):
    """The loop to analyse, its merged parameters and its name."""
    if hasattr(system, "syslist"):
        if observer is not None:
            raise ValueError("pass either a loop or a controller block (and its observer), "
                             "not a loop and an observer")
        return system, check_params(system, params), system.name
    if _role(system) != "controller":
        raise ValueError(f"system must be a loop or a pmctl controller block, got {system!r:.80}")
    if observer is not None and _role(observer) != "observer":
        raise ValueError(f"observer must be a pmctl observer block, got {observer!r:.80}")
    base = {**system.params, **(observer.params if observer is not None else {})}
    unknown = [k for k in (params or {}) if k not in base]
    if unknown:
        raise ValueError(f"unknown parameter {unknown[0]!r}; the blocks have {', '.join(base)}")
    local = system.pmctl_block.validate({**base, **(params or {})})
    missing = [k for k in (*COEFFICIENT_KEYS, "M", "g") if k not in local]
    if missing:
        raise UnanalysableLoop(f"controller {system.name!r} has no nominal model ({missing[0]} is "
                         "missing) to close the loop with; pass a loop instead")
    plant = muscle_plant({k: local[k] for k in COEFFICIENT_KEYS}, M=local["M"], g=local["g"],
                         damping=system.pmctl_block.options.get("damping", "velocity"),
                         v_blend=local.get("v_blend", 1e-3))
    name = system.name + ("" if observer is None else observer.name)
    loop = closed_loop(system, plant=plant, observer=observer, disturbance=friction(0.0),
                       reference=reference_block(), name=name)
    return loop, check_params(loop, params), name


def _rows(blocks, slices):
    """The rows of ``slices`` (inputs, outputs or states) of the blocks numbered ``blocks``."""
    return [i for k in blocks for i in range(slices[k].start, slices[k].stop)]


def _central(fn, z, which, h):
    """Jacobian of ``fn`` (columns of z -> columns) against z[which], central differences."""
    n = len(which)
    cols = np.repeat(z[:, None], 2 * n, axis=1)
    cols[which, np.arange(n)] += h
    cols[which, n + np.arange(n)] -= h
    values = fn(cols)
    return (values[:, :n] - values[:, n:]) / (2.0 * h)


class _Linearisation:
    """Per point along the reference, the Jacobians of the loop's sampled map.

    xi is the continuous states (plant, valve), then the digital ones (controller,
    observer); h the digital outputs the other blocks read. ``A`` (nc, nc), ``B`` (nc, nh):
    continuous rates against their states and h; ``Jh`` (nh, n), ``Jf`` (nd, n): h and the
    digital states' rates against xi at a sample.
    """

    def __init__(self, system, observer, params, points):
        loop, self.params, self.name = _as_loop(system, observer, params)
        self.blocks, roles = list(loop.syslist), [_role(b) for b in loop.syslist]
        for block, role in zip(self.blocks, roles, strict=True):
            if role not in _ROLES or (role == "signal" and block.nstates):
                why = ("it is not a pmctl block" if role is None else "a signal block has no "
                       "states" if role == "signal" else f"its role {role!r} is none of "
                       f"{', '.join(map(repr, _ROLES))}")
                raise UnanalysableLoop(f"cannot linearise the sampled loop {loop.name!r} at "
                                       f"block {block.name!r}: {why}")
        for role, fewest, most in _COUNTS:
            if not fewest <= roles.count(role) <= most:
                raise UnanalysableLoop(f"cannot linearise the sampled loop {loop.name!r}: it "
                                       f"has {roles.count(role)} {role} blocks, not {fewest} "
                                       f"to {most}")
        self.ins, self.outs, self.sts = (
            [slice(o, o + getattr(b, size)) for o, b in zip(offsets, self.blocks, strict=True)]
            for offsets, size in ((loop.input_offset, "ninputs"),
                                  (loop.output_offset, "noutputs"),
                                  (loop.state_offset, "nstates")))
        self.cmap, self.nstates = np.asarray(loop.connect_map, dtype=float), loop.nstates
        self.digital, self.continuous, self.exogenous = (
            [k for k, r in enumerate(roles) if r in kinds] for kinds in (_DIGITAL, _CONTINUOUS,
                                                                         _EXOGENOUS))
        self.ref, self.ctrl, self.plant = (roles.index(r) for r in ("reference", "controller",
                                                                    "plant"))
        self.cont, self.dig = _rows(self.continuous, self.sts), _rows(self.digital, self.sts)
        self.dig_out = _rows(self.digital, self.outs)
        reads = _rows([k for k in range(len(roles)) if k not in self.digital], self.ins)
        self.held = [i for i, j in enumerate(self.dig_out) if self.cmap[reads, j].any()]
        self.order = self._order()
        self._linearise(points)

    def _order(self):
        """The blocks in an order in which each reads outputs already computed."""
        needs = {}
        for k, block in enumerate(self.blocks):
            through = block.pmctl_block.feedthrough
            labels = (() if through is False or k in self.exogenous
                      else block.input_labels if through is True else through)
            rows = [self.ins[k].start + block.input_labels.index(s) for s in labels]
            cols = np.flatnonzero(self.cmap[rows].any(axis=0)) if rows else []
            needs[k] = {j for j, s in enumerate(self.outs) for c in cols if s.start <= c < s.stop}
        order = []
        while len(order) < len(self.blocks):
            ready = [k for k in needs if k not in order and needs[k] <= set(order)]
            if not ready:
                raise UnanalysableLoop("cannot linearise: an algebraic loop among blocks "
                                 f"{[self.blocks[k].name for k in needs if k not in order]}")
            order += ready
        return order

    def _call(self, fn, k, t, x, u):
        """``fn`` of block k on the columns of x and u: (rows, columns)."""
        n = u.shape[1]
        if self.blocks[k].pmctl_block.elementwise:
            value = np.asarray(fn(t, x, u, self.params), dtype=float)
            return np.broadcast_to(value.reshape(len(value), -1), (len(value), n))
        return np.column_stack([np.asarray(fn(t, x[:, c], u[:, c], self.params),
                                           dtype=float).reshape(-1) for c in range(n)])

    def _pass(self, t, r, X, held=None):
        """Every output and input; the reference is r, disturbances 0, digital outputs held."""
        y = np.zeros((self.cmap.shape[1], X.shape[1]))
        for k in self.order:
            block, out = self.blocks[k], self.outs[k]
            if k in self.exogenous:
                y[out] = r[:, None] if k == self.ref else 0.0
            elif held is not None and k in self.digital:
                y[out] = held[[i for i, j in enumerate(self.dig_out) if out.start <= j < out.stop]]
            elif block.outfcn is None:
                y[out] = X[self.sts[k]][:block.noutputs]
            else:
                y[out] = self._call(block.outfcn, k, t, X[self.sts[k]], self.cmap[self.ins[k]] @ y)
        return y, self.cmap @ y

    def _rates(self, t, X, u, which):
        parts = [self._call(self.blocks[k].updfcn, k, t, X[self.sts[k]], u[self.ins[k]])
                 for k in which if self.blocks[k].nstates]
        return np.vstack(parts) if parts else np.zeros((0, X.shape[1]))

    def _linearise(self, points):
        """Operating points along the reference, their Jacobians; saturated ones skipped."""
        ref, plant, ctrl = (self.blocks[k] for k in (self.ref, self.plant, self.ctrl))
        local = {k: self.blocks[k].pmctl_block.local(self.params) for k in range(len(self.blocks))}
        omega = abs(local[self.ref]["omega"]) if "omega" in ref.pmctl_block.bounds else 0.0
        period = 2.0 * math.pi / omega if omega > 0.0 else WINDOW
        bounded = [local[k] for k, b in enumerate(self.blocks) if _role(b) in ("controller",
                                                                            "valve")]
        low = max(p.get("P_min", -math.inf) for p in bounded)
        high = min(p.get("P_max", math.inf) for p in bounded)
        pl, rule = local[self.plant], plant.pmctl_block.options.get("damping", "velocity")
        self.P_at = self.dig_out.index(self.outs[self.ctrl].start + ctrl.output_labels.index("P"))
        ops, self.times, self.skipped = [], [], []
        for j in range(points):
            t = period * j / points
            r = self._call(ref.outfcn, self.ref, t, np.zeros((0, 1)), np.zeros((0, 1)))[:, 0]
            x, v, a = (r[ref.output_labels.index(s)] for s in ("x_ref", "v_ref", "a_ref"))
            P = float(pressure_for_net_force(pl["M"] * (pl["g"] + a), x, v, pl, rule=rule,
                                             v_blend=pl["v_blend"])[0])
            X = np.zeros(self.nstates)
            op = {"x_ref": x, "v_ref": v, "a_ref": a, "x": x, "v": v, "P": P}
            for k, block in enumerate(self.blocks):
                if block.pmctl_block.rest_state is not None and block.nstates:
                    X[self.sts[k]] = block.pmctl_block.rest_state(op, local[k])
            self._trim(t, r, X, P)
            command = self._pass(t, r, X[:, None])[0][self.dig_out[self.P_at], 0]
            if low <= P <= high and low < command < high:
                self.times.append(t)
                ops.append((t, r, X, P))
            else:
                self.skipped.append(t)
        xi = self.cont + self.dig
        scale = np.max(np.abs([op[2][xi] for op in ops]), axis=0) if ops else np.ones(len(xi))
        self.h = STEP * np.where(scale > 0.0, scale, 1.0)
        n, nc, nh, nd = len(xi), len(self.cont), len(self.held), len(self.dig)
        jac = [self._jacobians(*op) for op in ops]
        self.A, self.B, self.Jh, self.Jf = (np.array([m[i] for m in jac]).reshape(len(ops), *s)
                                            for i, s in enumerate([(nc, nc), (nc, nh), (nh, n),
                                                                   (nd, n)]))

    def _trim(self, t, r, X, P):
        """Set the controller's trim state, if it has one, so that it commands P (in place)."""
        ctrl = self.blocks[self.ctrl]
        for label in [s for s in _TRIM_STATES if s in ctrl.state_labels][:1]:
            i = self.sts[self.ctrl].start + ctrl.state_labels.index(label)
            for _ in range(2):                   # the command is affine in it: a secant step
                step = 1e-6 * max(abs(X[i]), 1.0)
                both = np.repeat(X[:, None], 2, axis=1)
                both[i, 1] += step
                before, after = self._pass(t, r, both)[0][self.dig_out[self.P_at]]
                if after != before:
                    X[i] += step * (P - before) / (after - before)

    def _jacobians(self, t, r, X, P):
        """A, B, Jh, Jf at one point."""
        xi, nx, nh = self.cont + self.dig, len(X), len(self.held)

        def sample(cols):
            y, u = self._pass(t, r, cols)
            return np.vstack([y[self.dig_out][self.held], self._rates(t, cols, u, self.digital)])

        def between(cols):
            _, u = self._pass(t, r, cols[:nx], held=cols[nx:])
            return self._rates(t, cols[:nx], u, self.continuous)

        J = _central(sample, X, xi, self.h)
        held = self._pass(t, r, X[:, None])[0][self.dig_out, 0]
        held[self.P_at] = P                      # the plant is linearised at P*
        steps = np.concatenate([self.h[:len(self.cont)],
                                STEP * np.maximum(np.abs(held[self.held]), 1.0)])
        C = _central(between, np.concatenate([X, held]),
                     self.cont + [nx + i for i in self.held], steps)
        return C[:, :len(self.cont)], C[:, len(self.cont):], J[:nh], J[nh:]

    def maps(self, Ts):
        """The one-period maps, (len(Ts), points, n, n), at the sample periods ``Ts`` [s]."""
        Ts = np.atleast_1d(np.asarray(Ts, dtype=float))
        nc, nh, n = len(self.cont), len(self.held), len(self.cont) + len(self.dig)
        aug = np.zeros((len(self.times), nc + nh, nc + nh))
        aug[:, :nc, :nc], aug[:, :nc, nc:] = self.A, self.B
        E = _expm(Ts[:, None, None, None] * aug)         # zero-order hold: [[Phi, Gamma], [0, I]]
        top = E[..., :nc, :nc] @ np.eye(n)[:nc] + E[..., :nc, nc:] @ self.Jh
        phi = []
        for k in self.digital:
            info = self.blocks[k].pmctl_block
            f = hold_factors(info, info.local(self.params), Ts) if self.blocks[k].nstates else []
            phi += [np.ones_like(Ts)] * self.blocks[k].nstates if f is None else list(f)
        step = (Ts * np.array(phi).reshape(-1, len(Ts))).T[:, None, :, None]
        return np.concatenate([top, np.eye(n)[nc:] + step * self.Jf], axis=-2)

    def radii(self, Ts):
        """The spectral radii, (len(Ts), points)."""
        return np.abs(np.linalg.eigvals(self.maps(Ts))).max(axis=-1)


def _expm(M):
    """The exponential of each matrix of a stack (..., m, m), as scipy.linalg.expm gives it.

    scipy takes a stack one matrix at a time (0.1 ms each); this is one batch: scaling and
    squaring, the Taylor series to the 18th power of M / 2^s (infinity norm <= 1/2, where it
    is exact to 1e-23 relative), then s squarings.
    """
    shape, M = M.shape, M.reshape(-1, *M.shape[-2:])
    norm = np.abs(M).sum(axis=-1).max(axis=-1)
    s = np.clip(np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5)), 0, None).astype(int)
    X, eye = M / (2.0 ** s)[:, None, None], np.eye(M.shape[-1])
    E = eye + X / 18.0
    for k in range(17, 0, -1):
        E = eye + (X @ E) / k
    with np.errstate(over="ignore", invalid="ignore"):   # an unstable A at a long Ts: inf
        for i in range(int(s.max(initial=0))):
            E[s > i] = E[s > i] @ E[s > i]
    return E.reshape(shape)


def sampled_stability(system, observer=None, *, Ts, params=None, points=16):
    r"""Spectral radius of a loop's linearised sampled map along its reference, and the Ts limit.

    Parameters
    ----------
    system : InterconnectedSystem or NonlinearIOSystem
        A loop (:func:`~pmctl.closed_loop`) with one controller, plant and reference and at
        most one observer and valve; or a controller block, closed with the nominal plant
        of its own model (:func:`~pmctl.muscle_plant` with its coefficients, M, g and
        damping rule), no valve, no friction and the reference of eq. 54.
    observer : NonlinearIOSystem, optional
        The observer of a controller block (not with a loop).
    Ts : float
        Sample period [s], > 0.
    params : mapping, optional
        Parameter overrides keyed ``"<block>.<name>"``.
    points : int, default 16
        Number of points, evenly over one period of the reference from t = 0 (2 pi / omega
        for a sine) or over ``WINDOW`` = 10 s for any other reference.

    Returns
    -------
    SampledStability
        The largest spectral radius at Ts and where, the largest stable Ts, the points.

    Raises
    ------
    ValueError
        For a block the analysis cannot place (not a pmctl block; a role other than plant,
        valve, controller, observer, disturbance, reference, signal), a missing or
        repeated controller, plant or reference, a bad parameter or Ts.

    Notes
    -----
    With xi = (continuous states, digital states), h the held outputs that the continuous
    part reads, S_c and S_d the selections of the two parts, phi the hold factors:

    .. math::

        \xi_{k+1} = \begin{pmatrix} \Phi S_c + \Gamma J_h \\
        S_d + T_s \operatorname{diag}(\varphi) J_f \end{pmatrix} \xi_k, \qquad
        \begin{pmatrix} \Phi & \Gamma \\ 0 & I \end{pmatrix}
        = \exp\left(T_s \begin{pmatrix} A & B \\ 0 & 0 \end{pmatrix}\right)

    The Jacobians do not depend on Ts, so the search only recomputes exponentials; it
    stops at the first unstable Ts of its grid (a stable window beyond is not seen). In
    the PBC with an NDO that reads the command, z does not feed back on itself (the
    command holds -d_hat): d_hat_k+1 is about (1 - c2 Ts / M) d_hat_k through the plant
    whatever the observer's step, so ``discretisation="zoh"`` does not lift the limit of
    about 2 M / c2 (10 ms for the defaults). Behind a valve the NDO reads the valve's
    pressure, and there the ZOH step does lift it (27 ms against 8.7 ms, 30 ms valve).

    Examples
    --------
    >>> from pmctl import closed_loop, ndo, pbc_controller, sampled_stability
    >>> result = sampled_stability(closed_loop("pbc"), Ts=0.01)
    >>> result.stable, round(result.largest_stable_Ts, 3)
    (True, 0.079)
    >>> euler = sampled_stability(pbc_controller(), ndo(discretisation="euler"), Ts=0.02)
    >>> euler.stable, round(euler.largest_stable_Ts / (2 * 3.0 / 600.0), 2)   # 2 M / c2
    (False, 0.99)
    """
    Ts = check_positive("sample period Ts", Ts, "s")
    if not isinstance(points, int | np.integer) or points < 1:
        raise ValueError(f"points must be an integer >= 1, got {points!r}")
    lin = _Linearisation(system, observer, params, int(points))
    times, skipped = tuple(map(float, lin.times)), tuple(map(float, lin.skipped))
    if not times:
        return SampledStability(Ts, math.nan, math.nan, math.inf, (), skipped, (), lin.name)
    grid = np.unique(np.append(np.logspace(*np.log10(TS_SEARCH), 51), Ts))
    radii = lin.radii(grid)
    unstable = radii.max(axis=1) > 1.0 + TOLERANCE
    largest = math.inf if not unstable.any() else 0.0 if unstable[0] else None
    if largest is None:                          # bisect from the first unstable Ts to 1 %
        lo, hi = grid[np.argmax(unstable) - 1], grid[np.argmax(unstable)]
        while hi > 1.01 * lo:
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if lin.radii([mid]).max() > 1.0 + TOLERANCE else (mid, hi)
        largest = float(lo)
    at = radii[int(np.searchsorted(grid, Ts))]
    worst = int(np.argmax(at))
    values = np.linalg.eigvals(lin.maps([Ts])[0, worst])
    return SampledStability(Ts, float(at[worst]), times[worst], largest, times, skipped,
                            tuple(complex(v) for v in values[np.argsort(-np.abs(values))]),
                            lin.name)


def check_sampled_stability(system, observer=None, *, Ts, params=None, warn_margin=0.5):
    """Refuse a sample period at which the linearised sampled loop is unstable; warn near it.

    Parameters
    ----------
    system : InterconnectedSystem or NonlinearIOSystem
        A loop or a controller block, as for :func:`sampled_stability`.
    observer : NonlinearIOSystem, optional
        The observer of a controller block (not with a loop).
    Ts : float
        Sample period [s], > 0.
    params : mapping, optional
        Parameter overrides keyed ``"<block>.<name>"``.
    warn_margin : float, default 0.5
        Warn when Ts > warn_margin * largest_stable_Ts, in (0, 1]: by default when the
        sample period is less than a factor 2 below the largest stable one.

    Returns
    -------
    SampledStability
        The result of :func:`sampled_stability` (16 points).

    Raises
    ------
    ValueError
        When the spectral radius exceeds 1 + ``REFUSAL`` (1.01) at some point, naming
        Ts, the loop, the spectral radius, the time along the reference and the largest
        stable Ts; or for the errors of :func:`sampled_stability`.

    Warns
    -----
    SamplingMarginWarning
        A :class:`UserWarning`: the spectral radius is above 1 but at most 1.01 (at the
        limit), or Ts is above ``warn_margin`` times the largest stable Ts.

    Examples
    --------
    >>> from pmctl import check_sampled_stability, closed_loop, ndo, pbc_controller
    >>> check_sampled_stability(closed_loop("pbcndo"), Ts=0.001).stable
    True
    >>> check_sampled_stability(pbc_controller(), ndo(discretisation="euler"), Ts=0.02)
    Traceback (most recent call last):
    ...
    ValueError: sample period Ts = 0.02 s is unstable for the loop 'pbcndo': spectral ...
    """
    if not 0.0 < warn_margin <= 1.0:
        raise ValueError(f"warn_margin must be in (0, 1], got {warn_margin!r}")
    result = sampled_stability(system, observer, Ts=Ts, params=params)
    where = (f"spectral radius {result.spectral_radius:.4f} of the linearised sampled loop "
             f"(at t = {result.worst_time:.3g} s along the reference)")
    limit = _limit_text(result.largest_stable_Ts)
    if result.spectral_radius > 1.0 + REFUSAL:
        raise ValueError(f"sample period Ts = {result.Ts:.3g} s is unstable for the loop "
                         f"{result.loop!r}: {where}; the largest stable Ts at these gains is "
                         f"{limit}")
    if not result.stable:
        warnings.warn(f"sample period Ts = {result.Ts:.3g} s of the loop {result.loop!r} is at "
                      f"the stability limit: {where}; the largest stable Ts at these gains is "
                      f"{limit}", SamplingMarginWarning, stacklevel=2)
    elif result.Ts > warn_margin * result.largest_stable_Ts:
        warnings.warn(f"sample period Ts = {result.Ts:.3g} s of the loop {result.loop!r} is "
                      f"within a factor {1.0 / warn_margin:.3g} of the largest stable Ts, "
                      f"{limit} at these gains: {where}", SamplingMarginWarning, stacklevel=2)
    return result
