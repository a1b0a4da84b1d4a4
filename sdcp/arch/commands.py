"""`sdcp arch`: the ARCH-COMP AINNCS suite, each instance as the field runs it - falsification by
simulation first (a violating run is the verdict "violated", its witness saved), then the reach
analysis with bisection of the initial set - and table.md / summary.json beside the published
times of the other tools. Everything is checked (suite, systems, networks, output folder) before
anything is written."""

from __future__ import annotations

import argparse
import datetime
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from ..cli import non_negative_int, positive_float, positive_int

    p = sub.add_parser(
        "arch",
        help="run the ARCH-COMP AINNCS benchmarks (falsification, then reachability): table.md, summary.json, figures",
        description="Each instance of the suite (examples/arch/suite.json: a SYSTEM.json, its initial set and horizon) is "
        "first falsified by simulation (corners, random points and disturbance extremes of the initial set; a run that "
        "breaks the property is the verdict 'violated' and is saved as a witness), then analysed by the reachability "
        "engine, bisecting the parts of the initial set whose verdict is unknown until all are proved or the budget is "
        "spent ('verified' or 'unknown'). Writes OUT/table.md, OUT/summary.json (verdicts, cold and warm times, the "
        "settings used, the published ARCH-COMP times of the other tools with their source), a figure per instance "
        "(OUT/figures) and witnesses (OUT/witnesses). The networks are not part of sdcp: --networks names the folder "
        "holding the files the SYSTEM.json files name (e.g. ClosedLoopReachability.jl's models/*/). "
        "Exit status: 0 done; 2 bad input (nothing written); 1 a soundness check found a run outside its flowpipe.",
    )
    p.add_argument("--networks", required=True, help="folder with the controller networks the SYSTEM.json files name (.polar, ...)")
    p.add_argument("--out", required=True, help="output folder (created; table.md, summary.json, figures/, witnesses/)")
    p.add_argument("--benchmark", action="extend", nargs="+", default=[], metavar="NAME",
                   help="run only this benchmark (e.g. TORA) or instance (TORA/sigmoid); several names or repeated (default: all)")
    p.add_argument("--suite", help="suite manifest (default: the checkout's examples/arch/suite.json)")
    p.add_argument("--samples", type=positive_int, default=1000, help="runs simulated for falsification per instance (default 1000)")
    p.add_argument("--check-samples", type=non_negative_int, default=0, metavar="N",
                   help="also check N simulated runs (another seed) against the flowpipe boxes at every integration sub-step (default 0: no check)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled initial states (default 0)")
    p.add_argument("--threads", type=non_negative_int, default=0, help="engine threads (0 = all cores)")
    p.add_argument("--budget", type=positive_float, default=120.0, help="seconds of reach analysis per instance before it is unknown (default 120)")
    p.add_argument("--max-depth", type=non_negative_int, default=8, help="deepest bisection of the initial set (default 8)")
    p.add_argument("--no-warm", action="store_true", help="skip the second (warm) run of each analysis")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--perception", action="store_true",
                   help="also run the suite's perception settings (its 'perception' list: a perceived state under synthetic "
                        "state-dependent sensor noise; the time baseline, 1-D and 2-D partition bounds, each calibrated and verified): "
                        "the section 'Perception on an ARCH plant' of table.md and summary.json")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..io import check_outside
    from .suite import default_suite, load_suite, select

    suite = Path(args.suite) if args.suite else default_suite()
    if not suite.is_file():
        raise InputError(f"suite file {suite}: not found (give --suite FILE; the default is the checkout's examples/arch/suite.json)")
    networks = Path(args.networks)
    if not networks.is_dir():
        raise InputError(f"--networks {networks}: not a folder")
    instances = select(load_suite(suite), args.benchmark)
    settings = _perception_settings(suite, load_suite(suite), instances) if args.perception else []
    check_outside(args.out, [("--suite", suite), ("--networks", networks), *(("system file", i.system_path) for i in instances)])
    systems = [i.load(networks) for i in instances]  # every file and network read before any work
    if settings:
        from .perception import perceived_system

        keyed = {i.key: i for i in instances}
        for s in settings:
            perceived_system(keyed[s.instance], networks, s)
    for inst, system in zip(instances, systems):
        system.initial_box(inst.initial)
        system.steps_for(inst.horizon)
        for name in inst.plot:
            if name != "time":
                system.index(name)
    out = Path(args.out)
    rows: list[dict[str, Any]] = []
    unsound = []
    bar = tqdm(list(zip(instances, systems)), desc="arch", unit="instance", disable=None)
    for inst, system in bar:
        bar.set_postfix_str(inst.key)
        row = run_instance(inst, system, args, out)
        rows.append(row)
        if row.get("check") and row["check"]["escapes"]:
            unsound.append(f"{inst.key}: {row['check']['escapes']} states outside their flowpipe ({row['check']['where']})")
    sections = []
    if settings:
        from .perception import run_setting

        sections = [run_setting(s, keyed[s.instance], networks, args) for s in settings]
        for sec in sections:
            for r in sec["rows"]:
                if r.get("check") and r["check"]["escapes"]:
                    unsound.append(f"perception {sec['instance']} {r['name']}: {r['check']['escapes']} states outside their flowpipe "
                                   f"({r['check']['where']})")
    write_outputs(out, rows, args, suite, networks, sections)
    for r in rows:
        print(f"{r['benchmark']}/{r['instance']}: {r['verdict']}" + (f" in {r['time_s']['cold']:.3g} s" if r.get("time_s") else "")
              + (f" ({r['reason']})" if r.get("reason") else ""))
    for sec in sections:
        print(f"perception {sec['instance']}: " + ", ".join(f"{r['name']} {r['verdict']}" for r in sec["rows"]))
    print(f"wrote {out / 'table.md'} and {out / 'summary.json'}")
    if unsound:
        import sys

        print("sdcp: error: soundness check failed: " + "; ".join(unsound), file=sys.stderr)
        return 1
    return 0


