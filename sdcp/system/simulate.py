"""A System's closed loop in float64: the items in the engine's order, the flow by scipy's DOP853
(control held over each period), optional states inside every period; falsification by
Simulation.violations; noise patterns for lower bounds and tests."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..measured import parse
from .expressions import _compile, _compile_guard
from .problem import _eta

if TYPE_CHECKING:
    from . import System

# solve_ivp's tolerances per state component: the float64 reference of a run, far below any flowpipe width
RTOL, ATOL = 1e-10, 1e-12
_BATCH = 4096  # state components per solve_ivp system (see _integrate; benchmarks/bench_simulate.py)


class Simulating:
    """System's float64 simulation (a mixin of sdcp.system.System)."""

    # ------------------------------------------------------------------ float64 simulation

    @property
    def compiled(self) -> list[tuple[str, Any]]:
        """The step as numpy callables over a name -> array environment (cached): the controller's
        inputs, the flow's right-hand sides, the update items, the goal."""
        cache = self.__dict__.get("_compiled")
        if cache is None:
            names = {*self.variables, *self.quantity_names, *self.output_names, *self.locals}
            cache = [("input", [_compile(e, names, self.source) for e in self.inputs])]
            if self.flow is not None:
                cache.append(("flow", [(v, _compile(e, names, f"{self.source}: flow.odes.{v}")) for v, e in self.flow.odes]))
            for it in self.update:
                if it.kind == "assign":
                    cache.append(("assign", (it.target, _compile(it.expr, names, self.source))))
                else:
                    cache.append(("jump", (_compile_guard(it.expr, names, self.source),
                                           [(v, _compile(e, names, self.source)) for v, e in it.resets])))
            cache.append(("goal", _compile_guard(self.goal, names, self.source) if self.goal else None))
            self.__dict__["_compiled"] = cache
        return cache

    def simulate(
        self,
        x0: np.ndarray,
        steps: int,
        noise: np.ndarray | Callable[[np.ndarray, int], np.ndarray] | None = None,
        *,
        bounds: Any = None,
        scale: np.ndarray | None = None,
        substeps: bool | int = False,
    ) -> "Simulation":
        """Closed-loop runs from x0 (N, n): at every visited state estimate_q = expr_q(x) + w_q; for
        k < T the controller reads the estimates, then its outputs' post-processing and saturation,
        the flow (scipy's DOP853 with the controls held, RTOL/ATOL per state component), the update
        and the goal act. The noise w is `noise` (N, T+1, m), or `noise(x, k)` -> (N, m) of the
        states x (N, n) at step k (a perception error model, to make data), or `scale` (N, T+1, m)
        in [-1, 1] times the bound at the current state and step (`bounds` as for `problem`); a
        system that perceives nothing takes none. A run that reaches a state without a bound stops
        there (alive False, NaN after). A run at the goal stays there.
        substeps (with a flow): also record the states inside every period: True at the flow's
        integration steps (10 parts of an adaptive one), an integer m at m equal parts; the
        property's instants inside a period are added (`Simulation.subtimes`)."""
        x0 = np.asarray(x0, dtype=np.float64)
        n, m = len(self.variables), len(self.measured)
        if x0.ndim != 2 or x0.shape[1] != n:
            raise InputError(f"x0 must have shape (N, {n}) ({', '.join(self.variables)}), got {x0.shape}")
        if not isinstance(steps, (int, np.integer)) or steps < 0:
            raise InputError(f"steps must be a non-negative integer, got {steps!r}")
        N = x0.shape[0]
        per_quantity = self._bounds_per_quantity(bounds) if bounds is not None else None
        shape = (N, steps + 1, m)
        if m == 0 and noise is None and scale is None:
            noise = np.zeros(shape)  # the controller reads the true state
        if (noise is None) == (scale is None) or (scale is not None and per_quantity is None):
            raise InputError("give either noise, or bounds and scale")
        model = noise if callable(noise) else None
        given = None if model else np.asarray(noise if noise is not None else scale, dtype=np.float64)
        if given is not None and given.shape != shape:
            raise InputError(f"{'noise' if noise is not None else 'scale'} must have shape {shape}, got {given.shape}")
        offsets = self._subtimes(substeps)
        measure = [parse(q["expr"], self.variables) for q in self.measured]
        states = np.full((N, steps + 1, n), np.nan)
        states[:, 0] = x0
        substates = None if offsets is None else np.full((N, steps, offsets.size, n), np.nan)
        estimates = np.full(shape, np.nan)
        controls = np.full((N, steps, len(self.outputs)), np.nan)
        used = np.full(shape, np.nan)
        at_goal = np.zeros(N, dtype=bool)
        alive = np.ones(N, dtype=bool)
        goal_step = np.full(N, -1)
        prog = self.compiled
        for k in range(steps + 1):
            x = states[:, k]
            if per_quantity is not None:
                eta = np.stack([_eta(b, x, k, self.variables, q if b.kind == "partition" and b.eta.shape[1] > 1 else 0)
                                for q, b in enumerate(per_quantity)], axis=1)
                if k < steps:  # the last estimate is recorded, not acted on
                    alive &= np.isfinite(eta).all(axis=1) | at_goal
                w = given[:, k] * eta
            elif model is not None:
                w = np.asarray(model(x, k), dtype=np.float64).reshape(N, m)
            else:
                w = given[:, k]
            used[:, k] = w
            env = {v: x[:, i] for i, v in enumerate(self.variables)}
            for q, lin in enumerate(measure):
                env[self.measured[q]["name"]] = lin(x) + w[:, q]
            estimates[:, k] = np.stack([env[qn] for qn in self.quantity_names], axis=1) if m else np.zeros((N, 0))
            if k == steps:
                break
            raw = self.controller.forward_all(np.stack([np.broadcast_to(f(env), (N,)) for f in prog[0][1]], axis=1))
            for j, o in enumerate(self.outputs):  # u = scale N(x)_j + offset, then the saturation
                u = raw[:, j] if (o.scale, o.offset) == (1.0, 0.0) else o.scale * raw[:, j] + o.offset
                env[o.name] = np.clip(u, *o.saturation) if o.saturation is not None else u
                controls[:, k, j] = env[o.name]
            for kind, payload in prog[1:-1]:
                if kind == "flow":  # runs at the goal stay; a stopped run (NaN) is not integrated
                    inner = self._integrate(payload, env, ~at_goal & np.isfinite(x).all(axis=1), offsets, k)
                    if substates is not None:
                        substates[:, k] = inner
                elif kind == "assign":
                    target, f = payload
                    env[target] = np.broadcast_to(f(env), (N,))
                else:  # every right-hand side sees the values before the reset
                    guard, resets = payload
                    g = guard(env)
                    new = [(v, f(env)) for v, f in resets]
                    for v, val in new:
                        env[v] = np.where(g, val, env[v])
            nxt = np.where((~at_goal)[:, None], np.stack([env[v] for v in self.variables], axis=1), x)  # the goal is absorbing
            goal = prog[-1][1]
            if goal is not None:
                reached = ~at_goal & goal({**env, **{v: nxt[:, i] for i, v in enumerate(self.variables)}})
                goal_step = np.where(reached, k + 1, goal_step)
                at_goal |= reached
            states[:, k + 1] = np.where(alive[:, None], nxt, np.nan)
        if substates is not None:  # a run that stopped at a sample has no flow after it
            substates[np.isnan(states[:, 1:]).any(axis=2)] = np.nan
        return Simulation(self, states, estimates, controls[..., 0] if len(self.outputs) == 1 else controls, used, goal_step,
                          alive, np.arange(steps + 1) * self.period, substates, offsets)

    def _subtimes(self, substeps: bool | int) -> np.ndarray | None:
        """Offsets in [0, period] (both ends) at which a period's states are recorded, or None."""
        if substeps is False or substeps is None:
            return None
        if self.flow is None:
            raise InputError("substeps need a system with a flow (the states between control instants)")
        P = self.flow.period
        if substeps is True:
            if self.flow.step == "adaptive":
                offsets = np.linspace(0.0, P, 11)
            else:  # the engine's integration steps: h, 2h, ..., the last one ending at the period
                h = float(self.flow.step)
                parts = max(1, math.ceil(P / h - 1e-9))
                offsets = np.append(np.arange(parts) * h, P)
        elif isinstance(substeps, (int, np.integer)) and not isinstance(substeps, bool) and 1 <= substeps <= 10**4:
            offsets = np.linspace(0.0, P, int(substeps) + 1)
        else:
            raise InputError(f"substeps must be True or a number of parts in [1, 10000], got {substeps!r}")
        instants = [t - math.floor(t / P) * P for key in ("at", "from", "to") if (t := (self.property or {}).get(key)) is not None]
        offsets = np.unique(np.concatenate([offsets, [t for t in instants if 0 < t < P]]))
        offsets[-1] = P
        return offsets

    def _integrate(self, odes: list[tuple[str, Callable]], env: dict[str, np.ndarray], rows: np.ndarray,
                   offsets: np.ndarray | None, k: int) -> np.ndarray | None:
        """The flow of one period for the runs `rows`, every value but the ODEs' variables held:
        env's ODE variables become their values at the period's end; returns the states at
        `offsets` (N, J, n), NaN for the other runs. Runs are integrated in batches as one system
        whose tolerances are divided by sqrt(its size): solve_ivp's error norm is the RMS over the
        components, so each component then meets RTOL/ATOL as if solved alone."""
        from scipy.integrate import solve_ivp

        N = rows.size
        names = [v for v, _ in odes]
        d, P = len(names), self.flow.period
        idx = np.flatnonzero(rows)
        inner = None if offsets is None else np.full((N, offsets.size, len(self.variables)), np.nan)
        ends = {v: np.array(env[v], dtype=np.float64, copy=True) for v in names}
        per = max(1, _BATCH // d)
        for start in range(0, idx.size, per):
            r = idx[start:start + per]
            held = {key: (val[r] if isinstance(val, np.ndarray) and val.shape[:1] == (N,) else val) for key, val in env.items()}

            def rhs(t: float, y: np.ndarray) -> np.ndarray:
                e = {**held, **dict(zip(names, y.reshape(d, r.size)))}
                return np.concatenate([np.broadcast_to(f(e), (r.size,)) for _, f in odes])

            tighten = math.sqrt(r.size * d)
            with np.errstate(all="ignore"):
                sol = solve_ivp(rhs, (0.0, P), np.concatenate([held[v] for v in names]), method="DOP853",
                                rtol=RTOL / tighten, atol=ATOL / tighten, t_eval=offsets)
            if sol.status != 0 or not np.isfinite(sol.y).all():
                raise InputError(f"{self.name or 'the system'}: the simulated flow of step {k} does not stay finite "
                                 f"({sol.message})")
            y = sol.y.reshape(d, r.size, -1)
            for j, v in enumerate(names):
                ends[v][r] = y[j, :, -1]
            if inner is not None:
                for i, v in enumerate(self.variables):
                    inner[r, :, i] = y[names.index(v)] if v in names else np.asarray(held[v])[:, None]
        env.update(ends)
        return inner

    def sample_initial(self, initial: Mapping[str, Sequence[float]], n: int, seed: int = 0) -> np.ndarray:
        """(n, len(variables)) initial states for sampled checks: the box's corners first (all of
        them when they are at most half of n, else random ones), then uniform points, every other
        one with the disturbances at random extremes of their ranges."""
        box = self.initial_box(initial)
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"the number of initial states must be a positive integer, got {n!r}")
        rng = np.random.default_rng(seed)
        d = len(self.variables)
        lo, hi = box[:, 0], box[:, 1]
        if 2 ** d <= n // 2:
            bits = (np.arange(2 ** d)[:, None] >> np.arange(d)[None, :]) & 1
        else:
            bits = rng.integers(0, 2, size=(n // 2, d))
        corners = np.where(bits == 1, hi, lo)
        inside = rng.uniform(lo, hi, size=(n - corners.shape[0], d))
        cols = [self.index(w) for w in self.disturbances]
        if cols:
            ext = rng.integers(0, 2, size=(inside.shape[0], len(cols)))
            pick = np.arange(inside.shape[0]) % 2 == 0
            inside[np.ix_(pick, cols)] = np.where(ext[pick] == 1, hi[cols], lo[cols])
        return np.concatenate([corners, inside])

    def trajectories(self, sim: "Simulation", meta: Mapping[str, Any] | None = None) -> Any:
        """A TrajectorySet (sdcp.data) of a simulation; a run ends at the goal (its length), as in
        `sdcp collect`. Every run must have stayed where the bound has a value."""
        from ..data import TrajectorySet

        if not sim.alive.all():
            raise InputError(f"{int((~sim.alive).sum())} runs met a state without a bound; they cannot be trajectories")
        if sim.controls.ndim != 2:
            raise InputError(f"a TrajectorySet holds one control per step; {self.name or 'the system'} has {sim.controls.shape[2]}")
        steps = sim.controls.shape[1]
        lengths = np.where(sim.goal_step >= 0, sim.goal_step, steps).astype(np.int64)
        t = np.arange(steps + 1)[None, :]
        past = t > lengths[:, None]
        states = np.where(past[..., None], np.nan, sim.states)
        est = np.where(past[..., None], np.nan, sim.estimates)
        controls = np.where(t[:, :-1] >= lengths[:, None], np.nan, sim.controls)
        info = {"system": self.name, "variables": list(self.variables), "measured": [dict(q) for q in self.measured],
                "domains": {v: [float(d[0]), float(d[1])] for v, d in zip(self.variables, self.domains)},
                "controller": {"sha256": self.controller.sha256, "path": self.controller.source}, **(meta or {})}
        return TrajectorySet(states, est if est.shape[2] > 1 else est[..., 0], controls, lengths, info)


@dataclass(frozen=True)
class Simulation:
    system: System
    states: np.ndarray  # (N, T+1, n); NaN after a run stopped (no bound at its state)
    estimates: np.ndarray  # (N, T+1, m): the perceived values at every visited state
    controls: np.ndarray  # (N, T): the post-processed, saturated control; (N, T, k) for k outputs
    noise: np.ndarray  # (N, T+1, m): the noise that was added
    goal_step: np.ndarray  # (N,): first step at the goal, -1 if never
    alive: np.ndarray  # (N,): False when the run met a state without a bound
    times: np.ndarray | None = None  # (T+1,): the sampling instants k * period
    # (N, T, J, n): the states inside period k (sample k to k + 1, the result's flowpipe k + 1) at
    # times k * period + subtimes[j]; NaN where a run did not flow (stopped, at the goal)
    substates: np.ndarray | None = None
    subtimes: np.ndarray | None = None  # (J,): offsets in [0, period], 0 and the period included

    def violations(self, margin: float = 0.0) -> np.ndarray:
        """(N,) True where a run breaks the system's property at a recorded state by more than
        `margin` (a counterexample: a real run of the float64 loop); NaN states are not judged.
        stay/avoid look at the samples in the window and, unless `over` is "samples", at the
        recorded substates in it; reach at a time at the state recorded at that time (an error
        when none was); the goal (or a reach-the-goal property) by the goal step; a safe box at the samples."""
        sys_ = self.system
        pr = sys_.property
        if pr is None:
            if sys_.safe:
                pr = {"kind": "stay", "box": sys_.safe}  # as the engine: flowpipes too where the plant flows
            elif sys_.goal:
                pr = {"kind": "reach", "mode": "goal"}
            else:
                raise InputError(f"{sys_.name or 'the system'} has no property to violate")
        if pr.get("mode") == "goal":
            return (self.goal_step < 0) & self.alive
        T = self.states.shape[1] - 1
        times = self.times if self.times is not None else np.arange(T + 1) * sys_.period
        pts, at = [self.states], [np.broadcast_to(times, self.states.shape[:2])]
        if self.substates is not None and pr.get("over") != "samples":
            pts.append(self.substates.reshape(self.states.shape[0], -1, self.states.shape[2]))
            at.append(np.broadcast_to((times[:-1, None] + self.subtimes[None, :]).reshape(-1), pts[-1].shape[:2]))
        x, t = np.concatenate(pts, axis=1), np.concatenate(at, axis=1)  # (N, S, n), (N, S)
        if pr["kind"] == "reach":
            here = np.isclose(t, pr["at"], rtol=0, atol=1e-9 * max(1.0, pr["at"]))
            if not here.any():
                raise InputError(f"no state was recorded at t = {pr['at']!r}: simulate with substeps=True (or to a later step)")
            judged = here
        else:
            judged = (t >= pr.get("from", 0.0) - 1e-9) & (t <= pr.get("to", math.inf) + 1e-9)
        # signed distance outside the set (box and half-space together): > 0 is outside
        out = np.full(x.shape[:2], -np.inf)
        for v, (lo, hi) in (pr.get("box") or {}).items():
            xi = x[..., sys_.index(v)]
            out = np.maximum(out, np.maximum(lo - xi, xi - hi))
        if "halfspace" in pr:
            h = pr["halfspace"]
            lhs = sum(c * x[..., sys_.index(v)] for v, c in h["coeffs"].items())
            out = np.maximum(out, lhs - h["rhs"])
        finite = np.isfinite(x).all(axis=2)
        bad = (out > margin) if pr["kind"] in ("stay", "reach") else (out < -margin)
        return (bad & judged & finite).any(axis=1)


def noise_patterns(n: int, steps: int, m: int, rng: np.random.Generator) -> np.ndarray:
    """(n, steps, m) noise scales in [-1, 1] for sampling a closed loop under a bound: a quarter
    each of extremes (random signs), uniform, the same sign every step, and one sign switch at a
    random step (the adversarial patterns of DESIGN.md, section 5)."""
    q = n // 4
    sign = rng.choice([-1.0, 1.0], size=(q, 1, m))
    switch_at = rng.integers(0, steps, size=(q, 1, 1))
    first = rng.choice([-1.0, 1.0], size=(q, 1, m))
    return np.concatenate([
        rng.choice([-1.0, 1.0], size=(q, steps, m)),
        rng.uniform(-1.0, 1.0, size=(n - 3 * q, steps, m)),
        np.broadcast_to(sign, (q, steps, m)),
        np.where(np.arange(steps)[None, :, None] < switch_at, first, -first),
    ])
