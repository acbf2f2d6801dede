"""Run configuration: validated, frozen, with partial YAML overrides; saved next to results."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml
from aerrnav.agent.perception_noise import PerceptionNoise
from aerrnav.datasets.episode_gen import EpisodeGenConfig
from aerrnav.datasets.habitat_env import HabitatConfig
from aerrnav.datasets.houses import HouseConfig
from aerrnav.datasets.simulator import SimConfig
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

ConfigT = TypeVar("ConfigT", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration file is unreadable or does not validate."""


class ReasonerBackendConfig(BaseModel):
    """Which backend answers the reasoner's questions (the paper's MLLM role).

    rule: the embedded commonsense reasoner (offline, deterministic); openai: any server that
    speaks OpenAI's chat-completions protocol (OpenAI, vLLM, Ollama, ...), needing the
    `reasoner` extra. Either way answers are validated and garbage falls back (counted).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    backend: Literal["rule", "openai"] = Field("rule", description="rule: embedded; openai: chat-completions server.")
    base_url: str | None = Field(
        None, description="The server's API root, e.g. http://localhost:8000/v1 (vLLM), http://localhost:11434/v1 "
                          "(Ollama); None: OpenAI's own.",
    )
    model: str = Field("gpt-4o", min_length=1, description="Model name as the server knows it.")
    timeout_s: float = Field(30.0, gt=0, description="Limit of one request, connect to last byte (s).")
    max_retries: int = Field(3, ge=0, description="Retries after a timeout, connection error, HTTP 429 or 5xx.")
    retry_backoff_s: float = Field(
        1.0, ge=0, description="Wait before the first retry (s); it doubles before each further one.",
    )
    api_key_env: str = Field(
        "OPENAI_API_KEY", pattern=r"^[A-Za-z_][A-Za-z0-9_]*$",
        description="Environment variable the API key is read from (the key itself is never configured, saved or "
                    "logged); unset: no key, as local servers want.",
    )
    cache_dir: Path | None = Field(
        None, description="Answers are cached here, keyed by model and request (a re-run is identical and makes no "
                          "call); None: no cache.",
    )
    temperature: float = Field(0.0, ge=0, le=2, description="Sampling temperature (0: the most repeatable).")
    max_tokens: int = Field(300, ge=1, description="Most tokens of one answer.")
    images: bool = Field(
        True, description="Send the question's images (region crops, keypoint thumbnails, the current view).",
    )
    image_format: Literal["png", "jpeg"] = Field("png", description="Encoding of the images' data URLs.")
    json_mode: bool = Field(
        True, description="Ask for response_format json_object; a server that rejects it gets plain requests.",
    )


class PerceptionBackendConfig(BaseModel):
    """Which backends see for the agent (the paper's Grounding-DINO/SAM, BLIP-2, Places365, RAM roles).

    embedded: the offline backends over the simulator's semantic image (agent/embedded_perception.py);
    transformers: real models on the RGB image (agent/hf_perception.py, the `perception` extra). Each model
    is a Hugging Face hub id or a local folder holding what `save_pretrained` writes (model and processor).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    backend: Literal["embedded", "transformers"] = Field(
        "embedded", description="embedded: semantic-image stand-ins; transformers: models on the RGB image.")
    detector: str = Field(
        "google/owlv2-base-patch16-ensemble", min_length=1,
        description="Open-vocabulary detector (OWLv2, OWL-ViT or Grounding-DINO): hub id or local folder.")
    masks: str | None = Field(
        "facebook/sam-vit-base", description="SAM prompted with the detector's boxes: hub id or local folder; "
                                             "None: each box is its mask.")
    scorer: str = Field(
        "openai/clip-vit-base-patch32", min_length=1,
        description="CLIP or SigLIP: image-text scores, and zero-shot room types and tags: hub id or local folder.")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="auto: cuda when torch sees a GPU.")
    half_precision: bool = Field(True, description="float16 weights and inputs on CUDA (CPU always float32).")
    cache_dir: Path | None = Field(None, description="Hugging Face cache folder; None: the default (HF_HOME).")
    local_files_only: bool = Field(False, description="Never ask the hub; only local folders and the cache.")
    detection_threshold: float = Field(0.2, ge=0, le=1, description="Least detector score a box is kept at.")
    text_threshold: float = Field(0.25, ge=0, le=1, description="Grounding-DINO: least token score of a phrase.")
    max_detections: int = Field(20, ge=1, description="Most boxes kept per frame, highest scores first.")
    detector_template: str = Field("{}", description="Detector query of a category ({} is its name).")
    scorer_template: str = Field("a photo of a {}.", description="Scorer prompt of a target category.")
    room_template: str = Field("a photo of a {}.", description="Room classifier prompt of a room type.")
    tag_template: str = Field("a photo of a {}.", description="Tagger prompt of an object category.")
    room_types: tuple[str, ...] | None = Field(
        None, description="Room types the classifier chooses from; None: the commonsense priors' (agent/priors.py).")
    tag_categories: tuple[str, ...] | None = Field(
        None, description="Categories the tagger chooses from; None: the priors' categories, stairs, railing, "
                          "door frame.")
    tag_threshold: float = Field(0.5, ge=0, le=1, description="Least scorer score a tag is given at.")
    max_tags: int = Field(8, ge=1, description="Most tags of one view, highest scores first.")
    cosine_range: tuple[float, float] = Field(
        (0.15, 0.35), description="CLIP: image-text cosines mapped linearly onto [0, 1] (clipped); SigLIP's own "
                                  "sigmoid needs none.")
    text_batch_size: int = Field(64, ge=1, description="Prompts encoded per forward pass (each is encoded once).")
    noise: PerceptionNoise = Field(
        default_factory=PerceptionNoise,
        description="embedded: seeded noise of each component (agent/perception_noise.py), e.g. {preset: realistic} "
                    "or {rooms: {confusion_probability: 0.5}}; off by default.")

    @model_validator(mode="after")
    def _ordered_range(self) -> PerceptionBackendConfig:
        if not self.cosine_range[0] < self.cosine_range[1]:
            raise ValueError("cosine_range must be (low, high) with low < high")
        if self.noise.active and self.backend != "embedded":
            raise ValueError("noise perturbs the embedded backends only (perception.backend: embedded)")
        return self


