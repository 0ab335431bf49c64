"""The fault-injection check of ``benchmarks/faults.py`` with three SIGKILLs, one of each
kind (at a random moment, inside a checkpoint write, at a rename inside a file or policy
write): the resumed run loses and repeats no log row, equals the uninterrupted one bit for
bit, and leaves nothing half-written."""

import pytest

from benchmarks.faults import KILL_MODES, run_faults


@pytest.mark.slow
def test_three_kills_lose_nothing(tmp_path):
    figures = run_faults(str(tmp_path), kills=3, seed=1, log=lambda *_: None)
    assert [o["mode"] for o in figures["outcomes"]] == list(KILL_MODES)
    assert figures["kills_landed"] == 3, figures["outcomes"]
    assert figures["rows_lost"] == 0 and figures["rows_duplicated"] == 0
    assert figures["rows"] == figures["rows_reference"] == 40
    assert figures["rows_equal_to_uninterrupted"]
    assert figures["parameters_bit_identical"] == {"last": True, "best": True}
    assert figures["evaluate_works"] and figures["recovered"]
    assert figures["stranded"] == []
