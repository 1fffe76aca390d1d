"""The paper's attack classes against the parity residuals (``codegen --residuals on``): decided exactly, and re-run.

Question: the stealthy attacks of `thm:undetectable` (:mod:`platoon_smo.proofs.stealthy`, chosen design) are
stealthy for the SMO.  Are they for the residuals of :mod:`platoon_smo.codegen.residual`?

Exact answer (three steps, each computed here).

1. **The class is the graph of the residual's model** (:func:`graph_identity`, exact in s).  For the chosen design
   every stealthy attack is Delta(s) = M(s) Delta_Y1(s) with Delta u = tau Delta_y1'' + Delta_y1',
   Delta gap = int Delta_y1, Delta v = Delta a = 0.  With G(s) = C_r (sI - A_r)^-1 B_r[:, u_prev], the transfer
   of the residual's (reduced, tau_hat) model from the received u_{i-1} to y~: variant "nominal" (tau = tau_hat)
   gives Delta y~ = G(s) Delta u identically, i.e. the attack is a pair (input, output) the residual's model
   can produce from a zero initial state.  Variant "true" (tau = tau_{i-1}) gives Delta y~ = G(s) (Delta u +
   Delta eta~) with Delta eta~ = (tau_hat - tau_{i-1}) Delta_y1'' = (r_tau - 1) tau_{i-1} Delta_y1'': the same
   graph up to a change of the leader's uncertainty eta~ (E is the u_{i-1} column), which is exactly the
   imitated leader's eta~ = (r_tau - 1)(u_a - a_imit) minus the real one.
2. **The residuals annihilate that graph** (:func:`kernel_inclusion`, exact in QQ(xi, psi, Delta X_0, Delta u_k)).
   For inputs held over each dt, the block data of any trajectory of the model satisfy ybar_n - delta_y_n =
   Cbar X_n and X_{n+1} = Phi_D X_n + delta_x_n (checked as identities), so every residual's value is
   (W O) X_0 = 0 for *every* W with W O = 0, whatever the input sequence and the state at the window's start.
   Variant "true" leaves exactly sum_{j,m} kappa_{j,m} Delta eta~_{j,m} (kappa the u_{i-1} kernel of the
   threshold's G_j), i.e. the eta~ term the threshold bounds.  Controls that must fail (and do): a W with one
   entry moved gives (W' O) X_0 != 0; a non-stealthy perturbation (Delta_y1 = b without its gap integral and its
   Delta u) gives a nonzero value.
3. **What is left is the residual's own healthy budget.**  A continuous-time attack sampled at dt differs from
   the held one by delta(s) = Delta u(s) - Delta u(t_k) within each interval; its contribution is at most
   sum_j G_j sup_j |delta| <= sum_j G_j dt sup |Delta u'|, the threshold's input-holding term (jump = J dt,
   J = ``design_all``'s jerk, 50 m/s^3).  So the residual of the attacked data *is* the residual of the
   imitated healthy world, and it is certified below threshold whenever that world satisfies the
   residuals' assumptions: |d u_a/dt| <= J (u_a = u_{i-1} + Delta u), the imitated leader's |a| <= a_max at the
   start of the memory, r_tau in r_tau_bounds, and the data inside the plausibility ranges.  A sampled attack
   beyond J only adds its holding term, sum_j G_j dt sup|Delta u'| over the samples where it is beyond; the data
   leave the kernel only when the imitated leader applies, between samples, an input the received samples do not
   show (a sub-sample signal: the residuals' u_{i-1} direction), which the u_prev residual sees once its mean is
   a few m/s^2 (:data:`HIDDEN`, the last table of ``residual_stealth.md``).

The numbers (:func:`residual_stealth`): the attack command's worst-case optimum of each Sec. VI class
(quantifiable, stealthy, nonstealthy), re-simulated in the compiled loop as ``attack`` does, and smooth stealthy
ramps of growing size and speed, replayed through the residual bundle's compiled ``smo_run_update`` (the
deployed code: block means, tables, structured eta~ bound, fault policy).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import sympy as sp

from platoon_smo.common.errors import ParameterError

__all__ = ["graph_identity", "kernel_inclusion", "ResidualLibrary", "replay", "smooth_ramp", "stealthy_inputs",
           "residual_stealth", "write_residual_stealth", "markdown", "RAMPS", "HIDDEN", "RESIDUAL_SHIFT",
           "build_residual_library", "pure_response"]

#: alarm_mask bit of residual r is RESIDUAL_SHIFT + r (smo_api.h: SMO_ALARM_RES_SHIFT)
RESIDUAL_SHIFT = 16

#: stealthy ramps replayed by :func:`residual_stealth`: (size S [m/s], rise time T_r [s]) of Delta_y1 = S sigma(t/T_r)
RAMPS = ((1.0, 10.0), (5.0, 10.0), (20.0, 10.0), (1.0, 1.0), (1.0, 0.1), (0.2, 0.02))

#: sub-sample inputs of the imitated leader that no received sample shows: slope of the sawtooth per dt, in units of
#: the residuals' jerk bound J (mean hidden input factor J dt / 2)
HIDDEN = (1.0, 100.0, 1000.0, 2000.0)


# ---- 1. the class is the graph of the residual's model (exact, in s) ----------------------------------------
def graph_identity(params=None, variant: str = "true") -> dict:
    """Delta y~ - G(s) Delta u for the stealthy class of the chosen design, G the residual model's u_{i-1} channel.

    Returns "in_graph" (the misfit is identically 0), "misfit" per channel (multiples of Delta_Y1(s)),
    "eta_equivalent" e(s) with misfit = G(s) e(s) on every channel (the attack is the graph up to an input error
    e Delta_Y1 on the u_{i-1} column, which is E: a change of eta~), and the class's channels, all exact strings.
    """
    from platoon_smo.codegen.residual import reduced_model
    from platoon_smo.designer.model import model_for, parameter_values
    from platoon_smo.designer.params import load_params
    from platoon_smo.proofs.stealthy import physical_generator, s, stealthy_class, theorem_ext

    params = params or load_params()
    model = model_for(params)
    ext = theorem_ext(model)
    if ext is None:
        raise ParameterError(f"the stealthy class of thm:undetectable needs model cacc2's four outputs; model "
                             f"{model.name!r} has {list(model.outputs)}")
    rm = reduced_model(params)
    vals = parameter_values(model, params)
    gens = physical_generator(stealthy_class(ext, variant))
    if len(gens) != 1:
        raise ParameterError(f"expected one free signal in the stealthy class, got {len(gens)}")
    ch = {k: sp.factor(sp.sympify(e).subs(vals)) for k, e in gens[0]["channels"].items()}
    G = (rm.C * (s * sp.eye(rm.nx) - rm.A).inv() * rm.B[:, 0]).applyfunc(sp.factor)
    outs = list(rm.outputs)
    misfit = [sp.factor(ch[o] - G[j] * ch["Delta_u"]) for j, o in enumerate(outs)]
    j_ref = next(j for j in range(len(outs)) if G[j] != 0 and misfit[j] != 0) if any(misfit) else None
    e = sp.Integer(0) if j_ref is None else sp.factor(misfit[j_ref] / G[j_ref])
    rank_one = all(sp.cancel(misfit[j] - G[j] * e) == 0 for j in range(len(outs)))
    tau_prev, tau_hat = sp.nsimplify(params.tau_prev), rm.tau_hat
    return {"variant": variant, "tau_used": "tau_prev" if variant == "true" else "tau_hat",
            "channels": {k: str(v) for k, v in ch.items()},
            "G_u_prev": {o: str(G[j]) for j, o in enumerate(outs)},
            "misfit": {o: str(m) for o, m in zip(outs, misfit)},
            "in_graph": all(m == 0 for m in misfit),
            "eta_equivalent": str(e), "misfit_is_G_times_eta_equivalent": bool(rank_one),
            "eta_equivalent_expected": str(sp.factor((tau_hat - tau_prev) * s ** 2)) if variant == "true" else "0",
            "eta_equivalent_matches": bool(sp.cancel(e - ((tau_hat - tau_prev) * s ** 2 if variant == "true" else 0))
                                           == 0)}


# ---- 2. the residuals annihilate the graph (exact, in QQ(xi, psi, Delta X_0, Delta u)) ----------------------
def _pattern_free(win) -> dict:
    """Nonzero rational free weights of W (every entry; the dependent ones are then solved): a generic W."""
    return {(n, c): win.F.conv(sp.Rational((3 * n + 5 * c) % 7 - 3, 4)) for n in range(win.N) for c in range(win.p)}


def _blocks(full, disc6, win, x0, inputs, bias=None):
    """Block data of the 6-state model from x0 with the given held inputs (one (u_prev, u) per dt): ybar (no
    offset; plus ``bias`` on every block), and the 6-state x_n at the blocks' starts."""
    F = win.F
    Phi, Gam, Cm = F.mat(disc6.Phi), F.mat(disc6.Gamma), F.mat(full.C)
    x = [[v] for v in x0]
    ybar, Xs = [], []
    k = 0
    for _n in range(win.N):
        acc = [F.zero] * win.p
        Xs.append(x)
        for _m in range(win.D):
            y = F.mul(Cm, x)
            acc = [a + yy[0] for a, yy in zip(acc, y)]
            x = F.add(F.mul(Phi, x), F.mul(Gam, [[inputs[k][0]], [inputs[k][1]]]))
            k += 1
        inv = F.conv(sp.Rational(1, win.D))
        yb = [a * inv for a in acc]
        if bias is not None:
            yb = [a + b for a, b in zip(yb, bias)]
        ybar.append(yb)
    return ybar, Xs


