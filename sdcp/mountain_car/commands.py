"""`sdcp` subcommands of the Mountain Car world: train-controller, train-perception, collect, perception-figure."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import InputError
from ..io import write_json


def _train_controller(args: argparse.Namespace) -> int:
    from .controller import save_controller
    from .train_controller import train_controller

    t0 = time.perf_counter()
    ctrl, expert, chk = train_controller(seed=args.seed, epochs=args.epochs)
    if not chk.holds():
        raise InputError(
            f"trained controller fails the property (reached all: {chk.reached_all}, min reward {chk.min_reward:.2f}); try another --seed or more --epochs"
        )
    out = Path(args.out)
    save_controller(ctrl, out)
    card = {
        "what": "Mountain Car controller h(p, v) -> u, Verisig DNN YAML, 2 -> 16 sigmoid -> 16 sigmoid -> 1 tanh, raw inputs",
        "training": "imitation (MSE, full-batch Adam, cosine schedule) of the expert u = a tanh(k (v + c)) found by grid search "
        "(sdcp.mountain_car.train_controller.search_expert)",
        "expert": {"gain": expert.gain, "shift": expert.shift, "amplitude": expert.amplitude},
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
        "command": f"sdcp train-controller --seed {args.seed} --epochs {args.epochs} --out {args.out}",
        "seconds": round(time.perf_counter() - t0, 1),
    }
    write_json(out.with_suffix(".json"), card)
    print(f"wrote {out}: reward {chk.min_reward:.2f}..{chk.max_reward:.2f}, steps {chk.min_steps}..{chk.max_steps} from [-0.59, -0.40]")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from .controller import default_controller_path

    p = sub.add_parser("train-controller", help="train the project's Mountain Car controller (imitation of an energy-pumping expert)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--epochs", type=int, default=3000, help="full-batch Adam steps (default 3000)")
    p.add_argument("--out", default=str(default_controller_path()), help="output Verisig YAML (a JSON card is written beside it)")
    p.set_defaults(func=_train_controller)
