"""The primary's drift process noise identified from the invariant's innovations
(core/primary/drift_noise.py): the candidate grid, the bank's equivalence to the single filter when
only one candidate is left, and on a static channel whose Gauss-Markov drift is 10x larger or smaller
than configured, the recovered error reduction."""
import numpy as np
import pytest

from limu_damping.core.primary.drift_bank import DriftFilterBank
from limu_damping.core.primary.drift_noise import candidate_sigmas
from limu_damping.params.primary import primary_config

DEG_PER_H = np.radians(1.0) / 3600.0
ARCSEC = np.radians(1.0) / 3600.0
EPOCH_S = 2.0
TAU_S = 1800.0


def test_candidates_span_the_ratio_in_half_decades():
    s = candidate_sigmas(2.0, 10.0)
    assert len(s) == 5 and s[2] == 2.0
    assert np.allclose(s, 2.0 * 10.0 ** (0.5 * np.arange(-2, 3)))
    assert candidate_sigmas(2.0, 1.0) == [2.0]
    assert len(candidate_sigmas(2.0, 3.0)) == 1 and len(candidate_sigmas(2.0, 3.2)) == 3


def static_channel(seed: int, sigma_true_dph: float, overrides: dict, hours: float = 1.0):
    """One hour of a static bench at the epoch level: per axis a turn-on drift (0.1-0.5 deg/h, random
    sign) plus a first-order Gauss-Markov drift (sigma ``sigma_true_dph``, tau 1800 s), angle random
    walk 0.003 deg/sqrt(h), a smoothed-angle error of 0.1 arcsec; the Earth rate taken out exactly.
    Returns the final raw angle error, the final error after the compensation (rad, per axis) and the
    bank's status."""
    cfg = primary_config({'drift_gm_tau_s': TAU_S, **overrides})
    bank = DriftFilterBank(cfg.drift)
    rng = np.random.default_rng(seed)
    b0 = rng.uniform(0.1, 0.5, 3) * rng.choice([-1.0, 1.0], 3) * DEG_PER_H
    phi = np.exp(-EPOCH_S / TAU_S)
    sig = sigma_true_dph * DEG_PER_H
    g = rng.normal(0.0, sig, 3)
    arw = 0.003 * DEG_PER_H * 60.0                     # rad/sqrt(s)
    r = (0.1 * ARCSEC) ** 2
    raw, corrected, comp = np.zeros(3), np.zeros(3), [0.0, 0.0, 0.0]
    for k in range(1, int(hours * 3600.0 / EPOCH_S) + 1):
        inc = (b0 + g) * EPOCH_S + rng.normal(0.0, arw * np.sqrt(EPOCH_S), 3)
        raw = raw + inc
        corrected = corrected + inc - np.asarray(comp) * EPOCH_S
        meas = raw + rng.normal(0.0, np.sqrt(r), 3)
        bank.epoch(k * EPOCH_S, EPOCH_S, meas.tolist(), [r] * 3, True, [0.0] * 3, comp)
        g = phi * g + rng.normal(0.0, sig * np.sqrt(1.0 - phi ** 2), 3)
    return raw, corrected, bank.status()


def test_one_candidate_is_the_single_filter_bit_for_bit():
    """Ratio 1 leaves the configured candidate only: the bank's drift equals the plain filter's."""
    _, c_plain, s_plain = static_channel(5, 0.05, {}, hours=0.2)
    _, c_bank, s_bank = static_channel(5, 0.05, {'drift_noise_adaptive': True,
                                                 'drift_noise_sigma_ratio': 1.0}, hours=0.2)
    assert np.array_equal(c_plain, c_bank)
    assert s_plain['drift_rad_s'] == s_bank['drift_rad_s']


#: held-out seeds (the grid and the window were chosen with seeds 1-3)
SEEDS = (41, 42, 43, 44, 45)


def pooled_reduction(sigma_true_dph: float, overrides: dict):
    """RMS over axes and seeds of the final raw error over that of the final corrected error, and the
    identified sigmas (deg/h)."""
    raws, cors, ids = [], [], []
    for s in SEEDS:
        raw, cor, st = static_channel(s, sigma_true_dph, overrides)
        raws.append(raw)
        cors.append(cor)
        ids.append(st.get('drift_noise_sigma_rad_s', np.nan) / DEG_PER_H)
    return float(np.sqrt(np.mean(np.square(raws)) / np.mean(np.square(cors)))), np.array(ids)


@pytest.mark.slow
@pytest.mark.parametrize('sigma_true, sigma_cfg', [(0.1, 0.01), (0.01, 0.1)],
                         ids=['configured_10x_small', 'configured_10x_large'])
def test_a_10x_mismatch_recovers_80_percent_of_the_matched_reduction(sigma_true, sigma_cfg):
    """Seeds 41-45: with the identification, a drift model configured 10x too small or too large
    reaches >= 80 % of the reduction of the filter told the right sigma. The identified sigma: within
    a half decade of the truth for each seed where the drift's wander dominates the angle noise
    (0.1 deg/h); at 0.01 deg/h, which over an hour is about the angle random walk's size, the median
    is, and every seed's is below the configured one. Without it, the too-small model loses most of
    the reduction."""
    matched, _ = pooled_reduction(sigma_true, {'drift_gm_sigma_deg_per_h': sigma_true})
    fixed, _ = pooled_reduction(sigma_true, {'drift_gm_sigma_deg_per_h': sigma_cfg})
    adapted, ids = pooled_reduction(sigma_true, {'drift_gm_sigma_deg_per_h': sigma_cfg,
                                                 'drift_noise_adaptive': True})
    assert adapted >= 0.8 * matched, (matched, fixed, adapted, ids)
    off = np.abs(np.log10(ids / sigma_true))
    if sigma_cfg < sigma_true:
        assert np.all(off <= 0.5 + 1e-9), ids
    else:
        assert np.median(off) <= 0.5 and np.all(ids < sigma_cfg), ids
    if sigma_cfg < sigma_true:
        assert fixed < 0.5 * matched, (matched, fixed)
