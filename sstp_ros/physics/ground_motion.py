"""Ground motions: the Dabaghi & Der Kiureghian (2017) velocity pulse and PEER NGA AT2 records.

The pulse is vectorised over samples (Vp, Tp arrays) so Monte Carlo maps and the protocol share
one definition; its acceleration is the analytic derivative of the velocity, and the D term
makes the pulse's residual displacement zero.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

G = 9.80665  # m/s^2 per g (AT2 files are in g)


@dataclass(frozen=True)
class Pulse:
    vp: np.ndarray  # (n,) peak velocity [m/s]
    tp: np.ndarray  # (n,) period [s]
    gamma_p: float = 2.41
    nu: float = 2.56
    t0: np.ndarray | None = None  # (n,) centre time; default: pulse starts at t = 0

    @classmethod
    def of(cls, vp, tp, gamma_p: float = 2.41, nu: float = 2.56, t0=None) -> Pulse:
        vp, tp = np.atleast_1d(np.asarray(vp, float)), np.atleast_1d(np.asarray(tp, float))
        vp, tp = np.broadcast_arrays(vp, tp)
        t0 = gamma_p * tp / 2 if t0 is None else np.broadcast_to(np.asarray(t0, float), tp.shape)
        return cls(vp.copy(), tp.copy(), gamma_p, nu, np.asarray(t0, float))

    @property
    def d(self) -> np.ndarray:
        """Offset that zeroes the residual displacement."""
        g, nu = self.gamma_p, self.nu
        num = np.sin(nu + g * np.pi) - np.sin(nu - g * np.pi)
        return self.vp * self.tp * num / (4 * np.pi * (1 - g**2))

    def _phase(self, t: np.ndarray):
        tau = np.asarray(t, float)[None, :] - self.t0[:, None]
        tp = self.tp[:, None]
        inside = np.abs(tau) <= self.gamma_p * tp / 2
        return tau, tp, inside

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """(n, len(t)) ground velocity [m/s]."""
        tau, tp, inside = self._phase(t)
        g = self.gamma_p
        p = 0.5 * self.vp[:, None] * np.cos(2 * np.pi * tau / tp + self.nu) - self.d[:, None] / (
            g * tp
        )
        q = 1 + np.cos(2 * np.pi * tau / (g * tp))
        return np.where(inside, p * q, 0.0)

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        """(n, len(t)) ground acceleration [m/s^2], the analytic dv/dt."""
        tau, tp, inside = self._phase(t)
        g, vp, d = self.gamma_p, self.vp[:, None], self.d[:, None]
        arg1, arg2 = 2 * np.pi * tau / tp + self.nu, 2 * np.pi * tau / (g * tp)
        p = 0.5 * vp * np.cos(arg1) - d / (g * tp)
        dp = -0.5 * vp * (2 * np.pi / tp) * np.sin(arg1)
        q, dq = 1 + np.cos(arg2), -(2 * np.pi / (g * tp)) * np.sin(arg2)
        return np.where(inside, dp * q + p * dq, 0.0)


@dataclass(frozen=True)
class Accelerogram:
    """A recorded accelerogram sampled at dt, linearly interpolated, zero after its end."""

    dt: float
    accel: np.ndarray  # [m/s^2]
    name: str = ""

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        times = np.arange(self.accel.size) * self.dt
        return np.interp(np.asarray(t, float), times, self.accel, right=0.0)[None, :]


class AT2FormatError(ValueError):
    """A PEER NGA .AT2 file that cannot be read; the message names the file and the line."""


_NPTS = re.compile(r"NPTS\s*=\s*([0-9]+)", re.IGNORECASE)
_DT = re.compile(r"DT\s*=\s*([0-9.Ee+-]+)", re.IGNORECASE)


def read_at2(path: str | Path, scale: float = 1.0) -> Accelerogram:
    """Read a PEER NGA .AT2 file (4 header lines, NPTS/DT on line 4, values in g)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise AT2FormatError(f"{path}: cannot read ({exc.strerror})") from exc
    if len(lines) < 5:
        raise AT2FormatError(f"{path}: expected 4 header lines and data, got {len(lines)} lines")
    header = lines[3]
    m_n, m_dt = _NPTS.search(header), _DT.search(header)
    if m_n and m_dt:
        npts, dt_text = int(m_n.group(1)), m_dt.group(1)
    else:  # old format: "  4000   0.0050   NPTS, DT"
        fields = header.replace(",", " ").split()
        try:
            npts, dt_text = int(fields[0]), fields[1]
        except (IndexError, ValueError):
            raise AT2FormatError(f"{path}: line 4: no NPTS/DT in {header!r}") from None
    try:
        dt = float(dt_text)
    except ValueError:
        raise AT2FormatError(f"{path}: line 4: DT {dt_text!r} is not a number") from None
    if dt <= 0 or npts <= 0:
        raise AT2FormatError(f"{path}: line 4: NPTS={npts}, DT={dt} must be positive")
    values: list[float] = []
    for lineno, line in enumerate(lines[4:], start=5):
        for token in line.split():
            try:
                values.append(float(token))
            except ValueError:
                raise AT2FormatError(f"{path}: line {lineno}: {token!r} is not a number") from None
    if len(values) != npts:
        raise AT2FormatError(f"{path}: header says NPTS={npts} but {len(values)} values follow")
    return Accelerogram(dt, np.asarray(values) * G * scale, name=lines[1].strip())