def _taps(win, inputs):
    """delta_x_n, delta_y_n of each block from the held inputs (what the C code accumulates)."""
    F = win.F
    dxs, dys = [], []
    k = 0
    for _n in range(win.N):
        dx, dy = [F.zero] * win.nx, [F.zero] * win.p
        for m in range(win.D):
            u = [[inputs[k][0]], [inputs[k][1]]]
            dx = [a + b[0] for a, b in zip(dx, F.mul(win.Gx[m], u))]
            dy = [a + b[0] for a, b in zip(dy, F.mul(win.Gy[m], u))]
            k += 1
        dxs.append(dx)
        dys.append(dy)
    return dxs, dys


def kernel_inclusion(params=None, D: int = 3, N: int = 4) -> dict:
    """Exact check, at a small window (D samples per block, N blocks), that the residuals annihilate the discrete
    image of the stealthy class, and that the controls which must not vanish do not (see the module docstring).

    The field is QQ(xi, psi, dp, dv, da, du_0..du_{DN-1}) (the state difference at the window's start in the
    class's directions: Delta p_{i-1}, Delta v_{i-1}, Delta a_{i-1}; Delta v = Delta a = 0; one held Delta u per dt),
    then QQ(xi, psi, e_0..e_{DN-1}) for the input error of variant "true".  Returns booleans and the nonzero
    controls as strings.
    """
    from platoon_smo.codegen import residual as R
    from platoon_smo.designer.params import load_params

    params = params or load_params()
    rm, full = R.reduced_model(params), R.full_model(params)
    dt = sp.nsimplify(repr(float(params.dt)))
    disc, disc6 = R.discretise(rm, dt), R.discretise(full, dt)
    dep = R.dependent_rows(R.window(rm, disc, D, N))
    K = D * N
    dX = sp.symbols("dp dv da")
    du = sp.symbols(f"du0:{K}")
    win = R.window(rm, disc, D, N, exact=True, extra=tuple(dX) + tuple(du))
    F = win.F
    zero = F.zero
    x0 = [F.conv(dX[0]), F.conv(dX[1]), F.conv(dX[2]), zero, zero, zero]
    inputs = [(F.conv(du[k]), zero) for k in range(K)]
    ybar, Xs = _blocks(full, disc6, win, x0, inputs)
    dxs, dys = _taps(win, inputs)
    Rm = F.mat(rm.R)
    # identities: ybar_n - delta_y_n = Cbar X_n and X_{n+1} = Phi_D X_n + delta_x_n (X the reduced state R x)
    Xr = [[r[0] for r in F.mul(Rm, X)] for X in Xs]
    out_id = all(ybar[n][c] - dys[n][c] == sum((win.Cbar[c][k] * Xr[n][k] for k in range(win.nx)), zero)
                 for n in range(N) for c in range(win.p))
    state_id = all(Xr[n + 1][k] == sum((win.PhiD[k][q] * Xr[n][q] for q in range(win.nx)), zero) + dxs[n][k]
                   for n in range(N - 1) for k in range(win.nx))
    own_zero = all(ybar[n][c] == zero for n in range(N) for c in (2, 3))  # Delta v = Delta a = 0 in the data
    W = R.cancel_dependent(win, _pattern_free(win), dep)
    WO_zero = all(sum((W[n][c] * win.O[n * win.p + c][k] for n in range(N) for c in range(win.p)), zero) == 0
                  for k in range(win.nx))
    cz = [zero] * win.p
    r_stealthy = R.residual_of_trajectory(win, W, ybar, dxs, dys, cz)
    # controls that must not vanish: one gap entry of W moved; Delta_y1 = b on rel_speed without its integral on the
    # gap and without its Delta u (a nonstealthy attack; a bias on v or on the gap alone would be a healthy state)
    W2 = [list(row) for row in W]
    W2[1][0] = W2[1][0] + F.conv(sp.Rational(1, 1000))
    r_moved = R.residual_of_trajectory(win, W2, ybar, dxs, dys, cz)
    r_bias, bias_zero = _bias_control(rm, full, disc, disc6, D, N, dep)
    r_true, r_kappa, e_zero = _true_variant(rm, full, disc, disc6, D, N, dep)
    return {"window": {"D": D, "N": N, "dt": str(dt), "field": "QQ(xi, psi, dp, dv, da, du_k)"},
            "block_output_identity": bool(out_id), "block_state_identity": bool(state_id),
            "own_channels_zero": bool(own_zero), "W_O_zero": bool(WO_zero),
            "residual_of_stealthy_image": str(r_stealthy.as_expr()), "stealthy_image_annihilated": r_stealthy == zero,
            "control_moved_W": str(sp.factor(r_moved.as_expr())), "control_moved_W_nonzero": r_moved != zero,
            "control_rel_speed_bias": str(sp.factor(r_bias.as_expr())),
            "control_rel_speed_bias_nonzero": r_bias != bias_zero,
            "true_variant_is_eta_kernel": (r_true - r_kappa) == e_zero,
            "true_variant_nonzero": r_true != e_zero}


