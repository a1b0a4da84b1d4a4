"""`sdcp` subcommands of the worlds: models, train-controller, train-perception, collect, perception-figure.

collect, train-controller and train-perception take `--system` (default mountain_car, whose behaviour
is unchanged); the pendulum's handlers are sdcp.pendulum.commands. Options whose default differs by
system default to None here and are filled from the tables below (`sdcp.cli.system_options`)."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from ..cli import finite_float, learning_rate, non_negative_float, non_negative_int, positive_int, system_options
from ..cluster import add_argument as add_cluster_argument, executor
from ..errors import InputError
from ..io import check_paths, side_output, write_json
from ..pendulum import commands as pendulum
from ..resources import check_memory, torch_device
from .shipped import DEFAULT_RESOLUTION, SYSTEMS

COLLECT_DEFAULTS = {
    "mountain_car": {"n": 4000, "blur": 0.005, "motion_blur": 0.0, "initial": [-0.55, -0.45], "steps": 90, "semantics": "simulator",
                     "contrast": None, "figure": None, "resolution": None, "jobs": 1},
    "pendulum": {"n": 2000, "blur": 0.05, "initial": [-0.2, 0.2, -0.3, 0.3], "steps": 100, "blur_samples": 5, "resolution": None},
}
TRAIN_PERCEPTION_DEFAULTS = {
    "mountain_car": {"resolution": list(DEFAULT_RESOLUTION), "epochs": 120, "positions": 500, "contrasts": 9, "batch": 32, "lr": 1e-3},
    "pendulum": {"resolution": [64, 64], "epochs": 60, "angles": 3600, "batch": 64, "lr": 2e-3},
}
TRAIN_CONTROLLER_DEFAULTS = {
    "mountain_car": {"epochs": 3000, "out": "controller.yml"},
    "pendulum": {"epochs": 1500, "out": "pendulum_controller.yml", "perception": None, "blur": 0.05},
}


def _train_controller(args: argparse.Namespace) -> int:
    system_options(args, TRAIN_CONTROLLER_DEFAULTS)
    if args.system == "pendulum":
        return pendulum.train_controller(args)
    from .controller import save_controller
    from .train_controller import train_controller

    import torch

    out = Path(args.out)
    card_path = side_output(out, out.with_suffix(".json"), "sdcp train-controller")
    check_paths([], [("--out", out), ("its card", card_path)])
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
    if card_path is not None:
        write_json(card_path, card)
    print(f"wrote {out}: reward {chk.min_reward:.2f}..{chk.max_reward:.2f}, steps {chk.min_steps}..{chk.max_steps} from [-0.59, -0.40]")
    return 0


def _train_perception(args: argparse.Namespace) -> int:
    system_options(args, TRAIN_PERCEPTION_DEFAULTS)
    if args.system == "pendulum":
        return pendulum.train_perception(args)
    from .perception import Architecture, PerceptionCNN
    from .train_perception import train_perception, train_where, training_bytes

    h, w = args.resolution
    out = Path(args.out or f"perception_{h}x{w}.npz")
    card_path = side_output(out, out.with_suffix(".json"), "sdcp train-perception")
    check_paths([], [("--out", out), ("its card", card_path)])
    frames = args.positions * (args.contrasts + 1)
    check_memory(training_bytes(h * w, frames, Architecture.at(h, w).features, 100, args.batch),
                 f"--resolution {h} {w} with {frames} training frames (--positions x (--contrasts + 1))")
    cnn, card = train_where(args.cluster, train_perception, PerceptionCNN(Architecture.at(h, w)), args.threads, height=h, width=w,
                            seed=args.seed, epochs=args.epochs, positions=args.positions, contrasts=args.contrasts, batch=args.batch, lr=args.lr)
    card["command"] = f"sdcp train-perception --resolution {h} {w} --seed {args.seed} --epochs {args.epochs} --positions {args.positions} --contrasts {args.contrasts}"
    card["sha256_weights"] = cnn.sha256()
    cnn.save(out, card if card_path is not None else None)
    t = card["test"]
    print(f"wrote {out} ({card['train_seconds']} s): test mean |error| " + ", ".join(f"{k} {v['mean_abs_error']:.4f}" for k, v in t.items()))
    return 0


def _collect(args: argparse.Namespace) -> int:
    from .collect import check_initial, collect, collect_bytes
    from .controller import default_controller_path
    from .figures import plot_perception_errors
    from .perception import default_perception_path, load_perception

    # Everything that can be refused is, before the first frame is rendered.
    system_options(args, COLLECT_DEFAULTS)
    if args.system == "pendulum":
        return pendulum.collect(args)
    if len(args.initial) != 2:
        raise InputError(f"--initial for Mountain Car takes 2 numbers LO HI, got {len(args.initial)}")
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
        motion_blur=args.motion_blur,
        initial=tuple(args.initial),
        steps=args.steps,
        seed=args.seed,
        controller=args.controller,
        perception=perception,
        resolution=tuple(args.resolution) if args.resolution else None,
        contrast=args.contrast,
        semantics=args.semantics,
        threads=args.threads,
        # a CNN moved to --device stays in this process (the pool's workers would each need the device)
        executor=executor(args.cluster, jobs=1 if device is not None else args.jobs),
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


def _system(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", choices=SYSTEMS, default="mountain_car", help="the world (default mountain_car)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("models", help="list the shipped models (the defaults of collect and reproduce) with their sha256 and location",
                       description="List the shipped model files with the sha256 that trajectory metadata records. Every "
                       "command that uses one by default takes --controller / --perception to use another.")
    p.set_defaults(func=_models)

    p = sub.add_parser("train-controller", help="train the project's controller (Mountain Car: imitation of an energy-pumping expert; pendulum: of a saturated PD law)")
    _system(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--epochs", type=positive_int, default=None, help="full-batch Adam steps (default 3000; pendulum 1500)")
    # Training writes to the current folder, never into the installed package: the shipped model
    # changes only when someone copies the result into the checkout's models/.
    p.add_argument("--out", default=None, help="output Verisig YAML (default controller.yml; pendulum pendulum_controller.yml; a JSON card is written beside it, "
                   "replacing only an earlier card, none beside a device such as /dev/null)")
    p.add_argument("--perception", default=None, help="pendulum: the CNN the property is checked with (default: the shipped one)")
    p.add_argument("--blur", type=non_negative_float, default=None, help="pendulum: motion-blur exposure in seconds of the blurred property check (default 0.05)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    p.set_defaults(func=_train_controller)

    p = sub.add_parser("train-perception", help="train the perception CNN (Mountain Car: canonical + contrasted frames; pendulum: clean frames of the whole turn)")
    _system(p)
    p.add_argument("--resolution", type=positive_int, nargs=2, metavar=("H", "W"), default=None, help=f"frame size (default {DEFAULT_RESOLUTION[0]} {DEFAULT_RESOLUTION[1]}; pendulum 64 64)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--epochs", type=positive_int, default=None, help="training epochs (default 120, the paper used 1000 on 1,000 samples; pendulum 60)")
    p.add_argument("--positions", type=positive_int, default=None, help="Mountain Car: equally spaced training positions in [-1.2, 0.6] (default 500; the paper's 100 generalise badly below 400 x 600, see BENCHMARKS.md)")
    p.add_argument("--contrasts", type=positive_int, default=None, help="Mountain Car: contrast levels equally spaced in [0.1, 2.0] (default 9)")
    p.add_argument("--angles", type=positive_int, default=None, help="pendulum: equally spaced training angles over the turn (default 3600)")
    p.add_argument("--batch", type=positive_int, default=None, help="minibatch size (default 32; pendulum 64)")
    p.add_argument("--lr", type=learning_rate, default=None, help="Adam learning rate (default 1e-3; pendulum 2e-3)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1: on a shared 2-core machine 2 threads trained 14x slower)")
    p.add_argument("--out", default=None, help="output .npz (default perception_HxW.npz; pendulum pendulum_perception_HxW.npz; a .json card beside it, "
                   "replacing only an earlier card, none beside a device such as /dev/null)")
    add_cluster_argument(p)  # the training as one Ray task, on a GPU when the cluster has one
    p.set_defaults(func=_train_perception)

    p = sub.add_parser("collect", help="simulate closed-loop trajectories with image perception (render -> perturb -> CNN -> controller -> dynamics)")
    _system(p)
    p.add_argument("--n", type=positive_int, default=None, help="number of trajectories (default 4000; pendulum 2000)")
    p.add_argument("--blur", type=non_negative_float, default=None, help="blur of the perception map: Mountain Car delta d (default 0.005; 0 = canonical); "
                   "pendulum motion-blur exposure in seconds (default 0.05, one control period; 0 = clean)")
    p.add_argument("--blur-samples", type=positive_int, default=None, help="pendulum: sub-frames averaged over the exposure (default 5)")
    p.add_argument("--motion-blur", type=non_negative_float, default=None, metavar="K", help="Mountain Car: speed-dependent blur, each frame's shift is d + K |v| (the car moved during the exposure; default 0)")
    p.add_argument("--contrast", type=non_negative_float, default=None, help="Mountain Car: also contrast every frame with this PIL factor (default: none)")
    p.add_argument("--initial", type=finite_float, nargs="+", metavar="X", default=None, help="initial set, uniform: Mountain Car LO HI positions inside [-1.2, 0.6] "
                   "(default -0.55 -0.45; v0 = 0); pendulum TH_LO TH_HI THD_LO THD_HI (default -0.2 0.2 -0.3 0.3)")
    p.add_argument("--steps", type=positive_int, default=None, help="horizon T (default 90; pendulum 100)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the initial states (default 0)")
    p.add_argument("--out", required=True, help="output trajectory file (.npz)")
    p.add_argument("--controller", default=None, help="Verisig DNN YAML controller (default: the shipped controller.yml, see `sdcp models`)")
    p.add_argument("--perception", default=None, help="perception CNN .npz (ours or the authors'; default: the shipped perception_HxW.npz, see `sdcp models`)")
    p.add_argument("--resolution", type=positive_int, nargs=2, metavar=("H", "W"), default=None, help=f"frame size (default: the CNN's; shipped {DEFAULT_RESOLUTION[0]} {DEFAULT_RESOLUTION[1]})")
    p.add_argument("--semantics", choices=("simulator", "paper"), default=None, help="Mountain Car: plant step order (default simulator = gymnasium)")
    p.add_argument("--figure", default=None, help="Mountain Car: also write the perception-error figure (PNG) here")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads for the CNN (default 1)")
    p.add_argument("--device", default="cpu", help="torch device for the CNN, e.g. cuda for 400 x 600 (default cpu)")
    p.add_argument("--jobs", type=non_negative_int, default=None, help="Mountain Car: processes for the blocks of 1,024 trajectories, "
                   "each with --threads torch threads (default 1: in this process; 0 = all cores; the output is the same)")
    add_cluster_argument(p)
    p.set_defaults(func=_collect)

    p = sub.add_parser("perception-figure", help="plot perception error against position and time (paper fig. 2a) and print per-region quantiles")
    p.add_argument("trajectories", help="trajectory file (.npz) from sdcp collect")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--max-trajectories", type=positive_int, default=500, help="trajectories whose steps make the quantile bands (default 500)")
    p.set_defaults(func=_figure)
