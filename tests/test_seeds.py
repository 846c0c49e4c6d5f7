"""Environment seeds: every use has its own range, and no two ranges share a seed."""

from pathlib import Path

import pytest

from ktrl import seeds
from ktrl.seeds import RANGES, SeedRange, overlaps


def test_no_two_ranges_share_a_seed():
    assert overlaps() == []
    covered = [s for r in RANGES for s in (r.seeds().start, r.seeds().stop - 1)]
    assert covered == sorted(covered)  # in the order of the table, each above the last


def test_an_overlap_is_found():
    a, b = SeedRange("a", 0, 10), SeedRange("b", 9, 10)
    assert overlaps((a, b, SeedRange("c", 19, 1))) == [("a", "b")]


def test_every_use_the_pipeline_has_is_a_range():
    names = {r.name for r in RANGES}
    assert names == {"source_train", "source_stop", "source_test", "memory_source", "memory_target",
                     "selection", "test", "finetune", "illustration"}
    assert len({r.offset for r in RANGES}) == len(RANGES)


def test_a_set_of_games_must_fit_its_range():
    r = SeedRange("small", 100, 5)
    assert r.seed(7) == 107 and r.seed(7, 4) == 111 and r.seed(7, 0, 5) == 107
    with pytest.raises(ValueError, match="small"):
        r.seed(7, 3, 3)


def test_a_resumed_run_plays_games_no_earlier_set_played():
    n, base = 64, seeds.SOURCE_TRAIN.seed(0)
    sets = [range(seeds.resumed(base, n, k), seeds.resumed(base, n, k) + n) for k in (0, 1, 7, 1953)]
    assert all(set(a).isdisjoint(b) for i, a in enumerate(sets) for b in sets[i + 1:])
    assert max(sets[-1]) < seeds.SOURCE_TRAIN.offset + seeds.SOURCE_TRAIN.size


def _table_offsets(text: str) -> dict[str, int]:
    """Range name -> first offset, from the rows of a markdown or docstring table of ranges."""
    out = {}
    for line in text.splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[1].replace(",", "").isdigit():
            out[cells[0]] = int(cells[1].replace(",", ""))
    return out


EVALUATION_PAGE = Path(__file__).parents[1] / "docs/evaluation.md"


@pytest.mark.parametrize("text", [seeds.__doc__, EVALUATION_PAGE.read_text()],
                         ids=["seeds.py", "docs/evaluation.md"])
def test_the_tables_of_ranges_in_the_docs_are_the_code_s(text):
    assert _table_offsets(text) == {r.name: r.offset for r in RANGES}
