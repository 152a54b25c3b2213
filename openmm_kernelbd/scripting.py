"""What every example and benchmark script shares: ``--quick``, the output folder, provenance.

The scripts in ``examples/`` and ``benchmarks/`` each write a results file under ``docs/``
with the command that made it and the machine it ran on beside the numbers, and each has a
``--quick`` smoke mode that the tests run. This module is that common part and nothing else:

- ``script_parser(__doc__, out="docs/...", quick="...")``: an ``argparse`` parser with the
  script's description, ``--quick`` and the output folder (``--out``; ``out_flag="--output"``
  for the benchmarks that spell it so); the script adds its own options to it.
- ``arguments_text(argv)`` and ``command_line(__file__, argv)``: the command line that the
  results file quotes, for ``main(argv)`` called from a test or from the shell; the machine
  beside it is ``provenance.describe_machine()``.
- ``write_csv(path, rows)`` and ``write_results(out, name, markdown, rows)``: a CSV of dict rows,
  and ``name.md`` with ``name.csv`` in the folder ``out``.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

#: ``--quick``'s help where a script gives none.
QUICK_HELP = "a smoke run of seconds, for the tests"


def script_parser(doc: str, *, out=None, out_required: bool = False, out_flag: str = "--out",
                  out_help: str | None = None, quick: str | None = QUICK_HELP) -> argparse.ArgumentParser:
    """A parser with the script's description (``doc``'s first paragraph), ``--quick`` and ``out_flag``.

    ``out`` is the output folder's (or file's) default path, ``out_required`` makes the
    option required instead; ``quick`` is ``--quick``'s help, or None for a script
    without a quick mode.
    """
    if out_flag not in ("--out", "--output"):
        raise ValueError(f"out_flag is '--out' or '--output', got {out_flag!r}")
    parser = argparse.ArgumentParser(description=(doc or "").split("\n\n")[0].strip(),
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    if quick is not None:
        parser.add_argument("--quick", action="store_true", help=quick)
    default = None if out is None else Path(out)
    parser.add_argument(out_flag, type=Path, default=default, required=out_required,
                        help=out_help or "where the results go")
    return parser


def arguments_text(argv=None) -> str:
    """The arguments as typed: ``argv`` when ``main(argv)`` is called, else the shell's."""
    return " ".join(sys.argv[1:] if argv is None else list(argv))


def command_line(script_file, argv=None) -> str:
    """``python <folder>/<script>.py <arguments>``, the folder being the script's own (examples, benchmarks)."""
    path = Path(script_file)
    return f"python {path.parent.name}/{path.name} {arguments_text(argv)}"


def write_csv(path: Path, rows: list[dict]) -> None:
    """``rows`` (dicts, the columns the first row's keys) as a CSV file with a header line."""
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def write_results(out: Path, name: str, markdown: str, rows: list[dict]) -> None:
    """Write ``markdown`` to ``out/name.md`` and ``rows`` to ``out/name.csv`` (``write_csv``), making ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text(markdown)
    write_csv(out / f"{name}.csv", rows)