def _bias_control(rm, full, disc, disc6, D: int, N: int, dep) -> tuple:
    """The control that must not vanish: Delta_y1 = b on rel_speed without its gap integral and its Delta u (a
    nonstealthy attack), over QQ(xi, psi, b); (its residual, the field's zero)."""
    from platoon_smo.codegen import residual as R

    K = D * N
    b = sp.Symbol("b")
    winb = R.window(rm, disc, D, N, exact=True, extra=(b,))
    Fb = winb.F
    Wb = R.cancel_dependent(winb, _pattern_free(winb), dep)
    zb = [Fb.zero] * winb.p
    inputs0 = [(Fb.zero, Fb.zero)] * K
    yb_b, _ = _blocks(full, disc6, winb, [Fb.zero] * 6, inputs0, bias=[Fb.zero, Fb.conv(b), Fb.zero, Fb.zero])
    dx0, dy0 = _taps(winb, inputs0)
    return R.residual_of_trajectory(winb, Wb, yb_b, dx0, dy0, zb), Fb.zero


def _true_variant(rm, full, disc, disc6, D: int, N: int, dep) -> tuple:
    """Variant "true": the data are the graph of (Delta u + e) and the residual is given Delta u, over
    QQ(xi, psi, e_0..e_{DN-1}); (its residual, sum kappa_k e_k with kappa the u_{i-1} kernel, the field's zero)."""
    from platoon_smo.codegen import residual as R

    K = D * N
    es = sp.symbols(f"e0:{K}")
    wine = R.window(rm, disc, D, N, exact=True, extra=tuple(es))
    Fe = wine.F
    We = R.cancel_dependent(wine, _pattern_free(wine), dep)
    ze = [Fe.zero] * wine.p
    data_in = [(Fe.conv(es[k]), Fe.zero) for k in range(K)]
    yb_e, _ = _blocks(full, disc6, wine, [Fe.zero] * 6, data_in)
    dx_e, dy_e = _taps(wine, [(Fe.zero, Fe.zero)] * K)
    r_true = R.residual_of_trajectory(wine, We, yb_e, dx_e, dy_e, ze)
    v = R._v_of_w(wine, We)
    kappa = []
    for j in range(N):
        for m in range(D):
            a = sum((We[j][c] * wine.Gy[m][c][0] for c in range(wine.p)), Fe.zero)
            bb = sum((v[j][q] * wine.Gx[m][q][0] for q in range(wine.nx)), Fe.zero)
            kappa.append(a + bb)
    return r_true, sum((kappa[k] * Fe.conv(es[k]) for k in range(K)), Fe.zero), Fe.zero


# ---- the compiled residual bundle ----------------------------------------------------------------------------
class ResidualLibrary:
    """A residual bundle's libsmo.so (``write_bundle(residuals=True)``) through the binding
    (:class:`platoon_smo.codegen.binding.Observer`, which mirrors the residual fields): smo_run_update over a
    recording from a measurement start."""

    def __init__(self, bundle_dir, names):
        from platoon_smo.codegen.binding import Observer

        self.obs = Observer(bundle_dir)
        self.P, self.names = self.obs.p, tuple(names)
        if tuple(self.obs.residual_names) != self.names:
            raise ParameterError(f"{bundle_dir}: the bundle's residuals are {list(self.obs.residual_names)}, "
                                 f"expected {list(self.names)}")

    def run(self, U: np.ndarray, Y: np.ndarray, chunk: int = 20000) -> dict:
        """Start from the first measurement (smo_init_from_measurement, as smo_replay) and run every sample:
        per sample the alarm mask, the armed bits, the events, and |r| and the threshold of each residual."""
        U = np.ascontiguousarray(U, dtype=float)
        Y = np.ascontiguousarray(Y, dtype=float)
        from platoon_smo.codegen.binding import run_update_fields

        self.obs.init(y_meas=Y[0])
        cat = run_update_fields(self.obs, U, Y, chunk, ("alarm_mask", "residual_armed", "events", "residual",
                                                        "residual_threshold"))
        return {"mask": cat["alarm_mask"].astype(np.int32), "armed": cat["residual_armed"].astype(np.int32),
                "events": cat["events"].astype(np.int32), "r": cat["residual"], "thr": cat["residual_threshold"]}


def build_residual_library(nd, out_dir, eta: str = "structured") -> tuple[ResidualLibrary, dict]:
    """Write and compile the residual bundle of ``nd`` into ``out_dir``; (library, the bundle's residual summary)."""
    from platoon_smo.codegen.bundle import write_bundle

    summary = write_bundle(nd, out_dir, residuals=True, residual_eta=eta)["residuals"]
    return ResidualLibrary(out_dir, [r["name"] for r in summary["residuals"]]), summary


