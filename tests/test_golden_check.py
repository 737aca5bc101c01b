"""The golden comparison's bound: byte-identical tables pass; tables that differ only in the
last digits of their numbers (another CPU) pass within the stated relative bound; any other
difference fails."""

from __future__ import annotations

import importlib.util
from pathlib import Path

spec = importlib.util.spec_from_file_location(
    "check_golden", Path(__file__).resolve().parents[1] / "benchmarks" / "check_golden.py")
check_golden = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check_golden)

OLD = "method,data_collected\nmeta-DRL,1.5319944050297396\nvanilla,0.5\n"


def test_numbers_within_the_bound_pass_and_others_fail():
    d = check_golden.largest_difference
    assert d(OLD, OLD) == 0.0
    another_cpu = OLD.replace("1.5319944050297396", "1.531994404774402")
    assert 0 < d(OLD, another_cpu) <= check_golden.RTOL
    assert d(OLD, OLD.replace("0.5", "0.51")) > check_golden.RTOL
    assert d(OLD, OLD.replace("vanilla", "joint")) is None  # a text cell
    assert d(OLD, OLD + "joint,1.0\n") is None  # another row
    assert d(OLD, OLD.replace("0.5", "nan")) is None
