import shutil
import subprocess
import sys

import pytest
from conftest import ROOT

from ktrl.errors import KtError
from ktrl.resources import MB, memory_store_bytes, require_free_disk


def test_refuses_when_the_disk_is_short_and_says_what_it_needs(tmp_path):
    free = shutil.disk_usage(tmp_path).free
    require_free_disk(tmp_path / "not" / "yet" / "made", MB, "a small thing")  # a parent exists
    with pytest.raises(KtError, match=r"not enough free disk for the source memory: needs [\d,]+ MB, "
                                      r"[\d,]+ MB free"):
        require_free_disk(tmp_path / "m.zarr", free + 1024 * MB, "the source memory")


def test_memory_estimate_covers_the_measured_store():
    # The committed 10,000-transition source store is 11.1 MB (metrics/source_memory.json).
    assert memory_store_bytes(10_000) > 11.1e6


def test_a_stage_stops_before_writing_when_the_disk_is_short(tmp_path):
    """collect_memory with a disk that reports 1 MB free: one line, exit 2, no store."""
    code = (
        "import shutil, sys, collections\n"
        "U = collections.namedtuple('U', 'total used free')\n"
        "shutil.disk_usage = lambda p: U(1 << 40, (1 << 40) - (1 << 20), 1 << 20)\n"
        f"sys.argv = ['collect_memory.py', '--role', 'target', '--out', r'{tmp_path / 't.zarr'}',\n"
        f"            '--metrics', r'{tmp_path / 't.json'}', '--params', r'{ROOT / 'params.yaml'}']\n"
        f"exec(compile(open(r'{ROOT / 'stages/collect_memory.py'}').read(), 'collect_memory.py', 'exec'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "not enough free disk for the target memory" in out.stderr
    assert not (tmp_path / "t.zarr").exists() and not (tmp_path / "t.json").exists()
