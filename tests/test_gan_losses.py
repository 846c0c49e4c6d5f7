import torch

from ktrl.gan_losses import (
    cycle_loss,
    feature_loss,
    gan_loss,
    identity_loss,
    mean_frame_distance,
    model_loss,
    motion_weights,
    q_loss,
    quantize,
    relative_model_loss,
    weighted_sum,
)


def test_gan_loss_by_hand():
    logits = torch.tensor([[0.5, -1.0]])
    torch.testing.assert_close(gan_loss(logits, True), torch.tensor((0.25 + 4.0) / 2))
    torch.testing.assert_close(gan_loss(logits, False), torch.tensor((0.25 + 1.0) / 2))


def test_cycle_loss_by_hand():
    a, b = torch.zeros(1, 2), torch.tensor([[0.5, 1.0]])
    c, d = torch.ones(1, 1), torch.tensor([[0.25]])
    torch.testing.assert_close(cycle_loss(a, b, c, d), torch.tensor(0.75 + 0.75))


def test_identity_loss_charges_a_generator_that_changes_a_state_of_its_own_task():
    # one stack of 2 frames, 1x2 pixels: the left pixel is a moving ball (0 -> 1), the right one a
    # static 0.5. A G_T that dims the ball to 0.5 in the newest frame changes a source state.
    s = torch.tensor([[[[0.0, 0.5]], [[1.0, 0.5]]]])
    dimmed = torch.tensor([[[[0.0, 0.5]], [[0.5, 0.5]]]])
    assert float(identity_loss(s, s, s, s)) == 0.0  # generators that leave their own task alone
    # error 0.5 at the moving pixel of one frame, weight 1 + 3: 2 / 4 elements on G_T's side
    torch.testing.assert_close(identity_loss(s, dimmed, s, s, change_weight=3.0), torch.tensor(0.5))
    torch.testing.assert_close(identity_loss(s, s, s, dimmed, change_weight=0.0), torch.tensor(0.125))


def test_q_loss_by_hand_over_all_actions():
    def q(x):
        return torch.cat([x.sum(1, keepdim=True), 2 * x.sum(1, keepdim=True)], 1)  # (B,2)

    real, rec = torch.tensor([[1.0, 1.0]]), torch.tensor([[1.0, 2.0]])
    # Q(real) = (2, 4), Q(rec) = (3, 6): mean |diff| over both actions = (1 + 2) / 2
    torch.testing.assert_close(q_loss(q, real, rec), torch.tensor(1.5))


def test_model_loss_by_hand():
    def f(s, a):
        return s + a[:, None].float()

    s, a, nxt = torch.tensor([[0.0, 1.0]]), torch.tensor([1]), torch.tensor([[1.0, 3.0]])
    torch.testing.assert_close(model_loss(f, s, a, nxt), torch.tensor(0.5))


def test_zero_weight_removes_the_gradient_of_its_term():
    x = torch.tensor(2.0, requires_grad=True)
    y = torch.tensor(3.0, requires_grad=True)
    total = weighted_sum({"gan": x * x, "m": 5 * y}, {"gan": 1.0, "m": 0.0})
    total.backward()
    assert x.grad == 4.0 and y.grad == 0.0


def test_change_weighted_cycle_loss_by_hand():
    # one stack of 2 frames, 1x2 pixels: the left pixel moves (0 -> 1), the right one stays at 0.5
    real = torch.tensor([[[[0.0, 0.5]], [[1.0, 0.5]]]])
    rec = torch.tensor([[[[0.5, 0.5]], [[0.5, 0.75]]]])
    torch.testing.assert_close(motion_weights(real, 3.0), torch.tensor([[[[4.0, 1.0]]]]))
    # errors 0.5, 0, 0.5, 0.25; weights 4, 1, 4, 1 -> (2 + 0 + 2 + 0.25) / 4 per direction
    expected = torch.tensor(2 * 4.25 / 4)
    torch.testing.assert_close(cycle_loss(real, rec, real, rec, change_weight=3.0), expected)
    torch.testing.assert_close(cycle_loss(real, rec, real, rec, change_weight=0.0),
                               torch.tensor(2 * 1.25 / 4))


def _linear_q(weights):
    """Q(x) = x @ weights: (B,D) -> (B,A)."""
    w = torch.tensor(weights)
    return lambda x: x @ w


