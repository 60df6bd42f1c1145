"""The scene's fast joint posing agrees with viser's own URDF posing (the oracle) for any joint angles."""

from __future__ import annotations

import numpy as np

from sonorepro.live import LiveView


def _frames(live: LiveView) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.array(f.wxyz), np.array(f.position)) for f in live._scene.robot._joint_frames]


def test_joint_poser_matches_viser_urdf_update_cfg(live: LiveView) -> None:
    scene = live._scene
    rng = np.random.default_rng(1)
    for q in rng.uniform(-2 * np.pi, 2 * np.pi, size=(6, 6)):
        scene.robot.update_cfg(q)
        expected = _frames(live)
        scene.joints.pose(q)
        for (wxyz_e, pos_e), (wxyz, pos) in zip(expected, _frames(live), strict=True):
            np.testing.assert_allclose(pos, pos_e, atol=1e-9)
            # q and -q are the same rotation.
            sign = 1.0 if np.dot(wxyz, wxyz_e) >= 0 else -1.0
            np.testing.assert_allclose(sign * wxyz, wxyz_e, atol=1e-9)
