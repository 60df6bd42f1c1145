"""The trained per-patient force model the robot follows, and its file format.

File format (version 1): a NumPy ``.npz`` archive (``np.savez``, read back with ``allow_pickle=False``) holding

- ``metadata``: a 0-d unicode array with one JSON object: ``format`` = ``"sonorepro.force_model"``,
  ``format_version`` = 1, ``input_kind``, ``kmp`` {``sigma_f``, ``lam``, ``lam_c``}, ``duration_s``,
  ``path_length_m``, ``force_cap_n`` (null or N), ``pauses`` [{start_s, end_s, at_m, peak_force_n}], and
  ``provenance`` {``demo_sha256`` [...], ``hyperparameters``, ``library_version``, ``cv_rmse_n``, ...};
- ``kmp_inputs`` (N, I) normalised, ``kmp_means`` (N, 1) N, ``kmp_covariances`` (N, 1, 1) N²: the reference points;
- ``input_offset`` (I,), ``input_scale`` (I,): normalised input = (raw - offset) / scale;
- ``reference_t_s``, ``reference_arclength_m``, ``reference_dwell_s`` (R,): the reference scan's state over time.

Loading refits the KMP from the stored reference points, so a file carries data, never code.
"""

from __future__ import annotations

import copy
import json
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro.learning.errors import ModelFormatError
from sonorepro.learning.inputs import INPUT_KINDS, n_inputs, state_inputs
from sonorepro.learning.kmp import KMP, _mean_one

FloatArray = NDArray[np.float64]

FORMAT_NAME = "sonorepro.force_model"
FORMAT_VERSION = 1
#: A pause is a compression when the model's force there rises at least this far above its contact level (N): the
#: margin the metrics' compression finder uses (``sonorepro.metrics.phases.MIN_MARGIN_N``), so the model review and
#: the scan report agree on what a compression is.
COMPRESSION_MARGIN_N = 3.0
_ARRAYS = (
    "kmp_inputs",
    "kmp_means",
    "kmp_covariances",
    "input_offset",
    "input_scale",
    "reference_t_s",
    "reference_arclength_m",
    "reference_dwell_s",
)


@dataclass(frozen=True)
class Pause:
    """Where the reference scan stood still: from ``start_s`` to ``end_s`` after contact start, at arc length
    ``at_m``, with the model's largest force there ``peak_force_n``. Most pauses are compressions; a stand-still
    without one (settling at contact start, a hesitation) is a pause too, see ``compression_pauses``."""

    start_s: float
    end_s: float
    at_m: float
    peak_force_n: float


