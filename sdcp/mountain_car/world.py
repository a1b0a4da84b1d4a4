"""The Mountain Car world as the registry sees it (sdcp.world.registry): its option defaults and the
hooks of `sdcp collect / train-controller / train-perception` (the default --system). Each hook checks
Mountain Car's own options and returns its plan; sdcp.world.commands runs it."""

from __future__ import annotations

import argparse
import dataclasses

from ..errors import InputError
from ..world.registry import CollectPlan, ControllerPlan, PerceptionPlan, World
from .perception import DEFAULT_RESOLUTION

DEFAULTS = {
    "collect": {"n": 4000, "blur": 0.005, "motion_blur": 0.0, "initial": [-0.55, -0.45], "steps": 90, "semantics": "simulator",
                "contrast": None, "figure": None, "resolution": None, "jobs": 1},
    "train-perception": {"resolution": list(DEFAULT_RESOLUTION), "epochs": 120, "positions": 500, "contrasts": 9, "batch": 32, "lr": 1e-3},
    "train-controller": {"epochs": 3000, "out": "controller.yml"},
}


def collect(args: argparse.Namespace) -> CollectPlan:
    from ..cluster import executor
    from .collect import check_initial, collect, default_controller_path
    from .figures import plot_perception_errors
    from .perception import default_perception_path, load_perception

    if len(args.initial) != 2:
        raise InputError(f"--initial for Mountain Car takes 2 numbers LO HI, got {len(args.initial)}")
    check_initial(args.initial)
    resolution = tuple(args.resolution) if args.resolution else None

    def run(perception):
        return collect(args.n, blur=args.blur, motion_blur=args.motion_blur, initial=tuple(args.initial), steps=args.steps, seed=args.seed,
                       controller=args.controller, perception=perception, resolution=resolution, contrast=args.contrast,
                       semantics=args.semantics, threads=args.threads,
                       # a CNN moved to --device stays in this process (the pool's workers would each need the device)
                       executor=executor(args.cluster, jobs=1 if args.device != "cpu" else args.jobs))

    def summary(trajs) -> str:
        reached = int((trajs.lengths < trajs.horizon).sum())
        return f"{trajs.n} trajectories, {reached} reached the goal within {trajs.horizon} steps, {trajs.meta['seconds']} s"

    return CollectPlan(inputs=[("--controller", args.controller or default_controller_path()),
                               ("--perception", args.perception or default_perception_path(resolution))],
                       run=run, summary=summary, load_perception=load_perception, figure=plot_perception_errors)


def train_controller(args: argparse.Namespace) -> ControllerPlan:
    def train():
        from .train_controller import train_controller

        ctrl, expert, chk = train_controller(seed=args.seed, epochs=args.epochs)
        if not chk.holds():
            raise InputError(
                f"trained controller fails the property (reached all: {chk.reached_all}, min reward {chk.min_reward:.2f}); try another --seed or more --epochs"
            )
        return ctrl, {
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
        }

    def summary(card: dict) -> str:
        (r0, r1), (s0, s1) = card["property"]["reward"], card["property"]["steps"]
        return f": reward {r0:.2f}..{r1:.2f}, steps {s0}..{s1} from [-0.59, -0.40]"

    return ControllerPlan(inputs=[], train=train, summary=summary)


def train_perception(args: argparse.Namespace) -> PerceptionPlan:
    from ..world.training import training_bytes
    from .perception import Architecture, PerceptionCNN
    from .train_perception import train_perception

    h, w = args.resolution
    frames = args.positions * (args.contrasts + 1)
    arch = Architecture.at(h, w)
    return PerceptionPlan(
        out=f"perception_{h}x{w}.npz", blank=lambda: PerceptionCNN(arch), train=train_perception,
        options=dict(height=h, width=w, seed=args.seed, epochs=args.epochs, positions=args.positions, contrasts=args.contrasts, batch=args.batch, lr=args.lr),
        memory=(training_bytes(h * w, frames, arch.features, 100, args.batch), f"--resolution {h} {w} with {frames} training frames (--positions x (--contrasts + 1))"),
        command=f"sdcp train-perception --resolution {h} {w} --seed {args.seed} --epochs {args.epochs} --positions {args.positions} --contrasts {args.contrasts}",
        summary=lambda card: "test mean |error| " + ", ".join(f"{k} {v['mean_abs_error']:.4f}" for k, v in card["test"].items()))


WORLD = World(
    name="mountain_car",
    description="Mountain Car (gymnasium MountainCarContinuous): the car's position read from a rendered frame by a CNN, under blur and contrast",
    defaults=DEFAULTS, collect=collect, train_controller=train_controller, train_perception=train_perception,
)
