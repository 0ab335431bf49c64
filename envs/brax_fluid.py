"""A shim for Brax's fluid forces (used by its Swimmer, generalized backend only).

``brax.fluid.force`` calls ``jnp.clip(x, a_min=...)``, which current JAX no longer
accepts. ``install()`` replaces that one function with the same computation written
with ``jnp.maximum``; Brax's pipelines call it through the module attribute, so nothing
else changes. It is installed only when a fluid env is made.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_installed = False


def _force(sys, x, xd, mass, inertia, root_com=None):
    """Brax's box-model fluid force (viscosity and density drag), as in ``brax.fluid``."""
    from brax import fluid
    from brax.base import Transform

    # velocity at each link's centre of mass, in the link's inertia frame
    x_i = x.vmap().do(sys.link.inertia.transform)
    offset = x_i.pos - x.pos if root_com is None else x_i.pos - root_com
    xd_i = x_i.replace(pos=offset).vmap().do(xd)
    # the equivalent inertia box of each link
    diag_inertia = jax.vmap(jnp.diag)(inertia)
    diag_inertia_v = jnp.repeat(diag_inertia, 3, axis=-2).reshape((-1, 3, 3))
    diag_inertia_v *= jnp.ones((3, 3)) - 2 * jnp.eye(3)
    box = 6.0 * jnp.maximum(jnp.sum(diag_inertia_v, axis=-1), 1e-12)
    box = jnp.sqrt(box / mass[:, None])
    frc = fluid._box_viscosity(box, xd_i, sys.viscosity)
    frc += fluid._box_density(box, xd_i, sys.density)
    return Transform.create(rot=x_i.rot).vmap().do(frc)


def install() -> None:
    global _installed
    if _installed:
        return
    from brax import fluid

    fluid.force = _force
    _installed = True
