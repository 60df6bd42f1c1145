from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import APIRouter, Path, Query

from sonorepro.api.deps import Clinician, ContextDep, Reader, SessionDep
from sonorepro.api.links import follow, links
from sonorepro.api.schemas.robots import RobotPosePublic, RobotPublic, RobotsPublic, ScanPathPublic
from sonorepro.scans import robots
from sonorepro.scans.kinds import robot_kind

router = APIRouter(tags=["robots"])

RobotName = Annotated[str, Path(max_length=64, description="Robot name: sim, or ur5e with real hardware.")]
SimPatient = Annotated[str, Query(max_length=32, description="Simulated patient preset (robot sim only).")]


@router.get(
    "/robots",
    response_model=RobotsPublic,
    responses=links(200, follow("robot", "robots-robot_pose", value="$response.body#/data/0/name")),
)
def list_robots(user: Reader, context: ContextDep) -> RobotsPublic:
    """The robots this server drives and what holds each."""
    held = context.scans.robots_held
    data = [
        RobotPublic(name=name, simulated=robot_kind(name).simulated, busy_with=held.holder(name))
        for name in robots.available_robots(context.settings)
    ]
    return RobotsPublic(data=data, count=len(data))


@router.get("/robots/{robot}/pose", response_model=RobotPosePublic)
def robot_pose(
    robot: RobotName, user: Clinician, context: ContextDep, sim_patient: SimPatient = "phantom-b"
) -> RobotPosePublic:
    """The probe's current pose on an idle robot, to take as a scan's start or end point (clinicians only): read
    once from the UR5e (receive interface only: a freedrive goes on); on sim the preset's scan start. 409 while a
    scan or recording holds the robot."""
    pose = robots.current_pose(context.settings, context.scans.robots_held, robot, sim_patient=sim_patient)
    return RobotPosePublic(
        robot=pose.robot,
        position_m=list(pose.position_m),
        orientation_wxyz=list(pose.orientation_wxyz),
        source=pose.source,
    )


@router.get("/robots/{robot}/scan-path", response_model=ScanPathPublic)
def scan_path(
    robot: RobotName,
    user: Clinician,
    db: SessionDep,
    context: ContextDep,
    model_id: Annotated[uuid.UUID, Query(description="The model the scan follows.")],
    sim_patient: SimPatient = "phantom-b",
) -> ScanPathPublic:
    """The default path of a scan of ``model_id`` on ``robot`` (sim: the preset's; a real robot: none, the
    clinician sets start and end) and the limits any path must meet (clinicians only)."""
    points, limits = context.scans.default_path(db, robot, model_id, sim_patient)
    return ScanPathPublic(
        robot=robot,
        start_m=None if points is None else list(points.start_m),
        end_m=None if points is None else list(points.end_m),
        via_m=[] if points is None else [list(p) for p in points.via_m],
        path_length_m=None if points is None else points.path_length_m,
        model_path_length_m=limits.model_path_length_m,
        max_path_length_m=limits.max_path_length_m,
        workspace_min_m=list(limits.workspace_min_m),
        workspace_max_m=list(limits.workspace_max_m),
        points_required=points is None,
    )
