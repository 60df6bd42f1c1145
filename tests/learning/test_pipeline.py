"""The whole pipeline on synthetic compression takes: training, the model file, shaping, evaluation."""

from __future__ import annotations

import copy
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sonorepro.learning import (
    Demonstration,
    ForceModel,
    ModelFormatError,
    Pause,
    SearchGrid,
    cap_force,
    compression_pauses,
    contact_level,
    evaluate_model,
    scale_compression,
    train_force_model,
    with_endpoints,
)

from .conftest import line_demonstration

SMALL_GRID = SearchGrid(length_scales=(0.04, 0.08), lams=(1e-3, 1e-2), n_components=(8,), lam_cs=(1.0, 10.0))


@pytest.fixture(scope="module")
def model(compression_demos) -> ForceModel:
    lines: list[str] = []
    trained = train_force_model(compression_demos[:5], grid=SMALL_GRID, progress=lines.append)
    assert any("fold 5/5" in line for line in lines)
    return trained


def test_model_learns_the_compressions(model: ForceModel, compression_demos) -> None:
    assert model.input_kind == "arclength_dwell"
    assert 9.0 < model.duration_s < 12.0
    # Two compressions at the anatomical sites (25 and 50 mm, the takes start a few mm off), each a pause.
    compressions = [p for p in model.pauses if p.peak_force_n > 15.0]
    assert len(compressions) == 2
    np.testing.assert_allclose([p.at_m for p in compressions], [0.025, 0.05], atol=0.008)
    assert all(1.0 < p.end_s - p.start_s < 3.0 for p in compressions)
    assert 4.5 < contact_level(model) < 7.5
    prov = model.provenance
    assert prov["demo_sha256"] == [d.sha256 for d in compression_demos[:5]]
    assert prov["hyperparameters"]["length_scale"] in SMALL_GRID.length_scales
    assert 30 <= prov["hyperparameters"]["n_reference_points"] <= 180
    assert 0.0 < prov["cv_rmse_n"] < 6.0


def test_a_stand_still_is_a_pause_but_not_a_compression(model: ForceModel) -> None:
    # The compressions are compression sites; a rest at contact level (settling at contact start) is not one.
    sites = compression_pauses(model)
    assert [p.start_s for p in sites] == [p.start_s for p in model.pauses if p.peak_force_n > 15.0]
    rest = copy.deepcopy(model)
    level = contact_level(model)
    rest.pauses = [Pause(0.0, 0.6, 0.0, level + 1.0), *model.pauses]
    assert compression_pauses(rest) == sites
    assert compression_pauses(rest, margin_n=0.5)[0].start_s == 0.0
    with pytest.raises(ValueError, match="margin_n"):
        compression_pauses(model, margin_n=0.0)


def test_single_point_query_matches_batch(model: ForceModel) -> None:
    t = np.linspace(0, model.duration_s, 40)
    s, d = model.reference_state(t)
    mean, var = model.predict(t, s, d)
    assert np.all(var > 0)
    for i in range(t.size):
        assert model.predict_mean_one(float(t[i]), float(s[i]), float(d[i])) == pytest.approx(mean[i], abs=1e-10)
    assert model.reference(model.duration_s) == pytest.approx(model.path_length_m)


def test_heldout_prediction_beats_a_constant(model: ForceModel, compression_demos) -> None:
    from sonorepro.learning import prepare

    p = prepare(compression_demos[5])
    mean, _ = model.predict(p.t_s, p.arclength_m, p.dwell_s)
    rmse = np.sqrt(np.mean((mean - p.force) ** 2))
    constant = np.sqrt(np.mean((p.force.mean() - p.force) ** 2))
    assert rmse < 0.7 * constant


def test_evaluation_compares_at_equal_time(model: ForceModel, compression_demos) -> None:
    result = evaluate_model(model, compression_demos[5:])
    assert len(result.rmse_per_demo) == 1
    assert result.rmse_mean == result.rmse_per_demo[0]
    assert result.constant_force_n == pytest.approx(model.provenance["training_mean_force_n"])
    assert 0.0 < result.rmse_mean < 15.0


