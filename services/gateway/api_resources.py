"""Resources and robots (read-only)."""

from __future__ import annotations

from fastapi import APIRouter, Query, Request

from txrobot.shared.models import Resource, ResourceState, Robot

from ._deps import plane_of
from ._errors import ERROR_RESPONSES

__all__ = ["router"]

router = APIRouter(tags=["resources"], responses=ERROR_RESPONSES)


@router.get("/resources", response_model=list[Resource], summary="List resources")
async def list_resources(request: Request, robot: str | None = Query(None, max_length=64)) -> list[Resource]:
    """Every resource, or those of one robot."""
    return await plane_of(request).resources.list_resources(robot)


@router.get("/resources/{resource_id}", response_model=Resource, summary="Get a resource")
async def get_resource(request: Request, resource_id: str) -> Resource:
    """One resource with its state, holders and epoch."""
    return await plane_of(request).resources.get(resource_id)


async def _robot(request: Request, robot: str) -> Robot:
    plane = plane_of(request)
    resources = await plane.resources.list_resources(robot)
    online = all(r.state is ResourceState.ONLINE for r in resources)
    unreachable = await plane.robot_unreachable(robot)
    return Robot(
        id=robot,
        online=online,
        resources=resources,
        pose=await plane.robot_pose(robot),
        reachable=unreachable is None,
        reason=unreachable or "",
    )


@router.get("/robots", response_model=list[Robot], summary="List robots")
async def list_robots(request: Request) -> list[Robot]:
    """Every registered robot with its resources, state, reachability (with a reason) and last pose."""
    return [await _robot(request, robot) for robot in await plane_of(request).resources.robots()]


@router.get("/robots/{robot}", response_model=Robot, summary="Get a robot")
async def get_robot(request: Request, robot: str) -> Robot:
    """One robot with its resources, state and last pose."""
    return await _robot(request, robot)
