"""The world's realism settings (shared/world.py): presets and refusals."""
import pytest

from shared.config import ConfigError, section
from shared.world import WorldConfig, world_preset


def test_the_ideal_world_has_every_part_off_and_the_realistic_every_part_on():
    assert world_preset("ideal").summary() == {"name": "ideal", "people": 0, "lighting": False, "cloth": False, "sensor_errors": False}
    assert world_preset("realistic").summary() == {"name": "realistic", "people": 3, "lighting": True, "cloth": True, "sensor_errors": True}
    assert WorldConfig() == world_preset("realistic")  # a missing [world] table is the realistic world


def test_each_part_is_its_own_config_key_and_the_rest_follow_the_name():
    config = section(WorldConfig, {"name": "realistic", "people": 5, "lighting": False}, "world")
    assert (config.people, config.lighting, config.cloth) == (5, False, True)
    assert section(WorldConfig, {"name": "ideal"}, "world") == world_preset("ideal")
    assert section(WorldConfig, {"name": "ideal", "cloth": True}, "world").summary()["cloth"] is True


@pytest.mark.parametrize("raw", [{"name": "moon"}, {"people": -1}, {"people": 9}, {"people": True}, {"shadows": True}])
def test_bad_world_tables_are_refused(raw):
    with pytest.raises(ConfigError):
        section(WorldConfig, raw, "world")