def test_save_and_load_round_trip(model: ForceModel, tmp_path: Path) -> None:
    path = tmp_path / "model.npz"
    model.save(path)
    loaded = ForceModel.load(path)
    t = np.linspace(0, model.duration_s, 30)
    for a, b in zip(model.predict_along_reference(t), loaded.predict_along_reference(t), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    assert loaded.pauses == model.pauses
    assert loaded.provenance == model.provenance
    with np.load(path, allow_pickle=False) as archive:  # readable without pickle, metadata is plain JSON
        meta = json.loads(str(archive["metadata"][()]))
    assert meta["format"] == "sonorepro.force_model"
    assert meta["format_version"] == 1


def _rewrite(src: Path, dst: Path, **changes) -> Path:
    with np.load(src, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    meta = json.loads(str(arrays["metadata"][()]))
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            meta[key] = value
    arrays["metadata"] = np.array(json.dumps(meta))
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)
    return dst


def test_bad_model_files_are_refused(model: ForceModel, tmp_path: Path) -> None:
    good = tmp_path / "good.npz"
    model.save(good)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip at all")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:300])
    cases = {
        garbage: "not a readable",
        truncated: "not a readable",
        _rewrite(good, tmp_path / "old.npz", format_version=0): "format version 0",
        _rewrite(good, tmp_path / "other.npz", format="something.else"): "not a sonorepro force model",
        _rewrite(good, tmp_path / "missing.npz", kmp_means=None): "missing kmp_means",
        tmp_path / "absent.npz": "no such model file",
    }
    for path, message in cases.items():
        with pytest.raises(ModelFormatError, match=message):
            ForceModel.load(path)
    with zipfile.ZipFile(good) as z:
        assert "metadata.npy" in z.namelist()


def test_cap_force(model: ForceModel) -> None:
    capped = cap_force(model, 15.0)
    t = np.linspace(0, model.duration_s, 300)
    before, _ = model.predict_along_reference(t)
    after, _ = capped.predict_along_reference(t)
    assert after.max() <= 15.0 + 1e-12
    # Between the compressions (away from the capped part) the shape is kept.
    outside = np.ones(t.size, dtype=bool)
    for p in model.pauses:
        outside &= (t < p.start_s - 0.5) | (t > p.end_s + 0.5)
    np.testing.assert_allclose(after[outside], before[outside], atol=0.5)
    assert all(p.peak_force_n <= 15.0 + 1e-9 for p in capped.pauses)
    assert before.max() > 15.0  # the original is untouched
    with pytest.raises(ValueError, match="cap_n"):
        cap_force(model, -1.0)


def test_scale_compression_keeps_contact_and_shape(model: ForceModel) -> None:
    scaled = scale_compression(model, 0.5)
    base = contact_level(model)
    assert contact_level(scaled) == pytest.approx(base, abs=0.3)
    for old, new in zip(model.pauses, scaled.pauses, strict=True):
        if old.peak_force_n > 15.0:
            assert new.peak_force_n - base == pytest.approx(0.5 * (old.peak_force_n - base), rel=0.1)
    with pytest.raises(ValueError, match="factor"):
        scale_compression(model, float("nan"))


def test_with_endpoints_moves_start_and_end(model: ForceModel) -> None:
    shaped = with_endpoints(model, start_force_n=3.0, end_force_n=2.0)
    mean, _ = shaped.predict_along_reference([0.0, shaped.duration_s])
    np.testing.assert_allclose(mean, [3.0, 2.0], atol=0.15)
    middle = np.linspace(0.3 * model.duration_s, 0.7 * model.duration_s, 50)
    np.testing.assert_allclose(
        shaped.predict_along_reference(middle)[0], model.predict_along_reference(middle)[0], atol=0.2
    )
    with pytest.raises(ValueError, match="start_force_n"):
        with_endpoints(model)


def test_every_input_kind_trains(compression_demos) -> None:
    grid = SearchGrid(length_scales=(0.08,), lams=(1e-2,), n_components=(6,), lam_cs=(10.0,))
    for kind in ("phase", "arclength", "position"):
        m = train_force_model(compression_demos[:3], input_kind=kind, grid=grid)
        t = np.linspace(0, m.duration_s, 20)
        mean, var = m.predict_along_reference(t)
        assert np.all(np.isfinite(mean))
        assert np.all(var > 0)
        assert m.input_kind == kind
        s, d = m.reference_state(t)
        one = [m.predict_mean_one(float(a), float(b), float(c)) for a, b, c in zip(t, s, d, strict=True)]
        np.testing.assert_allclose(one, mean, atol=1e-10)
    with pytest.raises(ValueError, match="unknown KMP input"):
        train_force_model(compression_demos[:3], input_kind="velocity")
    with pytest.raises(ValueError, match="at least 2 demonstrations"):
        train_force_model(compression_demos[:1])


def test_still_segments_keep_runs_of_at_least_the_minimum() -> None:
    from sonorepro.learning.pipeline import still_segments

    t = np.arange(20) * 0.1
    # Still (dwell > 0) at samples 3..5 (a 0.3 s pause from sample 2) and 9..16 (0.8 s from sample 8).
    still = np.zeros(20, dtype=bool)
    still[3:6] = still[9:17] = True
    dwell = np.where(still, 0.1, 0.0)
    assert still_segments(t, dwell, 0.5) == [(9, 17)]
    assert still_segments(t, dwell, 0.25) == [(3, 6), (9, 17)]


def _slide_with_stops(seed: int, stops: tuple[tuple[float, float], ...]) -> Demonstration:
    """A 14 s plain slide at 6 N whose hand stands still over ``stops`` (s since contact start)."""
    rate = 100.0
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 14.0, 1.0 / rate)
    force = 6.0 * np.clip(t / 0.2, 0.0, 1.0) * np.clip((14.0 - t) / 0.2, 0.0, 1.0) + rng.normal(0.0, 0.05, t.size)
    moving = np.ones(t.size)
    for a, b in stops:
        moving[(t >= a) & (t < b)] = 0.0
    return line_demonstration(seed, t, force, 0.008 * moving)


def test_the_time_line_starts_at_contact_when_the_reference_stands_still_at_touchdown() -> None:
    """Three takes stand still at touchdown and mid-scan, one only later: the reference's first stand-still pairs
    with that take's first stop, and the time line must still begin at contact start, with the contact force."""
    takes = [_slide_with_stops(k, ((0.0, 1.5), (7.0, 8.0))) for k in range(3)]
    takes.append(_slide_with_stops(3, ((3.0, 4.0), (10.0, 11.0))))
    model = train_force_model(takes, grid=SMALL_GRID, input_kind="phase")
    assert model.reference_t_s[0] == 0.0
    early, _ = model.predict_along_reference(np.array([0.3, 0.6, 0.9]))
    assert np.all(early > 4.0), early
