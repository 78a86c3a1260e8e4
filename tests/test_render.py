"""Diagrams (hitab_dsl.viz.render) and `hitab render`: every HFA and layout of every library.

The libraries are found by glob under ``library/``; an embedded library (written to a temporary
folder) is always tested too, since it has what the shipped ones may lack: a learned tree with
``<=`` tests, ``any`` rules, flag states, a controller over a controller with ``direct`` states,
and a layout wide enough to collapse into ``… N more``.

DOT text is checked by reading it back: statements are split into node ids and attributes, and
quoted labels are decoded (``\\"`` -> ``"``, ``\\\\`` -> ``\\``, ``\\n`` -> a line break).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.graphs.build import hfa_graph, layout_tree
from hitab_dsl.language import ast
from hitab_dsl.model import load_library
from hitab_dsl.model import model as m
from hitab_dsl.viz import render
from hitab_dsl.viz.render import (
    HfaDiagram,
    hfa_dot,
    hfa_svg,
    layout_dot,
    library_dot,
    library_svg,
    render_to,
    show,
)

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = sorted({p.parent for p in (ROOT / "library").rglob("*.hfa")})
HAVE_DOT = shutil.which("dot") is not None
needs_dot = pytest.mark.skipif(not HAVE_DOT, reason="the Graphviz `dot` program is not installed")

EMBEDDED = """\
world forage;
flag finished;
target NearestBox;
target Deposit;
behavior Forward;
behavior Rotate(Speed: float [-1, 1]);
behavior GrabBox once;
behavior ReleaseBox once raises finished;
feature DistanceTo(X: target): continuous [0, 300];
feature DirectionTo(X: target): angle;
feature ICanSeeABox: boolean;
feature IAmAttached: boolean;
agent Forager;

hfa Goto(X: target) {
    features dist = DistanceTo(X), DirectionTo(X);
    start state Go: Forward;
    state Turn: Rotate(0.5);
    state Arrived: Forward raises done;
    any { dist < 1 -> Arrived; }
    from Go { DirectionTo(X) > 0.3 or DirectionTo(X) < -0.3 -> Turn; }
    from Turn learned {
        provenance { examples 12; traces "sha256:ab"; random_state 0; }
        if DirectionTo(X) <= 0.25 {
            if dist <= 0.5 { -> {Go: 0.75, Turn: 0.25} samples 4; } else { -> Go samples 5; }
        } else {
            -> Turn samples 3;
        }
    }
}

hfa Forage {
    features ICanSeeABox, IAmAttached;
    start state Search: Goto(NearestBox);
    state Grab: GrabBox;
    state Home: Goto(Deposit);
    state Release: ReleaseBox;
    from Search { ICanSeeABox and raised(done) -> Grab; }
    from Grab { IAmAttached -> Home; not IAmAttached -> Search; }
    from Home { raised(done) -> Release; }
}

controller ForageL1 over Forager {
    feature SomeoneIsFinished = any(raised(finished));
    feature MeanDistance = mean(DistanceTo(Deposit)) within 100;
    hfa ControlForage {
        features SomeoneIsFinished, MeanDistance;
        start state Work: direct Forage;
        state Gather: direct Goto(Deposit);
        from Work { SomeoneIsFinished and MeanDistance <= 40 -> Gather; }
        from Gather { MeanDistance < 5 -> Work; }
    }
}

controller ForageL2 over ForageL1 {
    feature AnyFinished = any(SomeoneIsFinished);
    hfa Top {
        features AnyFinished;
        start state Run: direct ControlForage;
        state Stop: direct ControlForage raises done;
        from Run { AnyFinished -> Stop; }
    }
}

