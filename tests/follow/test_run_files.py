"""The sim's run files: the config it writes loads strictly and declares its speed limits."""
import math

from follow.simulation.run import SimOptions
from follow.simulation.run_files import write_run_files
from services.controller.loop import ControllerConfig
from services.hardware.service import HardwareConfig
from shared import config as configlib


def test_the_sim_declares_the_design_speed_limits_the_code_does_not_default_to(tmp_path):
    """Issue 18 item 6: the defaults are the robot's safe 0.7 m/s; the sim (scenarios at
    1-1.5 m/s) declares the thesis's design maxima in its own config."""
    raw = configlib.load_file(write_run_files(SimOptions(), tmp_path))
    controller = configlib.section(ControllerConfig, raw["controller"], "controller")
    hardware = configlib.section(HardwareConfig, raw["hardware"], "hardware")
    for limits in (controller.limits, hardware.limits):
        assert (limits.v_max_m_s, limits.v_reverse_max_m_s) == (2.0, 0.5)
        assert math.isclose(limits.omega_max_rad_s, math.pi / 2)
    assert ControllerConfig().limits.v_max_m_s == HardwareConfig().limits.v_max_m_s == 0.7
