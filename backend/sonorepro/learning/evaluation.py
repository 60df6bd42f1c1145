"""How well a force model reproduces validation demonstrations (the ``sonorepro evaluate`` figures)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sonorepro.learning.demonstration import Demonstration
from sonorepro.learning.model import ForceModel
from sonorepro.learning.preprocessing import prepare


@dataclass(frozen=True)
class Evaluation:
    """RMSE (N) of the model and of the best constant force against each validation demonstration.

    Each is compared at equal time since contact start over the common span of the model's reference scan and the
    demonstration; the model is evaluated along its reference (the state the robot would follow).
    """

    rmse_mean: float
    rmse_std: float
    rmse_per_demo: list[float]
    constant_force_n: float
    constant_rmse_mean: float


def evaluate_model(model: ForceModel, validation: Sequence[Demonstration]) -> Evaluation:
    """Evaluate ``model`` on ``validation`` demonstrations (at least one); see ``Evaluation``."""
    if not validation:
        raise ValueError("need at least one validation demonstration")
    constant = float(model.provenance.get("training_mean_force_n", np.nan))
    if not np.isfinite(constant):
        raise ValueError("the model's provenance lacks training_mean_force_n; re-train it with this library")
    rmse, rmse_const = [], []
    for demo in validation:
        p = prepare(demo, rate_hz=float(model.provenance.get("hyperparameters", {}).get("rate_hz", 50.0)))
        keep = p.t_s <= model.duration_s
        mean, _ = model.predict_along_reference(p.t_s[keep])
        rmse.append(float(np.sqrt(np.mean((mean - p.force[keep]) ** 2))))
        rmse_const.append(float(np.sqrt(np.mean((constant - p.force[keep]) ** 2))))
    return Evaluation(
        rmse_mean=float(np.mean(rmse)),
        rmse_std=float(np.std(rmse)),
        rmse_per_demo=rmse,
        constant_force_n=constant,
        constant_rmse_mean=float(np.mean(rmse_const)),
    )
