"""An emulated Pioneer P3-AT running ARCOS: protocol, kinematics, firmware watchdog. No I/O.

The core is driven from outside: ``feed(bytes)`` with what the client sent,
``advance(dt_s)`` to move emulated time, ``poll_output()`` for the bytes the robot
sends back (handshake replies and the SIPs that came due). ``PtyEndpoint`` and
``TcpEndpoint`` (emulators/host.py) pump these over a pseudo-terminal or TCP.

Model:
- Handshake: SYNC0, SYNC1, SYNC2 each echoed (the SYNC2 reply carries name, class,
  subclass); a wrong packet in the sequence resets to SYNC0. OPEN starts the SIP
  stream every ``sip_period_s``; CLOSE stops it, disables the motors, resets the
  handshake. While open the robot ignores SYNC0 (it is PULSE then) and keeps sending
  SIPs: that is the "still open" state a new client must CLOSE first.
- Commands: ENABLE, VEL (mm/s), RVEL (deg/s), VEL2, STOP (decelerate, motors stay
  enabled), E_STOP (halt at once), PULSE, HOSTBAUD (switches ``baud``, which a
  ``PtyEndpoint(enforce_baud=True)`` compares with the host's line speed; CLOSE
  returns to 9600, an assumption of this emulator), CONFIG (answered with a CONFIG packet
  that reports ``watchdog_s`` in ms, as ARCOS reports its FLASH WatchDog), SONAR (accepted).
- Kinematics: unicycle, x forward, theta counter-clockwise (REP-103), forward and yaw
  accelerations limited to ``trans_accel_m_s2`` / ``rot_accel_rad_s2``, speeds to the
  firmware maxima. The motors move only when enabled and the e-stop is not pressed.
- Firmware watchdog: while open, no valid command for ``watchdog_s`` zeroes both
  set-points (``watchdog_tripped`` becomes True); the next command clears the flag.
- Odometry in the SIPs is the true pose seen from ``odometry_origin``, quantised to the
  subclass's units. The origin stays at (0, 0, 0) unless ``odometry_resets_on_open``:
  then every OPEN moves it to the robot (the position starts at 0 on each connection, as
  an independent ARCOS simulator and ARIA's model of a new connection do).
- Sonar: off until SONAR 1 (CLOSE turns it off). Then every ``sonar_step_s`` (0.04 s)
  front transducer k and rear 8 + k fire (k = 0..7 in turn); each SIP carries the
  readings taken since the previous one. Ranges come from ``sonar_ranges_mm`` when set
  (fault injection), else from ``sonar_world`` (people as circles, walls as segments, in
  the same frame as the true pose; emulators/sonar_world.py), else "no echo".
- The SIP's type byte is 0x33 while moving and 0x32 at rest, or always 0x32 with
  ``type_byte_tracks_motion=False`` (as that simulator sends).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from services.hardware import arcos
from services.hardware.sonar_world import SonarWorld, sonar_ranges
from services.hardware.emulators.output import drain, is_time_step
from services.hardware.odometry import compose_pose, invert_pose
from services.hardware.sonar import FRONT, P3AT_RING, P3AT_SONAR_MAX_RANGE_M
from shared.geometry import wrap_angle


#: one transducer per array fires every this long (a full ring of 8 + 8: 0.32 s); an assumption
SONAR_STEP_S = 0.04
#: what a transducer reports when nothing echoes within reach (mm)
SONAR_NO_ECHO_MM = round(P3AT_SONAR_MAX_RANGE_M * 1000.0)


@dataclass
class ReceivedCommand:
    t_s: float
    number: int
    name: str
    arg: int | bytes | None
    v_m_s: float = 0.0  # the robot's true speeds when the command arrived
    omega_rad_s: float = 0.0


class PioneerEmulator:
    """A P3-AT on the ARCOS protocol. See the module docstring for the model."""

    def __init__(
        self,
        subclass: str = "p3at",
        watchdog_s: float = 2.0,
        sip_period_s: float = 0.1,
        *,
        name: str = "follow-emulator",
        robot_class: str = "Pioneer",
        trans_accel_m_s2: float = 1.0,
        rot_accel_rad_s2: float = 3.0,
        max_v_m_s: float = 2.0,
        max_omega_rad_s: float = math.radians(300.0),
        battery_v: float = 12.8,
        sip_extras: bool = True,
        odometry_resets_on_open: bool = False,
        type_byte_tracks_motion: bool = True,
    ) -> None:
        self.params = arcos.params_for(subclass)
        self.name, self.robot_class, self.subclass = name, robot_class, subclass
        self.watchdog_s = float(watchdog_s)
        self.sip_period_s = float(sip_period_s)
        self.trans_accel_m_s2 = float(trans_accel_m_s2)
        self.rot_accel_rad_s2 = float(rot_accel_rad_s2)
        self.max_v_m_s = float(max_v_m_s)
        self.max_omega_rad_s = float(max_omega_rad_s)
        self.sip_extras = sip_extras
        #: peers differ (docs/hardware.md): some start the position at 0 on every OPEN, some
        #: keep it; some always send type 0x32, moving or not
        self.odometry_resets_on_open = odometry_resets_on_open
        self.type_byte_tracks_motion = type_byte_tracks_motion

        # true state (SI units, REP-103)
        self.t_s = 0.0
        self.x_m = 0.0
        self.y_m = 0.0
        self.theta_rad = 0.0
        #: What the SIPs report as odometry: None = the true pose; the sim world's
        #: odometry-error model (services/sim/odometry.py) plugs in a callable (x, y, theta).
        self.odometry = None
        self.v_m_s = 0.0
        self.omega_rad_s = 0.0
        self.target_v_m_s = 0.0
        self.target_omega_rad_s = 0.0
        #: where the odometry's origin lies in the true frame (moved by OPEN when it resets)
        self.odometry_origin = (0.0, 0.0, 0.0)

        # flags and sensors; tests and the simulator may set these directly (fault injection)
        self.motors_enabled = False
        self.estop_pressed = False  # the physical e-stop button
        self.stall_left = False
        self.stall_right = False
        self.front_bumpers = 0  # 7-bit masks
        self.rear_bumpers = 0
        self.battery_v = float(battery_v)
        #: the sonar (see the module docstring): off until SONAR 1
        self.sonar_enabled = False
        self.sonar_world: SonarWorld | None = None  # what it hears (the sim sets it), world frame
        self.sonar_ranges_mm: list[int] = []  # fixed ranges per transducer instead (fault injection, tests)
        self.sonar_step_s = SONAR_STEP_S
        self.sonar_readings = 0
        self._pending_sonar: list[tuple[int, int]] = []
        self._next_sonar_t = 0.0
        self._sonar_index = 0

        # protocol state
        self.baud = 9600  # the robot's serial rate: ARCOS starts at 9600, HOSTBAUD changes it
        self.is_open = False
        self.sync_state = 0  # next expected SYNCn while closed; 3 = synced, waiting for OPEN
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.sips_sent = 0
        self.unknown_commands = 0
        self.bad_commands = 0
        self.received: deque[ReceivedCommand] = deque(maxlen=2000)

        self._reader = arcos.PacketReader(arcos.command_body_fault)
        self._out = bytearray()
        self._last_command_t = 0.0
        self._next_sip_t = 0.0

    # -- I/O-free interface -------------------------------------------------------
    def feed(self, data: bytes) -> None:
        """Bytes from the client (noise included; bad packets are counted and ignored)."""
        for body in self._reader.feed(bytes(data)):
            self._handle(body)

    def poll_output(self) -> bytes:
        """Everything the robot has sent since the last call."""
        return drain(self._out)

    def advance(self, dt_s: float) -> None:
        """Move emulated time by ``dt_s``: watchdog, kinematics, SIPs that come due."""
        if not is_time_step(dt_s):
            return
        end = self.t_s + dt_s
        while self.t_s < end - 1e-12:
            step = min(0.01, end - self.t_s)
            if self.is_open and self._next_sip_t <= self.t_s + step and self._next_sip_t > self.t_s:
                step = max(self._next_sip_t - self.t_s, 1e-9)  # land exactly on the SIP time
            self._check_watchdog()
            self._integrate(step)
            self._fire_sonar(self.t_s + step)
            self.t_s += step
            if self.is_open and self.t_s >= self._next_sip_t - 1e-9:
                self._out += self._sip()
                self._next_sip_t += self.sip_period_s
                if self._next_sip_t <= self.t_s:
                    self._next_sip_t = self.t_s + self.sip_period_s

    def set_pose(self, x_m: float, y_m: float, theta_rad: float) -> None:
        """Teleport the robot (odometry in later SIPs follows, like a real encoder reset)."""
        self.x_m, self.y_m, self.theta_rad = float(x_m), float(y_m), wrap_angle(float(theta_rad))

    def _odometry_source(self) -> tuple[float, float, float]:
        """The true pose, or the sim world's error model's when plugged in (before any origin)."""
        return self.odometry() if self.odometry is not None else (self.x_m, self.y_m, self.theta_rad)

    @property
    def odometry_pose(self) -> tuple[float, float, float]:
        """The pose the SIPs report: the true pose (or ``odometry()``'s, when the sim world's
        error model is plugged in) seen from the odometry's origin."""
        x, y, theta = compose_pose(invert_pose(self.odometry_origin), self._odometry_source())
        return x, y, wrap_angle(theta)

    @property
    def rejected_packets(self) -> int:
        return self._reader.rejected

    @property
    def left_m_s(self) -> float:
        return self.v_m_s - self.omega_rad_s / (self.params.diff_conv * 1000.0)

    @property
    def right_m_s(self) -> float:
        return self.v_m_s + self.omega_rad_s / (self.params.diff_conv * 1000.0)

    def commands_named(self, name: str) -> list[ReceivedCommand]:
        return [c for c in self.received if c.name == name]

    # -- protocol -------------------------------------------------------------------
    def _handle(self, body: bytes) -> None:
        try:
            number, arg = arcos.decode_command(body)
        except arcos.PacketError:
            self.bad_commands += 1
            return
        if not self.is_open:
            self._handshake(number, body)
            return
        self.received.append(ReceivedCommand(self.t_s, number, arcos.COMMAND_NAMES.get(number, f"#{number}"), arg,
                                             self.v_m_s, self.omega_rad_s))
        self._last_command_t = self.t_s
        self.watchdog_tripped = False
        self._command(number, arg)

    def _handshake(self, number: int, body: bytes) -> None:
        if len(body) == 1 and number in (arcos.SYNC0, arcos.SYNC1, arcos.SYNC2) and self.sync_state < 3:
            if number == arcos.SYNC0:
                self._out += arcos.frame(b"\x00")
                self.sync_state = 1
            elif number == self.sync_state == arcos.SYNC1:
                self._out += arcos.frame(b"\x01")
                self.sync_state = 2
            elif number == self.sync_state == arcos.SYNC2:
                self._out += arcos.sync2_reply(self.name, self.robot_class, self.subclass)
                self.sync_state = 3
            else:
                self.sync_state = 0
            return
        if self.sync_state == 3 and number == arcos.OPEN:
            self.received.append(ReceivedCommand(self.t_s, number, "OPEN", None))
            self.is_open = True
            if self.odometry_resets_on_open:
                self.odometry_origin = self._odometry_source()
            self._last_command_t = self.t_s
            self._next_sip_t = self.t_s + self.sip_period_s
            self.watchdog_tripped = False
            return
        if number == arcos.SYNC0 and len(body) == 1:
            self._out += arcos.frame(b"\x00")
            self.sync_state = 1
            return
        self.sync_state = 0

    def _command(self, number: int, arg) -> None:
        p = self.params
        if number == arcos.PULSE:
            return
        if number == arcos.CLOSE:
            self.sonar_enabled = False
            self.is_open = False
            self.sync_state = 0
            self.baud = 9600
            self.motors_enabled = False
            self.target_v_m_s = self.target_omega_rad_s = 0.0
            return
        if number in (arcos.VEL, arcos.RVEL, arcos.ENABLE, arcos.VEL2, arcos.HOSTBAUD) and not isinstance(arg, int):
            self.bad_commands += 1
            return
        if number == arcos.ENABLE:
            self.motors_enabled = bool(arg)
        elif number == arcos.VEL:
            self.target_v_m_s = _clip(arg / 1000.0, self.max_v_m_s)
        elif number == arcos.RVEL:
            self.target_omega_rad_s = _clip(math.radians(arg), self.max_omega_rad_s)
        elif number == arcos.VEL2:
            left_u, right_u = arcos.split_vel2(arg)
            left, right = left_u * p.vel2_divisor, right_u * p.vel2_divisor  # mm/s
            self.target_v_m_s = _clip((left + right) / 2000.0, self.max_v_m_s)
            self.target_omega_rad_s = _clip((right - left) / 2.0 * p.diff_conv, self.max_omega_rad_s)
        elif number == arcos.STOP:
            self.target_v_m_s = self.target_omega_rad_s = 0.0
        elif number == arcos.E_STOP:
            self.target_v_m_s = self.target_omega_rad_s = 0.0
            self.v_m_s = self.omega_rad_s = 0.0
        elif number == arcos.HOSTBAUD:
            rates = {code: rate for rate, code in arcos.HOSTBAUD_CODES.items()}
            if arg in rates:
                self.baud = rates[arg]
            else:
                self.bad_commands += 1
        elif number == arcos.CONFIG:
            self._out += arcos.build_config(self.robot_config())
        elif number == arcos.SONAR:
            if isinstance(arg, int) and not self.sonar_enabled and arg:
                self._sonar_index, self._next_sonar_t = 0, self.t_s + self.sonar_step_s
            self.sonar_enabled = bool(arg) if isinstance(arg, int) else self.sonar_enabled
            self._pending_sonar.clear()
        elif number == arcos.OPEN:
            pass
        else:
            self.unknown_commands += 1

    def _fire_sonar(self, t_s: float) -> None:
        """Fire the transducers that came due by ``t_s``: one per array per ``sonar_step_s``
        (front k with rear 8 + k), their readings held for the next SIP."""
        while self.is_open and self.sonar_enabled and self._next_sonar_t <= t_s + 1e-9:
            k = self._sonar_index
            fired = [k, len(FRONT) + k]
            if self.sonar_ranges_mm:
                ranges_mm = [self.sonar_ranges_mm[i] if i < len(self.sonar_ranges_mm) else SONAR_NO_ECHO_MM for i in fired]
            elif self.sonar_world is not None:
                ranges_m = sonar_ranges((self.x_m, self.y_m, self.theta_rad), P3AT_RING, self.sonar_world,
                                        P3AT_SONAR_MAX_RANGE_M, only=fired)
                ranges_mm = [round(r * 1000.0) for r in ranges_m]
            else:
                ranges_mm = [SONAR_NO_ECHO_MM] * len(fired)
            self._pending_sonar += [(i, round(mm / self.params.range_conv)) for i, mm in zip(fired, ranges_mm)]
            del self._pending_sonar[:-len(P3AT_RING)]  # a SIP holds at most one reading per transducer
            self.sonar_readings += len(fired)
            self._sonar_index = (k + 1) % len(FRONT)
            self._next_sonar_t += self.sonar_step_s

    def _take_sonar_readings(self) -> list[tuple[int, int]]:
        readings, self._pending_sonar = self._pending_sonar, []
        return readings

    def robot_config(self) -> arcos.RobotConfig:
        """What the CONFIG packet reports: the identity, speed maxima and the watchdog in ms."""
        return arcos.RobotConfig(
            robot_type=self.robot_class, subtype=self.subclass, serial_number="EMU-0001",
            rot_vel_top_deg_s=round(math.degrees(self.max_omega_rad_s)), trans_vel_top_mm_s=round(self.max_v_m_s * 1000.0),
            rot_accel_top=round(math.degrees(self.rot_accel_rad_s2)), trans_accel_top=round(self.trans_accel_m_s2 * 1000.0),
            pwm_max=1000, name=self.name, sip_cycle_ms=round(self.sip_period_s * 1000.0), host_baud_code=arcos.HOSTBAUD_CODES.get(self.baud, 0),
            aux_baud_code=0, has_gripper=0, front_sonar=1, rear_sonar=1, low_battery_decivolts=110, rev_count=16570,
            watchdog_ms=round(self.watchdog_s * 1000.0),
        )

    def _check_watchdog(self) -> None:
        if self.is_open and not self.watchdog_tripped and self.t_s - self._last_command_t > self.watchdog_s:
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            self.target_v_m_s = self.target_omega_rad_s = 0.0

    # -- kinematics ---------------------------------------------------------------
    def _integrate(self, dt: float) -> None:
        if self.estop_pressed:
            self.v_m_s = self.omega_rad_s = 0.0
            return
        drive = self.motors_enabled
        target_v = self.target_v_m_s if drive else 0.0
        target_w = self.target_omega_rad_s if drive else 0.0
        v0, w0 = self.v_m_s, self.omega_rad_s
        self.v_m_s = _approach(v0, target_v, self.trans_accel_m_s2 * dt)
        self.omega_rad_s = _approach(w0, target_w, self.rot_accel_rad_s2 * dt)
        v = 0.5 * (v0 + self.v_m_s)
        w = 0.5 * (w0 + self.omega_rad_s)
        heading = self.theta_rad + 0.5 * w * dt  # midpoint rule
        self.x_m += v * math.cos(heading) * dt
        self.y_m += v * math.sin(heading) * dt
        self.theta_rad = wrap_angle(self.theta_rad + w * dt)

    def _sip(self) -> bytes:
        p = self.params
        moving = abs(self.v_m_s) > 1e-6 or abs(self.omega_rad_s) > 1e-6
        stall = (
            (0x0001 if self.stall_left else 0)
            | ((self.rear_bumpers & 0x7F) << 1)
            | (0x0100 if self.stall_right else 0)
            | ((self.front_bumpers & 0x7F) << 9)
        )
        x_m, y_m, theta_rad = self.odometry_pose
        thpos = round(theta_rad / p.angle_conv) % 4096
        raw = arcos.RawSip(
            moving=moving and self.type_byte_tracks_motion,
            xpos=round(x_m * 1000.0 / p.dist_conv) & 0x7FFF,
            ypos=round(y_m * 1000.0 / p.dist_conv) & 0x7FFF,
            thpos=thpos,
            left_vel=round(self.left_m_s * 1000.0 / p.vel_conv),
            right_vel=round(self.right_m_s * 1000.0 / p.vel_conv),
            battery_decivolts=round(self.battery_v * 10.0),
            stall_bumpers=stall,
            control=thpos,
            flags=(0x0001 if self.motors_enabled else 0) | (0x0020 if self.estop_pressed else 0),
            compass=0,
            sonars=self._take_sonar_readings(),
        )
        if self.sip_extras:
            raw.battery_x10 = round(self.battery_v * 10.0)
            raw.rotvel_deci_deg_s = round(math.degrees(self.omega_rad_s) * 10.0)
            raw.fault_flags = 0
        self.sips_sent += 1
        return arcos.build_sip(raw)


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def _approach(current: float, target: float, max_step: float) -> float:
    if target > current:
        return min(target, current + max_step)
    return max(target, current - max_step)
