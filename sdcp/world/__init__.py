"""The world kit: what every world (sdcp.mountain_car, sdcp.pendulum, a third party's) is made of.

Modules:
  registry:   World (name, description, option defaults, hooks), worlds(), get_world(name), names():
              the built-in worlds and those registered through the entry-point group sdcp.worlds
  commands:   the shared subcommands (collect, train-controller, train-perception, models, systems)
  controller: Controller, Layer, load_controller, save_controller, from_yaml, to_yaml (Verisig YAML)
  perception: CNN (the base of a world's CNN), to_input, weights_resolution, check_finite
  training:   fit_imitation (controllers), fit_minibatch, training_bytes, train_where (CNNs)
  collect:    lockstep (render -> perceive -> control -> step), controller_arg, torch_threads, collect_bytes
  shipped:    models_dir, controller_path, perception_path, system_path, shipped_models
Bring your own world: docs/worlds.md. (Only the registry is imported here: the rest is loaded on use.)
"""

from .registry import CollectPlan, ControllerPlan, PerceptionPlan, World, get_world, names, worlds

__all__ = ["CollectPlan", "ControllerPlan", "PerceptionPlan", "World", "get_world", "names", "worlds"]
