"""The observer and detector of car i as CasADi SX functions, ready for code generation.

Symbols (paper -> code): A11..A22, B1, B2, A12, A22^s (``A22s``), A22^{-s} = A22 - A22^s, c, c2,
A_f, A_nu, rho, nu, nu_fil, x_T = [x1; x2] = T x (``xhat``), z (input filter of Sec. II-C),
Delta_hat (``estimate``), thm:threshold's nu_bar_fil (``thr_hi``) and its mirror image (``thr_lo``).

One call of ``smo_gen_step`` advances everything by one sample of length ``dt``:

1. y = [y1; z] with [y1; y2] = T_y y~_meas (the raw attacked measurements, in y~ order);
2. e_y = xhat2 + c - y,  nu = -rho sgn(e_y)  (sgn(0) = 0, as eq. (SMO)), or -rho sat(e_y/epsilon);
3. the event logic of `thm:threshold` per channel (below) and the alarm;
4. the attack estimate Delta_hat = -G^+ nu_fil (erratum ``thm:attack_est/sign``, see
   :func:`estimate_gain`);
5. the continuous states s = [z; xhat; nu_fil] integrated over [t_k, t_k + dt] by explicit Euler or
   RK4 with u_a, y~_meas and nu held (zero-order hold):
   dz/dt = A_f (z - y2);  dxhat/dt = A xhat + B [u_a; c2] - [A12; A22^{-s}] e_y + [0; nu]
   (eq. (SMO)); dnu_fil/dt = A_nu (nu_fil - nu) (eq. (EOI)).  e_y is re-evaluated in each RK4 stage
   (it is linear in s); nu is the sample's.

Every output describes the instant t_k = k dt (the state before the update), so the alarm at t_k
compares nu_fil(t_k) with the threshold valid at t_k.

Threshold event logic (`thm:threshold`), channel j.  An event is a change of the sign of nu_j
(zeros do not count: the last non-zero sign is kept).  When nu_j turns positive at t_{2k} after a
negative period of length t_- (measured, in samples times dt), with ratio r = e2dot_bar / e2dot_under,
t_+ = r t_-, t~ = t_- + t_+, a = A_nu,jj < 0::

    nu_bar_fil0(t_{2k}) = e^{a t~} base + (1 - 2 e^{a t_+} + e^{a t~}) rho      (the printed form)
    nu_bar_fil(t_{2k})  = e^{a t_bar} nu_bar_fil0(t_{2k}) + (1 - e^{a t_bar}) rho

``base`` is nu_bar_fil(t_{2k-2}) as printed (mode 0, "printed") or nu_bar_fil0(t_{2k-2}) (mode 1,
"once": the band-crossing margin t_bar applied once, not compounded every cycle; see
``THRESHOLD_MODES``).  The lower threshold is the same construction with the roles of the signs
exchanged: updated when nu_j turns negative after a positive period t_+ (measured), with the worst
negative period t_- = r t_+, and the mirrored values (-rho in place of rho).  Both start at +-rho
(|nu_fil| <= rho always holds when |nu_fil(0)| <= rho).  A ratio of +inf (e2dot_under <= 0: no
sliding guarantee) gives the vacuous threshold +-rho on that channel.  The alarm of channel j is
nu_fil_j > thr_hi_j or nu_fil_j < thr_lo_j, raised only for t_k >= t_transient.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import sympy as sp

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.numeric import NumericDesign

__all__ = ["Layout", "layout", "build_functions", "integrate", "period_exps", "estimate_gain", "initial_guess_matrix",
           "THRESHOLD_MODES", "METHODS", "STEP_INPUTS", "STEP_OUTPUTS", "FUNCTION_NAMES"]

#: integration schemes of the continuous states
METHODS = ("euler", "rk4")

#: threshold recursion of `thm:threshold`: name -> code in the parameter vector
THRESHOLD_MODES = {"printed": 0, "once": 1}

#: names of the generated C functions (prefixed so they never clash with the hand-written API)
FUNCTION_NAMES = ("smo_gen_step", "smo_gen_init", "smo_gen_guess")

STEP_INPUTS = ("s", "ev", "u_a", "y_meas", "par")
STEP_OUTPUTS = ("s_next", "ev_next", "t", "y", "e_y", "nu", "nu_fil", "thr_hi", "thr_lo",
                "estimate", "alarm", "xhat")


@dataclass(frozen=True)
class Layout:
    """Sizes and slices of the vectors the generated functions exchange.

    s   = [z (h); xhat = x_T (n); nu_fil (p)]                     continuous states
    ev  = [k; last_sign (p); k_start (p); thr_hi0 (p); thr_lo0 (p); thr_hi (p); thr_lo (p)]
    par = [rho (p); ratio (p); t_bar (p); epsilon; t_transient; mode]
    ex  = [e^{a t~} (p); e^{a t_+} (p)]   (the C form only: build_functions(..., c_form=True))
    """

    p: int  #: outputs y = [y1; z]
    h: int  #: filtered outputs z
    n: int  #: extended state x_T = [x1; x2]
    n_tilde: int  #: physical state x~
    n_delta: int  #: attack vector Delta = [Delta u; Delta y2] (1 + h)
    n_u: int = 2  #: received inputs u_a = [u_{i-1,a}; u_i]

    @property
    def ns(self) -> int:
        """Length of s."""
        return self.h + self.n + self.p

    @property
    def nev(self) -> int:
        """Length of ev."""
        return 1 + 6 * self.p

    @property
    def npar(self) -> int:
        """Length of par."""
        return 3 * self.p + 3

    def s_slices(self) -> dict[str, slice]:
        """z, xhat, nu_fil inside s."""
        h, n, p = self.h, self.n, self.p
        return {"z": slice(0, h), "xhat": slice(h, h + n), "nu_fil": slice(h + n, h + n + p)}

    def ev_slices(self) -> dict[str, slice]:
        """k, last_sign, k_start, thr_hi0, thr_lo0, thr_hi, thr_lo inside ev."""
        p = self.p
        names = ("last_sign", "k_start", "thr_hi0", "thr_lo0", "thr_hi", "thr_lo")
        out = {"k": slice(0, 1)}
        out.update({nm: slice(1 + i * p, 1 + (i + 1) * p) for i, nm in enumerate(names)})
        return out

    def par_slices(self) -> dict[str, slice]:
        """rho, ratio, t_bar, epsilon, t_transient, mode inside par."""
        p = self.p
        return {"rho": slice(0, p), "ratio": slice(p, 2 * p), "t_bar": slice(2 * p, 3 * p),
                "epsilon": slice(3 * p, 3 * p + 1), "t_transient": slice(3 * p + 1, 3 * p + 2),
                "mode": slice(3 * p + 2, 3 * p + 3)}


def layout(nd: NumericDesign) -> Layout:
    """The :class:`Layout` of a numeric design."""
    return Layout(p=nd.p, h=nd.h, n=nd.n, n_tilde=nd.model.n0, n_delta=1 + nd.h)


def _exact_blocks(nd: NumericDesign) -> dict[str, sp.Matrix]:
    """A11, A21, F1, F2 of the witness T as exact matrices at the parameter values (Rationals)."""
    from platoon_smo.designer.model import parameter_values

    vals = parameter_values(nd.model, nd.params)
    return {k: sp.Matrix(getattr(nd.transformed, k)).xreplace(vals).applyfunc(sp.nsimplify)
            for k in ("A11", "A21", "F1", "F2")}


def _floats(M: sp.Matrix) -> np.ndarray:
    """Exact matrix -> float array, each entry rounded once (no numerical linear algebra in between)."""
    return np.array([[float(sp.Rational(x)) if x.is_Rational else float(sp.N(x, 30)) for x in M.tolist()[i]]
                     for i in range(M.rows)], dtype=float).reshape(M.shape)


def estimate_gain(nd: NumericDesign) -> tuple[np.ndarray, dict]:
    """The gain of the attack estimate Delta_hat = -G^+ nu_fil, and how G was formed.

    G = A21 A11^+ F1 - F2 (`thm:attack_est`).  Erratum ``thm:attack_est/sign``: in sliding
    (e_y = 0, noiseless, Delta_y1 = 0) eq. (SMO_err_dyn) gives nu_eq = -A21 e1 + F2 Delta + E2 eta
    and de1/dt = A11 e1 - E1 eta - F1 Delta gives e1 -> +A11^{-1} (F1 Delta + E1 eta) on the
    modes driven by F1, so nu_fil -> -G Delta (+ eta terms) and the estimate is -G^+ nu_fil (the
    paper prints +G^+ nu_fil and e1 -> -A11^+ (...)).

    A11 may be singular (the chosen design: integrators of p_{i-1}, p_i, v_i).  G is then formed
    from the final value of e1, G = -A21 L_F - F2 with L_F = lim_{s->0} (sI - A11)^-1 F1
    (:func:`platoon_smo.proofs.rank.final_value_G`, basis-invariant, erratum ``ass:rank/basis``),
    and compared with the printed A11^+ form.  Everything is exact (Rationals at the parameter
    values) and rounded to float once, so the generated constants are the same on every machine
    and exact zeros stay zero.

    Returns
    -------
    gain : (1+h, p) array, -G^+
    info : dict with G, G_pinv_form (float arrays), rank, rank_needed, whether the two forms are
        equal exactly, and ``G_source`` ("final_value", or "pinv" where `ass:polesF` fails and e1
        has no final value: the estimate is then not meaningful, `thm:attack_est` does not apply)
    """
    from platoon_smo.designer.assumptions import observed_poles
    from platoon_smo.proofs.rank import G_matrix, exact_rank, final_value_G
    from platoon_smo.proofs.trust import eoi_final_value_G

    b = _exact_blocks(nd)
    G_pinv = G_matrix(**b)
    G, source = final_value_G(**b), "final_value"
    if G is None and observed_poles(b["A11"], b["F1"], b["A21"]).verdict is True:
        # without ass:polesF e1 has no final value; the EOI still has one when the modes F1 excites and
        # that are not stable are invisible to A21 (erratum ``ass:polesE/observable``)
        G = eoi_final_value_G(**b)
        source = "final_value (part A21 sees; ass:polesF fails on an unobserved mode)"
    if G is None:  # the estimate is then not meaningful, `thm:attack_est` does not apply
        G, source = G_pinv, "pinv (ass:polesF fails: e1 has no final value)"
    gain = -(G.pinv() if G.rows and G.cols else sp.zeros(G.cols, G.rows)).applyfunc(sp.nsimplify)
    info = {"G": _floats(G), "G_pinv_form": _floats(G_pinv), "forms_agree": bool(G == G_pinv),
            "rank": exact_rank(G), "rank_needed": 1 + nd.h, "G_source": source}
    return _floats(gain), info


def initial_guess_matrix(nd: NumericDesign) -> np.ndarray:
    """C~^+ : the minimum-norm x~ that reproduces a measurement y~ - c~ (for ``smo_gen_guess``), exact."""
    from platoon_smo.designer.model import parameter_values

    C = sp.Matrix(nd.model.C).xreplace(parameter_values(nd.model, nd.params))
    return _floats(C.pinv())


def _c_tilde(nd: NumericDesign) -> np.ndarray:
    from platoon_smo.designer.model import parameter_values

    return _floats(sp.Matrix(nd.model.c).xreplace(parameter_values(nd.model, nd.params))).reshape(-1)


def _dm(M: np.ndarray) -> ca.DM:
    return ca.DM(np.asarray(M, dtype=float))


def period_exps(n, ratio_j, a: float, dt: float):
    """e^{a t~} and e^{a t_+} of `thm:threshold` for a period of n samples (t_- = n dt, t_+ = ratio t_-).

    The one expression of both the reference step (n = k - k_start_j) and ``smo_gen_exp`` (n an input):
    the same operations in the same order, so the two give the same bits for every integer n < 2^53
    (k - k_start is then exact in doubles).
    """
    d = n * dt  # length of the period that just ended
    tw = ratio_j * d  # worst-case length of the coming period of the opposite sign
    tt = d + tw
    return ca.exp(a * tt), ca.exp(a * tw)


def build_functions(nd: NumericDesign, dt: float, method: str = "rk4",
                    c_form: bool = False) -> dict[str, ca.Function]:
    """The three SX functions that are code-generated.

    Parameters
    ----------
    nd : NumericDesign
    dt : float
        Sample time [s], > 0 and finite.
    method : "euler" or "rk4"
    c_form : bool
        False (default): the reference form (the oracle of tests/codegen).  True: the form the C API runs:
        the step takes the exponentials of `thm:threshold`'s event logic as a last input
        ``ex`` = [e^{a t~}; e^{a t_+}] (2p, of the period of n_j = k - k_start_j samples that ends at t_k),
        and the dict also holds ``smo_gen_exp(n, par) -> ex``, built from the same expression
        (:func:`period_exps`), which the C API tabulates for n = 0..EXP_ROWS-1 once per configuration
        (``codegen.bundle.EXP_ROWS``).  ``step(..., par, smo_gen_exp(k - k_start, par))`` equals the
        reference step bit for bit.

    Returns
    -------
    dict name -> casadi.Function
        ``smo_gen_step(s, ev, u_a, y_meas, par[, ex]) -> (s_next, ev_next, t, y, e_y, nu, nu_fil, thr_hi,
        thr_lo, estimate, alarm, xhat)``;
        ``smo_gen_init(xt0, z0, par) -> (s0, ev0)``: x_T(0) = T [x~(0); z(0)], nu_fil(0) = 0,
        thresholds +-rho;
        ``smo_gen_guess(y_meas) -> (xt0, z0)``: x~(0) = C~^+ (y~ - c~), z(0) = y2;
        with ``c_form``: ``smo_gen_exp(n, par) -> ex``.
    """
    dt = _checked_step(method, dt)
    L = layout(nd)
    A, B, Lgain = _flow_matrices(nd)
    a_nu = np.diag(nd.A_nu)
    if np.any(a_nu >= 0):
        raise ParameterError(f"A_nu must be negative definite (eq. (EOI)); got diagonal {a_nu.tolist()}")
    gain, _ = estimate_gain(nd)
    out = {"smo_gen_step": _step_function(nd, L, dt, method, c_form, (A, B, Lgain, a_nu, gain)),
           "smo_gen_init": _init_function(nd, L), "smo_gen_guess": _guess_function(nd, L)}
    if c_form:
        out["smo_gen_exp"] = _exp_function(L, a_nu, dt)
    return out


def _checked_step(method: str, dt: float) -> float:
    """The sample time dt as a float, after checking it and the integration method."""
    if method not in METHODS:
        raise ParameterError(f"method must be one of {list(METHODS)}; got {method!r}")
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a finite number > 0 s; got {dt!r}")
    return float(dt)


def _flow_matrices(nd: NumericDesign) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B and the gain [A12; A22 - A22s] of e_y in eq. (SMO), in the coordinates x_T."""
    A = np.block([[nd.A11, nd.A12], [nd.A21, nd.A22]])
    B = np.vstack([nd.B1, nd.B2])
    Lgain = np.vstack([nd.A12, nd.A22 - nd.A22s])  # gain of e_y in eq. (SMO)
    return A, B, Lgain


