"""`sdcp` subcommands every world shares: models, systems, train-controller, train-perception, collect.

collect, train-controller and train-perception take `--system NAME` (a world of the registry,
sdcp.world.registry; default mountain_car). Each handler fills the options whose default depends on
the world from its tables (`sdcp.cli.system_options`), asks the world's hook for its plan (the hook
checks the world's own options), then does what every world does the same way: refuse outputs that
name inputs, check the memory, train or run, write the files and their cards, print one line.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..cli import finite_float, learning_rate, non_negative_float, non_negative_int, positive_int, system_options
from ..cluster import add_argument as add_cluster_argument
from ..errors import InputError
from ..io import check_paths, side_output, write_json
from ..resources import check_memory, torch_device
from .registry import DEFAULT, get_world, names, worlds


def _system_flag(args: argparse.Namespace) -> str:
    """` --system NAME` as the command line of a card says it (nothing for the default world)."""
    return "" if args.system == DEFAULT else f" --system {args.system}"


def _plan(args: argparse.Namespace, command: str):
    """The world's plan for `command`, its options filled from the world's table first."""
    world = get_world(args.system)
    system_options(args, command)
    return world.hook(command)(args)


def _card_beside(out: Path, command: str, inputs) -> Path | None:
    """Where the card of `out` goes (None beside a device); refuses outputs that name inputs or each other."""
    card_path = side_output(out, out.with_suffix(".json"), f"sdcp {command}")
    check_paths(inputs, [("--out", out), ("its card", card_path)])
    return card_path


def _train_controller(args: argparse.Namespace) -> int:
    import torch

    from .controller import save_controller

    plan = _plan(args, "train-controller")
    out = Path(args.out)
    card_path = _card_beside(out, "train-controller", plan.inputs)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    ctrl, card = plan.train()
    save_controller(ctrl, out)
    card = {**card, "sha256": ctrl.sha256, "command": f"sdcp train-controller{_system_flag(args)} --seed {args.seed} --epochs {args.epochs}",
            "seconds": round(time.perf_counter() - t0, 1)}
    if card_path is not None:
        write_json(card_path, card)
    print(f"wrote {out}{plan.summary(card)}")
    return 0


def _train_perception(args: argparse.Namespace) -> int:
    from .training import train_where

    plan = _plan(args, "train-perception")
    out = Path(args.out or plan.out)
    card_path = _card_beside(out, "train-perception", [])
    check_memory(*plan.memory)
    cnn, card = train_where(args.cluster, plan.train, plan.blank(), args.threads, **plan.options)
    card["command"] = plan.command
    card["sha256_weights"] = cnn.sha256()
    cnn.save(out, card if card_path is not None else None)
    print(f"wrote {out} ({card['train_seconds']} s): {plan.summary(card)}")
    return 0


def _collect(args: argparse.Namespace) -> int:
    from .collect import collect_bytes

    plan = _plan(args, "collect")  # everything that can be refused is, before the first frame is rendered
    device = torch_device(args.device) if args.device != "cpu" else None
    check_paths(plan.inputs, [("--out", args.out), ("--figure", getattr(args, "figure", None))])
    check_memory(collect_bytes(args.n, args.steps), f"--n {args.n} trajectories of {args.steps} steps")
    perception = args.perception
    if device is not None:
        if plan.load_perception is None:
            raise InputError(f"--device does not apply to --system {args.system} (it runs no CNN)")
        if perception is None:
            raise InputError("--device needs --perception PATH")
        perception = plan.load_perception(perception).to(device)
    trajs = plan.run(perception)
    trajs.save(args.out)
    print(f"wrote {args.out}: {plan.summary(trajs)}")
    if getattr(args, "figure", None):
        plan.figure(trajs, args.figure)
        print(f"wrote {args.figure}")
    return 0


def _models(args: argparse.Namespace) -> int:
    from .shipped import shipped_models

    for m in shipped_models():
        print(f"{m['name']}  sha256 {m['sha256']}\n    {m['path']}\n    {m['what']}")
    return 0


def _systems(args: argparse.Namespace) -> int:
    errors: list[str] = []
    for w in worlds(errors):
        print(f"{w.name}  ({w.origin})\n    {w.description}")
    for e in errors:
        print(f"sdcp: warning: {e}", file=sys.stderr)
    return 0


def _system(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", choices=names(), default=DEFAULT, help=f"the world (default {DEFAULT}; `sdcp systems` lists them)")


def _default(command: str, option: str) -> str:
    """The default world's default of `option`, as the help says it."""
    value = get_world(DEFAULT).defaults[command][option]
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("models", help="list the shipped models (the defaults of collect and reproduce) with their sha256 and location",
                       description="List the shipped model files with the sha256 that trajectory metadata records. Every "
                       "command that uses one by default takes --controller / --perception to use another.")
    p.set_defaults(func=_models)

    what = ("List the worlds of collect, train-controller and train-perception --system: each one's name, where it comes from "
            "(built-in, or the distribution that registered it through the entry-point group sdcp.worlds, docs/worlds.md) and "
            "one line about it. A registered world that cannot be loaded is reported on stderr, one line each.")
    sub.add_parser("systems", help="list the worlds that --system names (built in, or registered by an installed package)",
                   description=what).set_defaults(func=_systems)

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

    resolution = _default("train-perception", "resolution")
    p = sub.add_parser("train-perception", help="train the perception CNN (Mountain Car: canonical + contrasted frames; pendulum: clean frames of the whole turn)")
    _system(p)
    p.add_argument("--resolution", type=positive_int, nargs=2, metavar=("H", "W"), default=None, help=f"frame size (default {resolution}; pendulum 64 64)")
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
    p.add_argument("--resolution", type=positive_int, nargs=2, metavar=("H", "W"), default=None, help=f"frame size (default: the CNN's; shipped {resolution})")
    p.add_argument("--semantics", choices=("simulator", "paper"), default=None, help="Mountain Car: plant step order (default simulator = gymnasium)")
    p.add_argument("--figure", default=None, help="Mountain Car: also write the perception-error figure (PNG) here")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads for the CNN (default 1)")
    p.add_argument("--device", default="cpu", help="torch device for the CNN, e.g. cuda for 400 x 600 (default cpu)")
    p.add_argument("--jobs", type=non_negative_int, default=None, help="Mountain Car: processes for the blocks of 1,024 trajectories, "
                   "each with --threads torch threads (default 1: in this process; 0 = all cores; the output is the same)")
    add_cluster_argument(p)
    p.set_defaults(func=_collect)
