"""The line-of-sight air-to-ground channel, eqs. (1)–(4) of the paper, as array functions.

All arguments broadcast (numpy): ``d`` is the horizontal GN–UAV distance in metres.

    L(d)   = (d² + H_v²)^(Γ/2)                          (1) path loss
    G_V(d) = H_v / √(d² + H_v²)                          (2) UAV antenna gain (sin of elevation)
    SNR    = P/σ² · G_V(d) / L(d) = P/σ² · H_v · (d² + H_v²)^(−(1+Γ)/2)      (3)
    Rate   = log2(1 + SNR)                                (4) bits/s/Hz, = data per slot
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


def snr(d, tx_power=0.1, noise_power=1e-6, path_loss_exponent=4.0, altitude=10.0):
    """Eq. (3): SNR = P/σ² · H_v · (d² + H_v²)^(−(1+Γ)/2)."""
    d = np.asarray(d)
    return (tx_power / noise_power) * altitude * (d * d + altitude * altitude) ** (
        -(1.0 + path_loss_exponent) / 2)


def rate(d, tx_power=0.1, noise_power=1e-6, path_loss_exponent=4.0, altitude=10.0):
    """Eq. (4): Rate = log2(1 + SNR), the data a connected GN delivers in one slot."""
    return np.log2(1.0 + snr(d, tx_power, noise_power, path_loss_exponent, altitude))
