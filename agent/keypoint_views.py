"""Open-view keypoints (paper Sec. 3.6): a place with a wide view, its room, objects and image."""

from __future__ import annotations

from aerrnav.agent.perceive import Backends
from aerrnav.agent.step_context import StepContext
from aerrnav.planning.information import fov_cells
from aerrnav.planning.keypoints import KeypointGraph


class KeypointViews:
    """Adds the agent's current view to the keypoint graph, described by the room classifier and tagger."""

    def __init__(self, keypoints: KeypointGraph, backends: Backends, view_range_m: float = 5.0) -> None:
        self.keypoints, self.backends, self.view_range_m = keypoints, backends, view_range_m

    def add_open_view(self, ctx: StepContext) -> None:
        layers = ctx.layers
        if layers is None or ctx.floor_id is None:
            return
        area = float(fov_cells(layers, ctx.xy, ctx.yaw, ctx.hfov, self.view_range_m).sum()) * layers.frame.cell_m**2
        room, _ = self.backends.rooms.classify(ctx.observation)
        objects = self.backends.tagger.tags(ctx.observation)
        self.keypoints.add_open_view(ctx.floor_id, ctx.xy, ctx.yaw, area, ctx.step, rgb=ctx.observation.rgb,
                                     description=f"{room}: {', '.join(objects[:6])}", objects=tuple(objects))
