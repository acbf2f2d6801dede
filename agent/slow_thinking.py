"""Slow thinking (paper Sec. 3.5): at a doorframe, the reasoner picks the image region to explore.

The view is split at doorframes into regions: the semantic image's door-frame pixels, or the
map's geometric doors projected into the image (`SlowThinkingConfig.trigger`), then the
doorframe noise of the backends (`Backends.doorframes`: missed and false doorframes). Each
region with a frontier in its bearing is described (room type, objects) and the reasoner
chooses one. The chosen frontier is then
kept `hold_steps` steps while it stays a frontier.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from aerrnav.agent.aerr_config import SlowThinkingConfig
from aerrnav.agent.doorframes import ImageRegion, split_by_doorframes, split_by_map_doors
from aerrnav.agent.perceive import Backends
from aerrnav.agent.reasoner import RegionDescription
from aerrnav.agent.step_context import StepContext
from aerrnav.planning.frontiers import Frontier
from numpy.typing import NDArray


@dataclass
class SlowThinkingState:
    hold_left: int = 0  # steps the reasoner's choice is still kept
    last_call_step: int | None = None


class SlowThinking:
    """The reasoner's choice among the regions a doorframe splits the view into."""

    def __init__(self, config: SlowThinkingConfig, backends: Backends) -> None:
        self.config, self.backends = config, backends
        self.state = SlowThinkingState()

    def holding(self) -> bool:
        """Whether a reasoner's choice is still kept; counts one step of the hold."""
        if self.state.hold_left <= 0:
            return False
        self.state.hold_left -= 1
        return True

    def due(self, step: int) -> bool:
        last = self.state.last_call_step
        return last is None or step - last >= self.config.cooldown_steps

    def regions(self, ctx: StepContext) -> list[ImageRegion]:
        """The view split at its doorframes, before the doorframe noise: from the semantic image's
        door-frame pixels, or from the map's doors on this floor (`SlowThinkingConfig.trigger`)."""
        if self.config.trigger == "map_doors":
            layers = ctx.layers
            doors = layers.doors if layers is not None else []
            return split_by_map_doors(ctx.observation, doors, layers.z_m if layers is not None else 0.0,
                                      self.config.map_doors)
        return split_by_doorframes(ctx.observation, self.backends.instance_categories)

    def choose(self, ctx: StepContext, frontiers: list[Frontier], distance_m: NDArray[np.float64]) -> int | None:
        """At a doorframe: describe each image region and let the reasoner pick its frontier (an
        index into `frontiers`); None without a doorframe, or with fewer than two regions to offer.

        A region's frontier is the one nearest its bearing among those within `max_distance_m`
        (geodesic `distance_m`): a frontier farther off in the same bearing belongs to a room
        behind the one in view."""
        obs, b = ctx.observation, self.backends
        regions = b.doorframes.perturb(obs, self.regions(ctx))
        if not any(r.kind == "door" for r in regions):
            return None
        self.state.last_call_step = ctx.step
        bearings = np.array([math.atan2(f.xy_m[1] - ctx.xy[1], f.xy_m[0] - ctx.xy[0]) - ctx.yaw for f in frontiers])
        bearings = (bearings + math.pi) % (2 * math.pi) - math.pi
        candidates, frontier_of = [], []
        for region in regions:
            inside = np.flatnonzero((np.abs(bearings - region.bearing_rad) <= 0.5 * region.span_rad + 0.1)
                                    & (distance_m <= self.config.max_distance_m))
            if inside.size == 0:
                continue
            mask = region.mask(obs.depth_m.shape)
            room, _ = b.rooms.classify(obs, mask)
            objects = b.tagger.tags(obs, mask)
            k = int(inside[np.argmin(np.abs(bearings[inside] - region.bearing_rad))])
            crop = obs.rgb[:, region.col_start : region.col_end].copy()  # what a multimodal reasoner sees
            candidates.append(RegionDescription(room, tuple(objects), region.kind, frontiers[k].frontier_id, crop))
            frontier_of.append(k)
        if len(candidates) < 2:
            return None
        index, rationale = b.reasoner.choose_waypoint(ctx.target, candidates)
        ctx.reasoner = f"choose_waypoint: {index} ({rationale[:80]})"
        self.state.hold_left = self.config.hold_steps
        return frontier_of[index] if 0 <= index < len(frontier_of) else None
