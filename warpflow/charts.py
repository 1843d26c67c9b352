"""Plain off-screen pictures of ensemble results (PyVista / VTK, set up as in `warpflow.render`):
a map of one value per cell seen from above, and a scatter of an outcome against a parameter.

Matplotlib is not a dependency: maps are a flat `pyvista.ImageData` with cell scalars, charts a
`pyvista.Chart2D`. Callers check `charts_available` first and skip the pictures, with its
reason, where off-screen rendering is impossible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MAP_WINDOW = (1000, 800)
CHART_WINDOW = (800, 600)
NAN_COLOUR = "#e6e6e6"


def charts_available() -> tuple[bool, str]:
    """(True, how) if pictures can be rendered off-screen here, else (False, why)."""
    from .render import rendering_available

    return rendering_available()


def map_png(path, values, grid, *, title: str, bar_title: str, clim=None, cmap: str = "viridis",
            window_size=MAP_WINDOW) -> Path:
    """``values`` (canonical (ny, nx), NaN drawn light grey) on ``grid`` seen from above, with a
    colour bar; coordinates relative to the lower-left corner of the grid."""
    from .render import _prefer_egl_without_display

    _prefer_egl_without_display()
    import pyvista as pv

    values = np.asarray(values, dtype=np.float64)
    left, bottom = grid.x0 - 0.5 * grid.dx, grid.y0 - 0.5 * grid.dy
    # Large (UTM) coordinates are drawn relative to a round offset: float32 rendering stays precise.
    x_offset = 0.0 if abs(left) < 1e4 else float(np.floor(left / 1000.0) * 1000.0)
    y_offset = 0.0 if abs(bottom) < 1e4 else float(np.floor(bottom / 1000.0) * 1000.0)
    image = pv.ImageData(dimensions=(grid.nx + 1, grid.ny + 1, 1), spacing=(grid.dx, grid.dy, 1.0),
                         origin=(left - x_offset, bottom - y_offset, 0.0))
    image.cell_data["value"] = values.ravel()  # VTK cells run x fastest, as a C-order (ny, nx) array
    finite = values[np.isfinite(values)]
    if clim is None:
        clim = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if clim[1] <= clim[0]:
            clim = (clim[0], clim[0] + 1.0)
    plotter = pv.Plotter(off_screen=True, window_size=tuple(window_size))
    plotter.set_background("white")
    plotter.add_mesh(image, scalars="value", cmap=cmap, clim=clim, nan_color=NAN_COLOUR, lighting=False,
                     scalar_bar_args={"title": bar_title, "color": "black", "fmt": "%.3g", "vertical": True,
                                      "position_x": 0.88, "position_y": 0.2, "height": 0.6, "width": 0.05})
    plotter.show_bounds(xtitle=f"X - {x_offset:.0f} [m]" if x_offset else "X [m]",
                        ytitle=f"Y - {y_offset:.0f} [m]" if y_offset else "Y [m]", color="black",
                        font_size=14, location="outer", fmt="%.4g", show_zaxis=False, show_zlabels=False)
    plotter.add_text(title, position="upper_edge", font_size=11, color="black")
    plotter.view_xy()
    plotter.camera.zoom(0.95)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(path))
    plotter.close()
    return path


def scatter_png(path, x, y, *, x_label: str, y_label: str, title: str, categories=None,
                window_size=CHART_WINDOW) -> Path:
    """A scatter chart of ``y`` against ``x``. With ``categories`` (the names of a non-numeric
    parameter) ``x`` holds their indices and the names are listed in the x label."""
    from .render import _prefer_egl_without_display

    _prefer_egl_without_display()
    import pyvista as pv

    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    keep = np.isfinite(x) & np.isfinite(y)
    if categories:
        x_label = f"{x_label}: " + ", ".join(f"{k} = {name}" for k, name in enumerate(categories))
    chart = pv.Chart2D(x_label=x_label, y_label=y_label)
    chart.title = title
    if keep.any():
        chart.scatter(x[keep], y[keep], color="tab:blue", size=10, style="o")
        for axis, data in ((chart.x_axis, x[keep]), (chart.y_axis, y[keep])):
            low, high = float(data.min()), float(data.max())
            pad = 0.05 * (high - low) if high > low else max(abs(low) * 0.05, 1.0)
            axis.range = [low - pad, high + pad]
    plotter = pv.Plotter(off_screen=True, window_size=tuple(window_size))
    plotter.set_background("white")
    plotter.add_chart(chart)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(path))
    plotter.close()
    return path
