"""Which KMP input replays held-out demonstrations best, and what ``auto`` chooses (DESIGN.md pipeline point 6).

Protocol (the paper's: train on half, predict the other half, then swap): for each input kind and for ``auto``,
train on 5 demonstrations and compare the model following its reference (what the robot does) with each of the
other 5, two ways (``sonorepro evaluate``'s figures):

- ``equal time``: at equal time since contact start;
- ``aligned``: DTW within a band of 10 % of the take's duration (``aligned_rmse``), so pace is not punished;

beside the best constant force (the training mean) and the cross-validated error the training chose by. The
simulator's and the synthetic takes come from a hand that keeps sliding while it presses, as real hands do;
``processed`` are the synthetic takes put on one time line as the seed paper's processed files are (the held-out
real sets are such files), read through the importer. Under the processed compression table, issue 13's goal
for the held-out real sets read on those takes: ``auto`` within 25 % (or 0.25 N) of phase and under half the
constant's error (at the takes' own pace the equal-time figure measures their timing, so it is not read there).

    .venv/bin/python benchmarks/input_choice.py [--source sim|synthetic|processed|all] [--seed 0]

Prints one table per data set; docs/LEARNING.md shows the current figures, benchmarks/RESULTS.md their history.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _learning_demos import SOURCES, demo_paths, simulator_available


def measure(source: str, scenario: str, seed: int) -> None:
    """Print the table of one data set (and, for processed compression takes, the goal read on it)."""
    from sonorepro.learning import INPUT_KINDS, evaluate_model, load_demonstration, train_force_model

    with tempfile.TemporaryDirectory() as tmp:
        demos = [load_demonstration(p) for p in demo_paths(source, scenario, 10, Path(tmp), seed=seed)]
    halves = (demos[:5], demos[5:])
    print(f"\n{source} {scenario} scans, 10 demonstrations (seed {seed}), train on 5 / validate on 5, both ways:")
    header = f"  {'input':<16} {'equal time (N)':>15} {'aligned (N)':>14} {'constant eq/al (N)':>19} {'CV (N)':>7}"
    print(header + "  chosen")
    means: dict[str, tuple[float, float]] = {}
    constant = (0.0, 0.0)
    for kind in (*INPUT_KINDS, "auto"):
        timed, aligned, const, const_aligned, cv, chosen = [], [], [], [], [], Counter()
        for train, test in (halves, halves[::-1]):
            model = train_force_model(train, input_kind=kind)
            result = evaluate_model(model, test)
            timed += result.rmse_per_demo
            aligned += result.aligned_rmse_per_demo
            const.append(result.constant_rmse_mean)
            const_aligned.append(result.constant_aligned_rmse_mean)
            cv.append(model.provenance["cv_rmse_n"])
            chosen[model.input_kind] += 1
        picks = ", ".join(f"{k} x{n}" for k, n in chosen.items()) if kind == "auto" else ""
        means[kind] = (float(np.mean(timed)), float(np.mean(aligned)))
        constant = (float(np.mean(const)), float(np.mean(const_aligned)))
        print(
            f"  {kind:<16} {np.mean(timed):>7.2f} ± {np.std(timed):<5.2f} {np.mean(aligned):>6.2f} ± "
            f"{np.std(aligned):<5.2f} {np.mean(const):>9.2f} / {np.mean(const_aligned):<6.2f} {np.mean(cv):>7.2f}  "
            f"{picks}"
        )
    if source == "processed" and scenario == "compression":
        for i, figure in enumerate(("equal time", "aligned")):
            auto, phase, flat = means["auto"][i], means["phase"][i], constant[i]
            near = auto <= max(1.25 * phase, phase + 0.25)
            print(
                f"  goal, {figure}: auto {auto:.2f} N {'within' if near else 'NOT within'} 25 % or 0.25 N of phase "
                f"{phase:.2f} N; {'under' if auto < flat / 2 else 'NOT under'} half the constant's {flat:.2f} N"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--source", choices=(*SOURCES, "all"), default="all")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sources = ["processed", "synthetic", "sim"] if args.source == "all" else [args.source]
    for source in sources:
        if source == "sim" and not simulator_available():
            print("simulator not installed: skipping the sim data sets")
            continue
        for scenario in ("compression", "standard"):
            measure(source, scenario, args.seed)


if __name__ == "__main__":
    main()
