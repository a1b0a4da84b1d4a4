"""Mountain Car world benchmarks: renderer fidelity and speed against gymnasium, CNN speed, collection.

Usage: python benchmarks/bench_world.py [--frames 200] [--threads 1] [--collect N] [--json OUT]
Prints one JSON object (and writes it to --json). Fidelity: fraction of pixels differing by > 8 gray
levels from gymnasium's own frames (PIL 'L' of its RGB), and the authors' canonical CNN's mean |error|
on both (when ../shared/reference is present).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
REFERENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "perception" / "canonical_state_estimator.npz"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--collect", type=int, default=0, help="also time sdcp collect with this many trajectories (90 steps)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from sdcp.mountain_car.perception import Architecture, PerceptionCNN, blur_input, load_perception, to_input
    from sdcp.mountain_car.perception import DEFAULT_RESOLUTION
    from sdcp.mountain_car.render import render, to_gray

    out = {"machine": platform.node(), "cores": os.cpu_count(), "load": os.getloadavg()[0], "torch_threads": args.threads, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    rng = np.random.default_rng(0)
    ps = rng.uniform(-1.1, 0.5, args.frames)
    try:
        import gymnasium as gym

        env = gym.make("MountainCarContinuous-v0", render_mode="rgb_array").unwrapped
        env.reset(seed=0)
        t = time.perf_counter()
        theirs = []
        for p in ps:
            env.state = np.array([p, 0.0])
            theirs.append(env.render())
        out["gym_ms_per_frame"] = (time.perf_counter() - t) / len(ps) * 1e3
        theirs = np.stack([to_gray(f) for f in theirs])
    except ImportError:
        theirs = None
    render(ps[:2])  # build the scene once (track, flag lookup table)
    t = time.perf_counter()
    ours = render(ps)
    out["ours_ms_per_frame_400x600"] = (time.perf_counter() - t) / len(ps) * 1e3
    if theirs is not None:
        d = np.abs(ours.astype(int) - theirs.astype(int))
        out["fraction_pixels_diff_gt8"] = float((d > 8).mean())
        out["fraction_pixels_diff_gt0"] = float((d > 0).mean())
        out["render_speedup_vs_gym"] = out["gym_ms_per_frame"] / out["ours_ms_per_frame_400x600"]
    if REFERENCE.exists():
        cnn = load_perception(REFERENCE)
        grid = np.linspace(-1.1, 0.5, 17)
        out["canonical_cnn_mean_abs_error_ours"] = float(np.abs(cnn.predict(to_input(render(grid))) - grid).mean())
        if theirs is not None:
            g = []
            for p in grid:
                env.state = np.array([p, 0.0])
                g.append(to_gray(env.render()))
            out["canonical_cnn_mean_abs_error_gym"] = float(np.abs(cnn.predict(to_input(np.stack(g))) - grid).mean())
    h, w = DEFAULT_RESOLUTION
    big = rng.uniform(-1.1, 0.5, 4000)
    render(big[:2], h, w)
    t = time.perf_counter()
    render(big, h, w)
    out[f"ours_us_per_frame_{h}x{w}"] = (time.perf_counter() - t) / len(big) * 1e6
    t = time.perf_counter()
    x = blur_input(big, 0.005, h, w)
    out[f"blur_map_us_per_frame_{h}x{w}"] = (time.perf_counter() - t) / len(big) * 1e6
    cnn = PerceptionCNN(Architecture.at(h, w))
    t = time.perf_counter()
    cnn.predict(x)
    out[f"cnn_us_per_frame_{h}x{w}"] = (time.perf_counter() - t) / len(big) * 1e6
    if args.collect:
        from sdcp.mountain_car.collect import collect

        t = time.perf_counter()
        tr = collect(args.collect, progress=False)
        out["collect"] = {"n": args.collect, "steps": 90, "seconds": time.perf_counter() - t, "frames": int((tr.lengths + 1).sum()), "reached_goal": int((tr.lengths < 90).sum())}
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
