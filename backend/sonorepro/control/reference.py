"""The scan reference (paper Section V-B): a linear translation at 10 mm/s between user-set start and end points
(optionally through via points), standing still where the model's pauses are, and the scan state each tick.

The user's path need not be as long as the model's reference. Pause places scale with the path (a pause 40 % along
the model's path stands 40 % along this one), and the state handed to the model is expressed in the model's units:
arc length scaled by ``model length / plan length``, and time mapped piecewise linearly so that the reference's
pauses fall on the model's pauses (``time_s`` in ``start_s..end_s``) and the slides between them on the model's
slides. A model conditioned on phase therefore sees the phase it was trained on, one on arc length the place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sonorepro import geometry
from sonorepro.control.profiles import ForceProfile
from sonorepro.hardware.interfaces import Pose

FloatArray = NDArray[np.float64]


def _vector3(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"expected {name} as 3 finite coordinates in metres (base frame), got {value!r}")
    return arr


def normal_orientation(direction: ArrayLike, surface_normal: ArrayLike = (0.0, 0.0, 1.0)) -> FloatArray:
    """The TCP orientation (wxyz) holding the probe normal to a surface: tcp z = -``surface_normal`` (into the
    patient), tcp x along ``direction`` projected on the surface.

    Raises ``ValueError`` when ``direction`` is (nearly) parallel to the normal.
    """
    normal = _vector3(surface_normal, "surface_normal")
    normal = normal / np.linalg.norm(normal)
    along = _vector3(direction, "direction")
    along = along - np.dot(along, normal) * normal
    if np.linalg.norm(along) < 1e-9:
        raise ValueError("the scan direction must not be parallel to the surface normal")
    x_axis = along / np.linalg.norm(along)
    z_axis = -normal
    y_axis = np.cross(z_axis, x_axis)
    return geometry.from_matrix(np.column_stack([x_axis, y_axis, z_axis]))


@dataclass(frozen=True)
class ScanPlan:
    """A scan path set by the user: ``waypoints`` (k, 3) m in base, start first, end last, via points between,
    all on the patient surface; ``orientation`` (4,) wxyz the probe holds (normal to the surface);
    ``speed_m_s`` the reference translation speed."""

    waypoints: FloatArray
    orientation: FloatArray
    speed_m_s: float = 0.01

    def __post_init__(self) -> None:
        points = np.asarray(self.waypoints, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2 or not np.all(np.isfinite(points)):
            raise ValueError(f"expected waypoints of shape (k>=2, 3) in metres, got {np.shape(self.waypoints)}")
        if np.any(np.linalg.norm(np.diff(points, axis=0), axis=1) < 1e-6):
            raise ValueError("consecutive waypoints must differ (a zero-length segment has no direction)")
        if not (np.isfinite(self.speed_m_s) and 0.0 < self.speed_m_s <= 0.05):
            raise ValueError(f"speed_m_s must be in (0, 0.05] m/s, got {self.speed_m_s}")
        object.__setattr__(self, "waypoints", points)
        object.__setattr__(self, "orientation", geometry.normalize(np.asarray(self.orientation, dtype=float)))

    @classmethod
    def straight(
        cls,
        start: ArrayLike,
        end: ArrayLike,
        *,
        via: ArrayLike | None = None,
        speed_m_s: float = 0.01,
        surface_normal: ArrayLike = (0.0, 0.0, 1.0),
    ) -> ScanPlan:
        """A plan from ``start`` to ``end`` (3,) m through optional ``via`` points (k, 3), the probe normal to the
        surface and its x axis along ``end - start``."""
        first, last = _vector3(start, "start"), _vector3(end, "end")
        middle = np.zeros((0, 3)) if via is None else np.asarray(via, dtype=float).reshape(-1, 3)
        points = np.vstack([first, middle, last])
        if np.linalg.norm(last - first) < 1e-6:
            raise ValueError("start and end points must differ (a scan needs a direction)")
        return cls(points, normal_orientation(last - first, surface_normal), speed_m_s)

    @property
    def length_m(self) -> float:
        """Path length along the waypoints (m)."""
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))

    @property
    def probe_axis(self) -> FloatArray:
        """The probe axis (tcp z) in base, shape (3,)."""
        return geometry.rotate(self.orientation, np.array([0.0, 0.0, 1.0]))

    def point_at(self, arclength_m: float) -> tuple[FloatArray, FloatArray]:
        """Position (3,) at ``arclength_m`` along the path (clipped to it) and the unit direction (3,) there."""
        segments = np.diff(self.waypoints, axis=0)
        lengths = np.linalg.norm(segments, axis=1)
        ends = np.cumsum(lengths)
        s = float(np.clip(arclength_m, 0.0, ends[-1]))
        index = min(int(np.searchsorted(ends, s, side="right")), len(lengths) - 1)
        into = s - (ends[index] - lengths[index])
        direction = segments[index] / lengths[index]
        return self.waypoints[index] + into * direction, direction


def demonstrated_speed(profile: ForceProfile) -> float:
    """The pace (m/s) of the profile's reference while it slides: path length over the time not paused.

    A replay at this speed stays in step with the demonstrations in time as well as in place, which is what
    time-aligned metrics (force RMSE and image similarity at equal time since contact) compare.
    """
    paused = sum(float(p.end_s) - float(p.start_s) for p in profile.pauses)
    sliding = float(profile.duration_s) - paused
    if not sliding > 0.0:
        raise ValueError(f"the profile never slides (duration {profile.duration_s} s, paused {paused} s)")
    return float(profile.path_length_m) / sliding


@dataclass(frozen=True, slots=True)
class ScanState:
    """The reference at one instant after contact start.

    ``time_s`` plan time since contact (s); ``model_time_s``, ``arclength_m`` and ``dwell_s`` what the profile
    is queried with (model units: s, m, s); ``plan_arclength_m`` travel along this plan (m); ``progress`` 0..1;
    ``position`` (3,) m and ``velocity`` (3,) m/s of the desired TCP in base; ``paused`` while standing still;
    ``finished`` once the end is reached.
    """

    time_s: float
    model_time_s: float
    arclength_m: float
    plan_arclength_m: float
    dwell_s: float
    progress: float
    position: FloatArray
    velocity: FloatArray
    paused: bool
    finished: bool


class ScanReference:
    """The timeline of one scan: ``plan`` travelled at its speed with the pauses of ``profile``.

    Raises ``ValueError`` when the profile's pauses are not ordered along both time and path.
    """

    def __init__(self, plan: ScanPlan, profile: ForceProfile) -> None:
        self.plan = plan
        model_length = float(profile.path_length_m)
        model_duration = float(profile.duration_s)
        if not (model_length > 0.0 and model_duration > 0.0):
            raise ValueError(
                f"the profile needs a positive path length and duration, got {model_length} m, {model_duration} s"
            )
        self._scale = model_length / plan.length_m  # model metres per plan metre
        pauses = sorted(profile.pauses, key=lambda p: p.start_s)
        plan_t, plan_s, model_t = [0.0], [0.0], [0.0]
        self._pause_spans: list[tuple[float, float]] = []
        for pause in pauses:
            at = float(pause.at_m) / self._scale
            if not plan_s[-1] <= at <= plan.length_m or not model_t[-1] <= pause.start_s < pause.end_s:
                raise ValueError(
                    f"pause {pause} is out of order or off the path (0..{model_length:.3f} m, 0..{model_duration} s)"
                )
            arrive = plan_t[-1] + (at - plan_s[-1]) / plan.speed_m_s
            leave = arrive + (float(pause.end_s) - float(pause.start_s))
            plan_t += [arrive, leave]
            plan_s += [at, at]
            model_t += [float(pause.start_s), float(pause.end_s)]
            self._pause_spans.append((arrive, leave))
        plan_t.append(plan_t[-1] + (plan.length_m - plan_s[-1]) / plan.speed_m_s)
        plan_s.append(plan.length_m)
        model_t.append(max(model_duration, model_t[-1]))
        self._plan_t = np.array(plan_t)
        self._plan_s = np.array(plan_s)
        self._model_t = np.array(model_t)

    @property
    def duration_s(self) -> float:
        """Plan time from contact start to the end point (s)."""
        return float(self._plan_t[-1])

    @property
    def pause_spans(self) -> list[tuple[float, float]]:
        """Plan-time intervals (arrive, leave) in s where the reference stands still."""
        return list(self._pause_spans)

    def state(self, time_s: float) -> ScanState:
        """The reference ``time_s`` seconds after contact start (clamped at the end)."""
        t = float(np.clip(time_s, 0.0, self.duration_s))
        s = float(np.interp(t, self._plan_t, self._plan_s))
        dwell = 0.0
        for arrive, leave in self._pause_spans:
            if arrive <= t < leave:
                dwell = t - arrive
                break
        paused = dwell > 0.0 or any(arrive == t for arrive, _ in self._pause_spans)
        finished = time_s >= self.duration_s
        position, direction = self.plan.point_at(s)
        velocity = np.zeros(3) if (paused or finished) else direction * self.plan.speed_m_s
        return ScanState(
            time_s=t,
            model_time_s=float(np.interp(t, self._plan_t, self._model_t)),
            arclength_m=s * self._scale,
            plan_arclength_m=s,
            dwell_s=dwell,
            progress=t / self.duration_s,
            position=position,
            velocity=velocity,
            paused=paused,
            finished=finished,
        )

    def desired_pose(self, state: ScanState) -> Pose:
        """The desired TCP pose ``x_d`` for ``state``: on the path, the probe normal to the surface."""
        return Pose(position=state.position, orientation=self.plan.orientation)
