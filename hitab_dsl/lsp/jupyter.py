"""The language server's spec for jupyter-lsp (JupyterLab's jupyterlab-lsp): how to start
`hitab lsp` and which documents it serves, found through the ``jupyter_lsp_spec_v1`` entry
point. The documents are those JupyterLab gives the type ``text/x-hfa``: .hfa files, which the
package's JupyterLab extension (editors/jupyterlab/hitab-hfa) registers. Imports nothing but
the standard library: jupyter-lsp calls it inside the Jupyter server."""

from __future__ import annotations

import sys
from typing import Any

MIME_TYPE = "text/x-hfa"


def spec(manager: Any = None) -> dict[str, dict[str, Any]]:
    """jupyter-lsp's spec of the server (version 2 of its schema): the same interpreter as the
    Jupyter server's, so the hitab_dsl it has installed."""
    return {"hitab": {
        "version": 2,
        "argv": [sys.executable, "-m", "hitab_dsl.cli.entry", "lsp"],
        "languages": ["hfa"],
        "mime_types": [MIME_TYPE],
        "display_name": "hitab lsp",
        "install": {"pip": "pip install 'hitab_dsl[lsp]'"},
        "urls": {"docs": "docs/editors.md"},
    }}
