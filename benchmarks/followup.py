"""Benchmark: issue 4's "Shown by" for follow-up scans, on the simulator, end to end through ``sonorepro replay``.

The simulated sonographer records ``--takes`` takes per scenario on phantom-c (seed fixed); a force model is
trained on the even takes and every replay is validated against the odd ones, as the paper does. Parts:

(a) ``standard``: KMP, KMP with ``--variance-softening``, constant 3/6/9/12 N.
(b) ``compression``: KMP, KMP with variance softening, the step baselines 5:10, 5:15, 5:20, 5:25, and the
    constants 3/6/9/12 N (the best of them is the paper's "best constant"). Judged by the aligned RMSE: the takes
    reach the site seconds apart, so the equal-time figure (printed beside it) measures their timing.
(c) The paper's 20 N cap: the compression model through ``sonorepro.learning.cap_force(model, 20)``, replayed:
    its largest target and measured force, the correlation of its target profile with the uncapped replay's over
    the scan, and the contact force level of both.
(d) A 20 mm thrombus centred where the replay compresses (the ground-truth site of the model's reference take, mm
    from that take's touch-down: a replay is laid from the scan line's start, so its press falls there),
    replayed with images over ``--thrombus-seeds``, and healthy replays over ``--healthy-seeds``: the
    ``compression_sites`` verdicts.
(e) The compression model trained on each of ``AUTO_INPUT_KINDS`` and replayed: the one ``auto`` chose must
    replay best by the aligned force RMSE, the figure it chose by (issue 13).

Each part prints one table (force RMSE at equal time and aligned) and the pass/fail of its criteria.

    .venv/bin/python benchmarks/followup.py [--parts abcde] [--takes 6] [--seed 0] [--thrombus-seeds 0,1,2]
        [--healthy-seeds 0,1,2] [--cache DIR] [--keep]

Demonstrations are cached under ``--cache`` (default: the system temp folder, ``sonorepro-followup/``), one folder
per (scenario, images, seed, takes, hand), so a second run only trains and replays (about 4 min on 2 loaded cores; the
first run adds about 3 min of recording). Parts a-c use takes without images; (d) validates against takes with
images (the replays themselves always record images: ``sonorepro replay`` runs the simulated ultrasound).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

PATIENT = "phantom-c"
CONSTANTS_N = (3.0, 6.0, 9.0, 12.0)
STEPS = ("step:5:10", "step:5:15", "step:5:20", "step:5:25")
CAP_N = 20.0
THROMBUS_LENGTH_MM = 20.0
VARIANCE_GAIN = 1.0
# Criteria of issue 4 and the tolerances this benchmark reads "shape kept" with.
STANDARD_ABS_N = 0.6
STANDARD_REL = 0.2
SHAPE_MIN_CORRELATION = 0.95
CONTACT_LEVEL_TOL_N = 0.5
GRID_HZ = 50.0
# The report's verdict of a site (metrics.verdicts), as the tables spell it.
VERDICT_WORDS = {"compressible": "C", "not_compressible": "NC", "not_assessable": "n/a"}


@dataclass(frozen=True)
class Replay:
    """One replay's label, report (``sonorepro replay``'s JSON object) and wall time (s)."""

    label: str
    report: dict[str, Any]
    wall_s: float


class Bench:
    """Demonstration cache, trained models and the replays of one run (recordings in a scratch folder)."""

    def __init__(self, cache: Path, takes: int, seed: int) -> None:
        self.cache = cache
        self.takes = takes
        self.seed = seed
        cache.mkdir(parents=True, exist_ok=True)
        self.scratch = Path(tempfile.mkdtemp(prefix="run-", dir=cache))
        self._count = 0

    def demos(self, scenario: str, *, images: bool) -> list[Path]:
        """The cached takes of ``scenario`` (recorded on first use, into a folder renamed when complete)."""
        from sonorepro.hardware.simulator import patient_preset
        from sonorepro.hardware.simulator.sonographer import HandStyle
        from sonorepro.recording.sim_demonstrations import record_demonstrations

        kind = "images" if images else "noimages"
        # Keyed by the hand too: takes cached from the old still hand must not stand in for the moving one.
        folder = self.cache / "demos" / f"{scenario}-{PATIENT}-{kind}-s{self.seed}-n{self.takes}-{HandStyle.MOVING}"
        paths = sorted(folder.glob("*.mcap"))
        if len(paths) == self.takes and not list(folder.glob("*.partial")):
            return paths
        building = folder.with_name(folder.name + ".building")
        shutil.rmtree(building, ignore_errors=True)
        shutil.rmtree(folder, ignore_errors=True)
        record_demonstrations(scenario, patient_preset(PATIENT), self.takes, building, seed=self.seed, images=images)
        building.rename(folder)
        return sorted(folder.glob("*.mcap"))

    def train(self, demos: Sequence[Path], name: str) -> Path:
        """Train on ``demos`` (the even takes) and save the model in the scratch folder; returns its path."""
        from sonorepro.learning import load_demonstration, train_force_model

        model = train_force_model([load_demonstration(p) for p in demos])
        return _saved_model(model, self.scratch / f"{name}.npz")

    def replay(self, label: str, model: Path, validate: Sequence[Path], **options: Any) -> Replay:
        """``sonorepro replay`` (its function, in process) with ``options``; the recording goes to scratch."""
        from sonorepro.cli.replay import replay

        self._count += 1
        out = self.scratch / f"scan-{self._count:02d}.mcap"
        start = time.perf_counter()
        report = replay(model, patient=PATIENT, out=out, validate=list(validate), **options)
        return Replay(label, report, time.perf_counter() - start)


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def _verdicts(report: dict[str, Any]) -> str:
    sites = report.get("compression_sites") or []
    if not sites:
        return "-"
    words = []
    for s in sites:
        verdict = VERDICT_WORDS.get(s["verdict"], s["verdict"])
        comp = _fmt(s["compressibility"])
        words.append(f"{s['at_mm']:.0f}mm {verdict} ({comp})")
    return "; ".join(words)


def print_table(title: str, rows: Sequence[Replay]) -> None:
    """One table: force RMSE, demo spread, max force, image scores, compression verdicts, status per replay."""
    print(f"\n## {title}\n")
    print(
        "| replay | force_rmse_mean ± std (N) | aligned (N) | demo_spread_rmse (N) | max_force (N) | psnr (dB) | zncc "
        "| ssim | compression_sites (verdict: C compressible, NC not, n/a not assessable) | status | wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        r = row.report
        rmse = f"{_fmt(r['force_rmse_mean'])} ± {_fmt(r['force_rmse_std'])}"
        aligned = f"{_fmt(r.get('force_aligned_rmse_mean'))} ± {_fmt(r.get('force_aligned_rmse_std'))}"
        print(
            f"| {row.label} | {rmse} | {aligned} | {_fmt(r['demo_spread_rmse'])} | {_fmt(r['max_force'])} "
            f"| {_fmt(r['psnr'])} "
            f"| {_fmt(r['zncc'], 3)} | {_fmt(r['ssim'], 3)} | {_verdicts(r)} | {r['status']} | {row.wall_s:.0f} |"
        )


def criterion(name: str, passed: bool, detail: str) -> bool:
    """Print one criterion's verdict; returns ``passed``."""
    print(f"- {'PASS' if passed else 'FAIL'}: {name} ({detail})")
    return passed


