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
