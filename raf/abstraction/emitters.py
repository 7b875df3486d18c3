"""Fluid emitters: a nozzle that pours at a given volume rate and exit velocity for a given time.

A nozzle is a disc of area A = Q / |u| (Q the volume rate, u the exit velocity) centred at its
position and normal to u. It emits one layer of particles, the points of a square lattice of
the fluid spacing s inside the disc (N_l of them), every dt_l = N_l s^3 / Q seconds, so that
the emitted volume is exactly Q t (to within one layer) whatever N_l the lattice gives; the
layers then lie |u| dt_l ~ s apart along the stream. A layer emitted at t_k is placed where it
would be at the substep it enters the simulation, x = x_disc + u (t - t_k).

All particles a nozzle will ever emit exist in the particle set from the start (inactive, at
the disc, at rest); the SPH solver activates them layer by layer (``EmissionSchedule``), so no
array grows during a run and the momentum they bring in, m u per particle, is a ledger entry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raf.errors import ConfigError


@dataclass
class Nozzle:
    layer: np.ndarray  # (N_l, 3) particle positions of one layer at the disc
    velocity: np.ndarray  # (3,) exit velocity u, m/s
    times: np.ndarray  # (L,) emission time of each layer, s
    radius: float  # disc radius, m
    rate: float  # emitted volume per second that the layers realise, m^3/s

    @property
    def count(self) -> int:
        return len(self.layer) * len(self.times)

    def particles(self) -> np.ndarray:
        """Every particle the nozzle will emit, layer after layer, all at the disc."""
        return np.tile(self.layer, (len(self.times), 1))


def _disc_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = u / np.linalg.norm(u)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def make_nozzle(key: str, position, velocity, rate: float, start: float, duration: float, spacing: float) -> Nozzle:
    """``key`` names the config entry in errors. Raises ConfigError when the nozzle cannot pour."""
    u = np.asarray(velocity, np.float64)
    speed = float(np.linalg.norm(u))
    if speed <= 0 or rate <= 0 or duration <= 0 or start < 0:
        raise ConfigError(f"{key}: a nozzle needs velocity != 0, rate > 0 (m^3/s), pour_duration > 0 and "
                          f"start >= 0 (got |velocity| = {speed}, rate = {rate}, pour_duration = {duration}, start = {start})")
    radius = float(np.sqrt(rate / speed / np.pi))
    if radius < 0.5 * spacing:  # one particle a layer would make a dotted stream of droplets
        raise ConfigError(f"{key}: rate {rate} m^3/s at {speed} m/s gives a nozzle of radius {radius * 1e3:.2f} mm, "
                          f"narrower than the fluid spacing {spacing * 1e3:.2f} mm; raise the rate or lower the speed")
    k = int(np.ceil(radius / spacing)) + 1
    ij = np.stack(np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij"), -1).reshape(-1, 2) * spacing
    ij = ij[np.linalg.norm(ij, axis=1) <= radius + 1e-9]
    e1, e2 = _disc_basis(u)
    layer = np.asarray(position, np.float64) + ij[:, :1] * e1 + ij[:, 1:] * e2
    dt_layer = len(layer) * spacing**3 / rate
    n_layers = max(1, int(round(rate * duration / (len(layer) * spacing**3))))
    times = start + dt_layer * np.arange(n_layers)
    return Nozzle(layer, u, times, radius, len(layer) * spacing**3 / dt_layer)


@dataclass
class EmissionSchedule:
    """When which solver slots become active: slots [counts[:k].sum(), counts[:k+1].sum()) of the
    emitted block enter at times[k], at base + velocity (t - times[k])."""

    times: np.ndarray  # (E,) sorted
    counts: np.ndarray  # (E,)
    base: np.ndarray  # (n_emit, 3)
    velocity: np.ndarray  # (n_emit, 3)

    @property
    def total(self) -> int:
        return int(self.counts.sum())


def schedule(nozzles: list[tuple[Nozzle, np.ndarray]]) -> tuple[EmissionSchedule, np.ndarray]:
    """Merge nozzles (each with the ParticleSet indices of its particles, layer-major) into one
    schedule in time order; returns it and the ParticleSet index of every emitted slot."""
    events = []
    for ni, (nz, idx) in enumerate(nozzles):
        nl = len(nz.layer)
        for k, t in enumerate(nz.times):
            events.append((float(t), ni, idx[k * nl:(k + 1) * nl], nz))
    events.sort(key=lambda e: (e[0], e[1]))
    if not events:
        return EmissionSchedule(np.zeros(0), np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3))), np.zeros(0, int)
    order = np.concatenate([e[2] for e in events])
    base = np.concatenate([e[3].layer for e in events])
    vel = np.concatenate([np.tile(e[3].velocity, (len(e[2]), 1)) for e in events])
    return EmissionSchedule(np.array([e[0] for e in events]), np.array([len(e[2]) for e in events]), base, vel), order
