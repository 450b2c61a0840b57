"""Error-state Kalman filter of the SINS: covariance propagation and robust GPS updates.

The algorithm: docs/algorithms.md, GPS measurements; Robust sequential update.

The state ``x`` and its covariance follow :mod:`limu_damping.core.secondary.error_model` (15
states, or 21 with the scale factors; ENU metres, errors = computed - true), optionally followed by
3 GPS error states.
What happens to ``x`` between epochs (open loop, reset, partial feedback) is the business of
:mod:`limu_damping.core.secondary.damping`; this module only propagates the covariance and processes
measurements through the shared robust sequential update (:mod:`limu_damping.core.common.robust.update`:
Huber / Hampel / chi-square gate, Joseph or U-D, MAD scale guard, re-acquisition after a run of
rejections).

GPS observations with an antenna lever arm ``l_b`` (body, m):

* position: ``z = r_ant(computed) - r_gps`` in ENU metres; ``r_ant = r + C_nb l_b`` so
  ``H = [I, 0, [C_nb l_b x], 0, 0]`` (``C_hat l = (I - [psi x]) C l``), with ``-I`` on the optional
  GPS Gauss-Markov error states (18- or 24-state filter,
  :func:`limu_damping.core.secondary.error_model.augment_gps`);
* velocity: ``z = v_ant(computed) - v_gps``; ``v_ant = v + C_nb (omega_ib_b x l_b)`` so
  ``H = [0, I, [C_nb (omega x l) x], 0, -C_nb [l x]]`` (the gyro error enters the lever-arm rate;
  with scale factors also ``-C_nb [l x] diag(omega)`` on ``s_g``).

Invalid fixes (NaN, non-positive sigma, ``status < 0`` = NO_FIX) are ignored and counted.

Re-acquisition (``reacquire='targeted'``, the default). After ``max_rejections`` consecutive
same-sign outliers of one component the filter accepts the disagreement, but widens only the states it
is about (:class:`~limu_damping.core.common.robust.update.Reacquisition`):

* a run of GPS *position* outliers while the GPS *velocity* still agrees with the SINS (fewer than half
  of the recent velocity updates were outliers, or no velocity updates at all) and the SINS had not
  coasted when the run began (its horizontal position variance had not grown
  :data:`COASTED_VAR_RATIO` times since the last inlier fix, as in an outage) is a GPS position
  fault -- the SINS position cannot jump while its velocity is right: a jump of the GPS error state of
  that axis (or, without GPS error states, of the position alone) is added, sized from the
  innovation. Velocity, attitude and sensor errors keep their covariance, so the step neither pulls
  them nor, when it ends and is re-acquired back, overshoots;
* otherwise (velocity outliers too, a velocity stream that stopped, or the first fixes after an
  outage, where two same-sign outliers suffice: :data:`COASTED_MAX_RUN`) the SINS itself has diverged
  beyond its covariance: the navigation states (not the GPS error states) are scaled by
  ``max(inflate_factor, what makes the innovation a one-sigma event)``, keeping their correlations;
* a run of GPS *velocity* outliers while the GPS position agrees (an attitude or sensor error the
  filter was too sure of, seen in a turn): the same scaling of every navigation state but the
  position, which the fixes confirm (scaling it too lets the velocity innovation drag it through
  their correlation); with position outliers too, all navigation states.

``reacquire='scale_all'`` widens without looking at what disagrees: all of ``P`` times
``max(inflate_factor, v^2/hPh^T)`` after ``max_rejections`` outliers of any sign.
A genuine large error after an outage or an IMU gap needs neither: the covariance has grown with it
and the first fixes are accepted.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from limu_damping.core.common import earth
from limu_damping.core.common.robust.covariance import Covariance
from limu_damping.core.common.robust.influence import RobustScheme
from limu_damping.core.common.robust.update import SCALE_ALL, Reacquisition, update_vector
from limu_damping.core.secondary.error_model import (
    ATT,
    BG,
    N_STATES,
    N_STATES_SF,
    POS,
    SG,
    VEL,
    gps_slice,
    position_error_enu,
)

__all__ = ['ErrorStateFilter', 'MeasurementReport']

#: The SINS has coasted (an outage, an IMU gap) when its horizontal position variance exceeds this
#: many times its value after the last inlier fix, judged when a run of outliers begins: whatever the
#: fix rate. Its covariance may then not cover what it accumulated (an unmodelled sensor error) ...
COASTED_VAR_RATIO = 4.0
#: ... and a run of more than this many same-sign position outliers re-acquires, instead of
#: ``max_rejections`` (waiting longer lets the Huber-weighted fixes push part of the error into the GPS
#: error states, from which it leaves only with their correlation time).
COASTED_MAX_RUN = 1


@dataclass
class MeasurementReport:
    """Result of one GPS measurement epoch.

    Attributes
    ----------
    kind : {'pos', 'vel'}
    accepted : bool
        False when the fix was invalid (not used at all).
    innovation : ndarray (3,)
        ``z - H x`` in the measurement units (m or m/s), before the update.
    beta : ndarray (3,)
        Normalised innovations of the decorrelated components.
    rejected : ndarray (3,) bool
        Components the robust scheme gave zero weight.
    outlier : ndarray (3,) bool
    reacquired : bool
    reacquire_rule : str
        Label of the widening rule a re-acquisition used ('' when none).
    nis : float
        Normalised innovation squared ``v^T (H P H^T + R)^-1 v`` (chi-square with 3 dof when
        consistent).
    innovation_sigma : ndarray (3,)
        ``sqrt(diag(H P H^T + R))``: the predicted one-sigma of each innovation component.
    """

    kind: str
    accepted: bool
    innovation: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    beta: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    rejected: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    outlier: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    reacquired: bool = False
    nis: float = float('nan')
    reacquire_rule: str = ''
    innovation_sigma: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))

    @property
    def flagged(self) -> bool:
        """True when the robust scheme down-weighted or rejected anything (adaptation skips it)."""
        return bool(self.rejected.any() or self.outlier.any() or self.reacquired)


class ErrorStateFilter:
    """15- or 21-state error-state filter with robust GPS position/velocity updates.

    Parameters
    ----------
    P0 : array_like (n,) or (n, n)
        Initial covariance (diagonal given as variances, or full); ``n = n_nav`` or ``n_nav + 3``
        (GPS error states).
    form : {'joseph', 'ud'}
        Covariance representation.
    robust : dict
        Keyword arguments of :class:`RobustScheme` (``kind``, ``c``, ``hampel``, ``chi2_gate``,
        ``max_rejections``, ``inflate_factor``, ``mad_window``, ``same_sign_run`` -- by default True
        with the targeted rule); one scheme per GPS component. Also ``reacquire``: ``'targeted'`` (default) or
        ``'scale_all'`` (module docstring).
    lever_arm_b : array_like (3,)
        GPS antenna position in the body frame, m.
    n_nav : {15, 21}
        Model states (21: with the scale factors), before the optional GPS error states.
    """

    def __init__(self, P0, form: str = 'joseph', robust: dict | None = None, lever_arm_b=(0, 0, 0),
                 n_nav: int = N_STATES):
        if n_nav not in (N_STATES, N_STATES_SF):
            raise ValueError(f'n_nav must be {N_STATES} or {N_STATES_SF}, got {n_nav!r}')
        P0 = np.asarray(P0, float)
        P0 = np.diag(P0) if P0.ndim == 1 else P0
        if P0.shape not in ((n_nav, n_nav), (n_nav + 3, n_nav + 3)):
            raise ValueError(f'P0 must be ({n_nav},) or ({n_nav}, {n_nav}) (or {n_nav + 3} with the '
                             'GPS error states)')
        self.n_nav = int(n_nav)
        self.n = P0.shape[0]
        self.x = np.zeros(self.n)
        self.cov = Covariance(P0, form=form)
        robust = dict(robust or {})
        self.reacquire = robust.pop('reacquire', 'targeted')
        if self.reacquire not in ('targeted', 'scale_all'):
            raise ValueError(f"robust reacquire {self.reacquire!r} is not 'targeted' or 'scale_all'")
        robust.setdefault('same_sign_run', self.reacquire == 'targeted')
        self.rob_pos = [RobustScheme(**robust) for _ in range(3)]
        self.rob_vel = [RobustScheme(**robust) for _ in range(3)]
        self.lever_arm_b = np.asarray(lever_arm_b, float)
        self.counts = {'pos_updates': 0, 'vel_updates': 0, 'pos_invalid': 0, 'vel_invalid': 0,
                       'pos_rejected': 0, 'vel_rejected': 0, 'pos_outliers': 0, 'vel_outliers': 0,
                       'reacquisitions': 0, 'reacq_gps_fault': 0, 'reacq_nav_scaled': 0}
        self._nis_sum = {'pos': 0.0, 'vel': 0.0}
        # velocity agreement over about one run of position outliers (GPS fault vs SINS divergence)
        self._vel_window = max(int(self.rob_pos[0].max_rejections) + 1, 3)
        self._vel_outlier = deque(maxlen=self._vel_window)    # per velocity update: any outlier
        self._pos_since_vel = 0
        self._pos_outlier = deque(maxlen=self._vel_window)    # per position update: any outlier
        self._var_h_inlier = float('inf')      # horizontal position variance after an inlier fix
        self._run_coasted = False              # coasted() when the current run of outliers began
        self._in_pos_run = False
        nav = slice(0, self.n_nav)
        self._rule_nav = Reacquisition('scale', nav, 'nav_scaled')
        self._rule_coasted = Reacquisition('scale', nav, 'nav_scaled', max_run=COASTED_MAX_RUN)
        self._rule_nav_no_pos = Reacquisition('scale', np.arange(POS.stop, self.n_nav), 'nav_scaled')
        self._rule_gps = Reacquisition('jump', gps_slice(self.n_nav) if self.n > self.n_nav else POS,
                                       'gps_fault')

    @property
    def P(self) -> np.ndarray:
        return self.cov.P

    def predict(self, Phi, Qd) -> None:
        """Covariance time update ``P <- Phi P Phi^T + Qd`` (the state is the damping's business)."""
        self.cov.predict(Phi, Qd)

    # -- measurements ----------------------------------------------------------------------------
    def update_position(self, lla_nav, C_nb, lla_gps, sigma_enu, status: int = 0) -> MeasurementReport:
        """GPS position update.

        Parameters
        ----------
        lla_nav : array_like (3,)
            SINS position (uncorrected by ``x``) at the fix's time.
        C_nb : ndarray (3, 3)
            SINS attitude at that time.
        lla_gps : array_like (3,)
            Fix (rad, rad, m).
        sigma_enu : array_like (3,)
            One-sigma fix error per ENU axis, m.
        status : int
            NavSatStatus status; ``< 0`` (NO_FIX) is ignored.
        """
        lla_gps = np.asarray(lla_gps, float)
        sigma = np.broadcast_to(np.asarray(sigma_enu, float), (3,))
        if status < 0 or not (np.all(np.isfinite(lla_gps)) and np.all(np.isfinite(sigma))
                              and np.all(sigma > 0)):
            self.counts['pos_invalid'] += 1
            return MeasurementReport('pos', False)
        arm_n = C_nb @ self.lever_arm_b
        z = position_error_enu(lla_nav, lla_gps) + arm_n
        H = np.zeros((3, self.n))
        H[:, POS] = np.eye(3)
        H[:, ATT] = earth.skew(arm_n)
        if self.n > self.n_nav:
            H[:, gps_slice(self.n_nav)] = -np.eye(3)    # z = dr - e_gps: the correlated GPS error
        return self._update('pos', H, z, sigma ** 2, self.rob_pos)

    def update_velocity(self, vel_nav, C_nb, omega_ib_b, vel_gps, sigma, status: int = 0
                        ) -> MeasurementReport:
        """GPS velocity update (ENU), same conventions as :meth:`update_position`."""
        vel_gps = np.asarray(vel_gps, float)
        sigma = np.broadcast_to(np.asarray(sigma, float), (3,))
        if status < 0 or not (np.all(np.isfinite(vel_gps)) and np.all(np.isfinite(sigma))
                              and np.all(sigma > 0)):
            self.counts['vel_invalid'] += 1
            return MeasurementReport('vel', False)
        arm_rate_n = C_nb @ np.cross(omega_ib_b, self.lever_arm_b)
        z = np.asarray(vel_nav, float) + arm_rate_n - vel_gps
        H = np.zeros((3, self.n))
        H[:, VEL] = np.eye(3)
        H[:, ATT] = earth.skew(arm_rate_n)
        H[:, BG] = -C_nb @ earth.skew(self.lever_arm_b)
        if self.n_nav == N_STATES_SF:
            H[:, SG] = H[:, BG] * np.asarray(omega_ib_b, float)[None, :]
        return self._update('vel', H, z, sigma ** 2, self.rob_vel)

    def velocity_agrees(self) -> bool:
        """True when GPS velocity is in use and recent (a velocity update since about one run of
        position outliers) and fewer than half of the recent velocity updates were outliers."""
        n = len(self._vel_outlier)
        return (n > 0 and self._pos_since_vel <= self._vel_window
                and 2 * sum(self._vel_outlier) < n)

    def coasted(self) -> bool:
        """True when the horizontal position variance (E + N) has grown :data:`COASTED_VAR_RATIO`
        times since the last position update without outliers (False before the first one)."""
        return float(self.cov.diag[0:2].sum()) > COASTED_VAR_RATIO * self._var_h_inlier

    def _reacquire_rule(self, kind) -> Reacquisition:
        """The widening rule a re-acquisition of this update would use (module docstring)."""
        if self.reacquire == 'scale_all':
            return SCALE_ALL
        if kind == 'pos':
            if self._run_coasted:
                return self._rule_coasted
            if self.velocity_agrees() or not self._vel_outlier:
                return self._rule_gps
            return self._rule_nav
        n = len(self._pos_outlier)
        if n > 0 and 2 * sum(self._pos_outlier) < n:
            return self._rule_nav_no_pos
        return self._rule_nav

    def _update(self, kind, H, z, r, robs) -> MeasurementReport:
        innov = z - H @ self.x
        S = H @ self.cov.P @ H.T + np.diag(r)
        try:
            nis = float(innov @ np.linalg.solve(S, innov))
        except np.linalg.LinAlgError:
            nis = float('nan')
        if kind == 'pos' and not self._in_pos_run:
            self._run_coasted = self.coasted()
        rule = self._reacquire_rule(kind)
        res = update_vector(self.x, self.cov, H, z, r, robs, rule)
        rep = MeasurementReport(kind, True, innov,
                                np.array([u.beta for u in res]),
                                np.array([u.rejected for u in res]),
                                np.array([u.outlier for u in res]),
                                any(u.reacquired for u in res), nis,
                                innovation_sigma=np.sqrt(np.maximum(np.diag(S), 0.0)))
        if kind == 'vel':
            self._vel_outlier.append(bool(rep.outlier.any()))
            self._pos_since_vel = 0
        else:
            self._pos_since_vel += 1
            self._pos_outlier.append(bool(rep.outlier.any()))
            self._in_pos_run = bool(rep.outlier.any())
            if not self._in_pos_run:
                self._var_h_inlier = float(self.cov.diag[0:2].sum())
        self.counts[f'{kind}_updates'] += 1
        self.counts[f'{kind}_rejected'] += int(rep.rejected.any())
        self.counts[f'{kind}_outliers'] += int(rep.outlier.any())
        if rep.reacquired:
            rep.reacquire_rule = rule.label
            self.counts['reacquisitions'] += 1
            if rule is self._rule_gps:
                self.counts['reacq_gps_fault'] += 1
            elif rule.label == 'nav_scaled':
                self.counts['reacq_nav_scaled'] += 1
        self._nis_sum[kind] += nis if np.isfinite(nis) else 0.0
        return rep

    def mean_nis(self, kind: str) -> float:
        """Average NIS of the accepted ``kind`` updates (3 for a consistent filter)."""
        n = self.counts[f'{kind}_updates']
        return self._nis_sum[kind] / n if n else float('nan')
