"""Off-screen 3-D pictures of a deposit on its terrain (pyvista / VTK).

No display is needed: VTK >= 9.4 wheels fall back from X to EGL (and then OSMesa) when there
is no X server. Without ``DISPLAY`` we ask for EGL directly (``VTK_DEFAULT_OPENGL_WINDOW``),
which avoids VTK's "bad X server connection" warning; with Mesa this renders on the CPU
(llvmpipe). docs/RENDERING.md lists the system packages this needs.
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

DEFAULT_DEPTH_THRESHOLD = 0.01  # m; thinner deposit is drawn in the terrain colour
TERRAIN_COLOUR = "#c8c4bc"

_PROBE = """
import numpy as np, pyvista as pv
p = pv.Plotter(off_screen=True, window_size=(64, 48))
p.add_mesh(pv.Sphere(), color="red")
image = p.screenshot(return_img=True)
window = type(p.ren_win).__name__
p.close()
print(window, float(np.asarray(image, dtype=float).std()))
"""


def _prefer_egl_without_display() -> None:
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


@functools.lru_cache(maxsize=1)
def rendering_available() -> tuple[bool, str]:
    """(True, render window) if pyvista can render off-screen here, else (False, why).

    The probe renders a sphere in a child process, so a crashing OpenGL driver cannot take
    the caller down; the answer is cached.
    """
    try:
        import pyvista  # noqa: F401
    except ImportError as exc:
        return False, f"pyvista is not installed ({exc})"
    _prefer_egl_without_display()
    try:
        run = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120, env=os.environ.copy())
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"off-screen render probe failed to run ({exc})"
    if run.returncode != 0:
        tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
        return False, f"off-screen render probe exited with {run.returncode}: {' | '.join(tail)} (see docs/RENDERING.md)"
    try:
        window, spread = run.stdout.split()[-2], float(run.stdout.split()[-1])
    except (IndexError, ValueError):
        return False, f"off-screen render probe printed {run.stdout!r}"
    if spread <= 0.0:
        return False, f"off-screen render probe ({window}) produced a blank image"
    return True, f"off-screen rendering with {window}"


def _nice_length(length: float) -> float:
    """Largest 1, 2 or 5 x 10^k not above ``length``."""
    if length <= 0:
        return 0.0
    power = 10.0 ** math.floor(math.log10(length))
    return max(m * power for m in (1.0, 2.0, 5.0) if m * power <= length)


def render_deposit(
    path_png,
    terrain,
    depth,
    *,
    title: str = "",
    units: str = "m",
    vertical_exaggeration: float = 1.0,
    window_size=(1600, 1000),
    threshold: float = DEFAULT_DEPTH_THRESHOLD,
    cmap: str = "plasma",
    clim=None,
) -> Path:
    """Render the terrain as a lit 3-D surface with ``depth`` draped on it, to a PNG.

    Cells with depth <= ``threshold`` (or NaN) are drawn in a plain terrain grey. A colour bar
    gives the depth in ``units``; a scale bar along the southern edge and the axes give
    metres (z is drawn ``vertical_exaggeration`` times; the z axis is labelled in true metres).
    Returns the path written.
    """
    _prefer_egl_without_display()
    import pyvista as pv

    grid = terrain.grid
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != grid.shape:
        raise ValueError(f"render_deposit depth has shape {depth.shape}: must be the terrain grid shape {grid.shape}")
    if not (math.isfinite(vertical_exaggeration) and vertical_exaggeration > 0):
        raise ValueError(f"render_deposit vertical_exaggeration = {vertical_exaggeration!r}: must be > 0")
    z = np.asarray(terrain.z, dtype=np.float64)
    if not np.all(np.isfinite(z)):
        raise ValueError("render_deposit terrain.z has NaN: fill the DEM's nodata first")

    # Local coordinates keep float32 rendering precise for UTM-sized offsets.
    X, Y = grid.meshgrid()
    x_origin, y_origin = grid.x0, grid.y0
    surface = pv.StructuredGrid(X - x_origin, Y - y_origin, z * vertical_exaggeration)
    shown = np.where(np.isfinite(depth) & (depth > threshold), depth, np.nan)
    # pv.StructuredGrid orders the points of (ny, nx) meshgrid arrays in Fortran order.
    surface.point_data["depth"] = shown.ravel(order="F")
    nodata_mask = terrain.metadata.get("nodata_mask") if hasattr(terrain, "metadata") else None
    if nodata_mask is not None and np.any(nodata_mask) and not np.all(nodata_mask):
        surface.hide_points(np.asarray(nodata_mask, dtype=bool).ravel(order="F"))  # filled DEM holes

    plotter = pv.Plotter(off_screen=True, window_size=tuple(int(v) for v in window_size))
    plotter.set_background("white")
    limits = clim
    if limits is None:
        finite = shown[np.isfinite(shown)]
        limits = (0.0, float(finite.max())) if finite.size else (0.0, 1.0)
        if limits[1] <= limits[0]:
            limits = (limits[0], limits[0] + 1.0)
    plotter.add_mesh(
        surface,
        scalars="depth",
        cmap=cmap,
        clim=limits,
        nan_color=TERRAIN_COLOUR,
        smooth_shading=True,
        specular=0.1,
        scalar_bar_args={
            "title": f"deposit depth [{units}]",
            "color": "black",
            "vertical": True,
            "position_x": 0.86,
            "position_y": 0.2,
            "height": 0.6,
            "width": 0.06,
            "fmt": "%.3g",
            "title_font_size": max(10, int(window_size[1]) // 45),
            "label_font_size": max(9, int(window_size[1]) // 55),
        },
    )
    width_x = (grid.nx - 1) * grid.dx
    width_y = (grid.ny - 1) * grid.dy
    z_low = float(z.min()) * vertical_exaggeration
    bar = _nice_length(0.4 * width_x)
    if bar > 0:
        y_bar = -0.08 * width_y
        plotter.add_ruler(
            (0.05 * width_x, y_bar, z_low), (0.05 * width_x + bar, y_bar, z_low),
            title=f"{bar:g} m", number_labels=2, show_labels=False, font_size_factor=0.6, tick_length=5,
        )
    plotter.show_bounds(
        xtitle="X [m]" if x_origin == 0 else f"X - {x_origin:.0f} [m]",
        ytitle="Y [m]" if y_origin == 0 else f"Y - {y_origin:.0f} [m]",
        ztitle="Z [m]" if vertical_exaggeration == 1.0 else f"Z [m] (drawn x{vertical_exaggeration:g})",
        axes_ranges=[0.0, width_x, 0.0, width_y, float(z.min()), float(z.max())],  # true elevations
        color="black", font_size=10, location="outer", fmt="%.0f",
    )
    if title:
        plotter.add_text(title, position="upper_left", font_size=12, color="black")
    centre = (0.5 * width_x, 0.5 * width_y, float(np.mean(z)) * vertical_exaggeration)
    distance = 1.6 * max(width_x, width_y)
    plotter.camera.focal_point = centre
    plotter.camera.position = (centre[0] + 0.35 * distance, centre[1] - 0.8 * distance, centre[2] + 0.9 * distance)
    plotter.camera.up = (0.0, 0.0, 1.0)
    plotter.reset_camera()  # keeps the view direction, fits everything in the window
    plotter.camera.zoom(0.95)
    path_png = Path(path_png)
    path_png.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(path_png))
    plotter.close()
    return path_png
