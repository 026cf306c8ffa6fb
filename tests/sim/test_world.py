"""The world core stepping the real emulator cores, and the truth it reports."""
import math

import pytest

from services.hardware import arcos
from services.hardware.emulators import PioneerEmulator, PtuEmulator
from services.sim.world import SimConfig, World, parse_fault, target_truth
from shared.messages import Header, SimTruth


def make_world(**overrides) -> World:
    return World(SimConfig(**{"autostart": True, **overrides}), PioneerEmulator(), PtuEmulator())


def open_and_drive(robot: PioneerEmulator, v_mm_s: int, rvel_deg_s: int) -> None:
    """What a driver sends: the SYNC handshake, OPEN, ENABLE, VEL, RVEL."""
    for number in (arcos.SYNC0, arcos.SYNC1, arcos.SYNC2):
        robot.feed(arcos.command(number))
    robot.poll_output()
    for number, arg in ((arcos.OPEN, None), (arcos.ENABLE, 1), (arcos.VEL, v_mm_s), (arcos.RVEL, rvel_deg_s)):
        robot.feed(arcos.command(number, arg))


def test_start_places_the_camera_behind_the_torso_at_the_start_distance():
    world = make_world(start_distance_m=1.8)
    truth = world.truth(Header(0, 0.0, 0.0))
    assert (truth.robot_x_m, truth.robot_y_m, truth.robot_theta_rad, truth.pan_rad) == (0.0, 0.0, 0.0, 0.0)
    target = target_truth(truth)
    # The PTU was tilted to centre the torso (1.3 m) from the camera (1.2 m): within a PTU count.
    assert target.tx_m == pytest.approx(0.0, abs=1e-9)
    assert abs(target.ty_m) < 1.8 * 185.1428 / 206265 + 1e-6
    assert target.tz_m == pytest.approx(math.hypot(1.8, 0.1), abs=1e-3)
    assert target.range_m == pytest.approx(1.8) and target.bearing_rad == pytest.approx(0.0)
    assert target.yaw_rad == pytest.approx(0.0, abs=1e-9)


def test_the_person_walks_away_from_a_robot_that_stays():
    world = make_world(scenario="straight", speed_m_s=1.0)
    for _ in range(300):
        world.step(0.01)
    target = target_truth(world.truth(Header(0, 0.0, 0.0)))
    assert world.t_s == pytest.approx(3.0)
    assert target.range_m == pytest.approx(1.5 + 2.5, abs=0.05)  # 1 s ramp (0.5 m) + 2 s at 1 m/s
    truth = world.truth(Header(0, 0.0, 0.0))
    assert (truth.robot_x_m, truth.robot_y_m) == (0.0, 0.0)


def test_robot_driven_through_the_emulator_moves_in_the_truth():
    world = make_world(scenario="circle", speed_m_s=0.5)
    open_and_drive(world.pioneer, 400, 20)
    for _ in range(200):
        world.step(0.01)
        world.pioneer.feed(arcos.command(arcos.PULSE))  # keep the firmware watchdog fed
    truth = world.truth(Header(0, 0.0, 0.0))
    assert truth.robot_theta_rad == pytest.approx(math.radians(20) * 2.0, abs=0.1)  # accel limits eat a little
    assert truth.robot_x_m > 0.5 and truth.robot_y_m > 0.05
    assert world.pioneer.sips_sent >= 19  # SIPs every 100 ms while open


def test_ptu_commands_turn_the_camera_and_the_bearing_is_measured_from_the_base():
    world = make_world(scenario="circle", speed_m_s=1.0)
    for _ in range(400):
        world.step(0.01)
    truth = world.truth(Header(0, 0.0, 0.0))
    before = target_truth(truth)
    assert before.bearing_rad > 0.3  # the person walked off to the left
    world.ptu.feed(b"PP%d " % round(before.bearing_rad / world.ptu.pan.rad_per_count))
    for _ in range(200):
        world.devices[1](0.01)  # only the PTU moves
    after = target_truth(world.truth(Header(0, 0.0, 0.0)))
    assert after.bearing_rad == pytest.approx(before.bearing_rad)  # the base did not turn
    assert abs(after.tx_m) < 0.02 < abs(before.tx_m)  # the camera now points at the torso


