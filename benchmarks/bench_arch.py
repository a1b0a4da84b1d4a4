"""The ARCH-COMP AINNCS suite on this machine (issue 30): sdcp's verdict and times per instance
beside the published ARCH-COMP 2026 best (sdcp/arch/published.json, other machines), and POLAR's
ARCH-COMP22 programs side by side where a POLAR build is given.

sdcp: the same code path as `sdcp arch` (sdcp.arch.reach.analyse on each examples/arch instance):
cold = the first analysis in this process, warm = the best of --repeat later ones; wall and CPU
(process time, all engine threads) seconds; --threads engine threads. Falsification and the
soundness check are not timed here (the verdict needs neither).

POLAR (--polar DIR, the ARCH-COMP22 folder of ChaoHuang2018/POLAR_Tool built as in
../shared/DESIGN.md section 8): each built program in its folder is run once as its Makefile leaves
it (its own initial set, settings and network: the ARCH-COMP22 variants, not always the 2026
instance), wall and CPU of the child process; a program that is absent is reported as such.

    python benchmarks/bench_arch.py --networks DIR [--repeat 3] [--threads 1] [--polar /tmp/polar/ARCH-COMP22]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from sdcp.arch import reach  # noqa: E402
from sdcp.arch.published import best, published  # noqa: E402
from sdcp.arch.suite import default_suite, load_suite  # noqa: E402
from sdcp.errors import InputError  # noqa: E402

# POLAR ARCH-COMP22 programs: folder, binary, arguments, the instance it corresponds to
POLAR = [("TORA-Hetero", "TORA_Hetero", [], "TORA/relutanh (ARCH-COMP22 nn_6_relu_tanh)"),
         ("ACC", "nn_acc", [], "ACC (ARCH-COMP22 controller_5_20)"),
         ("Single_Pendulum", "single_pendulum", [], "InvertedPendulum/single (ARCH-COMP22)"),
         ("Attitude_Control", "nn_attitude_control_sigmoid", [], "AttitudeControl/attitude (ARCH-COMP22)")]


def sdcp_rows(networks: Path, repeat: int, threads: int) -> list[str]:
    rows = []
    for inst in load_suite(default_suite()):
        try:
            system = inst.load(networks)
        except InputError as e:  # e.g. an engine build without multi-output networks
            rows.append(f"| {inst.key} | not run: {e} | - | - | - | - | - |")
            print(rows[-1], flush=True)
            continue
        runs = [reach.analyse(system, inst.initial, inst.horizon, inst.split, threads=threads) for _ in range(1 + repeat)]
        cold, warm = runs[0], min(runs[1:], key=lambda a: a.time_s)
        pub = best(inst.benchmark, inst.instance)
        ratio = f"{pub['time_s'] / warm.time_s:.2g}x" if pub else "-"
        rows.append(f"| {inst.key} | {cold.verdict} | {cold.time_s:.3f} / {cold.cpu_s:.3f} | {warm.time_s:.3f} / {warm.cpu_s:.3f} | "
                    f"{len(cold.leaves)} | {pub['tool'] + ' ' + format(pub['time_s'], 'g') if pub else '-'} | {ratio} |")
        print(rows[-1], flush=True)
        if cold.reason:
            print(f"  not verified: {cold.reason}", flush=True)
    return rows


def polar_rows(folder: Path) -> list[str]:
    rows = []
    for sub, binary, argv, what in POLAR:
        exe = folder / sub / binary
        if not (exe.is_file() and os.access(exe, os.X_OK)):
            rows.append(f"| {what} | not built ({exe}) | - | - |")
            print(rows[-1], flush=True)
            continue
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        p = subprocess.run([str(exe), *argv], cwd=exe.parent, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        text = re.sub(r"\x1b\[[0-9;]*m", "", p.stdout + p.stderr).replace("\r", "\n")
        said = [line.strip() for line in text.splitlines()  # its verdict and own timer, not the progress bar
                if re.search(r"target|safe|unsafe|unknown|verified|time cost", line, re.I) and "%" not in line]
        tail = "; ".join(said[-3:]) or " ".join(text.split()[-12:])
        rows.append(f"| {what} | rc {p.returncode}: {tail[:160]} | {wall:.2f} | {cpu:.2f} |")
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--networks", required=True, type=Path, help="folder with the ARCH-COMP networks the SYSTEM.json files name")
    ap.add_argument("--repeat", type=int, default=3, help="warm runs after the cold one (the best is reported)")
    ap.add_argument("--threads", type=int, default=1, help="engine threads (default 1)")
    ap.add_argument("--polar", type=Path, help="POLAR_Tool's built ARCH-COMP22 folder (optional)")
    args = ap.parse_args()
    print(machine())
    print("| instance | verdict | cold wall / CPU s | warm wall / CPU s | parts | published best (other machine) | published / warm |")
    print("|---|---|---|---|---|---|---|")
    sdcp_rows(args.networks, args.repeat, args.threads)
    print(f"Published: {published()['source']}")
    if args.polar:
        print("| POLAR ARCH-COMP22 program | result (last words of its output) | wall s | CPU s |")
        print("|---|---|---|---|")
        polar_rows(args.polar)


if __name__ == "__main__":
    main()