def _step_function(nd: NumericDesign, L: Layout, dt: float, method: str, c_form: bool, mats) -> ca.Function:
    """smo_gen_step: one sample of eq. (SMO) and eq. (EOI), the event logic of thm:threshold and the alarm."""
    A, B, Lgain, a_nu, gain = mats  # eq. (SMO)'s A, B and gain of e_y; the diagonal of A_nu; -G^+
    p, h, n = L.p, L.h, L.n
    order = [j - 1 for j in nd.order]
    s = ca.SX.sym("s", L.ns)
    ev = ca.SX.sym("ev", L.nev)
    u_a = ca.SX.sym("u_a", 2)
    y_meas = ca.SX.sym("y_meas", p)
    par = ca.SX.sym("par", L.npar)
    ss, es, ps = L.s_slices(), L.ev_slices(), L.par_slices()
    rho = par[ps["rho"]]
    eps = par[ps["epsilon"]][0]
    t_tr = par[ps["t_transient"]][0]

    y_ord = ca.vertcat(*[y_meas[j] for j in order])
    y1m = y_ord[: p - h]
    y2m = y_ord[p - h:]
    u = ca.vertcat(u_a, _dm(nd.c2.reshape(-1, 1))) if h else u_a
    c = _dm(nd.c.reshape(-1, 1))

    def outputs_of(sv):
        z = sv[ss["z"]]
        xhat = sv[ss["xhat"]]
        y = ca.vertcat(y1m, z)
        e_y = xhat[n - p:] + c - y
        return z, xhat, y, e_y

    z0, xhat0, y0, e_y0 = outputs_of(s)
    nf0 = s[ss["nu_fil"]]
    eps_safe = ca.if_else(eps > 0, eps, 1.0)
    sat = ca.fmin(ca.fmax(e_y0 / eps_safe, -1.0), 1.0)
    nu = -rho * ca.if_else(eps > 0, sat, ca.sign(e_y0))

    def f(sv):
        z, xhat, _, e_y = outputs_of(sv)
        nf = sv[ss["nu_fil"]]
        dz = ca.mtimes(_dm(nd.A_f), z - y2m) if h else ca.SX(0, 1)
        dx = ca.mtimes(_dm(A), xhat) + ca.mtimes(_dm(B), u) - ca.mtimes(_dm(Lgain), e_y) \
            + ca.vertcat(ca.SX.zeros(n - p), nu)
        dnf = _dm(a_nu.reshape(-1, 1)) * (nf - nu)
        return ca.vertcat(dz, dx, dnf)

    s_next = integrate(f, s, dt, method)
    ex = ca.SX.sym("ex", 2 * p) if c_form else None
    ev_next, thr_hi, thr_lo = _threshold_events(ev, es, par[ps["mode"]][0], nu, rho, par[ps["ratio"]],
                                                par[ps["t_bar"]], a_nu, dt, ex)
    t = ev[0] * dt
    active = t >= t_tr
    alarm = ca.vertcat(*[ca.logic_and(active, ca.logic_or(nf0[j] > thr_hi[j], nf0[j] < thr_lo[j]))
                         for j in range(p)])
    estimate = ca.mtimes(_dm(gain), nf0)
    return ca.Function("smo_gen_step", [s, ev, u_a, y_meas, par] + ([ex] if c_form else []),
                       [s_next, ev_next, t, y0, e_y0, nu, nf0, thr_hi, thr_lo, estimate, alarm, xhat0],
                       list(STEP_INPUTS) + (["ex"] if c_form else []), list(STEP_OUTPUTS))


