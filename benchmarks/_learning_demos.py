"""Demonstration sets for the learning benchmarks: the simulator's sonographer when it is installed, the synthetic
CoLeCT takes of tests/learning/conftest.py, or those takes processed as the seed paper's files are."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("sim", "synthetic", "processed")


def synthetic_module():
    """tests/learning/conftest.py loaded as a module (its take generator)."""
    spec = importlib.util.spec_from_file_location("learning_synthetic", ROOT / "tests" / "learning" / "conftest.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def simulator_available() -> bool:
    try:
        import sonorepro.hardware.simulator.sonographer  # noqa: F401
    except ImportError:
        return False
    return True


def demo_paths(source: str, scenario: str, n: int, out: Path, seed: int, images: bool = False) -> list[Path]:
    """Write ``n`` demonstrations of ``scenario`` ("compression" or "standard") from ``source`` (one of
    ``SOURCES``) into ``out``, the simulator's with ultrasound images when ``images``; returns their paths."""
    if source == "sim":
        from sonorepro.hardware.simulator.patients import patient_preset
        from sonorepro.recording.sim_demonstrations import record_demonstrations

        preset = "phantom-c" if scenario == "compression" else "phantom-b"
        return list(record_demonstrations(scenario, patient_preset(preset), n, out, seed=seed, images=images))
    compressions = 3 if scenario == "compression" else 0
    # A real hand keeps sliding while it presses, at 5-70 % of its sliding speed (DESIGN.md, Real hands).
    raw = synthetic_module().make_demo_set(
        out / "raw", n, seed=seed, compressions=compressions, duration_s=20.0, press_speed_ratio=(0.05, 0.7)
    )
    return raw if source == "synthetic" else processed_like_the_seed(raw, out / "processed")


def processed_like_the_seed(paths: list[Path], out: Path) -> list[Path]:
    """CoLeCT CSV copies of ``paths`` on one time line, as the seed paper's processed demonstrations are.

    The takes are Soft-DTW aligned to their medoid on the features training aligns on (force and progress), and
    each row's time since contact is moved to the medoid's time it matches, on the file's 1 ms clock; rows the
    alignment folds onto one moment repeat that time stamp, as the seed's files do. Before contact and after it,
    rows keep their own spacing. Only the time column changes.
    """
    from sonorepro.learning import load_demonstration
    from sonorepro.learning.preprocessing import contact_interval, lowpass, prepare
    from sonorepro.learning.softdtw import align_set

    rate_hz = 50.0
    prepared = [prepare(load_demonstration(p), rate_hz=rate_hz) for p in paths]
    scale = float(np.std(np.concatenate([p.force for p in prepared])))
    features = [np.c_[p.force / scale, p.arclength_m / max(float(p.arclength_m[-1]), 1e-3)] for p in prepared]
    ref, positions = align_set(features, gamma=0.1)
    reference_t = prepared[ref].t_s
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for path, position in zip(paths, positions, strict=True):
        header = path.read_text().splitlines()[0]
        rows = np.loadtxt(path, delimiter=",", skiprows=1)
        t = rows[:, 0] - rows[0, 0]
        force = lowpass(-rows[:, 10], 1000.0, 5.0)
        lo, _ = contact_interval(force)
        since = t - t[lo]
        take_t, first = np.unique(position / rate_hz, return_index=True)
        moved = np.interp(since, take_t, reference_t[first])
        moved = np.where(since < 0, since, np.where(since > take_t[-1], reference_t[-1] + since - take_t[-1], moved))
        rows[:, 0] = rows[0, 0] + 10.0 + np.round(moved, 3)
        target = out / path.name
        np.savetxt(target, rows, delimiter=",", header=header, comments="", fmt=["%.6f"] + ["%.9g"] * 13)
        written.append(target)
    return written
