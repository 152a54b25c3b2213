"""Every reference to docs/theory.md names a section or an equation that it has, and no
reference to the old, unshipped model notes is left.

Code, tests, examples, benchmarks and docs cite the theory as ``docs/theory.md section 8``,
``docs/theory.md eq 2.5`` or ``docs/theory.md eqs 4.2-4.3`` (a line break may fall inside).
Sections are the document's ``## N.`` and ``### N.M`` headings; equations the ``(N.M)``
labels that end its formula lines. The document's own "eq N.M" / "section N" are checked too.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
THEORY = ROOT / "docs" / "theory.md"

#: Where references live. Recorded run output (``*.jsonl``: error messages of past runs,
#: kept as they were written) is a record, not a reference, and is not read.
SEARCHED = ("openmm_kernelbd", "tests", "examples", "benchmarks", "docs", "scripts")
SUFFIXES = {".py", ".md", ".txt", ".sh", ".toml", ".cfg", ".ini"}

REFERENCE = re.compile(r"theory\.md[`'\"]*,?\s+(sections?|eqs?)\s+(\d+(?:\.\d+)?(?:\s*(?:,|-|and)\s*\d+(?:\.\d+)?)*)")
#: Inside the document: its own equations are numbered N.M, the paper's (cited as "paper eq N") are not.
INTERNAL = re.compile(r"\b(sections?|eqs?)\s+(\d+\.\d+(?:\s*(?:,|-|and)\s*\d+\.\d+)*|(?<=section )\d+\b(?!\.))")
OLD_NOTES = "MODEL" + ".md"  # spelled apart so that this file does not match itself


def theory_labels(text: str) -> tuple[set[str], set[str]]:
    """(sections, equations) of the theory document."""
    sections = set(re.findall(r"^##\s+(\d+)\.\s", text, re.M)) | set(re.findall(r"^###\s+(\d+\.\d+)\s", text, re.M))
    equations = set(re.findall(r"\((\d+\.\d+)\)\s*$", text, re.M))
    return sections, equations


def unresolved(text: str, sections: set[str], equations: set[str], pattern=REFERENCE) -> list[str]:
    """The references in ``text`` whose section or equation does not exist."""
    bad = []
    for kind, numbers in pattern.findall(text):
        labels = sections if kind.startswith("section") else equations
        for number in re.split(r"\s*(?:,|-|and)\s*", numbers):
            if number not in labels:
                bad.append(f"{kind} {number}")
    return bad


def searched_files():
    files = [ROOT / "README.md"]
    for folder in SEARCHED:
        files += [p for p in sorted((ROOT / folder).rglob("*")) if p.is_file() and p.suffix in SUFFIXES]
    return files


def test_the_theory_numbers_its_sections_and_equations():
    sections, equations = theory_labels(THEORY.read_text())
    assert {str(n) for n in range(1, 14)} <= sections
    assert "Slip-springs" in THEORY.read_text()
    assert {"2.5", "3.3", "4.2", "8.3", "9.1", "12.1"} <= equations
    # the document's own cross-references resolve
    assert unresolved(THEORY.read_text(), sections, equations, INTERNAL) == []


def test_every_theory_reference_resolves_and_no_old_reference_remains():
    sections, equations = theory_labels(THEORY.read_text())
    broken, old = [], []
    for path in searched_files():
        if path in (THEORY, Path(__file__).resolve()):  # this file holds a wrong reference on purpose
            continue
        text = path.read_text(errors="replace")
        broken += [f"{path.relative_to(ROOT)}: {ref}" for ref in unresolved(text, sections, equations)]
        old += [f"{path.relative_to(ROOT)}:{n}" for n, line in enumerate(text.splitlines(), 1) if OLD_NOTES in line]
    assert not broken, "references to docs/theory.md that it does not have:\n" + "\n".join(broken)
    assert not old, f"references to {OLD_NOTES}, which is not in the repository (cite docs/theory.md):\n" + "\n".join(old)


def test_a_wrong_reference_is_caught():
    sections, equations = {"1", "2", "2.1"}, {"2.1", "2.2", "2.3"}
    text = "see docs/theory.md\n  eqs 2.1-2.3, docs/theory.md section 2 and docs/theory.md eq 2.9 or section 7"
    assert unresolved(text, sections, equations) == ["eq 2.9"]
    assert unresolved("``docs/theory.md`` sections 1 and 3", sections, equations) == ["sections 3"]
