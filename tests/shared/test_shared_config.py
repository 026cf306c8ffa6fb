"""shared/config.py: sections built strictly with msgspec, refusals naming the key, TOML written back."""
import math
from dataclasses import dataclass, field
from typing import Annotated

import msgspec
import pytest

from shared import config as configlib
from shared.config import ConfigError


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    bound: Annotated[float, msgspec.Meta(gt=0.0)] = 1.0

    def validate(self) -> None:
        if self.gain == 13.0:
            raise ValueError("gain 13 is unlucky")


@dataclass
class Outer:
    name: str = "a"
    count: int = 1
    names: list[str] = field(default_factory=list)
    inner: Inner = field(default_factory=Inner)


def test_a_section_takes_defaults_and_given_values():
    obj = configlib.section(Outer, {"count": 3, "inner": {"gain": 2, "bound": math.inf}}, "outer")
    assert obj == Outer(count=3, inner=Inner(gain=2.0, bound=math.inf))
    assert isinstance(obj.inner.gain, float)
    assert configlib.section(Outer, None, "outer") == Outer()


@pytest.mark.parametrize("raw, text", [
    ({"speed": 1}, "outer: unknown key(s) speed; known: count, inner, name, names"),
    ({"inner": {"zz": 1}}, "outer.inner: unknown key(s) zz"),
    ({"count": "3"}, "outer.count: expected an integer, got '3'"),
    ({"count": 3.0}, "outer.count: expected an integer, got 3.0"),
    ({"count": True}, "outer.count: expected an integer, got True"),
    ({"name": 1}, "outer.name: expected a string, got 1"),
    ({"names": "a"}, "outer.names: expected a list, got 'a'"),
    ({"names": ["a", 2]}, "outer.names[1]: expected a string, got 2"),
    ({"inner": {"gain": "fast"}}, "outer.inner.gain: expected a number, got 'fast'"),
    ({"inner": {"gain": math.inf}}, "outer.inner.gain: expected a finite number"),
    ({"inner": {"gain": math.nan}}, "outer.inner.gain: expected a finite number"),
    ({"inner": {"bound": -1.0}}, "outer.inner.bound: expected float > 0.0"),
    ({"inner": {"bound": math.nan}}, "outer.inner.bound"),
    ({"inner": {"gain": 13.0}}, "outer.inner: gain 13 is unlucky"),
    ({"inner": 3}, "outer.inner: expected a table, got 3"),
    ([1], "outer: expected a table, got list"),
])
def test_bad_values_are_refused_naming_the_key(raw, text):
    with pytest.raises(ConfigError) as error:
        configlib.section(Outer, raw, "outer")
    assert str(error.value).startswith(text)


def test_dump_toml_writes_what_load_file_reads_back_including_inf(tmp_path):
    config = {"controller": {"law": "hybrid", "rate_hz": 20.0, "gains": {"approach_max_rad": math.inf}},
              "capture": {"fps": 20, "seed": 0, "path": "a \"quoted\" name"}}
    path = tmp_path / "c.toml"
    path.write_text(configlib.dump_toml(config))
    assert configlib.load_file(path) == config


class Link(msgspec.Struct, forbid_unknown_fields=True):
    port: str = "/dev/null"
    baud: int = 9600


class Device(msgspec.Struct, forbid_unknown_fields=True):
    """A section as a msgspec Struct: built and refused the same way as a dataclass."""

    name: str = "d"
    link: Link = msgspec.field(default_factory=Link)
    rate_hz: float = 10.0

    def validate(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError("rate_hz must be positive")


def test_a_struct_section_is_built_and_refused_like_a_dataclass():
    assert configlib.section(Device, {"link": {"baud": 19200}}, "dev") == Device(link=Link(baud=19200))
    for raw, text in [({"speed": 1}, "dev: unknown key(s) speed; known: link, name, rate_hz"),
                      ({"link": {"parity": "n"}}, "dev.link: unknown key(s) parity"),
                      ({"link": {"baud": "fast"}}, "dev.link.baud: expected an integer, got 'fast'"),
                      ({"rate_hz": math.inf}, "dev.rate_hz: expected a finite number"),
                      ({"rate_hz": 0}, "dev: rate_hz must be positive")]:
        with pytest.raises(ConfigError) as error:
            configlib.section(Device, raw, "dev")
        assert str(error.value).startswith(text)
    assert configlib.to_dict(Device()) == {"name": "d", "link": {"port": "/dev/null", "baud": 9600}, "rate_hz": 10.0}
