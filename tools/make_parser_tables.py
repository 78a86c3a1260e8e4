"""Regenerate hitab_dsl/language/parse_tables.py: the LALR tables of grammars/hfa.lark as data.

Building the parser from the grammar takes lark about a quarter of a second, on every start of
the process; loading the same parser from its serialized tables takes milliseconds. The tables
are written as Python literals (dicts, lists, strings and numbers: no pickle, no code), with the
SHA-256 of the grammar they were built from and the lark version that built them. At run time
:mod:`hitab_dsl.language.parser` uses them only when both still match, and otherwise builds the
parser from the grammar as before, so a stale file costs time, never correctness. The table's
symbols and states are renumbered canonically (lark's own numbering changes from run to run),
so the script writes the same bytes every time.
``tests/test_parse_tables.py`` fails when the file is not what this script would write.

    .venv/bin/python tools/make_parser_tables.py           # rewrite the file
    .venv/bin/python tools/make_parser_tables.py --check   # exit 1 if it is out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hitab_dsl.atomic import atomic_write
from hitab_dsl.language.parser import tables_source

OUT = Path(__file__).resolve().parents[1] / "hitab_dsl" / "language" / "parse_tables.py"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="change nothing; exit 1 if the file is out of date")
    args = parser.parse_args(argv)
    text = tables_source()
    current = OUT.read_text(encoding="utf-8") if OUT.exists() else None
    if args.check:
        if current != text:
            print(f"{OUT} is out of date: run tools/make_parser_tables.py", file=sys.stderr)
            return 1
        print(f"{OUT} is up to date")
        return 0
    if current == text:
        print(f"{OUT}: unchanged")
    else:
        atomic_write(OUT, text)
        print(f"wrote {OUT} ({len(text):,} characters)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
