"""Every file the package reads goes through hitab_dsl/reading.py (BAD-INPUTS.md 52): this test
fails when code under hitab_dsl/ opens or reads a file another way, outside reading.py and the
writers of atomic.py and outputs.py, so the next file kind gets the reader's rules (regular
files only, a cap, never blocking) by construction, not by a later fix."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hitab_dsl"
ALLOWED = {"reading.py", "atomic.py", "outputs.py"}
# Calls that open or read a file: plain names, and the last part of a dotted call.
NAMES = {"open"}
METHODS = {"read_text", "read_bytes", "open", "read_table", "read_parquet", "read_csv",
           "read_json", "ParquetFile", "fromfile", "loadtxt", "genfromtxt", "imread",
           "memmap"}
# (os.read is not listed: its descriptor comes from os.open, which is, or from a pipe.)
MODULE_CALLS = {("json", "load"), ("tomllib", "load"), ("np", "load"), ("numpy", "load"),
                ("pickle", "load"), ("marshal", "load"), ("io", "open"), ("os", "open"),
                ("gzip", "open"), ("zipfile", "ZipFile"), ("tarfile", "open"),
                ("shutil", "copy"), ("shutil", "copy2"), ("shutil", "copyfile"),
                ("shutil", "copytree")}
# Reading bytes already read (through the reader) from memory is not reading a file.
IN_MEMORY = {"BufferReader", "BytesIO", "StringIO"}


def _in_memory(node: ast.Call) -> bool:
    first = node.args[0] if node.args else None
    if not isinstance(first, ast.Call):
        return False
    func = first.func
    return (func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")) \
        in IN_MEMORY


def _offences(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or _in_memory(node):
            continue
        func = node.func
        name = None
        if isinstance(func, ast.Name) and func.id in NAMES:
            name = func.id
        elif isinstance(func, ast.Attribute):
            owner = func.value.id if isinstance(func.value, ast.Name) else None
            if (owner, func.attr) in MODULE_CALLS or func.attr in METHODS:
                name = f"{owner + '.' if owner else '.'}{func.attr}"
        if name is not None:
            where = path.relative_to(PACKAGE.parent) if path.is_relative_to(PACKAGE) \
                else path
            found.append(f"{where}:{node.lineno}: {name}(...)")
    return found


def test_no_file_is_read_outside_the_reader() -> None:
    offences = [o for path in sorted(PACKAGE.rglob("*.py")) if path.name not in ALLOWED
                or path.parent != PACKAGE for o in _offences(path)]
    assert not offences, "read through hitab_dsl/reading.py instead:\n" + "\n".join(offences)


def test_the_check_sees_a_read(tmp_path) -> None:
    """The scan itself finds each way of reading (it can fail)."""
    sample = tmp_path / "sample.py"
    sample.write_text("import json, numpy as np\nfrom pathlib import Path\n"
                      "def f(p):\n    open(p)\n    Path(p).read_text()\n    json.load(p)\n"
                      "    np.load(p)\n    p.open()\n    print(p)\n", encoding="utf-8")
    assert len(_offences(sample)) == 5, _offences(sample)
