"""Stage validation: USD's own validators (UsdValidation) plus the project's checks (units, axes, goals)."""

from __future__ import annotations

import numpy as np

from warp_boxloco.scene import Scene, SceneError


def usd_validation_errors(stage) -> list[str]:
    """Messages of every registered UsdValidation validator that fails on `stage` (empty: valid)."""
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{e.GetIdentifier()}: {e.GetErrorAsString()}" for e in errors]


def metadata_problems(stage, fps: float | None = None) -> list[str]:
    """Differences of the stage metadata from the project's convention (Z up, metres, kilograms, fps)."""
    from pxr import UsdGeom, UsdPhysics

    out = []
    if str(UsdGeom.GetStageUpAxis(stage)) != "Z" or not stage.HasAuthoredMetadata("upAxis"):
        out.append("upAxis must be authored as 'Z'")
    if UsdGeom.GetStageMetersPerUnit(stage) != 1.0 or not stage.HasAuthoredMetadata("metersPerUnit"):
        out.append("metersPerUnit must be authored as 1")
    if UsdPhysics.GetStageKilogramsPerUnit(stage) != 1.0:
        out.append("kilogramsPerUnit must be 1")
    if not stage.GetDefaultPrim():
        out.append("defaultPrim is not set")
    for key in ("timeCodesPerSecond", "framesPerSecond", "startTimeCode", "endTimeCode"):
        if not stage.HasAuthoredMetadata(key):
            out.append(f"{key} is not authored")
    if fps is not None and (stage.GetTimeCodesPerSecond() != fps or stage.GetFramesPerSecond() != fps):
        out.append(f"timeCodesPerSecond/framesPerSecond are not {fps}")
    return out


def goal_reachability_problems(scene: Scene) -> list[str]:
    """Objects whose goal has no free stance for the character (platforms and obstacles only)."""
    from warp_boxloco.planner.config import PlannerConfig
    from warp_boxloco.planner.grid import box_footprint, build_grid, carry_inflation
    from warp_boxloco.planner.motion import stance_goals

    cfg = PlannerConfig()
    out = []
    for o in scene.objects:
        if not o.has_goal:
            continue
        base = o.goal_support  # walk down the goal stack to its platform (or the ground)
        while any(x.name == base for x in scene.objects):
            below = scene.object(base)
            base = below.goal_support if below.has_goal else below.support
        fps = [box_footprint(b) for b in [*scene.platforms, *scene.obstacles]]
        for fp in fps:  # the goal's own platform is reached over, not around
            if fp.name == base:
                fp.top = 0.0
        grid = build_grid(scene.bounds, fps, carry_inflation(cfg, []), cfg.resolution)
        if not stance_goals(grid, o.goal_position[:2], cfg.standoff):
            out.append(f"goal of object {o.name!r} at {np.round(o.goal_position, 3).tolist()} has no free stance")
    return out


def check_scene_file(path: str) -> list[str]:
    """All problems of a scene file: UsdValidation, metadata, scene consistency and goal reachability.

    Args:
        path: a .usda/.usd scene.

    Returns:
        Messages; empty when the scene is valid.
    """
    from usd.scene import UsdSceneError, read_scene
    from usd.stage_file import open_stage

    stage = open_stage(path, UsdSceneError)
    problems = [f"usd: {m}" for m in usd_validation_errors(stage)]
    problems += [f"metadata: {m}" for m in metadata_problems(stage)]
    try:
        scene = read_scene(path, convert=True)
    except SceneError as e:
        return [*problems, f"scene: {e}"]
    problems += [f"planner: {m}" for m in goal_reachability_problems(scene)]
    return problems
