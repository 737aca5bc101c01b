"""The reports' tables (``scenarios.report``): markdown rows as the documents quote them (cells
unpadded, missing ones empty, numbers as written), the terminal's table aligned."""

from __future__ import annotations

import math

from scenarios.report import markdown_table, mean_ci, plus_minus, text_table


def test_markdown_rows_are_their_cells_unpadded():
    rows = [{"method": "meta-DRL", "seeds": 2, "data": "2.00 ± 0.00"},
            {"method": "a much longer method name", "data": "1.50", "seeds": None}]
    assert markdown_table(rows, ["method", "seeds", "data", "paper"]) == "\n".join([
        "| method | seeds | data | paper |",
        "|---|---|---|---|",
        "| meta-DRL | 2 | 2.00 ± 0.00 |  |",
        "| a much longer method name | None | 1.50 |  |"])
    assert markdown_table([], ["", "value"]) == "|  | value |\n|---|---|"


def test_the_terminal_table_aligns_its_columns():
    text = text_table([{"method": "meta-DRL", "reward": "134.1 ± 42.0"},
                       {"method": "x", "reward": "1.50"}], ["method", "reward"])
    head, rule, first, second = text.splitlines()
    assert head.startswith("method") and head.endswith("reward")
    assert set(rule) == {"-", " "} and len(rule) == len(first) == len(second)
    assert first.startswith("meta-DRL ") and second.startswith("x ")
    assert first.endswith("134.1 ± 42.0") and second.endswith(" 1.50")  # right-aligned, as written


def test_intervals_are_written_only_when_finite():
    assert plus_minus(0.5, 0.05, 100, 1) == "50.0 ± 5.0"
    assert plus_minus(1.0, math.nan) == "1.00" and plus_minus(1.0, None) == "1.00"
    mean, ci = mean_ci([1.0, math.nan, 3.0])
    assert mean == 2.0 and ci > 0
    assert math.isnan(mean_ci([math.nan])[0])
