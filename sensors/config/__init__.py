"""The configuration's schema and its validation: pure, standard library only, no I/O.

Every package may import it (it imports nothing of the project); companion/config.py reads
the files and assembles every section's settings into one configuration. A problem names its
key (``[vehicle].mass_kg: expected a finite number > 0, got -1``) and a file's problems are
reported at once (ConfigError).

- section: ``Section``, one TOML table read key by key, its problems collected;
- setting: ``setting()``, a setting declared once as a dataclass field (default, unit,
  bounds, help), and ``read_settings()``, the one reader of such dataclasses;
- schema: the core sections ([vehicle], [[lidars]], [uwb]), their readers and ``Config``;
- docs: the declarations as Markdown tables (docs/configuration.md).

Outside this package import from ``sensors.config``; each section's own settings dataclass
lives with its owner (``EstimatorSettings``, ``MpcSettings``, ``ModesConfig``, ...), with a
``read_...(section)`` that appends its problems to the file's list.
"""

from sensors.config.schema import (
    Config,
    LidarMount,
    Thruster,
    Uwb,
    UwbAnchor,
    Vec3,
    Vehicle,
    read_lidars,
    read_uwb,
    read_vehicle,
)
from sensors.config.section import ConfigError, Section
from sensors.config.setting import (
    DEGREES,
    MILLISECONDS,
    REQUIRED,
    Conversion,
    declared,
    read_settings,
    setting,
)

__all__ = [
    "DEGREES",
    "MILLISECONDS",
    "REQUIRED",
    "Conversion",
    "declared",
    "read_settings",
    "setting",
    "Config",
    "ConfigError",
    "LidarMount",
    "Section",
    "Thruster",
    "Uwb",
    "UwbAnchor",
    "Vec3",
    "Vehicle",
    "read_lidars",
    "read_uwb",
    "read_vehicle",
]
