"""The shipped libraries as networkx graphs and as compiled bundles."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import networkx as nx
import pytest

from hitab_dsl.bundle.compile import bundle, bundle_json, schema
from hitab_dsl.graphs.build import hfa_graph, layout_tree, uses_graph
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = sorted({p.parent for p in (ROOT / "library").rglob("*.hfa")})


@pytest.fixture(scope="module", params=LIBRARIES, ids=[p.name for p in LIBRARIES])
def library(request):
    lib = load_library(request.param)
    assert lib.ok, [f"{d.location()} {d.code} {d.message}" for d in lib.errors]
    return lib


def test_libraries_found() -> None:
    assert {p.name for p in LIBRARIES} >= {"patrol", "forage"}


def test_hfa_graph_matches_model(library) -> None:
    for name, hfa in library.all_hfas().items():
        graph = hfa_graph(library, name)
        assert isinstance(graph, nx.MultiDiGraph)
        assert list(graph.nodes) == list(hfa.states)
        assert [n for n, d in graph.nodes(data=True) if d["start"]] == [hfa.start]
        assert graph.graph["columns"] == [c.key for c in hfa.columns]
        rule_edges = [e for e in graph.edges(keys=True, data=True) if e[3]["kind"] == "rule"]
        expected = sum(1 for state, rules in hfa.rules.items() for r in rules)
        assert len(rule_edges) == expected
        for state in hfa.states.values():
            node = graph.nodes[state.name]
            assert node["behavior"] == state.behavior
            assert node["flags"] == state.raises
            if state.raises:
                assert graph.has_edge(state.name, hfa.start, key="return")


def test_uses_graph_is_acyclic_over_runs(library) -> None:
    graph = uses_graph(library)
    runs = nx.DiGraph([(u, v) for u, v, d in graph.edges(data=True) if d["kind"] == "runs"])
    assert nx.is_directed_acyclic_graph(runs)
    for hfa in library.all_hfas().values():
        for state in hfa.states.values():
            used = list(state.directs.values()) if state.directs else [state.behavior]
            for behavior in used:
                assert graph.has_edge(hfa.qualified, behavior)
                kind = graph.edges[hfa.qualified, behavior]["kind"]
                assert kind == ("directs" if state.behavior_kind == "direct" else "runs")


def test_direct_over_two_kinds_reaches_both() -> None:
    forage = load_library(ROOT / "library" / "forage")
    graph = uses_graph(forage)
    assert graph.has_edge("ForageLN.ControlForage", "ForageL1.ControlForage")
    assert graph.has_edge("ForageLN.ControlForage", "ForageLN.ControlForage")
    state = forage.hfa("ForageLN.ControlForage").states[forage.hfa("ForageLN.ControlForage").start]
    assert state.directs == {"ForageL1": "ForageL1.ControlForage",
                             "ForageLN": "ForageLN.ControlForage"}


def test_layout_trees_have_the_declared_sizes(library) -> None:
    for name, layout in library.layouts.items():
        tree = layout_tree(library, name)
        levels = layout.units_per_level()
        for level, count in levels.items():
            assert sum(1 for _, d in tree.nodes(data=True) if d["level"] == level) == count
        assert nx.is_forest(tree)
        assert all(d <= 1 for _, d in tree.in_degree())
        roots = [n for n, d in tree.in_degree() if d == 0]
        assert len(roots) == layout.roots
        for node, data in tree.nodes(data=True):
            level = next(lv for lv in layout.levels if lv.level == data["level"])
            assert tree.out_degree(node) == (level.group or 0)


def test_paper_structures() -> None:
    forage = load_library(ROOT / "library" / "forage")
    sizes = {n: (lay.agents, lay.controllers) for n, lay in forage.layouts.items()}
    assert (50, 0) in sizes.values()
    assert (50, 10) in sizes.values()
    assert (50, 12) in sizes.values()        # two Level-2 over five Level-1 over five agents
    assert (625, 156) in sizes.values()
    tree = layout_tree(forage, next(n for n, s in sizes.items() if s == (625, 156)))
    assert tree.number_of_nodes() == 781


def test_bundle_validates_against_schema(library) -> None:
    document = bundle(library)
    jsonschema.Draft202012Validator.check_schema(schema())
    jsonschema.validate(document, schema(), cls=jsonschema.Draft202012Validator)
    assert set(document["hfas"]) == set(library.all_hfas())


def test_schema_rejects_a_broken_bundle(library) -> None:
    document = bundle(library)
    name = next(iter(document["hfas"]))
    document["hfas"][name]["states"]["X"] = {"behavior": 3}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, schema(), cls=jsonschema.Draft202012Validator)


def test_bundle_is_byte_identical_across_processes(tmp_path: Path) -> None:
    outputs = []
    for run in range(2):
        out = tmp_path / f"bundle{run}.json"
        subprocess.run([sys.executable, "-m", "hitab_dsl.cli.main", "compile",
                        str(ROOT / "library" / "forage"), "-o", str(out)],
                       check=True, capture_output=True, env={"PYTHONHASHSEED": str(run),
                                                              "PATH": "/usr/bin:/bin"},
                       cwd=tmp_path if run else ROOT)
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1]
    assert json.loads(outputs[0])["format"] == "hitab-bundle"


def test_bundle_text_is_sorted_json(library) -> None:
    text = bundle_json(library)
    assert text == json.dumps(json.loads(text), indent=2, sort_keys=True) + "\n"


def test_compile_refuses_a_broken_library(tmp_path: Path) -> None:
    from hitab_dsl.cli.main import main

    bad = tmp_path / "bad.hfa"
    bad.write_text("hfa A { start state S: Missing; }\n")
    out = tmp_path / "out.json"
    out.write_text("keep me")
    assert main(["compile", str(bad), "-o", str(out)]) == 1
    assert out.read_text() == "keep me"  # nothing saved is lost


def test_tree_summary_merges_paths_and_says_always() -> None:
    from hitab_dsl.graphs.text import tree_summary
    from hitab_dsl.language import ast as hast
    from hitab_dsl.language.parser import parse_text

    source = """behavior F; behavior G; feature D: continuous; feature E: continuous;
    hfa H { features D, E; start state A: F; state B: G;
      from A learned { provenance { examples 3; }
        if D <= 0.25 { if E <= 0.5 { -> A; } else { -> A; } }
        else { if E <= 2 { -> {A: 0.5, B: 0.5}; } else { -> {B: 0.75, A: 0.25}; } } } }"""
    hfa = parse_text(source).ast.items[-1]
    block = next(i for i in hfa.items if isinstance(i, hast.LearnedBlock))
    summary = tree_summary(block.tree)
    assert summary["A"] == ("D <= 0.25 or (D > 0.25 and E <= 2)", 1.0)
    assert summary["B"] == ("D > 0.25", 0.75)
    single = parse_text("behavior F; hfa H { start state A: F; from A learned "
                        "{ provenance { } -> A; } }").ast.items[-1]
    leaf_block = next(i for i in single.items if isinstance(i, hast.LearnedBlock))
    assert tree_summary(leaf_block.tree) == {"A": ("always", 1.0)}


def test_jupyter_shows_libraries_and_hfas_as_svg(library) -> None:
    svg = library._repr_svg_()
    assert svg is not None and "<svg" in svg
    for name, hfa in library.all_hfas().items():
        drawn = hfa._repr_svg_()
        assert drawn is not None and "<svg" in drawn
        for state in hfa.states:
            assert state in drawn
