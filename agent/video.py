"""Episode videos: an agent wrapped so that every step adds a frame to an MP4 (imageio-ffmpeg).

    recorder = VideoRecorder(agent, path)      # an Agent itself: reset / act
    run_episode(sim, recorder, episode, ...)   # each act draws video_frame.frame_image
    recorder.close()                           # the MP4 is complete

Frames come from what the agent exposes after a step: for the AERR agent its last step
context (mode, chosen frontier, scored frontiers) and its parts (the floor's layers,
keypoints, the path in use, mapped stairs); other agents get the RGB view and a caption.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from aerrnav.agent.evaluation import Agent
from aerrnav.agent.video_frame import MapView, caption_of, frame_image
from aerrnav.datasets.env import Action, Observation
from aerrnav.datasets.episode import Episode

log = logging.getLogger(__name__)


def open_mp4(path: Path, fps: float) -> Any:
    """An imageio writer of H.264 MP4 (frames must have even sides)."""
    try:
        import imageio.v2 as imageio
    except ImportError as error:
        raise RuntimeError("videos need imageio and imageio-ffmpeg: pip install 'aerr-nav[video]'") from error
    path.parent.mkdir(parents=True, exist_ok=True)
    return imageio.get_writer(str(path), fps=fps, codec="libx264", macro_block_size=2, ffmpeg_log_level="error")


class VideoRecorder:
    """An `Agent` that passes every step to `agent` and draws the step into an MP4 at `path`."""

    def __init__(self, agent: Agent, path: Path, fps: float = 8.0, height_px: int = 360) -> None:
        self.agent, self.path, self.fps, self.height_px = agent, path, fps, height_px
        self.name = agent.name
        self.needs_images = True  # a video shows the view, whatever the agent reads
        self.frames = 0
        self._writer: Any = None
        self._target = ""
        self._scored: dict[int, list[tuple[tuple[float, float], float]]] = {}  # floor -> last J scoring

    def reset(self, episode: Episode) -> None:
        self.close()
        self.agent.reset(episode)
        self._target, self._scored, self.frames = episode.object_category, {}, 0
        self._writer = open_mp4(self.path, self.fps)

    def act(self, observation: Observation) -> Action:
        action = self.agent.act(observation)
        mode = getattr(getattr(self.agent, "mode", None), "value", self.agent.name)
        floor = getattr(self.agent, "floor_id", None)
        caption = caption_of(self.frames, self._target, mode, action, floor)
        self._writer.append_data(frame_image(observation, caption, self._map_view(), self.height_px))
        self.frames += 1
        return action

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def _map_view(self) -> MapView | None:
        """The AERR agent's current floor as the map panel draws it; None for agents without a map."""
        ctx, parts = getattr(self.agent, "last_context", None), getattr(self.agent, "parts", None)
        if ctx is None or parts is None or ctx.layers is None or ctx.floor_id is None:
            return None
        floor = ctx.floor_id
        if ctx.scored_frontiers:
            self._scored[floor] = ctx.scored_frontiers
        path = parts.motion.state.path
        return MapView(
            layers=ctx.layers, agent_xy=(float(ctx.xy[0]), float(ctx.xy[1])), agent_yaw_rad=ctx.yaw,
            frontiers=self._scored.get(floor, []), chosen_xy=ctx.frontier_xy,
            keypoints_xy=[kp.xy_m for kp in parts.keypoints.keypoints() if kp.floor_id == floor],
            path_xy=None if path is None else np.asarray(path.path_xy),
            stairs_xy=[np.asarray(st.footprint_xy_m) for st in parts.mapper.stairs_from(floor)],
        )
