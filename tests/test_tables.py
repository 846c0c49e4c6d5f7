"""The markdown tables of the report and the sweeps, and the dotted keys of params.yaml."""

import pytest

from ktrl.config import lookup
from ktrl.tables import cell, markdown


def test_cell_formats_floats_none_and_the_rest():
    assert cell(18.7333) == "18.7"
    assert cell(18.7333, 2) == "18.73"
    assert cell(None) == "–"
    assert cell(1200) == "1200"
    assert cell("rot90") == "rot90"


def test_markdown_gives_header_rule_and_rows():
    assert markdown(["a", "b"], [["1", "2"], ["3", "4"]]) == [
        "| a | b |", "|---|---|", "| 1 | 2 |", "| 3 | 4 |"]
    assert markdown(["only"], []) == ["| only |", "|---|"]


def test_lookup_walks_dotted_keys_and_names_the_missing_one():
    data = {"lambda_m": 10.0, "correspondence": {"steps": 1200, "bf16": False}}
    assert lookup(data, "lambda_m") == 10.0
    assert lookup(data, "correspondence.steps") == 1200
    assert lookup(data, "correspondence") == {"steps": 1200, "bf16": False}
    for missing in ("correspondence.nope", "nope.steps", "lambda_m.x"):
        with pytest.raises(KeyError, match=missing.replace(".", r"\.")):
            lookup(data, missing)
