"""Target memory (agent/targets.py): detections merged into candidates, looks counted,
confirmation by views and detection share, loss of confirmation on approach, occlusion, and
the tagger's word on each detection (`tag_check`)."""

from __future__ import annotations

import numpy as np
from aerrnav.agent.targets import TargetConfig, TargetMemory

H, W = 60, 80
K = np.array([[40.0, 0.0, 40.0], [0.0, 40.0, 30.0], [0.0, 0.0, 1.0]])
T_WORLD_CAM = np.eye(4)  # camera at the origin looking down world +z


def _wall(depth_m: float = 3.0) -> np.ndarray:
    return np.full((H, W), depth_m, np.float32)


def _box_mask() -> np.ndarray:
    mask = np.zeros((H, W), bool)
    mask[25:35, 35:45] = True
    return mask


def _detect(memory: TargetMemory, step: int, depth: np.ndarray | None = None, tagged: bool | None = None):
    depth = _wall() if depth is None else depth
    candidate = memory.add_detection(_box_mask(), depth, K, T_WORLD_CAM, "sofa", 0.8, step, 0, tagged)
    memory.observe(depth, K, T_WORLD_CAM, step)
    return candidate


def test_two_detected_frames_confirm_a_candidate() -> None:
    memory = TargetMemory(TargetConfig(confirm_views=2))
    first = _detect(memory, 1)
    assert first is not None and memory.confirmed(0) == [] and memory.unconfirmed(0) == [first]
    assert _detect(memory, 2) is first
    assert memory.confirmed(0) == [first] and first.looks == {1, 2}


def test_a_hallucination_looked_at_again_is_never_confirmed() -> None:
    memory = TargetMemory(TargetConfig(confirm_views=2, min_detection_share=0.5))
    ghost = _detect(memory, 1)
    for step in range(2, 6):  # the same place in view, no detection
        memory.observe(_wall(), K, T_WORLD_CAM, step)
    assert ghost is not None and len(ghost.looks) == 5
    _detect(memory, 6)  # a second hallucination at the same place: 2 of 6 looks
    assert memory.confirmed(0) == []
    assert memory.unconfirmed(0) == [], "a sighting the looks disproved is not worth a revisit"


def test_a_confirmed_candidate_loses_confirmation_when_no_longer_detected() -> None:
    memory = TargetMemory(TargetConfig(confirm_views=2, min_detection_share=0.5))
    _detect(memory, 1)
    candidate = _detect(memory, 2)
    assert memory.is_confirmed(candidate)
    for step in range(3, 6):
        memory.observe(_wall(), K, T_WORLD_CAM, step)
    assert not memory.is_confirmed(candidate) and memory.confirmed(0) == []


def test_hidden_or_out_of_view_frames_are_not_looks() -> None:
    memory = TargetMemory()
    candidate = _detect(memory, 1)
    memory.observe(_wall(1.0), K, T_WORLD_CAM, 2)  # a surface 2 m in front of it
    turned = np.eye(4)
    turned[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # looking along world +x
    memory.observe(_wall(), K, turned, 3)
    memory.observe(np.full((H, W), np.nan, np.float32), K, T_WORLD_CAM, 4)  # no valid depth
    assert candidate is not None and candidate.looks == {1}
    memory.observe(_wall(3.2), K, T_WORLD_CAM, 5)  # the surface just behind: in view
    assert candidate.looks == {1, 5}


def test_a_candidate_faces_the_side_it_was_detected_from() -> None:
    from aerrnav.agent.targets import TargetCandidate

    memory = TargetMemory()
    candidate = _detect(memory, 1)
    assert candidate.seen_from_xy == [(0.0, 0.0)]  # the camera's xy at the detection
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.0, 2.4, 1.0], [5.0, 2.6, 1.0]]), 0, seen_from_xy=[(8.0, 5.0)])
    east, behind, side = (6.0, 3.0), (4.3, 2.0), (5.0, 3.5)  # 13°, 176° and 50° off the camera's bearing
    assert tv.faces(np.array([east, behind, side]), 60.0).tolist() == [True, False, True]
    assert tv.faces(np.array([side]), 45.0).tolist() == [False]
    assert TargetCandidate(1, "tv_monitor", tv.points_world, 0).faces(np.array([behind]), 60.0).all(), "no cameras: no side"


def test_a_persistent_false_positive_the_tagger_refutes_is_neither_confirmed_nor_revisited() -> None:
    """Detected in every look (the detection share cannot reject it), never named by the tagger."""
    memory = TargetMemory(TargetConfig(confirm_views=2, tag_check=True))
    for step in range(1, 5):
        wrong = _detect(memory, step, tagged=False)
    assert wrong is not None and len(wrong.views) == 4 and wrong.tag_checks == 4
    assert memory.confirmed(0) == [] and memory.unconfirmed(0) == []
    assert memory.refuted_by_tags(wrong)


def test_a_target_the_tagger_misses_now_and_then_is_still_confirmed() -> None:
    memory = TargetMemory(TargetConfig(confirm_views=2, tag_check=True, tag_check_min_share=0.5))
    first = _detect(memory, 1, tagged=False)
    assert first is not None and memory.unconfirmed(0) == [first], "one miss of the tagger is no refutation"
    _detect(memory, 2, tagged=True)
    assert memory.confirmed(0) == [first] and (first.tag_checks, first.tagged) == (2, 1)
    _detect(memory, 3, tagged=False)
    assert memory.confirmed(0) == [], "1 of 3: below the share"


def test_unchecked_detections_confirm_as_before() -> None:
    memory = TargetMemory(TargetConfig(confirm_views=2, tag_check=True))
    _detect(memory, 1)
    candidate = _detect(memory, 2)
    assert candidate is not None and candidate.tag_checks == 0 and memory.is_confirmed(candidate)


def test_the_agent_shows_each_target_detection_to_the_tagger() -> None:
    """Every object taken for the target all episode (persistent false positives): with the tagger's
    word the wrong candidates are never confirmed; without it they are."""
    from aerrnav.agent.config import PerceptionBackendConfig
    from aerrnav.agent.factory import make_aerr_agent

    from tests.agent_support import small_world

    scene, sim, episode = small_world()
    perception = PerceptionBackendConfig.model_validate(
        {"noise": {"detector": {"miss_probability": 0.0, "false_positive_rate": 0.0, "persistent_false_share": 1.0}}})
    confirmed_wrong = {}
    for tag_check in (False, True):
        agent = make_aerr_agent(scene, "aerr", strict=True, perception=perception,
                                overrides={"targets": {"tag_check": tag_check}})
        agent.reset(episode)
        observation = sim.reset(episode)
        for _ in range(12):  # the first spin
            observation = sim.step(agent.act(observation))
        memory = agent.parts.targets
        assert memory.candidates, "the look-alikes are detected"
        assert all((c.tag_checks >= len(c.views)) if tag_check else c.tag_checks == 0 for c in memory.candidates)
        confirmed_wrong[tag_check] = [c for c in memory.candidates if memory.is_confirmed(c)]
    assert confirmed_wrong[False] and not confirmed_wrong[True]


def test_the_full_agent_and_its_ablations_check_tags_and_the_baselines_do_not() -> None:
    from aerrnav.agent.aerr_config import PRESETS

    assert all(PRESETS[p].targets.tag_check for p in PRESETS if p not in ("nearest_frontier", "greedy_value"))
    assert not PRESETS["nearest_frontier"].targets.tag_check and not PRESETS["greedy_value"].targets.tag_check
