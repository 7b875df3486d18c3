"""MPM constitutive models: each one a class that owns its Kirchhoff stress (and, if plastic, its
return mapping) as a ``wp.func``. The MPM kernel factory (raf/solvers/mpm.py) composes the models
a scene uses into its kernels, so a scene with one model compiles no branch for the others.

  fixed_corotated  psi = mu |F - R|^2 + lam/2 (J - 1)^2,        R = polar(F)  (Stomakhin et al. 2012)
                   tau = 2 mu (F - R) F^T + lam (J - 1) J I
  neo_hookean      psi = mu/2 (tr(F^T F) - 3) - mu ln J + lam/2 (ln J)^2
                   tau = mu (F F^T - I) + lam ln(J) I
  von_mises        StVK-Hencky elasticity on e = ln(Sigma) of F = U Sigma V^T,
                   psi = mu |e|^2 + lam/2 tr(e)^2,  tau = U diag(2 mu e + lam tr(e)) U^T,
                   and a radial return of the Hencky strain's deviator onto |e_dev| = yield / (2 mu)
                   after each G2P (Klar et al. 2016)
psi is the stored energy per unit rest volume (J/m^3), tau = (d psi / dF) F^T the Kirchhoff stress.

Adding a model: a class here with a new ``id``, its name in raf/kinds.py (a ``MaterialModel``
listed in ``MODELS_OF[SolverName.MPM]``), its equations in docs/solvers/mpm.md and a test against an analytic stress or wave speed.
"""

from __future__ import annotations

from typing import ClassVar

import warp as wp

from raf.kinds import MaterialModel

wp.set_module_options({"enable_backward": False})


@wp.func
def polar_svd(f: wp.mat33):
    u = wp.mat33()
    s = wp.vec3()
    v = wp.mat33()
    wp.svd3(f, u, s, v)
    return u, s, v


@wp.func
def _fixed_corotated(f: wp.mat33, mu: float, lam: float) -> wp.mat33:
    j = wp.determinant(f)
    u, s, v = polar_svd(f)
    r = u * wp.transpose(v)
    return 2.0 * mu * (f - r) * wp.transpose(f) + lam * (j - 1.0) * j * wp.identity(n=3, dtype=float)


@wp.func
def _neo_hookean(f: wp.mat33, mu: float, lam: float) -> wp.mat33:
    j = wp.determinant(f)
    eye = wp.identity(n=3, dtype=float)
    return mu * (f * wp.transpose(f) - eye) + lam * wp.log(wp.max(j, 1.0e-6)) * eye


@wp.func
def _hencky(f: wp.mat33, mu: float, lam: float) -> wp.mat33:
    u, s, v = polar_svd(f)
    e = wp.vec3(wp.log(wp.max(s[0], 1.0e-6)), wp.log(wp.max(s[1], 1.0e-6)), wp.log(wp.max(s[2], 1.0e-6)))
    tr = e[0] + e[1] + e[2]
    t = 2.0 * mu * e + lam * tr * wp.vec3(1.0)
    return u * wp.diag(t) * wp.transpose(u)


@wp.func
def _von_mises_return(fe: wp.mat33, mu: float, yield_stress: float) -> wp.mat33:
    # project the Hencky strain's deviatoric part back onto the yield surface |tau_dev| = yield
    # (radial return, in the SVD frame)
    u, s, vv = polar_svd(fe)
    e = wp.vec3(wp.log(wp.max(s[0], 1.0e-6)), wp.log(wp.max(s[1], 1.0e-6)), wp.log(wp.max(s[2], 1.0e-6)))
    tr = (e[0] + e[1] + e[2]) / 3.0
    dev = e - wp.vec3(tr)
    dn = wp.length(dev)
    dgamma = dn - yield_stress / (2.0 * mu)
    out = fe
    if dgamma > 0.0 and dn > 1.0e-12:
        e = e - (dgamma / dn) * dev
        out = u * wp.diag(wp.vec3(wp.exp(e[0]), wp.exp(e[1]), wp.exp(e[2]))) * wp.transpose(vv)
    return out


