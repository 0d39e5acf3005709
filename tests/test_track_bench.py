"""The tracking benchmark's parts: identity switches by cause, and its cases."""

import numpy as np
import pytest

from sportcap.evaluate import TrackSet, evaluate
from sportcap.track.causes import CAUSES, switch_causes, zone_margin

ZONE = np.array([[-20.0, -10.0], [20.0, -10.0], [20.0, 10.0], [-20.0, 10.0]])  # counter-clockwise
STEP_NS = 100_000_000


def tracks(xy, ids):
    """TrackSet of (K, N, 2) positions (NaN: absent) with (K, N) ids."""
    keep = [np.isfinite(f).all(1) for f in xy]
    return TrackSet(np.arange(len(xy), dtype=np.int64) * STEP_NS, [np.asarray(i)[k] for i, k in zip(ids, keep)],
                    [np.column_stack([f[k], np.full(k.sum(), 1.8)]) for f, k in zip(xy, keep)], "points")


def test_zone_margin():
    m = zone_margin(np.array([[0.0, 0.0], [19.5, 0.0], [0.0, -10.5], [25.0, 12.0]]), ZONE)
    np.testing.assert_allclose(m, [10.0, 0.5, -0.5, -5.0])


def test_switches_by_cause():
    K = 40
    t = np.arange(K)
    # 0 and 1 walk side by side 0.5 m apart, their tracks traded at frame 17, and part from frame
    # 20 (contact: the switches show when they are a gate apart); 2 walks alone, is hidden for
    # frames 10-14 and comes back with a new track (occlusion); 3 leaves the zone at the top and
    # has a new track from frame 25 (zone); 4 and 5, 5 m apart, trade tracks at frame 30 (other).
    truth = np.zeros((K, 6, 2))
    truth[:, 0] = np.column_stack([-10 + 0.2 * t, np.zeros(K)])
    truth[:, 1] = np.column_stack([-10 + 0.2 * t, 0.5 + 0.4 * np.maximum(t - 19, 0)])
    truth[:, 2] = np.column_stack([-10 + 0.2 * t, np.full(K, -6.0)])
    truth[:, 3] = np.column_stack([np.full(K, 5.0), 6.0 + 5.0 * np.sin(np.pi * t / K)])
    truth[:, 4] = np.column_stack([np.full(K, -15.0), np.full(K, -3.0)])
    truth[:, 5] = np.column_stack([np.full(K, -10.0), np.full(K, -3.0)])
    gt = tracks(truth, np.tile(np.arange(1, 7), (K, 1)))
    pred = truth.copy()
    ids = np.tile(np.arange(11, 17), (K, 1))
    ids[17:, [0, 1]] = [12, 11]
    pred[10:15, 2] = np.nan
    ids[15:, 2] = 20
    ids[25:, 3] = 21
    ids[30:, [4, 5]] = [16, 15]
    r = evaluate(gt, tracks(pred, ids))
    counts = switch_causes(r, gt, ZONE)
    assert sum(counts.values()) == r["num_switches"] == 6
    assert counts == {"contact": 2, "occlusion": 1, "zone": 1, "other": 2}
    assert tuple(counts) == CAUSES


def test_unknown_case_is_a_one_line_error(tmp_path):
    from sportcap.bench import bench_tracking
    from sportcap.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown case 'nope'.*open-4x-vlp16"):
        bench_tracking(tmp_path, scenarios=("open", "nope"))


def test_every_case_names_a_scenario_venue_and_rig():
    from sportcap.config import find_config
    from sportcap.sim.scenarios import SPORT
    from sportcap.track.benchmark import CASES

    for name, case in CASES.items():
        assert SPORT[case.scenario] == case.venue, name
        assert find_config("sensors", case.rig).is_file() and case.players >= 1
        assert case.config is None or find_config("pipeline", case.config).is_file(), name