def integrate(f, s, dt: float, method: str):
    """s after one sample dt of ds/dt = f(s): explicit Euler or the classical RK4 (the one integrator of the
    generated step and of the policy's coast)."""
    if method == "euler":
        return s + dt * f(s)
    k1 = f(s)
    k2 = f(s + (dt / 2) * k1)
    k3 = f(s + (dt / 2) * k2)
    k4 = f(s + dt * k3)
    return s + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


def _threshold_events(ev, es, mode, nu, rho, ratio, t_bar, a_nu, dt: float, ex):
    """The event logic of thm:threshold, per channel: ev_next and the thresholds thr_hi, thr_lo at t_k.

    At a sign flip of nu_j the threshold of the new sign restarts from e^{a t~} times its base plus K; ``ex``
    holds the exponentials of the period (the C form), or None to compute them here (:func:`period_exps`).
    """
    p = nu.shape[0]
    k = ev[0]
    last = ev[es["last_sign"]]
    kst = ev[es["k_start"]]
    hi0, lo0 = ev[es["thr_hi0"]], ev[es["thr_lo0"]]
    hi, lo = ev[es["thr_hi"]], ev[es["thr_lo"]]
    new = {nm: [] for nm in ("last", "kst", "hi0", "lo0", "hi", "lo")}
    for j in range(p):
        sg = ca.sign(nu[j])
        changed = ca.logic_and(sg != 0, sg != last[j])
        flip = ca.logic_and(changed, last[j] != 0)
        to_pos = ca.logic_and(flip, sg > 0)
        to_neg = ca.logic_and(flip, sg < 0)
        a = float(a_nu[j])
        if ex is not None:
            e_tt, e_tw = ex[j], ex[p + j]
        else:
            e_tt, e_tw = period_exps(k - kst[j], ratio[j], a, dt)
        e_b = ca.exp(a * t_bar[j])
        K = (1 - 2 * e_tw + e_tt) * rho[j]
        base_hi = ca.if_else(mode == 0, hi[j], hi0[j])
        base_lo = ca.if_else(mode == 0, lo[j], lo0[j])
        hi0_new = e_tt * base_hi + K
        lo0_new = e_tt * base_lo - K
        hi_new = e_b * hi0_new + (1 - e_b) * rho[j]
        lo_new = e_b * lo0_new - (1 - e_b) * rho[j]
        new["hi0"].append(ca.if_else(to_pos, hi0_new, hi0[j]))
        new["hi"].append(ca.if_else(to_pos, hi_new, hi[j]))
        new["lo0"].append(ca.if_else(to_neg, lo0_new, lo0[j]))
        new["lo"].append(ca.if_else(to_neg, lo_new, lo[j]))
        new["last"].append(ca.if_else(changed, sg, last[j]))
        new["kst"].append(ca.if_else(changed, k, kst[j]))
    thr_hi = ca.vertcat(*new["hi"])
    thr_lo = ca.vertcat(*new["lo"])
    ev_next = ca.vertcat(k + 1, ca.vertcat(*new["last"]), ca.vertcat(*new["kst"]), ca.vertcat(*new["hi0"]),
                         ca.vertcat(*new["lo0"]), thr_hi, thr_lo)
    return ev_next, thr_hi, thr_lo


