import torch

from ktrl.losses import huber_loss, q_lambda_returns, td_target


def test_td_target_by_hand():
    r = torch.tensor([1.0, 0.0, -1.0])
    next_max = torch.tensor([2.0, 3.0, 4.0])
    term = torch.tensor([False, False, True])
    y = td_target(r, next_max, term, gamma=0.5)
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.5 * 2.0, 0.5 * 3.0, -1.0]))


def test_huber_by_hand():
    pred = torch.tensor([0.0, 0.0])
    target = torch.tensor([0.5, 3.0])
    # 0.5 * 0.25 = 0.125 ; 1 * (3 - 0.5) = 2.5 ; mean 1.3125
    torch.testing.assert_close(huber_loss(pred, target), torch.tensor(1.3125))


def test_q_lambda_returns_by_hand():
    # one env, three steps, gamma 0.5, lambda 0.5
    r = torch.tensor([[1.0], [0.0], [2.0]])
    v = torch.tensor([[4.0], [8.0], [16.0]])  # max Q of s1, s2, s3
    cut = torch.tensor([[False], [False], [False]])
    g = q_lambda_returns(r, v, cut, gamma=0.5, lam=0.5)
    g2 = 2.0 + 0.5 * 16.0  # 10
    g1 = 0.0 + 0.5 * (0.5 * 8.0 + 0.5 * g2)  # 4.5
    g0 = 1.0 + 0.5 * (0.5 * 4.0 + 0.5 * g1)  # 3.125
    torch.testing.assert_close(g, torch.tensor([[g0], [g1], [g2]]))


def test_q_lambda_returns_stop_at_game_ends():
    r = torch.tensor([[1.0], [5.0]])
    v = torch.tensor([[0.0], [3.0]])  # the game terminated at t=0: its next value is 0
    cut = torch.tensor([[True], [False]])
    g = q_lambda_returns(r, v, cut, gamma=0.9, lam=1.0)
    torch.testing.assert_close(g, torch.tensor([[1.0], [5.0 + 0.9 * 3.0]]))


def test_lambda_zero_is_one_step_q_learning():
    r = torch.rand(5, 3)
    v = torch.rand(5, 3)
    cut = torch.zeros(5, 3, dtype=torch.bool)
    torch.testing.assert_close(q_lambda_returns(r, v, cut, 0.99, 0.0), r + 0.99 * v)