def run_instance(inst: Any, system: Any, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    from . import falsify, reach
    from .check import check
    from .published import best

    stem = f"{inst.benchmark}_{inst.instance}"
    runs = falsify.simulate(system, inst.initial, inst.horizon, args.samples, args.seed)
    flow = system.flow
    row: dict[str, Any] = {
        "benchmark": inst.benchmark, "instance": inst.instance, "system": inst.system_path.name,
        "falsification": {"runs": int(runs.x0.shape[0]), "seed": args.seed, "violating": int(runs.violated.sum()),
                          "time_s": runs.time_s, "margin": falsify.MARGIN},
        "published": best(inst.benchmark, inst.instance),
    }
    if runs.violated.any():
        (out / "witnesses").mkdir(parents=True, exist_ok=True)
        row["verdict"] = "violated"
        row["witness"] = falsify.save_witness(runs, out / "witnesses", stem)
        return row
    kwargs = dict(threads=args.threads, budget_s=args.budget, max_depth=args.max_depth)
    cold = reach.analyse(system, inst.initial, inst.horizon, inst.split, **kwargs)
    warm = None if args.no_warm else reach.analyse(system, inst.initial, inst.horizon, inst.split, **kwargs)
    row.update({
        "verdict": cold.verdict,
        "reason": cold.reason,
        "time_s": {"cold": cold.time_s, "warm": warm.time_s if warm else None, "cold_cpu": cold.cpu_s,
                   "warm_cpu": warm.cpu_s if warm else None,
                   "engine": sum(leaf["time_s"] for leaf in cold.leaves)},
        "settings": {"flow_step": flow.step, "flow_order": flow.order, "period": flow.period, "steps": system.steps_for(inst.horizon),
                     "model": cold.options.get("model"), "order": cold.options.get("order"),
                     "parts": len(cold.leaves), "first_split": inst.split, "max_depth": cold.max_depth,
                     "engine_calls": cold.problems, "budget_s": args.budget},
    })
    if warm is not None and warm.verdict != cold.verdict:  # the engine is deterministic: this would be a bug
        raise InputError(f"{inst.key}: the warm run's verdict {warm.verdict} differs from the cold run's {cold.verdict}")
    if args.check_samples:
        probe = falsify.simulate(system, inst.initial, inst.horizon, args.check_samples, args.seed + 1)
        c = check(cold.leaves, probe.x0, probe.sim.states, probe.sim.substates, system.variables)
        row["check"] = {"runs": c.runs, "states": c.states, "escapes": c.escapes, "worst_excess": c.worst, "where": c.where,
                        "seed": args.seed + 1, "tolerance": "1e-9 (1 + |x|)"}
    if not args.no_figures:
        from .figure import draw

        (out / "figures").mkdir(parents=True, exist_ok=True)
        draw(out / "figures" / f"{stem}.png", f"{inst.key}: {cold.verdict}", system, cold.leaves, runs.sim, inst.plot)
        row["figure"] = f"figures/{stem}.png"
    return row


def _settings(s: dict[str, Any]) -> str:
    split = f", first split {s['first_split']}" if s["first_split"] else ""
    return (f"h {s['flow_step']}, flow order {s['flow_order']}, {s['model']} order {s['order']}, "
            f"{s['parts']} part{'s' if s['parts'] != 1 else ''} (depth {s['max_depth']}{split})")


def table(rows: list[dict[str, Any]], source: str) -> str:
    lines = ["# ARCH-COMP AINNCS benchmarks (sdcp arch)", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
             f"{datetime.date.today().isoformat()}. Times are wall-clock seconds of the reach analysis "
             "(problem building, engine and verdict; cold = the first run in the process, warm = the second).", "",
             "| benchmark | instance | verdict | cold (s) | warm (s) | settings | published best | falsification |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = r.get("time_s") or {}
        pub = r["published"]
        f = r["falsification"]
        lines.append(" | ".join([
            f"| {r['benchmark']}", r["instance"], r["verdict"],
            f"{t['cold']:.3g}" if t else "-", f"{t['warm']:.3g}" if t.get("warm") is not None else "-",
            _settings(r["settings"]) if "settings" in r else "-",
            f"{pub['tool']} {pub['time_s']:g} s" if pub else "-",
            f"{f['runs']} runs, {f['violating']} violating, {f['time_s']:.2g} s |"]))
    lines += ["", f"Published times: {source}.", ""]
    notes = [f"- {r['benchmark']}/{r['instance']}: {r['reason']}" for r in rows if r.get("reason")]
    notes += [f"- {r['benchmark']}/{r['instance']}: witness {r['witness']['json']} (run from {r['witness']['initial_state']})"
              for r in rows if r.get("witness")]
    if notes:
        lines += ["Not verified:", *notes, ""]
    checks = [r for r in rows if r.get("check")]
    if checks:
        lines += ["Soundness check (simulated runs inside the flowpipe boxes at every integration sub-step):", ""]
        lines += [f"- {r['benchmark']}/{r['instance']}: {r['check']['runs']} runs, {r['check']['states']} states, "
                  f"{r['check']['escapes']} escapes" + (f" (first: {r['check']['where']})" if r["check"]["escapes"] else "")
                  for r in checks]
        lines.append("")
    return "\n".join(lines)


def _perception_settings(suite: Path, every: list[Any], chosen: list[Any]) -> list[Any]:
    """The suite's perception settings of the chosen instances (every named instance must exist)."""
    from .perception import load_settings

    settings = load_settings(suite)
    known = {i.key for i in every}
    for s in settings:
        if s.instance not in known:
            raise InputError(f"suite file {suite}: perception names instance {s.instance!r}, which the suite does not list")
    if not settings:
        raise InputError(f"--perception: suite file {suite} has no 'perception' settings")
    keys = {i.key for i in chosen}
    picked = [s for s in settings if s.instance in keys]
    if not picked:
        raise InputError(f"--perception: no perception setting for the chosen instances (the suite has them for "
                         f"{', '.join(sorted({s.instance for s in settings}))})")
    return picked


def write_outputs(out: Path, rows: list[dict[str, Any]], args: argparse.Namespace, suite: Path, networks: Path,
                  perception: list[dict[str, Any]] | None = None) -> None:
    from .. import __version__
    from ..io import write_json, write_text
    from .published import published

    pub = published()
    out.mkdir(parents=True, exist_ok=True)
    text = table(rows, pub["source"])
    if perception:
        from .perception import markdown

        text += "\n" + markdown(perception)
    write_text(out / "table.md", text)
    write_json(out / "summary.json", {
        "format": "sdcp-arch-summary/1", "sdcp_version": __version__, "date": datetime.date.today().isoformat(),
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "suite": str(suite), "networks": str(networks), "seed": args.seed, "samples": args.samples,
        "instances": rows, "published": pub, **({"perception": perception} if perception else {})})
