"""Presets (docs/fidelity.md, "Presets"): `paper` (this package's defaults) and `authors` (the
authors' code) as world keys, named in a world file, by a treatment, by `--preset`, or swept
in a grid; both run under both engines with identical records."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.diagnostics import HitabError
from hitab_dsl.engine.check import compare
from hitab_dsl.experiments.spec import load_experiment
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import Program
from hitab_dsl.worlds.config import PRESETS, ForageConfig, Mechanics, check_world_config

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"
EXP1 = (LIBRARY / "worlds" / "exp1.toml").read_text(encoding="utf-8")


def test_a_world_file_s_preset_fills_what_it_does_not_say() -> None:
    text = 'preset = "authors"\n' + EXP1.replace("grab = 5.0\n", "")
    config, problems = check_world_config(text, "w.toml")
    assert not problems
    assert config.grab == 14.0 and config.turn_rate == 0.1  # exp1.toml says turn_rate itself
    assert config.mechanics == Mechanics(box_geometry="fixed", box_reference="corner",
                                         full_boxes_visible=False, collection="release",
                                         placement="anywhere", wall="turn", pulling="nudge")
    paper, _ = check_world_config('preset = "paper"\n' + EXP1, "w.toml")
    plain, _ = check_world_config(EXP1, "w.toml")
    assert paper == plain  # the paper as its text reads: the defaults, unchanged
    for bad, hint in (('preset = "authers"', "did you mean `authors`?"),
                      ("preset = 3", "presets: paper, authors")):
        config, problems = check_world_config(bad + "\n" + EXP1, "w.toml")
        assert config is None and problems[0].code == "C109" and problems[0].span.line == 1
        assert problems[0].hint == hint


def test_every_reader_of_a_world_file_applies_its_preset(tmp_path) -> None:
    """The forage-only readers (check_config, load_config) too: a file naming `authors` was
    read with the paper's mechanics by them, while experiments and `hitab run` applied it."""
    from hitab_dsl.worlds.config import check_config, load_config, load_world_config

    text = 'preset = "authors"\n' + EXP1.replace("grab = 5.0\n", "")
    path = tmp_path / "w.toml"
    path.write_text(text, encoding="utf-8")
    expected, _ = check_world_config(text, "w.toml")
    assert check_config(text, "w.toml")[0] == expected
    assert load_config(path) == load_world_config(path) == expected
    assert load_config(path).grab == 14.0 and load_config(path).mechanics.pulling == "nudge"
    config, problems = check_config('preset = "authers"\n' + EXP1, "w.toml")
    assert config is None and problems[0].code == "C109"


def _experiment(tmp_path: Path, extra: str, grid: str = "") -> Path:
    path = tmp_path / "e.toml"
    path.write_text(f'''
name = "e"
library = "{LIBRARY}"
runs = 1
steps = 50
[[treatments]]
name = "swarm"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Swarm50"
{extra}
{grid}''', encoding="utf-8")
    return path


def test_a_treatment_s_preset_goes_over_its_world_and_a_cell_over_the_preset(tmp_path) -> None:
    plain = load_experiment(_experiment(tmp_path, "")).treatments[0]
    authors = load_experiment(_experiment(tmp_path, 'preset = "authors"')).treatments[0]
    assert authors.config.grab == 14.0 and authors.config.turn_rate == 0.0349  # over the file
    assert authors.config.mechanics.collection == "release"
    assert authors.digest() != plain.digest()  # what a result depends on
    same = load_experiment(_experiment(tmp_path, ""), preset="authors").treatments[0]
    assert same.config == authors.config  # --preset: every treatment that names none
    swept = load_experiment(_experiment(tmp_path, 'preset = "authors"',
                                        "[grid.world]\ngrab = [5.0, 14.0]\n"))
    assert [c.treatments[0].config.grab for c in swept.cells] == [5.0, 14.0]
    both = load_experiment(_experiment(tmp_path, "", '[grid.treatments]\npreset = '
                                       '["paper", "authors"]\n'))
    assert [c.treatments[0].config.mechanics.wall for c in both.cells] == ["slide", "turn"]
    with pytest.raises(HitabError) as caught:
        load_experiment(_experiment(tmp_path, 'preset = "autors"'))
    assert any(d.code == "X110" and "did you mean `authors`" in d.message
               for d in caught.value.diagnostics)


def test_run_with_a_preset_is_the_world_with_its_keys(tmp_path, capsys) -> None:
    written = EXP1.replace("turn_rate = 0.1", "turn_rate = 0.0349").replace(
        "grab = 5.0", "grab = 14.0") + "\n[mechanics]\n" + "\n".join(
        f"{key.split('.', 1)[1]} = " + ("false" if value is False else f'"{value}"')
        for key, value in PRESETS["authors"].items() if key.startswith("mechanics.")) + "\n"
    (tmp_path / "authors.toml").write_text(written, encoding="utf-8")
    args = ["--library", str(LIBRARY), "--layout", "Swarm50", "--steps", "400"]
    assert main(["run", str(LIBRARY / "worlds" / "exp1.toml"), *args, "--preset", "authors"]) \
        == 0
    preset = capsys.readouterr().out
    assert main(["run", str(tmp_path / "authors.toml"), *args]) == 0
    assert capsys.readouterr().out.replace("authors", "exp1") == preset.replace(
        "authors", "exp1")
    assert main(["run", str(LIBRARY / "worlds" / "exp1.toml"), *args, "--preset", "x"]) == 2
    assert "no preset 'x'" in capsys.readouterr().err


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("layout, behaviors", [("Groups10x5", "trained"),
                                               ("Swarm50", "hand-coded")])
def test_both_presets_run_identically_under_both_engines(preset, layout, behaviors) -> None:
    from hitab_dsl.engine.check import trained_stand_ins
    from hitab_dsl.worlds.config import preset_keys

    config, problems = check_world_config(EXP1, "exp1.toml", preset_keys(preset))
    assert not problems and isinstance(config, ForageConfig)
    library = load_library(LIBRARY)
    program = Program(library, substitute=trained_stand_ins(library)
                      if behaviors == "trained" else {})
    assert compare(program, config, layout=layout, ticks=300) is None
