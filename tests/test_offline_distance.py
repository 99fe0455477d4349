"""Energy distance between sampled chunks and the demonstrations (issue 14), on hand-made
sets where the answer is known, and the nearest-state reference chunks it compares with."""

from __future__ import annotations

import numpy as np
import pytest

from rtvla.evaluation.demo_pool import DemoPool
from rtvla.evaluation.distribution_distance import (
    MEAN_ROW,
    DistanceAccumulator,
    energy_distance,
    format_distance,
)

H, D = 5, 3


def _set(rng, n, center, sigma=0.3):
    return center + rng.normal(0, sigma, (n, H, D))


def test_identical_sets_score_zero_and_same_distribution_near_zero():
    rng = np.random.default_rng(0)
    x = _set(rng, 40, 0.0)
    assert energy_distance(x, x, estimator="v") == pytest.approx(0.0, abs=1e-12)
    # U-statistic on two independent samples of one distribution: unbiased, so near zero
    # (either sign), and far below a shift of one sigma
    same = energy_distance(_set(rng, 300, 0.0), _set(rng, 300, 0.0))
    shifted = energy_distance(_set(rng, 300, 0.0), _set(rng, 300, 0.3))
    assert abs(same) < 0.01 < 0.1 < shifted


def test_distance_grows_with_the_shift():
    rng = np.random.default_rng(1)
    y, x = _set(rng, 60, 0.0), _set(rng, 60, 0.0)
    shifts = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
    values = [energy_distance(x + c, y) for c in shifts]
    assert values == sorted(values) and abs(values[0]) < 0.05
    # far apart, every cross distance is about the shift (RMS over all elements) and the
    # within-set terms stay put: each unit of shift adds about 2
    assert values[-1] - values[-2] == pytest.approx(2 * (4.0 - 2.0), rel=0.05)


def test_a_set_collapsed_to_the_mean_scores_worse_than_one_covering_both_modes():
    rng = np.random.default_rng(2)
    y = np.concatenate([_set(rng, 30, 1.0, 0.05), _set(rng, 30, -1.0, 0.05)])
    cover = np.concatenate([_set(rng, 20, 1.0, 0.05), _set(rng, 20, -1.0, 0.05)])
    mean = np.zeros((8, H, D)) + rng.normal(0, 0.01, (8, H, D))
    one_mode = _set(rng, 8, 1.0, 0.05)
    e_cover, e_mean, e_one = (energy_distance(x, y) for x in (cover, mean, one_mode))
    assert abs(e_cover) < 0.1
    # the mean sits 1 from every reference, the references are about 1 apart on average (0
    # or 2; 900 of 1770 pairs at 2 here): 2 * 1 - 0 - 1.05 = 0.95
    assert e_mean == pytest.approx(0.95, abs=0.03)
    # one mode only: cross 1 on average, within 0, references ~1: ~1 as well
    assert e_one > 0.5 and e_cover < e_mean and e_cover < e_one
    # the V-statistic's bias: it favours the collapsed set less than the covering one's spread
    assert energy_distance(cover, y, estimator="v") > e_cover


def test_each_dimension_is_measured_in_its_scale():
    x, y = np.zeros((2, H, D)), np.zeros((2, H, D))
    y[..., 0] = 3.0  # only dimension 0 differs, by 3 units, 1 std of scale 3
    scale = np.array([3.0, 1.0, 1.0])
    # RMS over H x D elements: sqrt(1 / D) per pair; within-set distances are zero
    assert energy_distance(x, y, scale) == pytest.approx(2 * np.sqrt(1 / D))
    assert energy_distance(x, y) == pytest.approx(2 * np.sqrt(9 / D))


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="must be"):
        energy_distance(np.zeros((2, H, D)), np.zeros((2, H, D + 1)))
    with pytest.raises(ValueError, match="scale"):
        energy_distance(np.zeros((2, H, D)), np.zeros((2, H, D)), np.zeros(D))
    with pytest.raises(ValueError, match="estimator"):
        energy_distance(np.zeros((2, H, D)), np.zeros((2, H, D)), estimator="w")
    acc = DistanceAccumulator(np.ones(D))
    with pytest.raises(ValueError, match="frame"):
        acc.add("euler2", np.zeros((2, H, D)), np.zeros((2, H, D)))


def _pool():
    """Five episodes whose states are the frame index plus an episode offset; episode i acts
    i from frame 3 on."""
    episodes = {}
    for i in range(5):
        states = np.arange(10, dtype=np.float64)[:, None] + 0.1 * i
        actions = np.zeros((10, 2))
        actions[3:] = float(i)
        episodes[i] = (states, actions)
    return DemoPool(episodes, horizon=4)


def test_neighbours_are_the_nearest_state_frames_of_other_episodes():
    pool = _pool()
    state = np.array([6.0 + 0.1 * 2])  # episode 2's frame 6
    refs = pool.neighbours(state, k=2, exclude=2)
    # nearest other episodes: 1 and 3 (0.1 away in raw units), each at its frame 6
    assert refs.shape == (2, 4, 2)
    assert sorted(refs[:, 0, 0].tolist()) == [1.0, 3.0]
    # a chunk near the end repeats the last action
    end = pool.neighbours(np.array([9.0]), k=1, exclude=None)
    assert end.shape == (1, 4, 2) and np.all(end == 0.0)
    with pytest.raises(ValueError, match="4 other episodes"):
        pool.neighbours(state, k=5, exclude=2)
    with pytest.raises(ValueError, match="same T"):
        DemoPool({0: (np.zeros((3, 1)), np.zeros((4, 1)))}, horizon=2)


def test_accumulator_rows_by_frame_kind_and_the_collapsed_yardstick():
    rng = np.random.default_rng(3)
    acc = DistanceAccumulator(np.ones(D))
    two = np.concatenate([_set(rng, 4, 1.0, 0.05), _set(rng, 4, -1.0, 0.05)])
    one = _set(rng, 8, 1.0, 0.05)
    for window, refs, multimodal in [(0, two, True), (5, one, False)]:
        acc.frame(window, refs, multimodal)
        acc.add("faithful", refs[::-1] + rng.normal(0, 0.01, refs.shape), refs)
        acc.add("collapsed", np.zeros_like(refs), refs)
    s = acc.summarize(draws=8, references=8)
    assert s["frames"] == [0, 5] and s["multimodal_frames"] == 1
    rows = s["samplers"]
    assert list(rows)[-1] == MEAN_ROW  # the yardstick row comes last
    assert rows["faithful"]["multimodal_mean"] < 0.1 < rows["collapsed"]["multimodal_mean"]
    # on the bimodal frame the references' mean is the collapsed set: the same score
    assert rows[MEAN_ROW]["per_frame"][0] == pytest.approx(
        rows["collapsed"]["per_frame"][0], abs=0.02
    )
    lines = format_distance(s)
    assert "1 of them multimodal" in lines[0] and any(MEAN_ROW in line for line in lines)
