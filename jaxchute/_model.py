r"""Pure physics of the kinetic-hydrodynamic chute-flow model.

Reduced units: lengths in grain diameters d, temperature $t = T/(m g d)$, pressure and shear
stress in $\rho_c g d$, velocity in $\sqrt{g d}$. With $\phi = p/(p+t)$, $\alpha = 1-\phi$,

$$\frac{dp}{dz} = -\cos\theta\,\frac{p}{p+t},\qquad
\frac{d}{dz}\Big[\frac{p+t}{\sqrt t}\frac{dt}{dz}\Big] + \frac{a\,\sigma^2}{g(\phi)\sqrt t}
- b\,p\sqrt t = 0,\qquad \sigma = \tan\theta\,(p - z_0\cos\theta),$$

$g = (\alpha^{\beta-1} + \alpha_0^{\beta-1})\,\alpha^{-\beta}/(1 + \alpha_0^{\beta-1})$, with
$dt/dz = 0$ at $z = 0, H$ and $p(H) = z_0\cos\theta$. (The paper prints $t/(p+t)$ in the
momentum equation; `Params(momentum="printed")` keeps that form for comparison only.)

The integrated state is $(p, w, q)$ with $w = \sqrt t$ and the heat flux
$q = \frac{p+t}{\sqrt t}\frac{dt}{dz} = 2(p+t)\,\frac{dw}{dz}$:

$$w' = \frac{q}{2(p+t)},\qquad q' = -\frac{a\sigma^2}{g\sqrt t} + b\,p\,w .$$

In these variables the vector field is regular at $w = 0$: $1/(g\sqrt t)$ behaves like
$w^{2\beta-1}$, so a trajectory that reaches $t = 0$ inside the layer does so at a finite depth
with a finite flux, which the shooting code detects with an event (the integration stops at
the end of that step).
"""

import jax.numpy as jnp


def density(p, t):
    """Reduced density phi = rho/rho_c = p/(p+t), from the equation of state."""
    return p / (p + t)


def free_volume_ratio(alpha, params):
    """alpha**(beta-1)/(alpha**(beta-1) + alpha0**(beta-1)): the factor that switches the
    viscosity from Enskog (alpha >> alpha0) to anomalous (alpha << alpha0). Written so that it
    is finite (-> 0) as alpha -> 0 for beta > 1 and equal to 1/2 for beta = 1."""
    e = params.beta - 1.0
    num = jnp.power(alpha, e)
    return num / (num + jnp.power(params.alpha0, e))


def viscosity_shape(alpha, params):
    """g(phi) of the paper, as a function of alpha = 1 - phi (for reporting; the vector field
    uses the regular form of 1/(g sqrt t))."""
    e = params.beta - 1.0
    return (
        (jnp.power(alpha, e) + jnp.power(params.alpha0, e))
        * jnp.power(alpha, -params.beta)
        / (1.0 + jnp.power(params.alpha0, e))
    )


def inv_g_over_w(p, w, params):
    """1/(g(phi) sqrt t) divided by w = sqrt t, regular at w = 0:
    1/(g w) = (1 + alpha0**(beta-1)) * alpha/w * ratio(alpha), alpha/w = w/(p + w^2)."""
    t = w * w
    alpha = t / (p + t)
    return (
        (1.0 + jnp.power(params.alpha0, params.beta - 1.0))
        * free_volume_ratio(alpha, params)
        / (p + t)
    )


def top_pressure(theta, params):
    """p0 = z0 cos(theta): the pressure at the hydrodynamic top boundary z = H."""
    return params.z0 * jnp.cos(theta)


def shear_stress(p, theta, params):
    """sigma = tan(theta) (p - p0): zero at the free top."""
    return jnp.tan(theta) * (p - top_pressure(theta, params))


def pressure_slope(p, t, theta, params):
    """dp/dz from the normal momentum balance (eq. 1a), consistent or as printed."""
    weight = t if params.momentum == "printed" else p
    return -jnp.cos(theta) * weight / (p + t)


def bulk_heating_ratio(alpha, params):
    """h(alpha) = (1 - alpha)/(alpha g(alpha)): the local balance a sigma^2/(g sqrt t) =
    b p sqrt t reads (a/b) tan(theta)^2 h(alpha) = 1 far below the top without conduction."""
    return (1.0 - alpha) / (alpha * viscosity_shape(alpha, params))


def vector_field(p, w_hat, q_hat, w_scale, theta, params):
    """d(p, w/w_scale, q/w_scale, v)/dz of the steady equations.

    The temperature variables are scaled by the top value w_scale = sqrt(t(H)) so that
    their size is O(1) whatever t(H) is (the scan covers 1e-10 to 1e3); v is unscaled.
    """
    w = w_hat * w_scale
    t = w * w
    sigma = shear_stress(p, theta, params)
    kernel = inv_g_over_w(p, w, params)  # 1/(g sqrt t) = kernel * w
    dp = pressure_slope(p, t, theta, params)
    dw_hat = q_hat / (2.0 * (p + t))
    dq_hat = (-params.a * sigma**2 * kernel + params.b * p) * w_hat
    dv = params.k * sigma * kernel * w
    return dp, dw_hat, dq_hat, dv
