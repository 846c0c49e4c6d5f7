import pytest
import torch

from ktrl.errors import KtError
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.registry import load_qnetwork, save_qnetwork


def test_round_trip_in_eval_mode(tmp_path):
    net = QNetwork(6, 0.25, True)
    save_qnetwork(tmp_path / "q.pt", net, {"eval_mean_reward": 1.0})
    loaded, meta = load_qnetwork(tmp_path / "q.pt")
    x = torch.rand(2, 4, 84, 84)
    torch.testing.assert_close(loaded(x), net.eval()(x))
    assert not loaded.training and meta["eval_mean_reward"] == 1.0


def test_missing_truncated_and_foreign_files_are_named(tmp_path):
    with pytest.raises(KtError, match="model file not found"):
        load_qnetwork(tmp_path / "none.pt")
    save_qnetwork(tmp_path / "q.pt", QNetwork(6, 0.25), {})
    data = (tmp_path / "q.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(KtError, match="cut.pt: not a readable model file"):
        load_qnetwork(tmp_path / "cut.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(KtError, match="other.pt: not a ktrl.qnetwork/1 or ktrl.mlp_qnetwork/1 file"):
        load_qnetwork(tmp_path / "other.pt")


def test_weights_of_another_architecture_are_refused(tmp_path):
    save_qnetwork(tmp_path / "q.pt", QNetwork(6, 0.25), {})
    state = torch.load(tmp_path / "q.pt", weights_only=True)
    state["arch"]["width"] = 0.5
    torch.save(state, tmp_path / "q.pt")
    with pytest.raises(KtError, match="weights do not fit the recorded architecture"):
        load_qnetwork(tmp_path / "q.pt")


def test_the_norm_is_kept_in_the_file_and_an_older_file_without_it_loads_as_map(tmp_path):
    net = QNetwork(6, 0.25, True, norm="channels")
    save_qnetwork(tmp_path / "q.pt", net, {})
    loaded, _ = load_qnetwork(tmp_path / "q.pt")
    assert loaded.arch["norm"] == "channels"
    x = torch.rand(2, 4, 84, 84)
    torch.testing.assert_close(loaded(x), net.eval()(x))
    old = QNetwork(6, 0.25, True)
    save_qnetwork(tmp_path / "old.pt", old, {})
    state = torch.load(tmp_path / "old.pt", weights_only=False)
    del state["arch"]["norm"]
    torch.save(state, tmp_path / "old.pt")
    loaded, _ = load_qnetwork(tmp_path / "old.pt")
    assert loaded.arch["norm"] == "map"
    torch.testing.assert_close(loaded(x), old.eval()(x))
