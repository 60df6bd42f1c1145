from __future__ import annotations

from pydantic import BaseModel, Field


class RobotPublic(BaseModel):
    name: str
    simulated: bool
    busy_with: str | None = Field(description="The scan or live recording holding the robot, if one.")


class RobotsPublic(BaseModel):
    data: list[RobotPublic]
    count: int


class RobotPosePublic(BaseModel):
    """The probe's pose in the robot base frame."""

    robot: str
    frame: str = "base"
    position_m: list[float] = Field(description="x, y, z in metres.")
    orientation_wxyz: list[float] = Field(description="Unit quaternion w, x, y, z.")
    source: str = Field(description="Where the pose comes from (read from the robot, or the simulated preset).")


class ScanPathPublic(BaseModel):
    """The path a scan of a model takes on a robot without points in the request, and what any path must meet."""

    robot: str
    start_m: list[float] | None = Field(description="Default start (m, base); null on a real robot: set it.")
    end_m: list[float] | None = Field(description="Default end (m, base); null on a real robot: set it.")
    via_m: list[list[float]]
    path_length_m: float | None
    model_path_length_m: float = Field(description="The path the model's demonstrations slid along (m).")
    max_path_length_m: float = Field(description="The longest path a scan with this model may take (m).")
    workspace_min_m: list[float]
    workspace_max_m: list[float]
    points_required: bool = Field(description="Whether a scan request must give start_m and end_m.")
