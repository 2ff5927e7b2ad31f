"""Central differences of the plain (concrete) calls: the tests' reference for derivatives."""

import numpy as np


def central_difference(f, x, i, rel):
    """d f(*x) / d x[i] by a central difference of step rel * x[i] (numpy)."""
    h = rel * x[i]
    up, down = list(x), list(x)
    up[i], down[i] = x[i] + h, x[i] - h
    return (np.asarray(f(*up)) - np.asarray(f(*down))) / (2 * h)