@wp.func
def _fixed_corotated_energy(f: wp.mat33, mu: float, lam: float) -> float:
    u, s, v = polar_svd(f)
    d = f - u * wp.transpose(v)
    j = wp.determinant(f)
    return mu * wp.ddot(d, d) + 0.5 * lam * (j - 1.0) * (j - 1.0)


@wp.func
def _neo_hookean_energy(f: wp.mat33, mu: float, lam: float) -> float:
    lj = wp.log(wp.max(wp.determinant(f), 1.0e-6))
    return 0.5 * mu * (wp.ddot(f, f) - 3.0) - mu * lj + 0.5 * lam * lj * lj


@wp.func
def _hencky_energy(f: wp.mat33, mu: float, lam: float) -> float:
    u, s, v = polar_svd(f)
    e = wp.vec3(wp.log(wp.max(s[0], 1.0e-6)), wp.log(wp.max(s[1], 1.0e-6)), wp.log(wp.max(s[2], 1.0e-6)))
    tr = e[0] + e[1] + e[2]
    return mu * wp.dot(e, e) + 0.5 * lam * tr * tr


class MPMMaterial:
    """One constitutive model: its name in configs, its id in the kernels' per-particle model
    array, its stress tau(F, mu, lam) and, for a plastic model, its return mapping
    F_e <- Z(F_e, mu, yield_stress) after G2P."""

    name: ClassVar[MaterialModel]
    id: ClassVar[int]
    stress: ClassVar = None
    energy: ClassVar = None  # psi(F, mu, lam), J per m^3 of rest volume
    return_mapping: ClassVar = None

    @classmethod
    def plastic(cls) -> bool:
        return cls.return_mapping is not None


class FixedCorotated(MPMMaterial):
    name, id, stress, energy = MaterialModel.FIXED_COROTATED, 0, _fixed_corotated, _fixed_corotated_energy


class NeoHookean(MPMMaterial):
    name, id, stress, energy = MaterialModel.NEO_HOOKEAN, 1, _neo_hookean, _neo_hookean_energy


class VonMises(MPMMaterial):
    name, id, stress, energy, return_mapping = MaterialModel.VON_MISES, 2, _hencky, _hencky_energy, _von_mises_return


MATERIALS = {m.name: m for m in (FixedCorotated, NeoHookean, VonMises)}


def _by_model(models: list, law):
    """``law(material)`` (a wp.func of (F, mu, lam)) dispatched on the particle's model id over the
    given material classes: with one model its law and no branch; with several, a branch on the
    id, composed at kernel build. Either way the function takes (F, mu, lam, model)."""
    head = models[0]
    if len(models) == 1:

        @wp.func
        def only(f: wp.mat33, mu: float, lam: float, model: int):
            return wp.static(law(head))(f, mu, lam)

        return only
    rest = _by_model(models[1:], law)

    @wp.func
    def either(f: wp.mat33, mu: float, lam: float, model: int):
        if model == wp.static(head.id):
            return wp.static(law(head))(f, mu, lam)
        return wp.static(rest)(f, mu, lam, model)

    return either


def stress_of(models: list):
    """tau(F, mu, lam, model) over the given material classes."""
    return _by_model(models, lambda m: m.stress)


def energy_of(models: list):
    """psi(F, mu, lam, model) over the given material classes."""
    return _by_model(models, lambda m: m.energy)


def return_mapping_of(models: list, single: bool):
    """F_e <- Z(F_e, mu, yield_stress, model) over the plastic classes among ``models`` (at least
    one); ``single``: the scene has one model in all, so no branch on the id."""
    plastic = [m for m in models if m.plastic()]
    head = plastic[0]
    if len(plastic) == 1:

        @wp.func
        def last(fe: wp.mat33, mu: float, yield_stress: float, model: int) -> wp.mat33:
            out = fe
            if wp.static(single) or model == wp.static(head.id):
                out = wp.static(head.return_mapping)(fe, mu, yield_stress)
            return out

        return last
    rest = return_mapping_of(plastic[1:], False)

    @wp.func
    def either(fe: wp.mat33, mu: float, yield_stress: float, model: int) -> wp.mat33:
        out = fe
        if model == wp.static(head.id):
            out = wp.static(head.return_mapping)(fe, mu, yield_stress)
        else:
            out = wp.static(rest)(fe, mu, yield_stress, model)
        return out

    return either