def _rmse(row: Replay, key: str = "force_rmse_mean") -> float:
    value = row.report.get(key)
    return math.inf if value is None else float(value)


def _aligned(row: Replay) -> float:
    return _rmse(row, "force_aligned_rmse_mean")


def _best(rows: Sequence[Replay]) -> Replay:
    return min(rows, key=_rmse)


def press_peaks(sources: Sequence[Path | Replay]) -> str:
    """When each recording's compressions peak, s after its contact start (its force as the metrics find them)."""
    from sonorepro.metrics.phases import find_compressions
    from sonorepro.metrics.sources import as_force_trace
    from sonorepro.metrics.trace import since_contact
    from sonorepro.recording import read_recording

    peaks = []
    for source in sources:
        path = Path(source.report["recording"]) if isinstance(source, Replay) else source
        _, _, found = find_compressions(since_contact(as_force_trace(read_recording(path))))
        peaks.append("/".join(f"{c.peak_s:.1f}" for c in found) or "none")
    return ", ".join(peaks)


def _target_on_grid(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The recorded target force (N) and time since the scan's first control row (s) on a 50 Hz grid."""
    from sonorepro.recording import read_recording

    control = read_recording(path).control
    t = (np.asarray(control.t_ns, dtype=np.int64) - int(control.t_ns[0])) * 1e-9
    grid = np.arange(0.0, float(t[-1]), 1.0 / GRID_HZ)
    return grid, np.interp(grid, t, np.asarray(control.target_force, dtype=float))


def target_shape(capped: Path, uncapped: Path) -> tuple[float, float, float]:
    """Max capped target (N), and the correlation of the capped target profile with the uncapped one and with the
    uncapped one clipped at the cap, over the time both scans share."""
    t_c, f_c = _target_on_grid(capped)
    t_u, f_u = _target_on_grid(uncapped)
    n = min(t_c.size, t_u.size)
    f_c, f_u = f_c[:n], f_u[:n]
    return (
        float(f_c.max()),
        float(np.corrcoef(f_c, f_u)[0, 1]),
        float(np.corrcoef(f_c, np.minimum(f_u, CAP_N))[0, 1]),
    )


def _contact_level(row: Replay) -> float:
    phases = row.report.get("phases") or {}
    level = phases.get("contact_level_n")
    return math.nan if level is None else float(level)


def part_standard(bench: Bench) -> list[bool]:
    demos = bench.demos("standard", images=False)
    model = bench.train(demos[::2], "standard-model")
    val = demos[1::2]
    rows = [
        bench.replay("kmp", model, val, controller="kmp"),
        bench.replay(
            f"kmp + variance {VARIANCE_GAIN:g}", model, val, controller="kmp", variance_softening=VARIANCE_GAIN
        ),
    ]
    constants = [bench.replay(f"constant:{c:g}", model, val, controller=f"constant:{c:g}") for c in CONSTANTS_N]
    print_table(
        f"(a) standard on {PATIENT}: train takes {_takes(demos[::2])}, validate {_takes(val)}", rows + constants
    )
    kmp, best_constant = rows[0], _best(constants)
    spread = float(rows[0].report["demo_spread_rmse"])
    rmse = _rmse(kmp)
    bound = max(STANDARD_ABS_N, (1.0 + STANDARD_REL) * spread)
    return [
        criterion(
            f"standard: KMP RMSE <= {STANDARD_ABS_N} N or within {STANDARD_REL:.0%} of demo_spread",
            rmse <= bound,
            f"{rmse:.2f} N against max({STANDARD_ABS_N}, {1 + STANDARD_REL:.1f} x {spread:.2f}) = {bound:.2f} N",
        ),
        criterion(
            "standard: KMP RMSE below the best constant",
            rmse < _rmse(best_constant),
            f"{rmse:.2f} N against {best_constant.label} {_rmse(best_constant):.2f} N",
        ),
    ]


def _takes(paths: Sequence[Path]) -> str:
    return ",".join(p.stem.rsplit("-", 1)[-1] for p in paths)


def part_compression(bench: Bench) -> tuple[list[bool], Path, Replay]:
    demos = bench.demos("compression", images=False)
    model = bench.train(demos[::2], "compression-model")
    val = demos[1::2]
    rows = [
        bench.replay("kmp", model, val, controller="kmp"),
        bench.replay(
            f"kmp + variance {VARIANCE_GAIN:g}", model, val, controller="kmp", variance_softening=VARIANCE_GAIN
        ),
    ]
    steps = [bench.replay(spec, model, val, controller=spec) for spec in STEPS]
    constants = [bench.replay(f"constant:{c:g}", model, val, controller=f"constant:{c:g}") for c in CONSTANTS_N]
    print_table(
        f"(b) compression on {PATIENT}: train takes {_takes(demos[::2])}, validate {_takes(val)}",
        rows + steps + constants,
    )
    kmp, softened, best_step, best_constant = rows[0], rows[1], _best(steps), _best(constants)
    baselines = steps + constants
    best_aligned = min(baselines, key=_aligned)
    verdicts = [
        criterion(
            "compression: KMP below every constant and step baseline by the aligned RMSE (paper Table II)",
            _aligned(kmp) < _aligned(best_aligned),
            f"{_aligned(kmp):.2f} N against the best baseline {best_aligned.label} {_aligned(best_aligned):.2f} N",
        ),
    ]
    # Equal time is printed, not judged: these takes reach the site seconds apart, so at equal time a sharp press
    # loses to a hedge whatever it learned; the paper's figures come from takes aligned to one time line.
    print(
        f"- (equal time, not judged) KMP {_rmse(kmp):.2f} N, {softened.label} {_rmse(softened):.2f} N; best step "
        f"{best_step.label} {_rmse(best_step):.2f} N; best constant {best_constant.label} {_rmse(best_constant):.2f} N;"
        f" presses peak {press_peaks(val)} s after contact in the validation takes, {press_peaks([kmp])} s in the"
        " KMP replay"
    )
    print(
        "- (for reference) aligned RMSE of the steps, lowest to highest: "
        + ", ".join(f"{r.label} {_aligned(r):.2f} N" for r in steps)
    )
    return verdicts, model, kmp


def part_input(bench: Bench, auto_model: Path) -> list[bool]:
    """(e) The input ``auto`` chose replays best: the compression model trained on each candidate input, replayed."""
    from sonorepro.learning import AUTO_INPUT_KINDS, load_demonstration, train_force_model
    from sonorepro.learning.model import ForceModel

    demos = bench.demos("compression", images=False)
    train, val = [load_demonstration(p) for p in demos[::2]], demos[1::2]
    chosen = ForceModel.load(auto_model).input_kind
    rows = {}
    for kind in AUTO_INPUT_KINDS:
        path = _saved_model(train_force_model(train, input_kind=kind), bench.scratch / f"compression-{kind}.npz")
        rows[kind] = bench.replay(f"kmp, input {kind}", path, val, controller="kmp")
    print_table(f"(e) each candidate input replayed ({PATIENT}); auto chose {chosen}", list(rows.values()))
    best = min(rows, key=lambda k: _aligned(rows[k]))
    return [
        criterion(
            "input: the input auto chose replays best (aligned RMSE, the figure it chose by)",
            chosen == best,
            ", ".join(f"{k} {_rmse(r):.2f} / {_aligned(r):.2f} N" for k, r in rows.items()) + " (equal time / aligned)",
        )
    ]


def part_cap(bench: Bench, model: Path, uncapped: Replay) -> list[bool]:
    from sonorepro.learning import cap_force
    from sonorepro.learning.model import ForceModel

    capped_model = _saved_model(cap_force(ForceModel.load(model), CAP_N), bench.scratch / "compression-capped.npz")
    val = bench.demos("compression", images=False)[1::2]
    capped = bench.replay(f"kmp capped {CAP_N:g} N", capped_model, val, controller="kmp")
    print_table(f"(c) the {CAP_N:g} N cap on the compression model ({PATIENT})", [uncapped, capped])
    max_target, corr, corr_clipped = target_shape(Path(capped.report["recording"]), Path(uncapped.report["recording"]))
    level_c, level_u = _contact_level(capped), _contact_level(uncapped)
    print(
        f"\ncapped: max target {max_target:.2f} N, max measured {_fmt(capped.report['max_force'])} N; "
        f"uncapped max measured {_fmt(uncapped.report['max_force'])} N; target correlation capped/uncapped "
        f"{corr:.3f} (against the uncapped clipped at {CAP_N:g} N: {corr_clipped:.3f}); contact level "
        f"{level_c:.2f} N capped, {level_u:.2f} N uncapped"
    )
    return [
        criterion(
            f"cap: max target force <= {CAP_N:g} N, scan completed",
            max_target <= CAP_N + 1e-9 and capped.report["status"] == "completed",
            f"max target {max_target:.2f} N, status {capped.report['status']}",
        ),
        criterion(
            f"cap: shape kept (target correlation >= {SHAPE_MIN_CORRELATION}, contact level within "
            f"{CONTACT_LEVEL_TOL_N} N)",
            corr >= SHAPE_MIN_CORRELATION and abs(level_c - level_u) <= CONTACT_LEVEL_TOL_N,
            f"correlation {corr:.3f}, contact level {level_c:.2f} vs {level_u:.2f} N",
        ),
    ]


def _saved_model(model: Any, path: Path) -> Path:
    """Save ``model`` (a ``ForceModel``) at ``path``; returns the path."""
    model.save(path)
    return path


def replay_site_mm(model_path: Path, train: Sequence[Path]) -> tuple[float, float, float]:
    """Where a replay of the model presses, mm from the scan line's start (the replay touches down there): the
    ground-truth site of the model's reference take minus that take's touch-down point. Also that raw site (mm along
    the scan line) and the model's own press (its pause with the largest force, mm along its reference), as a check."""
    from sonorepro.learning.model import ForceModel
    from sonorepro.recording import read_recording

    model = ForceModel.load(model_path)
    reference = train[int(model.provenance["reference_demo"])]
    truth = json.loads(read_recording(reference).metadata["sim_ground_truth"])
    site = float(truth["compression_sites_mm"][0])
    # The press is the pause with the largest force (the hand also stands still at the start and the end).
    press = max(model.pauses, key=lambda p: p.peak_force_n, default=None)
    pause_mm = math.nan if press is None else press.at_m * 1e3
    return site - float(truth["scan_start_mm"]), site, pause_mm


def _site_verdicts(row: Replay, near_mm: float) -> list[str]:
    """The report's verdicts of the sites within half a thrombus length of ``near_mm``."""
    sites = row.report.get("compression_sites") or []
    return [s["verdict"] for s in sites if abs(float(s["at_mm"]) - near_mm) <= THROMBUS_LENGTH_MM / 2]


def part_thrombus(bench: Bench, model: Path, thrombus_seeds: Sequence[int], healthy_seeds: Sequence[int]) -> list[bool]:
    train = bench.demos("compression", images=False)[::2]
    val = bench.demos("compression", images=True)[1::2]
    site_mm, raw_mm, pause_mm = replay_site_mm(model, train)
    print(
        f"\n(the model's reference take compresses at {raw_mm:.1f} mm along the scan line, {site_mm:.1f} mm after its "
        f"touch-down; the model's press pause is at {pause_mm:.1f} mm: thrombus centred at {site_mm:.1f} mm, "
        f"{THROMBUS_LENGTH_MM:g} mm long)"
    )
    sick = [
        bench.replay(
            f"thrombus, seed {s}", model, val, controller="kmp", thrombus=(site_mm, THROMBUS_LENGTH_MM), seed=s
        )
        for s in thrombus_seeds
    ]
    healthy = [bench.replay(f"healthy, seed {s}", model, val, controller="kmp", seed=s) for s in healthy_seeds]
    print_table(f"(d) thrombus at the compression site ({PATIENT}, images)", sick + healthy)
    sick_ok = [bool(v) and all(x == "not_compressible" for x in v) for v in (_site_verdicts(r, site_mm) for r in sick)]
    healthy_ok = [bool(v) and all(x == "compressible" for x in v) for v in (_all_verdicts(r) for r in healthy)]
    return [
        criterion(
            "thrombus: the site is reported not compressible in every replay",
            all(sick_ok),
            f"{sum(sick_ok)}/{len(sick_ok)} replays",
        ),
        criterion(
            "thrombus: healthy sites are reported compressible",
            all(healthy_ok),
            f"{sum(healthy_ok)}/{len(healthy_ok)} replays",
        ),
    ]


def _all_verdicts(row: Replay) -> list[str]:
    return [s["verdict"] for s in row.report.get("compression_sites") or []]


def _seeds(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", default="abcde", help="which parts to run (letters a-e; c and e need b)")
    parser.add_argument("--takes", type=int, default=6, help="takes per scenario (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the demonstrations (default 0)")
    parser.add_argument("--thrombus-seeds", type=_seeds, default=[0, 1, 2], help="replay seeds with a thrombus")
    parser.add_argument("--healthy-seeds", type=_seeds, default=[0, 1, 2], help="replay seeds without one")
    parser.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "sonorepro-followup")
    parser.add_argument("--keep", action="store_true", help="keep the scan recordings (printed folder)")
    args = parser.parse_args(argv)
    if args.takes < 2:
        parser.error("--takes must be at least 2 (train on the even takes, validate on the odd ones)")
    if ("c" in args.parts or "e" in args.parts) and "b" not in args.parts:
        parser.error("parts c and e compare with part b's model and replay: include b")

    bench = Bench(args.cache, args.takes, args.seed)
    started = time.perf_counter()
    verdicts: list[bool] = []
    try:
        if "a" in args.parts:
            verdicts += part_standard(bench)
        if "b" in args.parts:
            found, model, kmp = part_compression(bench)
            verdicts += found
            if "c" in args.parts:
                verdicts += part_cap(bench, model, kmp)
            if "d" in args.parts:
                verdicts += part_thrombus(bench, model, args.thrombus_seeds, args.healthy_seeds)
            if "e" in args.parts:
                verdicts += part_input(bench, model)
        elif "d" in args.parts:
            model = bench.train(bench.demos("compression", images=False)[::2], "compression-model")
            verdicts += part_thrombus(bench, model, args.thrombus_seeds, args.healthy_seeds)
    finally:
        if args.keep:
            print(f"\nscan recordings in {bench.scratch}")
        else:
            shutil.rmtree(bench.scratch, ignore_errors=True)
    print(f"\n{sum(verdicts)}/{len(verdicts)} criteria passed; {time.perf_counter() - started:.0f} s wall")
    return 0 if all(verdicts) else 1


if __name__ == "__main__":
    raise SystemExit(main())
