"""The diagnosis command: its parts on hand-made data, and the whole command on a tiny pipeline."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run

from ktrl.angle_landscape import circular_distance, local_minima, window
from ktrl.diagnose import discriminator_separation, q_gaps
from ktrl.formats.frames.generators import PatchDiscriminator
from ktrl.formats.frames.networks import QNetwork


def test_a_discriminator_separates_what_differs_and_not_what_does_not():
    rng = np.random.default_rng(0)
    dark, light = torch.full((64, 4, 84, 84), 0.2), torch.full((64, 4, 84, 84), 0.8)
    torch.manual_seed(0)
    sep = discriminator_separation(lambda: PatchDiscriminator(4, 4, 2), dark, light, 60, 8, 2e-3,
                                   (0.5, 0.999), rng, False)
    assert sep.accuracy > 0.95 and sep.loss < 0.1
    same = discriminator_separation(lambda: PatchDiscriminator(4, 4, 2), dark, dark.clone(), 60, 8, 2e-3,
                                    (0.5, 0.999), rng, False)
    assert abs(same.accuracy - 0.5) < 1e-6  # identical inputs: one side of 0.5 for real and fake alike


def test_q_gaps_by_hand():
    net = QNetwork(3, 0.25).eval().requires_grad_(False)
    net.features = torch.nn.Sequential(torch.nn.Flatten())  # Q = the head of the state itself
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.weight[0, 0], net.head.weight[1, 1] = 1.0, 1.0
        net.head.bias.copy_(torch.tensor([1.0, 1.0, 0.0]))
    obs = np.zeros((4, 128), np.float32)
    obs[:, 0] = [0.1, 0.01, 0.001, 0.0001]  # Q = (1 + x, 1, 0): gap x at |Q| about 1
    gaps = q_gaps(net, obs)
    assert gaps["states"] == 4
    np.testing.assert_allclose(gaps["median_gap"], np.median([0.1, 0.01, 0.001, 0.0001]), rtol=1e-4)
    assert gaps["median_bf16_step"] == 2.0 ** -7  # bf16 numbers in [1, 2) lie 1/128 apart
    assert gaps["share_gap_below_half_step"] == 0.5  # 0.001 and 0.0001 are below 1/256


def test_the_angle_scan_finds_its_minima_and_the_window_below_the_next_basin_by_hand():
    def loss(a):  # minima: -90 (0.5, narrow), 0 (1.0) and +90 (1.1, broad)
        return float(min(0.5 + 0.1 * circular_distance(a, -90.0) ** 2,
                         1.0 + 0.01 * circular_distance(a, 0.0) ** 2,
                         1.1 + 0.001 * circular_distance(a, 90.0) ** 2))

    angles = np.arange(-179.0, 181.0, 1.0)
    losses = np.array([loss(a) for a in angles])
    assert [a for a, _ in local_minima(angles, losses)] == [-90.0, 0.0, 90.0]
    assert local_minima(angles, losses)[0] == (-90.0, 0.5)
    lo, hi = window(loss, -90.0, 1.0, 1.0)  # below the basin at 0: |a + 90| < sqrt(5) = 2.236
    assert (lo, hi) == (pytest.approx(-92.2), pytest.approx(-87.8))
    assert circular_distance(179.0, -179.0) == 2.0


def test_the_diagnosis_prints_its_three_parts_on_a_tiny_pipeline(repo: Path):
    run(["dvc", "repro", "train_env_model", "collect_target_memory"], repo)
    out = run([sys.executable, "-m", "ktrl.diagnose", "--disc-steps", "3", "--batches", "1",
               "--states", "20"], repo)
    text = out.stdout
    for line in ("1. gradient norm", "   gan", "   q_bf16_head", "(a) M_T undone", "(d) other states of M_S",
                 "3. Q_S on M_S"):
        assert line in text, text
    assert "accuracy" in text and "bf16 step" in text
    scan = run([sys.executable, "-m", "ktrl.angle_landscape", "--batches", "1", "--step", "30"], repo).stdout
    assert "batch 1: local minima" in scan and "a window of" in scan, scan
