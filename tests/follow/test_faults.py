"""``--inject`` faults (follow/simulation/faults.py): parsing, refusals, the garbage payloads."""
import pytest

from follow.simulation.faults import Fault


@pytest.mark.parametrize("text, kind, target, at", [("kill:perception@10", "kill", "perception", 10.0),
                                                    ("garbage@2.5", "garbage", "", 2.5),
                                                    ("serial-noise@0", "serial-noise", "", 0.0),
                                                    ("unplug:pioneer@7", "unplug", "pioneer", 7.0),
                                                    ("stall:controller@4", "stall", "controller", 4.0)])
def test_fault_parse(text, kind, target, at):
    fault = Fault.parse(text)
    assert (fault.kind, fault.target, fault.at_s, fault.duration_s) == (kind, target, at, 2.0)


@pytest.mark.parametrize("text", ["kill:nothing@1", "kill:perception", "garbage@-1", "garbage@nan", "unplug:ptu@3",
                                  "serial-noise:x@1", "explode@2", "kill:perception@soon", "stall@3", ""])
def test_fault_parse_refuses(text):
    with pytest.raises(ValueError):
        Fault.parse(text)
