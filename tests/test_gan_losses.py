import torch

from ktrl.gan_losses import cycle_loss, gan_loss, model_loss, motion_weights, q_loss, weighted_sum


def test_gan_loss_by_hand():
    logits = torch.tensor([[0.5, -1.0]])
    torch.testing.assert_close(gan_loss(logits, True, "lsgan"), torch.tensor((0.25 + 4.0) / 2))
    torch.testing.assert_close(gan_loss(logits, False, "lsgan"), torch.tensor((0.25 + 1.0) / 2))
    sig = torch.sigmoid(logits)
    expected = -(torch.log(sig[0, 0]) + torch.log(sig[0, 1])) / 2
    torch.testing.assert_close(gan_loss(logits, True, "log"), expected)
    expected_fake = -(torch.log(1 - sig[0, 0]) + torch.log(1 - sig[0, 1])) / 2
    torch.testing.assert_close(gan_loss(logits, False, "log"), expected_fake)


def test_cycle_loss_by_hand():
    a, b = torch.zeros(1, 2), torch.tensor([[0.5, 1.0]])
    c, d = torch.ones(1, 1), torch.tensor([[0.25]])
    torch.testing.assert_close(cycle_loss(a, b, c, d), torch.tensor(0.75 + 0.75))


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
