"""Which KMP input predicts held-out demonstrations best (DESIGN.md pipeline point 6).

Protocol (the paper's: train on half, predict the other half, then swap): for each input kind, train on 5
demonstrations and predict the other 5, two ways:

- ``own state``: each held-out demonstration's force predicted from its own scan state (time since contact start,
  arc length registered to the model's pauses, dwell), i.e. what the model says when the probe does what that
  demonstration did;
- ``equal time``: the model following its reference scan, compared with the demonstration at equal time since
  contact start (what ``sonorepro evaluate`` reports);

beside the best constant force (the training mean). Run: ``.venv/bin/python benchmarks/input_choice.py
[--source sim|synthetic|both]``. Prints one table per data set; the figures are in docs/LEARNING.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _learning_demos import demo_paths, simulator_available


def _own_state_rmse(model, demos) -> list[float]:
    from sonorepro.learning import prepare, registered_arclength

    out = []
    for demo in demos:
        p = prepare(demo)
        # In the model's metres with the take's pauses on the model's, as the robot's path is (control.reference).
        s = registered_arclength(p.arclength_m, p.dwell_s, model.reference_arclength_m, model.reference_dwell_s)
        mean, _ = model.predict(p.t_s, s, p.dwell_s)
        out.append(float(np.sqrt(np.mean((mean - p.force) ** 2))))
    return out


def measure(source: str, scenario: str, seed: int) -> None:
    from sonorepro.learning import INPUT_KINDS, evaluate_model, load_demonstration, train_force_model

    with tempfile.TemporaryDirectory() as tmp:
        demos = [load_demonstration(p) for p in demo_paths(source, scenario, 10, Path(tmp), seed=seed)]
    halves = (demos[:5], demos[5:])
    print(f"\n{source} {scenario} scans, 10 demonstrations (seed {seed}), train on 5 / predict 5, both ways:")
    print(f"  {'input':<16} {'own state RMSE (N)':>19} {'equal time RMSE (N)':>20} {'constant (N)':>13} {'CV (N)':>7}")
    for kind in INPUT_KINDS:
        own, timed, const, cv = [], [], [], []
        for train, test in (halves, halves[::-1]):
            model = train_force_model(train, input_kind=kind)
            own += _own_state_rmse(model, test)
            result = evaluate_model(model, test)
            timed += result.rmse_per_demo
            const.append(result.constant_rmse_mean)
            cv.append(model.provenance["cv_rmse_n"])
        print(
            f"  {kind:<16} {np.mean(own):>10.2f} ± {np.std(own):<6.2f} {np.mean(timed):>11.2f} ± {np.std(timed):<6.2f}"
            f" {np.mean(const):>13.2f} {np.mean(cv):>7.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--source", choices=("sim", "synthetic", "both"), default="both")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sources = ["synthetic", "sim"] if args.source == "both" else [args.source]
    for source in sources:
        if source == "sim" and not simulator_available():
            print("simulator not installed: skipping the sim data sets")
            continue
        for scenario in ("compression", "standard"):
            measure(source, scenario, args.seed)


if __name__ == "__main__":
    main()