def library_version() -> str:
    """The installed sonorepro version, or ``"unknown"`` when running from an uninstalled tree."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sonorepro")
    except PackageNotFoundError:
        return "unknown"


class ForceModel:
    """Contact force (N, +pressing) as a function of the scan state, learned from demonstrations.

    Build one with ``train_force_model``; shape it with ``cap_force``, ``scale_compression``, ``with_endpoints``.
    It satisfies control's ``ForceProfile`` protocol.

    Attributes
    ----------
    input_kind : str
        The KMP input (``sonorepro.learning.INPUT_KINDS``).
    duration_s : float
        Duration of the reference scan from contact start to end.
    path_length_m : float
        Arc length the reference travels.
    pauses : list of Pause
        Where the reference stood still; the robot's path pauses there.
    provenance : dict
        Demonstration hashes, hyperparameters, library version, cross-validation error.
    force_cap_n : float or None
        Predictions never exceed this (``cap_force``).

    Predictions are never negative: contact force is a push. The model is built so that its mean stays positive
    where the demonstrations pressed (dwell normalised by, and saturated at, the reference's longest stand-still:
    ``dwell_limit_s``); the clip at 0 N is only the last guarantee, for queries far from every demonstration.
    """

    def __init__(
        self,
        *,
        input_kind: str,
        kmp: KMP,
        input_offset: ArrayLike,
        input_scale: ArrayLike,
        reference_t_s: ArrayLike,
        reference_arclength_m: ArrayLike,
        reference_dwell_s: ArrayLike,
        pauses: list[Pause],
        provenance: dict[str, Any],
        force_cap_n: float | None = None,
    ) -> None:
        if input_kind not in INPUT_KINDS:
            raise ValueError(f"unknown input kind {input_kind!r}; expected one of {INPUT_KINDS}")
        self.input_kind = input_kind
        self.kmp = kmp
        self.input_offset = np.asarray(input_offset, dtype=float)
        self.input_scale = np.asarray(input_scale, dtype=float)
        self.reference_t_s = np.asarray(reference_t_s, dtype=float)
        self.reference_arclength_m = np.asarray(reference_arclength_m, dtype=float)
        self.reference_dwell_s = np.asarray(reference_dwell_s, dtype=float)
        self.pauses = list(pauses)
        self.provenance = dict(provenance)
        self.force_cap_n = force_cap_n
        if self.input_offset.shape != (n_inputs(input_kind),) or self.input_scale.shape != self.input_offset.shape:
            raise ValueError(f"input_offset and input_scale need shape ({n_inputs(input_kind)},) for {input_kind}")
        self._buffer_in = np.empty(self.input_offset.size)
        self._buffer_out = np.empty(1)
        self._inv_scale = 1.0 / self.input_scale
        self._dwell_limit_s = float(np.max(self.reference_dwell_s)) if self.reference_dwell_s.size else 0.0

    # ------------------------------------------------------------------------------------------ the reference
    @property
    def duration_s(self) -> float:
        """Duration of the reference scan (s)."""
        return float(self.reference_t_s[-1])

    @property
    def path_length_m(self) -> float:
        """Arc length travelled by the reference scan (m)."""
        return float(self.reference_arclength_m[-1])

    def reference(self, time_s: float) -> float:
        """Arc length (m) the reference scan has travelled ``time_s`` seconds after contact start."""
        return float(np.interp(time_s, self.reference_t_s, self.reference_arclength_m))

    @property
    def dwell_limit_s(self) -> float:
        """The longest the reference scan stood still (s): a longer dwell is read as this one (``arclength_dwell``)."""
        return self._dwell_limit_s

    def reference_state(self, time_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Arc length (m) and dwell (s) of the reference at times ``time_s`` shape (m,)."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        return (
            np.interp(t, self.reference_t_s, self.reference_arclength_m),
            np.interp(t, self.reference_t_s, self.reference_dwell_s),
        )

    # ----------------------------------------------------------------------------------------- predictions
    def normalised_inputs(self, time_s: ArrayLike, arclength_m: ArrayLike, dwell_s: ArrayLike) -> FloatArray:
        """The KMP inputs shape (m, I) for scan states given as arrays shape (m,)."""
        raw = state_inputs(self.input_kind, time_s, arclength_m, dwell_s, dwell_limit_s=self._dwell_limit_s)
        return (raw - self.input_offset) * self._inv_scale

    def predict(self, time_s: ArrayLike, arclength_m: ArrayLike, dwell_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean force (N) and its variance (N²), shape (m,) each, at scan states given as arrays shape (m,).

        ``time_s`` since contact start (s), ``arclength_m`` travelled (m), ``dwell_s`` at the current place (s).
        """
        mean, cov = self.kmp.predict(self.normalised_inputs(time_s, arclength_m, dwell_s))
        cap = np.inf if self.force_cap_n is None else self.force_cap_n
        return np.clip(mean[:, 0], 0.0, cap), cov[:, 0, 0]

    def predict_mean_one(self, time_s: float, arclength_m: float, dwell_s: float) -> float:
        """Mean force (N) at one scan state: the 500 Hz control path (a few microseconds, no array allocation)."""
        buf = self._buffer_in
        kind = self.input_kind
        if kind == "phase":
            buf[0] = (time_s - self.input_offset[0]) * self._inv_scale[0]
        else:
            buf[0] = (arclength_m - self.input_offset[0]) * self._inv_scale[0]
            if kind == "arclength_dwell":
                buf[1] = (min(dwell_s, self._dwell_limit_s) - self.input_offset[1]) * self._inv_scale[1]
        _mean_one(buf, self.kmp.inputs_, self.kmp.alpha_, self.kmp.sigma_f, self._buffer_out)
        value = max(float(self._buffer_out[0]), 0.0)
        return value if self.force_cap_n is None else min(value, self.force_cap_n)

    def predict_along_reference(self, time_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean (N) and variance (N²) when the scan follows the reference: at ``time_s`` shape (m,)."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        s, d = self.reference_state(t)
        return self.predict(t, s, d)

    def with_reference_points(self, means: ArrayLike, **changes: Any) -> ForceModel:
        """A copy whose KMP is refitted with new reference means shape (N,) (N); ``changes`` set other fields."""
        new = copy.deepcopy(self)
        mu = np.asarray(means, dtype=float).reshape(-1, 1)
        new.kmp = KMP(self.kmp.sigma_f, self.kmp.lam, self.kmp.lam_c).fit(self.kmp.inputs_, mu, self.kmp.covariances_)
        for key, value in changes.items():
            setattr(new, key, value)
        return new

    # ----------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Write the model as a version-1 ``.npz`` file (see the module docstring); the path is used as given."""
        metadata = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "input_kind": self.input_kind,
            "kmp": {"sigma_f": self.kmp.sigma_f, "lam": self.kmp.lam, "lam_c": self.kmp.lam_c},
            "duration_s": self.duration_s,
            "path_length_m": self.path_length_m,
            "force_cap_n": self.force_cap_n,
            "pauses": [asdict(p) for p in self.pauses],
            "provenance": self.provenance,
        }
        with open(path, "wb") as fh:  # a file object, so np.savez does not append ".npz" to the caller's path
            np.savez(
                fh,
                metadata=np.array(json.dumps(metadata)),
                kmp_inputs=self.kmp.inputs_,
                kmp_means=self.kmp.means_,
                kmp_covariances=self.kmp.covariances_,
                input_offset=self.input_offset,
                input_scale=self.input_scale,
                reference_t_s=self.reference_t_s,
                reference_arclength_m=self.reference_arclength_m,
                reference_dwell_s=self.reference_dwell_s,
            )

    @classmethod
    def load(cls, path: str | Path) -> ForceModel:
        """Read a model written by ``save``.

        Raises
        ------
        ModelFormatError
            For a file that is not a sonorepro force model, of another format version, or damaged.
        """
        try:
            with np.load(path, allow_pickle=False) as archive:
                missing = [k for k in ("metadata", *_ARRAYS) if k not in archive.files]
                if missing:
                    raise ModelFormatError(f"{path}: not a sonorepro force model (missing {', '.join(missing)})")
                arrays = {k: np.asarray(archive[k]) for k in _ARRAYS}
                meta = json.loads(str(archive["metadata"][()]))
        except ModelFormatError:
            raise
        except FileNotFoundError as exc:
            raise ModelFormatError(f"{path}: no such model file") from exc
        except (OSError, ValueError, zipfile.BadZipFile, KeyError, EOFError) as exc:
            raise ModelFormatError(f"{path}: not a readable .npz force model ({exc}); re-train or re-copy it") from exc
        if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
            raise ModelFormatError(f"{path}: the archive is not a sonorepro force model (format {meta!r:.80})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ModelFormatError(
                f"{path}: model format version {meta.get('format_version')!r}, this library reads version "
                f"{FORMAT_VERSION}; re-train the model with this version of sonorepro"
            )
        try:
            kmp = KMP(**meta["kmp"]).fit(arrays["kmp_inputs"], arrays["kmp_means"], arrays["kmp_covariances"])
            return cls(
                input_kind=meta["input_kind"],
                kmp=kmp,
                input_offset=arrays["input_offset"],
                input_scale=arrays["input_scale"],
                reference_t_s=arrays["reference_t_s"],
                reference_arclength_m=arrays["reference_arclength_m"],
                reference_dwell_s=arrays["reference_dwell_s"],
                pauses=[Pause(**p) for p in meta["pauses"]],
                provenance=meta["provenance"],
                force_cap_n=meta["force_cap_n"],
            )
        except (KeyError, TypeError, ValueError, np.linalg.LinAlgError) as exc:
            raise ModelFormatError(f"{path}: the model file is inconsistent ({exc}); re-train the model") from exc


def contact_level(model: ForceModel) -> float:
    """The model's contact force outside the pauses (N): the median of its predicted mean there."""
    t = np.linspace(0.0, model.duration_s, 400)
    outside = np.ones(t.size, dtype=bool)
    for p in model.pauses:
        outside &= (t < p.start_s) | (t > p.end_s)
    mean, _ = model.predict_along_reference(t[outside] if outside.any() else t)
    return float(np.median(mean))


def compression_pauses(model: ForceModel, margin_n: float = COMPRESSION_MARGIN_N) -> list[Pause]:
    """The pauses where the force rises at least ``margin_n`` above ``contact_level``: the compression sites.

    A stand-still at contact start or a hesitation mid-scan is a pause of the reference timeline (the robot stands
    still there as the sonographer did) but not a compression, and must not be shown or judged as one.
    """
    if not (np.isfinite(margin_n) and margin_n > 0.0):
        raise ValueError(f"margin_n must be a positive force in N, got {margin_n!r}")
    if not model.pauses:
        return []
    level = contact_level(model)
    return [p for p in model.pauses if p.peak_force_n >= level + margin_n]
