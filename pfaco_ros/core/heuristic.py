"""Reference (numpy) forms of the transition rule, eqs. (1)-(2) and (7)-(9).

The colony kernel computes the same quantities inline for speed; these
functions state the equations plainly and are what the tests compare the
kernel against.
"""

from __future__ import annotations

import numpy as np


def field_weight(cos_theta: np.ndarray, K: float, contrast: float = 1.0) -> np.ndarray:
    """Eq. (8): q = K·exp(cos θ), with the decay applied to the exponent's contrast."""
    return K * np.exp(np.asarray(cos_theta, float) * contrast)


def pfaco_heuristic(d: np.ndarray, L: np.ndarray, cos_theta: np.ndarray, K: float,
                    contrast: float = 1.0) -> np.ndarray:
    """Eq. (9): η_ij = [1 − (d_ij + L_jg) / Σ_s (d_is + L_sg)]·q over the allowed candidates.

    Parameters
    ----------
    d : ndarray, shape (C,)
        Step lengths d_ij [m].
    L : ndarray, shape (C,)
        Distances from each candidate to the goal, L_jg [m].
    cos_theta : ndarray, shape (C,)
        Cosine of the angle between each move and the resultant force (eq. 7).
    """
    total = np.asarray(d, float) + np.asarray(L, float)
    return (1.0 - total / total.sum()) * field_weight(cos_theta, K, contrast)


def transition_weights(tau: np.ndarray, eta: np.ndarray, alpha: float,
                       beta: float) -> np.ndarray:
    """Return the product [τ_ij]^α [η_ij]^β of eqs. (1)-(2)."""
    return np.asarray(tau, float) ** alpha * np.asarray(eta, float) ** beta


def transition_probabilities(weights: np.ndarray) -> np.ndarray:
    """Eq. (2): the roulette-wheel probabilities of the allowed candidates."""
    w = np.asarray(weights, float)
    return w / w.sum()
