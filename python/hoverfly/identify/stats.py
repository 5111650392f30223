"""Estimates with uncertainties: the Estimate record, block bootstrap, filters shared by the fits."""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, List, Optional, Sequence

import numpy as np


class IdentifyError(ValueError):
    """A log or mocap file that cannot be identified from (one line: the file and why)."""


@dataclasses.dataclass
class Estimate:
    """One identified quantity. value/sigma: floats or lists (per axis / module); sigma is one
    standard error (block bootstrap unless ``method`` says otherwise); ``plant`` names the
    hfsim_params_t field (or description key) it maps to, ``truth_key`` the key the twin proof
    compares it with."""
    name: str
    value: object
    sigma: object
    unit: str
    method: str
    group: str
    detail: str = ""

    def as_dict(self) -> dict:
        def one(v):
            v = float(v)
            return v if np.isfinite(v) else None   # JSON has no NaN

        def f(x):
            if isinstance(x, np.ndarray):
                return [one(v) for v in x.reshape(-1)]
            if isinstance(x, (list, tuple)):
                return [one(v) for v in x]
            return one(x) if x is not None else None
        return {"name": self.name, "value": f(self.value), "sigma": f(self.sigma), "unit": self.unit,
                "method": self.method, "group": self.group, "detail": self.detail}


@dataclasses.dataclass
class NotIdentified:
    name: str
    group: str
    reason: str

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def blocks(idx: np.ndarray, rate_hz: float, block_s: float) -> List[np.ndarray]:
    """Split sorted row indices into contiguous blocks of about block_s (gaps start a new block)."""
    idx = np.asarray(idx)
    if idx.size == 0:
        return []
    n = max(1, int(round(block_s * rate_hz)))
    out, cur = [], [idx[0]]
    for a, b in zip(idx[:-1], idx[1:]):
        if b != a + 1 or len(cur) >= n:
            out.append(np.asarray(cur))
            cur = []
        cur.append(b)
    out.append(np.asarray(cur))
    # a short tail joins its predecessor
    if len(out) > 1 and len(out[-1]) < n // 2:
        out[-2] = np.concatenate([out[-2], out[-1]])
        out.pop()
    return out


def block_bootstrap(fn: Callable[[np.ndarray], np.ndarray], blks: Sequence[np.ndarray], n_boot: int = 200,
                    seed: int = 0) -> tuple:
    """fn(rows) -> vector estimate. Returns (estimate on all rows, bootstrap standard deviation over
    resamples of whole blocks with replacement: keeps the correlation within a block)."""
    allrows = np.concatenate(blks)
    est = np.asarray(fn(allrows), dtype=float)
    rng = np.random.default_rng(seed)
    reps = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(blks), len(blks))
        try:
            reps.append(np.asarray(fn(np.concatenate([blks[i] for i in pick])), dtype=float))
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            continue
    if len(reps) < n_boot // 2:
        return est, np.full_like(est, np.nan)
    return est, np.nanstd(np.stack(reps), axis=0, ddof=1)


def lowpass(x: np.ndarray, fc_hz: float, fs_hz: float) -> np.ndarray:
    """Zero-phase low-pass along axis 0 with the magnitude of a 2nd-order Butterworth run forwards
    and backwards, |H|^2 = 1 / (1 + (f / fc)^4), applied in the frequency domain on the signal
    mirrored at both ends (no phase, no start-up transient); NaN-free input."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    pad = min(n - 1, int(4 * fs_hz / fc_hz))
    xx = np.concatenate([x[pad:0:-1], x, x[-2:-pad - 2:-1]], axis=0) if pad > 0 else x
    f = np.fft.rfftfreq(xx.shape[0], 1.0 / fs_hz)
    H = 1.0 / (1.0 + (f / fc_hz) ** 4)
    X = np.fft.rfft(xx, axis=0)
    X *= H.reshape((-1,) + (1,) * (x.ndim - 1))
    y = np.fft.irfft(X, n=xx.shape[0], axis=0)
    return y[pad:pad + n]


def welch(x: np.ndarray, fs: float, nperseg: int):
    """One-sided PSD along axis 0: Hann segments, 50 % overlap, mean removed per segment."""
    x = np.asarray(x, dtype=float)
    w = np.hanning(nperseg)
    step = nperseg // 2
    segs = [x[i:i + nperseg] for i in range(0, x.shape[0] - nperseg + 1, step)]
    if not segs:
        raise ValueError("welch: signal shorter than one segment")
    P = 0.0
    for s in segs:
        s = s - s.mean(axis=0)
        S = np.fft.rfft(s * w.reshape((-1,) + (1,) * (x.ndim - 1)), axis=0)
        P = P + np.abs(S) ** 2
    P = P / len(segs) / (fs * (w * w).sum())
    P[1:-1] *= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / fs), P


def derivative(x: np.ndarray, dt: float) -> np.ndarray:
    """Central difference along axis 0 (one-sided at the ends)."""
    return np.gradient(np.asarray(x, dtype=float), dt, axis=0)


def delay(x: np.ndarray, delay_s: float, dt: float) -> np.ndarray:
    """x(t - delay_s) on the same grid by linear interpolation (held at the ends)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    src = np.arange(n) - delay_s / dt
    i0 = np.clip(np.floor(src).astype(int), 0, n - 1)
    i1 = np.clip(i0 + 1, 0, n - 1)
    w = np.clip(src - np.floor(src), 0.0, 1.0)
    w = np.where(src < 0, 0.0, np.where(src > n - 1, 0.0, w))
    if x.ndim == 1:
        return (1 - w) * x[i0] + w * x[i1]
    return (1 - w)[:, None] * x[i0] + w[:, None] * x[i1]


def parabola_min(xs: np.ndarray, ys: np.ndarray) -> float:
    """Sub-grid minimum of ys over xs by a parabola through the best point and its neighbours."""
    k = int(np.nanargmin(ys))
    if 0 < k < len(xs) - 1:
        x0, x1, x2 = xs[k - 1], xs[k], xs[k + 1]
        y0, y1, y2 = ys[k - 1], ys[k], ys[k + 1]
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        A = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        B = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
        if A > 0:
            return float(np.clip(-B / (2 * A), x0, x2))
    return float(xs[k])


# group delay of the IMU's 2nd-order Butterworth low-pass at low frequency: sqrt(2) / (2 pi fc)
def butterworth2_delay_s(fc_hz: float) -> float:
    return math.sqrt(2.0) / (2.0 * math.pi * fc_hz) if fc_hz > 0 else 0.0