def replay(lib: ResidualLibrary, result, t_on: float, t_until: float | None = None) -> dict:
    """A closed-loop run (LoopResult: received u_{i-1}, car i's u, y~ of link 1) through the residual bundle.

    Judged from ``t_on`` to ``t_until`` (default: the first crash, else the end): alarmed, first alarm time,
    max |r| / threshold per residual while armed; and the same for the SMO's own bits and residual alarms before
    t_on (false alarms of the healthy part).
    """
    dt = float(result.dt)
    U = np.stack([np.asarray(result.u_recv), np.asarray(result.pair)[:, 1, 3]], axis=1)
    o = lib.run(U, np.asarray(result.y_meas))
    K = len(U)
    fc = int(result.first_crash[0])
    k_end = (fc if fc >= 0 else K - 1) if t_until is None else min(K - 1, int(round(t_until / dt)))
    k_on = int(round(t_on / dt))
    res_bits = o["mask"] >> RESIDUAL_SHIFT
    smo_bits = o["mask"] & ((1 << lib.P) - 1)
    sel = slice(k_on, k_end + 1)
    per = {}
    for r, name in enumerate(lib.names):
        armed = ((o["armed"][sel] >> r) & 1).astype(bool)
        ratio = np.abs(o["r"][sel][armed, r]) / o["thr"][sel][armed, r]
        hits = np.flatnonzero((res_bits[sel] >> r) & 1)
        per[name] = {"max_ratio": float(ratio.max()) if ratio.size else None,
                     "first_alarm_time": None if hits.size == 0 else round((k_on + int(hits[0])) * dt, 6)}
    hits = np.flatnonzero(res_bits[sel])
    smo_hits = np.flatnonzero(smo_bits[sel])
    unusable = int(np.count_nonzero(o["events"][sel] & 1))
    return {"alarmed": bool(hits.size), "first_alarm_time": None if hits.size == 0 else round((k_on + int(hits[0])) * dt, 6),
            "max_ratio": max((v["max_ratio"] for v in per.values() if v["max_ratio"] is not None), default=None),
            "per_residual": per, "alarms_before_onset": int(np.count_nonzero(res_bits[:k_on])),
            "smo_alarmed": bool(smo_hits.size),
            "smo_first_alarm_time": None if smo_hits.size == 0 else round((k_on + int(smo_hits[0])) * dt, 6),
            "unusable_samples": unusable, "judged_until": round(k_end * dt, 6),
            "crash_time": None if fc < 0 else round(fc * dt, 6)}


# ---- stealthy ramps -------------------------------------------------------------------------------------------
def smooth_ramp(t: np.ndarray, t_on: float, size: float, rise: float) -> tuple[np.ndarray, ...]:
    """Delta_y1 = size sigma((t - t_on) / rise), sigma(x) = 10 x^3 - 15 x^4 + 6 x^5 on [0, 1] (then 1): C^2, so
    Delta u = tau Delta_y1'' + Delta_y1' is continuous and its jerk bounded (60 tau size / rise^3 at the onset).

    Returns (int Delta_y1, Delta_y1, Delta_y1', Delta_y1'', Delta_y1''') on t."""
    x = np.clip((np.asarray(t, float) - t_on) / rise, 0.0, 1.0)
    on = np.asarray(t, float) >= t_on
    late = np.asarray(t, float) - t_on - rise
    y = size * (10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5)
    yd = size / rise * (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4)
    ydd = size / rise ** 2 * (60 * x - 180 * x ** 2 + 120 * x ** 3)
    yddd = size / rise ** 3 * (60 - 360 * x + 360 * x ** 2) * (x < 1)
    Y = size * rise * (2.5 * x ** 4 - 3 * x ** 5 + x ** 6)  # int_0^{x rise} sigma
    Y = np.where(late > 0, size * rise * 0.5 + size * np.maximum(late, 0.0), Y)
    return tuple(np.where(on, a, 0.0) for a in (Y, y, yd, ydd, yddd))


def stealthy_inputs(nd, t: np.ndarray, t_on: float, size: float, rise: float, variant: str = "true",
                    hidden: float = 0.0):
    """(Delta u (K,), Delta y~ (K, 4), max |Delta u'|, max |Delta_y1'|) of the stealthy attack of ``variant`` driven by
    :func:`smooth_ramp`, from :func:`platoon_smo.proofs.stealthy.stealthy_attack` (the attack's values at each t_k).

    ``hidden`` = c [m/s^2]: the imitated leader applies c more than every received sample shows from t_on on (a
    sub-sample signal: a sawtooth of slope 2 c / dt within each dt has that mean); Delta_y1 then also carries the
    response to that step (c (s - tau (1 - e^{-s/tau}))) and the received Delta u is the generator's minus c.
    """
    from platoon_smo.proofs.stealthy import stealthy_attack
    from platoon_smo.simulation.loop import to_measurements

    Y, y, yd, ydd, yddd = smooth_ramp(t, t_on, size, rise)
    tau = float(nd.params.tau_prev if variant == "true" else nd.params.tau_hat)
    if hidden:
        sg = np.maximum(np.asarray(t, float) - t_on, 0.0)
        ex = np.exp(-sg / tau)
        on = np.asarray(t, float) >= t_on
        Y = Y + np.where(on, hidden * (sg ** 2 / 2 - tau * sg + tau ** 2 * (1 - ex)), 0.0)
        y = y + np.where(on, hidden * (sg - tau * (1 - ex)), 0.0)
        yd = yd + np.where(on, hidden * (1 - ex), 0.0)
        ydd = ydd + np.where(on, hidden / tau * ex, 0.0)
    a = stealthy_attack(t, y, yd, ydd, order=nd.order, h=nd.h, params=nd.params, model=nd.model, variant=variant,
                        int_Delta_y1=Y)
    dy = to_measurements(nd, np.asarray(a["Delta_y"]).T)
    du = np.asarray(a["Delta_u"]) - hidden * (np.asarray(t, float) >= t_on)
    return du, dy, float(np.max(np.abs(a["tau"] * yddd + smooth_ramp(t, t_on, size, rise)[3]))), float(np.max(np.abs(yd)))