def test_yaw_sign_follows_the_pose_message_convention():
    truth = SimTruth(Header(0, 0.0, 0.0), person_x_m=2.0, person_heading_rad=math.radians(20.0))
    assert target_truth(truth).yaw_rad == pytest.approx(-math.radians(20.0))  # turned left: negative


def test_devices_are_what_advances_time():
    calls = []
    world = World(SimConfig(), PioneerEmulator(), PtuEmulator(), devices=[calls.append])
    world.step(0.02)
    world.step(0.0)
    world.step(float("nan"))
    world.step_to(0.05)
    assert calls == [0.02, pytest.approx(0.03)] and world.steps == 2


def test_faults_parse_and_bad_ones_are_refused():
    f = parse_fault("serial-noise@12.5")
    assert (f.kind, f.device, f.at_s, f.duration_s) == ("serial-noise", "pioneer", 12.5, 2.0)
    f = parse_fault("unplug:ptu@3:1.5")
    assert (f.kind, f.device, f.at_s, f.duration_s) == ("unplug", "ptu", 3.0, 1.5)
    for bad in ("unplug:pioneer", "explode@3", "unplug:arm@2", "unplug:pioneer@-1", "serial-noise@x", "unplug:pioneer@1:0"):
        with pytest.raises(ValueError):
            parse_fault(bad)


@pytest.mark.parametrize("overrides", [dict(scenario="moonwalk"), dict(speed_m_s=0.0), dict(start_distance_m=0.1),
                                       dict(duration_s=-1.0), dict(faults=["explode@1"])])
def test_bad_config_is_refused(overrides):
    with pytest.raises(ValueError):
        make_world(**overrides)


def test_the_person_stands_until_started_and_the_scenario_counts_from_the_start():
    world = make_world(autostart=False, scenario="straight", speed_m_s=1.0)
    start = world.truth(Header(0, 0.0, 0.0))
    for _ in range(200):
        world.step(0.01)
    standing = world.truth(Header(0, 0.0, 0.0))
    assert (standing.person_x_m, standing.person_y_m, standing.person_speed_m_s) == (start.person_x_m, start.person_y_m, 0.0)
    assert world.start() and not world.start()
    for _ in range(300):
        world.step(0.01)
    walking = world.truth(Header(0, 0.0, 0.0))
    assert world.scenario_t_s == pytest.approx(3.0) and world.t_s == pytest.approx(5.0)
    assert walking.person_x_m - start.person_x_m == pytest.approx(2.5, abs=0.05)
    assert walking.person_speed_m_s == pytest.approx(1.0)


def test_truth_reports_the_executed_set_point_and_the_actual_velocity():
    world = make_world()
    assert (world.truth(Header(0, 0.0, 0.0)).cmd_v_m_s, world.truth(Header(0, 0.0, 0.0)).robot_v_m_s) == (0.0, 0.0)
    open_and_drive(world.pioneer, 500, 0)
    world.step(0.1)
    truth = world.truth(Header(0, 0.0, 0.0))
    assert truth.cmd_v_m_s == pytest.approx(0.5) and 0.0 < truth.robot_v_m_s < 0.5  # accelerating at 1 m/s^2
    world.step(3.0)  # no command for longer than the firmware watchdog: the set-point is zeroed
    truth = world.truth(Header(0, 0.0, 0.0))
    assert truth.cmd_v_m_s == 0.0 and truth.robot_v_m_s == 0.0


