"""The whole configuration: one frozen record per section."""

from __future__ import annotations

from dataclasses import dataclass

from .attack import AttackConfig
from .domain import DomainConfig
from .frames import FramesConfig
from .learn import LearnConfig
from .logs import IngestConfig, SimulateConfig, TopicsConfig
from .run import RunConfig
from .schema import spec
from .sensors import RangeConfig, SoundConfig


@dataclass(frozen=True)
class Config:
    """A whole rirl configuration."""

    domain: DomainConfig = spec(help="the expert's MDP")
    sound: SoundConfig = spec(help="the microphone: loudness, sampling, noise")
    range: RangeConfig = spec(help="the range finder: sightings or LaserScan")
    simulate: SimulateConfig = spec(help="rirl simulate: the expert's run")
    topics: TopicsConfig = spec(help="topic names in the logs")
    ingest: IngestConfig = spec(help="rirl ingest: epochs, windows, sources")
    frames: FramesConfig = spec(help="the map frame, and sensors' poses in it")
    learn: LearnConfig = spec(help="rirl learn: methods, E-step, M-step, observation model")
    run: RunConfig = spec(help="rirl run: the logs to learn from and the report directory")
    attack: AttackConfig = spec(help="rirl attack: the penetration experiment (patrol domain)")

    def check(self, path: str) -> None:
        """What one section's settings need of another's."""
        from ..errors import ConfigError

        if self.sound.calibrate:
            if self.sound.likelihood != "samples":
                raise ConfigError("sound.calibrate: needs sound.likelihood samples (the params "
                                  "likelihood fits each epoch at a fixed loudness)")
            if self.learn.estep != "exact":
                raise ConfigError(f"sound.calibrate: needs learn.estep exact (the gain step "
                                  f"takes the exact pairwise posterior), not {self.learn.estep}")
