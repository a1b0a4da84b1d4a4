"""Perception maps (contrast == PIL, blur normalisation) and the scaled CNN (shapes, loading, errors)."""

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.mountain_car.perception import Architecture, PerceptionCNN, blur_input, contrast, load_perception, to_input
from sdcp.mountain_car.render import render

torch = pytest.importorskip("torch")


@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.3375, 0.5, 1.0, 1.05, 1.7625, 2.0, 3.0])
def test_contrast_equals_pil(alpha):
    from PIL import Image, ImageEnhance

    frames = render(np.array([-0.9, -0.5, 0.2, 0.45]), 60, 90)
    ours = contrast(frames, alpha)
    pil = np.stack([np.asarray(ImageEnhance.Contrast(Image.fromarray(f)).enhance(alpha)) for f in frames])
    assert (ours == pil).all()


def test_blur_normalisation():
    p = np.array([-0.5, 0.1])
    x0 = blur_input(p, 0.0, 60, 90)
    assert np.array_equal(x0, to_input(render(p, 60, 90)))
    xb = blur_input(p, 0.05, 60, 90)
    assert xb.min() >= 0.0 and xb.max() == 1.0  # dark in all three frames -> 1, background -> 0
    assert xb[0, 0, 0] == 0.0
    # halves of the shifted frames: a pixel dark only in s(p + d) reads 0.25
    assert np.isclose(xb, 0.25).any()


def test_architecture_scaling():
    full = Architecture.at(400, 600)
    assert (full.k1, full.k2, full.pool, full.stride, full.features) == (32, 24, 16, 2, 2688)
    small = Architecture.at(60, 90)
    cnn = PerceptionCNN(small)
    out = cnn.predict(np.zeros((3, 60, 90), dtype=np.float32))
    assert out.shape == (3,) and np.all((out >= -1.2) & (out <= 0.6))
    with pytest.raises(InputError, match="perception input"):
        cnn.predict(np.zeros((3, 50, 90), dtype=np.float32))


def test_save_load_round_trip(tmp_path):
    cnn = PerceptionCNN(Architecture.at(40, 60))
    cnn.save(tmp_path / "c.npz", {"seed": 0})
    back = load_perception(tmp_path / "c.npz")
    x = np.random.default_rng(0).random((4, 40, 60), dtype=np.float32)
    assert np.array_equal(back.predict(x), cnn.predict(x))
    assert (tmp_path / "c.json").exists()


def test_wrong_shaped_weights_file(tmp_path):
    cnn = PerceptionCNN(Architecture.at(40, 60))
    arrays = {k.replace(".", "_"): v for k, v in cnn.state_arrays().items()}
    arrays["fc1_weight"] = arrays["fc1_weight"][:, :-1]
    np.savez(tmp_path / "bad.npz", resolution=np.array([40, 60]), **arrays)
    with pytest.raises(InputError, match=r"fc1.weight has shape"):
        load_perception(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="neither our format"):
        load_perception(tmp_path / "other.npz")
    with pytest.raises(InputError, match="no such file"):
        load_perception(tmp_path / "missing.npz")


def test_training_set_layout():
    from sdcp.mountain_car.train_perception import training_set

    x, y = training_set(40, 60, positions=7, contrasts=3)
    assert x.shape == (28, 40, 60) and y.shape == (28,)
    assert np.array_equal(y[:7], np.linspace(-1.2, 0.6, 7)) and np.array_equal(y[7:14], y[:7])
    assert x.dtype == np.float32 and 0.0 <= x.min() and x.max() <= 1.0


@pytest.mark.slow
def test_training_smoke(tmp_path):
    from sdcp.mountain_car.train_perception import train_perception

    cnn, card = train_perception(40, 60, seed=0, epochs=3, positions=20, contrasts=2, progress=False)
    assert card["resolution"] == [40, 60] and card["training"]["epochs"] == 3
    assert set(card["test"]) == {"canonical", "contrast", "blur_0.005"}
    again, _ = train_perception(40, 60, seed=0, epochs=3, positions=20, contrasts=2, progress=False)
    assert cnn.sha256() == again.sha256()  # seeded: the same weights


def test_default_cnn_sees_every_car_pixel():
    # unpadded strided layers ignore the last rows/columns; the default resolution must not hide the car
    from sdcp.mountain_car.perception import DEFAULT_RESOLUTION

    h, w = DEFAULT_RESOLUTION
    frames = render(np.linspace(-1.1, 0.5, 161), h, w)
    moving = (frames != frames[0]).any(axis=0) | (frames[0] != render(np.array([0.3]), h, w)[0])
    rows, cols = np.nonzero(moving)
    seen_rows, seen_cols = Architecture.at(h, w).seen
    assert rows.max() < seen_rows and cols.max() < seen_cols
    assert Architecture.at(60, 90).seen[1] == 75  # the old default was blind right of column 74
