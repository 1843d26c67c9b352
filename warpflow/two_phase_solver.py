"""Host side of the two-phase solver (MODEL §2-§5 with §9): the same interface as `SinglePhaseSolver`.

The kernels (kernels/two_phase.py) work in the paper's scaled units (MODEL §1.1): lengths / L,
time / sqrt(L/g), velocities / sqrt(g L), gravity 1, with L = ``parameters.length_scale``. This
class takes and returns physical units (metres, seconds, m/s) at its interface; the extra pore
pressure ``e`` is dimensionless (units of rho_f g H, as in the scene) and so is the hypoplastic
stress ``Z``. Time and the step size are held in seconds in one-element device arrays, so a
step needs no host round trip; the kernels convert the step with ``1 / sqrt(L/g)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .solver import GHOST, REDUCTION_SLOTS, RK_STAGES, SLOT_STRIDE, Boundaries, SinglePhaseSolver, bed_geometry, \
    cell_dim, cuda_fast_math, ghost_phases, halo_rows, init_launch_settings, maxima_args, reaches_ghosts, \
    reset_work_arrays, restored_slots, used_slots


@dataclass(frozen=True)
class TwoPhaseParameters:
    """Physical inputs (SI where a unit is given) and the paper's dimensionless numbers (§6.5)."""

    gravity: float = 9.81  # m/s^2
    length_scale: float = 0.1  # L = H [m] (MODEL §1.1)
    basal_friction_deg: float = 23.0  # delta_b
    internal_friction_deg: float = 23.0  # phi_int (hypoplastic a_Z)
    density_ratio: float = 1.06 / 2.65  # alpha_rho = rho_f / rho_s
    drag_coefficient: float = 6.0  # c_D (scaled)
    viscous_number: float = 200.0  # N_R; math.inf switches the viscous term off
    navier_number: float = 20.0  # theta_b^f
    navier_scaling: str = "over_NR"  # "over_NR" (A3) | "literal"
    euler: float = 0.0  # Eu
    euler_basal: float = 0.0  # Eu|_b
    hypoplastic_number: float = 0.0  # N_Z
    permeability: float = 1e-13  # k_0 [m^2]
    compressibility: float = 1.0  # a_D
    critical_solid_fraction: float = 0.62  # nu_C
    max_solid_fraction: float = 0.75  # nu_max
    grain_scale: float = 1e-4  # delta_P [m]
    dilatancy_k1: float = 1.1
    dilatancy_k2: float = 15.0
    fluid_viscosity_diffusion: float = 0.01  # mu_f in the diffusivity [Pa s]
    fluid_density: float = 1000.0  # rho_f [kg/m^3], only in the diffusivity closure (MODEL_NOTES)
    pore_diffusivity: float = 0.0  # a fixed scaled kappa_hat added to the closure (tests)
    diffusivity_closure: bool = True  # False: kappa_hat = pore_diffusivity only
    stiffness: float = 0.01  # a_Z^0
    f_s0: float = 0.01
    f_D0: float = 1.0
    exponent_e0: float = 0.1
    exponent_pe0: float = 1.1
    exponent_pn: float = 0.3
    sigma0: float = 1e-3
    z_min: float = 1e-8
    tension_theta: float = 0.9
    z_ramp_solid_fraction: float = 0.3
    curvature_cap: float = 2.0  # concave curvature bounded at -cap c (0 = none)
    dry_depth: float = 1e-5  # m
    desingularisation_depth: float = 1e-4  # m
    cfl: float = 0.1
    max_dt: float = 0.0  # s


