"""The options every example and benchmark shares come from ``openmm_kernelbd.scripting``."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from openmm_kernelbd.scripting import QUICK_HELP, arguments_text, command_line, script_parser, write_results

ROOT = Path(__file__).resolve().parent.parent


def test_the_parser_has_quick_and_the_output_folder():
    parser = script_parser("First paragraph\nstill first.\n\nSecond.", out="docs/x")
    assert parser.description == "First paragraph\nstill first."
    assert parser.parse_args([]).quick is False and parser.parse_args([]).out == Path("docs/x")
    assert parser.parse_args(["--quick", "--out", "/tmp/y"]).out == Path("/tmp/y")
    assert QUICK_HELP in parser.format_help()
    assert script_parser("", out="a", out_flag="--output").parse_args([]).output == Path("a")
    assert not hasattr(script_parser("", out="a", quick=None).parse_args([]), "quick")
    with pytest.raises(SystemExit):  # a required output folder
        script_parser("", out_required=True).parse_args([])
    with pytest.raises(ValueError, match="'--out' or '--output'"):
        script_parser("", out_flag="-o")


def test_the_command_line_quotes_the_arguments_given():
    assert arguments_text(["--quick", "--out", "x"]) == "--quick --out x"
    assert command_line("/anywhere/examples/hdpe_measurements.py", ["--quick"]) == "python examples/hdpe_measurements.py --quick"


def test_every_script_parses_its_options_through_the_helper():
    scripts = sorted((ROOT / "examples").glob("*.py")) + sorted((ROOT / "benchmarks").glob("*.py"))
    by_hand = [str(p.relative_to(ROOT)) for p in scripts
               if re.search(r"argparse\.ArgumentParser\(|add_argument\(\s*\"--quick\"", p.read_text())]
    assert not by_hand, "use openmm_kernelbd.scripting.script_parser in: " + ", ".join(by_hand)
    assert all("script_parser(" in p.read_text() for p in scripts if "add_argument(" in p.read_text())


def test_write_results_writes_the_table_and_the_rows(tmp_path):
    rows = [{"n": 1, "ms": 0.5}, {"n": 2, "ms": 0.25}]
    write_results(tmp_path / "new", "thing", "# a table\n", rows)
    assert (tmp_path / "new" / "thing.md").read_text() == "# a table\n"
    assert (tmp_path / "new" / "thing.csv").read_text().splitlines() == ["n,ms", "1,0.5", "2,0.25"]
