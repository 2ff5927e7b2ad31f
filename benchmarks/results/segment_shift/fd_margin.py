"""The margins of the slow test `test_thick_fold_jacobian_matches_differences_of_the_exact_
system` (|J - FD| / scale against its bound 1e-8, per column and per input) and the exact
extended residual's roughness in H (second differences at steps of 1e-9 relative), at one
checkout: `PYTHONPATH=CHECKOUT python fd_margin.py [--stencils]` (fd_margin.log). The probe
behind docs/benchmarks.md's "Segments shifted, not scaled". With `--stencils`, the margins
at four stencils instead (central at 1e-6, the test's; fourth-order at 1e-4, 1e-3 and 3e-3
relative; fd_stencils.log): finer stencils do not tighten the parameters' columns, since
the adaptive solver's steps move with the inputs while the Jacobian is the discrete map's
along fixed steps. Not a test."""

import sys

import equinox as eqx
import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _multiple_shooting as ms  # noqa: E402
from jaxchute import _thick_fold as tf  # noqa: E402

paper = jc.Params()
H, th, options = 60.0, np.deg2rad(22.0), jc.Options()
u = ms.nodes_from_top(0.43583610760217545, H, th, paper, options)
m = u.shape[0]
v = np.concatenate([[1.0], np.random.default_rng(0).normal(size=m - 1)])
w = jnp.concatenate([u, jnp.asarray(v), jnp.array([th])])


@jax.jit
def in_every_input(w):
    quad, _ = tf._expansion(w, H, paper, options, every_input=True)

    def extended(H_, p_):
        return tf._extended(w, H_, p_, options, quad)

    J = tf.extended_jacobian(w, H, paper, options, quad)
    return J, jax.jacfwd(extended, (0, 1))(H, paper)


J, (dH, dp) = in_every_input(w)
exact = jax.jit(lambda w, H_, p_: tf._exact_extended(w, H_, p_, options))


def ratio(got, fd):
    return float(jnp.max(jnp.abs(got - fd)) / jnp.max(jnp.abs(fd)))


def d1(f, x0, h, order):
    """Central differences, second order (the test's) or fourth."""
    if order == 2:
        return (f(x0 + h) - f(x0 - h)) / (2 * h)
    return (8 * (f(x0 + h) - f(x0 - h)) - (f(x0 + 2 * h) - f(x0 - 2 * h))) / (12 * h)


def margins(rel, order):
    """|J - FD| / scale per tested column of w and per input, at steps of `rel`."""
    out = {}
    for c in (0, 1, 2, 3, 95, m - 1, m, m + 4, 2 * m - 1, 2 * m):
        h = rel * max(1.0, abs(float(w[c])))
        fd = d1(lambda x: exact(w.at[c].set(x), H, paper), float(w[c]), h, order)
        out[f"w{c}"] = ratio(J[:, c], fd)
    for name in ("H", "a", "b", "beta", "alpha0", "z0"):
        x0 = H if name == "H" else float(getattr(paper, name))

        def at(x, name=name):
            if name == "H":
                return exact(w, x, paper)
            return exact(w, H, eqx.tree_at(lambda q: getattr(q, name), paper, x))

        fd = d1(at, x0, rel * abs(x0), order)
        out[name] = ratio(dH if name == "H" else getattr(dp, name), fd)
    return out


if "--stencils" in sys.argv:
    for rel, order in ((1e-6, 2), (1e-4, 4), (1e-3, 4), (3e-3, 4)):
        out = margins(rel, order)
        print(rel, order, max(out.values()), {k: f"{x:.1e}" for k, x in out.items()})
    sys.exit()
out = margins(1e-6, 2)
r = [np.asarray(exact(w, H * (1 + k * 1e-9), paper)) for k in range(-3, 4)]
scale = np.max(np.abs(r[3]))
out["rough_H"] = max(np.max(np.abs(r[i - 1] - 2 * r[i] + r[i + 1])) / scale for i in range(1, 6))
print({k: f"{x:.2e}" for k, x in out.items()})