def _wall_rises(zc: np.ndarray, nx: int, ny: int):
    """Ghost cell bed minus the bed of the interior cell a wall mirrors it from (padded arrays
    for the x and y ghost fills; zero elsewhere): wall ghosts mirror the free surface."""
    rx = np.zeros_like(zc)
    ry = np.zeros_like(zc)
    for layer in range(GHOST):
        west, west_src = GHOST - 1 - layer, GHOST + layer
        east, east_src = GHOST + nx + layer, GHOST + nx - 1 - layer
        rx[:, west] = zc[:, west] - zc[:, west_src]
        rx[:, east] = zc[:, east] - zc[:, east_src]
        south, south_src = GHOST - 1 - layer, GHOST + layer
        north, north_src = GHOST + ny + layer, GHOST + ny - 1 - layer
        ry[south, :] = zc[south, :] - zc[south_src, :]
        ry[north, :] = zc[north, :] - zc[north_src, :]
    return rx, ry


class TwoPhaseSolver:
    """Two-phase (solid + fluid) model, optionally with pore pressure and hypoplastic stress.

    ``z`` is the bed [m] on a (ny, nx) grid with spacings ``dx``, ``dy`` [m]; ``options`` a
    `TwoPhaseOptions`; see kernels/two_phase.py for the scheme.
    """

    def __init__(self, z, dx, dy, options, parameters: TwoPhaseParameters = TwoPhaseParameters(),
                 boundaries: Boundaries = Boundaries(), integrator: str = "rk2", device: str = "cpu",
                 threads: int = 1, active_region: bool = False, fast_math: bool | None = None):
        from ._warp import init_warp
        from .kernels.two_phase import GHOST as KG
        from .kernels.two_phase import build_two_phase, face_components, hypoplastic_a, state_fields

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
        self.kernels = build_two_phase(options, row_loop=self.device.is_cpu,
                                       fast_math=cuda_fast_math(self.device, fast_math))
        self.real = self.kernels.real
        self.np_real = np.float64 if options.precision == "float64" else np.float32
        self.FIELDS = state_fields(options)
        self._index = {name: k for k, name in enumerate(self.FIELDS)}
        prm = parameters
        L = float(prm.length_scale)
        self.length_scale = L
        self.time_scale = math.sqrt(L / prm.gravity)  # s per scaled time unit
        self.velocity_scale = math.sqrt(prm.gravity * L)  # m/s per scaled velocity unit

        z = np.asarray(z, dtype=np.float64)
        self.ny, self.nx = z.shape
        self.dx, self.dy = float(dx), float(dy)
        geometry = bed_geometry(z / L, self.dx / L, self.dy / L, boundaries)
        self.zc = geometry["zc"][GHOST:-GHOST, GHOST:-GHOST] * L
        self.c = geometry["c"][GHOST:-GHOST, GHOST:-GHOST]
        self.jacobian = geometry["jacobian"][GHOST:-GHOST, GHOST:-GHOST]
        self.zx = geometry["zx"][GHOST:-GHOST, GHOST:-GHOST]
        self.zy = geometry["zy"][GHOST:-GHOST, GHOST:-GHOST]
        names = ("zx", "zy", "zxx", "zxy", "zyy", "d_west", "d_east", "d_south", "d_north")
        self.geometry = {k: wp.array(geometry[k].astype(self.np_real), dtype=self.real, device=self.device)
                         for k in names}
        for name, rise in zip(("rise_x", "rise_y"), _wall_rises(geometry["zc"], self.nx, self.ny)):
            self.geometry[name] = wp.array((rise / L).astype(self.np_real), dtype=self.real, device=self.device)

        shape = (self.ny + 2 * GHOST, self.nx + 2 * GHOST)
        nbuf = 3 if integrator == "rk3" else 2
        nf = len(self.FIELDS)
        self._buffers = [wp.zeros((nf,) + shape, dtype=self.real, device=self.device) for _ in range(nbuf)]
        self._static = [wp.zeros(shape, dtype=wp.int32, device=self.device) for _ in range(nbuf)]
        nface = len(face_components(options))
        self.faces_x = wp.zeros((nface, self.ny, self.nx + 1), dtype=self.real, device=self.device)
        self.faces_y = wp.zeros((nface, self.ny + 1, self.nx), dtype=self.real, device=self.device)
        self.theta = wp.ones((2,) + shape, dtype=self.real, device=self.device)
        # the primitives and Riemann invariant of every cell of each buffer (the stencils read them),
        # written with the buffer: by the update, the ghost fills, and `_refresh_primitives` after
        # the host set the state
        self.prims = [wp.zeros((self.kernels.primitive_components,) + shape, dtype=self.real, device=self.device)
                      for _ in range(nbuf)]
        self.time_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.dt_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.target_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.speed_max = wp.zeros(REDUCTION_SLOTS, dtype=self.real, device=self.device)
        self.negative_count = wp.zeros(REDUCTION_SLOTS, dtype=wp.int32, device=self.device)
        self.negative_mass = wp.zeros(REDUCTION_SLOTS, dtype=wp.float64, device=self.device)
        self.max_nu = wp.zeros(REDUCTION_SLOTS, dtype=self.real, device=self.device)
        self.step_count = wp.zeros(1, dtype=wp.int64, device=self.device)
        self.max_depth = None
        init_launch_settings(self, threads, active_region)
        self._bounds = wp.zeros(4, dtype=wp.int32, device=self.device)

        r = self.real
        p = self.kernels.Params()
        p.inv_dx = r(L / self.dx)
        p.inv_dy = r(L / self.dy)
        p.inv_time_scale = r(1.0 / self.time_scale)
        p.nx = self.nx
        p.ny = self.ny
        p.walls = wp.types.vector(length=4, dtype=wp.int32)(
            int(boundaries.west), int(boundaries.east), int(boundaries.south), int(boundaries.north))
        p.dry_depth = r(prm.dry_depth / L)
        p.desing_depth = r(prm.desingularisation_depth / L)
        p.desing_depth4 = r((prm.desingularisation_depth / L) ** 4)
        p.curvature_cap = r(prm.curvature_cap)
        p.tan_basal = r(math.tan(math.radians(prm.basal_friction_deg)))
        p.alpha = r(prm.density_ratio)
        p.r = r(1.0 / prm.density_ratio)
        p.drag = r(prm.drag_coefficient)
        navier = prm.navier_number / prm.viscous_number if prm.navier_scaling == "over_NR" else prm.navier_number
        p.navier = r(navier)
        p.inv_nr = r(0.0 if math.isinf(prm.viscous_number) else 1.0 / prm.viscous_number)
        p.euler = r(prm.euler)
        p.euler_basal = r(prm.euler_basal)
        # kappa_hat = k_m nu_s (sigma_b + sigma0) rho_f g H sqrt(L/g) / (a_D mu_f H^2), H = L (MODEL §4.4)
        closure = (prm.permeability * prm.fluid_density * prm.gravity * L * self.time_scale
                   / (prm.compressibility * prm.fluid_viscosity_diffusion * L * L))
        p.kappa_base = r(prm.pore_diffusivity)
        p.kappa_closure = r(closure if prm.diffusivity_closure else 0.0)
        p.nu_crit = r(prm.critical_solid_fraction)
        p.nu_max = r(prm.max_solid_fraction)
        p.grain2 = r((prm.grain_scale / L) ** 2)
        p.k1 = r(prm.dilatancy_k1)
        p.k2 = r(prm.dilatancy_k2)
        p.inv_compressibility = r(1.0 / prm.compressibility)
        p.sigma0 = r(prm.sigma0)
        a_z = hypoplastic_a(prm.stiffness, prm.internal_friction_deg)
        p.n_z = r(prm.hypoplastic_number)
        p.a_z = r(a_z)
        p.fb_denominator = r(3.0 + a_z * a_z - math.sqrt(3.0) * a_z)
        p.exponent_pn = r(prm.exponent_pn)
        p.f_s0 = r(prm.f_s0)
        p.f_d0 = r(prm.f_D0)
        p.exponent_e0 = r(prm.exponent_e0)
        p.exponent_pe0 = r(prm.exponent_pe0)
        p.void_crit = r((1.0 - prm.critical_solid_fraction) / prm.critical_solid_fraction)
        p.z_min = r(prm.z_min)
        p.tension_theta = r(prm.tension_theta)
        p.nu_contact = r(prm.z_ramp_solid_fraction)
        self.params = p

    # ------------------------------------------------------------------ state in / out

    @property
    def state(self):
        return self._buffers[0]

    def _grid_array(self, value, name, default=0.0) -> np.ndarray:
        a = np.broadcast_to(np.asarray(default if value is None else value, dtype=np.float64), (self.ny, self.nx))
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite everywhere")
        return a

    def set_state(self, depth, velocity_x=None, velocity_y=None, solid_fraction=0.5, pore_pressure=0.0,
                  stress=0.0, *, fluid_velocity_x=None, fluid_velocity_y=None):
        """Set the state from physical inputs.

        ``depth`` h [m] normal to the bed; ``velocity_x, velocity_y`` [m/s] the horizontal
        components of both phases' velocity (the fluid's may differ through ``fluid_velocity_*``);
        ``solid_fraction`` nu_s in [0, 1]; ``pore_pressure`` e (units of rho_f g H);
        ``stress`` the isotropic hypoplastic stress Z_0 (Z^ab = Z_0 A_ab, Z^33 = Z_0, MODEL §9
        finding 2) or a tuple (Z^11, Z^22, Z^12, Z^33) of contravariant components. Scalars or
        (ny, nx) arrays; values are set only where h > 0.
        """
        wp = self.wp
        h = np.asarray(depth, dtype=np.float64)
        if h.shape != (self.ny, self.nx):
            raise ValueError(f"depth has shape {h.shape}; the grid is {(self.ny, self.nx)}")
        if not np.all(np.isfinite(h)) or np.any(h < 0):
            raise ValueError("depth must be finite and >= 0 everywhere")
        nu = self._grid_array(solid_fraction, "solid_fraction")
        if np.any((nu < 0) | (nu > 1)):
            raise ValueError("solid_fraction must lie in [0, 1]")
        L, V = self.length_scale, self.velocity_scale
        vsx = self._grid_array(velocity_x, "velocity_x") / V
        vsy = self._grid_array(velocity_y, "velocity_y") / V
        vfx = vsx if fluid_velocity_x is None else self._grid_array(fluid_velocity_x, "fluid_velocity_x") / V
        vfy = vsy if fluid_velocity_y is None else self._grid_array(fluid_velocity_y, "fluid_velocity_y") / V
        q = self.jacobian * h / L
        wet = h > 0
        qs = np.where(wet, q * nu, 0.0)
        qf = np.where(wet, q * (1.0 - nu), 0.0)
        values = {"qs": qs, "qf": qf, "msx": qs * vsx, "msy": qs * vsy, "mfx": qf * vfx, "mfy": qf * vfy}
        if self.options.pore_pressure:
            values["qe"] = qf * self._grid_array(pore_pressure, "pore_pressure")
        if self.options.hypoplasticity:
            if isinstance(stress, (tuple, list)):
                z11, z22, z12, z33 = (self._grid_array(s, "stress") for s in stress)
            else:
                z0 = self._grid_array(stress, "stress")
                c2 = self.c ** 2
                z11 = z0 * c2 * (1.0 + self.zy ** 2)
                z22 = z0 * c2 * (1.0 + self.zx ** 2)
                z12 = -z0 * c2 * self.zx * self.zy
                z33 = z0
            values.update(z11=qs * z11, z22=qs * z22, z12=qs * z12, z33=qs * z33)
        reset_work_arrays(self)
        shape = (len(self.FIELDS), self.ny + 2 * GHOST, self.nx + 2 * GHOST)
        padded = np.zeros(shape, dtype=self.np_real)
        for name, v in values.items():
            padded[self._index[name], GHOST:-GHOST, GHOST:-GHOST] = v
        self.state.assign(wp.array(padded, dtype=self.real, device=self.device))
        static = np.zeros(shape[1:], dtype=np.int32)
        moving = np.zeros((self.ny, self.nx), dtype=bool)
        for name in ("msx", "msy", "mfx", "mfy"):
            moving |= values[name] != 0
        # friction-held or dry cells start static (the static-face rule, §9 finding 5); a cell
        # without solid is never held by friction, so it is static only when dry
        held = (~moving) & ((qs > 0) | (q <= 0))
        static[GHOST:-GHOST, GHOST:-GHOST] = held.astype(np.int32)
        self._static[0].assign(wp.array(static, dtype=wp.int32, device=self.device))
        self._fill_ghosts(0)
        self._refresh_primitives()
        self._initial_speed()

    def lake_at_rest(self, level: float) -> np.ndarray:
        """Depths [m] of the scheme's exact discrete lake at rest, zc + c h = level [m]."""
        return np.maximum(0.0, (level - self.zc) / self.c)

    def interior(self, name: str) -> np.ndarray:
        """A stored conservative component (scaled units: J h nu_a, J h nu_a v_a, ...)."""
        return self.state.numpy()[self._index[name], GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)

    def _phase_masses(self):
        s = self.state.numpy()[:, GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)
        return s, s[self._index["qs"]], s[self._index["qf"]]

    def depth(self) -> np.ndarray:
        """Mixture depth h [m] normal to the bed."""
        _, qs, qf = self._phase_masses()
        return (qs + qf) / self.jacobian * self.length_scale

    def solid_fraction(self) -> np.ndarray:
        """nu_s (0 where dry)."""
        _, qs, qf = self._phase_masses()
        q = qs + qf
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(q > 0, qs / q, 0.0)

    def _phase_velocity(self, mass: str, mx: str, my: str):
        s = self.state.numpy()
        m = s[self._index[mass], GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            vx = np.where(m > 0, s[self._index[mx], GHOST:-GHOST, GHOST:-GHOST] / m, 0.0)
            vy = np.where(m > 0, s[self._index[my], GHOST:-GHOST, GHOST:-GHOST] / m, 0.0)
        return vx * self.velocity_scale, vy * self.velocity_scale

    def solid_velocity(self):
        """Horizontal components of the solid velocity [m/s] (plain ratio, zero where absent)."""
        return self._phase_velocity("qs", "msx", "msy")

    def fluid_velocity(self):
        """Horizontal components of the fluid velocity [m/s]."""
        return self._phase_velocity("qf", "mfx", "mfy")

    def velocity(self):
        """Mixture (barycentric, mass-weighted) velocity [m/s]: (rho_s nu_s v_s + rho_f nu_f v_f)/rho."""
        s, qs, qf = self._phase_masses()
        r = 1.0 / self.parameters.density_ratio
        k = self._index
        w = r * qs + qf
        with np.errstate(divide="ignore", invalid="ignore"):
            vx = np.where(w > 0, (r * s[k["msx"]] + s[k["mfx"]]) / w, 0.0)
            vy = np.where(w > 0, (r * s[k["msy"]] + s[k["mfy"]]) / w, 0.0)
        return vx * self.velocity_scale, vy * self.velocity_scale

    def pore_pressure(self) -> np.ndarray:
        """Extra pore-fluid pressure e (units of rho_f g H; zero without the pore-pressure level)."""
        if not self.options.pore_pressure:
            return np.zeros((self.ny, self.nx))
        s, _, qf = self._phase_masses()
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(qf > 0, s[self._index["qe"]] / qf, 0.0)

    def stress(self) -> dict[str, np.ndarray]:
        """Hypoplastic stress: contravariant Z^11, Z^22, Z^12, Z^33 and the invariant traces
        (``trace_tangential`` = g_ab Z^ab, ``trace`` = that + Z^33); zeros without hypoplasticity."""
        zero = np.zeros((self.ny, self.nx))
        if not self.options.hypoplasticity:
            return {k: zero for k in ("z11", "z22", "z12", "z33", "trace_tangential", "trace")}
        s, qs, _ = self._phase_masses()
        out = {}
        with np.errstate(divide="ignore", invalid="ignore"):
            for name in ("z11", "z22", "z12", "z33"):
                out[name] = np.where(qs > 0, s[self._index[name]] / qs, 0.0)
        zx, zy = self.zx, self.zy
        out["trace_tangential"] = (1 + zx ** 2) * out["z11"] + (1 + zy ** 2) * out["z22"] + 2 * zx * zy * out["z12"]
        out["trace"] = out["trace_tangential"] + out["z33"]
        return out

    def phase_volumes(self) -> tuple[float, float]:
        """(solid, fluid) volumes sum J h nu_a dX dY [m^3]."""
        _, qs, qf = self._phase_masses()
        scale = self.dx * self.dy * self.length_scale
        return float(qs.sum() * scale), float(qf.sum() * scale)

    def volume(self) -> float:
        """Mixture volume sum J h dX dY [m^3]."""
        return sum(self.phase_volumes())

    def max_solid_fraction(self) -> float:
        """Largest nu_s seen at the end of a step so far (MODEL §9 finding 20: logged, not repaired)."""
        return float(self.max_nu.numpy().max())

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
        """(count of clips beyond 1% of h_dry, clipped phase mass sum J h nu_a [m])."""
        return int(self.negative_count.numpy().sum()), float(self.negative_mass.numpy().sum()) * self.length_scale

    # ------------------------------------------------------------------ checkpoints

    _SCALARS = ("time_arr", "dt_arr", "speed_max", "step_count", "negative_count", "negative_mass", "max_nu")

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on, as host arrays (raw, padded, solver precision):
        restoring it gives a bitwise-identical continuation on the same device and precision."""
        d = {"state": self.state.numpy().copy(), "static": self._static[0].numpy().copy()}
        for name in self._SCALARS:
            d[name] = getattr(self, name).numpy().copy()
        if self.max_depth is not None:
            for name in ("max_depth", "max_speed", "arrival_time"):
                d[name] = getattr(self, name).numpy().copy()
        return d

    def restore(self, d: dict[str, np.ndarray]):
        """Inverse of `checkpoint` (into a new solver or this one: the continuation is the same)."""
        wp = self.wp
        reset_work_arrays(self)
        self.state.assign(wp.array(np.asarray(d["state"]), dtype=self.real, device=self.device))
        self._static[0].assign(wp.array(np.asarray(d["static"]), dtype=wp.int32, device=self.device))
        for name in self._SCALARS:
            arr = getattr(self, name)
            arr.assign(wp.array(restored_slots(name, d[name], arr.shape[0]), dtype=arr.dtype, device=self.device))
        if "max_depth" in d:
            if self.max_depth is None:
                self.track_maxima(0.0)
            for name in ("max_depth", "max_speed", "arrival_time"):
                arr = getattr(self, name)
                arr.assign(wp.array(np.asarray(d[name]), dtype=arr.dtype, device=self.device))
        self._refresh_primitives()

    # ------------------------------------------------------------------ hazard maxima

    def track_maxima(self, arrival_depth: float):
        """Start accumulating max depth, max mixture speed and arrival time on the device."""
        wp = self.wp
        shape = (self.ny, self.nx)
        self.max_depth = wp.zeros(shape, dtype=self.real, device=self.device)
        self.max_speed = wp.zeros(shape, dtype=self.real, device=self.device)
        self.arrival_time = wp.full(shape, -1.0, dtype=wp.float64, device=self.device)
        self._graphs.clear()  # captured CUDA steps hold the launch arguments: the old maxima arrays or none
        self.arrival_depth = self.real(arrival_depth / self.length_scale)
        self._accumulate()

    def _accumulate(self):
        self.wp.launch(self.kernels.accumulate_maxima, dim=cell_dim(self.kernels, self.ny, self.nx), inputs=[
            self.state, self.geometry["zx"], self.geometry["zy"], self.params,
            self.time_arr, self.arrival_depth, self.max_depth, self.max_speed, self.arrival_time, 0, 0, self.nx],
            device=self.device)

    def maxima(self) -> dict[str, np.ndarray]:
        """max_depth [m], max_speed [m/s], arrival_time [s] (NaN where never reached)."""
        arrival = self.arrival_time.numpy().astype(np.float64)
        return {
            "max_depth": self.max_depth.numpy().astype(np.float64) * self.length_scale,
            "max_speed": self.max_speed.numpy().astype(np.float64) * self.velocity_scale,
            "arrival_time": np.where(arrival < 0, np.nan, arrival),
        }

    # ------------------------------------------------------------------ stepping

    def _fill_ghosts(self, b: int, bands=None):
        """Ghost cells of buffer ``b``: at once, or as the last phases of a stage over ``bands``
        (`warpflow.solver.ghost_phases`)."""
        bd = self.boundaries
        g = self.geometry
        ghost_phases(self, bands,
                     lambda row0, rows: (self.kernels.fill_ghosts_x, (rows, 2 * GHOST), [
                         self._buffers[b], self._static[b], g["zx"], g["zy"], g["rise_x"], self.nx,
                         int(bd.west), int(bd.east), self.params, self.prims[b], row0]),
                     lambda k0, layers: (self.kernels.fill_ghosts_y, (layers, self.nx + 2 * GHOST), [
                         self._buffers[b], self._static[b], g["zx"], g["zy"], g["rise_y"], self.ny,
                         int(bd.south), int(bd.north), self.params, self.prims[b], k0]))

    def _refresh_primitives(self):
        """The primitives of every cell of every buffer from its state (after a host write)."""
        rows, cols = self.ny + 2 * GHOST, self.nx + 2 * GHOST
        for buf, prim in zip(self._buffers, self.prims):
            self.wp.launch(self.kernels.primitives, dim=cell_dim(self.kernels, rows, cols), inputs=[
                buf, self.geometry["zx"], self.geometry["zy"], self.params, prim, 0, 0, cols], device=self.device)

    def _initial_speed(self):
        self.speed_max.zero_()
        self.wp.launch(self.kernels.initial_speed, dim=(self.ny, self.nx),
                       inputs=[self.state, self.geometry["zx"], self.geometry["zy"], self.params, self.speed_max],
                       device=self.device)

    # ------------------------------------------------------------------ regions and launches
    # The generic stepping machinery (row bands in CPU worker threads, active-region launches,
    # CUDA graph replay of step chunks) is the single-phase solver's; only the launches differ.

    full_region = SinglePhaseSolver.full_region
    _launch = SinglePhaseSolver._launch
    _bands = SinglePhaseSolver._bands
    _phase = SinglePhaseSolver._phase
    _quantised = SinglePhaseSolver._quantised
    _graph_region = SinglePhaseSolver._graph_region
    _replay = SinglePhaseSolver._replay
    _graph = SinglePhaseSolver._graph
    advance = SinglePhaseSolver.advance

    @property
    def steps(self) -> int:
        return int(self.step_count.numpy()[0])

    def wet_region(self, halo: int):
        """Bounding box (r0, r1, c0, c1) of cells with any mass, grown by ``halo`` cells, or None."""
        if self.device.is_cuda:
            big = np.iinfo(np.int32).max
            self._bounds.assign(np.array([big, -1, big, -1], dtype=np.int32))
            self.wp.launch(self.kernels.wet_bounds, dim=(self.ny, self.nx), inputs=[self.state, self._bounds],
                           device=self.device)
            rmin, rmax, cmin, cmax = (int(v) for v in self._bounds.numpy())
            if rmax < 0:
                return None
        else:
            s = self.state.numpy()
            q = (s[self._index["qs"]] + s[self._index["qf"]])[GHOST:-GHOST, GHOST:-GHOST]
            rows = np.flatnonzero(q.any(axis=1))
            if rows.size == 0:
                return None
            cols = np.flatnonzero(q.any(axis=0))
            rmin, rmax, cmin, cmax = rows[0], rows[-1], cols[0], cols[-1]
        return (max(0, rmin - halo), min(self.ny, rmax + 1 + halo),
                max(0, cmin - halo), min(self.nx, cmax + 1 + halo))

    def _step_launches(self, region):
        """All launches of one Runge-Kutta step restricted to ``region`` (cells outside are dry
        and stay dry)."""
        from .kernels.clock import choose_dt

        wp = self.wp
        k = self.kernels
        g = self.geometry
        prm = self.parameters
        r0, r1, c0, c1 = region
        # speed_max is in 1/scaled time: dt [s] = CFL sqrt(L/g) / speed
        # CUDA: the clock, and each stage's face_y, on the side stream alongside face_x (run_phase)
        self._phase([(choose_dt, 1, [self.speed_max, used_slots(self), self.time_arr, self.target_arr,
                                     wp.float64(prm.cfl * self.time_scale), wp.float64(prm.max_dt),
                                     self.dt_arr, self.step_count])], side=True)
        stages = RK_STAGES[self.integrator]
        plan = [(0, 0, 1), (1, 0, 0)] if self.integrator == "rk2" else [(0, 0, 1), (1, 0, 2), (2, 0, 0)]
        bands = self._bands(r0, r1, c0, c1)
        # rows of each band's own faces and draining factors (warpflow.solver.halo_rows): one
        # meeting per stage. The stencils read the primitives of the stage's input buffer, which
        # the update and the ghost fills that wrote it stored (cells outside the region are dry
        # and unchanged, and so are their primitives)
        halos = halo_rows(bands, r0, r1)
        edges = reaches_ghosts(self, region)  # else the ghosts stay as they are
        for n, ((a, b), (src, base, dst)) in enumerate(zip(stages, plan)):
            last = n == len(stages) - 1
            si, sb, so = self._buffers[src], self._buffers[base], self._buffers[dst]
            pi = self.prims[src]
            self._phase([(k.face_y, cell_dim(k, e1 - e0 + 1, c1 - c0), [
                si, pi, self._static[src], g["zx"], g["zy"], g["d_south"], g["d_north"], self.params, self.faces_y,
                e0, c0, c1 - c0]) for e0, e1 in halos], side=True)
            self._phase([(k.face_x, cell_dim(k, e1 - e0, c1 - c0 + 1), [
                si, pi, self._static[src], g["zx"], g["zy"], g["d_west"], g["d_east"], self.params, self.faces_x,
                e0, c0, c1 - c0 + 1]) for e0, e1 in halos], follows=True)
            self._phase([(k.drain, cell_dim(k, e1 - e0, c1 - c0), [
                si, self.faces_x, self.faces_y, self.dt_arr, self.params, self.theta, e0, c0, c1 - c0])
                for e0, e1 in halos], follows=True, join=True)
            self._phase([(k.update, cell_dim(k, b1 - b0, c1 - c0), [
                si, pi, self._static[src], sb, self.faces_x, self.faces_y, self.theta,
                g["zx"], g["zy"], g["zxx"], g["zxy"], g["zyy"], g["d_west"], g["d_east"], g["d_south"], g["d_north"],
                self.dt_arr, self.real(a), self.real(b), self.params,
                so, self._static[dst], self.speed_max, int(last),
                self.negative_count, self.negative_mass, self.max_nu, *maxima_args(self, last), self.prims[dst],
                b0, c0, c1 - c0, slot])
                for slot, (b0, b1) in zip(range(0, REDUCTION_SLOTS, SLOT_STRIDE), bands)], follows=True)
            if edges:
                self._fill_ghosts(dst, bands)

    def step(self, t_target: float):
        """One full Runge-Kutta step; dt [s] is CFL-limited and shortened to land on t_target [s]."""
        self.advance(t_target, max_steps=1)
