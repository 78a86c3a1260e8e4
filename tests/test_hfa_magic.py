"""The ``%%hfa`` cell magic (hitab_dsl.notebook.magic), driven through IPython's own shell as a
notebook would drive it (no kernel): ``%load_ext hitab_dsl``, then cells run with
``run_cell``; what a cell prints and displays is captured as Jupyter would show it."""

from __future__ import annotations

import os
import shutil
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest
from IPython.core.error import UsageError
from IPython.core.interactiveshell import InteractiveShell
from IPython.utils.capture import capture_output
from traitlets.config import Config

from hitab_dsl.model import load_library
from hitab_dsl.notebook.magic import SAVED_MARKER, check_cell

ROOT = Path(__file__).resolve().parents[1]
HAS_DOT = shutil.which("dot") is not None

CRUISE = textwrap.dedent("""\
    behavior Forward;
    behavior Turn;
    feature Near: boolean;
    hfa Cruise {
        features Near;
        start state Go: Forward;
        state Spin: Turn;
        from Go { Near -> Spin; }
        from Spin { not Near -> Go; }
    }
""")

SEEK = textwrap.dedent("""\
    import "world.hfa";
    hfa Seek {
        features bearing = DirectionTo(Deposit);
        start state Ahead: Forward;
        state Left: RotateLeft;
        from Ahead { bearing > 0.3 -> Left; }
        from Left { bearing <= 0.05 -> Ahead; }
    }
""")


@dataclass
class Ran:
    ok: bool
    error: BaseException | None
    stdout: str
    stderr: str
    outputs: list[dict]

    @property
    def svgs(self) -> list[str]:
        return [o["image/svg+xml"] for o in self.outputs if "image/svg+xml" in o]


@pytest.fixture(scope="module")
def ipython(tmp_path_factory: pytest.TempPathFactory):
    """One IPython shell for this module, with its profile in a temporary folder and no history
    database (nothing written in the home folder), cleared afterwards."""
    config = Config()
    config.HistoryManager.enabled = False
    before = os.environ.get("IPYTHONDIR")
    os.environ["IPYTHONDIR"] = str(tmp_path_factory.mktemp("ipython"))
    try:
        ip = InteractiveShell.instance(config=config)
    finally:
        if before is None:
            os.environ.pop("IPYTHONDIR")
        else:
            os.environ["IPYTHONDIR"] = before
    ip.run_line_magic("load_ext", "hitab_dsl")
    yield ip
    InteractiveShell.clear_instance()


@pytest.fixture()
def shell(ipython, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)
    ip = ipython
    for name in ("hfa_library", "lib", "mine"):
        ip.user_ns.pop(name, None)
    yield ip
    for name in ("hfa_library", "lib", "mine"):
        ip.user_ns.pop(name, None)


def run(ip: InteractiveShell, options: str, body: str) -> Ran:
    with capture_output() as cap:
        result = ip.run_cell(f"%%hfa {options}".rstrip() + "\n" + body)
    return Ran(result.success, result.error_in_exec, cap.stdout, cap.stderr,
               [dict(o.data) for o in cap.outputs])


@pytest.fixture()
def forage(tmp_path: Path) -> Path:
    """A copy of the forage library: a cell may be saved into it."""
    copy = tmp_path / "forage"
    shutil.copytree(ROOT / "library" / "forage", copy,
                    ignore=shutil.ignore_patterns("traces", "experiments", "worlds"))
    return copy


def test_the_extension_registers_the_cell_magic(shell) -> None:
    assert "hfa" in shell.magics_manager.magics["cell"]


def test_a_valid_cell_binds_its_library_and_draws_the_hfa_it_defines(shell) -> None:
    ran = run(shell, "", CRUISE)
    assert ran.ok, ran.stderr
    library = shell.user_ns["hfa_library"]
    assert library.ok and set(library.hfas) == {"Cruise"}
    assert "0 errors, 0 warnings; `hfa_library` is the library (1 file, 1 HFA" in ran.stdout
    assert ran.stderr == ""
    assert len(ran.outputs) == 1
    if HAS_DOT:
        assert "Cruise" in ran.svgs[0] and "Spin" in ran.svgs[0]
    # --name binds another variable, which the next cell uses.
    assert run(shell, "--name mine", CRUISE).ok
    assert shell.user_ns["mine"].hfa("Cruise").start == "Go"


def test_the_last_hfa_defined_is_drawn_unless_show_names_another(shell) -> None:
    two = CRUISE + "hfa Idle { start state Wait: Forward; }\n"
    ran = run(shell, "", two)
    if HAS_DOT:
        assert "Wait" in ran.svgs[0] and "Spin" not in ran.svgs[0]
    ran = run(shell, "--show Cruise", two)
    if HAS_DOT:
        assert "Spin" in ran.svgs[0]


