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


def _table2(data, success):
    keys = ("meta-DRL", "joint (no update)", "joint (adapt)", "joint knows centre (no update)",
            "vanilla", "scratch")
    return [{"key": k, "method": k, "data_collected": d, "success_rate": s, "reward": 10.0 * d,
             "updates": 0 if "no update" in k else 5} for k, d, s in zip(keys, data, success)]


def test_reading_says_table_two_in_one_line():
    from scenarios.reproduce import reading
    table = _table2((2.2382, 1.4296, 2.1569, 1.2566, 1.6194, 0.3718),
                    (0.1367, 0.1033, 0.06, 0.0, 0.52, 0.07))
    assert reading(table) == (
        "Table II (data collected per episode, success): meta-DRL adapted 2.24 (13.7 %), "
        "joint learning without update 1.43 (10.3 %), adapted 2.16 (6.0 %), joint learning "
        "knowing the centre without update 1.26 (0.0 %), vanilla DRL adapted 1.62 (52.0 %), "
        "from scratch 0.37 (7.0 %); meta-DRL adapted collects the most")
    # another winner is named, with meta-DRL's gap; the table is only read
    table[4]["data_collected"] = 2.5
    before = [dict(r) for r in table]
    assert reading(table).endswith("; vanilla DRL adapted collects the most, meta-DRL 0.26 less")
    assert table == before
    # rows without an update count fall back on their key; another key is named by its method
    for r in table:
        del r["updates"]
    table.append({"key": "extra", "method": "an extra row", "data_collected": 2.5,
                  "success_rate": 1.0})
    text = reading(table)
    assert "vanilla DRL adapted 2.50" in text and "an extra row adapted 2.50 (100.0 %)" in text
    assert text.endswith("; vanilla DRL adapted and an extra row adapted collect the most, "
                         "meta-DRL 0.26 less")


def test_reading_names_a_collapse_of_every_trained_method():
    from scenarios.reproduce import reading
    table = _table2((1.532,) * 5 + (1.058,), (0.8867,) * 5 + (0.3233,))
    text = reading(table)
    assert "meta-DRL adapted 1.53 (88.7 %)" in text and "from scratch 1.06 (32.3 %)" in text
    assert text.endswith("; all 5 trained rows are identical: the methods fly one policy")
    table[2]["success_rate"] = 0.9  # one row differs: no collapse, a winner by data
    assert reading(table).endswith(
        "; meta-DRL adapted, joint learning without update, joint learning adapted, joint "
        "learning knowing the centre without update and vanilla DRL adapted collect the most")
    assert reading([]) == "Table II: no rows"
