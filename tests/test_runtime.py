import pytest
import torch

from ktrl.errors import KtError
from ktrl.runtime import resolve_device


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the machine without CUDA")
def test_cuda_without_cuda_is_a_clear_error_and_auto_falls_back(capsys):
    with pytest.raises(KtError, match="device: cuda was requested but torch sees no CUDA device"):
        resolve_device("cuda")
    assert resolve_device("auto") == torch.device("cpu")
    assert "device: auto -> cpu (no CUDA device found)" in capsys.readouterr().err
    assert resolve_device("cpu") == torch.device("cpu")


def test_bf16_autocast_is_on_the_device_in_use():
    import torch

    from ktrl.runtime import bf16_autocast

    assert bf16_autocast(torch.device("cpu"), True).device == "cpu"
    assert bf16_autocast("cuda", False).device == "cuda"  # no CUDA needed to build a disabled one
    x = torch.ones(2, 2)
    with bf16_autocast(x.device, True):
        assert (x @ x).dtype == torch.bfloat16
    with bf16_autocast(x.device, False):
        assert (x @ x).dtype == torch.float32
