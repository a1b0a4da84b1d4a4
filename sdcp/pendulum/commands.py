"""`sdcp collect / train-perception / train-controller --system pendulum`: the pendulum's handlers.

The subcommands are registered once (sdcp.mountain_car.commands) with a `--system` option; options
that differ between systems default to None there and are filled by `sdcp.cli.system_options`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import InputError
from ..io import check_paths, side_output, write_json
from ..mountain_car.collect import collect_bytes
from ..resources import check_memory, torch_device


def _square(resolution, what: str = "--resolution") -> int | None:
    if resolution is None:
        return None
    h, w = resolution
    if h != w:
        raise InputError(f"{what} {h} {w}: pendulum frames are square (H = W)")
    return int(h)


def collect(args: argparse.Namespace) -> int:
    from .collect import check_initial, collect as run, default_controller_path
    from .perception import default_perception_path, load_perception

    if len(args.initial) != 4:
        raise InputError(f"--initial for the pendulum takes 4 numbers TH_LO TH_HI THD_LO THD_HI, got {len(args.initial)}")
    initial = check_initial((args.initial[:2], args.initial[2:]))
    size = _square(args.resolution)
    device = torch_device(args.device) if args.device != "cpu" else None
    inputs = [("--controller", args.controller or default_controller_path()), ("--perception", args.perception or default_perception_path(size))]
    check_paths(inputs, [("--out", args.out)])
    check_memory(collect_bytes(args.n, args.steps), f"--n {args.n} trajectories of {args.steps} steps")
    perception = args.perception
    if device is not None:
        if perception is None:
            raise InputError("--device needs --perception PATH")
        perception = load_perception(perception).to(device)
    trajs = run(args.n, steps=args.steps, initial=initial, seed=args.seed, exposure=args.blur, samples=args.blur_samples,
                controller=args.controller, perception=perception, resolution=size, threads=args.threads)
    trajs.save(args.out)
    err = trajs.errors[trajs.valid]
    print(f"wrote {args.out}: {trajs.n} trajectories of {trajs.horizon} steps, max |theta| {abs(trajs.states[:, :, 0]).max():.3f} rad, "
          f"angle error mean {err.mean():.4f} max {err.max():.4f} rad, {trajs.meta['seconds']} s")
    return 0


def train_perception(args: argparse.Namespace) -> int:
    from ..mountain_car.train_perception import train_where, training_bytes
    from .perception import AngleCNN, Architecture
    from .train_perception import train_perception as train

    size = _square(args.resolution)
    out = Path(args.out or f"pendulum_perception_{size}x{size}.npz")
    card_path = side_output(out, out.with_suffix(".json"), "sdcp train-perception")
    check_paths([], [("--out", out), ("its card", card_path)])
    arch = Architecture(size, size)
    check_memory(training_bytes(size * size, args.angles, arch.features, arch.hidden, args.batch),
                 f"--resolution {size} {size} with --angles {args.angles} training frames")
    cnn, card = train_where(args.cluster, train, AngleCNN(arch), args.threads, size=size, seed=args.seed,
                            epochs=args.epochs, angles=args.angles, batch=args.batch, lr=args.lr)
    card["command"] = f"sdcp train-perception --system pendulum --resolution {size} {size} --seed {args.seed} --epochs {args.epochs} --angles {args.angles}"
    card["sha256_weights"] = cnn.sha256()
    cnn.save(out, card if card_path is not None else None)
    t = card["test"]
    worst = max(r["max"] for r in t["regions_blur"]["rows"])
    print(f"wrote {out} ({card['train_seconds']} s): clean whole-turn mean |error| {t['whole_turn_clean']['mean']:.4f} rad, "
          f"max {t['whole_turn_clean']['max']:.4f}; blurred (exposure {t['regions_blur']['exposure']} s) worst region max {worst:.4f}")
    return 0


def train_controller(args: argparse.Namespace) -> int:
    import torch

    from ..mountain_car.controller import save_controller
    from .perception import default_perception_path, load_perception
    from .train_controller import KD, KP, SETTLE, THETA_MAX, check_property, train_controller as train

    out = Path(args.out)
    perception = args.perception or default_perception_path()
    card_path = side_output(out, out.with_suffix(".json"), "sdcp train-controller")
    check_paths([("--perception", perception)], [("--out", out), ("its card", card_path)])
    cnn = load_perception(perception)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    ctrl = train(seed=args.seed, epochs=args.epochs)
    train_seconds = time.perf_counter() - t0
    checks = {name: check_property(ctrl, cnn, exposure) for name, exposure in (("clean", 0.0), ("blur", args.blur))}
    failed = [k for k, c in checks.items() if not c.holds()]
    if failed:
        raise InputError(f"trained controller fails the property with the {' and '.join(failed)} CNN ({checks}); try another --seed or more --epochs")
    save_controller(ctrl, out)
    card = {
        "what": "pendulum controller h(theta_hat, theta_dot) -> u, Verisig DNN YAML, 2 -> 16 tanh -> 16 tanh -> 1 tanh -> 1 linear (x 2), raw inputs",
        "training": f"imitation (MSE, full-batch Adam, cosine schedule) of u = 2 tanh(-({KP} theta + {KD} theta_dot)) (sdcp.pendulum.train_controller)",
        "seed": args.seed,
        "epochs": args.epochs,
        "train_seconds": round(train_seconds, 1),
        "property": {
            "initial": {"theta": [-0.2, 0.2], "theta_dot": [-0.3, 0.3]}, "grid": [41, 31], "steps": 100,
            "rule": f"max |theta| <= {THETA_MAX}, |theta_dot| < 8, |theta| <= {SETTLE} over the last 20 steps",
            "perception": {"path": str(perception), "sha256": cnn.identity},
            **{name: {"exposure": e, **vars(c)} for (name, c), e in zip(checks.items(), (0.0, args.blur))},
        },
        "sha256": ctrl.sha256,
        "command": f"sdcp train-controller --system pendulum --seed {args.seed} --epochs {args.epochs}",
        "seconds": round(time.perf_counter() - t0, 1),
    }
    if card_path is not None:
        write_json(card_path, card)
    print(f"wrote {out} ({card['seconds']} s): " + "; ".join(f"{k}: max |theta| {c.max_theta:.3f}, final {c.max_final_theta:.4f}" for k, c in checks.items()))
    return 0
