"""`jaxstl monitor`: results equal the library's, bad files and flags fail clearly, and
nothing half-written is left behind."""

import csv
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import jaxstl
from jaxstl.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "hopper_trace.csv"
HOPPER = "eventually[0,15](v > 0.5) and always[0,20]((z > 0.7) and (abs(a) < 1))"


def read(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(c) for c in r] for r in rows[1:]])


def example_signals():
    header, data = read(EXAMPLE)
    return {h: data[:, i] for i, h in enumerate(header)}


@pytest.mark.parametrize("mode", ["offline", "online"])
def test_out_csv_matches_the_library(tmp_path, mode):
    out = tmp_path / "rho.csv"
    assert main(["monitor", HOPPER, str(EXAMPLE), "--mode", mode, "--out", str(out)]) == 0
    header, data = read(out)
    assert header == ["t", "classical", "agm", "lse", "softmax", "sss"]
    sig = example_signals()
    np.testing.assert_array_equal(data[:, 0], sig["t"])
    for i, name in enumerate(header[1:], start=1):
        if mode == "online":
            want = jaxstl.Monitor(HOPPER, name).run(sig)
        else:
            want = jaxstl.robustness(HOPPER, sig, name)
        np.testing.assert_allclose(data[:, i], want, rtol=1e-5, atol=1e-6)
    assert sorted(os.listdir(tmp_path)) == ["rho.csv"]  # no temporary file left


def test_table_with_selected_semantics_and_params(capsys):
    code = main(["monitor", "eventually[0,3](v > 0)", str(EXAMPLE), "--semantics",
                 "classical,sss", "--param", "sss.eta=10"])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split() == ["t", "classical", "sss"]
    assert len(lines) == 2 + 40
    first = lines[2].split()
    v = example_signals()["v"]
    assert float(first[1]) == pytest.approx(max(v[:4]), abs=1e-5)
    sss10 = jaxstl.robustness("eventually[0,3](v > 0)", {"v": v}, jaxstl.semantics("sss", eta=10))
    assert float(first[2]) == pytest.approx(float(sss10[0]), rel=1e-4)


def write(tmp_path, text, name="trace.csv"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("content, args, message", [
    ("v,z\n1,2\n", ["x > 0"], "no column 'x'"),
    ("v\n1\nabc\n", ["v > 0"], "line 3, column 'v': 'abc' is not a finite number"),
    ("v\n1\nnan\n", ["v > 0"], "'nan' is not a finite number"),
    ("v\n1\n\n", ["v > 0"], None),                       # a blank line is fine
    ("", ["v > 0"], "is empty"),
    ("v\n", ["v > 0"], "no data rows"),
    ("v,w\n1\n", ["v > 0"], "line 2: 1 cells, expected 2"),
    ("t,v\n0,1\n2,1\n", ["v > 0"], "must step by exactly 1"),
    ("v,v\n1,2\n", ["v > 0"], "duplicate column"),
    ("v\n1\n", ["v >"], "bad spec"),
    ("v\n1\n", ["v > 0", "--semantics", "fuzzy"], "unknown semantics 'fuzzy'"),
    ("v\n1\n", ["v > 0", "--param", "sss.eta=-1"], "positive"),
    ("v\n1\n", ["v > 0", "--param", "eta=3"], "SEMANTICS.NAME=VALUE"),
    ("v\n1\n", ["v > 0", "--semantics", "lse", "--param", "sss.eta=3"], "not among"),
    ("v\n1\n", ["true"], "reads no signal"),
])
def test_bad_files_and_flags(tmp_path, capsys, content, args, message):
    path = write(tmp_path, content)
    out = tmp_path / "out.csv"
    code = main(["monitor", args[0], path, *args[1:], "--out", str(out)])
    err = capsys.readouterr().err
    if message is None:
        assert code == 0 and out.exists()
        return
    assert code == 2
    assert message in err, err
    assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == ["trace.csv"]


def test_missing_file_and_missing_out_directory(tmp_path, capsys):
    assert main(["monitor", "v > 0", str(tmp_path / "nope.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["monitor", "v > 0", str(EXAMPLE), "--out", str(tmp_path / "d" / "o.csv")]) == 2
    assert "no such directory" in capsys.readouterr().err


def test_console_script_runs_the_readme_command():
    # The README's main job, as a user runs it (the entry point installed by pip).
    exe = pathlib.Path(sys.executable).with_name("jaxstl")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "jaxstl.cli"]
    proc = subprocess.run(cmd + ["monitor", HOPPER, str(EXAMPLE), "--mode", "online"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[1].split() == ["t", "classical", "agm", "lse", "softmax", "sss"]
    assert len(lines) == 42
