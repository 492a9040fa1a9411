"""The modules a feature needs beyond stock Blender's Python, checked before its work starts.

Stock Blender has bpy, numpy, requests and zstandard; everything else the add-on imports
ships inside its zip as wheels (see tools/package.py) and is imported lazily, so a missing
or broken wheel disables only the feature that needs it. No bpy here.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import List, Sequence


@dataclass(frozen=True)
class Dependency:
    module: str          # what is imported (a submodule where that is what the code uses)
    purpose: str         # for the user: what it is needed for


#: The comparison's needs besides Mitsuba itself (groundtruth/reference.py checks that one,
#: with its variant).
COMPARE = (
    Dependency("flip_evaluator", "the FLIP error metric"),
    Dependency("matplotlib.backends.backend_agg", "the error-against-time plot"),
    Dependency("PIL.Image", "the report's images"),
)


def problems(deps: Sequence[Dependency]) -> List[str]:
    """One line per dependency that does not import here, naming it and what it is for."""
    out = []
    for dep in deps:
        try:
            importlib.import_module(dep.module)
        except Exception as exc:  # noqa: BLE001 - missing and broken wheels alike
            out.append(f"{dep.module.split('.')[0]} for {dep.purpose} ({type(exc).__name__}: {exc})")
    return out
