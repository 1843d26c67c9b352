"""Warp device code: reconstruction, fluxes, sources, Runge-Kutta stages, CFL reduction.

Imports only `warp`. Installed as `warpflow.kernels`.
"""
