"""Settings: the configuration, one frozen self-validating record per section.

Layering: these modules import nothing of the package but ``settings.schema`` and
``errors`` (yaml only in ``settings.loader``); the math never imports them.
"""

from .attack import AttackConfig
from .config import Config
from .domain import DEFAULT_PATROL_MAP, CorridorConfig, DomainConfig, PatrolConfig
from .frames import FramesConfig, StaticPose
from .learn import METHODS, LearnConfig
from .loader import apply_overrides, config_from_mapping, load_config, parse_override, read_yaml
from .logs import IngestConfig, SimulateConfig, TopicsConfig
from .run import RunConfig
from .sensors import RangeConfig, SoundConfig

__all__ = [
    "DEFAULT_PATROL_MAP", "METHODS", "AttackConfig", "Config", "CorridorConfig", "DomainConfig",
    "FramesConfig", "IngestConfig", "LearnConfig", "PatrolConfig", "RangeConfig", "RunConfig",
    "SimulateConfig", "SoundConfig", "StaticPose", "TopicsConfig", "apply_overrides",
    "config_from_mapping", "load_config", "parse_override", "read_yaml",
]