def test_q_loss_counts_the_state_value_that_every_action_shares():
    q = _linear_q([[1.0, 0.0], [0.0, 1.0]])  # Q(x) = x
    real, rec = torch.tensor([[1.0, 3.0]]), torch.tensor([[11.0, 13.0]])  # same advantages, value +10
    assert float(q_loss(q, real, rec)) == 10.0


def test_feature_loss_by_hand():
    def phi(x):
        return x * 2.0

    real, rec = torch.tensor([[0.0, 1.0]]), torch.tensor([[0.5, 1.0]])
    torch.testing.assert_close(feature_loss(phi, real, rec), torch.tensor(0.5))


def test_quantize_rounds_to_grey_levels_and_passes_the_gradient_straight_through():
    x = torch.tensor([0.0, 0.3, 100.4 / 255.0, 1.0, 1.2], requires_grad=True)
    y = quantize(x)
    torch.testing.assert_close(y, torch.tensor([0.0, 76.0 / 255.0, 100.0 / 255.0, 1.0, 1.0]))
    y.sum().backward()
    torch.testing.assert_close(x.grad, torch.ones(5))
    noisy = quantize(torch.full((1000,), 0.5), noise=0.02, generator=torch.Generator().manual_seed(0))
    levels = noisy * 255.0
    torch.testing.assert_close(levels, levels.round())
    assert len(torch.unique(noisy)) > 5


def test_l_q_keeps_a_gradient_for_a_q_difference_of_1e_4_under_bf16_autocast():
    """Q near 1 resolves only to 0.0078 in bf16: an error of 1e-4 must still reach the input."""
    from ktrl.formats.frames.networks import QNetwork
    from ktrl.q_views import PreciseQ

    net = QNetwork(6, 0.25).eval().requires_grad_(False)
    net.features = torch.nn.Sequential(torch.nn.Flatten())  # the head's input is the state itself
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.weight[:, 0] = 0.01
        net.head.bias.fill_(1.0)
    real = torch.zeros(2, 128)
    rec = real.clone()
    rec[:, 0] = 0.01  # Q(rec) - Q(real) = 1e-4 for every action
    for fp32_head, expect_gradient in ((True, True), (False, False)):
        x = rec.clone().requires_grad_(True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = q_loss(PreciseQ(net, fp32_head=fp32_head), real, x)
        loss.backward()
        assert (float(x.grad.abs().sum()) > 0.0) == expect_gradient
        if fp32_head:
            assert abs(float(loss.detach()) - 1e-4) < 1e-6


def test_relative_model_loss_by_hand_is_l_m_over_the_change_of_the_newest_frame():
    def f(s, a):
        return s + a[:, None, None].float()

    s = torch.tensor([[[0.0, 1.0], [0.0, 0.0]]])  # (B=1, C=2 frames, 2 values): newest frame [0, 0]
    nxt = torch.tensor([[[0.0, 0.0], [2.0, 4.0]]])  # newest frame [2, 4]: a mean change of 3
    a = torch.tensor([1])
    # F predicts [[1, 2], [1, 1]]: errors 1, 2, 1, 3 -> L_M 1.75
    torch.testing.assert_close(model_loss(f, s, a, nxt), torch.tensor(1.75))
    torch.testing.assert_close(relative_model_loss(f, s, a, nxt), torch.tensor(1.75 / 3.0))
    # halving the picture halves L_M and the change alike: the ratio does not reward it
    torch.testing.assert_close(relative_model_loss(lambda x, y: 0.5 * f(2 * x, y), 0.5 * s, a, 0.5 * nxt),
                               relative_model_loss(f, s, a, nxt))


def test_mean_frame_distance_by_hand_compares_the_mean_newest_frames():
    real_s = torch.tensor([[[9.0, 9.0], [0.0, 2.0]], [[9.0, 9.0], [2.0, 2.0]]])  # newest mean [1, 2]
    mapped = torch.tensor([[[5.0, 5.0], [1.0, 0.0]], [[5.0, 5.0], [1.0, 1.0]]])  # newest mean [1, 0.5]
    torch.testing.assert_close(mean_frame_distance(mapped, real_s), torch.tensor(0.75))
    assert float(mean_frame_distance(real_s.flip(0), real_s)) == 0.0  # the order of states is not seen