def _zoh_graph(params, du: np.ndarray) -> np.ndarray:
    """y~ - c~ (K, p) of the residual's (reduced, tau_hat) model from a zero state, Delta u held over each dt on the
    u_{i-1} column: the discrete image of the stealthy class, at the bundle's rate (doubles, without BLAS or LAPACK:
    :mod:`platoon_smo.common.portable`, so the round-off it leaves is the same on every CPU)."""
    from platoon_smo.codegen.residual import reduced_model
    from platoon_smo.common.portable import mv, zoh

    rm = reduced_model(params)
    A, B, Cm = (np.array(M, dtype=float) for M in (rm.A, rm.B[:, 0], rm.C))
    Phi, Gam = zoh(A, B.reshape(-1, 1), float(params.dt))
    Gam = Gam[:, 0]
    x = np.zeros(A.shape[0])
    y = np.zeros((len(du), Cm.shape[0]))
    for k, u in enumerate(du):
        y[k] = mv(Cm, x)
        x = mv(Phi, x) + Gam * u
    return y


def pure_response(lib: ResidualLibrary, summary: dict, nd, size: float = 20.0, rise: float = 10.0,
                  t_on: float = 2.5, t_end: float = 17.5) -> dict:
    """The residuals' response to the attack's data alone (no healthy part, no noise) at the deployed scale.

    Linearity makes r(attacked) = r(healthy world) + r(Delta); this is r(Delta) in the compiled bundle (doubles):
    "zoh": the discrete image (Delta u held, Delta y~ of the residual's model), exactly 0 up to round-off;
    "sampled nominal": the continuous attack of variant "nominal" sampled at t_k (the holding error only), against
    its bound sum_j G_j dt max|Delta u'|; "sampled true": variant "true" (the change of eta~ and the holding error),
    against sum_j G_j ((r_tau - 1) tau_{i-1} max|Delta_y1''| + dt max|Delta u'|); "no lag model": the same data with
    Delta u = Delta_y1' (an attacker who ignores the leader's lag), e = tau_hat Delta_y1''.  Started at 0 with the offset c~ added
    (plausible data); onset after the longest window has filled.
    """
    from platoon_smo.codegen.residual import reduced_model

    params = nd.params
    rm = reduced_model(params)
    c = np.array(rm.c, dtype=float).ravel()
    dt = float(params.dt)
    K = int(round(t_end / dt)) + 1
    t = np.arange(K) * dt
    gains = {r["name"]: r["eta_gain"] for r in summary["residuals"]}
    thr0 = {r["name"]: r["threshold_const"] for r in summary["residuals"]}
    out = {}
    _, _, yd, ydd, yddd = smooth_ramp(t, t_on, size, rise)
    tau_hat = float(params.tau_prev) * float(params.r_tau)
    for case in ("zoh", "sampled nominal", "sampled true", "no lag model"):
        variant = "true" if case == "sampled true" else "nominal"
        du, dy, jerk, _ = stealthy_inputs(nd, t, t_on, size, rise, variant)
        if case == "zoh":
            dy = _zoh_graph(params, du)
        if case == "no lag model":  # Delta u = Delta_y1' (an attacker without tau): e = tau_hat Delta_y1''
            du, jerk = yd.copy(), float(np.max(np.abs(ydd)))
        e_max = {"sampled true": (tau_hat - float(params.tau_prev)) * float(np.max(np.abs(ydd))),
                 "no lag model": tau_hat * float(np.max(np.abs(ydd)))}.get(case, 0.0)
        U = np.stack([du, np.zeros(K)], axis=1)
        o = lib.run(U, dy + c[None, :])
        k_on = int(round(t_on / dt))
        per = {}
        for r, name in enumerate(lib.names):
            armed = ((o["armed"][k_on:] >> r) & 1).astype(bool)
            big = float(np.max(np.abs(o["r"][k_on:][armed, r]))) if armed.any() else None
            bound = 0.0 if case == "zoh" else gains[name] * (abs(e_max) + dt * jerk)
            per[name] = {"max_abs_r": big, "over_threshold_const": None if big is None else big / thr0[name],
                         "bound": bound}
        out[case] = {"size": size, "rise": rise, "max_jerk_delta_u": jerk, "per_residual": per,
                     "within_bound": all(v["max_abs_r"] is None or v["max_abs_r"] <= v["bound"] + 1e-9 * thr0[n]
                                         for n, v in per.items())}
    return out


# ---- the whole study --------------------------------------------------------------------------------------------
def _class_resims(b, sim, say) -> dict:
    """{class: Resim}: the attack command's programs (its defaults) for every class, re-simulated in the C loop."""
    from platoon_smo.simulation.scenarios import T_ON

    from .envelope import threshold_envelope
    from .model import CLASSES
    from .program import solve_class
    from .resim import resimulate
    from .spec import ProgramSpec

    thr = threshold_envelope(b.constants)
    resims = {}
    for cls in CLASSES:
        say(f"attack class {cls}: programs and re-simulation")
        cr = solve_class(b.nd, ProgramSpec(cls, start=float(T_ON)), thr)
        resims[cls] = resimulate(sim, cr)
    return resims


def _bundle_record(params, lib: ResidualLibrary, summary: dict, bundle_dir: Path) -> dict:
    """What the study records of the residual bundle: blocks, eta~ model, J, a_max, the plausibility range, per
    residual its eta gain, constant threshold part, holding budget and re-arm time after a gap [s]."""
    rec = {k: summary[k] for k in ("Ts", "eta_model", "jump", "a_max", "delta_bar", "t_mem")}
    rec["jerk_J"] = summary["jump"][0] / float(params.dt)
    rec["names"] = list(lib.names)
    cfg = json.loads((bundle_dir / "design.json").read_text())["default_config"]
    rec["u_prev_plausible"] = [cfg["u_lo"][0], cfg["u_hi"][0]]
    rec["per_residual"] = {
        r["name"]: {"eta_gain": r["eta_gain"], "threshold_const": r["threshold_const"],
                    "holding_budget": r["eta_gain"] * summary["jump"][0],
                    "response_per_unit_step_at_lag": r["response_per_unit_step_at_lag"], "rearm_s": r["rearm_s"]}
        for r in summary["residuals"]}
    return rec