layout Colony {
    roots 2;
    agents 42;
    controllers 8;
    level 2: ForageL2 runs Top over 3;
    level 1: ForageL1 runs ControlForage over 7;
    level 0: Forager runs Forage;
}
"""


@pytest.fixture(scope="module")
def embedded_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("embedded") / "forage_mini"
    folder.mkdir()
    (folder / "lib.hfa").write_text(EMBEDDED, encoding="utf-8")
    return folder


SOURCES = ["embedded", *LIBRARIES]


@pytest.fixture(scope="module", params=SOURCES,
                ids=["embedded", *(p.name for p in LIBRARIES)])
def library(request: pytest.FixtureRequest, embedded_dir: Path) -> m.Library:
    path = embedded_dir if request.param == "embedded" else request.param
    lib = load_library(path)
    assert lib.ok, [f"{d.location()} {d.code} {d.message}" for d in lib.errors]
    return lib


@pytest.fixture()
def embedded(embedded_dir: Path) -> m.Library:
    """A fresh copy, for tests that change the model."""
    lib = load_library(embedded_dir)
    assert lib.ok, [f"{d.location()} {d.code} {d.message}" for d in lib.errors]
    return lib


# ---- reading DOT text back ----------------------------------------------------------------

_ID = r'"(?:[^"\\]|\\.)*"|[^\s"\[\]{};]+'
_ATTRIBUTE = re.compile(r'(\w+)=("(?:[^"\\]|\\.)*"|<|[^\s\]]+)')


def _decode(token: str) -> str:
    if not token.startswith('"'):
        return token
    return re.sub(r"\\(.)", lambda g: "\n" if g.group(1) == "n" else g.group(1), token[1:-1])


@dataclass
class Statement:
    ids: list[str]  # one id for a node, two for an edge
    attrs: dict[str, str]

    @property
    def is_edge(self) -> bool:
        return len(self.ids) == 2

    @property
    def label(self) -> str:
        # Expanded diagrams label their edges with xlabel (placed clear of other labels).
        return self.attrs.get("label", self.attrs.get("xlabel", ""))

    @property
    def text(self) -> str:
        """The label as one line, as it was before wrapping."""
        return self.label.replace("\n", " ")


def statements(source: str) -> list[Statement]:
    out = []
    for line in source.splitlines():
        line = line.strip()
        if not line or line.startswith(("//", "}", "digraph", "subgraph", "graph ", "node ",
                                        "edge ")):
            continue
        head, _, rest = line.partition(" [")
        tokens = re.findall(_ID, head)
        ids = [_decode(t) for t in tokens if t != "->"]
        attrs = {k: _decode(v) for k, v in _ATTRIBUTE.findall(rest)} if rest else {}
        out.append(Statement(ids, attrs))
    return out


def nodes(source: str) -> dict[str, Statement]:
    """Node statements by id (the ones with attributes; rank lists repeat bare ids)."""
    found: dict[str, Statement] = {}
    for s in statements(source):
        if not s.is_edge and s.attrs:
            assert s.ids[0] not in found, f"node id {s.ids[0]!r} drawn twice"
            found[s.ids[0]] = s
    return found


def edges(source: str) -> list[Statement]:
    return [s for s in statements(source) if s.is_edge]


def svg_texts(svg: str) -> list[str]:
    root = ET.fromstring(svg)
    return [t.text or "" for t in root.iter("{http://www.w3.org/2000/svg}text")]


def shown_binding(data: dict) -> str:
    return ("⇒ " if data["kind"] == "direct" else "") + data["binding"]


# ---- the libraries ------------------------------------------------------------------------


def test_libraries_found() -> None:
    # The embedded library is always there; shipped ones are added as they are written.
    assert SOURCES[0] == "embedded"
    for path in LIBRARIES:
        assert any(path.glob("*.hfa"))


@pytest.mark.parametrize("expand", [False, True], ids=["flat", "expanded"])
def test_every_hfa_as_state_machine(library: m.Library, expand: bool) -> None:
    for name in library.all_hfas():
        graph = hfa_graph(library, name)
        source = hfa_dot(library, name, expand=expand).source
        assert "label=<" not in source, "a label was taken as HTML"
        drawn = nodes(source)
        by_label = {s.label.split("\n")[0]: s for s in drawn.values() if "\n" in s.label}
        clusters = re.findall(r"subgraph (" + _ID + ")", source)
        cluster_labels = [_decode(v) for v in re.findall(
            r'graph \[.*?label=("(?:[^"\\]|\\.)*")', source)]
        for state, data in graph.nodes(data=True):
            expected = f"{state}\n{shown_binding(data)}"
            if data["flags"]:
                expected += "\nraises " + ", ".join(data["flags"])
            if state in drawn:  # a plain state node (id = state name at the top level)
                node = drawn[state]
                assert node.label == expected, (name, state)
                shape = "doubleoctagon" if data["flags"] else "ellipse"
                assert node.attrs["shape"] == shape, (name, state)
                if data["start"]:
                    assert node.attrs["penwidth"] == "2.5" and "bold" in node.attrs["style"]
                else:
                    assert "penwidth" not in node.attrs and "bold" not in node.attrs["style"]
            else:  # expanded into a cluster
                runs = next(iter(data["directs"].values())) if data["directs"] else data["behavior"]
                assert expand and runs in library.all_hfas(), (name, state)
                assert f'"cluster_{state}"' in clusters or f"cluster_{state}" in clusters
                assert expected in cluster_labels, (name, state)
        # the start marker: a point with an arrow into the start state (or its cluster)
        assert drawn["#start"].attrs["shape"] == "point"
        entry = [e for e in edges(source) if e.ids[0] == "#start"]
        assert len(entry) == 1
        start = graph.graph["start"]
        if start in drawn:
            assert entry[0].ids[1] == start
        else:
            assert entry[0].ids[1] == f"{start}/#start"
            assert entry[0].attrs["lhead"] == f"cluster_{start}"
        _check_edges(graph, source)
        assert hfa_dot(library, name, expand=expand).source == source, "not deterministic"


def legend_conditions(source: str) -> list[str]:
    raw = re.search(r'"?#legend"? \[label="((?:[^"\\]|\\.)*)"', source)
    if raw is None:
        return []
    out = []
    for line in raw.group(1).split("\\l"):
        line = re.sub(r"^(\[\d+\]|\(unlabelled\)) ", "", line)
        out.extend(part.split(": ", 1)[1] for part in line.split("; ") if " → " in part)
    return [text.replace('\\"', '"').replace("\\\\", "\\") for text in out]


def _check_edges(graph, source: str) -> None:
    top = [e for e in edges(source) if "/" not in e.ids[0] or e.ids[0].count("/") == 1
           and e.ids[0].endswith("/#start")]
    # A label that would land on another is drawn as "[n]" and written out in the legend,
    # one `ends: condition` per line (several joined by "; ").
    labels = [e.text for e in top] + legend_conditions(source)
    any_labels = [e.text for e in top if e.ids[0] == "#any"] + legend_conditions(source)
    for source_state, target, key, data in graph.edges(keys=True, data=True):
        kind = data["kind"]
        condition = data["condition"]
        if kind == "any":
            assert condition in any_labels
        elif kind == "rule":
            assert condition in labels
        elif kind == "learned":
            text = data["label"] + (f" (p≤{data['probability']:.3g})"
                                    if data["probability"] < 1 else "")
            if data["stay"]:  # a learned stay edge is hidden unless asked for
                assert not [e for e in top if e.ids == [source_state, target]
                            and e.text == text]
            else:
                assert text in labels
        elif kind == "return":
            returns = [e for e in top if e.text == condition]
            if not returns:  # drawn as a reference: listed in the legend, still dotted
                assert condition in labels
                returns = [e for e in top if e.attrs.get("style") == "dotted"]
            assert returns and all(e.attrs["style"] == "dotted" for e in returns)
    for edge in top:
        if edge.ids[0] == "#any":
            assert edge.attrs["style"] == "dashed"
    # any rules are drawn once, from the `any` node, not from every state
    any_count = len({k for _, _, k, d in graph.edges(keys=True, data=True) if d["kind"] == "any"})
    assert len([e for e in top if e.ids[0] == "#any"]) >= any_count


def test_expanded_ids_are_paths(library: m.Library) -> None:
    hfas = library.all_hfas()
    for name, hfa in hfas.items():
        drawn = nodes(hfa_dot(library, name, expand=True).source)  # asserts ids are unique
        for state in hfa.states.values():
            runs = next(iter(state.directs.values())) if state.directs else state.behavior
            if state.behavior_kind in ("hfa", "direct") and runs in hfas:
                child = hfas[runs]
                for inner in child.states.values():
                    path = f"{state.name}/{inner.name}"
                    cluster = path + "/#start"
                    assert path in drawn or cluster in drawn, (name, path)
                    shown = drawn.get(path)
                    if shown is not None:
                        assert shown.label.split("\n")[0] == inner.name


def test_expansion_depth_is_capped(embedded: m.Library, monkeypatch: pytest.MonkeyPatch) -> None:
    deep = nodes(hfa_dot(embedded, "Top", expand=True).source)
    assert "Run/Work/Search/Go" in deep  # Top -> ControlForage -> Forage -> Goto
    monkeypatch.setattr(render, "MAX_DEPTH", 1)
    shallow = nodes(hfa_dot(embedded, "Top", expand=True).source)
    assert "Run/Work" in shallow and "Run/Work/Search" not in shallow


def test_every_layout(library: m.Library) -> None:
    for name, layout in library.layouts.items():
        source = layout_dot(library, name).source
        assert "label=<" not in source
        drawn = nodes(source)
        counts = layout.units_per_level()
        for level in layout.levels:
            legend = drawn[f"#level{level.level}"].label.split("\n")
            assert legend[0] == f"Level {level.level}: {level.kind} ×{counts[level.level]}"
            assert legend[1] == f"runs {m.call_text(level.runs.split('.')[-1], level.arguments)}"
        tree = layout_tree(library, name)
        units = [s for i, s in drawn.items() if i.startswith("unit#")]
        assert units[0].label == f"{layout.levels[0].kind} #0"
        # compact: the first root's first child at each level, at most 5 children per unit
        assert len(units) <= len(layout.levels) * render.LAYOUT_WIDTH + 1
        more = [s.text for i, s in drawn.items() if i.startswith("more#")]
        if layout.roots > 1:
            assert any(t.startswith(f"… {layout.roots - 1} more {layout.levels[0].kind}")
                       for t in more)
        for level in layout.levels:
            if (level.group or 0) > render.LAYOUT_WIDTH:
                assert any(f"… {level.group - render.LAYOUT_WIDTH} more" in t for t in more)
        assert len(tree) == sum(counts.values())
        assert layout_dot(library, name).source == source


def test_uses_graph_diagram(library: m.Library) -> None:
    source = library_dot(library).source
    assert "label=<" not in source
    drawn = nodes(source)
    for qualified, hfa in library.all_hfas().items():
        assert drawn[qualified].label.split("\n")[1] == f"{len(hfa.states)} states"
    for behavior in library.behaviors:
        assert behavior in drawn
    for controller in library.controllers:
        assert f"cluster_controller_{controller}" in source
    assert library_dot(library).source == source


@needs_dot
def test_svg_of_every_hfa_and_layout(library: m.Library) -> None:
    for name, hfa in library.all_hfas().items():
        svg = hfa_svg(library, name)
        assert svg is not None
        texts = svg_texts(svg)
        for state in hfa.states:
            assert state in texts, (name, state)
        expanded = svg_texts(hfa_svg(library, name, expand=True) or "")
        for state in hfa.states:
            assert state in expanded, (name, state)
    for name in library.layouts:
        dot = layout_dot(library, name)
        texts = svg_texts(dot.pipe(format="svg", encoding="utf-8"))
        assert any(t.startswith("Level 0: ") for t in texts)
    svg = library_svg(library)
    assert svg is not None and library._repr_svg_() == svg
    texts = svg_texts(svg)
    for hfa in library.all_hfas().values():
        assert any(t.startswith(hfa.name) for t in texts)


def test_same_dot_text_in_two_processes(embedded_dir: Path) -> None:
    program = ("import sys; from hitab_dsl.model import load_library; "
               "from hitab_dsl.viz.render import hfa_dot, layout_dot, library_dot; "
               "lib = load_library(sys.argv[1]); "
               "print(hfa_dot(lib, 'Top', expand=True).source, layout_dot(lib, 'Colony').source, "
               "library_dot(lib).source)")
    outputs = [subprocess.run([sys.executable, "-c", program, str(embedded_dir)], check=True,
                              capture_output=True, text=True, encoding="utf-8",
                              env={**os.environ, "PYTHONHASHSEED": seed}).stdout
               for seed in ("1", "2")]
    assert outputs[0] == outputs[1] and "Run/Work/Search/Go" in outputs[0]


# ---- escaping -----------------------------------------------------------------------------


def test_labels_escape_quotes_backslashes_and_html(embedded: m.Library) -> None:
    goto = embedded.hfa("Goto")
    # Names like these cannot be written in .hfa text; the model can still hold them, and the
    # diagram must show them verbatim rather than break the DOT file or turn into HTML.
    html = '<b>"q"\\l</b>'
    quoted = 'say "hi" \\n'
    goto.rules["Go"] = [
        m.RuleDef(ast.FeatureTest(ast.Call(ast.Name(html))), "Turn"),
        m.RuleDef(ast.Comparison(ast.Call(ast.Name(quoted)), "<", ast.NumberValue("1", 1.0)),
                  "Arrived"),
    ]
    source = hfa_dot(embedded, "Goto").source
    assert "label=<" not in source
    assert 'label="<b>\\"q\\"\\\\l</b>"' in source
    assert 'label="say \\"hi\\" \\\\n < 1"' in source
    labels = [e.text for e in edges(source)]
    assert html in labels and f"{quoted} < 1" in labels and "dist < 1" in labels
    if HAVE_DOT:
        texts = svg_texts(hfa_svg(embedded, "Goto") or "")
        assert html in texts and f"{quoted} < 1" in texts and "dist < 1" in texts
        assert any("<=" in t for t in texts)  # the learned tree's tests


def test_long_conditions_wrap_at_connectives(embedded: m.Library) -> None:
    source = hfa_dot(embedded, "Goto").source
    # Go wins on both sides of the `dist` split, so that test drops out of its summary.
    assert "DirectionTo(X) <= 0.25" in [e.text for e in edges(source)]
    long = [e for e in edges(source) if e.text.startswith("DirectionTo(X) > 0.3 or")]
    assert long and "\n" in long[0].label
    for line in long[0].label.split("\n")[1:]:
        assert line.startswith(("or ", "and ")), line


# ---- output -------------------------------------------------------------------------------


@needs_dot
@pytest.mark.parametrize("suffix, magic", [(".svg", b"<?xml"), (".png", b"\x89PNG"),
                                           (".pdf", b"%PDF")])
def test_render_to_formats(embedded: m.Library, tmp_path: Path, suffix: str, magic: bytes) -> None:
    target = tmp_path / f"goto{suffix}"
    result = render_to(hfa_dot(embedded, "Goto"), target)
    assert result.path == target and not result.fallback and result.message == f"wrote {target}"
    assert target.read_bytes().startswith(magic)
    assert [p.name for p in tmp_path.iterdir()] == [target.name]  # no temporary file left


def test_render_to_dot_and_bad_suffix(embedded: m.Library, tmp_path: Path) -> None:
    dot = hfa_dot(embedded, "Goto")
    result = render_to(dot, tmp_path / "goto.dot")
    assert (tmp_path / "goto.dot").read_text(encoding="utf-8") == dot.source
    assert not result.fallback
    with pytest.raises(ValueError, match=r"\.svg, \.png, \.pdf, \.dot"):
        render_to(dot, tmp_path / "goto.jpg")


def test_without_dot_the_dot_text_is_written(embedded: m.Library, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda *args, **kwargs: None)
    dot = hfa_dot(embedded, "Forage", expand=True)
    result = render_to(dot, tmp_path / "forage.svg")
    assert result.fallback and result.path == tmp_path / "forage.dot"
    assert not (tmp_path / "forage.svg").exists()
    assert (tmp_path / "forage.dot").read_text(encoding="utf-8") == dot.source
    assert "apt-get install graphviz" in result.message
    assert "brew install graphviz" in result.message
    assert str(result) == result.message
    assert hfa_svg(embedded, "Goto") is None
    assert library_svg(embedded) is None
    assert embedded._repr_svg_() is None
    diagram = show(embedded, "Goto")
    assert diagram._repr_svg_() is None
    assert "apt-get install graphviz" in repr(diagram)


def test_notebook_diagram(embedded: m.Library) -> None:
    diagram = show(embedded, "Forage", expand=True)
    assert isinstance(diagram, HfaDiagram)
    assert diagram.source == hfa_dot(embedded, "Forage", expand=True).source
    assert HfaDiagram(embedded, "Forage").source == hfa_dot(embedded, "Forage").source
    if HAVE_DOT:
        svg = diagram._repr_svg_()
        assert svg is not None and "Search" in svg_texts(svg)
    with pytest.raises(KeyError, match="did you mean `Forage`"):
        show(embedded, "Forag")


def test_unknown_names_raise_with_hints(embedded: m.Library) -> None:
    with pytest.raises(KeyError, match="did you mean `Goto`"):
        hfa_dot(embedded, "Gotoo")
    with pytest.raises(KeyError, match="did you mean `Colony`"):
        layout_dot(embedded, "Colonny")


def test_qualified_and_plain_names(embedded: m.Library) -> None:
    assert hfa_dot(embedded, "ControlForage").source == hfa_dot(
        embedded, "ForageL1.ControlForage").source
    source = hfa_dot(embedded, "ForageL1.ControlForage").source
    assert "controller ForageL1 over Forager" in source
    assert nodes(source)["Gather"].label == "Gather\n⇒ Goto(Deposit)"


# ---- the CLI ------------------------------------------------------------------------------


@pytest.mark.parametrize("path", SOURCES, ids=["embedded", *(p.name for p in LIBRARIES)])
def test_cli_renders_every_library(path, embedded_dir: Path, tmp_path: Path) -> None:
    folder = embedded_dir if path == "embedded" else path
    lib = load_library(folder)
    out = tmp_path / "uses.dot"
    assert main(["render", str(folder), "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == library_dot(lib).source
    for name in lib.all_hfas():
        out = tmp_path / "hfa.dot"
        assert main(["render", str(folder), "--hfa", name, "--expand", "-o", str(out)]) == 0
        assert out.read_text(encoding="utf-8") == hfa_dot(lib, name, expand=True).source
    for name in lib.layouts:
        out = tmp_path / "layout.dot"
        assert main(["render", str(folder), "--layout", name, "-o", str(out)]) == 0
        assert out.read_text(encoding="utf-8") == layout_dot(lib, name).source


@needs_dot
def test_cli_formats(embedded_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cases = [([], "uses.svg", b"<?xml"), (["--hfa", "Goto"], "goto.png", b"\x89PNG"),
             (["--layout", "Colony"], "colony.pdf", b"%PDF")]
    for args, name, magic in cases:
        out = tmp_path / name
        assert main(["render", str(embedded_dir / "lib.hfa"), *args, "-o", str(out)]) == 0
        assert out.read_bytes().startswith(magic)
        assert f"wrote {out}" in capsys.readouterr().err


def test_cli_refuses_a_library_with_errors(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.hfa"
    bad.write_text(EMBEDDED.replace("start state Go: Forward;", "start state Go: Froward;"),
                   encoding="utf-8")
    out = tmp_path / "out.svg"
    assert main(["render", str(bad), "--hfa", "Goto", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "bad.hfa:17:" in err and "not rendered: 1 error(s)" in err
    assert not out.exists()


def test_cli_without_dot(embedded_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda *args, **kwargs: None)
    out = tmp_path / "goto.svg"
    assert main(["render", str(embedded_dir), "--hfa", "Goto", "-o", str(out)]) == 0
    assert not out.exists() and (tmp_path / "goto.dot").exists()
    err = capsys.readouterr().err
    assert "apt-get install graphviz" in err and "brew install graphviz" in err


@pytest.mark.parametrize("args, message", [
    (["--hfa", "Gotoo"], "no HFA `Gotoo` in the library; did you mean `Goto`?"),
    (["--layout", "Colonny"], "no layout `Colonny`; did you mean `Colony`?"),
    (["--hfa", "Goto", "--layout", "Colony"], "--hfa or --layout, not both"),
    (["--expand"], "--expand only applies with --hfa"),
    (["--layout", "Colony", "--expand"], "--expand only applies with --hfa"),
], ids=["unknown-hfa", "unknown-layout", "both", "expand-alone", "expand-layout"])
def test_cli_usage_errors(embedded_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                          args: list[str], message: str) -> None:
    out = tmp_path / "out.svg"
    assert main(["render", str(embedded_dir), *args, "-o", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_cli_bad_suffix(embedded_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for name in ["out.jpg", "out"]:
        assert main(["render", str(embedded_dir), "-o", str(tmp_path / name)]) == 2
        assert "must end in .svg, .png, .pdf, .dot" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_cli_several_libraries(embedded_dir: Path, tmp_path: Path,
                               capsys: pytest.CaptureFixture) -> None:
    for name in ["one", "two"]:
        (tmp_path / "libs" / name).mkdir(parents=True)
        (tmp_path / "libs" / name / "lib.hfa").write_text(EMBEDDED, encoding="utf-8")
    out = tmp_path / "out.svg"
    assert main(["render", str(tmp_path / "libs"), "-o", str(out)]) == 2
    assert "holds 2 libraries" in capsys.readouterr().err
    assert not out.exists()


def test_cli_missing_output_option(embedded_dir: Path) -> None:
    assert main(["render", str(embedded_dir)]) == 2


# ---- trained HFAs read as the paper's figures ------------------------------------------------

READABLE = """\
behavior Go;
behavior Stop;
behavior Done raises done;
feature Finished: boolean;
feature Color: categorical {red, green, blue};
feature Dist: continuous;
hfa H {
    features Finished, Color, Dist;
    start state A: Go;
    state B: Stop;
    state C: Go;
    from A learned {
        provenance { examples 9; }
        if Finished <= 0.5 {
            if Color <= 0.5 {
                -> B samples 2;
            } else {
                if Dist <= 0.9500000000000001 {
                    -> {C: 0.75, A: 0.25} samples 4;
                } else {
                    -> A samples 2;
                }
            }
        } else {
            -> {C: 0.6, B: 0.4} samples 5;
        }
    }
}
"""


def test_learned_edges_read_as_the_paper_draws_them(tmp_path: Path) -> None:
    """Thresholds rounded (the file keeps them whole), booleans as `Done`/`not Done`,
    categories by name; `(p≤x)` only where the choice is uncertain; stays hidden."""
    path = tmp_path / "h.hfa"
    path.write_text(READABLE, encoding="utf-8")
    library = load_library(path)
    assert library.ok, library.errors
    source = hfa_dot(library, "H").source
    shown = {(e.ids[0], e.ids[1]): e.text for e in edges(source) if len(e.ids) == 2}
    assert shown[("A", "B")] == "not Finished and Color = red"
    assert shown[("A", "C")] == ("(not Finished and Color in {green, blue} and Dist <= 0.95) "
                                 "or Finished (p≤0.75)")
    assert ("A", "A") not in shown, "the learned stay edge is drawn"
    assert "0.9500000000000001" not in source and "<= 0.5" not in source
    legend = [s for s in statements(source) if s.ids == ["#legend"]][0]
    assert "1 learned stay-in-state edge" in legend.label and "(p≤x)" in legend.label
    with_stay = {(e.ids[0], e.ids[1]) for e in edges(hfa_dot(library, "H", stay=True).source)
                 if len(e.ids) == 2}
    assert ("A", "A") in with_stay
    # The graph keeps the exact text for tools; the label is for people.
    graph = hfa_graph(library, "H")
    exact = {(u, v): d["condition"] for u, v, d in graph.edges(data=True)}
    assert "0.9500000000000001" in exact[("A", "A")]


def test_cli_stay_option(tmp_path: Path) -> None:
    path = tmp_path / "h.hfa"
    path.write_text(READABLE, encoding="utf-8")
    out = tmp_path / "h.dot"
    assert main(["render", str(path), "--hfa", "H", "--stay", "-o", str(out)]) == 0
    assert '"A" -> "A"' in out.read_text() or "A -> A" in out.read_text()
    assert main(["render", str(path), "--stay", "-o", str(out)]) == 2  # --hfa needed


def _label_boxes(svg: str, by: str = "kind") -> list[tuple[str, str, float, float, float,
                                                              float]]:
    """(group kind, or with ``by="id"`` the group's id; text, x0, y0, x1, y1) of every text of
    the SVG, boxes estimated from the font size (0.6 of it per character: generous, so that
    touching labels count too)."""
    import html

    out = []
    for match in re.finditer(r'<g id="([^"]*)" class="(node|edge|cluster)">(.*?)</g>', svg,
                             re.S):
        group = _Group(match.group(1) if by == "id" else match.group(2), match.group(3))
        for t in re.finditer(r'<text text-anchor="(\w+)" x="([-\d.]+)" y="([-\d.]+)"[^>]*'
                             r'font-size="([\d.]+)"[^>]*>(.*?)</text>', group.body):
            anchor, x, y, size = t.group(1), float(t.group(2)), float(t.group(3)), \
                float(t.group(4))
            text = html.unescape(t.group(5))
            width = 0.6 * size * len(text)
            x0 = x - width / 2 if anchor == "middle" else x - width if anchor == "end" else x
            out.append((group.name, text, x0, y - 0.8 * size, x0 + width, y + 0.2 * size))
    return out


class _Group(NamedTuple):
    name: str
    body: str


@needs_dot
@pytest.mark.parametrize("path, name", [(ROOT / "library" / "forage", "ForageTrained"),
                                        (ROOT / "library" / "patrol", "PatrolTrained")])
def test_expanded_labels_do_not_overlap(path: Path, name: str) -> None:
    svg = hfa_svg(load_library(path), name, expand=True)
    assert svg is not None
    boxes = _label_boxes(svg)
    assert sum(b[0] == "edge" for b in boxes) > 5
    clashes = [(p[1], q[1]) for i, p in enumerate(boxes) for q in boxes[i + 1:]
               if "edge" in (p[0], q[0]) and p[2] < q[4] and q[2] < p[4] and p[3] < q[5]
               and q[3] < p[5]]
    assert not clashes, clashes


def _edge_lines(svg: str) -> dict[str, list[tuple[float, float]]]:
    """Points along each edge's drawn line and arrowhead, sampled here (not by the renderer's
    own check): {edge group id: points}."""
    out: dict[str, list[tuple[float, float]]] = {}
    for group in re.finditer(r'<g id="(edge\d+)" class="edge">(.*?)</g>', svg, re.S):
        points = []
        for path in re.finditer(r' d="([^"]*)"', group.group(2)):
            values = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", path.group(1))]
            xy = list(zip(values[0::2], values[1::2]))
            for i in range(0, len(xy) - 3, 3):
                p0, p1, p2, p3 = xy[i:i + 4]
                for k in range(21):
                    t = k / 20
                    w = ((1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t * t * (1 - t), t ** 3)
                    points.append((sum(c * p[0] for c, p in zip(w, (p0, p1, p2, p3))),
                                   sum(c * p[1] for c, p in zip(w, (p0, p1, p2, p3)))))
        for polygon in re.finditer(r'<polygon[^>]* points="([^"]*)"', group.group(2)):
            points += [tuple(float(v) for v in pair.split(","))
                       for pair in polygon.group(1).split()]
        out[group.group(1)] = points
    return out


@needs_dot
@pytest.mark.parametrize("expand", [False, True], ids=["flat", "expanded"])
def test_no_edge_is_drawn_across_a_label(expand: bool) -> None:
    """The README's promise, for edges too: no line or arrowhead crosses an edge's label (once
    drawn through IAmAttachedToABox's label in ReturnWithBox --expand)."""
    library = load_library(ROOT / "library" / "forage")
    crossed = []
    for name in sorted(library.hfas):
        svg = hfa_svg(library, name, expand=expand)
        assert svg is not None
        ids = re.findall(r'<g id="(edge\d+)" class="edge">', svg)
        boxes = [b for b in _label_boxes(svg, by="id") if b[0].startswith("edge")]
        lines = _edge_lines(svg)
        for group, text, x0, y0, x1, y1 in boxes:
            if any(x0 < x < x1 and y0 < y < y1 for other in ids if other != group
                   for x, y in lines.get(other, [])):
                crossed.append((name, text))
    assert not crossed, crossed
