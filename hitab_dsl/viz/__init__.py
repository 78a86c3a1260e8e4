"""Diagrams of behavior libraries (Graphviz); a leaf of the package that nothing else imports.

See :mod:`hitab_dsl.viz.render`: ``hfa_dot``, ``layout_dot``, ``library_dot`` build
``graphviz.Digraph`` objects; ``render_to`` writes SVG/PNG/PDF/DOT; ``show`` gives a notebook
diagram.
"""

from hitab_dsl.viz.render import (
    FORMATS,
    INSTALL_HINT,
    HfaDiagram,
    Rendered,
    hfa_dot,
    hfa_svg,
    layout_dot,
    library_dot,
    library_svg,
    render_to,
    show,
)

__all__ = [
    "FORMATS", "INSTALL_HINT", "HfaDiagram", "Rendered", "hfa_dot", "hfa_svg", "layout_dot",
    "library_dot", "library_svg", "render_to", "show",
]
