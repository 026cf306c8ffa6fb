"""The target tracker: a motion model (models.py: the thesis's, section 3.5, CTRV, or an IMM of
constant velocity and CTRV) behind one gate, on filterpy's Kalman update.

Measurement handling (section 3.5), whatever the model:

- measurement noise ``R_k = w * diag(sigma^2)``, sigma = one third of the typical pose
  variation in straight-line walking (``typical_variation``), w = 1 - n_i / n_t the
  inlier weight of the PoseMeasurement (floored at ``min_weight`` so that a perfect
  consensus does not make R singular); the model moves z and R into its own frame;
- update (eqs. 3.5.3-3.5.6, D.1.3-D.1.6): y = z - H x_prior, S = H P_prior H^T + R,
  K = P H^T S^-1, x += K y, P = (I - K H) P  (:func:`models.correct`).

Robustness (hand-written, filterpy has none of it):

- :func:`mahalanobis_gate`: a measurement with y^T S^-1 y above the chi-square quantile
  ``gate_probability`` (3 dof) is rejected; after ``max_gated`` consecutive rejections the
  filter re-initialises on the measurement (the target really moved, or the filter drifted),
  at the old track's speed (``carry_speed``: the same person walks on; standing when that
  detection did not measure its yaw, ``PoseSample.phi_measured``);
- non-finite samples, samples beyond ``max_range_m``, samples older
  than the last fused one (time going backwards) and samples with a capture time more than
  ``max_future_s`` ahead of their arrival (the tracker's clock) are refused and counted. Odometry
  that stops coming (the hardware service dead, the Pioneer's link unplugged) refuses
  nothing: the robot's pose is extrapolated 0.5 s and then held (the platform is stopped by
  then: by its stop guardian, or by the firmware watchdog). Refusing every measurement
  instead made the track coast and the controller search, turning the camera away from a
  person in plain view (the fault run with ``unplug:pioneer``, session 5);
- a gap longer than ``lost_after_s`` makes the state ``lost``. For ``reacquire_within_s``
  after the last fused measurement the lost estimate still carries the *coasted* pose
  (models' ``coast``: the prediction up to ``lost_after_s``, from there its turn rate fading
  with ``lost_turn_time_s``, position
  uncertainty growing by ``walk_sigma_m_s`` per second), which the controller searches at; a detection in that
  window re-initialises the filter only when it passes :func:`mahalanobis_gate` on position
  against that coasted pose (``reacquire_gate_probability``, 2 dof): a look-alike elsewhere
  is refused (``elsewhere``), never followed, and one that passes starts at the old track's
  speed (``carry_speed``). After the window any detection re-initialises, standing;
- a track started on a detection that did not measure phi starts with a heading uniform on
  the circle (``UNMEASURED_INITIAL_PHI_VARIANCE``): its phi is a guess, so the first measured
  phi, or the position track, sets the walking direction;
- predictions are never committed: :meth:`Tracker.estimate` extrapolates from the last
  posterior to any time up to ``lost_after_s`` without touching it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import msgspec
import numpy as np

from services.tracker import models
from services.tracker.imm_model import ImmModel
from services.tracker.thesis_model import ThesisModel
from services.tracker.models import PoseSample
from shared.odometry_history import OdometryHistory

#: R's phi variance (rad^2) for a detection that did not measure phi (PoseSample.phi_measured):
#: an infinite variance's finite stand-in, so that one update serves every model: the gain's
#: phi column is P_phi / (P_phi + 1e6), under 1e-5 for any P_phi the filter reaches, and the
#: position is fused as a 2-D measurement. (pi^2 / 3, a heading uniform on the circle, still
#: let a 30 deg wrong phi turn the estimate by 4 deg in three frames.)
UNMEASURED_PHI_VARIANCE = 1e6

#: the initial phi variance (rad^2) of a track started on a detection that did not measure phi:
#: a heading uniform on the circle, (2 pi)^2 / 12. The detection's phi is a guess (a print half
#: seen, or too far for its perspective), and an initial variance of the measured one's
#: (20 deg / 3)^2 held the guess: a walk seen only by position took seconds to turn the walking
#: direction, the prediction meanwhile going sideways (a re-acquired circle, session 13). Wide,
#: the heading comes from the first measured phi, or from the position track.
UNMEASURED_INITIAL_PHI_VARIANCE = math.pi**2 / 3.0

#: the motion models by their config name ([tracker] model)
MODEL_CLASSES = {model.name: model for model in (ThesisModel, models.CtrvModel, ImmModel)}
MODELS = tuple(MODEL_CLASSES)


class TrackerConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The [tracker] config section."""

    model: str = "ctrv"
    #: typical pose variation in straight-line walking: tx (m), tz (m), phi (rad); sigma = variation / 3
    typical_variation_tx_m: float = 0.3
    typical_variation_tz_m: float = 0.3
    typical_variation_phi_rad: float = math.radians(20.0)
    min_weight: float = 0.05
    nominal_rate_hz: float = 12.0  # Q_k is per frame interval at this rate
    #: a brief loss (thesis 3.5: the filter predicts through it) lasts up to this; a passer-by
    #: hides the person for 0.5-2 s, which the robot should drive through on the prediction
    #: rather than stop and fall out of recognition range
    lost_after_s: float = 2.0
    #: after a loss, a re-detection must be consistent with the coasted prediction this long
    reacquire_within_s: float = 20.0
    reacquire_gate_probability: float = 0.99
    #: how fast the position uncertainty grows while lost (1 sigma, m per s of the gap): the
    #: person may stop, turn or speed up where we cannot see
    walk_sigma_m_s: float = 0.5
    gate_probability: float = 0.999
    max_gated: int = 3
    max_future_s: float = 0.5
    max_range_m: float = 20.0  # a detection farther than this is not a person we can follow
    max_ratio: float = 4.0  # thesis extrapolation: largest dt_k / dt_k-1 used
    # ctrv
    sigma_accel_m_s2: float = 1.5
    #: the turn rate's white acceleration (1 sigma; Q per frame interval at nominal_rate_hz). 2.0
    #: before session 14: it let the torso's sway move the turn rate (0.3-0.4 rad/s rms error in
    #: the realistic world), which a gap's prediction carried on; replayed on 38 recorded runs'
    #: inputs and in 28 closed-loop pairs, 0.5 predicted and kept the person better
    #: (docs/tracking-control.md, "The turn rate's random walk"). The imm's CT mode takes it too:
    #: set 2.0 with model = "imm" (at 0.5 its two modes explain a straight walker alike)
    sigma_yaw_accel_rad_s2: float = 0.5
    #: the torso turns about the walking direction while walking (thesis 3.4: within about
    #: 10 deg); the ctrv model's heading is the walking direction, so this sway (1 sigma) is
    #: added to the heading measurement noise, whatever the inlier weight
    torso_sway_rad: float = math.radians(5.0)
    #: the torso's slow offset from the walking direction (a sidestep, a curved print read a
    #: few degrees off): its stationary sigma and correlation time (models.CtrvModel)
    torso_offset_sigma_rad: float = math.radians(20.0)
    torso_offset_time_s: float = 2.0
    initial_speed_sigma_m_s: float = 1.0
    initial_turn_sigma_rad_s: float = 1.0
    #: a track re-initialised on the same person (a reset after ``max_gated`` gated
    #: measurements, or a re-detection that passed the re-acquisition gate) starts walking
    #: along the measured heading at the old track's speed, with ``initial_speed_sigma_m_s``,
    #: rather than standing: a walker keeps their pace through a sidestep or a turn the old
    #: track could not follow, and a standing re-initialised prediction falls 1 m behind a
    #: 1 m/s walker within a second (the ``escape`` scenario, session 12)
    carry_speed: bool = True
    #: a detected back faces away from the camera: after each fused detection the body heading
    #: is kept within this of the line of sight (models' bound_body_heading, ctrv and imm; 0: not
    #: bounded). 1.309 (75 deg, the detector's yaw range, docs/perception.md): realistic pairs in
    #: turn kept 16 of 22 with it against 11 without (5 pairs for, none against; sessions 15-16,
    #: docs/tracking-control.md). Streams that measure a person facing the robot (tests' walkers
    #: circling in front of it) set 0
    back_facing_max_rad: float = 1.309
    #: a lost track's turn rate fades with this time constant past ``lost_after_s`` (a turn in
    #: progress ends; models.CtrvModel.coast); 0: straight on at once
    lost_turn_time_s: float = 2.0
    #: the ctrv model's turn rate relaxes toward zero with this time constant between
    #: measurements (models.CtrvModel; 0, the default: a random walk, carried on through a gap):
    #: people walk straight and turn briefly. Replayed over 38 recorded realistic runs
    #: (follow/tracker_replay.py): 0.5 s predicts `turn`, `stop-go`, `straight` better and the
    #: sim's sustained circles worse (docs/tracking-control.md, "The turn rate's random walk")
    turn_rate_time_s: float = 0.0
    # imm (imm_model.ImmModel: a constant-velocity and the ctrv mode): the probability of leaving
    # each mode per nominal frame interval 1 / nominal_rate_hz, the Markov chain's off-diagonal
    # entries (0.005 at 12 Hz: a mean sojourn of 17 s in each; replays preferred 0.002-0.01 to
    # 0.02-0.04, docs/tracking-control.md "Interacting multiple models")
    imm_cv_switch_probability: float = 0.005
    imm_ct_switch_probability: float = 0.005
    #: the imm's CV mode: white acceleration across the walking direction (1 sigma), which lets
    #: its velocity turn; 0: its heading moves only with the measurements (replayed worse at
    #: 2-3 s into a gap); at 1.5, the along-track sigma, the CT mode takes the weight of a
    #: straight walker (docs/tracking-control.md)
    imm_cv_lateral_sigma_accel_m_s2: float = 0.5
    publish_rate_hz: float = 20.0  # service: state rate while predicting
    #: service: no pose message at all (detected or not) for this long while running means the
    #: chain upstream is broken (perception or capture stalled or dead), not an occlusion:
    #: the state says ``blind`` and the controller commands zero at once (how 0.3 s was
    #: chosen from measured pose gaps: docs/tracking-control.md, "Blind")
    silent_after_s: float = 0.3

    def validate(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model {self.model!r}: choose from {', '.join(MODELS)}")
        if self.lost_after_s <= 0 or self.nominal_rate_hz <= 0 or self.publish_rate_hz <= 0:
            raise ValueError("lost_after_s, nominal_rate_hz and publish_rate_hz must be positive")
        if not 0 < self.silent_after_s <= self.lost_after_s:
            raise ValueError(f"silent_after_s {self.silent_after_s}: expected 0 < silent_after_s <= lost_after_s")
        if not (math.isfinite(self.lost_turn_time_s) and self.lost_turn_time_s >= 0):
            raise ValueError("lost_turn_time_s must be finite and >= 0")
        if not (math.isfinite(self.back_facing_max_rad) and 0 <= self.back_facing_max_rad <= math.pi):
            raise ValueError("back_facing_max_rad must be within 0..pi (0: not bounded)")
        if not (math.isfinite(self.turn_rate_time_s) and self.turn_rate_time_s >= 0):
            raise ValueError("turn_rate_time_s must be finite and >= 0 (0: the turn rate a random walk)")
        if self.reacquire_within_s < self.lost_after_s or self.walk_sigma_m_s < 0:
            raise ValueError("need reacquire_within_s >= lost_after_s and walk_sigma_m_s >= 0")
        if not 0 < self.reacquire_gate_probability < 1:
            raise ValueError("need 0 < reacquire_gate_probability < 1")
        if not 0 < self.gate_probability < 1 or self.max_gated < 1 or not 0 < self.min_weight <= 1:
            raise ValueError("need 0 < gate_probability < 1, max_gated >= 1, 0 < min_weight <= 1")
        if not (self.torso_offset_sigma_rad >= 0 and self.torso_offset_time_s > 0):
            raise ValueError("need torso_offset_sigma_rad >= 0 and torso_offset_time_s > 0")
        for name in ("imm_cv_switch_probability", "imm_ct_switch_probability"):
            p = getattr(self, name)
            if not 0 < p < 1:  # also refuses NaN
                raise ValueError(f"{name} {p}: a mode transition probability per frame interval, expected 0 < p < 1")
        if not (math.isfinite(self.imm_cv_lateral_sigma_accel_m_s2) and self.imm_cv_lateral_sigma_accel_m_s2 >= 0):
            raise ValueError("imm_cv_lateral_sigma_accel_m_s2 must be finite and >= 0")
        if not self.imm_cv_switch_probability + self.imm_ct_switch_probability < 1:
            raise ValueError("imm_cv_switch_probability + imm_ct_switch_probability must be below 1 (a Markov chain "
                             "that switches more often than not per frame has no continuous-time rates)")

    def sigma(self) -> np.ndarray:
        return np.array([self.typical_variation_tx_m, self.typical_variation_tz_m, self.typical_variation_phi_rad]) / 3.0

    def model_options(self) -> dict:
        """The motion models' own parameters (each model takes those it knows)."""
        return {"max_ratio": self.max_ratio, "nominal_rate_hz": self.nominal_rate_hz,
                "sigma_accel_m_s2": self.sigma_accel_m_s2, "sigma_yaw_accel_rad_s2": self.sigma_yaw_accel_rad_s2,
                "torso_sway_rad": self.torso_sway_rad, "torso_offset_sigma_rad": self.torso_offset_sigma_rad,
                "torso_offset_time_s": self.torso_offset_time_s, "initial_speed_sigma_m_s": self.initial_speed_sigma_m_s,
                "initial_turn_sigma_rad_s": self.initial_turn_sigma_rad_s, "lost_turn_time_s": self.lost_turn_time_s,
                "turn_rate_time_s": self.turn_rate_time_s,
                "imm_cv_switch_probability": self.imm_cv_switch_probability,
                "imm_ct_switch_probability": self.imm_ct_switch_probability,
                "imm_cv_lateral_sigma_accel_m_s2": self.imm_cv_lateral_sigma_accel_m_s2}


@dataclass
class Estimate:
    """The tracker's output at time ``t``, base-aligned frame (models.py)."""

    t: float
    status: str  # tracking | predicting | lost
    tx: float = 0.0
    tz: float = 0.0
    phi: float = 0.0
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    vx: float = 0.0  # target ground velocity, base-aligned frame (right)
    vz: float = 0.0  # (forward)
    omega: float = 0.0  # target turn rate (rad/s, counter-clockwise)
    since_measurement_s: float = math.inf
    coasted: bool = False  # lost, but tx, tz, phi are the coasted prediction being searched


@dataclass
class Counters:
    fused: int = 0
    elsewhere: int = 0  # re-detections refused after a loss: inconsistent with the prediction
    gated: int = 0
    refused: int = 0
    resets: int = 0
    bounded: int = 0  # posteriors whose body heading was brought back to the back-facing bound


def mahalanobis_gate(y: np.ndarray, S: np.ndarray, threshold: float) -> bool:
    """True when the residual ``y`` (innovation covariance ``S``) passes the gate:
    y^T S^-1 y <= ``threshold`` (a chi-square quantile for len(y) degrees of freedom)."""
    return float(y @ np.linalg.solve(S, y)) <= threshold


def chi2_survival(x: float, dof: int) -> float:
    """P(X > x) for X chi-square with an integer ``dof`` >= 1: the closed forms of the
    regularized upper incomplete gamma Q(dof/2, x/2) (even dof: e^-h sum h^i / i!, i < dof/2;
    odd: erfc(sqrt h) + e^-h sum h^(i - 1/2) / Gamma(i + 1/2), i = 1 .. (dof - 1)/2; h = x/2)."""
    if x <= 0.0:
        return 1.0
    h = x / 2.0
    if dof % 2 == 0:
        return math.exp(-h) * sum(h**i / math.factorial(i) for i in range(dof // 2))
    return math.erfc(math.sqrt(h)) + math.exp(-h) * sum(h ** (i - 0.5) / math.gamma(i + 0.5) for i in range(1, (dof + 1) // 2))


def gate_threshold(probability: float, dof: int = 3) -> float:
    """The chi-square quantile a gate with acceptance ``probability`` uses (``dof`` degrees of
    freedom), by bisection on :func:`chi2_survival` to 1e-12 relative.

    Hand-written (scipy.special.chdtri gives the same; tests/tracker/test_ekf.py compares
    them): importing scipy.special costs a restarted tracker about 0.5 s of CPU before its
    first state, for two numbers."""
    if not 0.0 < probability < 1.0 or dof < 1:
        raise ValueError("need 0 < probability < 1 and dof >= 1")
    tail = 1.0 - probability
    lo, hi = 0.0, float(dof)
    while chi2_survival(hi, dof) > tail:
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chi2_survival(mid, dof) > tail else (lo, mid)
    return 0.5 * (lo + hi)


class Tracker:
    """Filters PoseSamples (base-aligned frame) into Estimates. Not thread-safe; one per target."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self.counters = Counters()
        self.odometry = OdometryHistory()
        self._gate = gate_threshold(config.gate_probability)
        self._reacquire_gate = gate_threshold(config.reacquire_gate_probability, 2)
        self._sigma2 = config.sigma() ** 2
        self._R_unit = np.diag(self._sigma2)
        self._model_class = MODEL_CLASSES[config.model]
        #: the last detection's bearing less the estimate's at its capture (rad, positive: the
        #: detection lay left of where the track was), fused, gated or refused after a loss (from
        #: the prior it is gated against, not a prediction of its own): the
        #: side of the prediction the person was last seen on (the search's first side,
        #: services/controller/search.py); 0 before any
        self.bearing_residual = 0.0
        self._reset_state()

    # -- inputs -----------------------------------------------------------------------------
    def add_odometry(self, t: float, x: float, y: float, theta: float, v: float = 0.0, omega: float = 0.0) -> bool:
        """Robot pose in the odometry frame at ``t`` (used by the ctrv model); False if refused."""
        ok = self.odometry.add(t, x, y, theta, v, omega)
        if not ok:
            self.counters.refused += 1
        return ok

    def update(self, sample: PoseSample, arrived: Optional[float] = None) -> str:
        """Fuse one detection that reached the tracker at ``arrived`` (same clock as its capture
        stamp; None: at once, and no check of a capture stamp from the future). Returns 'init',
        'fused', 'gated', 'reset', 'elsewhere' or 'refused'."""
        if arrived is not None and sample.t > arrived + self.config.max_future_s:
            self.counters.refused += 1  # capture stamp from the future of our clock
            return "refused"
        verdict = self._update(sample)
        if verdict in ("init", "fused", "reset"):
            self._arrived = sample.t if arrived is None else max(sample.t, arrived)
        return verdict

    def _update(self, sample: PoseSample) -> str:
        c = self.config
        # (no test of tz: the sample is in the base-aligned frame, where a person seen with the PTU
        # turned past 90 deg lies behind the base, tz < 0; behind the *camera* is the camera
        # frame's, refused by perception's message schema and the service's TrackerNode)
        if not sample.is_finite() or math.hypot(sample.tx, sample.tz) > c.max_range_m:
            self.counters.refused += 1
            return "refused"
        if self._t_last is not None and sample.t <= self._t_last:
            self.counters.refused += 1  # time going backwards, or a duplicate
            return "refused"
        weight = min(max(sample.weight, c.min_weight), 1.0)
        R = self._R_unit * weight
        if not sample.phi_measured:  # (R is this sample's own array: _R_unit * weight)
            R[2, 2] = UNMEASURED_PHI_VARIANCE
        if self._t_last is None or sample.t - self._t_last > c.lost_after_s:
            if not self._consistent_after_loss(sample, R):
                self.counters.elsewhere += 1
                return "elsewhere"
            same_person = self.model is not None and sample.t - self._t_last <= c.reacquire_within_s
            self._init(sample, self._carried_speed() if same_person else 0.0)
            return "init"
        if not self._fuse(sample, R):
            self.counters.gated += 1
            self._gated_in_a_row += 1
            if self._gated_in_a_row >= c.max_gated:
                self.counters.resets += 1
                self._init(sample, self._carried_speed())
                return "reset"
            return "gated"
        self._gated_in_a_row = 0
        self.counters.fused += 1
        return "fused"

    def reset(self) -> None:
        self.counters.resets += 1
        self.bearing_residual = 0.0
        self._reset_state()

    # -- output -----------------------------------------------------------------------------
    def estimate(self, t: float) -> Estimate:
        """The state at ``t`` (a non-committing prediction from the last posterior)."""
        c = self.config
        if self._t_last is None or not math.isfinite(t):
            return Estimate(t, "lost")
        gap = t - self._t_last
        if gap > c.reacquire_within_s:
            return Estimate(t, "lost", since_measurement_s=gap)
        if gap > c.lost_after_s:  # lost, with the pose it is searched at
            x, P = self.model.coast(gap, c.walk_sigma_m_s, c.lost_after_s)
            out = self.model.output(x, P, self.odometry.pose(t))
            return Estimate(t, "lost", float(out.pose[0]), float(out.pose[1]), float(out.pose[2]), out.covariance,
                            vx=out.vx, vz=out.vz, since_measurement_s=gap, coasted=True)
        # tracking: a measurement was fused within about one frame interval; counted from its
        # arrival, not its capture: the pipeline's latency (100 ms and more on two cores) is no
        # gap in the measurements, and a track fused at every frame must not read as coasting
        status = "tracking" if t - self._arrived <= 1.5 / c.nominal_rate_hz else "predicting"
        # never predict backwards: a stale query gets the posterior
        model = self.model
        x, P = model.predict(gap) if gap > 0 else (model.x, model.P)
        out = model.output(x, P, self.odometry.pose(t))
        return Estimate(t, status, float(out.pose[0]), float(out.pose[1]), float(out.pose[2]), out.covariance,
                        vx=out.vx, vz=out.vz, omega=out.omega, since_measurement_s=gap)

    @property
    def last_measurement_t(self) -> Optional[float]:
        return self._t_last

    # -- internals --------------------------------------------------------------------------
    def _reset_state(self) -> None:
        self._t_last: Optional[float] = None
        self._arrived = -math.inf  # when the last fused measurement reached the tracker
        self._gated_in_a_row = 0
        self.model = None  # a MODEL_CLASSES class, made on the first measurement

    def _init(self, sample: PoseSample, speed_m_s: float = 0.0) -> None:
        self._reset_state()
        self._t_last = sample.t
        sigma2 = self._sigma2.copy()
        if not sample.phi_measured:  # a guessed heading: none to walk along, none known
            speed_m_s = 0.0
            sigma2[2] = UNMEASURED_INITIAL_PHI_VARIANCE
        self.model = self._model_class(sample.vector(), sigma2, self.odometry.pose(sample.t),
                                       initial_speed_m_s=speed_m_s, **self.config.model_options())

    def _carried_speed(self) -> float:
        """The speed a re-initialised track of the same person starts with (``carry_speed``):
        the old track's, else 0. :meth:`_init` drops it when the new track's detection did not
        measure the heading it would walk along (a print coming out from behind a passer-by, half
        seen: perception's ``yaw_measured``), rather than send it off at walking speed on a guess."""
        return self.model.speed_m_s if self.config.carry_speed and self.model is not None else 0.0

    def _consistent_after_loss(self, sample: PoseSample, R: np.ndarray) -> bool:
        """A re-detection after a loss: True when there is nothing to be consistent with (no
        track, or lost longer than ``reacquire_within_s``) or it passes the position gate
        against the coasted prediction."""
        gap = sample.t - self._t_last if self._t_last is not None else math.inf
        if self.model is None or gap > self.config.reacquire_within_s:
            return True
        model = self.model
        z, R = model.measurement(sample.vector(), R, self.odometry.pose(sample.t))
        x, P = model.coast(gap, self.config.walk_sigma_m_s, self.config.lost_after_s)
        self._note_bearing_residual(sample, x, P)
        y = models.residual(z, x, model.H)[:2]
        S = (model.H @ P @ model.H.T + R)[:2, :2]
        return mahalanobis_gate(y, S, self._reacquire_gate)

    def _note_bearing_residual(self, sample: PoseSample, x: np.ndarray, P: np.ndarray) -> None:
        """bearing_residual from the prior (x, P) the sample is gated against, at its capture."""
        prior = self.model.output(x, P, self.odometry.pose(sample.t)).pose
        self.bearing_residual = models.wrap(math.atan2(-sample.tx, sample.tz) - math.atan2(-prior[0], prior[1]))

    def _fuse(self, sample: PoseSample, R: np.ndarray) -> bool:
        """Predict to the sample, gate, correct; False (nothing changed) when gated."""
        model = self.model
        dt = sample.t - self._t_last
        z, R = model.measurement(sample.vector(), R, self.odometry.pose(sample.t))
        x, P = model.predict(dt)
        self._note_bearing_residual(sample, x, P)
        y = models.residual(z, x, model.H)
        S = model.H @ P @ model.H.T + R
        if not mahalanobis_gate(y, S, self._gate):
            return False
        model.correct(x, P, y, R, dt)
        if self.config.back_facing_max_rad > 0 and hasattr(model, "bound_body_heading"):
            robot = self.odometry.pose(sample.t)
            if model.bound_body_heading((robot[0], robot[1]), self.config.back_facing_max_rad):
                self.counters.bounded += 1
        self._t_last = sample.t
        return True
