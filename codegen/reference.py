"""An independent numpy implementation of the observer step, to check the generated C against.

Symbols as in :mod:`platoon_smo.codegen.observer` (A11..A22, B1, B2, A22^s, A_f, A_nu, rho, nu, nu_fil, G).
The equations are written again here from the NumericDesign matrices with plain numpy and
``if`` statements; nothing is taken from the CasADi graph.  Vector layouts (s, ev, par) are
those of :class:`platoon_smo.codegen.observer.Layout`, the only thing shared.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.numeric import NumericDesign

from .observer import METHODS, layout

__all__ = ["ReferenceObserver", "PINV_RCOND"]

#: relative singular-value cut of the reference's pinv of G (a G the EOI makes exactly rank deficient, e.g. the
#: stabilised T of option (b), has round-off entries in its zero columns)
PINV_RCOND = 1e-9


class ReferenceObserver:
    """The step of eq. (SMO), (EOI), `thm:threshold` and `thm:attack_est` in numpy.

    Parameters
    ----------
    nd : NumericDesign
    dt : float, sample time [s]
    method : "euler" or "rk4"
    """

    def __init__(self, nd: NumericDesign, dt: float, method: str = "rk4"):
        if method not in METHODS:
            raise ParameterError(f"method must be one of {list(METHODS)}; got {method!r}")
        self.nd, self.dt, self.method = nd, float(dt), method
        self.L = layout(nd)
        p, h, n = self.L.p, self.L.h, self.L.n
        self.A = np.block([[nd.A11, nd.A12], [nd.A21, nd.A22]])
        self.B = np.vstack([nd.B1, nd.B2])
        self.Ley = np.vstack([nd.A12, nd.A22 - nd.A22s])
        self.a = np.diag(nd.A_nu).copy()
        self.perm = np.array([j - 1 for j in nd.order])
        self.c = nd.c.copy()
        self.c2 = nd.c2.copy()
        self.Af = nd.A_f.copy()
        self.T = nd.T.copy()
        self.gain = self._gain()
        import sympy as sp

        from platoon_smo.designer.model import parameter_values
        vals = parameter_values(nd.model, nd.params)
        C = np.array(sp.Matrix(nd.model.C).subs(vals).evalf(), dtype=float)
        self.ct = np.array(sp.Matrix(nd.model.c).subs(vals).evalf(), dtype=float).reshape(-1)
        self.Cpinv = np.linalg.pinv(C)
        self.p, self.h, self.n = p, h, n

    def _gain(self) -> np.ndarray:
        """-G^+ with G from the final value of A21 e1 on the modes of A11 that A21 sees and F1 drives.

        Observable part of (A11, A21) first, then its part driven by F1 (the reverse order of
        codegen.observer.estimate_gain, an independent route to the same G; erratum ``ass:polesE/observable``).
        """
        nd = self.nd
        n1 = nd.A11.shape[0]
        obs = np.vstack([nd.A21 @ np.linalg.matrix_power(nd.A11, i) for i in range(n1)]) if n1 else np.zeros((0, 0))
        W = sla.orth(obs.T) if np.any(obs) else np.zeros((n1, 0))  # columns: observable functionals
        Ao, Fo, Co = W.T @ nd.A11 @ W, W.T @ nd.F1, nd.A21 @ W
        m = Ao.shape[0]
        krylov = np.hstack([np.linalg.matrix_power(Ao, i) @ Fo for i in range(m)]) if m else np.zeros((0, 0))
        V = sla.orth(krylov) if np.any(krylov) else np.zeros((m, 0))
        if V.shape[1]:
            e1_of_delta = V @ np.linalg.solve(V.T @ Ao @ V, V.T @ Fo)  # 0 = A11 e1 - F1 Delta, observed part
        else:
            e1_of_delta = np.zeros_like(Fo)
        G = Co @ e1_of_delta - nd.F2
        return -np.linalg.pinv(G, rcond=PINV_RCOND)

    # -- pieces ------------------------------------------------------------------------------
    def _split(self, s):
        h, n = self.h, self.n
        return s[:h], s[h:h + n], s[h + n:]

    def _e_y(self, s, y1m):
        z, xhat, _ = self._split(s)
        y = np.concatenate([y1m, z])
        return xhat[self.n - self.p:] + self.c - y, y

    def _rhs(self, s, u, y1m, y2m, nu):
        z, xhat, nf = self._split(s)
        e_y, _ = self._e_y(s, y1m)
        dz = self.Af @ (z - y2m)
        inj = np.zeros(self.n)
        inj[self.n - self.p:] = nu
        dx = self.A @ xhat + self.B @ u - self.Ley @ e_y + inj
        dnf = self.a * (nf - nu)
        return np.concatenate([dz, dx, dnf])

    # -- API ---------------------------------------------------------------------------------
    def guess(self, y_meas):
        """x~(0) = C~^+ (y~ - c~), z(0) = y2."""
        y_meas = np.asarray(y_meas, dtype=float)
        return self.Cpinv @ (y_meas - self.ct), y_meas[self.perm][self.p - self.h:]

    def init(self, xt0, z0, par):
        """(s0, ev0): x_T(0) = T [x~(0); z(0)], nu_fil(0) = 0, thresholds +-rho."""
        xt0, z0, par = (np.asarray(v, dtype=float).reshape(-1) for v in (xt0, z0, par))
        rho = par[self.L.par_slices()["rho"]]
        s0 = np.concatenate([z0, self.T @ np.concatenate([xt0, z0]), np.zeros(self.p)])
        zero = np.zeros(self.p)
        ev0 = np.concatenate([[0.0], zero, zero, rho, -rho, rho, -rho])
        return s0, ev0

    def step(self, s, ev, u_a, y_meas, par) -> dict:
        """One sample; returns the same named outputs as ``smo_gen_step``."""
        s, ev, u_a, y_meas, par = (np.asarray(v, dtype=float).reshape(-1) for v in (s, ev, u_a, y_meas, par))
        for name, v in (("u_a", u_a), ("y_meas", y_meas)):
            if not np.all(np.isfinite(v)):
                raise SignalError(f"{name} must be finite; got {v.tolist()}")
        p, h, dt = self.p, self.h, self.dt
        ps = self.L.par_slices()
        rho, ratio, t_bar = par[ps["rho"]], par[ps["ratio"]], par[ps["t_bar"]]
        eps, t_tr, mode = par[ps["epsilon"]][0], par[ps["t_transient"]][0], par[ps["mode"]][0]
        y_ord = y_meas[self.perm]
        y1m, y2m = y_ord[:p - h], y_ord[p - h:]
        e_y, y = self._e_y(s, y1m)
        if eps > 0:
            nu = -rho * np.clip(e_y / eps, -1.0, 1.0)
        else:
            nu = -rho * np.sign(e_y)  # np.sign(0) = 0, as sgn in eq. (SMO)
        u = np.concatenate([u_a, self.c2])
        if self.method == "euler":
            s_next = s + dt * self._rhs(s, u, y1m, y2m, nu)
        else:
            k1 = self._rhs(s, u, y1m, y2m, nu)
            k2 = self._rhs(s + dt / 2 * k1, u, y1m, y2m, nu)
            k3 = self._rhs(s + dt / 2 * k2, u, y1m, y2m, nu)
            k4 = self._rhs(s + dt * k3, u, y1m, y2m, nu)
            s_next = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        es = self.L.ev_slices()
        k = ev[0]
        last, kst = ev[es["last_sign"]].copy(), ev[es["k_start"]].copy()
        hi0, lo0 = ev[es["thr_hi0"]].copy(), ev[es["thr_lo0"]].copy()
        hi, lo = ev[es["thr_hi"]].copy(), ev[es["thr_lo"]].copy()
        for j in range(p):
            sg = 0.0 if nu[j] == 0 else math.copysign(1.0, nu[j])
            if sg == 0 or sg == last[j]:
                continue
            if last[j] != 0:
                d = (k - kst[j]) * dt
                tw = ratio[j] * d
                tt = d + tw
                a = self.a[j]
                e_tt, e_tw, e_b = math.exp(a * tt), math.exp(a * tw), math.exp(a * t_bar[j])
                K = (1 - 2 * e_tw + e_tt) * rho[j]
                if sg > 0:  # nu turned positive: t_{2k}, update the upper threshold
                    base = hi[j] if mode == 0 else hi0[j]
                    hi0[j] = e_tt * base + K
                    hi[j] = e_b * hi0[j] + (1 - e_b) * rho[j]
                else:  # nu turned negative: mirror construction, lower threshold
                    base = lo[j] if mode == 0 else lo0[j]
                    lo0[j] = e_tt * base - K
                    lo[j] = e_b * lo0[j] - (1 - e_b) * rho[j]
            last[j] = sg
            kst[j] = k
        nf = s[self.h + self.n:]
        t = k * dt
        alarm = np.array([1.0 if (t >= t_tr and (nf[j] > hi[j] or nf[j] < lo[j])) else 0.0 for j in range(p)])
        ev_next = np.concatenate([[k + 1], last, kst, hi0, lo0, hi, lo])
        return {"s_next": s_next, "ev_next": ev_next, "t": t, "y": y, "e_y": e_y, "nu": nu,
                "nu_fil": nf.copy(), "thr_hi": hi, "thr_lo": lo, "estimate": self.gain @ nf, "alarm": alarm,
                "xhat": s[self.h:self.h + self.n].copy()}

    def run(self, s, ev, U, Y, par) -> dict:
        """Loop :meth:`step` over the rows of U (n, 2) and Y (n, p); outputs stacked."""
        out: dict[str, list] = {}
        for u_a, y in zip(np.asarray(U, dtype=float), np.asarray(Y, dtype=float)):
            r = self.step(s, ev, u_a, y, par)
            s, ev = r["s_next"], r["ev_next"]
            for key, v in r.items():
                out.setdefault(key, []).append(v)
        return {k: np.array(v) for k, v in out.items()}
