"""``input_kind="auto"``: the input is chosen per patient by the cross-validated replay error, and shown."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sonorepro.learning import AUTO_INPUT_KINDS, Demonstration, SearchGrid, load_demonstration, train_force_model

from .conftest import line_demonstration, make_demo_set

RATE_HZ = 100.0
GRID = SearchGrid(length_scales=(0.04, 0.08), lams=(1e-2,), n_components=(8,), lam_cs=(10.0,))


def _ramp(t: np.ndarray, a: float, b: float) -> np.ndarray:
    return np.clip((t - a) / (b - a), 0.0, 1.0)


def _time_locked_take(seed: int) -> Demonstration:
    """Two presses at the same moments of every take (to 0.1 s), of varying depth, while the hand keeps sliding
    at a take's own fraction of its speed (the paper's compression sets were paced like this)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 14.0, 1.0 / RATE_HZ)
    level = rng.normal(6.0, 0.7)
    force = level * _ramp(t, 0.0, 0.4) * (1.0 - _ramp(t, 13.6, 14.0))
    for start, peak in ((3.0, 22.0), (8.0, 25.0)):
        s0 = start + rng.normal(0.0, 0.1)
        force = force + (peak + rng.normal(0.0, 1.3) - level) * np.minimum(
            _ramp(t, s0, s0 + 1.2), 1.0 - _ramp(t, s0 + 2.2, s0 + 3.4)
        )
    force = force + rng.normal(0.0, 0.1, t.size)
    speed = np.where(force > level + 3.0, rng.uniform(0.05, 0.7), 1.0) * rng.uniform(0.006, 0.012)
    return line_demonstration(seed, t, force, speed)


def test_auto_picks_phase_where_the_presses_are_time_locked() -> None:
    model = train_force_model([_time_locked_take(seed) for seed in range(5)], grid=GRID)
    choice = model.provenance["input_choice"]
    assert choice["mode"] == "auto"
    assert set(choice["cv_rmse_n"]) == set(AUTO_INPUT_KINDS) == set(choice["cv_equal_time_rmse_n"])
    assert model.input_kind == choice["chosen"] == "phase"
    assert choice["cv_rmse_n"]["phase"] < choice["cv_rmse_n"]["arclength_dwell"]
    assert model.provenance["cv_rmse_n"] == choice["cv_rmse_n"]["phase"]


def test_phase_keeps_the_height_of_time_locked_presses() -> None:
    """The default search grid lets time resolve each press: the model's peaks are the takes' (the grid of
    length scales down to 0.04 and 16 components flattened them to 90 %)."""
    takes = [_time_locked_take(seed) for seed in range(5)]
    model = train_force_model(takes, input_kind="phase")
    t = np.arange(0.0, model.duration_s, 0.02)
    profile, _ = model.predict_along_reference(t)
    for start, end in ((3.0, 6.5), (8.0, 11.5)):
        demonstrated = np.mean([d.force[(d.t_s > start) & (d.t_s < end)].max() for d in takes])
        learned = profile[(t > start) & (t < end)].max()
        assert abs(learned - demonstrated) < 0.05 * demonstrated, (learned, demonstrated)


def test_auto_picks_arclength_dwell_where_the_sites_are_anatomical(tmp_path: Path) -> None:
    """Presses at fixed places along the vein, reached at each take's own pace by a hand that keeps sliding while
    it presses: registered on the sites, arc length plus dwell replays them better than the aligned time does."""
    paths = make_demo_set(tmp_path, 5, seed=3, compressions=2, duration_s=14.0, press_speed_ratio=(0.05, 0.7))
    model = train_force_model([load_demonstration(p) for p in paths], grid=GRID)
    choice = model.provenance["input_choice"]
    assert model.input_kind == choice["chosen"] == "arclength_dwell"
    assert choice["cv_rmse_n"]["arclength_dwell"] < choice["cv_rmse_n"]["phase"]


def test_a_given_input_is_used_and_recorded_as_given() -> None:
    model = train_force_model([_time_locked_take(seed) for seed in range(3)], grid=GRID, input_kind="arclength_dwell")
    assert model.input_kind == "arclength_dwell"
    assert model.provenance["input_choice"]["mode"] == "given"
    assert list(model.provenance["input_choice"]["cv_rmse_n"]) == ["arclength_dwell"]


def test_an_unknown_input_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match="auto, phase"):
        train_force_model([_time_locked_take(0), _time_locked_take(1)], input_kind="time")
