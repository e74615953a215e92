"""Watching runs in the browser with meshcat: replays, HTML files, live views, screenshots.

:mod:`~usm_dyn.viewer.scene` says where everything is drawn (free of any
viewer), :mod:`~usm_dyn.viewer.meshcat_viewer` draws it with meshcat, and
:mod:`~usm_dyn.viewer.screenshot` takes pictures of a replay in headless
Chromium. meshcat is imported on first use: ``replay``, ``replay_html``,
``export_html`` and ``LiveView`` are attributes of this package.

Layer: the viewer may import the core, the plant, simulation and the API (``usm_dyn.load``).
"""

from __future__ import annotations

_EXPORTS = {
    "replay": "meshcat_viewer",
    "replay_html": "meshcat_viewer",
    "export_html": "meshcat_viewer",
    "LiveView": "meshcat_viewer",
    "SceneStyle": "scene",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f"usm_dyn.viewer.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'usm_dyn.viewer' has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