def _replay_classes(lib: ResidualLibrary, resims: dict, say) -> dict:
    """Each class optimum's closed-loop run through the residual bundle, judged from the attack's onset."""
    out = {}
    for cls, rs in resims.items():
        say(f"replay {cls}")
        k_on = int(np.flatnonzero(np.any(rs.attack != 0, axis=1))[0]) if np.any(rs.attack) else 0
        rec = replay(lib, rs.result, k_on * rs.result.dt)
        rec["smo_loop_verdict"] = "undetected" if rs.metrics["undetected"] else "detected"
        rec["smo_threshold_margin"] = rs.metrics["threshold_margin"]
        rec["attack_onset"] = round(k_on * rs.result.dt, 6)
        out[cls] = rec
    return out


def _replay_ramps(lib: ResidualLibrary, nd, sim, t: np.ndarray, bundle: dict, a_max: float, say) -> list:
    """The stealthy ramps of :data:`RAMPS` (both variants) in the closed loop, through the residual bundle."""
    from platoon_smo.simulation.scenarios import T_ON

    u_hi = float(min(abs(bundle["u_prev_plausible"][0]), abs(bundle["u_prev_plausible"][1])))
    ramps = []
    for variant in ("true", "nominal"):
        for size, rise in RAMPS:
            say(f"stealthy ramp {variant} {size:g} m/s in {rise:g} s")
            du, dy, jerk, acc = stealthy_inputs(nd, t, float(T_ON), size, rise, variant)
            rec = replay(lib, sim.run(sim.inputs(du, dy)), float(T_ON))
            rec.update({"variant": variant, "size": size, "rise": rise, "max_jerk_delta_u": jerk,
                        "max_imitated_accel_change": acc, "max_abs_delta_u": float(np.max(np.abs(du))),
                        "within_J": jerk <= bundle["jerk_J"], "within_a_max": acc <= a_max,
                        "within_u_range": float(np.max(np.abs(du))) <= u_hi})
            ramps.append(rec)
    return ramps


def _replay_hidden(lib: ResidualLibrary, nd, sim, t: np.ndarray, J: float, dt: float, say) -> list:
    """The certificate's limit: a stealthy ramp plus an imitated input the received samples do not show (mean c
    per dt, slopes :data:`HIDDEN` times J)."""
    from platoon_smo.simulation.scenarios import T_ON

    hidden = []
    for factor in HIDDEN:
        c = factor * J * dt / 2
        say(f"stealthy ramp with a hidden sub-sample input: slope {factor:g} J, mean {c:g} m/s^2")
        du, dy, _, _ = stealthy_inputs(nd, t, float(T_ON), 5.0, 10.0, "true", hidden=c)
        rec = replay(lib, sim.run(sim.inputs(du, dy)), float(T_ON))
        rec.update({"slope_over_J": factor, "hidden_mean": c, "size": 5.0, "rise": 10.0, "variant": "true"})
        hidden.append(rec)
    return hidden


def residual_stealth(params=None, workdir=None, progress=None, resims: dict | None = None) -> dict:
    """The exact decision and the numbers: the attack command's class optima and the stealthy ramps through the
    residual bundle.  ``resims``: {class: Resim} already computed (e.g. by the attack command); else solved here
    with the attack command's defaults (start 10 s, window 20 s, step 0.1 s, fraction 0.9, HiGHS)."""
    import tempfile

    from platoon_smo.codegen.design import build, choose
    from platoon_smo.designer.params import load_params
    from platoon_smo.simulation.scenarios import T_ON

    from .resim import simulator

    say = progress or (lambda s: None)
    params = params or load_params()
    doc = {"applicable": True, "graph_identity": {v: graph_identity(params, v) for v in ("true", "nominal")}}
    say("exact kernel inclusion (QQ(xi, psi, ...), D=3, N=4)")
    doc["kernel_inclusion"] = kernel_inclusion(params)
    b = build(choose(params), params)
    nd = b.nd
    sim = simulator(nd)
    if resims is None:
        resims = _class_resims(b, sim, say)
    with tempfile.TemporaryDirectory(prefix="residual_stealth_", dir=workdir) as tmp:
        say("residual bundle: design LPs and build")
        lib, summary = build_residual_library(nd, Path(tmp) / "bundle")
        doc["residual_bundle"] = _bundle_record(params, lib, summary, Path(tmp) / "bundle")
        doc["classes"] = _replay_classes(lib, resims, say)
        K = int(round((float(T_ON) + 20.0) / sim.dt)) + 1
        t = np.arange(K) * sim.dt
        doc["healthy"] = replay(lib, sim.run(sim.inputs(np.zeros(K), np.zeros((K, 4)))), 0.0)
        doc["ramps"] = _replay_ramps(lib, nd, sim, t, doc["residual_bundle"], summary["a_max"], say)
        say("the attack's data alone through the residuals (noise-free, deployed scale)")
        doc["pure_response"] = pure_response(lib, summary, nd)
        doc["pure_response_fast"] = pure_response(lib, summary, nd, size=5.0, rise=1.0)
        doc["hidden"] = _replay_hidden(lib, nd, sim, t, doc["residual_bundle"]["jerk_J"], float(params.dt), say)
    return doc