class EnvConfig(BaseModel):
    """Which simulator runs the episodes: the embedded one, or habitat-sim (datasets/habitat_env.py) when
    installed. Either way the sensors and body are `sim`'s and the metrics use our navigation graph."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    backend: Literal["embedded", "habitat"] = Field(
        "embedded", description="embedded: the Open3D raycasting simulator; habitat: habitat-sim (not on PyPI).")
    habitat: HabitatConfig = Field(default_factory=HabitatConfig, description="habitat-sim settings (backend habitat).")


class RunConfig(BaseModel):
    """Everything a batch run depends on."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    agent: Literal["oracle", "aerr", "exp", "exp_rec", "exp_rem", "semantic_only", "uncertainty_only", "fixed_no_mllm",
                   "fixed_mllm", "dynamic_no_mllm", "nearest_frontier", "greedy_value"] = Field(
        "oracle", description="Which agent runs the episodes: the oracle or an AERR preset (agent/aerr_config.py)."
    )
    noisy_detector: bool = Field(False, description="AERR presets: the embedded detector with its noise model.")
    success_distance_m: float = Field(
        0.1, gt=0, description="STOP within this geodesic distance of a view point succeeds (m); paper/ASCENT 0.1."
    )
    seed: int = Field(0, description="Seed of the simulator's noise models.")
    aerr: dict[str, Any] = Field(
        default_factory=dict,
        description="AERR presets: a partial AerrConfig laid over the preset (agent/aerr_config.py), e.g. "
                    "{strict: true} or {explore: {floor_budget_steps: 0}}; validated when the agent is built.",
    )
    sim: SimConfig = Field(default_factory=SimConfig, description="Simulator settings.")
    env: EnvConfig = Field(default_factory=EnvConfig, description="Which simulator: embedded or habitat.")
    reasoner: ReasonerBackendConfig = Field(
        default_factory=ReasonerBackendConfig, description="AERR presets: the reasoner's backend."
    )
    perception: PerceptionBackendConfig = Field(
        default_factory=PerceptionBackendConfig, description="AERR presets: the perception backends."
    )

    @model_validator(mode="after")
    def _noise_needs_the_embedded_detector(self) -> RunConfig:
        if self.noisy_detector and self.perception.backend != "embedded":
            raise ValueError("noisy_detector perturbs the embedded detector only (perception.backend: embedded)")
        return self

    @model_validator(mode="after")
    def _aerr_overrides_validate(self) -> RunConfig:
        if self.aerr and self.agent != "oracle":
            from aerrnav.agent.factory import preset_config

            try:
                preset_config(self.agent, self.aerr)
            except ConfigError as err:
                raise ValueError(str(err)) from err
        return self


class WorldConfig(BaseModel):
    """Scene and episode generation settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    house: HouseConfig = Field(default_factory=HouseConfig, description="Procedural house ranges.")
    episodes: EpisodeGenConfig = Field(default_factory=EpisodeGenConfig, description="Episode drawing.")
    sim: SimConfig = Field(default_factory=SimConfig, description="Simulator (body, navigation graph) settings.")


def merge_overrides(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        out[key] = merge_overrides(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config(cls: type[ConfigT], path: str | Path | None = None, **overrides: Any) -> ConfigT:
    """Defaults of `cls`, overridden by a (partial) YAML file, then by keyword overrides."""
    data: dict[str, Any] = cls().model_dump()
    if path is not None:
        try:
            loaded = yaml.safe_load(Path(path).read_text()) or {}
        except FileNotFoundError as err:
            raise ConfigError(f"{path}: config file not found") from err
        except UnicodeDecodeError as err:
            raise ConfigError(f"{path}: not a text file: {err}") from err
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML: {err}") from err
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: top level must be a mapping")
        data = merge_overrides(data, loaded)
    data = merge_overrides(data, {k: v for k, v in overrides.items() if v is not None})
    try:
        return cls.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{path or cls.__name__}: {err}") from err


def save_config(config: BaseModel, path: str | Path) -> None:
    """Write the resolved config as YAML."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False))
