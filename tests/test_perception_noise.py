"""Noise on the embedded perception components (agent/perception_noise.py, agent/noisy_perception.py,
agent/doorframes.py `perturb_regions`) and the `perception.noise` block of the run config."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from aerrnav.agent.config import ConfigError, PerceptionBackendConfig, RunConfig, load_config
from aerrnav.agent.detector_noise import DetectorNoise, occluded_share, seen_miss_probability
from aerrnav.agent.doorframes import ImageRegion, perturb_regions, split_by_doorframes
from aerrnav.agent.embedded_perception import (
    SemanticDetector,
    SemanticRoomClassifier,
    SemanticScorer,
    SemanticTagger,
)
from aerrnav.agent.noisy_perception import (
    DoorframeNoiser,
    EpisodeKeyedDetector,
    NoisyRoomClassifier,
    NoisyScorer,
    NoisyTagger,
    embedded_perception_set,
)
from aerrnav.agent.perception_noise import (
    REALISTIC,
    DoorframeNoise,
    NoiseDraws,
    PerceptionNoise,
    RoomNoise,
    ScorerNoise,
    TaggerNoise,
    scaled_noise,
    scaled_preset,
)
from aerrnav.agent.priors import DEFAULT_PRIORS
from pydantic import ValidationError

from tests.test_perception import BATHROOM, BEDROOM, CATEGORIES, H, K, W, frame, observation

DRAWS = 2000


def _views(semantic: np.ndarray, n: int = DRAWS):
    return [observation(semantic, step) for step in range(n)]


# ---------------------------------------------------------------- determinism
def test_noise_is_a_function_of_seed_episode_and_step() -> None:
    def answers(seed: int, episode: int) -> list:
        e = embedded_perception_set(CATEGORIES, PerceptionNoise(preset="realistic"), seed)
        e.detector.reset(episode)  # type: ignore[attr-defined]  # the agent's reset
        views = _views(BATHROOM, 40)
        return ([e.scorer.score(v, "toilet") for v in views] + [e.rooms.classify(v) for v in views]
                + [tuple(e.tagger.tags(v)) for v in views] + [len(e.detector.detect(v, ["toilet"])) for v in views])

    first = answers(3, 11)
    assert answers(3, 11) == first  # rebuilt: the same draws
    assert answers(3, 12) != first and answers(4, 11) != first
    e = embedded_perception_set(CATEGORIES, PerceptionNoise(rooms=RoomNoise()), 3)
    view = observation(BATHROOM, 7)
    assert len({e.rooms.classify(view) for _ in range(5)}) == 1  # asked again: the same answer


def test_the_agents_reset_reaches_every_component() -> None:
    e = embedded_perception_set(CATEGORIES, PerceptionNoise(scorer=ScorerNoise()), 1)
    assert isinstance(e.detector, EpisodeKeyedDetector)
    e.detector.reset(5)
    assert isinstance(e.scorer, NoisyScorer) and e.scorer.draws.episode_key == 5
    assert e.detector.inner.episode_key == 5  # type: ignore[attr-defined]


def test_no_noise_gives_the_plain_backends() -> None:
    e = embedded_perception_set(CATEGORIES, PerceptionNoise(), 0)
    assert type(e.scorer) is SemanticScorer and type(e.rooms) is SemanticRoomClassifier
    assert type(e.tagger) is SemanticTagger and e.doorframes.noise is None
    regions = split_by_doorframes(observation(BEDROOM), CATEGORIES)
    assert e.doorframes.perturb(observation(BEDROOM), regions) is regions


# ---------------------------------------------------------------- rates
def test_scorer_noise_has_the_configured_spread() -> None:
    scorer = NoisyScorer(SemanticScorer(CATEGORIES), ScorerNoise(sigma=0.1, distractor_share=0.0), NoiseDraws(2))
    scores = np.array([scorer.score(v, "towel") for v in _views(BATHROOM)])
    assert SemanticScorer(CATEGORIES).score(observation(BATHROOM), "towel") == 1.0  # a towel in full view
    # clipped at 1: the half below 1 is a half-normal of std 0.1
    below = 1.0 - scores[scores < 1.0]
    assert 0.45 < below.size / DRAWS < 0.55
    assert abs(math.sqrt(np.mean(below**2)) - 0.1) < 0.01


def test_distractors_are_the_configured_share_and_last_the_episode() -> None:
    draws = NoiseDraws(9)
    scorer = NoisyScorer(SemanticScorer(CATEGORIES), ScorerNoise(distractor_share=0.3), draws)
    pairs = [(t, c) for t in DEFAULT_PRIORS.categories for c in DEFAULT_PRIORS.categories]
    flags = [scorer.is_distractor(t, c) for t, c in pairs]
    assert 0.25 < np.mean(flags) < 0.35
    assert not any(scorer.is_distractor(t, t) for t in DEFAULT_PRIORS.categories)
    assert [scorer.is_distractor(t, c) for t, c in pairs] == flags  # the same all episode
    draws.reset(1)
    assert [scorer.is_distractor(t, c) for t, c in pairs] != flags  # another episode, other distractors


def test_a_distractor_in_view_raises_the_score() -> None:
    target = "bed"  # a bathroom view holds nothing for a bed
    base = SemanticScorer(CATEGORIES).score(observation(BATHROOM), target)
    scorer = NoisyScorer(SemanticScorer(CATEGORIES), ScorerNoise(sigma=0.0, distractor_share=1.0,
                                                                 distractor_relevance=0.5), NoiseDraws())
    assert base == 0.0 and scorer.score(observation(BATHROOM), target) == pytest.approx(0.5)


def test_room_confusion_rate_and_confidence() -> None:
    inner = SemanticRoomClassifier(CATEGORIES)
    truth, p = inner.classify(observation(BATHROOM))
    rooms = NoisyRoomClassifier(inner, RoomNoise(confusion_probability=0.3, confidence_scale=0.8), NoiseDraws(4))
    answers = [rooms.classify(v) for v in _views(BATHROOM)]
    wrong = [s for r, s in answers if r != truth]
    assert 0.26 < len(wrong) / DRAWS < 0.34 and all(0.2 <= s <= 0.6 for s in wrong)
    assert all(s == pytest.approx(0.8 * p) for r, s in answers if r == truth)
    assert len({r for r, _ in answers}) > 3  # confused with several room types
    assert rooms.classify(observation(frame())) == ("unknown", 0.0)  # nothing in view: nothing to confuse


def test_tagger_misses_and_spurious_tags() -> None:
    inner = SemanticTagger(CATEGORIES)
    truth = inner.tags(observation(BATHROOM))
    tagger = NoisyTagger(inner, TaggerNoise(miss_probability=0.2, spurious_rate=0.5), NoiseDraws(5))
    answers = [tagger.tags(v) for v in _views(BATHROOM)]
    kept = sum(len([t for t in a if t in truth]) for a in answers) / (DRAWS * len(truth))
    spurious = np.mean([len([t for t in a if t not in truth]) for a in answers])
    assert 0.77 < kept < 0.83 and 0.45 < spurious < 0.55
    mask = np.zeros(BATHROOM.shape, bool)
    mask[:, : W // 2] = True  # another region of the same frame draws otherwise
    assert [tagger.tags(v, mask) for v in _views(BATHROOM, 50)] != answers[:50]


def test_doorframe_misses_and_false_doors() -> None:
    semantic = frame((9, 5, 8, 10, 30), (10, 5, 8, 50, 70))  # two lintels
    noise = DoorframeNoise(miss_probability=0.2, false_rate=0.1)
    noiser = DoorframeNoiser(noise, NoiseDraws(6))
    doors, false = 0, 0
    for v in _views(semantic):
        regions = noiser.perturb(v, split_by_doorframes(v, CATEGORIES))
        assert regions[0].col_start == 0 and regions[-1].col_end == W
        assert all(a.col_end == b.col_start for a, b in itertools.pairwise(regions))
        doors += sum(r.kind == "door" and r.door_instance_id is not None for r in regions)
        false += sum(r.kind == "door" and r.door_instance_id is None for r in regions)
    assert 0.77 < doors / (2 * DRAWS) < 0.83
    assert 0.02 < false / DRAWS < 0.1  # a false door only lands between the true ones and beside them


# ---------------------------------------------------------------- detector: seen-dependent misses, persistent FPs
def _with_depth(semantic: np.ndarray, depth_m: np.ndarray, step: int = 0):
    return dataclasses.replace(observation(semantic, step), depth_m=depth_m.astype(np.float32))


def _mask(r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    mask = np.zeros((H, W), bool)
    mask[r0:r1, c0:c1] = True
    return mask


@pytest.mark.parametrize(("case", "mask", "nearer", "expected"), [
    ("free all round", _mask(20, 30, 20, 30), None, 0.0),
    ("a nearer object along its left side", _mask(20, 30, 20, 30), (slice(0, H), slice(0, 20)), 12 / 44),
    ("everything around nearer", _mask(20, 30, 20, 30), (slice(0, H), slice(0, W)), 1.0),
    ("cut by the image's left edge", _mask(20, 30, 0, 10), None, 10 / (10 + 32)),
])  # fmt: skip
def test_occluded_share(case, mask, nearer, expected) -> None:
    depth = np.full((H, W), 3.0)
    if nearer is not None:
        depth[nearer] = 1.0
    depth[mask] = 3.0
    assert occluded_share(mask, depth, 0.3) == pytest.approx(expected), case
    assert occluded_share(np.zeros((H, W), bool), depth, 0.3) == 0.0


@pytest.mark.parametrize(("noise", "area_px", "depth_m", "expected"), [
    (DetectorNoise(), 4, 9.0, 0.0),  # every term off by default
    (DetectorNoise(far_miss_per_m=0.1, far_range_m=3.0), 400, 5.0, 0.2),
    (DetectorNoise(far_miss_per_m=0.1, far_range_m=3.0), 400, 2.0, 0.0),
    (DetectorNoise(far_miss_per_m=0.1, far_range_m=3.0), 400, 0.0, 0.0),  # no valid depth: no distance term
    (DetectorNoise(small_miss_probability=0.5, small_area_frac=0.01), 24, 1.0, 0.25),  # half the small area
    (DetectorNoise(small_miss_probability=0.5, small_area_frac=0.01), 48, 1.0, 0.0),
    (DetectorNoise(far_miss_per_m=0.5, far_range_m=1.0, small_miss_probability=0.5, small_area_frac=0.01), 24,
     2.0, 1 - 0.75 * 0.5),  # independent terms
])  # fmt: skip
def test_seen_miss_probability(noise, area_px, depth_m, expected) -> None:
    mask = np.zeros((H, W), bool)
    mask.flat[:area_px] = True
    depth = np.full((H, W), depth_m)
    assert seen_miss_probability(mask, depth, noise) == pytest.approx(expected)


def _recall(noise: DetectorNoise, semantic: np.ndarray, depth: np.ndarray, instance_id: int) -> float:
    detector = SemanticDetector(CATEGORIES, noise, 3)
    category = CATEGORIES[instance_id]
    hits = [any(d.instance_id == instance_id for d in detector.detect(_with_depth(semantic, depth, k), [category]))
            for k in range(DRAWS)]
    return float(np.mean(hits))


def test_detector_misses_rise_with_distance_size_and_occlusion() -> None:
    perfect = DetectorNoise.perfect().model_dump()
    near, far = np.full((H, W), 2.0), np.full((H, W), 5.0)
    toilet = frame((3, 20, 40, 20, 40))  # 400 px, free all round
    by_distance = DetectorNoise(**perfect | {"far_miss_per_m": 0.2, "far_range_m": 3.0})
    assert _recall(by_distance, toilet, near, 3) == 1.0
    assert 0.56 < _recall(by_distance, toilet, far, 3) < 0.64  # P(miss) 0.4 at 5 m
    by_size = DetectorNoise(**perfect | {"small_miss_probability": 0.8, "small_area_frac": 400 / (H * W) * 2,
                                         "min_pixels": 1})
    assert 0.56 < _recall(by_size, toilet, near, 3) < 0.64  # half the small area: P(miss) 0.4
    assert _recall(by_size, frame((3, 0, 60, 0, 40)), near, 3) == 1.0  # large
    by_occlusion = DetectorNoise(**perfect | {"occluded_miss_probability": 0.6})
    hidden = near.copy()
    hidden[:, :20] = 1.0  # a nearer object along the toilet's left side
    share = occluded_share(toilet == 3, hidden, by_occlusion.occlusion_margin_m)
    assert share == pytest.approx(22 / 84)
    assert abs(_recall(by_occlusion, toilet, hidden, 3) - (1 - 0.6 * share)) < 0.03
    assert _recall(by_occlusion, toilet, near, 3) == 1.0


def test_persistent_false_positives_last_the_episode() -> None:
    noise = DetectorNoise(**DetectorNoise.perfect().model_dump() | {"persistent_false_share": 0.5})
    detector = SemanticDetector(CATEGORIES, noise, 8)
    objects = [i for i, c in CATEGORIES.items() if c not in ("wall", "floor", "door_frame", "stairs")]

    def mistaken() -> set[tuple[int, str]]:
        wanted = ["toilet", "bed", "chair", "stairs"]
        return {(i, c) for i in objects for c in detector.persistent_categories(i, wanted)}

    first = mistaken()
    assert first and all(CATEGORIES[i] != c for i, c in first)  # never its own category
    assert mistaken() == first  # fixed for the episode
    shares = [len(mistaken()) / (3 * len(objects) - 3)]
    detector.reset(1)
    assert mistaken() != first  # another episode, other look-alikes
    assert not any(detector.persistent_categories(i, ["stairs", "railing"]) for i in objects)  # never structure
    for episode in range(2, 30):
        detector.reset(episode)
        shares.append(len(mistaken()) / (3 * len(objects) - 3))
    assert 0.42 < np.mean(shares) < 0.58
    # In view, a look-alike is reported as the target on every frame, with its own mask and id.
    every = SemanticDetector(CATEGORIES, noise.model_copy(update={"persistent_false_share": 1.0}), 8)
    for step in range(20):
        found = every.detect(observation(BATHROOM, step), ["bed"])
        assert sorted(d.instance_id or 0 for d in found) == [3, 4, 5] and {d.category for d in found} == {"bed"}
        assert all(noise.persistent_score_range[0] <= d.score <= noise.persistent_score_range[1] for d in found)
        assert all(d.pixel_count == int(np.count_nonzero(np.equal(BATHROOM, d.instance_id))) for d in found)


def test_the_noisy_detector_run_keeps_its_levels() -> None:
    noise = DetectorNoise()  # benchmarks/agent.py aerr_noisy: the new terms are off
    assert not noise.seen_dependent and noise.persistent_false_share == 0.0
    realistic = REALISTIC.detector
    assert realistic is not None and realistic.seen_dependent and realistic.persistent_false_share > 0


# ---------------------------------------------------------------- scaled noise (sweeps)
def test_scaled_noise() -> None:
    realistic = PerceptionNoise(preset="realistic")
    assert scaled_preset(realistic, 1.0) == REALISTIC.resolved().model_copy(update={"preset": "none"})
    zero = scaled_preset(realistic, 0.0)
    assert zero.detector is not None and zero.detector.miss_probability == 0 == zero.detector.persistent_false_share
    assert zero.rooms is not None and zero.rooms.confidence_scale == 1.0 and zero.scorer is not None
    assert zero.scorer.sigma == 0.0
    big = scaled_preset(realistic, 4.0)
    assert big.detector is not None and big.detector.miss_probability == 1.0  # clipped to its bound
    assert all(sum(row.values()) <= 1 + 1e-9 for row in big.detector.confusion.values())  # renormalised
    assert big.tagger is not None and big.tagger.spurious_rate == pytest.approx(1.2)
    assert big.rooms is not None and 0 < big.rooms.confidence_scale < RoomNoise().confidence_scale
    half = scaled_noise(DoorframeNoise(), 0.5)
    assert half == DoorframeNoise(miss_probability=0.1, false_rate=0.025)
    with pytest.raises(ValueError):
        scaled_noise(DoorframeNoise(), -1.0)


# ---------------------------------------------------------------- perturb_regions (pure)
def _bands(regions: list[ImageRegion]) -> list[tuple[int, int, str]]:
    return [(r.col_start, r.col_end, r.kind) for r in regions]


@pytest.mark.parametrize(("missed", "false_door", "expected"), [
    (set(), None, [(0, 10, "side"), (10, 30, "door"), (30, 50, "side"), (50, 70, "door"), (70, 80, "side")]),
    ({1}, None, [(0, 50, "side"), (50, 70, "door"), (70, 80, "side")]),
    ({1, 3}, None, [(0, 80, "view")]),
    ({1, 3}, (35, 45), [(0, 35, "side"), (35, 45, "door"), (45, 80, "side")]),
    (set(), (25, 45), [(0, 10, "side"), (10, 30, "door"), (30, 45, "door"), (45, 50, "side"), (50, 70, "door"),
                       (70, 80, "side")]),
    (set(), (12, 20), [(0, 10, "side"), (10, 30, "door"), (30, 50, "side"), (50, 70, "door"), (70, 80, "side")]),
])  # fmt: skip
def test_perturb_regions(missed, false_door, expected) -> None:
    regions = split_by_doorframes(observation(frame((9, 5, 8, 10, 30), (10, 5, 8, 50, 70))), CATEGORIES)
    out = perturb_regions(regions, K, missed, false_door)
    assert _bands(out) == expected
    assert all(r.span_rad > 0 for r in out)


def test_a_false_door_in_an_empty_view_splits_it() -> None:
    view = split_by_doorframes(observation(BATHROOM), CATEGORIES)
    assert _bands(view) == [(0, W, "view")]
    out = perturb_regions(view, K, (), (60, 80))
    assert _bands(out) == [(0, 60, "side"), (60, 80, "door")] and out[1].door_instance_id is None
    assert out[1].bearing_rad < 0 < out[0].bearing_rad  # right of the image: negative bearing


# ---------------------------------------------------------------- config
def test_preset_resolution_and_overrides() -> None:
    assert not PerceptionNoise().active and PerceptionNoise().resolved() == PerceptionNoise()
    realistic = PerceptionNoise(preset="realistic").resolved()
    assert all(getattr(realistic, c) == getattr(REALISTIC, c) is not None
               for c in ("detector", "scorer", "rooms", "tagger", "doorframes"))
    mixed = PerceptionNoise(preset="realistic", rooms=RoomNoise(confusion_probability=0.5)).resolved()
    assert mixed.rooms is not None and mixed.rooms.confusion_probability == 0.5 and mixed.tagger == TaggerNoise()
    alone = PerceptionNoise(scorer=ScorerNoise()).resolved()
    assert alone.scorer == ScorerNoise() and alone.detector is None and alone.rooms is None


@pytest.mark.parametrize("block", [
    {"preset": "noisy"},
    {"rooms": {"confusion_probability": 1.5}},
    {"scorer": {"sigma": -0.1}},
    {"tagger": {"miss_rate": 0.1}},
    {"doorframes": {"false_width_frac": [0.4, 0.2]}},
    {"rooms": {"confused_score_range": [0.5, 1.2]}},
    {"detector": {"confusion": {"chair": {"sofa": 0.9, "bed": 0.3}}}},
])  # fmt: skip
def test_invalid_noise_blocks_are_refused(block) -> None:
    with pytest.raises(ValidationError):
        PerceptionNoise.model_validate(block)


def test_the_run_config_selects_the_preset(tmp_path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text("agent: aerr\nperception:\n  noise:\n    preset: realistic\n    tagger: {spurious_rate: 1.0}\n")
    config = load_config(RunConfig, path)
    noise = config.perception.noise.resolved()
    assert noise.rooms == RoomNoise() and noise.tagger == TaggerNoise(spurious_rate=1.0)
    path.write_text("agent: aerr\nperception:\n  noise:\n    preset: perfect\n")
    with pytest.raises(ConfigError, match="preset"):
        load_config(RunConfig, path)
    with pytest.raises(ValueError, match="embedded"):
        PerceptionBackendConfig(backend="transformers", noise={"preset": "realistic"})
    assert load_config(RunConfig).perception.noise == PerceptionNoise()


def test_the_factory_builds_the_noisy_agent(tmp_path) -> None:
    from aerrnav.agent.aerr import AerrAgent
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.houses import HouseConfig, generate_house

    scene = generate_house(1, HouseConfig(n_floors=(2, 2)))
    perception = PerceptionBackendConfig(noise=PerceptionNoise(preset="realistic"))
    agent = make_aerr_agent(scene, "aerr", perception=perception)
    assert isinstance(agent, AerrAgent)
    b = agent.backends
    assert isinstance(b.scorer, NoisyScorer) and isinstance(b.rooms, NoisyRoomClassifier)
    assert isinstance(b.tagger, NoisyTagger) and b.doorframes.noise == DoorframeNoise()
    assert b.detector.inner.noise == REALISTIC.detector  # type: ignore[attr-defined]
    plain = make_aerr_agent(scene, "aerr")
    assert isinstance(plain, AerrAgent) and type(plain.backends.scorer) is SemanticScorer


def test_the_cli_selects_the_preset(tmp_path) -> None:
    import yaml
    from aerrnav.agent.cli import app
    from typer.testing import CliRunner

    from tests.test_cli_errors import EPISODES

    args = ["run", "--episodes", str(EPISODES), "--out", str(tmp_path / "o"), "--agent", "aerr", "--limit", "0"]
    result = CliRunner().invoke(app, [*args, "--noise", "realistic"])
    assert result.exit_code == 0, result.output
    saved = yaml.safe_load((tmp_path / "o" / "config.yaml").read_text())
    assert saved["perception"]["noise"]["preset"] == "realistic"
    refused = CliRunner().invoke(app, [*args, "--noise", "noisy"])
    assert refused.exit_code == 2 and "Traceback" not in refused.output
    assert [line for line in refused.output.splitlines() if line.startswith("error: ")]
