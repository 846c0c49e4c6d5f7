import math

from ktrl.evaluation import mean_ci95, transfer_ratio


def test_mean_and_ci95_by_hand():
    mean, ci = mean_ci95([1.0, 3.0])
    # sample std of (1, 3) is sqrt(2); 1.96 * sqrt(2) / sqrt(2) = 1.96
    assert mean == 2.0 and math.isclose(ci, 1.96)
    assert mean_ci95([5.0, 5.0, 5.0]) == (5.0, 0.0)
    assert math.isnan(mean_ci95([4.0])[1])


def test_transfer_ratio_is_the_share_of_the_gap_closed():
    assert transfer_ratio(20.0, -20.0, 20.0) == 1.0
    assert transfer_ratio(0.0, -20.0, 20.0) == 0.5
    assert transfer_ratio(-20.0, -20.0, 20.0) == 0.0
    assert math.isnan(transfer_ratio(1.0, 5.0, 5.0))  # a source no better than random
