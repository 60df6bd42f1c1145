"""Property: any finite values and any increasing time stamps come back bit for bit."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sonorepro.recording import RecordingWriter, read_recording

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def streams(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = draw(st.integers(min_value=1, max_value=40))
    steps = draw(arrays(np.int64, n, elements=st.integers(min_value=1, max_value=10**12)))
    start = draw(st.integers(min_value=0, max_value=10**15))
    values = draw(arrays(np.float64, (n, 6), elements=finite))
    modes = np.array(
        draw(
            st.lists(
                st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\x00"), min_size=1, max_size=20),
                min_size=n,
                max_size=n,
            )
        ),
        dtype=np.str_,
    )
    return start + np.cumsum(steps), values, modes


@settings(max_examples=20, deadline=None, database=None)  # no .hypothesis folder in the tree
@given(streams())
def test_any_finite_samples_round_trip_exactly(data: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    t, values, modes = data
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.mcap"
        with RecordingWriter(path, {"kind": "scan", "patient": "H"}) as w:
            for i in range(len(t)):
                w.write_wrench(int(t[i]), values[i, :3], values[i, 3:], "sensor")
                w.write_robot(
                    int(t[i]),
                    values[i, :3],
                    [1.0, 0.0, 0.0, 0.0],
                    values[i, 3:],
                    values[i, :3],
                    values[i],
                    str(modes[i]),
                )
        rec = read_recording(path)
    np.testing.assert_array_equal(rec.wrench.t_ns, t)
    assert rec.wrench.force.tobytes() == np.ascontiguousarray(values[:, :3]).tobytes()  # -0.0 and subnormals too
    assert rec.wrench.torque.tobytes() == np.ascontiguousarray(values[:, 3:]).tobytes()
    assert rec.robot.joint_positions.tobytes() == values.tobytes()
    assert rec.robot.mode.tolist() == modes.tolist()