def test_noisy_line_corrupts_packets_only_while_noise_is_on():
    from services.sim.world import NoisyLine

    robot = PioneerEmulator()
    line = NoisyLine(robot, byte_error_rate=0.05, seed=3)
    open_and_drive(robot, 0, 0)
    reader = arcos.PacketReader(arcos.server_body_fault)
    line.advance(1.0)
    clean = reader.feed(line.poll_output())
    assert len(clean) == 10 and reader.rejected == 0  # ten SIPs, all intact
    line.add_noise(1.0)
    line.advance(1.0)
    noisy = reader.feed(line.poll_output())
    assert reader.rejected > 0 and len(noisy) < 10 and line.corrupted_bytes > 0
    before = robot.bad_commands + robot._reader.rejected
    line.add_noise(1.0)
    for _ in range(50):
        line.feed(arcos.command(arcos.VEL, 100))
    assert robot.bad_commands + robot._reader.rejected > before  # the other direction too
    line.advance(1.0)
    reader.feed(line.poll_output())  # made while the noise lasted
    rejected = reader.rejected
    line.advance(1.0)
    assert len(reader.feed(line.poll_output())) >= 9 and reader.rejected == rejected  # quiet again


def test_the_cores_import_neither_asyncio_nor_zenoh():
    import subprocess
    import sys

    code = ("import sys, services.sim.world, services.sim.scenarios, services.capture.render, services.capture.sources; "
            "print(sorted(m for m in ('asyncio', 'zenoh') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def _imported_modules(folder: str) -> set[str]:
    """Every module named by an import statement (also inside functions) in the folder's sources."""
    import ast
    from pathlib import Path

    names = set()
    for path in (Path(__file__).resolve().parents[2] / folder).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
    return names


@pytest.mark.parametrize("folder,forbidden", [("services/capture", "services.sim"), ("services/sim", "services.capture"),
                                              ("shared", "services")])
def test_the_sim_camera_and_the_world_share_only_shared_geometry(folder, forbidden):
    """Capture renders the world and the world moves it; neither imports the other (both use
    shared.geometry), and shared/ imports no service."""
    assert not {m for m in _imported_modules(folder) if m == forbidden or m.startswith(forbidden + ".")}


def test_the_sonar_hears_the_person_and_the_walls_placed_in_the_sim():
    world = make_world(start_distance_m=1.5, walls=[[-1.5, -4.0, -1.5, 4.0]], autostart=False)
    robot = world.pioneer
    open_and_drive(robot, 0, 0)
    robot.feed(arcos.command(arcos.SONAR, 1))
    robot.poll_output()
    for _ in range(70):
        world.step(0.01)  # a full ring (0.32 s) and then some
    reader = arcos.PacketReader(arcos.server_body_fault)
    latest = {}
    for body in reader.feed(robot.poll_output()):
        if body[0] in arcos.SIP_TYPES:
            latest.update(dict(arcos.parse_sip(body).sonars))
    person_ahead_m = world.person.x_m - robot.x_m - 0.245  # front transducers 3, 4 sit 0.245 m forward
    # the person's position is the back of the shirt: the torso's near side, what the sonar hears
    assert latest[3] / 1000 == pytest.approx(person_ahead_m, abs=0.02)
    assert latest[11] / 1000 == pytest.approx(1.5 - 0.241, abs=0.02)  # the wall behind
    with pytest.raises(ValueError):
        SimConfig(walls=[[0, 0, 1]]).validate()


def test_the_realistic_world_has_people_and_its_odometry_reports_errors():
    from shared.world import world_preset

    world = World(SimConfig(autostart=True, scenario="straight", speed_m_s=1.0), PioneerEmulator(), PtuEmulator(),
                  world=world_preset("realistic"))
    open_and_drive(world.pioneer, 500, 0)
    for _ in range(300):
        world.step(0.01)
        world.pioneer.feed(arcos.command(arcos.PULSE))
    truth = world.truth(Header(0, 0.0, 0.0))
    assert len(truth.people) == 3 and all(len(p) == 3 for p in truth.people)
    assert truth.target_in_view and 0.0 <= truth.target_visible <= 1.0
    reported = world.pioneer.odometry()
    assert math.hypot(reported[0], reported[1]) == pytest.approx(1.02 * math.hypot(truth.robot_x_m, truth.robot_y_m), rel=0.01)
    assert reported[:2] != (truth.robot_x_m, truth.robot_y_m)  # the truth keeps the true pose
    ideal = make_world()
    assert ideal.truth(Header(0, 0.0, 0.0)).people == [] and ideal.pioneer.odometry is None and ideal.truth(Header(0, 0.0, 0.0)).target_visible == 1.0
