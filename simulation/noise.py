"""Bounded, zero-mean, seeded measurement noise zeta~ (eq. (car_model), `ass:bound`), identical in C and numpy.

The noise is counter based: sample k, link j, channel c gets

    zeta = zeta_bar[c] * (2 U - 1),   U = splitmix64(seed_key + index * golden) / 2^64 on 53 bits,
    index = ((k // hold) * n_links + j) * 4 + c

so it is a pure function of (seed, k, j, c).  The C driver evaluates the same integer arithmetic, so the
compiled loop, the numpy loop and the imitated world of the stealthy scenario all see bit-identical
noise without storing N x 600 000 x 4 numbers.  Each value is uniform on [-zeta_bar, zeta_bar)
(zero mean, bounded by zeta_bar as `ass:bound` needs).  ``hold`` samples share one value (a sensor that
refreshes every ``hold * dt`` seconds); the default 1 draws a new value every sample.

The V2V packet loss is counter based the same way, on a key of its own (:func:`loss_key`): message m of
link j is lost if ``splitmix64(loss_key + (m * n_links + j) * golden) / 2^64 < loss`` (:func:`loss_draws`;
sim_common.h's sim_loss_draw), so the loss sequence is a pure function of (seed, m, j) and independent of
the noise.
"""

from __future__ import annotations

import numpy as np

from platoon_smo.common.errors import ParameterError

__all__ = ["noise_block", "seed_key", "splitmix64", "loss_key", "loss_draws", "GOLDEN", "MASK64", "LOSS_SALT"]

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def seed_key(seed: int) -> int:
    """The 64-bit key of a seed (splitmix64 of the seed, so nearby seeds give unrelated streams)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"the noise seed must be an integer >= 0; got {seed!r}")
    return int(splitmix64(np.array([int(seed) & MASK64], dtype=np.uint64))[0])


def splitmix64(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic), a new array: the one implementation in
    Python (sim_common.h's sim_mix is the C one; the campaign's run seeds use it too)."""
    z = z.copy()
    z ^= z >> np.uint64(30)
    z *= np.uint64(0xBF58476D1CE4E5B9)
    z ^= z >> np.uint64(27)
    z *= np.uint64(0x94D049BB133111EB)
    z ^= z >> np.uint64(31)
    return z


def noise_block(seed: int, k0: int, k1: int, n_links: int, zeta_bar, hold: int = 1) -> np.ndarray:
    """zeta~ for samples k0 <= k < k1 of every link, shape (k1 - k0, n_links, 4), in y~ order.

    Parameters
    ----------
    seed : noise seed (>= 0)
    k0, k1 : sample range
    n_links : number of observed links (N - 1)
    zeta_bar : (4,) bound per channel of y~
    hold : samples per noise value (>= 1)
    """
    zb = np.asarray(zeta_bar, dtype=float)
    if zb.shape != (4,) or not np.all(np.isfinite(zb)) or np.any(zb < 0):
        raise ParameterError(f"zeta_bar must be 4 finite numbers >= 0; got {zeta_bar!r}")
    if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
        raise ParameterError(f"the noise hold must be an integer number of samples >= 1; got {hold!r}")
    key = np.uint64(seed_key(seed))
    k = (np.arange(k0, k1, dtype=np.uint64) // np.uint64(hold))[:, None, None]
    j = np.arange(n_links, dtype=np.uint64)[None, :, None]
    c = np.arange(4, dtype=np.uint64)[None, None, :]
    idx = (k * np.uint64(n_links) + j) * np.uint64(4) + c
    with np.errstate(over="ignore"):
        z = splitmix64(key + idx * np.uint64(GOLDEN))
    u = (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
    return zb * (2.0 * u - 1.0)


#: what :func:`loss_key` mixes into the noise key, so that the loss draws are a stream of their own
LOSS_SALT = 0x10557A11C0FFEE01


def loss_key(seed: int) -> int:
    """The 64-bit key of the V2V loss draws of a seed: splitmix64(seed_key(seed) ^ LOSS_SALT)."""
    z = np.array([seed_key(seed) ^ LOSS_SALT], dtype=np.uint64)
    return int(splitmix64(z)[0])


def loss_draws(seed: int, m0: int, m1: int, n_links: int) -> np.ndarray:
    """(m1 - m0, n_links) uniform draws in [0, 1) of messages m0 <= m < m1 of every link (53 bits); a message
    is lost if its draw is below the loss probability (the loops never lose message 0)."""
    key = np.uint64(loss_key(seed))
    m = np.arange(m0, m1, dtype=np.uint64)[:, None]
    j = np.arange(n_links, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        z = splitmix64(key + (m * np.uint64(n_links) + j) * np.uint64(GOLDEN))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
