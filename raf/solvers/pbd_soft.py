"""XPBD soft bodies from tetrahedra (the paper's volume constraint), as a constraint set of the PBD
solver (raf/solvers/pbd.py); docs/solvers/pbd_soft.md.

Per tetrahedron (x0, x1, x2, x3) of rest volume V0, and per edge (i, j) of rest length L:
  volume    C = (1/6) (x1 - x0) x (x2 - x0) . (x3 - x0) - V0,   alpha = V0 / K
            grad_1 C = (1/6)(x2 - x0) x (x3 - x0), grad_2 C = (1/6)(x3 - x0) x (x1 - x0),
            grad_3 C = (1/6)(x1 - x0) x (x2 - x0), grad_0 C = -(grad_1 + grad_2 + grad_3)
  distance  C = |x_i - x_j| - L,   alpha = L^2 / (E V_e)
with K = E / (3 (1 - 2 nu)) the bulk modulus, E Young's modulus (material.youngs_modulus,
material.poisson_ratio) and V_e = the volume of the tetrahedra around the edge over 6 (each
tetrahedron's share per edge): the compliances are those of the energies (1/2) K dV^2 / V0 and
(1/2) E V_e (dL / L)^2, in m^3/Pa and m/N. XPBD's update as for cloth:
dlambda = (-C - alpha~ lambda) / (sum_i w_i |grad_i C|^2 + alpha~), alpha~ = alpha / dt^2, with the
constraints coloured so that each colour is one parallel launch.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from raf.solvers.pbd_particles import project_distance

wp.set_module_options({"enable_backward": False})  # RAF never differentiates: no adjoints to compile


@wp.kernel
def _tet_edges(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), edges: wp.array(dtype=wp.vec2i),
               rest: wp.array(dtype=float), compliance: wp.array(dtype=float), lam: wp.array(dtype=float),
               inv_dt2: float, idx: wp.array(dtype=int)):
    k = idx[wp.tid()]
    project_distance(p, w, edges[k], rest[k], lam, k, compliance[k] * inv_dt2)


@wp.kernel
def _tet_volume(p: wp.array(dtype=wp.vec3), w: wp.array(dtype=float), tets: wp.array(dtype=wp.vec4i),
                rest: wp.array(dtype=float), compliance: wp.array(dtype=float), lam: wp.array(dtype=float),
                inv_dt2: float, idx: wp.array(dtype=int)):
    k = idx[wp.tid()]
    t = tets[k]
    x0 = p[t[0]]
    a = p[t[1]] - x0
    b = p[t[2]] - x0
    c = p[t[3]] - x0
    g1 = wp.cross(b, c) / 6.0
    g2 = wp.cross(c, a) / 6.0
    g3 = wp.cross(a, b) / 6.0
    g0 = -(g1 + g2 + g3)
    cv = wp.dot(wp.cross(a, b), c) / 6.0 - rest[k]
    den = (w[t[0]] * wp.dot(g0, g0) + w[t[1]] * wp.dot(g1, g1) + w[t[2]] * wp.dot(g2, g2)
           + w[t[3]] * wp.dot(g3, g3))
    alpha = compliance[k] * inv_dt2
    if den + alpha < 1.0e-30:
        return
    dl = (-cv - alpha * lam[k]) / (den + alpha)
    lam[k] = lam[k] + dl
    p[t[0]] = p[t[0]] + w[t[0]] * dl * g0
    p[t[1]] = p[t[1]] + w[t[1]] * dl * g1
    p[t[2]] = p[t[2]] + w[t[2]] * dl * g2
    p[t[3]] = p[t[3]] + w[t[3]] * dl * g3


def tet_edges(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unique edges (E,2) of (T,4) tetrahedra, and for each of the 6 T corner pairs (pair by
    pair, each over all tetrahedra) the edge it is."""
    pairs = np.concatenate([tets[:, [a, b]] for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))])
    edges, of_pair = np.unique(np.sort(pairs, axis=1), axis=0, return_inverse=True)
    return edges.astype(np.int32), of_pair.ravel()


class SoftTets:
    """The tetrahedra of the PBD solver's soft bodies: their volume and edge constraints, with
    per-constraint compliances from each tetrahedron's Young's modulus and Poisson ratio."""

    def __init__(self, x: np.ndarray, tets: np.ndarray, youngs: np.ndarray, poisson: np.ndarray, device: str,
                 colour):
        """``x`` the solver's particles (N,3), ``tets`` (T,4) indices into them, ``youngs`` and
        ``poisson`` per tetrahedron; ``colour`` the solver's constraint colouring."""
        from raf.abstraction.tetrahedra import signed_volume

        dev = device
        self.device = dev
        x = np.asarray(x, np.float64)
        tets = np.asarray(tets, np.int32)
        v0 = signed_volume(x[tets])
        bulk = youngs / (3.0 * (1.0 - 2.0 * poisson))
        edges, of_pair = tet_edges(tets)
        rest_len = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
        # E V_e: each tetrahedron's Young's modulus times its volume, shared among its 6 edges
        ev_e = np.zeros(len(edges))
        np.add.at(ev_e, of_pair, np.tile(youngs * v0 / 6.0, 6))
        f32 = lambda a: np.ascontiguousarray(a, np.float32)
        self.tets_np, self.edges_np, self.rest_volume_np = tets, edges, v0
        self.tets = wp.array(tets, dtype=wp.vec4i, device=dev)
        self.rest_volume = wp.array(f32(v0), dtype=float, device=dev)
        self.volume_compliance = wp.array(f32(v0 / bulk), dtype=float, device=dev)
        self.edges = wp.array(edges, dtype=wp.vec2i, device=dev)
        self.rest_length = wp.array(f32(rest_len), dtype=float, device=dev)
        self.edge_compliance = wp.array(f32(rest_len**2 / ev_e), dtype=float, device=dev)
        self.lam_v = wp.zeros(len(tets), dtype=float, device=dev)
        self.lam_e = wp.zeros(len(edges), dtype=float, device=dev)
        self.v_colours = [wp.array(c, dtype=int, device=dev) for c in colour(tets, len(x))]
        self.e_colours = [wp.array(c, dtype=int, device=dev) for c in colour(edges, len(x))]

    def begin(self) -> None:
        """A new substep: the multipliers start at zero (XPBD)."""
        self.lam_v.zero_()
        self.lam_e.zero_()

    def project(self, p, w, dt: float) -> None:
        """One iteration over every colour of edges, then of volumes."""
        inv_dt2 = 1.0 / (dt * dt)
        for c in self.e_colours:
            wp.launch(_tet_edges, dim=len(c), inputs=[p, w, self.edges, self.rest_length, self.edge_compliance,
                                                      self.lam_e, inv_dt2, c], device=self.device)
        for c in self.v_colours:
            wp.launch(_tet_volume, dim=len(c), inputs=[p, w, self.tets, self.rest_volume, self.volume_compliance,
                                                       self.lam_v, inv_dt2, c], device=self.device)

    def volumes(self, x: np.ndarray) -> np.ndarray:
        """Each tetrahedron's volume at positions ``x`` (host, float64)."""
        from raf.abstraction.tetrahedra import signed_volume

        return signed_volume(np.asarray(x, np.float64)[self.tets_np])
