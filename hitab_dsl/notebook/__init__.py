"""The notebooks' side of hitab_dsl: the live demonstrator panel and what the research
notebooks compute. A leaf of the package: nothing else imports it.

- :class:`~hitab_dsl.notebook.panel.Demonstrator`: the live panel (needs the notebook extra:
  ipywidgets, ipycanvas, ipyevents; imported when first used, so ``import hitab_dsl.notebook``
  works without them).
- :mod:`~hitab_dsl.notebook.live`: the panel's logic without widgets; :mod:`.scene` what it
  draws; :mod:`.diagram` the live diagram; :mod:`.saving` saving into a folder;
  :mod:`.scripted` a scripted demonstrator that works the panel's controls.
- :mod:`~hitab_dsl.notebook.studies`: the small runs, figures and tables of notebooks 03-05.
- :mod:`~hitab_dsl.notebook.magic`: the ``%%hfa`` cell magic (``%load_ext hitab_dsl``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Demonstrator", "PanelTeacher", "goto_lesson", "save_training"]


def __getattr__(name: str) -> Any:
    # Lazy, so that the widget libraries load only when the panel is used.
    if name == "Demonstrator":
        from hitab_dsl.notebook.panel import Demonstrator
        return Demonstrator
    if name in ("PanelTeacher", "goto_lesson"):
        from hitab_dsl.notebook import scripted
        return getattr(scripted, name)
    if name == "save_training":
        from hitab_dsl.notebook.saving import save_training
        return save_training
    raise AttributeError(f"module 'hitab_dsl.notebook' has no attribute {name!r}")
