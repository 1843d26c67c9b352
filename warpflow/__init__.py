"""warpflow: debris flows with pore pressure and intergranular friction on real terrain.

Importing this package is cheap: it loads neither Warp, rasterio, h5py nor pyvista.
Those are imported where they are used.
"""

from __future__ import annotations

import os as _os

__version__ = "0.1.0"

# Running from a source tree without installation (e.g. PYTHONPATH=$PWD on the GPU machine):
# make the top-level `kernels/` and `dem/` folders importable as `warpflow.kernels` and
# `warpflow.dem`, exactly as the setuptools package-dir mapping does for an install.
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if _os.path.isfile(_os.path.join(_root, "kernels", "__init__.py")) and _root not in __path__:
    __path__.append(_root)


def __getattr__(name):  # lazy public API
    if name in ("Simulation",):
        from .simulation import Simulation

        return Simulation
    if name in ("load_scene", "parse_scene", "Scene", "SceneError", "default_scene"):
        from . import scene

        return getattr(scene, name)
    raise AttributeError(f"module 'warpflow' has no attribute {name!r}")
