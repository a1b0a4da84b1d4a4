"""The pendulum world as the registry sees it (sdcp.world.registry): its option defaults and the hooks
of `sdcp collect / train-perception / train-controller --system pendulum`. Each hook checks the
pendulum's own options and returns its plan; sdcp.world.commands runs it."""

from __future__ import annotations

import argparse
import time

from ..errors import InputError
from ..world.registry import CollectPlan, ControllerPlan, PerceptionPlan, World

DEFAULTS = {
    "collect": {"n": 2000, "blur": 0.05, "initial": [-0.2, 0.2, -0.3, 0.3], "steps": 100, "blur_samples": 5, "resolution": None},
    "train-perception": {"resolution": [64, 64], "epochs": 60, "angles": 3600, "batch": 64, "lr": 2e-3},
    "train-controller": {"epochs": 1500, "out": "pendulum_controller.yml", "perception": None, "blur": 0.05},
}


def _square(resolution, what: str = "--resolution") -> int | None:
    if resolution is None:
        return None
    h, w = resolution
    if h != w:
        raise InputError(f"{what} {h} {w}: pendulum frames are square (H = W)")
    return int(h)


def collect(args: argparse.Namespace) -> CollectPlan:
    from .collect import check_initial, collect as run, default_controller_path
    from .perception import default_perception_path, load_perception

    if len(args.initial) != 4:
        raise InputError(f"--initial for the pendulum takes 4 numbers TH_LO TH_HI THD_LO THD_HI, got {len(args.initial)}")
    initial = check_initial((args.initial[:2], args.initial[2:]))
    size = _square(args.resolution)

    def summary(trajs) -> str:
        err = trajs.errors[trajs.valid]
        return (f"{trajs.n} trajectories of {trajs.horizon} steps, max |theta| {abs(trajs.states[:, :, 0]).max():.3f} rad, "
                f"angle error mean {err.mean():.4f} max {err.max():.4f} rad, {trajs.meta['seconds']} s")

    return CollectPlan(
        inputs=[("--controller", args.controller or default_controller_path()), ("--perception", args.perception or default_perception_path(size))],
        run=lambda perception: run(args.n, steps=args.steps, initial=initial, seed=args.seed, exposure=args.blur, samples=args.blur_samples,
                                   controller=args.controller, perception=perception, resolution=size, threads=args.threads),
        summary=summary, load_perception=load_perception)


def train_perception(args: argparse.Namespace) -> PerceptionPlan:
    from ..world.training import training_bytes
    from .perception import AngleCNN, Architecture
    from .train_perception import train_perception as train

    size = _square(args.resolution)
    arch = Architecture(size, size)

    def summary(card: dict) -> str:
        t = card["test"]
        worst = max(r["max"] for r in t["regions_blur"]["rows"])
        return (f"clean whole-turn mean |error| {t['whole_turn_clean']['mean']:.4f} rad, "
                f"max {t['whole_turn_clean']['max']:.4f}; blurred (exposure {t['regions_blur']['exposure']} s) worst region max {worst:.4f}")

    return PerceptionPlan(
        out=f"pendulum_perception_{size}x{size}.npz", blank=lambda: AngleCNN(arch), train=train,
        options=dict(size=size, seed=args.seed, epochs=args.epochs, angles=args.angles, batch=args.batch, lr=args.lr),
        memory=(training_bytes(size * size, args.angles, arch.features, arch.hidden, args.batch), f"--resolution {size} {size} with --angles {args.angles} training frames"),
        command=f"sdcp train-perception --system pendulum --resolution {size} {size} --seed {args.seed} --epochs {args.epochs} --angles {args.angles}",
        summary=summary)


def train_controller(args: argparse.Namespace) -> ControllerPlan:
    from .perception import default_perception_path, load_perception
    from .train_controller import KD, KP, SETTLE, THETA_MAX, check_property, train_controller as fit

    perception = args.perception or default_perception_path()

    def train():
        cnn = load_perception(perception)
        t0 = time.perf_counter()
        ctrl = fit(seed=args.seed, epochs=args.epochs)
        train_seconds = time.perf_counter() - t0
        checks = {name: check_property(ctrl, cnn, exposure) for name, exposure in (("clean", 0.0), ("blur", args.blur))}
        failed = [k for k, c in checks.items() if not c.holds()]
        if failed:
            raise InputError(f"trained controller fails the property with the {' and '.join(failed)} CNN ({checks}); try another --seed or more --epochs")
        return ctrl, {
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
        }

    def summary(card: dict) -> str:
        checks = {k: card["property"][k] for k in ("clean", "blur")}
        return f" ({card['seconds']} s): " + "; ".join(f"{k}: max |theta| {c['max_theta']:.3f}, final {c['max_final_theta']:.4f}" for k, c in checks.items())

    return ControllerPlan(inputs=[("--perception", perception)], train=train, summary=summary)


WORLD = World(
    name="pendulum",
    description="the pendulum (gymnasium Pendulum-v1) held upright: its angle read from a motion-blurred frame by a CNN",
    defaults=DEFAULTS, collect=collect, train_controller=train_controller, train_perception=train_perception,
)