def _init_function(nd: NumericDesign, L: Layout) -> ca.Function:
    """smo_gen_init: x_T(0) = T [x~(0); z(0)], nu_fil(0) = 0 and the thresholds at +-rho."""
    p, h = L.p, L.h
    xt0 = ca.SX.sym("xt0", L.n_tilde)
    zz0 = ca.SX.sym("z0", h)
    par0 = ca.SX.sym("par", L.npar)
    rho0 = par0[L.par_slices()["rho"]]
    s_init = ca.vertcat(zz0, ca.mtimes(_dm(nd.T), ca.vertcat(xt0, zz0)), ca.SX.zeros(p))
    ev_init = ca.vertcat(ca.SX(0), ca.SX.zeros(p), ca.SX.zeros(p), rho0, -rho0, rho0, -rho0)
    return ca.Function("smo_gen_init", [xt0, zz0, par0], [s_init, ev_init], ["xt0", "z0", "par"], ["s0", "ev0"])


def _guess_function(nd: NumericDesign, L: Layout) -> ca.Function:
    """smo_gen_guess: x~(0) = C~^+ (y~ - c~) and z(0) = y2 from one measurement."""
    p, h = L.p, L.h
    order = [j - 1 for j in nd.order]
    ym = ca.SX.sym("y_meas", p)
    Cp = initial_guess_matrix(nd)
    xt_guess = ca.mtimes(_dm(Cp), ym - _dm(_c_tilde(nd).reshape(-1, 1)))
    z_guess = ca.vertcat(*[ym[j] for j in order[p - h:]]) if h else ca.SX(0, 1)
    return ca.Function("smo_gen_guess", [ym], [xt_guess, z_guess], ["y_meas"], ["xt0", "z0"])


def _exp_function(L: Layout, a_nu: np.ndarray, dt: float) -> ca.Function:
    """smo_gen_exp(n, par) -> ex: the exponentials of :func:`period_exps`, which the C API tabulates."""
    nn = ca.SX.sym("n", L.p)
    parx = ca.SX.sym("par", L.npar)
    ps = L.par_slices()
    pairs = [period_exps(nn[j], parx[ps["ratio"]][j], float(a_nu[j]), dt) for j in range(L.p)]
    ex_expr = ca.vertcat(*[e for e, _ in pairs], *[e for _, e in pairs])
    return ca.Function("smo_gen_exp", [nn, parx], [ex_expr], ["n", "par"], ["ex"])
