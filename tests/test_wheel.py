"""The wheel built from pyproject.toml works on its own, away from the source tree.

Build it with `python -m build --wheel`, install it into a fresh venv outside the checkout, and
run that venv's `hitab validate` on the repository's library from a folder outside the tree:
the grammar and the bundle schema must come from the installed package, and `import hitab_dsl`
must find the installed copy, not the source tree. The wheel carries the paper's libraries as
package data: `hitab examples DIR` copies them out, and they validate there.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LIBRARY = REPO / "library"
DATA_FILES = ("hitab_dsl/grammars/hfa.lark", "hitab_dsl/schemas/bundle.schema.json",
              "hitab_dsl/examples/forage/forager.hfa", "hitab_dsl/examples/patrol/robot.hfa",
              "hitab_dsl/examples/README.md", "hitab_dsl/language/parse_tables.py")


def _clean_env() -> dict[str, str]:
    """The environment minus anything that would make Python see this checkout or this venv."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env["PYTHONNOUSERSITE"] = "1"
    return env


def _run(args: list[str | Path], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=_clean_env(), text=True,
                          capture_output=True, timeout=timeout)


def _check(result: subprocess.CompletedProcess[str], what: str) -> None:
    assert result.returncode == 0, (f"{what} exited {result.returncode}\n--- stdout\n"
                                    f"{result.stdout[-4000:]}\n--- stderr\n{result.stderr[-4000:]}")


def _build_wheel(outdir: Path, cwd: Path) -> Path:
    build = [sys.executable, "-m", "build", "--wheel", "--outdir", outdir, REPO]
    result = _run(build, cwd)
    if result.returncode != 0:
        # No registry for the isolated build env: build with this venv's own hatchling.
        has_hatchling = _run([sys.executable, "-c", "import hatchling"], cwd).returncode == 0
        if not has_hatchling:
            pytest.fail("the isolated wheel build failed and hatchling is not installed in this "
                        "venv for a --no-isolation build (add hatchling to the test extra)\n"
                        + result.stderr[-4000:])
        result = _run(build[:3] + ["--no-isolation"] + build[3:], cwd)
    _check(result, "python -m build --wheel")
    wheels = sorted(outdir.glob("hitab_dsl-*.whl"))
    assert len(wheels) == 1, f"expected one wheel in {outdir}, found {wheels}"
    return wheels[0]


@pytest.mark.slow
def test_wheel_installs_and_validates_the_library_outside_the_tree(tmp_path: Path) -> None:
    assert not tmp_path.resolve().is_relative_to(REPO), "the scratch folder must be outside"
    wheel = _build_wheel(tmp_path / "dist", tmp_path)

    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    for data in DATA_FILES:
        assert data in names, f"{data} is missing from {wheel.name}"
    assert not any(n.startswith(("tests/", "library/", "grammars/")) for n in names), \
        "the wheel ships only the package"

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False, clear=True, symlinks=True).create(env_dir)
    python = env_dir / "bin" / "python"
    site_packages = sorted((env_dir / "lib").glob("python3*/site-packages"))
    # The dependencies are this venv's, already installed by the set-up (installing them all
    # again took three minutes of the suite): its site-packages goes on the new venv's path
    # *after* the new venv's own, as a plain path, so the editable install's hook (a .pth file
    # there, processed only for site directories) never runs and hitab_dsl can only come from
    # the wheel. `pip check` then holds the wheel's declared requirements against them.
    ours = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    (site_packages[0] / "zz_dependencies.pth").write_text("\n".join(ours) + "\n")
    _check(_run([sys.executable, "-m", "pip", "--python", python, "install", "--quiet",
                 "--no-deps", "--no-index", wheel], tmp_path), "pip install the wheel")
    _check(_run([sys.executable, "-m", "pip", "--python", python, "check"], tmp_path),
           "pip check: the wheel's requirements against the installed dependencies")

    probe = (
        "import json, sys, hitab_dsl\n"
        "from importlib import resources\n"
        "root = resources.files('hitab_dsl')\n"
        "print(json.dumps({'file': hitab_dsl.__file__, 'sys_path': sys.path,\n"
        "    'data': {n: root.joinpath(n).is_file() for n in sys.argv[1:]}}))\n"
    )
    relative = [d.split("/", 1)[1] for d in DATA_FILES]
    result = _run([python, "-c", probe, *relative], tmp_path)
    _check(result, "import hitab_dsl in the new venv")
    seen = json.loads(result.stdout)
    installed = Path(seen["file"]).resolve()
    assert site_packages and installed.is_relative_to(site_packages[0].resolve()), \
        f"hitab_dsl imported from {installed}, not from the new venv's site-packages"
    assert not installed.is_relative_to(REPO), f"hitab_dsl imported from the source tree"
    # No other entry of the path could give the package hitab_dsl (the source tree, an
    # editable hook; the editable install keeps only its data files in site-packages).
    others = [p for p in seen["sys_path"] if p and Path(p).resolve() != site_packages[0].resolve()]
    assert not any((Path(p) / "hitab_dsl" / "__init__.py").exists() or Path(p).resolve() == REPO
                   for p in others), f"the source tree is on sys.path: {seen['sys_path']}"
    for name, present in seen["data"].items():
        assert present, f"hitab_dsl/{name} is not in the installed package"

    hitab = env_dir / "bin" / "hitab"
    result = _run([hitab, "validate", LIBRARY], tmp_path)
    _check(result, f"hitab validate {LIBRARY} (installed wheel, cwd {tmp_path})")

    # The shipped libraries, copied out of the installed package, are the repository's.
    copied = tmp_path / "examples"
    _check(_run([hitab, "examples", copied], tmp_path), "hitab examples")
    assert (copied / "forage" / "forager.hfa").read_bytes() == \
        (LIBRARY / "forage" / "forager.hfa").read_bytes()
    assert sorted(p.name for p in copied.iterdir() if p.is_dir()) == ["forage", "patrol"]
    _check(_run([hitab, "validate", copied], tmp_path), "hitab validate the copied examples")
    refused = _run([hitab, "examples", copied], tmp_path)
    assert refused.returncode == 1 and "not empty" in refused.stderr

    # The wheel registers the .hfa lexer with Pygments (the `pygments.lexers` entry point),
    # and the installed `hitab lsp` starts (it answers --help; the server itself: test_lsp.py).
    lexer = _run([python, "-c", "from pygments.lexers import get_lexer_by_name; "
                  "import sys; lexer = get_lexer_by_name('hfa'); "
                  "print(sys.modules[type(lexer).__module__].__file__)"], tmp_path)
    _check(lexer, "get_lexer_by_name('hfa') in the new venv")
    assert Path(lexer.stdout.strip()).resolve().is_relative_to(site_packages[0].resolve())
    _check(_run([hitab, "lsp", "--help"], tmp_path), "hitab lsp --help (installed wheel)")