def test_a_typo_is_reported_on_the_cells_own_line_and_binds_nothing(shell) -> None:
    typo = CRUISE.replace("state Spin: Turn;", "state Spin: Turnn;")
    ran = run(shell, "", typo)
    assert ran.ok and ran.outputs == []  # shown, not raised: the notebook goes on
    # `state Spin` is the body's 7th line: the cell's 8th, the %%hfa line being the first.
    assert "cell:8:17: error[E202]: unknown behavior or HFA `Turnn`" in ran.stdout
    assert "     8 |     state Spin: Turnn;" in ran.stdout
    assert "       |                 ^~~~~" in ran.stdout
    assert "hint: did you mean `Turn`?" in ran.stdout
    assert "1 error, 0 warnings: nothing bound; `hfa_library` is not bound" in ran.stdout
    assert "hfa_library" not in shell.user_ns
    # An earlier good run's library stays, and the cell says so.
    assert run(shell, "", CRUISE).ok
    ran = run(shell, "", typo)
    assert "`hfa_library` keeps its earlier value" in ran.stdout


def test_a_syntax_error_points_at_the_cell_and_shows_its_first_line(shell) -> None:
    ran = run(shell, "--name lib", "hfa Broken {\n")
    assert "cell:2:" in ran.stdout and "error[E1" in ran.stdout
    check = check_cell("behavior X\n", first_line="%%hfa")
    assert check.library is None and check.diagnostics[0].path == "cell"
    assert check.diagnostics[0].span.line >= 2


def test_library_resolves_against_the_folder(shell, forage: Path) -> None:
    ran = run(shell, f"--library {forage}", SEEK)
    assert ran.ok and "0 errors" in ran.stdout, ran.stdout
    library = shell.user_ns["hfa_library"]
    assert "Seek" in library.hfas and "ReturnWithBox" in library.hfas  # the folder, and the cell
    assert not (forage / "<cell>.hfa").exists()  # read from memory: nothing written
    if HAS_DOT:
        assert "Ahead" in ran.svgs[0]
    # Without --library the folder's primitives are unknown; without the import, not visible.
    ran = run(shell, "", SEEK)
    assert "error[E403]" in ran.stdout  # world.hfa is not in the working directory
    ran = run(shell, f"--library {forage}", SEEK.replace('import "world.hfa";\n', ""))
    assert "cell:3:" in ran.stdout and "not visible here" in ran.stdout
    assert 'add `import "world.hfa";`' in ran.stdout


def test_quoted_paths_with_spaces(shell, forage: Path) -> None:
    spaced = forage.rename(forage.parent / "my forage")
    target = spaced / "seek.hfa"
    ran = run(shell, f'--library "{spaced}" --save \'{target}\'', SEEK)
    assert ran.ok and "0 errors" in ran.stdout, (ran.error, ran.stdout)
    assert target.is_file()


def test_a_layout_cell_draws_the_layout(shell, forage: Path) -> None:
    cell = SEEK.replace('import "world.hfa";', 'import "world.hfa";\nimport "forager.hfa";')
    cell += "layout Tiny { roots 3; level 0: Forager runs Seek; }\n"
    ran = run(shell, f"--library {forage}", cell)
    assert ran.ok and "0 errors" in ran.stdout, ran.stdout
    assert "Tiny" in shell.user_ns["hfa_library"].layouts
    if HAS_DOT:
        assert "layout Tiny: 3 units" in ran.svgs[0]


def test_save_writes_the_cell_atomically_and_replaces_only_its_own_file(shell,
                                                                       forage: Path) -> None:
    target = forage / "seek.hfa"
    ran = run(shell, f"--library {forage} --save {target}", SEEK)
    assert ran.ok and f"saved to {target}" in ran.stdout, ran.stdout + ran.stderr
    text = target.read_text(encoding="utf-8")
    assert text.startswith(SEEK) and text.rstrip().endswith(SAVED_MARKER)
    assert load_library(forage).ok and "Seek" in load_library(forage).hfas
    # Run again: the cell replaces the file it wrote (and is that file, not a duplicate).
    changed = SEEK.replace("0.3", "0.4")
    ran = run(shell, f"--library {forage} --save {target}", changed)
    assert ran.ok and "0 errors" in ran.stdout, ran.stdout
    assert "0.4" in target.read_text(encoding="utf-8")
    # A cell with errors is not saved.
    ran = run(shell, f"--library {forage} --save {target}", changed.replace("Left;", "Lft;", 1))
    assert "not saved" in ran.stdout and "0.4 -> Left" in target.read_text(encoding="utf-8")
    # A file someone wrote is never replaced: one line, the file as it was.
    hand = forage / "world.hfa"
    before = hand.read_bytes()
    ran = run(shell, f"--library {forage} --save {hand}", SEEK)
    assert isinstance(ran.error, UsageError) and "it is a .hfa file" in str(ran.error)
    assert hand.read_bytes() == before and "Traceback" not in ran.stderr
    # Without --library the cell is checked as the file it will be, beside its imports.
    alone = forage / "alone.hfa"
    ran = run(shell, f"--save {alone}", SEEK)
    assert ran.ok and alone.is_file(), ran.stdout


