"""``sonorepro replay`` end to end on the simulator: a model trained on small synthetic CoLeCT takes, a replay,
and the one JSON object it prints; and the clear errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sonorepro.cli.main import main
from sonorepro.control.reference import demonstrated_speed
from sonorepro.learning.demonstration import load_demonstration
from sonorepro.learning.model import ForceModel
from sonorepro.learning.pipeline import SearchGrid, train_force_model

HEADER = "timestamp,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w,force_x,force_y,force_z,torque_x,torque_y,torque_z"
REQUIRED = {
    "force_rmse_mean",
    "force_rmse_std",
    "demo_spread_rmse",
    "psnr",
    "zncc",
    "ssim",
    "max_force",
    "safety_events",
    "compression_sites",
}


def _colect_take(path: Path, level_n: float, length_m: float, seed: int) -> Path:
    """A CoLeCT CSV of a hand slide at ``level_n`` over ``length_m`` in 3 s, with free air before and after."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 4.0, 0.005)
    touching = (t > 0.5) & (t < 3.5)
    progress = np.clip((t - 0.5) / 3.0, 0.0, 1.0)
    force = np.where(touching, level_n + 0.3 * np.sin(2 * np.pi * t / 3.0), 0.0) + rng.normal(0.0, 0.05, t.size)
    rows = []
    for i, ti in enumerate(t):
        tracked = i % 10 != 0  # the recorder's untracked rows: pose columns all zero
        pose = [length_m * progress[i], 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] if tracked else [0.0] * 7
        rows.append([ti, *pose, 0.0, 0.0, -force[i], 0.0, 0.0, 0.0])
    path.write_text(HEADER + "\n" + "\n".join(",".join(f"{v:.6f}" for v in row) for row in rows) + "\n")
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, list[Path]]:
    folder = tmp_path_factory.mktemp("replay")
    takes = [_colect_take(folder / f"take{i}.csv", 6.0 + 0.3 * i, 0.03, i) for i in range(4)]
    grid = SearchGrid(length_scales=(0.08,), lams=(1e-2,), n_components=(4,), lam_cs=(10.0,))
    model = train_force_model([load_demonstration(p) for p in takes[::2]], grid=grid)
    model.save(folder / "model")
    return folder / "model", takes[1::2]


def test_replay_prints_one_json_object_with_the_metrics(trained, tmp_path, capsys) -> None:
    model, validation = trained
    out = tmp_path / "scan.mcap"
    code = main(
        [
            "replay",
            str(model),
            "--patient",
            "phantom-c",
            "--controller",
            "constant:6",
            "--validate",
            *map(str, validation),
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out.strip().splitlines()
    assert code == 0
    assert len(printed) == 1
    report = json.loads(printed[0])
    assert report.keys() >= REQUIRED
    assert report["status"] == "completed"
    assert report["safety_events"] == []
    # The default pace is the demonstrations' own, and the report says so and which speed that was.
    assert report["speed"] == "model"
    assert report["speed_mm_s"] == pytest.approx(demonstrated_speed(ForceModel.load(model)) * 1e3)
    # 6 N against takes at 6.3 and 6.9 N (sine ±0.3 N, a step at contact the robot's approach cannot copy): the
    # take closer to 6 N scores better, and both within the level offsets plus the contact transient.
    near, far = report["force_rmse_per_demo"]
    assert near < far
    assert 0.3 < near < far < 2.0
    assert 5.0 < report["max_force"] < 9.0
    assert out.is_file()


def test_replay_refuses_bad_input_with_a_message(trained, tmp_path, capsys) -> None:
    model, _ = trained
    assert (
        main(["replay", str(model), "--patient", "phantom-c", "--controller", "pid", "--out", str(tmp_path / "a.mcap")])
        == 2
    )
    assert "expected 'kmp', 'constant:N' or 'step:BASE:PEAK'" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "none"), "--patient", "phantom-c", "--out", str(tmp_path / "b.mcap")]) == 2
    assert "file not found" in capsys.readouterr().err
    existing = tmp_path / "c.mcap"
    existing.write_bytes(b"")
    assert main(["replay", str(model), "--patient", "phantom-c", "--out", str(existing)]) == 2
    assert "exists" in capsys.readouterr().err
    assert not (tmp_path / "a.mcap").exists()
