"""`sdcp` subcommands of the Mountain Car world: models, train-controller, train-perception, collect, perception-figure."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from ..cli import finite_float, non_negative_float, positive_float, positive_int
from ..cluster import add_argument as add_cluster_argument, executor
from ..errors import InputError
from ..io import check_paths, write_json
from ..resources import check_memory, torch_device


def _train_controller(args: argparse.Namespace) -> int:
    from .controller import save_controller
    from .train_controller import train_controller

    import torch

    out = Path(args.out)
    check_paths([], [("--out", out), ("its card", out.with_suffix(".json"))])
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    ctrl, expert, chk = train_controller(seed=args.seed, epochs=args.epochs)
    if not chk.holds():
        raise InputError(
            f"trained controller fails the property (reached all: {chk.reached_all}, min reward {chk.min_reward:.2f}); try another --seed or more --epochs"
        )
    save_controller(ctrl, out)
    card = {
        "what": "Mountain Car controller h(p, v) -> u, Verisig DNN YAML, 2 -> 16 sigmoid -> 16 sigmoid -> 1 tanh, raw inputs",
        "training": "imitation (MSE, full-batch Adam, cosine schedule) of the expert u = a tanh(k (v + c) + kp (p - p_ref)) found by grid search "
        "(sdcp.mountain_car.train_controller.search_expert: most position-sensitive expert that keeps the property)",
        "expert": dataclasses.asdict(expert),
        "seed": args.seed,
        "epochs": args.epochs,
        "property": {
            "initial_positions": [-0.59, -0.40],
            "grid": 1901,
            "reached_all": chk.reached_all,
            "reward": [chk.min_reward, chk.max_reward],
            "steps": [chk.min_steps, chk.max_steps],
        },
        "sha256": ctrl.sha256,
        "command": f"sdcp train-controller --seed {args.seed} --epochs {args.epochs}",
        "seconds": round(time.perf_counter() - t0, 1),
    }
    write_json(out.with_suffix(".json"), card)
    print(f"wrote {out}: reward {chk.min_reward:.2f}..{chk.max_reward:.2f}, steps {chk.min_steps}..{chk.max_steps} from [-0.59, -0.40]")
    return 0


def _train_perception(args: argparse.Namespace) -> int:
    import torch

    from .train_perception import train_perception

    h, w = args.resolution
    out = Path(args.out or f"perception_{h}x{w}.npz")
    check_paths([], [("--out", out), ("its card", out.with_suffix(".json"))])
    torch.set_num_threads(args.threads)
    cnn, card = train_perception(h, w, seed=args.seed, epochs=args.epochs, positions=args.positions, contrasts=args.contrasts, batch=args.batch, lr=args.lr)
    card["command"] = f"sdcp train-perception --resolution {h} {w} --seed {args.seed} --epochs {args.epochs} --positions {args.positions} --contrasts {args.contrasts}"
    card["sha256_weights"] = cnn.sha256()
    cnn.save(out, card)
    t = card["test"]
    print(f"wrote {out} ({card['train_seconds']} s): test mean |error| " + ", ".join(f"{k} {v['mean_abs_error']:.4f}" for k, v in t.items()))
    return 0


def _collect(args: argparse.Namespace) -> int:
    from .collect import check_initial, collect, collect_bytes
    from .controller import default_controller_path
    from .figures import plot_perception_errors
    from .perception import default_perception_path, load_perception

    # Everything that can be refused is, before the first frame is rendered.
    check_initial(args.initial)
    device = torch_device(args.device) if args.device != "cpu" else None
    inputs = [("--controller", args.controller or default_controller_path()),
              ("--perception", args.perception or default_perception_path(tuple(args.resolution) if args.resolution else None))]
    check_paths(inputs, [("--out", args.out), ("--figure", args.figure)])
    check_memory(collect_bytes(args.n, args.steps), f"--n {args.n} trajectories of {args.steps} steps")
    perception = args.perception
    if device is not None:
        if perception is None:
            raise InputError("--device needs --perception PATH")
        perception = load_perception(perception).to(device)
    trajs = collect(
        args.n,
        blur=args.blur,
        initial=tuple(args.initial),
        steps=args.steps,
        seed=args.seed,
        controller=args.controller,
        perception=perception,
        resolution=tuple(args.resolution) if args.resolution else None,
        contrast=args.contrast,
        semantics=args.semantics,
        threads=args.threads,
        executor=executor(args.cluster) if args.cluster else None,
    )
    trajs.save(args.out)
    reached = int((trajs.lengths < trajs.horizon).sum())
    print(f"wrote {args.out}: {trajs.n} trajectories, {reached} reached the goal within {trajs.horizon} steps, {trajs.meta['seconds']} s")
    if args.figure:
        plot_perception_errors(trajs, args.figure)
        print(f"wrote {args.figure}")
    return 0


def _figure(args: argparse.Namespace) -> int:
    from ..data import load
    from .figures import plot_perception_errors, region_error_table

    check_paths([("trajectories", args.trajectories)], [("--out", args.out)])
    trajs = load(args.trajectories)
    plot_perception_errors(trajs, args.out, max_trajectories=args.max_trajectories)
    print(f"wrote {args.out}")
    for row in region_error_table(trajs):
        print(row)
    return 0


def _models(args: argparse.Namespace) -> int:
    from .shipped import shipped_models

    for m in shipped_models():
        print(f"{m['name']}  sha256 {m['sha256']}\n    {m['path']}\n    {m['what']}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from .shipped import DEFAULT_RESOLUTION

    p = sub.add_parser("models", help="list the shipped models (the defaults of collect and reproduce) with their sha256 and location",
                       description="List the shipped model files with the sha256 that trajectory metadata records. Every "
                       "command that uses one by default takes --controller / --perception to use another.")
    p.set_defaults(func=_models)

    p = sub.add_parser("train-controller", help="train the project's Mountain Car controller (imitation of an energy-pumping expert)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--epochs", type=positive_int, default=3000, help="full-batch Adam steps (default 3000)")
    # Training writes to the current folder, never into the installed package: the shipped model
    # changes only when someone copies the result into the checkout's models/.
    p.add_argument("--out", default="controller.yml", help="output Verisig YAML (default controller.yml; a JSON card is written beside it)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    p.set_defaults(func=_train_controller)

    p = sub.add_parser("train-perception", help="train the perception CNN on canonical + contrasted frames")
    p.add_argument("--resolution", type=positive_int, nargs=2, metavar=("H", "W"), default=list(DEFAULT_RESOLUTION), help=f"frame size (default {DEFAULT_RESOLUTION[0]} {DEFAULT_RESOLUTION[1]})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--epochs", type=positive_int, default=120, help="training epochs (default 120; the paper used 1000 on 1,000 samples)")
    p.add_argument("--positions", type=positive_int, default=500, help="equally spaced training positions in [-1.2, 0.6] (default 500; the paper's 100 generalise badly below 400 x 600, see BENCHMARKS.md)")
    p.add_argument("--contrasts", type=positive_int, default=9, help="contrast levels equally spaced in [0.1, 2.0] (default 9)")
    p.add_argument("--batch", type=positive_int, default=32, help="minibatch size (default 32)")
    p.add_argument("--lr", type=positive_float, default=1e-3, help="Adam learning rate (default 1e-3)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1: on a shared 2-core machine 2 threads trained 14x slower)")
    p.add_argument("--out", default=None, help="output .npz (default perception_HxW.npz; a .json card beside it)")
    p.set_defaults(func=_train_perception)

    p = sub.add_parser("collect", help="simulate closed-loop trajectories with image perception (render -> perturb -> CNN -> controller -> dynamics)")
    p.add_argument("--n", type=positive_int, default=4000, help="number of trajectories (default 4000)")
    p.add_argument("--blur", type=non_negative_float, default=0.005, help="blur delta d of the perception map (default 0.005; 0 = canonical)")
    p.add_argument("--contrast", type=non_negative_float, default=None, help="also contrast every frame with this PIL factor (default: none)")
    p.add_argument("--initial", type=finite_float, nargs=2, metavar=("LO", "HI"), default=[-0.55, -0.45], help="initial positions, uniform, inside [-1.2, 0.6] with LO <= HI (default -0.55 -0.45; v0 = 0)")
    p.add_argument("--steps", type=positive_int, default=90, help="horizon T (default 90)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the initial states (default 0)")
    p.add_argument("--out", required=True, help="output trajectory file (.npz)")
    p.add_argument("--controller", default=None, help="Verisig DNN YAML controller (default: the shipped controller.yml, see `sdcp models`)")
    p.add_argument("--perception", default=None, help="perception CNN .npz (ours or the authors'; default: the shipped perception_HxW.npz, see `sdcp models`)")
    p.add_argument("--resolution", type=positive_int, nargs=2, metavar=("H", "W"), default=None, help=f"frame size (default: the CNN's; shipped {DEFAULT_RESOLUTION[0]} {DEFAULT_RESOLUTION[1]})")
    p.add_argument("--semantics", choices=("simulator", "paper"), default="simulator", help="plant step order (default simulator = gymnasium)")
    p.add_argument("--figure", default=None, help="also write the perception-error figure (PNG) here")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads for the CNN (default 1)")
    p.add_argument("--device", default="cpu", help="torch device for the CNN, e.g. cuda for 400 x 600 (default cpu)")
    add_cluster_argument(p)
    p.set_defaults(func=_collect)

    p = sub.add_parser("perception-figure", help="plot perception error against position and time (paper fig. 2a) and print per-region quantiles")
    p.add_argument("trajectories", help="trajectory file (.npz) from sdcp collect")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--max-trajectories", type=positive_int, default=500, help="trajectories drawn (default 500)")
    p.set_defaults(func=_figure)
