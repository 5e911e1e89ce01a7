"""Smoothed pseudo Wigner-Ville distribution (paper Eqs. 12-13), vectorised and chunked in time.

SPWVD(n, f) = sum_tau h(tau) sum_m g(m) z(n + m + tau) z*(n + m - tau) e^{-j 4 pi f tau / fs}
with z the analytic signal, g the time-smoothing window and h the lag window (the kernel
eta(tau/2) eta*(-tau/2) G(nu) of Eq. 13 in discrete form). For every lag tau the product
z(n + tau) z*(n - tau) is a time series; its smoothing by g is a convolution along time, done
with FFTs for all lags at once, and the FFT over the lags gives the frequencies
k fs / (2 n_freq). Nothing loops over time in Python; long traces go in chunks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class TimeFrequency:
    t_s: np.ndarray  # (T,)
    frequency_hz: np.ndarray  # (F,)
    power: np.ndarray  # (T, F), real


def _odd(n):
    n = int(n)
    return n if n % 2 else n + 1


def spwvd(x, rate_hz, *, time_window=None, lag_window=None, n_freq=256, chunk=4096, analytic=True) -> TimeFrequency:
    """x: real or complex samples. time_window / lag_window: odd-length arrays or lengths (Hann
    windows by default: n/40 and n/10 of the trace, capped by n_freq for the lags).
    Returns power at frequencies 0 .. fs/2 (n_freq bins)."""
    z = signal.hilbert(np.asarray(x, float)) if analytic and np.isrealobj(x) else np.asarray(x, complex)
    N = z.size
    if time_window is None or np.isscalar(time_window):
        Lg = _odd(max(3, N // 40) if time_window is None else time_window)
        g = signal.windows.hann(Lg + 2)[1:-1]
    else:
        g = np.asarray(time_window, float)
    if lag_window is None or np.isscalar(lag_window):
        Lh = _odd(min(max(3, N // 10) if lag_window is None else lag_window, 2 * n_freq - 1))
        h = signal.windows.hann(Lh + 2)[1:-1]
    else:
        h = np.asarray(lag_window, float)
    if len(g) % 2 == 0 or len(h) % 2 == 0:
        raise ValueError("time and lag windows must have odd lengths")
    if len(h) > 2 * n_freq - 1:
        raise ValueError(f"lag window of {len(h)} samples needs n_freq >= {(len(h) + 1) // 2}")
    g = g / g.sum()
    mg, tmax = len(g) // 2, len(h) // 2
    taus = np.arange(tmax + 1)
    pad = mg + tmax
    zp = np.concatenate([np.zeros(pad, complex), z, np.zeros(pad, complex)])
    out = np.empty((N, n_freq))
    for a in range(0, N, chunk):
        b = min(N, a + chunk)
        n = np.arange(a - mg, b + mg) + pad  # the rows the smoothing of [a, b) needs
        prod = zp[n[:, None] + taus] * np.conj(zp[n[:, None] - taus])  # (rows, lags)
        R = signal.fftconvolve(prod, g[:, None], mode="valid", axes=0) * h[tmax + taus]  # (b - a, lags)
        K = np.zeros((b - a, n_freq), complex)
        K[:, taus] = R
        K[:, (-taus[1:]) % n_freq] = np.conj(R[:, 1:])  # R(n, -tau) = R(n, tau)*
        out[a:b] = np.fft.fft(K, axis=1).real
    return TimeFrequency(np.arange(N) / rate_hz, np.arange(n_freq) * rate_hz / (2 * n_freq), out)


def wvd(x, rate_hz, n_freq=256, chunk=4096) -> TimeFrequency:
    """Pseudo-WVD without time smoothing and with a flat lag window: the cross-term baseline."""
    return spwvd(x, rate_hz, time_window=np.ones(1), lag_window=np.ones(2 * n_freq - 1), n_freq=n_freq, chunk=chunk)
