"""`sdcp reproduce --system pendulum`: the study on the image-based inverted pendulum, the pendulum's
configuration of the one study pipeline (sdcp.experiments.study).

Stages (each result a file in the output folder, written atomically; a rerun skips what exists):
  1. trajectories.npz       calibration data: N closed-loop runs (motion blur) from the data box
     test_trajectories.npz  runs from the verification box, for the tubes' coverage
  2. bounds/NAME.json       the time-series baseline, the union bound, 1-D partitions on theta and
                            2-D boxes over (theta, theta_dot) (DP + ETDL, M each), with test coverage
  3. reach/NAME.json        theta reach sets from the verification box (tight model, order 1, secant neuron slope)
                            and the verdict on the System's safe box
  4. merge/NAME-POLICY.json the merge policies for the best 2-D bound
  5. lower/NAME.json        adversarial lower bounds (sdcp.verify.adversarial: samples, patterns from a
                            grid of starts and gradient ascent) and verisig/NAME.json, the Verisig-faithful model
  6. table.md, table.csv, summary.json, figures (PNG)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np

from .. import __version__
from ..data import TrajectorySet
from .study import (Data, Method, Results, Study, StudyConfig, _fmt, assumption_text, bound_object, gap_text, header, hull_array,
                    lost_as_inf, selected, status_note, stored_hull, tube_coverage)

__all__ = ["Config", "Method", "PendulumStudy", "run_study", "hull_array", "lost_as_inf", "table_markdown"]

VARIABLES = ("theta", "theta_dot")
DRAWS_WHAT = ("per method the max theta set size (tight model from the verification box; a lost set is no size) and the "
              "bound's test coverage")


@dataclass(frozen=True)
class Config(StudyConfig):
    n_trajectories: int = 2000
    test_trajectories: int = 200  # from the verification box
    # Exposure [s], one control period: the error grows with |theta_dot| (BENCHMARKS.md, pendulum);
    # at 0.15 s the bounds beyond |theta_dot| 0.1 (~0.05 rad) are more than the engine holds on this loop.
    blur: float = 0.05
    data_initial: tuple[tuple[float, float], tuple[float, float]] = ((-0.2, 0.2), (-0.3, 0.3))
    steps: int = 100
    seed: int = 0
    alpha: float = 0.05
    domains: tuple[tuple[float, float], tuple[float, float]] = ((-0.5, 0.5), (-1.0, 1.0))  # the partitions' (theta, theta_dot)
    theta_regions: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8)
    box_regions: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8)
    verify_initial: tuple[tuple[float, float], tuple[float, float]] = ((-0.05, 0.05), (-0.05, 0.05))
    subsets: tuple[int, int] = (2, 2)  # theta x theta_dot parts of the verification box
    order: int = 1  # Taylor order of the tight model
    # Order-1 neuron slope (docs/problem-format.md): the perception error swings this high-gain
    # controller's neurons over wide ranges, where the secant's smaller rest keeps the set bounded.
    neuron_slope: str = "secant"
    merge: str = "max"
    merge_policies: tuple[str, ...] = ("max", "none", "opp")
    # none/opp split at every box edge the set straddles; past this many branches a step joins them
    # (the engine's branch cap: sound, counted in the result) so the comparison stays affordable.
    merge_max_branches: int = 64
    lower_samples: int = 4000
    quick: bool = False

    QUICK: ClassVar[dict[str, Any]] = dict(n_trajectories=800, test_trajectories=50, steps=40, theta_regions=(2, 4),
                                           box_regions=(2, 4), subsets=(1, 1), lower_samples=1000)
    LEFT_OUT: ClassVar[tuple[str, ...]] = ("n_trajectories", "test_trajectories", "steps", "theta_regions", "box_regions", "subsets",
                                           "lower_samples")

    def box(self, box: tuple[tuple[float, float], ...]) -> dict[str, list[float]]:
        return {v: list(iv) for v, iv in zip(VARIABLES, box)}


LABELS = {"theta": "1-D regions on theta (DP + ETDL)", "boxes": "2-D boxes on (theta, theta_dot) (DP + ETDL)",
          "select": "Selected by reach (DP x EL, ETDL over theta, theta_dot, both)"}


def select_methods(c: Config) -> list[Method]:
    """The partitions selected by their reach set, one per M (beside the table's; not re-drawn)."""
    return [Method("select", regions=m, text=LABELS["select"]) for m in c.box_regions]


def selected_bound(system: Any, c: Config, trajs: TrajectorySet, m: int) -> dict[str, Any]:
    """Among DP x EL, ETDL over theta, theta_dot and both with M boxes, the one whose reach set from the
    verification box (eta of the region split) is smallest, calibrated on the bound split
    (sdcp.conformal.select), with its test coverage."""
    from ..conformal.select import Selection, Setting

    setting = Setting(system, {v: tuple(iv) for v, iv in c.box(c.verify_initial).items()}, dict(zip(VARIABLES, c.subsets)), c.steps,
                      variable="theta", merge=c.merge, options={"order": c.order, "neuron_slope": c.neuron_slope})

    def calibrate() -> Any:
        sel = Selection(trajs, setting, VARIABLES, regions=(m,), searches=["dp"], losses=("el", "etdl"), alpha=c.alpha,
                        seed=c.seed, domains=dict(zip(VARIABLES, c.domains)))
        return sel.calibrate(sel.select())
    return selected(calibrate)


def methods(c: Config) -> list[Method]:
    return ([Method("time"), Method("union")] + [Method("theta", regions=m, text=LABELS["theta"]) for m in c.theta_regions]
            + [Method("boxes", regions=m, text=LABELS["boxes"]) for m in c.box_regions])


def pendulum_system() -> Any:
    from ..world import shipped
    from ..system import System

    return System.load(shipped.system_path("pendulum"))


@dataclass
class PendulumStudy(Study):
    """The pendulum's stages."""

    title: ClassVar[str] = "Pendulum"
    draws_what: ClassVar[str] = DRAWS_WHAT
    csv_keys: ClassVar[list[str]] = ["name", "label", "kind", "M", "coverage", "coverage_ci_lo", "coverage_ci_hi", "max_set_size",
                                     "avg_time_s", "max_branches", "steps_reached", "status", "verdict", "tube_coverage",
                                     "tube_trajectories", "infinite_bound"]

    def prepare(self) -> None:
        self.system = pendulum_system()

    def config_json(self) -> dict[str, Any]:
        return {"system": "pendulum", **self.config.to_json()}

    # -- stage 1 ----------------------------------------------------------------------------------
    def trajectories(self, name: str, n: int, initial: tuple[tuple[float, float], ...], seed: int) -> TrajectorySet:
        from ..pendulum.collect import collect

        return self.collected(name, lambda: collect(n, steps=self.config.steps, initial=initial, seed=seed,
                                                    exposure=self.config.blur, progress=self.progress))

    def data(self) -> Data:
        from ..conformal import make_splits

        c = self.config
        self.log(f"[1/5] trajectories: {c.n_trajectories} from {c.box(c.data_initial)} and {c.test_trajectories} test runs from "
                 f"{c.box(c.verify_initial)} (blur {c.blur} s, {c.steps} steps)")
        trajs = self.trajectories("trajectories", c.n_trajectories, c.data_initial, c.seed)
        tests = self.trajectories("test_trajectories", c.test_trajectories, c.verify_initial, c.seed + 1)
        return Data(trajs, tests, trajs.subset(make_splits(trajs.n, c.seed).test))  # the calibrations' test split (same seed)

    # -- stage 2 ----------------------------------------------------------------------------------
    def bounds(self, trajs: TrajectorySet) -> dict[str, dict[str, Any]]:
        c = self.config
        self.log(f"[2/5] bounds: {len(methods(c))} configurations")
        line, plane = calibrations(c, trajs, c.seed)
        out = {m.name: self.cached(self.out / "bounds" / f"{m.name}.json", lambda m=m: bound_of(line, plane, m), "bounds_s")
               for m in methods(c)}
        for m in select_methods(c):
            out[m.name] = self.cached(self.out / "bounds" / f"{m.name}.json", lambda m=m: selected_bound(self.system, c, trajs, m.regions),
                                      "bounds_s")
        return out

    # -- stages 3-5 -------------------------------------------------------------------------------
    def reach_summary(self, bound: dict[str, Any], **options: Any) -> dict[str, Any]:
        return reach_summary(self.system, self.config, bound, threads=self.jobs, **options)

    def rows(self, data: Data, bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
        c, tests = self.config, data.tests
        self.log(f"[3/5] reach sets: {c.subsets[0]} x {c.subsets[1]} subsets x {c.steps} steps ({c.merge} merging, tight model, order {c.order}, {c.neuron_slope} neuron slope)")
        rows, self.tubes = [], {}
        for m in methods(c) + select_methods(c):
            b, r = bounds[m.name], self.reach(m.name, bounds[m.name])
            if r is not None:
                self.tubes[m.name] = r["hull"]
            rows.append({
                "name": m.name, "label": m.label, "kind": m.kind, "M": m.regions, "coverage": b["coverage"], "coverage_ci": b["coverage_ci"],
                "infinite_bound": bool(b.get("infinite")), "max_set_size": None if r is None else lost_as_inf(r["max_set_size"]),
                "steps_reached": None if r is None else r["steps_reached"],
                "avg_time_s": None if r is None else r["avg_time_s"], "max_branches": None if r is None else r["max_branches"],
                "status": "no bound" if r is None else r["status"], "verdict": "unknown" if r is None else r["verdict"],
                "tube_coverage": None if r is None else tube_coverage(r["hull"], tests)[0],
                "tube_trajectories": tests.n})
        return rows

    def best(self, rows: list[dict[str, Any]]) -> dict[str, dict[str, Any] | None]:
        reached = [r for r in rows if r["max_set_size"] is not None]
        # best: the smallest tube; where the engine lost every set, the one it followed furthest
        best = {k: min((r for r in reached if r["kind"] == k), key=lambda r: (r["max_set_size"], -r["steps_reached"]), default=None)
                for k in ("theta", "boxes")}
        self.log(f"[4/5] merge policies {list(self.config.merge_policies)} for the best 2-D bound ({best['boxes']['name'] if best['boxes'] else 'none'})")
        return best

    def merge_target(self, best: dict[str, dict[str, Any] | None]) -> str | None:
        return best["boxes"]["name"] if best["boxes"] is not None else None

    def merges(self, best: Any, bounds: dict[str, dict[str, Any]], **options: Any) -> list[dict[str, Any]]:
        return super().merges(best, bounds, max_branches=self.config.merge_max_branches)

    def merge_row(self, policy: str, name: str, r: dict[str, Any]) -> dict[str, Any]:
        return {"policy": policy, "bounds": name, "max_set_size": lost_as_inf(r["max_set_size"]),
                **{k: r.get(k) for k in ("steps_reached", "avg_time_s", "max_branches", "branch_cap_hits", "status", "verdict")}}

    def lower(self, name: str, bound: dict[str, Any]) -> dict[str, Any]:
        """The adversarial lower bound of one bound from the verification box (sdcp.verify.adversarial:
        patterns from a grid of starts, random samples, then gradient ascent; every figure a replayed run)."""
        from ..verify.adversarial import system_lower_bound

        c = self.config

        def compute() -> dict[str, Any]:
            lb = system_lower_bound(self.system, bound, c.box(c.verify_initial), c.steps, subsets=dict(zip(VARIABLES, c.subsets)),
                                    targets=("theta",), samples=c.lower_samples, seed=c.seed)
            return {"max_set_size": lb.max_set_size("theta"), "runs": lb.runs, "theta": np.stack([lb.lo[:, 0], lb.hi[:, 0]], axis=1).tolist()}
        return self.cached(self.out / "lower" / f"{name}.json", compute, "lower_s")

    def gap(self, rows: list[dict[str, Any]], best: Any, bounds: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
        self.log("[5/5] gap: adversarial lower bounds and the Verisig-faithful model for the baseline, the union bound, the best 1-D bound and every 2-D bound")
        reached = [r for r in rows if r["max_set_size"] is not None]
        gap_rows = []
        picks = [r for r in reached if r["kind"] in ("time", "union", "boxes", "select")] + ([best["theta"]] if best["theta"] else [])
        for r in picks:
            lb = self.lower(r["name"], bounds[r["name"]])
            lower = lb["max_set_size"]
            # greedy merging keeps the Verisig-faithful model affordable (as for Mountain Car)
            v = self.reach(r["name"], bounds[r["name"]], folder="verisig", model="verisig", merge="greedy")
            gap_rows.append({"name": r["name"], "label": r["label"], "M": r["M"], "tight": r["max_set_size"], "lower_bound": lower,
                             "gap_tight": r["max_set_size"] / lower if lower > 0 else None,
                             "tight_status": r["status"], "verisig": lost_as_inf(v["max_set_size"]), "verisig_status": v["status"],
                             "gap_verisig": lost_as_inf(v["max_set_size"]) / lower if lower > 0 else None,
                             "gap_tight_last": last_step_gap(self.reach(r["name"], bounds[r["name"]])["hull"], lb["theta"])})
        return gap_rows

    # -- figures and tables -----------------------------------------------------------------------
    def figures(self, res: Results) -> dict[str, str]:
        return _figures(self, res.data.trajs, res.data.tests, res.bounds, res.best, res.rows, self.tubes)

    def draw_unit(self) -> Callable[..., dict[str, Any]]:
        return pendulum_draw

    def draw_shared(self, data: Data, threads: int) -> Any:
        return (self.config, data.trajs, data.tests, threads)

    def summary(self, res: Results) -> dict[str, Any]:
        return {
            "system": "pendulum", "sdcp_version": __version__,
            "models": {k: res.data.trajs.meta.get(k) for k in ("controller", "perception")},
            "safe": {k: list(v) for k, v in self.system.safe.items()},
            "rows": res.rows, "best": {k: v["name"] if v else None for k, v in res.best.items()}, "merge": res.merge_rows,
            "gap": res.gap_rows, "figures": res.figures, "region_coverage": res.regions,
        }

    def markdown(self, res: Results) -> str:
        return table_markdown(res.rows, res.merge_rows, res.gap_rows, self.config, self.system.safe)


def calibrations(c: Config, trajs: TrajectorySet, seed: int) -> tuple[Any, Any]:
    """The 1-D (theta) and 2-D (theta, theta_dot) calibrations of one split seed. One seed, one set
    of splits for both; both record what their bounds are valid for (horizon, initial box,
    controller), checked when verified."""
    from ..conformal import Calibration
    from ..conformal.partition import PartitionCalibration

    line = Calibration(trajs, alpha=c.alpha, seed=seed, variable="theta", domain=c.domains[0])
    plane = PartitionCalibration(trajs, VARIABLES, regions=c.box_regions, alpha=c.alpha, seed=seed,
                                 domains=dict(zip(VARIABLES, c.domains)))
    return line, plane


def bound_of(line: Any, plane: Any, m: Method) -> dict[str, Any]:
    """One bound of the table (stage 2, and each re-drawn calibration) with its test coverage."""
    def make() -> tuple[Any, Any]:
        if m.kind == "boxes":
            return plane.state("dp", "etdl", m.regions), plane
        b = line.state("dp", "etdl", m.regions, allow_infinite=True) if m.kind == "theta" else line.run(m.kind, allow_infinite=True)
        b.variable = "theta"
        return b, line
    return bound_object(make)


def reach_summary(system: Any, c: Config, bound: dict[str, Any], *, model: str = "tight", merge: str | None = None,
                  max_branches: int | None = None, threads: int = 0) -> dict[str, Any]:
    """One bound's theta reach set from the verification box, with the verdict on the safe box."""
    from ..verify.reach import reach

    options: dict[str, Any] = {"record_branches": False}
    if model == "tight":
        options.update(order=c.order, neuron_slope=c.neuron_slope)
    if max_branches is not None:
        options["max_branches"] = max_branches
    problem = system.problem(bound, c.box(c.verify_initial), dict(zip(VARIABLES, c.subsets)), c.steps,
                             model=model, merge=merge or c.merge, options=options)
    r = reach(problem, threads=threads)
    return {"model": model, "merge": merge or c.merge, "status": r.status, "verdict": r.verdict,
            "max_set_size": r.max_set_size("theta"), "steps_reached": steps_reached(r.hull), "avg_time_s": r.avg_time_per_subset(),
            "time_s": r.time_s, "max_branches": r.max_branches, "branch_cap_hits": r.raw.get("branch_cap_hits", 0),
            "hull": stored_hull(r.hull)}


def pendulum_draw(shared: tuple[Config, TrajectorySet, TrajectorySet, int], seed: int) -> dict[str, Any]:
    """One re-drawn calibration (a unit of `--draws`): every bound of the table on the splits of
    `seed` and its reach set; per method the max theta set size, the test coverage, the verdict and
    the tube coverage of the test runs from the verification box."""
    c, trajs, tests, threads = shared
    system = pendulum_system()
    line, plane = calibrations(c, trajs, seed)
    out = {}
    for m in methods(c):
        b = bound_of(line, plane, m)
        r = None if b.get("infinite") else reach_summary(system, c, b, threads=threads)
        size = None if r is None or r["max_set_size"] is None or not np.isfinite(r["max_set_size"]) else float(r["max_set_size"])
        out[m.name] = {"max_set_size": size, "coverage": b["coverage"], "status": "no bound" if r is None else r["status"],
                       "verdict": "unknown" if r is None else r["verdict"],
                       "tube_coverage": None if r is None else tube_coverage(r["hull"], tests)[0]}
    return {"seed": int(seed), "methods": out}


def steps_reached(hull: np.ndarray) -> int:
    """The last step k such that the engine has a set at every step up to k."""
    lost = ~np.isfinite(hull).all(axis=(1, 2))
    return int(np.argmax(lost)) - 1 if lost.any() else len(hull) - 1


def last_step_gap(hull: list[Any], lower_theta: list[list[float]]) -> float | None:
    """The theta set's width at the last step over the sampled runs' spread there (inf: set lost)."""
    if not hull or hull[-1] is None:
        return float("inf")
    lo, hi = lower_theta[-1]
    spread = hi - lo
    return (hull[-1][0][1] - hull[-1][0][0]) / spread if spread > 0 else None


# -- the whole run --------------------------------------------------------------------------------


def run_study(config: Config, out: str | Path, jobs: int = 0, progress: bool = True,
              log: Callable[[str], None] = print, executor: Any = None, draws: int = 0) -> dict[str, Any]:
    """Run (or resume) every stage; returns summary.json's content. draws > 0: then the table's bounds
    and reach sets over that many re-drawn calibrations, one unit of work each on `executor`
    (None: this machine, `jobs` processes)."""
    t_start = time.perf_counter()
    return PendulumStudy(config, Path(out), jobs, progress, executor, log=log).run(draws, t_start)


# -- the table ------------------------------------------------------------------------------------


def table_markdown(rows: list[dict[str, Any]], merge_rows: list[dict[str, Any]], gap_rows: list[dict[str, Any]],
                   c: Config, safe: dict[str, Any]) -> str:
    init = ", ".join(f"{v} in [{lo}, {hi}]" for v, (lo, hi) in c.box(c.verify_initial).items())
    lines = [assumption_text(c.alpha), "", f"Pendulum: reach sets of theta over {c.steps} steps from {init} ({c.subsets[0]} x {c.subsets[1]} subsets, tight "
             f"model order {c.order}, {c.merge} merging); verdict on the safe box {dict((k, list(v)) for k, v in safe.items())}; "
             f"bound coverage on the test split (95 % Clopper-Pearson); tube coverage: the fraction of {c.test_trajectories} "
             "test trajectories from the verification box inside the tube at every step (a step where the engine lost the set counts as "
             "outside); steps reached: the last step with a set.", "",
             *header("bounds", "M", "coverage", "coverage 95% CI", "max theta set size", "steps reached", "avg ms / subset", "max branches",
                     "status", "verdict", "tube coverage")]
    for r in rows:
        ms = None if r["avg_time_s"] is None else 1e3 * r["avg_time_s"]
        lines.append(f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['coverage'])} | [{_fmt(r['coverage_ci'][0])}, {_fmt(r['coverage_ci'][1])}] | "
                     f"{_fmt(r['max_set_size'])} | {_fmt(r['steps_reached'], 'd')} | {_fmt(ms, '.1f')} | {_fmt(r['max_branches'], 'd')} | {r['status']} | "
                     f"**{r['verdict']}** | {_fmt(r['tube_coverage'])} |")
    if merge_rows:
        lines += ["", f"Merge policies for {merge_rows[0]['bounds']} (a step with more than {c.merge_max_branches} branches joins them: "
                  "branch cap hits):", "",
                  *header("policy", "max theta set size", "steps reached", "avg ms / subset", "max branches", "branch cap hits", "status", "verdict")]
        lines += [f"| {r['policy']} | {_fmt(r['max_set_size'])} | {r['steps_reached']} | {_fmt(1e3 * r['avg_time_s'], '.1f')} | {r['max_branches']} | "
                  f"{_fmt(r['branch_cap_hits'], 'd')} | {r['status']} | {r['verdict']} |"
                  for r in merge_rows]
    if gap_rows:
        lines += ["", gap_text("max theta set size", "real closed-loop runs under the bound", "size"), "",
                  *header("bounds", "M", f"tight (order {c.order}, {c.neuron_slope})", "verisig model (greedy merge)", "lower bound", "gap (tight)",
                          "gap (verisig)", "gap at the last step (tight)")]
        lines += [f"| {r['label']} | {r['M'] or '-'} | {_fmt(r['tight'])}{status_note(r['tight_status'])} | {_fmt(r['verisig'])}"
                  f"{status_note(r['verisig_status'])} | {_fmt(r['lower_bound'])} | "
                  f"{_fmt(r['gap_tight'], '.3f')} | {_fmt(r['gap_verisig'], '.3f')} | {_fmt(r['gap_tight_last'], '.3f')} |" for r in gap_rows]
    return "\n".join(lines) + "\n"


def tube_label(row: dict[str, Any]) -> str:
    """A table row as a figure's legend names it."""
    short = {"time": "time-based baseline", "union": "union bound", "theta": "1-D regions on theta",
             "boxes": "2-D boxes on (theta, theta_dot)"}[row["kind"]]
    return f"{short}, M={row['M']}" if row["M"] else short


def _figures(study: Study, trajs: TrajectorySet, tests: TrajectorySet, bounds: dict[str, dict[str, Any]],
             best: dict[str, dict[str, Any] | None], rows: list[dict[str, Any]], hulls: dict[str, list[Any]]) -> dict[str, str]:
    from ..conformal import Bounds
    from ..pendulum.figures import plot_error_plane
    from .figures import plot_partition, plot_tubes, tube_array

    out, c = study.out, study.config
    figs = {"error_plane": "error_plane.png"}
    plot_error_plane(trajs, out / figs["error_plane"], title=f"mean perception error over (theta, theta_dot), blur {c.blur} s")
    if best["boxes"] is not None:
        b = best["boxes"]
        figs["partition"] = "partition.png"
        plot_partition(Bounds.from_json(bounds[b["name"]]), trajs, out / figs["partition"], seed=c.seed, max_trajectories=100,
                       units={"theta": "rad", "theta_dot": "rad/s", "eta": "rad"}, what="calibration trajectories (theta, theta_dot)",
                       title=f"best 2-D partition (DP + ETDL, M = {b['M']}; max theta set size {b['max_set_size']:.4f}): eta per box")
    picks = (best["boxes"], best["theta"], next(r for r in rows if r["kind"] == "time"))
    tubes = {tube_label(r): tube_array(hulls[r["name"]]) for r in picks if r is not None and r["name"] in hulls}
    if tubes:
        figs["reach_tubes"] = "reach_tubes.png"
        lo, hi = study.system.safe["theta"]
        plot_tubes(tubes, tests, out / figs["reach_tubes"], seed=c.seed, ylabel="theta [rad]", ylim=c.domains[0],
                   lines={f"safe: {lo:g} <= theta <= {hi:g}": (lo, hi)},
                   title=f"theta reach tubes from the verification box, {tests.n} test trajectories underneath")
    return figs
