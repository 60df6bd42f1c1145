"""Demonstrations in, trained per-patient force model out (paper Sections III-A to III-B, DESIGN.md steps 1-6).

``train_force_model`` prepares every demonstration, picks the medoid by Soft-DTW distance on a normalised
(force, progress) feature as the reference, times it like the mean take, fits a GMM on the joint
[normalised input, force] data, evaluates GMR at N reference points of the reference and fits a KMP there.

Cross-validation scores what a follow-up scan does: leave one demonstration out, train on the rest, let the model
follow its own reference (as the robot does) and compare the force it asks for with the held-out take's by the
alignment-tolerant RMSE (``aligned_rmse``: DTW within a band of 10 % of the take), so a model is judged by the
force it applies where and how, not by the held-out take's pace. That score chooses the KMP hyperparameters, the
GMM size and, with ``input_kind="auto"`` (the default), the KMP input among ``AUTO_INPUT_KINDS``.

Over 400 lines: one training run, read top to bottom (the takes, one trainer per input kind, the reference it
follows); its numerical parts live in the modules it calls.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sonorepro.learning.aligned_error import aligned_rmse
from sonorepro.learning.demonstration import Demonstration
from sonorepro.learning.errors import DemonstrationError
from sonorepro.learning.gmm import DEFAULT_REG_COVAR, GaussianMixtureParams, fit_gmm, gmr
from sonorepro.learning.inputs import AUTO, AUTO_INPUT_KINDS, DEFAULT_INPUT_KIND, check_input_choice, state_inputs
from sonorepro.learning.kmp import KMP
from sonorepro.learning.model import ForceModel, Pause, library_version
from sonorepro.learning.preprocessing import DEFAULT_RATE_HZ, PreparedDemonstration, dwell_time, prepare
from sonorepro.learning.registration import registered_to
from sonorepro.learning.softdtw import align_to_reference, medoid_index, pairwise_soft_dtw

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
Progress = Callable[[str], None]

#: Soft-DTW smoothing on the normalised (force, progress) feature; the paper's 2.5 was on raw units.
ALIGN_GAMMA = 0.1
#: Alignment and cross-validation scores run on every ALIGN_STEP-th sample (25 Hz at the 50 Hz grid).
ALIGN_STEP = 2
#: GMM training data every GMM_STEP-th sample (25 Hz): the 5 Hz low-passed force hardly changes in 40 ms (every
#: 4th sample was 20 % worse on the simulator's compression scans).
GMM_STEP = 2
#: EM iterations of a fold's GMM, warm-started from the GMM on all demonstrations.
WARM_EM_ITERATIONS = 10
#: A still segment shorter than this (s) is a hesitation, not a pause the robot should copy.
MIN_PAUSE_S = 0.5
#: Smallest dwell normaliser (s): a reference that never stood still must not blow tracker jitter up to unit range.
MIN_DWELL_SCALE_S = 1.0
#: Reference points per second of reference scan, clipped to the paper's N = 30..180.
POINTS_PER_S = 8.0
N_POINTS_RANGE = (30, 180)
#: DTW band of the cross-validation score, as a fraction of the held-out take's duration.
CV_BAND_FRACTION = 0.1


@dataclass(frozen=True)
class SearchGrid:
    """Hyperparameters tried by cross-validation. ``length_scales`` are in normalised input units
    (``sigma_f = 1 / (2 l^2)``); ``lam_c`` is chosen afterwards by held-out Gaussian log-likelihood."""

    # The short length scales and 32 components let time resolve each press of a scan with several (a 0.04-wide
    # kernel on an 18 s scan spans 0.7 s and flattened three presses to half their height).
    length_scales: tuple[float, ...] = (0.01, 0.02, 0.04, 0.08, 0.16, 0.32)
    lams: tuple[float, ...] = (1e-3, 1e-2, 1e-1)
    n_components: tuple[int, ...] = (8, 16, 32)
    lam_cs: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0)


@dataclass(frozen=True)
class _Reference:
    """A reference scan as a model follows it: the medoid ``index``'s path on the mean time line of ``members``.

    ``t_s`` (s since contact start), ``arclength_m`` (m) and ``dwell_s`` (s, recounted on ``t_s`` and saturated at
    ``dwell_limit_s``, the medoid's longest stand-still) per reference sample, shape (r,) each.
    """

    index: int
    t_s: FloatArray
    arclength_m: FloatArray
    dwell_s: FloatArray
    dwell_limit_s: float


def _quiet(_: str) -> None:
    return None


def _alignment_feature(demo: PreparedDemonstration, force_scale: float) -> FloatArray:
    progress = demo.arclength_m / max(float(demo.arclength_m[-1]), 1e-3)
    return np.stack([demo.force / force_scale, progress], axis=1)[::ALIGN_STEP]


class _Demos:
    """What every input kind shares: the prepared demos, Soft-DTW distances, alignments and reference time lines."""

    def __init__(self, prepared: list[PreparedDemonstration]) -> None:
        self.prepared = prepared
        scale = float(np.std(np.concatenate([p.force for p in prepared]))) or 1.0
        #: The GMM sees force / this (N), so every axis has about unit spread (see ``_KindTrainer.gmr_points``).
        self.force_scale = scale
        self.features = [_alignment_feature(p, scale) for p in prepared]
        self.distances = pairwise_soft_dtw(self.features, ALIGN_GAMMA) if len(prepared) > 1 else np.zeros((1, 1))
        self._aligned_time: dict[tuple[int, int], FloatArray] = {}
        self._references: dict[tuple[int, tuple[int, ...]], _Reference] = {}

    def aligned_time(self, demo: int, ref: int) -> FloatArray:
        """For each sample of ``demo``, the reference's own time it is matched to (s), by Soft-DTW alignment."""
        key = (demo, ref)
        if key not in self._aligned_time:
            d, r = self.prepared[demo], self.prepared[ref]
            if demo == ref:
                self._aligned_time[key] = d.t_s
            else:
                # Fractional demo index for each reference sample, inverted to a reference time per demo sample.
                idx = align_to_reference(self.features[demo], self.features[ref], ALIGN_GAMMA) * ALIGN_STEP
                ref_t = r.t_s[::ALIGN_STEP]
                order = np.maximum.accumulate(idx) + np.arange(idx.size) * 1e-9  # strictly increasing for interp
                self._aligned_time[key] = np.interp(np.arange(d.t_s.size), order, ref_t)
        return self._aligned_time[key]

    def reference(self, ref: int, members: Sequence[int]) -> _Reference:
        """The medoid ``ref`` timed like the mean of ``members`` (``mean_timeline``), cached."""
        key = (ref, tuple(members))
        if key not in self._references:
            r = self.prepared[ref]
            timeline = self.mean_timeline(ref, members)
            limit = float(np.max(r.dwell_s))
            dwell = np.minimum(dwell_time(timeline, r.dwell_s > 0), limit)
            self._references[key] = _Reference(ref, timeline, r.arclength_m, dwell, limit)
        return self._references[key]

    def mean_timeline(self, ref: int, members: Sequence[int]) -> FloatArray:
        """The reference's time line (s since contact start, per sample) with its pauses at the members' mean
        pause times and its end at their mean duration.

        Replays are judged against future takes, and the mean timing of the takes is the least-squares timing for
        a take like them; the medoid's own timing presses at one take's moment. Anchors (contact start, every
        pause's start and end, the end) are averaged over the members; between anchors the reference keeps its own
        pace, stretched linearly. A member whose pauses do not pair with the reference's contributes the
        reference's anchors scaled to its own duration.
        """
        r = self.prepared[ref]
        ref_pauses = still_segments(r.t_s, r.dwell_s)
        ref_anchors = _anchors(r.t_s, ref_pauses)
        member_anchors = []
        for k in members:
            d = self.prepared[k]
            pauses = still_segments(d.t_s, d.dwell_s)
            if len(pauses) == len(ref_pauses):
                member_anchors.append(_anchors(d.t_s, pauses))
            else:
                member_anchors.append(ref_anchors * (d.duration_s / r.duration_s))
        mean_anchors = np.maximum.accumulate(np.mean(member_anchors, axis=0))
        keep = _distinct_anchors(ref_anchors)
        return np.asarray(np.interp(r.t_s, ref_anchors[keep], mean_anchors[keep]), dtype=float)


class _KindTrainer:
    """One input kind's view of the demonstrations: its inputs, normaliser and GMR points."""

    def __init__(self, demos: _Demos, kind: str, random_state: int) -> None:
        self.demos = demos
        self.kind = kind
        self.random_state = random_state

    def inputs(self, demo: int, reference: _Reference) -> FloatArray:
        """Raw inputs (n, I) of a member demonstration as a model on ``reference`` sees it.

        Phase: the reference time line's time matched by Soft-DTW. Arc length: registered to the reference's
        pauses (``registration``), with its own dwell saturated at the reference's longest stand-still.
        """
        d = self.demos.prepared[demo]
        r = self.demos.prepared[reference.index]
        if self.kind == "position":
            return d.position[:, :1].copy()
        if self.kind == "phase":
            t = np.interp(self.demos.aligned_time(demo, reference.index), r.t_s, reference.t_s)
            return t[:, None]
        s = registered_to(d, r)
        return state_inputs(self.kind, d.t_s, s, d.dwell_s, dwell_limit_s=reference.dwell_limit_s)

    def along(self, reference: _Reference) -> FloatArray:
        """Raw inputs (r, I) at every sample of ``reference``: what the model is asked while the robot follows it."""
        return state_inputs(self.kind, reference.t_s, reference.arclength_m, reference.dwell_s)

    def normaliser(self, reference: _Reference) -> tuple[FloatArray, FloatArray]:
        """Offset and scale of the raw inputs: unit range over the reference scan.

        Dwell is scaled by its own range (the reference's longest stand-still), not by the scan's duration: with
        one isotropic kernel length scale, a dwell squeezed into a quarter of the unit range made the scale CV
        picks for the slide (arc length) several seconds wide in dwell, too wide for a release that takes one
        second; the KMP then overshot the release to a negative force at the end of the pause.
        """
        r = self.demos.prepared[reference.index]
        length = max(float(reference.arclength_m[-1]), 1e-3)
        if self.kind == "phase":
            return np.zeros(1), np.array([float(reference.t_s[-1])])
        if self.kind == "position":
            return np.zeros(1), np.array([max(float(np.ptp(r.position[:, 0])), 1e-3)])
        if self.kind == "arclength":
            return np.zeros(1), np.array([length])
        return np.zeros(2), np.array([length, max(reference.dwell_limit_s, MIN_DWELL_SCALE_S)])

    def gmr_points(
        self,
        members: Sequence[int],
        reference: _Reference,
        n_components: int,
        init: GaussianMixtureParams | None = None,
    ) -> tuple[tuple[FloatArray, ...], GaussianMixtureParams]:
        """Normalised reference inputs, GMR means/covariances there, offset and scale, from a GMM fitted on the
        members' data (warm-started from ``init`` when given); also returns the GMM."""
        offset, scale = self.normaliser(reference)
        blocks = [np.c_[self.inputs(k, reference), self.demos.prepared[k].force][::GMM_STEP] for k in members]
        data = np.concatenate(blocks)
        data[:, :-1] = (data[:, :-1] - offset) / scale
        # Force in N spreads over ~6 N against inputs in 0..1: k-means initialisation and EM then spend the
        # components on force levels and flattened a compression's plateau by 3 N on the simulator's takes.
        force_scale = self.demos.force_scale
        data[:, -1] /= force_scale
        params = fit_gmm(
            data,
            min(n_components, data.shape[0] // 10),
            reg_covar=DEFAULT_REG_COVAR,
            random_state=self.random_state,
            init=init,
            max_iter=100 if init is None else WARM_EM_ITERATIONS,
        )
        n = int(np.clip(round(float(reference.t_s[-1]) * POINTS_PER_S), *N_POINTS_RANGE))
        idx = np.round(np.linspace(0, reference.t_s.size - 1, n)).astype(int)
        s = (self.along(reference)[idx] - offset) / scale
        mean, cov = gmr(params.weights, params.means, params.covariances, s)
        return (s, mean * force_scale, cov * force_scale**2, offset, scale), params


@dataclass(frozen=True)
class _Fit:
    """One input kind's trained model and its cross-validation figures (N)."""

    model: ForceModel
    cv_rmse_n: float
    cv_equal_time_rmse_n: float


def train_force_model(
    demos: Sequence[Demonstration],
    *,
    input_kind: str = DEFAULT_INPUT_KIND,
    random_state: int = 0,
    progress: Progress | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
    grid: SearchGrid | None = None,
) -> ForceModel:
    """Train a per-patient force model from demonstrations of one scan.

    Parameters
    ----------
    demos : sequence of Demonstration
        At least two (cross-validation holds one out at a time); more than about 5 is better.
    input_kind : str
        ``"auto"`` (the default: the candidate of ``AUTO_INPUT_KINDS`` with the lowest cross-validated error) or
        one of ``INPUT_KINDS``.
    random_state : int
        Seed of the GMM initialisation.
    progress : callable, optional
        Receives one human-readable line per step (the CLI prints them to stderr).
    rate_hz : float
        Resampling grid rate.
    grid : SearchGrid, optional
        Hyperparameters to try.

    Returns
    -------
    ForceModel
        With ``provenance`` holding the demonstration hashes, the chosen hyperparameters, the CV errors and, in
        ``input_choice``, how the input was chosen and every candidate's CV error.
    """
    from threadpoolctl import threadpool_limits  # installed with scikit-learn

    check_input_choice(input_kind)
    if len(demos) < 2:
        raise DemonstrationError(f"need at least 2 demonstrations to cross-validate, got {len(demos)}")
    report = progress or _quiet
    search = grid or SearchGrid()
    # Every matrix here is small (N <= 180, a few dimensions): BLAS threads cost more to wake than they save.
    with threadpool_limits(limits=1):
        prepared = [prepare(d, rate_hz=rate_hz) for d in demos]
        report(f"prepared {len(prepared)} demonstrations at {rate_hz:g} Hz")
        shared = _Demos(prepared)
        kinds = AUTO_INPUT_KINDS if input_kind == AUTO else (input_kind,)
        fits = {}
        for kind in kinds:
            report(f"input {kind}: cross-validating")
            fits[kind] = _fit_kind(shared, demos, kind, random_state, report, rate_hz, search)
    chosen = min(fits, key=lambda k: fits[k].cv_rmse_n)
    model = fits[chosen].model
    model.provenance["input_choice"] = {
        "mode": input_kind if input_kind == AUTO else "given",
        "chosen": chosen,
        "cv_rmse_n": {k: f.cv_rmse_n for k, f in fits.items()},
        "cv_equal_time_rmse_n": {k: f.cv_equal_time_rmse_n for k, f in fits.items()},
    }
    if input_kind == AUTO:
        figures = ", ".join(f"{k} {f.cv_rmse_n:.2f} N" for k, f in fits.items())
        report(f"input chosen by cross-validation: {chosen} ({figures})")
    report(f"trained: {model.duration_s:.1f} s, {model.path_length_m * 1000:.0f} mm, {len(model.pauses)} pauses")
    return model


def _fit_kind(
    shared: _Demos,
    demos: Sequence[Demonstration],
    kind: str,
    random_state: int,
    report: Progress,
    rate_hz: float,
    search: SearchGrid,
) -> _Fit:
    prepared = shared.prepared
    trainer = _KindTrainer(shared, kind, random_state)
    everyone = list(range(len(prepared)))
    ref = medoid_index(shared.distances)
    full_reference = shared.reference(ref, everyone)

    # One GMM per size on all demonstrations; each fold refines it on its own members (a warm start: the held-out
    # demonstration only shaped the initial guess, EM then moves the mixture to the members' data).
    full = [trainer.gmr_points(everyone, full_reference, n) for n in search.n_components]
    combos = list(itertools.product(search.length_scales, search.lams))
    aligned = np.zeros((len(search.n_components), len(combos)))
    equal_time = np.zeros_like(aligned)
    folds: dict[tuple[int, int], tuple[tuple[FloatArray, ...], FloatArray, FloatArray]] = {}
    for held_out in everyone:
        members = [k for k in everyone if k != held_out]
        reference = shared.reference(medoid_index(shared.distances, members), members)
        target = prepared[held_out].force[::ALIGN_STEP]
        along_raw = trainer.along(reference)[::ALIGN_STEP]
        common = min(along_raw.shape[0], target.size)
        for c, n_comp in enumerate(search.n_components):
            points, _ = trainer.gmr_points(members, reference, n_comp, full[c][1])
            s, mean, cov, offset, scale = points
            along = (along_raw - offset) / scale
            folds[(held_out, c)] = (points, along[:common], target[:common])
            for j, (length, lam) in enumerate(combos):
                kmp = KMP(1.0 / (2.0 * length**2), lam, 1.0).fit(s, mean, cov)
                pred = np.maximum(kmp.predict_mean(along)[:, 0], 0.0)  # ForceModel never asks for a pull
                aligned[c, j] += aligned_rmse(pred, target, band_fraction=CV_BAND_FRACTION) / len(everyone)
                rmse = float(np.sqrt(np.mean((pred[:common] - target[:common]) ** 2)))
                equal_time[c, j] += rmse / len(everyone)
        report(f"input {kind}: cross-validation fold {held_out + 1}/{len(everyone)} done")
    c_best, j_best = np.unravel_index(int(np.argmin(aligned)), aligned.shape)
    length, lam = combos[j_best]
    sigma_f = 1.0 / (2.0 * length**2)
    n_comp = search.n_components[c_best]

    # lam_c only shapes the variance: pick the one whose predictive variance best explains the held-out errors,
    # compared at equal time along the fold's reference.
    nll = np.zeros(len(search.lam_cs))
    for held_out in everyone:
        (s, mean, cov, _, _), along, target = folds[(held_out, int(c_best))]
        for i, lam_c in enumerate(search.lam_cs):
            m, v = KMP(sigma_f, lam, lam_c).fit(s, mean, cov).predict(along)
            var = np.maximum(v[:, 0, 0], 1e-6)
            nll[i] += float(np.mean(0.5 * np.log(2 * np.pi * var) + 0.5 * (m[:, 0] - target) ** 2 / var))
    lam_c = search.lam_cs[int(np.argmin(nll))]
    cv_rmse = float(aligned[c_best, j_best])
    cv_equal = float(equal_time[c_best, j_best])
    report(
        f"input {kind}: length scale {length:g} (sigma_f {sigma_f:.4g}), lam {lam:g}, lam_c {lam_c:g}, "
        f"{n_comp} GMM components; CV RMSE {cv_rmse:.3f} N aligned, {cv_equal:.3f} N at equal time"
    )

    s, mean, cov, offset, scale = full[int(c_best)][0]  # the GMM on every demonstration, at the reference
    model = ForceModel(
        input_kind=kind,
        kmp=KMP(sigma_f, lam, lam_c).fit(s, mean, cov),
        input_offset=offset,
        input_scale=scale,
        reference_t_s=full_reference.t_s,
        reference_arclength_m=full_reference.arclength_m,
        reference_dwell_s=full_reference.dwell_s,
        pauses=[],
        provenance={
            "demo_sha256": [d.sha256 for d in demos],
            "reference_demo": ref,
            "hyperparameters": {
                "sigma_f": sigma_f,
                "length_scale": length,
                "lam": lam,
                "lam_c": lam_c,
                "n_components": n_comp,
                "n_reference_points": int(s.shape[0]),
                "rate_hz": rate_hz,
                "random_state": random_state,
            },
            "cv_rmse_n": cv_rmse,
            "cv_equal_time_rmse_n": cv_equal,
            "cv_band_fraction": CV_BAND_FRACTION,
            "training_mean_force_n": float(np.mean(np.concatenate([p.force for p in prepared]))),
            "compressions_per_demo": [len(p.compressions) for p in prepared],
            "cv_grid": {
                "length_scales": list(search.length_scales),
                "lams": list(search.lams),
                "n_components": list(search.n_components),
                "lam_cs": list(search.lam_cs),
            },
            "library_version": library_version(),
        },
    )
    model.pauses = find_pauses(model)
    return _Fit(model, cv_rmse, cv_equal)


def still_segments(t_s: FloatArray, dwell_s: FloatArray, min_pause_s: float = MIN_PAUSE_S) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of the still runs (dwell > 0) lasting at least ``min_pause_s``; ``t_s``, ``dwell_s``
    shape (n,). A run's pause starts at sample ``a - 1`` (dwell is 0 on the last moving sample), ends at ``b - 1``."""
    still = np.concatenate([[0], (dwell_s > 0).astype(int), [0]])
    starts, stops = np.flatnonzero(np.diff(still) == 1), np.flatnonzero(np.diff(still) == -1)
    return [
        (int(a), int(b))
        for a, b in zip(starts, stops, strict=True)
        if t_s[b - 1] - t_s[max(int(a) - 1, 0)] >= min_pause_s
    ]


def _anchors(t_s: FloatArray, segments: list[tuple[int, int]]) -> FloatArray:
    """Contact start, each segment's pause start and end, and the end (s), in order."""
    inner = [t_s[i] for a, b in segments for i in (max(a - 1, 0), b - 1)]
    return np.asarray([t_s[0], *inner, t_s[-1]], dtype=float)


def _distinct_anchors(anchors: FloatArray) -> IntArray:
    """Indices of the anchors a time line interpolates between: contact start, the end, and each inner anchor
    strictly after the previous one kept and before the end. A pause that begins at contact start (or ends at the
    end) adds an anchor at that same moment, and interpolation would move the time line's start to that pause's
    mean time, leaving the model's first second without data."""
    keep = [0]
    for i in range(1, anchors.size - 1):
        if anchors[keep[-1]] < anchors[i] < anchors[-1]:
            keep.append(i)
    keep.append(anchors.size - 1)
    return np.asarray(keep, dtype=np.intp)


def find_pauses(model: ForceModel, min_pause_s: float = MIN_PAUSE_S) -> list[Pause]:
    """The reference scan's still segments longer than ``min_pause_s``, with the model's peak force in each."""
    t = model.reference_t_s
    pauses = []
    for a, b in still_segments(t, model.reference_dwell_s, min_pause_s):
        mean, _ = model.predict_along_reference(t[a:b])
        pauses.append(
            Pause(float(t[max(a - 1, 0)]), float(t[b - 1]), float(model.reference_arclength_m[a]), float(mean.max()))
        )
    return pauses
