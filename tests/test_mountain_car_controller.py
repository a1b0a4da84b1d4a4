"""Controller: Verisig YAML round trip, shape/activation errors, numpy == torch, the reference behaviour."""

from pathlib import Path

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.mountain_car import Controller, Layer, load_controller, save_controller, simulate

VERISIG = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "verisig" / "sig16x16.yml"
needs_reference = pytest.mark.skipif(not VERISIG.exists(), reason="../shared/reference absent (Verisig controller)")


def _random_controller(seed=0):
    rng = np.random.default_rng(seed)
    shapes = [(16, 2), (16, 16), (1, 16)]
    acts = ["sigmoid", "sigmoid", "tanh"]
    return Controller(tuple(Layer(rng.normal(size=s), rng.normal(size=s[0]), a) for s, a in zip(shapes, acts)))


def test_yaml_round_trip_is_exact(tmp_path):
    c = _random_controller()
    save_controller(c, tmp_path / "c.yml")
    d = load_controller(tmp_path / "c.yml")
    assert d.shape == (2, 16, 16, 1)
    for a, b in zip(c.layers, d.layers):
        assert (a.weights == b.weights).all() and (a.biases == b.biases).all() and a.activation == b.activation
    x = np.random.default_rng(1).normal(size=(50, 2))
    assert (c.forward(x) == d.forward(x)).all()


def test_call_broadcasts_and_torch_agrees():
    torch = pytest.importorskip("torch")
    c = _random_controller()
    p = np.linspace(-1.2, 0.6, 7)
    u = c(p, 0.01)
    assert u.shape == (7,) and np.all(np.abs(u) <= 1)
    ut = c.torch_forward(torch.tensor(np.stack([p, np.full(7, 0.01)], 1)))
    np.testing.assert_allclose(ut.numpy(), u, atol=1e-14)
    m = c.to_torch_module()
    back = Controller.from_torch_module(m)
    assert (back(p, 0.01) == u).all()


def test_bad_files(tmp_path):
    f = tmp_path / "bad.yml"
    f.write_text("activations: {1: Swish}\noffsets: {1: [0.0]}\nweights: {1: [[1.0, 2.0]]}\n")
    with pytest.raises(InputError, match="unknown activation 'Swish'"):
        load_controller(f)
    f.write_text("activations: {1: Sigmoid, 2: Tanh}\noffsets: {1: [0, 0, 0], 2: [0]}\nweights: {1: [[1, 2], [3, 4], [5, 6]], 2: [[1, 2]]}\n")
    with pytest.raises(InputError, match="layer 2: weights take 2 inputs but layer 1 has 3 outputs"):
        load_controller(f)
    f.write_text("activations: {1: Tanh}\noffsets: {1: [0]}\nweights: {1: [[1, 2, 3]]}\n")
    assert load_controller(f).shape == (3, 1)  # any closed loop; Mountain Car itself needs (p_hat, v)
    from sdcp.mountain_car import collect

    with pytest.raises(InputError, match=r"must map \(position, velocity\)"):
        collect(n=1, steps=1, controller=load_controller(f))
    f.write_text("weights: [1, 2")
    with pytest.raises(InputError, match="not valid YAML"):
        load_controller(f)
    with pytest.raises(InputError, match="no such file"):
        load_controller(tmp_path / "missing.yml")
    with pytest.raises(InputError, match=r"shape \(N, 2\)"):
        _random_controller().forward(np.zeros((3, 3)))


@needs_reference
def test_verisig_controller_known_behaviour():
    # From [-0.59, -0.40], v0 = 0, true states: 92 to 107 steps (gymnasium agrees step for step).
    # PROVENANCE.md says reward 91.8 to 92.7; on this 0.001 grid both our plant and gymnasium give
    # a minimum of 91.62 (at p0 = -0.414), so the lower end checked here is 91.6.
    c = load_controller(VERISIG)
    r = simulate(np.linspace(-0.59, -0.40, 191), c, 300)
    assert r.reached.all()
    assert r.lengths.min() == 92 and r.lengths.max() == 107
    assert 91.6 <= r.rewards.min() and r.rewards.max() <= 92.7
    r = simulate(np.array([-0.60]), c, 300)
    assert r.lengths[0] == 205 and abs(r.rewards[0] - 86.1) < 0.05


def test_shipped_controller_property():
    # The project's controller: reaches the goal from every start of a fine grid over [-0.59, -0.40]
    # (v0 = 0, true states) with episode reward >= 90, the property the Verisig controller has.
    from sdcp.mountain_car import default_controller_path
    from sdcp.mountain_car.train_controller import check_property, position_sensitivity

    c = load_controller(default_controller_path())
    assert c.shape == (2, 16, 16, 1)
    assert [l.activation for l in c.layers] == ["sigmoid", "sigmoid", "tanh"]
    chk = check_property(c, n_starts=1901, horizon=300)
    assert chk.reached_all and chk.min_reward >= 90.0
    assert chk.max_steps <= 100  # climbs within about the case study's 90-step horizon
    # it uses the position (else perception bounds could not change its reach sets): a position
    # change of +-0.02 moves u by 0.0036 on average on its own paths (the previous velocity-only
    # controller: 0.00005; Verisig's: 0.0057)
    r = simulate(np.linspace(-0.59, -0.40, 191), c, 300)
    assert position_sensitivity(c, r) > 0.002
