"""The AERR agent (paper Sec. 3.4, Fig. 1): map → perceive → the current mode acts → record.

    act(observation):
        map the frame            mapper.step: floors, stairs, doors, per-floor layers
        read the last step       motion.after_step: contacts, side-steps, give-ups
        perceive                 perceive: value map, detections, doorway keypoints
        dispatch to the mode     modes[mode].step: an action, or an event → TRANSITIONS
        record                   StepRecord: mode, events, transitions, frontier, J terms

The modes live in `mode_*.py`, each with its own state and config section; the components
they share (map, targets, stair sightings, keypoint graph, floor ledger, motion) are built
per episode by the factory's `build_parts` (`parts.build_episode_parts`). What lies beyond
the paper is named, switchable and documented in `aerr_config.py`.
"""

from __future__ import annotations

import logging
import time
import traceback
import zlib
from collections.abc import Callable

import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.modes import SIDE_STEP_MODES, Mode, next_mode, transitions_for
from aerrnav.agent.parts import EpisodeParts, build_episode_parts
from aerrnav.agent.perceive import Backends, perceive
from aerrnav.agent.reasoner import GuardedReasoner
from aerrnav.agent.records import StepRecord
from aerrnav.agent.step_context import StepContext
from aerrnav.datasets.env import Action, AgentBody, Observation
from aerrnav.datasets.episode import Episode
from aerrnav.mapping3d.doors import DoorDetection
from aerrnav.mapping3d.layers import hfov_rad_from_K

log = logging.getLogger(__name__)

MAX_TRANSITIONS_PER_STEP = 4  # an event switches mode and the new mode acts in the same step

PartsBuilder = Callable[[AerrConfig, Backends, AgentBody], EpisodeParts]


def detector_seed(episode_id: str) -> int:
    """The noise seed of an episode: crc32, not hash(), whose str values change between processes."""
    return zlib.crc32(episode_id.encode())


class AerrAgent:
    """Implements the `Agent` protocol (`reset(episode)`, `act(observation)`)."""

    name = "aerr"

    def __init__(self, config: AerrConfig, backends: Backends, body: AgentBody | None = None,
                 build_parts: PartsBuilder = build_episode_parts) -> None:
        self.config, self.backends, self.body = config, backends, body or AgentBody()
        self._build_parts = build_parts
        self.transitions = transitions_for(config.use_recovery, config.use_reminiscing, config.inspect.enabled)
        self.parts = build_parts(config, backends, self.body)
        self.target, self.step, self.mode, self.floor_id = "", 0, Mode.SPIN, None
        self.errors = 0
        self.records: list[StepRecord] = []
        self.last_context: StepContext | None = None  # the last step's context (videos read it)
        self._reasoner_at_reset: dict[str, int] = {}

    def reset(self, episode: Episode) -> None:
        self.parts = self._build_parts(self.config, self.backends, self.body)
        self.transitions = transitions_for(self.config.use_recovery, self.config.use_reminiscing, self.config.inspect.enabled)
        self.target, self.step, self.mode, self.floor_id = episode.object_category, 0, Mode.SPIN, None
        self.errors = 0
        self.records = []
        self.last_context = None
        self._reasoner_at_reset = self._reasoner_totals() or {}
        reset = getattr(self.backends.detector, "reset", None)
        if callable(reset):
            reset(detector_seed(episode.episode_id))

    def _reasoner_totals(self) -> dict[str, int] | None:
        reasoner = self.backends.reasoner
        return reasoner.stats.totals() if isinstance(reasoner, GuardedReasoner) else None

    def reasoner_counts(self) -> dict[str, int] | None:
        """The reasoner's calls, fallbacks, tokens, cache hits and retries since the episode began
        (`ReasonerStats.totals`); None for a reasoner that keeps no stats."""
        totals = self._reasoner_totals()
        if totals is None:
            return None
        return {name: value - self._reasoner_at_reset.get(name, 0) for name, value in totals.items()}

    def act(self, observation: Observation) -> Action:
        t0 = time.perf_counter()
        ctx: StepContext | None = None
        error = ""
        try:
            ctx, new_doors = self._map(observation)
            action = self._decide(ctx, new_doors)
        except Exception:
            if self.config.strict:
                raise
            self.errors += 1
            error = traceback.format_exc(limit=6)
            log.error("step %d: agent error in %s (%d so far)\n%s", self.step, self.mode.value, self.errors, error)
            action = Action.TURN_LEFT
        if self.step >= self.config.K_max - 1:
            action = Action.STOP
        self.parts.motion.note_action(action)
        self.last_context = ctx
        self._record(ctx, action, error, t0)
        self.step += 1
        return action

    def _map(self, obs: Observation) -> tuple[StepContext, list[DoorDetection]]:
        """Fuse the frame into the map; the step's context on the current floor."""
        update = self.parts.mapper.step(obs.depth_m, obs.K, obs.T_world_cam, obs.rgb)
        self.floor_id = update.floor_id
        floor_map = self.parts.mapper.map
        layers = floor_map[update.floor_id] if floor_map is not None and update.floor_id in floor_map else None
        xy = np.array(obs.pose.xyz_world[:2], float)
        self.parts.motion.note_position(xy)
        ctx = StepContext(obs, self.step, self.target, update.floor_id, xy, obs.pose.yaw_rad, layers,
                          hfov_rad_from_K(obs.K, obs.depth_m.shape[1]))
        return ctx, update.new_doors

    def _decide(self, ctx: StepContext, new_doors: list[DoorDetection]) -> Action:
        p = self.parts
        if p.motion.after_step(ctx, self.mode in SIDE_STEP_MODES):
            p.modes[self.mode].give_up(ctx)
        perceive(ctx, self.config, self.backends, p.targets, p.sightings, p.keypoints, new_doors)
        if self.mode in SIDE_STEP_MODES and (side_step := p.motion.next_side_step()) is not None:
            ctx.events.append("bump")
            return side_step
        return self._dispatch(ctx)

    def _dispatch(self, ctx: StepContext) -> Action:
        """The current mode acts; an event moves to the next mode (`TRANSITIONS`), which acts too."""
        for _ in range(MAX_TRANSITIONS_PER_STEP):
            answer = self.parts.modes[self.mode].step(ctx)
            if answer.event is None:
                return answer.action if answer.action is not None else Action.TURN_LEFT
            following = next_mode(self.transitions, self.mode, answer.event)
            ctx.events.append(answer.event.value)
            ctx.transitions.append(f"{self.mode.value} -> {following.value} ({answer.event.value})")
            self.mode = following
            self.parts.modes[following].enter(ctx)
        return Action.TURN_LEFT

    def _record(self, ctx: StepContext | None, action: Action, error: str, t0: float) -> None:
        compute_ms = 1000 * (time.perf_counter() - t0)
        if ctx is None or error:
            events = (ctx.events if ctx else []) + ["error"]
            self.records.append(StepRecord(self.step, self.mode.value, events, action.name, self.floor_id,
                                           compute_ms=compute_ms, error=error,
                                           transitions=ctx.transitions if ctx else []))
            return
        self.records.append(StepRecord(self.step, self.mode.value, ctx.events, action.name, ctx.floor_id,
                                       ctx.frontier_xy, ctx.J_terms, ctx.reasoner, compute_ms, "", ctx.transitions,
                                       (float(ctx.xy[0]), float(ctx.xy[1])), ctx.yaw, ctx.visit))
