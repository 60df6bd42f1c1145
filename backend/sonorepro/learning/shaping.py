"""Force shaping on a trained model (paper Section III-C): cap the force, scale the compressions, move the start and
end forces. Each function returns a new model and leaves its argument unchanged."""

from __future__ import annotations

import copy

import numpy as np

from sonorepro.learning.model import ForceModel, Pause, contact_level

#: Variance (N²) of a start/end point: small, so the model passes through it.
ENDPOINT_VARIANCE_N2 = 1e-3
#: The paper's cap on compression force (N).
PAPER_FORCE_CAP_N = 20.0


def _reshaped_pauses(model: ForceModel) -> list[Pause]:
    out = []
    for p in model.pauses:
        t = np.linspace(p.start_s, p.end_s, 50)
        mean, _ = model.predict_along_reference(t)
        out.append(Pause(p.start_s, p.end_s, p.at_m, float(mean.max())))
    return out


def cap_force(model: ForceModel, cap_n: float = PAPER_FORCE_CAP_N) -> ForceModel:
    """A copy whose force never exceeds ``cap_n`` (N): the reference means are clipped and the KMP refitted (so
    the shape below the cap is kept), and predictions are clipped as well (between reference points too)."""
    if not np.isfinite(cap_n) or cap_n <= 0.0:
        raise ValueError(f"cap_n must be a positive force in N, got {cap_n!r}")
    means = np.minimum(model.kmp.means_[:, 0], cap_n)
    new = model.with_reference_points(means, force_cap_n=float(cap_n))
    new.pauses = _reshaped_pauses(new)
    return new


def scale_compression(model: ForceModel, factor: float) -> ForceModel:
    """A copy whose compressions rise ``factor`` times as far above the contact level, same shape and timing.

    Only the part of each reference mean above ``contact_level`` is scaled, so the contact force between
    compressions is unchanged.
    """
    if not np.isfinite(factor) or factor < 0.0:
        raise ValueError(f"factor must be a non-negative number, got {factor!r}")
    base = contact_level(model)
    mu = model.kmp.means_[:, 0]
    means = mu + (factor - 1.0) * np.maximum(mu - base, 0.0)
    new = model.with_reference_points(means)
    new.pauses = _reshaped_pauses(new)
    return new


def with_endpoints(
    model: ForceModel,
    *,
    start_force_n: float | None = None,
    end_force_n: float | None = None,
    variance_n2: float = ENDPOINT_VARIANCE_N2,
) -> ForceModel:
    """A copy that starts and/or ends at the given contact forces (N), by KMP via points at the reference scan's
    first and last state (they replace the nearest reference point, see ``KMP.add_points``)."""
    times, forces = [], []
    for t, f in ((0.0, start_force_n), (model.duration_s, end_force_n)):
        if f is not None:
            if not np.isfinite(f) or f < 0.0:
                raise ValueError(f"start/end forces must be non-negative N, got {f!r}")
            times.append(t)
            forces.append(float(f))
    if not times:
        raise ValueError("give start_force_n, end_force_n or both")
    if not np.isfinite(variance_n2) or variance_n2 <= 0.0:
        raise ValueError(f"variance_n2 must be positive, got {variance_n2!r}")
    new = copy.deepcopy(model)
    s, d = new.reference_state(times)
    inputs = new.normalised_inputs(np.asarray(times), s, d)
    new.kmp.add_points(inputs, np.asarray(forces)[:, None], np.full((len(times), 1, 1), variance_n2))
    new.pauses = _reshaped_pauses(new)
    return new
