"""The sim world's realism settings (config section ``[world]``) and the body model the world and the sim camera share.

``follow sim --world ideal|realistic`` picks a preset (:func:`world_preset`); each part is
also a key of ``[world]``:

- ``people``: other pedestrians (0 in the ideal world, 3 in the realistic one) on their own
  paths: one crosses between the robot and the target every 20 s, one walks beside the
  target for a few seconds, one passes the other way (services/sim/people.py);
- ``lighting``: global brightness +-40 % over seconds, a moving shadow band, and a camera
  auto-exposure that lags (services/capture/render/light.py);
- ``cloth``: the back of the target's shirt as a curved surface (0.25 m radius) with moving
  folds (1.2 cm) and a vertical gait bounce of +-2 cm (services/capture/render/cloth.py);
- ``sensor_errors``: odometry with a 2 % scale error, heading drift and noise
  (services/sim/odometry.py); PTU angles only from ``hardware/ptu_state``; perception given
  intrinsics 2 % off and a print width 3 % off (``follow sim`` writes its files so).

The world process (services/sim) and the sim camera (services/capture) both read this
section; neither imports the other. The body model below is what the world's visibility
truth (``SimTruth.target_visible``) and the camera's drawing of people agree on.
"""
from __future__ import annotations

from typing import Optional

import msgspec

WORLDS = ("ideal", "realistic")

#: Other pedestrians: a vertical cylinder of this radius and height (a person's shoulders
#: and height), drawn as a camera-facing billboard; the shirt spans SHIRT_Z_M in height.
BODY_RADIUS_M = 0.22
BODY_HEIGHT_M = 1.75
SHIRT_Z_M = (0.95, 1.60)

#: The target's gait bounce: vertical, +-2 cm, one period per step (half a stride).
BOUNCE_M = 0.02
STEP_M = 0.65


class WorldConfig(msgspec.Struct, forbid_unknown_fields=True):
    """Config section ``[world]``: ``name`` picks the preset (default the realistic world); a part
    left out takes the preset's value, a part given overrides it (``name = "ideal"`` alone is
    the ideal world; ``people = 0`` alone is the realistic world without other people)."""

    name: str = "realistic"
    people: Optional[int] = None
    lighting: Optional[bool] = None
    cloth: Optional[bool] = None
    sensor_errors: Optional[bool] = None

    def __post_init__(self) -> None:
        on = self.name != "ideal"
        self.people = (3 if on else 0) if self.people is None else self.people
        self.lighting = on if self.lighting is None else self.lighting
        self.cloth = on if self.cloth is None else self.cloth
        self.sensor_errors = on if self.sensor_errors is None else self.sensor_errors

    def validate(self) -> None:
        if self.name not in WORLDS:
            raise ValueError(f"unknown world {self.name!r}; choose one of {', '.join(WORLDS)}")
        if isinstance(self.people, bool) or not 0 <= self.people <= 8:
            raise ValueError(f"people must be 0..8, not {self.people}")

    def summary(self) -> dict:
        """The summary's ``world`` field."""
        return msgspec.structs.asdict(self)


def world_preset(name: str) -> WorldConfig:
    """The ``ideal`` world (today's best case: the target alone, constant light, a rigid
    plane, exact sensors) or the ``realistic`` one (every part on)."""
    config = WorldConfig(name)
    config.validate()
    return config