def _t(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def _ratios(rec: dict, names) -> str:
    return " | ".join(_t(rec["per_residual"][n]["max_ratio"]) for n in names)


def _md_tables(doc: dict) -> dict:
    """The rows of the Markdown tables (classes, ramps, pure response, hidden input) and their headers."""
    names = doc["residual_bundle"]["names"]
    head = "| " + " | ".join(f"max \\|r\\|/thr `{n}`" for n in names) + " |"
    rows = [f"| {cls} | {r['smo_loop_verdict']} | {'ALARM' if r['alarmed'] else 'no alarm'} | "
            f"{_t(r['first_alarm_time'])} | {_t(r['crash_time'])} | {_ratios(r, names)} |"
            for cls, r in doc["classes"].items()]
    h = doc["healthy"]
    rows.append(f"| healthy (no attack) | undetected | {'ALARM' if h['alarmed'] else 'no alarm'} | "
                f"{_t(h['first_alarm_time'])} | - | {_ratios(h, names)} |")
    ramp_rows = [f"| {r['variant']} | {r['size']:g} | {r['rise']:g} | {r['max_jerk_delta_u']:.3g} | "
                 f"{r['max_imitated_accel_change']:.3g} | {r['max_abs_delta_u']:.3g} | {r['unusable_samples']} | "
                 f"{'ALARM ' + _t(r['first_alarm_time']) if r['alarmed'] else 'no alarm'} | "
                 f"{'alarm' if r['smo_alarmed'] else 'no alarm'} | {_t(r['crash_time'])} | {_ratios(r, names)} |"
                 for r in doc["ramps"]]
    pure_rows = [f"| {v['size']:g} m/s in {v['rise']:g} s | {case} | "
                 + " | ".join(f"{_t(v['per_residual'][n]['max_abs_r'])} ({_t(v['per_residual'][n]['bound'])})"
                              for n in names) + f" | {'yes' if v['within_bound'] else 'NO'} |"
                 for key in ("pure_response", "pure_response_fast") for case, v in doc[key].items()]
    hid_rows = [f"| {r['slope_over_J']:g} J | {r['hidden_mean']:.4g} | "
                f"{'ALARM ' + _t(r['first_alarm_time']) if r['alarmed'] else 'no alarm'} | "
                f"{_t(r['crash_time'])} | {_ratios(r, names)} |" for r in doc["hidden"]]
    return {"names": names, "head": head, "sep": "|---" * len(names) + "|", "rows": rows, "ramp_rows": ramp_rows,
            "ramp_head": ("| variant | S [m/s] | T_r [s] | max \\|Delta u'\\| [m/s^3] | max imitated Delta a [m/s^2] | "
                          "max \\|Delta u\\| [m/s^2] | unusable | residuals | SMO | crash [s] " + head),
            "pure_rows": pure_rows, "pure_head": "| Delta_y1 | data | " + " | ".join(f"`{n}`" for n in names)
            + " | within the bound |", "hid_rows": hid_rows}


def _md_verdicts(doc: dict) -> dict:
    """Whether every step of the exact decision held, what the residuals caught, and the sentences saying so."""
    g, k, rb = doc["graph_identity"], doc["kernel_inclusion"], doc["residual_bundle"]
    gt, gn = g["true"], g["nominal"]
    ok_k = (k["stealthy_image_annihilated"] and k["block_output_identity"] and k["block_state_identity"]
            and k["W_O_zero"] and k["true_variant_is_eta_kernel"])
    controls = k["control_moved_W_nonzero"] and k["control_rel_speed_bias_nonzero"] and k["true_variant_nonzero"]
    exact = ok_k and controls and gn["in_graph"] and gt["misfit_is_G_times_eta_equivalent"] and gt["eta_equivalent_matches"]
    verdict = ("**The stealthy class of `thm:undetectable` is stealthy for the residuals too.**  It is a kernel inclusion, "
               "not a\nnumerical accident: the class is the graph of the residual's own model, and every residual "
               "annihilates that graph." if exact else
               "**NOT established**: a step of the exact decision below failed (see its verdicts).")
    caught = [c for c, r in doc["classes"].items() if r["alarmed"] and r["smo_loop_verdict"] == "undetected"]
    missed = [c for c, r in doc["classes"].items() if not r["alarmed"]]
    delays = [r["first_alarm_time"] - r["attack_onset"] for c, r in doc["classes"].items() if c in caught]
    margins = ", ".join(f"{c} {_t(r['smo_threshold_margin'])}" for c, r in doc["classes"].items())
    classes_line = (f"Of the `attack` command's optima (SMO threshold margins: {margins}), the residuals detect "
                    f"{', '.join(caught) or 'none'}"
                    + (f" **within {max(delays):.3g} s of the onset** ({max(delays) / rb['Ts']:.3g} blocks)" if delays
                       else "") + f", and miss {', '.join(missed) or 'none'}.")
    per = rb["per_residual"]
    return {"ok_k": ok_k, "controls": controls, "verdict": verdict, "caught": caught, "delays": delays,
            "classes_line": classes_line,
            "budget": ", ".join(f"`{n}` {per[n]['holding_budget']:.3g}" for n in rb["names"])}


def _md_exact(doc: dict, v: dict) -> str:
    """The title, the setting and the exact result (three steps)."""
    g, k, rb = doc["graph_identity"], doc["kernel_inclusion"], doc["residual_bundle"]
    gt, gn, names = g["true"], g["nominal"], rb["names"]
    return f"""# The Sec. VI attack classes against the parity residuals

Generated by `platoon_smo.attack.residual_stealth.write_residual_stealth`.  The residuals are
the opt-in detector of `codegen --residuals on` ({', '.join(f'`{n}`' for n in names)}; blocks of Ts =
{rb['Ts']:g} s, eta~ model {rb['eta_model']}, input jerk bound J = {rb['jerk_J']:g} m/s^3, a_max = {rb['a_max']:g} m/s^2).

## Exact result

{v['verdict']}

1. *The class is a graph* (exact in s, `proofs/stealthy.py`'s M(s) against the residual model's transfer
   G(s) from the received u_{{i-1}} to y~).  Variant "nominal" (tau_hat): Delta u = `{gn['channels']['Delta_u']}` Delta_Y1,
   and Delta y~ - G Delta u = 0 on every channel ({'identically 0' if gn['in_graph'] else 'NOT 0'}).  Variant "true"
   (tau_{{i-1}}): Delta u = `{gt['channels']['Delta_u']}` Delta_Y1, and Delta y~ - G Delta u = G e with e =
   `{gt['eta_equivalent']}` Delta_Y1 = (tau_hat - tau_{{i-1}}) Delta_y1'' on every channel
   ({'exact' if gt['misfit_is_G_times_eta_equivalent'] and gt['eta_equivalent_matches'] else 'NOT exact'}): the graph
   up to a change of eta~ (E is the u_{{i-1}} column), which is the imitated leader's eta~ = (r_tau - 1)(u_a - a)
   minus the real one.
2. *The residuals annihilate the graph* (exact in {k['window']['field']}, window of {k['window']['N']} blocks of
   {k['window']['D']} samples at dt = {k['window']['dt']} s, `codegen.residual.window(exact=True)`): for held inputs
   the block data satisfy ybar_n - delta_y_n = Cbar X_n and X_{{n+1}} = Phi_D X_n + delta_x_n identically, so every
   residual equals (W O) X_0, and W O = 0 makes it 0 for any Delta u sequence and any state difference at the window's
   start ({'verified: 0' if v['ok_k'] else 'FAILED'}).  Variant "true" leaves exactly sum kappa_(j,m) Delta eta~_(j,m)
   (kappa the u_{{i-1}} kernel whose L1 norm is the threshold's G): the eta~ term the threshold bounds.  The controls
   fail as they must ({'all nonzero' if v['controls'] else 'NOT all nonzero'}): one gap weight of W moved gives
   `{k['control_moved_W']}` (the state at the window's start, not the inputs); Delta_y1 = b without its gap integral
   and its Delta u (a nonstealthy attack) gives `{k['control_rel_speed_bias']}`.
3. *What is left is the imitated world's own budget.*  So the residual of the attacked data is the residual of the
   imitated healthy world, certified below threshold whenever that world satisfies the residuals' assumptions: the
   imitated leader's input changes by at most J dt between two received samples (the holding term sum_j G_j J dt:
   {v['budget']}), its |a| <= a_max at the start of the memory, r_tau in the bounds, the data in the plausibility ranges.
   The attacker controls all of these and none costs harm: the crash comes from the integral of Delta_y1, not from
   its rate.

{v['classes_line']}
"""


def _md_evidence(doc: dict, T: dict) -> str:
    """The three evidence sections: the class optima, the attack's data alone, the stealthy ramps."""
    names, rb = T["names"], doc["residual_bundle"]
    p0 = next(iter(doc["pure_response"].values()))
    jerk_max = max(r['max_jerk_delta_u'] for r in doc['ramps'])
    return f"""
## Evidence: the `attack` command's optima, re-simulated in the compiled loop and replayed through the residual bundle

Same programs and re-simulation as `platoon-smo attack --class all` (onset 10 s, seeded noise); the SMO verdict is
the loop's; alarms and max |r|/threshold are judged from the onset to the crash (or the end of the run).

| class | SMO (loop) | residuals | first residual alarm [s] | crash [s] {T['head']}
|---|---|---|---|---{T['sep']}
{chr(10).join(T['rows'])}

## Evidence: the attack's data alone at the deployed scale

Linearity gives r(attacked) = r(imitated world) = r(real world) + r(Delta).  r(Delta) in the compiled bundle
(doubles, no noise, no healthy part; Delta_y1 from 2.5 s to 17.5 s: {p0['size']:g} m/s in {p0['rise']:g} s makes
Delta gap reach about {p0['size'] * (15 - p0['rise'] / 2):.3g} m): max |r| after the onset, in parentheses the bound
(0 for the discrete image "zoh", which leaves only the double round-off of W O = 0; sum_j G_j dt max|Delta u'| for
the sampled "nominal" attack, the holding error; plus sum_j G_j |e| with the input error e = (tau_hat - tau_{{i-1}})
Delta_y1'' for "true", the change of eta~, and e = tau_hat Delta_y1'' for an attacker who ignores the leader's lag,
Delta u = Delta_y1' ("no lag model"; Sec. VI says a stealthy attack needs "perfect model knowledge").  The
thresholds' constant part is about 1 (the online eta~ part adds G_j eta_j): the slow ramp stays far below it even
without any model of the leader's lag; the fast one without it does not (its eta~ part then decides).

{T['pure_head']}
|---|---{"|---" * len(names)}|---|
{chr(10).join(T['pure_rows'])}

## Evidence: stealthy attacks of growing size and speed

Delta_y1 = S sigma((t - 10 s) / T_r) (sigma the C^2 quintic step), the attack of `proofs.stealthy.stealthy_attack`
sampled at every t_k, noise as above.  "unusable": samples the fault policy set aside (u_a beyond the plausibility
range {rb['u_prev_plausible']} m/s^2; each empties the residuals' windows).

{T['ramp_head']}
|---|---|---|---|---|---|---|---|---|---{T['sep']}
{chr(10).join(T['ramp_rows'])}

No stealthy attack raised a residual alarm, from 1 to 20 m/s of imitated speed and up to {jerk_max:.3g}
m/s^3 of Delta u jerk; the max |r|/threshold stays at the healthy run's level.  The fast ramps exceed J, a_max and
the u_{{i-1}} range: the sampled attack then carries a holding error, but (i) it is at most sum_j G_j dt sup|Delta u'|
over the few samples of the rise, and (ii) the implausible samples are set aside without an alarm and empty the
residuals' windows, so the rise itself is never judged (each residual re-arms one window later).
"""


def _md_limit(doc: dict, T: dict, v: dict) -> str:
    """Where the certificate ends (a hidden sub-sample input) and what the result means for a deployer."""
    rb, caught, delays = doc["residual_bundle"], v["caught"], v["delays"]
    return f"""
## Where the certificate ends: an imitated input the received samples do not show

The one way out of the kernel is to make the data those of a leader whose applied input differs from what was sent
*between* samples (the attacked message shows u_a at t_k, the imitated car applied u_a + a sawtooth of slope s within
each dt, mean c = s dt / 2).  That is the residuals' u_{{i-1}} attack direction; the holding term of the threshold
allows it up to s = J.  Stealthy ramp S = 5 m/s in 10 s (variant "true") plus that hidden mean:

| sawtooth slope | hidden mean c [m/s^2] | residuals | crash [s] {T['head']}
|---|---|---|---{T['sep']}
{chr(10).join(T['hid_rows'])}

## What it means for a deployer

The residuals close the holes the SMO leaves for {', '.join(caught) or 'no class'} (their worst cases alarm within
{max(delays) if delays else float('nan'):.3g} s), but not the stealthy one, and no detector that reads only car i's
data (u_a, y~) can: the attacked data are those of a healthy world (`def:stealthy`; the information limit of
`proofs/limit.py` says the same for any zero-false-alarm detector).  Against a model-knowing attacker the defence
must add information: authenticated V2V messages (so Delta u = 0, which forces Delta_y1 = 0 for the chosen
design), a second independent measurement of the leader's motion, or bounds on the leader (J, a_max) tight enough
to matter; the residuals' J = {rb['jerk_J']:g} m/s^3 and a_max = {rb['a_max']:g} m/s^2 do not constrain the harmful ramps above.
"""


def markdown(doc: dict) -> str:
    """The study in the project's tone: the exact result, the evidence, what it means for a deployer."""
    T, v = _md_tables(doc), _md_verdicts(doc)
    return _md_exact(doc, v) + _md_evidence(doc, T) + _md_limit(doc, T, v)


def write_residual_stealth(out_dir, params=None, progress=None, resims=None) -> dict:
    """Write ``residual_stealth.json`` and ``residual_stealth.md`` into ``out_dir``; return the document."""
    from platoon_smo.common.io import atomic_write_text, write_json
    from platoon_smo.common.numbers import round_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = residual_stealth(params, progress=progress, resims=resims)
    write_json(out / "residual_stealth.json", round_json(doc))
    atomic_write_text(out / "residual_stealth.md", markdown(doc))
    return doc
