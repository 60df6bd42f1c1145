"""The viser scene and GUI of the live view: built once, then updated from the newest telemetry.

The scene's world frame is the UR ``base`` frame (the one the robot reports TCP poses in). The airo-models URDF is
rooted at ``base_link``, which the UR description rotates by pi about z from ``base``; the robot is drawn under
a frame carrying that rotation so joint angles and TCP poses agree.

Drawing cost: browsers without a GPU draw the scene with software WebGL (SwiftShader), where viser's client pays
for every frame it draws, and it keeps drawing while updates arrive. Measured in headless Chromium on the 2-core
server with the scene fed at 30 Hz: the UR5e's visual meshes (126k triangles) managed 3 to 5 frames a second on a
full core (0.2 to 0.35 s of CPU a frame), its collision meshes (10k triangles) without shadows 17 (about 60 ms a
frame). So the arm is drawn with its collision meshes and the lights cast no shadows, unless
``robot_meshes="visual"`` is asked for (a site whose browsers all have GPUs).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import viser
import viser.uplot
from numpy.typing import NDArray

from sonorepro.live.messages import FloatArray, RobotMeshes, ScenePlan

#: ``base_link`` -> ``base``: a half turn about z (wxyz).
T_BASE_BASELINK_WXYZ = (0.0, 0.0, 0.0, 1.0)
#: Drawn arrow length per newton of contact force (m/N): 40 N is 12 cm, clearly visible beside a 12 cm probe.
ARROW_M_PER_N = 0.003
PROBE_SIZE_M = (0.025, 0.045, 0.16)  # lateral, elevation, tip to flange (a probe in its holder)
TISSUE_DEPTH_M = 0.05
COLOURS = {
    "probe": (230, 230, 235),
    "tissue": (233, 190, 160),
    "path": (150, 160, 175),
    "done": (30, 140, 60),
    "arrow": (200, 40, 30),
}


def _quat_multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product of two wxyz quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


class JointPoser:
    """Poses a ``ViserUrdf``'s joint frames from joint angles, about ten times faster than its ``update_cfg``.

    ``ViserUrdf.update_cfg`` recomputes yourdfpy's whole scene graph (several ms per call), which in the server
    process competes for the GIL with the 500 Hz control loop. A serial arm only needs, per joint, the fixed origin
    rotated about the joint axis: ``T_parent_child = T_origin @ Rot(axis, q)``. Agreement with ``update_cfg`` is
    tested (tests/live/test_scene.py).
    """

    def __init__(self, viser_urdf: object) -> None:
        import yourdfpy

        urdf = viser_urdf._urdf  # type: ignore[attr-defined]  # viser 1.1 keeps the parsed URDF here
        self._frames = list(viser_urdf._joint_frames)  # type: ignore[attr-defined]
        joints = list(viser_urdf._joint_map_values)  # type: ignore[attr-defined]
        names = list(urdf.actuated_joint_names)
        self._specs: list[tuple[FloatArray, FloatArray, FloatArray | None, int | None]] = []
        for joint in joints:
            assert isinstance(joint, yourdfpy.Joint)
            origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
            wxyz = np.asarray(_matrix_wxyz(origin[:3, :3]))
            if joint.type in ("revolute", "continuous"):
                axis = np.asarray(joint.axis, dtype=float)
                self._specs.append((wxyz, origin[:3, 3].copy(), axis / np.linalg.norm(axis), names.index(joint.name)))
            elif joint.type == "fixed":
                self._specs.append((wxyz, origin[:3, 3].copy(), None, None))
            else:
                raise ValueError(f"joint {joint.name!r} is {joint.type}: only revolute and fixed joints are drawn")
        self.n_joints = len(names)

    def pose(self, q: FloatArray) -> None:
        """Set every joint frame for joint angles ``q`` shape (n_joints,), radians."""
        for frame, (wxyz, position, axis, index) in zip(self._frames, self._specs, strict=True):
            if axis is not None and index is not None:
                half = 0.5 * float(q[index])
                wxyz = _quat_multiply(wxyz, np.array([np.cos(half), *(np.sin(half) * axis)]))
            frame.wxyz = wxyz
            frame.position = position


def _matrix_wxyz(R: FloatArray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return (float(w), float(x), float(y), float(z))


#: The arm's colour when drawn with its collision meshes (which carry none): UR's light grey.
ROBOT_COLOUR = (0.78, 0.80, 0.83)


def _ur5e_urdf(path: Path | None, meshes: RobotMeshes) -> object:
    import yourdfpy

    if path is None:
        import airo_models

        path = Path(airo_models.get_urdf_path("ur5e"))
    collision = meshes == "collision"
    return yourdfpy.URDF.load(
        str(path),
        build_scene_graph=True,  # the kinematic tree (frames only without meshes): tests and update_cfg use it
        load_meshes=not collision,
        build_collision_scene_graph=collision,
        load_collision_meshes=collision,
    )


class LiveScene:
    """Every node and GUI element of the live view on one viser server (shared by all its browsers).

    Parameters
    ----------
    server : viser.ViserServer
        The running server.
    urdf_path : Path or None
        The robot's URDF; default the UR5e of airo-models (meshes included, offline).
    plot_window_s : float
        Seconds of force history the plot shows.
    robot_meshes : {"collision", "visual"}
        Which meshes draw the arm (module docstring: the collision ones are about 4 times cheaper to draw).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        urdf_path: Path | None = None,
        plot_window_s: float = 10.0,
        robot_meshes: RobotMeshes = "collision",
    ) -> None:
        from viser.extras import ViserUrdf

        self.server = server
        self.window_s = plot_window_s
        scene, gui = server.scene, server.gui
        scene.set_up_direction("+z")
        scene.configure_default_lights(cast_shadow=False)  # shadow maps redraw every mesh once more per frame
        # Framed on the arm and the patient in front of it (UR base at the origin, patient along +x).
        server.initial_camera.position = (1.1, -1.0, 0.8)
        server.initial_camera.look_at = (0.35, -0.05, 0.15)
        self.robot_root = scene.add_frame("/robot", wxyz=T_BASE_BASELINK_WXYZ, show_axes=False)
        if robot_meshes not in ("collision", "visual"):
            raise ValueError(f"robot_meshes must be 'collision' or 'visual', got {robot_meshes!r}")
        collision = robot_meshes == "collision"
        self.robot = ViserUrdf(
            server,
            _ur5e_urdf(urdf_path, robot_meshes),
            root_node_name="/robot",
            load_meshes=not collision,
            load_collision_meshes=collision,
            collision_mesh_color_override=ROBOT_COLOUR,
        )
        self.joints = JointPoser(self.robot)
        self._last_joints: FloatArray | None = None
        self.probe = scene.add_frame("/probe", axes_length=0.03, axes_radius=0.002)
        scene.add_box(
            "/probe/body", color=COLOURS["probe"], dimensions=PROBE_SIZE_M, position=(0.0, 0.0, -PROBE_SIZE_M[2] / 2)
        )
        self.tissue = scene.add_box(
            "/tissue", color=COLOURS["tissue"], dimensions=(0.3, 0.2, TISSUE_DEPTH_M), opacity=0.55, visible=False
        )
        self.path_todo = scene.add_line_segments(
            "/path/todo", np.zeros((1, 2, 3)), COLOURS["path"], thickness=3.0, thickness_units="screen", visible=False
        )
        self.path_done = scene.add_line_segments(
            "/path/done", np.zeros((1, 2, 3)), COLOURS["done"], thickness=5.0, thickness_units="screen", visible=False
        )
        self.arrow = scene.add_arrows(
            "/force", np.zeros((1, 2, 3)), COLOURS["arrow"], shaft_radius=0.004, head_radius=0.009, head_length=0.02
        )
        self._plan: ScenePlan | None = None
        self._path_split: int | None = None  # segments drawn as done; the path is resent only when it changes

        self.status = gui.add_markdown("**Waiting for a scan**")
        self.progress = gui.add_progress_bar(0.0, color="green")
        self.image = gui.add_image(np.zeros((256, 256), dtype=np.uint8), label="Ultrasound", format="jpeg")
        self._history: deque[tuple[float, float, float, float]] = deque()
        empty = tuple(np.zeros(0) for _ in range(5))
        self.plot = gui.add_uplot(
            empty,
            (
                viser.uplot.Series(label="t (s)"),
                viser.uplot.Series(label="+2σ", stroke="rgba(179,92,0,0.35)", width=1),
                viser.uplot.Series(label="−2σ", stroke="rgba(179,92,0,0.35)", width=1),
                viser.uplot.Series(label="target", stroke="#b35c00", width=2),
                viser.uplot.Series(label="measured", stroke="#0b5cad", width=2),
            ),
            bands=(viser.uplot.Band(series=(1, 2), fill="rgba(179,92,0,0.16)"),),
            scales={"x": viser.uplot.Scale(time=False)},
            title="Contact force (N)",
            aspect=1.6,
        )

    def set_plan(self, plan: ScenePlan) -> None:
        """Draw the tissue block under the path and the planned path (all still to do)."""
        self._plan = plan
        centre = plan.path_m.mean(axis=0)
        self.tissue.position = (float(centre[0]), float(centre[1]), plan.surface_z_m - TISSUE_DEPTH_M / 2)
        self.tissue.dimensions = (*plan.surface_size_m, TISSUE_DEPTH_M)
        self.tissue.visible = True
        self._path_split = None
        self._draw_path(0.0)
        self._clear_plot()

    def _clear_plot(self) -> None:
        """No force history: the previous scan's curve is not shown as this one's."""
        self._history.clear()
        self.plot.data = tuple(np.zeros(0) for _ in range(5))

    def _draw_path(self, progress: float) -> None:
        assert self._plan is not None
        path = self._plan.path_m
        segments = np.stack([path[:-1], path[1:]], axis=1).astype(np.float32)  # (n-1, 2, 3)
        split = round(float(np.clip(progress, 0.0, 1.0)) * len(segments))
        if split == self._path_split:
            return
        self._path_split = split
        self.path_done.visible = split > 0
        self.path_todo.visible = split < len(segments)
        if split > 0:
            self.path_done.points = segments[:split]
        if split < len(segments):
            self.path_todo.points = segments[split:]

    def show_state(
        self,
        t_s: float,
        joints: FloatArray | None,
        tcp_position: FloatArray,
        tcp_wxyz: FloatArray,
        contact_force_n: float,
        target_force_n: float | None,
        target_std_n: float | None,
        progress: float,
    ) -> None:
        """Pose the robot and probe, redraw the force arrow, path progress and readout (one batched update).

        ``joints`` None: a hand-held probe (a live recording), drawn without the arm; ``target_force_n`` None:
        no model, the readout gives the measured force only."""
        with self.server.atomic():
            self.robot_root.visible = joints is not None
            # A robot standing still (holding a compression, stopped) costs nothing to redraw.
            if joints is not None and (self._last_joints is None or np.max(np.abs(joints - self._last_joints)) > 1e-5):
                self.joints.pose(joints)
                self._last_joints = joints.copy()
            self.probe.position = tcp_position
            self.probe.wxyz = tcp_wxyz
            axis = _probe_axis(tcp_wxyz)
            length = max(contact_force_n, 0.0) * ARROW_M_PER_N
            self.arrow.points = np.stack([tcp_position, tcp_position + axis * length])[None, :, :]
            self.arrow.visible = length > 1e-4
            if self._plan is not None:
                self._draw_path(progress)
            # viser's stubs mark .value read-only on progress bars; assigning it is how they are updated.
            self.progress.value = float(np.clip(progress * 100.0, 0.0, 100.0))  # type: ignore[misc]
            target = (
                "hand-held probe"
                if target_force_n is None
                else f"**target** {target_force_n:5.1f} ± {2 * (target_std_n or 0.0):.1f} N"
            )
            self.status.content = (
                f"**Contact** {contact_force_n:5.1f} N · {target} · **progress** {100 * progress:3.0f} %"
            )

    def add_plot_sample(self, t_s: float, measured: float, target: float, std: float) -> None:
        self._history.append((t_s, measured, target, std))
        while self._history and t_s - self._history[0][0] > self.window_s:
            self._history.popleft()

    def show_plot(self) -> None:
        if not self._history:
            return
        t, measured, target, std = (np.asarray(c) for c in zip(*self._history, strict=True))
        self.plot.data = (t, target + 2 * std, target - 2 * std, target, measured)

    def show_image(self, image: NDArray[np.uint8]) -> None:
        self.image.image = image  # JPEG-encoded by viser (OpenCV, ~1 ms for 256x256)

    def clear(self) -> None:
        self._clear_plot()
        self.status.content = "**Waiting for a scan**"
        self.progress.value = 0.0  # type: ignore[misc]


def _probe_axis(wxyz: FloatArray) -> FloatArray:
    """The tcp z axis (probe axis into the patient) in ``base``: the third column of the rotation matrix."""
    w, x, y, z = (float(c) for c in wxyz)
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])
