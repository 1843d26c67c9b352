"""Host side of the single-phase solver: terrain arrays on the device, state buffers, RK steps.

The solver owns Warp arrays only; it knows nothing about scenes, files or schedules (that is
`warpflow.simulation`). Time and the step size live in one-element device arrays, so a step
needs no host round trip and can be captured in a CUDA graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dem.metrics import pad_bed, terrain_metrics

GHOST = 2  # must equal kernels.single_phase.GHOST (checked at construction)

# SSP Runge-Kutta stages as (base_weight, stage_weight): U_out = a U^n + b (U_in + dt L(U_in))
RK_STAGES = {
    "rk2": ((0.0, 1.0), (0.5, 0.5)),
    "rk3": ((0.0, 1.0), (0.75, 0.25), (1.0 / 3.0, 2.0 / 3.0)),
}


@dataclass(frozen=True)
class Boundaries:
    """True where a side is a reflective wall, False where it is open (zero-gradient)."""

    west: bool = False
    east: bool = False
    south: bool = False
    north: bool = False


@dataclass(frozen=True)
class SinglePhaseParameters:
    gravity: float = 9.81
    basal_friction_deg: float = 30.0
    internal_friction_deg: float = 35.0
    earth_pressure: float = 1.0  # hydrostatic K (fluid: 1)
    dry_depth: float = 1e-4
    desingularisation_depth: float = 1e-3
    manning_n: float = 0.0
    navier_k: float = 0.0
    cfl: float = 0.1
    max_dt: float = 0.0


def bed_geometry(z: np.ndarray, dx: float, dy: float) -> dict[str, np.ndarray]:
    """Padded terrain arrays the kernels read (float64, shape (ny + 4, nx + 4)).

    ``zx, zy, zxx, zxy, zyy`` are the metrics of MODEL §3.4 on the linearly extrapolated bed;
    ``d_west ... d_north`` are the face beds (mean of the two adjacent nodes: the continuous
    piecewise-linear interpolant of the DEM) minus the cell bed ``zc``, the mean of the cell's
    four face beds. Offsets rather than elevations keep float32 exact for thin layers on
    kilometre-high terrain. ``zc`` itself is returned for building lakes at rest.
    """
    zp = pad_bed(np.asarray(z, dtype=np.float64), GHOST + 1)
    core = zp[1:-1, 1:-1]
    east = 0.5 * (core + zp[1:-1, 2:])
    west = 0.5 * (core + zp[1:-1, :-2])
    north = 0.5 * (core + zp[2:, 1:-1])
    south = 0.5 * (core + zp[:-2, 1:-1])
    zc = 0.25 * (east + west + north + south)
    m = terrain_metrics(core, dx, dy)
    return {
        "zx": m.zx, "zy": m.zy, "zxx": m.zxx, "zxy": m.zxy, "zyy": m.zyy,
        "d_west": west - zc, "d_east": east - zc, "d_south": south - zc, "d_north": north - zc,
        "zc": zc, "c": m.c, "jacobian": m.jacobian,
    }


class SinglePhaseSolver:
    """Dry granular or fluid model on one grid; see kernels/single_phase.py for the scheme."""

    FIELDS = ("q", "mx", "my")

    def __init__(self, z, dx, dy, options, parameters: SinglePhaseParameters,
                 boundaries: Boundaries = Boundaries(), integrator: str = "rk2", device: str = "cpu"):
        from ._warp import init_warp
        from .kernels.single_phase import FACE_COMPONENTS
        from .kernels.single_phase import GHOST as KG
        from .kernels.single_phase import build_single_phase, earth_pressure_coefficients

        assert KG == GHOST
        wp = init_warp()
        if integrator not in RK_STAGES:
            raise ValueError(f"integrator {integrator!r} is not one of {', '.join(RK_STAGES)}")
        self.wp = wp
        self.options = options
        self.parameters = parameters
        self.boundaries = boundaries
        self.integrator = integrator
        self.device = wp.get_device(device)
        self.kernels = build_single_phase(options)
        self.real = self.kernels.real
        self.np_real = np.float64 if options.precision == "float64" else np.float32
        z = np.asarray(z, dtype=np.float64)
        self.ny, self.nx = z.shape
        self.dx, self.dy = float(dx), float(dy)

        geometry = bed_geometry(z, self.dx, self.dy)
        self.zc = geometry["zc"][GHOST:-GHOST, GHOST:-GHOST]
        self.c = geometry["c"][GHOST:-GHOST, GHOST:-GHOST]
        self.jacobian = geometry["jacobian"][GHOST:-GHOST, GHOST:-GHOST]
        names = ("zx", "zy", "zxx", "zxy", "zyy", "d_west", "d_east", "d_south", "d_north")
        self.geometry = {k: wp.array(geometry[k].astype(self.np_real), dtype=self.real, device=self.device)
                         for k in names}

        shape = (self.ny + 2 * GHOST, self.nx + 2 * GHOST)
        nbuf = 3 if integrator == "rk3" else 2
        self._buffers = [
            {f: wp.zeros(shape, dtype=self.real, device=self.device) for f in self.FIELDS}
            for _ in range(nbuf)
        ]
        self._static = [wp.zeros(shape, dtype=wp.int32, device=self.device) for _ in range(nbuf)]
        self.faces_x = wp.zeros((FACE_COMPONENTS, self.ny, self.nx + 1), dtype=self.real, device=self.device)
        self.faces_y = wp.zeros((FACE_COMPONENTS, self.ny + 1, self.nx), dtype=self.real, device=self.device)
        self.theta = wp.ones(shape, dtype=self.real, device=self.device)
        self.time_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.dt_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.target_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.speed_max = wp.zeros(1, dtype=self.real, device=self.device)
        self.negative_count = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.negative_mass = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.steps = 0

        k_act, k_pass = earth_pressure_coefficients(parameters.internal_friction_deg,
                                                    parameters.basal_friction_deg) \
            if options.earth_pressure == "savage_hutter" else (1.0, 1.0)
        k_hydro = parameters.earth_pressure
        p = self.kernels.Params()
        r = self.real
        p.inv_dx = r(1.0 / self.dx)
        p.inv_dy = r(1.0 / self.dy)
        p.gravity = r(parameters.gravity)
        p.earth_pressure = r(k_hydro)
        p.k_active = r(k_act)
        p.k_passive = r(k_pass)
        p.k_speed = r(max(k_act, k_pass) if options.earth_pressure == "savage_hutter" else k_hydro)
        p.tan_basal = r(math.tan(math.radians(parameters.basal_friction_deg)))
        p.dry_depth = r(parameters.dry_depth)
        p.desing_depth4 = r(parameters.desingularisation_depth ** 4)
        p.manning_g_n2 = r(parameters.gravity * parameters.manning_n ** 2)
        p.navier_k = r(parameters.navier_k)
        self.params = p

    # ------------------------------------------------------------------ state in / out

    @property
    def state(self):
        return self._buffers[0]

    def set_state(self, depth, velocity_x=None, velocity_y=None):
        """Set the state from normal depth h [m] and horizontal velocity components [m/s]."""
        wp = self.wp
        h = np.asarray(depth, dtype=np.float64)
        if h.shape != (self.ny, self.nx):
            raise ValueError(f"depth has shape {h.shape}; the grid is {(self.ny, self.nx)}")
        if not np.all(np.isfinite(h)) or np.any(h < 0):
            raise ValueError("depth must be finite and >= 0 everywhere")
        vx = np.zeros_like(h) if velocity_x is None else np.broadcast_to(velocity_x, h.shape)
        vy = np.zeros_like(h) if velocity_y is None else np.broadcast_to(velocity_y, h.shape)
        q = self.jacobian * h
        values = {"q": q, "mx": q * vx, "my": q * vy}
        shape = (self.ny + 2 * GHOST, self.nx + 2 * GHOST)
        for f, v in values.items():
            padded = np.zeros(shape, dtype=self.np_real)
            padded[GHOST:-GHOST, GHOST:-GHOST] = v
            self.state[f].assign(wp.array(padded, dtype=self.real, device=self.device))
        static = np.zeros(shape, dtype=np.int32)
        static[GHOST:-GHOST, GHOST:-GHOST] = ((values["mx"] == 0) & (values["my"] == 0)).astype(np.int32)
        self._static[0].assign(wp.array(static, dtype=wp.int32, device=self.device))
        self._fill_ghosts(0)
        self._initial_speed()

    def lake_at_rest(self, level: float) -> np.ndarray:
        """Depths of the scheme's exact discrete lake at rest, zc + c h = level (MODEL §9 f. 6)."""
        return np.maximum(0.0, (level - self.zc) / self.c)

    def interior(self, name: str) -> np.ndarray:
        return self.state[name].numpy()[GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)

    def depth(self) -> np.ndarray:
        return self.interior("q") / self.jacobian

    def velocity(self):
        """Horizontal velocity components (plain ratio, zero where dry)."""
        q = self.interior("q")
        with np.errstate(divide="ignore", invalid="ignore"):
            vx = np.where(q > 0, self.interior("mx") / q, 0.0)
            vy = np.where(q > 0, self.interior("my") / q, 0.0)
        return vx, vy

    def volume(self) -> float:
        """Volume = sum of J h dX dY (normal depth times bed surface area) [m^3]."""
        return float(self.interior("q").sum() * self.dx * self.dy)

    @property
    def time(self) -> float:
        return float(self.time_arr.numpy()[0])

    @time.setter
    def time(self, value: float):
        self.time_arr.fill_(float(value))

    @property
    def last_dt(self) -> float:
        return float(self.dt_arr.numpy()[0])

    def negative_depth_events(self) -> tuple[int, float]:
        return int(self.negative_count.numpy()[0]), float(self.negative_mass.numpy()[0])

    # ------------------------------------------------------------------ hazard maxima

    def track_maxima(self, arrival_depth: float):
        """Start accumulating max depth, max speed and arrival time on the device."""
        wp = self.wp
        shape = (self.ny, self.nx)
        self.max_depth = wp.zeros(shape, dtype=self.real, device=self.device)
        self.max_speed = wp.zeros(shape, dtype=self.real, device=self.device)
        self.arrival_time = wp.full(shape, -1.0, dtype=wp.float64, device=self.device)
        self.arrival_depth = self.real(arrival_depth)
        self._accumulate()

    def _accumulate(self):
        s = self.state
        self.wp.launch(self.kernels.accumulate_maxima, dim=(self.ny, self.nx), inputs=[
            s["q"], s["mx"], s["my"], self.geometry["zx"], self.geometry["zy"], self.params,
            self.time_arr, self.arrival_depth, self.max_depth, self.max_speed, self.arrival_time],
            device=self.device)

    def maxima(self) -> dict[str, np.ndarray]:
        """max_depth [m], max_speed [m/s], arrival_time [s] (NaN where never reached)."""
        arrival = self.arrival_time.numpy().astype(np.float64)
        return {
            "max_depth": self.max_depth.numpy().astype(np.float64),
            "max_speed": self.max_speed.numpy().astype(np.float64),
            "arrival_time": np.where(arrival < 0, np.nan, arrival),
        }

    # ------------------------------------------------------------------ stepping

    def _fill_ghosts(self, b: int):
        wp = self.wp
        buf = self._buffers[b]
        bd = self.boundaries
        wp.launch(self.kernels.fill_ghosts_x, dim=(self.ny + 2 * GHOST, 2 * GHOST),
                  inputs=[buf["q"], buf["mx"], buf["my"], self._static[b],
                          self.geometry["zx"], self.geometry["zy"], self.nx, int(bd.west), int(bd.east)],
                  device=self.device)
        wp.launch(self.kernels.fill_ghosts_y, dim=(2 * GHOST, self.nx + 2 * GHOST),
                  inputs=[buf["q"], buf["mx"], buf["my"], self._static[b],
                          self.geometry["zx"], self.geometry["zy"], self.ny, int(bd.south), int(bd.north)],
                  device=self.device)

    def _initial_speed(self):
        wp = self.wp
        self.speed_max.zero_()
        s = self.state
        wp.launch(self.kernels.initial_speed, dim=(self.ny, self.nx),
                  inputs=[s["q"], s["mx"], s["my"], self.geometry["zx"], self.geometry["zy"],
                          self.params, self.speed_max], device=self.device)

    def step(self, t_target: float):
        """Advance one full Runge-Kutta step, dt = CFL-limited and shortened to land on t_target."""
        from .kernels.clock import choose_dt

        wp = self.wp
        self.target_arr.fill_(float(t_target))
        prm = self.parameters
        wp.launch(choose_dt, dim=1, inputs=[self.speed_max, self.time_arr, self.target_arr,
                                            wp.float64(prm.cfl), wp.float64(prm.max_dt), self.dt_arr],
                  device=self.device)
        stages = RK_STAGES[self.integrator]
        g = self.geometry
        plan = [(0, 0, 1), (1, 0, 0)] if self.integrator == "rk2" else [(0, 0, 1), (1, 0, 2), (2, 0, 0)]
        for k, ((a, b), (src, base, dst)) in enumerate(zip(stages, plan)):
            last = k == len(stages) - 1
            bi, bb, bo = self._buffers[src], self._buffers[base], self._buffers[dst]
            cells = (self.ny, self.nx)
            wp.launch(self.kernels.face_x, dim=(self.ny, self.nx + 1), inputs=[
                bi["q"], bi["mx"], bi["my"], self._static[src], g["zx"], g["zy"],
                g["d_west"], g["d_east"], self.params, self.faces_x], device=self.device)
            wp.launch(self.kernels.face_y, dim=(self.ny + 1, self.nx), inputs=[
                bi["q"], bi["mx"], bi["my"], self._static[src], g["zx"], g["zy"],
                g["d_south"], g["d_north"], self.params, self.faces_y], device=self.device)
            wp.launch(self.kernels.drain, dim=cells, inputs=[
                bi["q"], self.faces_x, self.faces_y, self.dt_arr, self.params, self.theta], device=self.device)
            wp.launch(self.kernels.update, dim=cells, inputs=[
                bi["q"], bi["mx"], bi["my"], bb["q"], bb["mx"], bb["my"],
                self.faces_x, self.faces_y, self.theta,
                g["zx"], g["zy"], g["zxx"], g["zxy"], g["zyy"],
                self.dt_arr, self.real(a), self.real(b), self.params,
                bo["q"], bo["mx"], bo["my"], self._static[dst],
                self.speed_max, int(last), self.negative_count, self.negative_mass,
            ], device=self.device)
            self._fill_ghosts(dst)
        if hasattr(self, "max_depth"):
            self._accumulate()
        self.steps += 1
