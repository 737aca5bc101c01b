"""The line-of-sight air-to-ground channel, eqs. (1)–(4) of the paper, as array functions.

All arguments broadcast (numpy): ``d`` is the horizontal GN–UAV distance in metres, ``d2`` its
square (m²).

    L(d)   = (d² + H_v²)^(Γ/2)                          (1) path loss
    G_V(d) = H_v / √(d² + H_v²)                          (2) UAV antenna gain (sin of elevation)
    SNR    = P/σ² · G_V(d) / L(d) = P/σ² · H_v · (d² + H_v²)^(−(1+Γ)/2)      (3)
    Rate   = log2(1 + SNR)                                (4) bits/s/Hz, = data per slot

The core evaluates eqs. (3)–(4) every slot as ``rate_at(d2, *snr_terms(...))``: the task's
constants are combined once (:func:`snr_terms`), the squared distance is never square-rooted.
:func:`snr` and :func:`rate` are the same computation from a distance, in the same order of
float operations, so they give the core's numbers bit for bit in the same dtype.
"""

from __future__ import annotations

import numpy as np


def path_loss(d, altitude=10.0, path_loss_exponent=4.0):
    """Eq. (1): L(d) = (d² + H_v²)^(Γ/2)."""
    d = np.asarray(d)
    return (d * d + altitude * altitude) ** (path_loss_exponent / 2)


def antenna_gain(d, altitude=10.0):
    """Eq. (2): G_V(d) = sin ω = H_v / √(d² + H_v²)."""
    d = np.asarray(d)
    return altitude / np.sqrt(d * d + altitude * altitude)


def snr_terms(tx_power=0.1, noise_power=1e-6, path_loss_exponent=4.0, altitude=10.0):
    """The task's constants of eq. (3) as ``(k, h2, e)``, so that SNR = k · (d² + h2)^e:
    ``k = P/σ² · H_v``, ``h2 = H_v²`` (m²), ``e = −(1 + Γ)/2``."""
    return (tx_power / noise_power * altitude, altitude * altitude,
            -(1.0 + path_loss_exponent) / 2)


def snr_at(d2, k, h2, e):
    """Eq. (3) at squared distance ``d2`` (m²) from the terms of :func:`snr_terms`."""
    return k * (d2 + h2) ** e


def rate_at(d2, k, h2, e):
    """Eq. (4) at squared distance ``d2`` (m²): log2(1 + SNR), in the dtype of ``d2`` and the
    terms (the 1 is a Python float, so float32 arrays stay float32)."""
    return np.log2(1.0 + snr_at(d2, k, h2, e))


def snr(d, tx_power=0.1, noise_power=1e-6, path_loss_exponent=4.0, altitude=10.0):
    """Eq. (3): SNR = P/σ² · H_v · (d² + H_v²)^(−(1+Γ)/2)."""
    d = np.asarray(d)
    return snr_at(d * d, *snr_terms(tx_power, noise_power, path_loss_exponent, altitude))


def rate(d, tx_power=0.1, noise_power=1e-6, path_loss_exponent=4.0, altitude=10.0):
    """Eq. (4): Rate = log2(1 + SNR), the data a connected GN delivers in one slot."""
    return np.log2(1.0 + snr(d, tx_power, noise_power, path_loss_exponent, altitude))
