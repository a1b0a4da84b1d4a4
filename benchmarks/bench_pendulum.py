"""Pendulum world benchmarks: renderer fidelity and speed against gymnasium, the shipped CNN's angle
error per (theta, theta_dot) region clean and under motion blur, the controller's property, collect time.

Usage: python benchmarks/bench_pendulum.py [--frames 100] [--per-box 200] [--collect 2000] [--steps 100]
Prints markdown tables and a JSON line of every figure. One torch thread.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--per-box", type=int, default=200)
    ap.add_argument("--collect", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=100)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from sdcp.world import shipped
    from sdcp.world.controller import load_controller
    from sdcp.pendulum.collect import EXPOSURE, collect
    from sdcp.pendulum.perception import load_perception
    from sdcp.pendulum.render import render
    from sdcp.pendulum.train_controller import check_property
    from sdcp.pendulum.train_perception import region_errors
    from sdcp.render_primitives import to_gray

    out: dict = {}
    try:
        import gymnasium as gym

        env = gym.make("Pendulum-v1", render_mode="rgb_array").unwrapped
        env.reset(seed=0)
        ths = np.random.default_rng(0).uniform(-np.pi, np.pi, args.frames)
        t0 = time.perf_counter()
        theirs = []
        for th in ths:
            env.state, env.last_u = np.array([th, 0.0]), None
            theirs.append(to_gray(env.render()))
        out["gym_ms_per_frame_500"] = (time.perf_counter() - t0) / args.frames * 1e3
        t0 = time.perf_counter()
        ours = render(ths)
        out["ours_ms_per_frame_500"] = (time.perf_counter() - t0) / args.frames * 1e3
        d = np.abs(ours.astype(int) - np.stack(theirs).astype(int))
        out["fidelity_500"] = {"frames": args.frames, "gt8": float((d > 8).mean()), "gt0": float((d > 0).mean())}
    except ImportError:
        out["fidelity_500"] = "gymnasium absent"
    th = np.random.default_rng(1).uniform(-0.6, 0.6, 20000)
    t0 = time.perf_counter()
    render(th, 64)
    out["render_us_per_frame_64"] = (time.perf_counter() - t0) / th.size * 1e6

    ctrl, cnn = load_controller(shipped.controller_path("pendulum")), load_perception()
    for name, e in (("clean", 0.0), ("blur", EXPOSURE)):
        rows = region_errors(cnn, e, per_box=args.per_box)
        out[f"regions_{name}"] = rows
        print(f"\n{name} (exposure {e} s), mean / max |theta_hat - theta| in rad, {args.per_box} uniform states a box")
        tds = sorted({tuple(r["theta_dot"]) for r in rows})
        print("| theta \\ theta_dot | " + " | ".join(f"[{a:g}, {b:g}]" for a, b in tds) + " |")
        print("|---" * (len(tds) + 1) + "|")
        for t in sorted({tuple(r["theta"]) for r in rows}):
            cells = [r for r in rows if tuple(r["theta"]) == t]
            print(f"| [{t[0]:g}, {t[1]:g}] | " + " | ".join(f"{r['mean']:.4f} / {r['max']:.4f}" for r in cells) + " |")
    for name, e in (("clean", 0.0), ("blur", EXPOSURE), ("blur x2", 2 * EXPOSURE)):
        t0 = time.perf_counter()
        chk = check_property(ctrl, cnn, e)
        out[f"property_{name}"] = {**vars(chk), "holds": chk.holds(), "seconds": time.perf_counter() - t0}
    if args.collect:
        t = collect(args.collect, steps=args.steps, seed=0, controller=ctrl, perception=cnn, progress=False)
        err = t.errors[t.valid]
        out["collect"] = {"n": args.collect, "steps": args.steps, "seconds": t.meta["seconds"], "max_abs_theta": float(np.abs(t.states[:, :, 0]).max()),
                          "max_abs_theta_dot": float(np.abs(t.states[:, :, 1]).max()), "error_mean": float(err.mean()), "error_max": float(err.max())}
    print(json.dumps({k: v for k, v in out.items() if not k.startswith("regions")}, indent=1))


if __name__ == "__main__":
    main()