@pytest.mark.parametrize("options,message", [
    ("--bogus 3", "unrecognized arguments: --bogus 3"),
    ("stray", "unrecognized arguments: stray"),
    ("--library", "expected one argument"),
    ("--library no/such/folder", "--library no/such/folder: no such folder"),
    ("--name 3x", "--name 3x: not a Python name"),
    ("--name class", "--name class: not a Python name"),
    ("--save notes.txt", "--save notes.txt: a library file's name ends in .hfa"),
    ("--save missing/dir/x.hfa", "--save missing/dir/x.hfa: no folder missing/dir"),
    ("--save .hidden.hfa", "a hidden file is not part of a library"),
    ("--show Nowhere", "--show Nowhere: no HFA `Nowhere` in the library"),
    ("--show Cruse", "did you mean `Cruise`?"),
])
def test_bad_options_give_one_line_and_no_traceback(shell, options: str, message: str) -> None:
    ran = run(shell, options, CRUISE)
    assert isinstance(ran.error, UsageError), (ran.error, ran.stdout)
    assert message in str(ran.error)
    assert ran.stderr.strip() == f"UsageError: {ran.error}"
    assert "hfa_library" not in shell.user_ns and ran.outputs == []


def test_library_that_is_a_file_or_holds_several_libraries_is_refused(shell,
                                                                       tmp_path: Path) -> None:
    (tmp_path / "plain.txt").write_text("x", encoding="utf-8")
    ran = run(shell, "--library plain.txt", CRUISE)
    assert isinstance(ran.error, UsageError) and "not a folder" in str(ran.error)
    ran = run(shell, f"--library {ROOT / 'library'}", CRUISE)
    assert isinstance(ran.error, UsageError)
    assert "library folders (forage, patrol)" in str(ran.error)


def test_save_outside_the_library_folder_is_refused(shell, forage: Path,
                                                    tmp_path: Path) -> None:
    ran = run(shell, f"--library {forage} --save {tmp_path / 'elsewhere.hfa'}", SEEK)
    assert isinstance(ran.error, UsageError) and "save it there" in str(ran.error)
    assert not (tmp_path / "elsewhere.hfa").exists()


def test_importing_hitab_dsl_does_not_import_ipython() -> None:
    import subprocess
    import sys

    code = ("import sys, hitab_dsl; hitab_dsl.load_library; "
            "print('IPython' in sys.modules, 'hitab_dsl.notebook.magic' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    assert out == ["False", "False"]


def test_a_layout_too_large_to_draw_unit_by_unit_shows_its_summary() -> None:
    from hitab_dsl.viz.render import LayoutDiagram

    forage = load_library(ROOT / "library" / "forage")
    full = LayoutDiagram(forage, "FourLevel625")
    small = LayoutDiagram(forage, "FourLevel625", max_nodes=100)
    assert not full.summary and small.summary
    assert small.source.count("->") < 5 < full.source.count("->")
    with pytest.raises(KeyError, match="FourLevel625"):
        LayoutDiagram(forage, "FourLevel62")


def test_warnings_do_not_stop_a_cell_and_one_without_hfas_draws_nothing(shell) -> None:
    stuck = CRUISE.replace("from Spin { not Near -> Go; }\n", "")
    ran = run(shell, "", stuck)
    assert "warning[W222]" in ran.stdout and "0 errors, 1 warning; `hfa_library` is" in ran.stdout
    assert shell.user_ns["hfa_library"].ok
    ran = run(shell, "--name lib", "behavior Forward;\n")
    assert ran.ok and "nothing to draw: the cell defines no HFA or layout" in ran.stdout
    assert ran.outputs == [] and set(shell.user_ns["lib"].behaviors) == {"Forward"}
    ran = run(shell, "--name lib", "")  # IPython's own refusal, one line too
    assert isinstance(ran.error, UsageError) and "cell body is empty" in str(ran.error)
    assert "Traceback" not in ran.stderr
