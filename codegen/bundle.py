"""The deploy bundle: CasADi-generated C, the hand-written C API, Makefile, example and README.

:func:`write_bundle` generates the three SX functions of :mod:`platoon_smo.codegen.observer` with fixed
options (``with_header``, ``casadi_real = double``, ``main = False``), writes ``smo_design.h``
(dimensions, sample time and the default runtime configuration derived from
``platoon_smo.proofs.bounds.threshold_constants``), copies the templates of ``codegen/c/`` and writes a
synthetic recording ``example_input.csv`` for the example ``smo_replay``.  Everything is written
atomically and deterministically (same inputs -> same bytes).
"""

from __future__ import annotations

import hashlib
import math
import re
import tempfile
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from platoon_smo.common.channels import channel_names, delta_names, unit
from platoon_smo.common.errors import ModelError, ParameterError
from platoon_smo.common.io import atomic_write_bytes, dumps_json
from platoon_smo.common.numbers import EXACT_SIG, fmt, rnd, show
from platoon_smo.common.portable import DPS, mv
from platoon_smo.designer.numeric import NumericDesign

from .observer import METHODS, STEP_INPUTS, STEP_OUTPUTS, THRESHOLD_MODES, build_functions, estimate_gain, layout
from .trust import Limits, TrustPolicy, build_policy_functions, physical_limits, trust_policy

__all__ = ["BundleConfig", "BundleOptions", "default_config", "write_bundle", "TEMPLATE_FILES", "GENERATED_FILES",
           "RESIDUAL_SOURCES",
           "default_transient", "example_recording", "ERRATA", "THRESHOLD_SOURCES", "STATE_VERSION",
           "STATE_MAGIC", "EXP_ROWS", "check_prefix", "split_parametric", "c_functions", "bridge_samples", "BRIDGE_S",
           "BRIDGE_MAX_S"]

#: hand-written files copied from codegen/c (README.md and Makefile are filled in)
TEMPLATE_FILES = ("smo_api.h", "smo_internal.h", "smo_api.c", "smo_policy.c", "smo_checkpoint.c", "smo_replay.c",
                  "smo_selftest.c", "Makefile", "README.md")
#: the C sources of the library (what a program linking the bundle compiles; the Makefile's OBJS)
LIBRARY_SOURCES = ("smo_generated.c", "smo_api.c", "smo_policy.c", "smo_checkpoint.c")
#: what a residual bundle (``residuals=True``) compiles besides LIBRARY_SOURCES
RESIDUAL_SOURCES = ("smo_residual.c",)
#: files the bundle writes besides the templates
GENERATED_FILES = ("smo_generated.c", "smo_generated.h", "smo_design.h", "example_input.csv", "design.json")

#: errata this layer relies on or found (ids for reports/claims.json; details in the docstrings)
ERRATA = ("thm:attack_est/sign", "tab:param/A_nu", "thm:threshold/recursion", "thm:threshold/t_bar")

#: where the compiled default thresholds come from: the trust-point policy (deployment: the observer
#: starts from a measurement, codegen.trust) or e1(0) = 0 (the paper's setting: started at the true state)
THRESHOLD_SOURCES = ("trust", "ideal")

#: layout version of smo_state (checkpoints of another version are rejected) and its magic number 'SMOS'
#: (3: smo_state.pre, the step's subexpressions of the configuration alone;
#: 4: smo_state.exp_tab, the event logic's exponentials of a period of n = 0..EXP_ROWS-1 samples;
#: 5: cfg.n_bridge, smo_state.u_prev_ref / u_age and the residuals' age_max: lost-message bridging)
STATE_VERSION = 5
STATE_MAGIC = 0x534D4F53
#: default bridge of a lost u_(i-1) message (cfg.n_bridge, smo_policy.c) and its largest value [s]: at the
#: residuals' jerk bound J = 50 m/s^3 the prediction error bound J T_bridge is 25 m/s^2 at 0.5 s, 50 at 1 s
BRIDGE_S = 0.5
BRIDGE_MAX_S = 1.0


def bridge_samples(dt: float, seconds: float = BRIDGE_S) -> int:
    """cfg.n_bridge for ``seconds`` at the sample time ``dt`` (rounded, at least 1)."""
    return max(1, int(round(seconds / float(dt))))


#: rows n = 0..EXP_ROWS-1 of smo_state.exp_tab (smo_gen_exp tabulated once per configuration; a longer
#: period since the last sign change of nu_j is evaluated on demand, 2p exp() as before).  Measured with a
#: counter in smo_period_exps: the longest period is 22 samples on the example recording (16 rows would leave
#: 11 % of its samples to the on-demand path) and 18 in the paper's healthy 60 s closed loop (n >= 16 in
#: 5e-6 of the channel-samples); 32 rows (2 KB of smo_state) cover both.
EXP_ROWS = 32

#: length [s], attack time [s] and attack size [m/s^2 on y~(4)] of the synthetic example recording
_EXAMPLE = {"t_end": 3.0, "t_attack": 1.5, "attack_a": 2.0, "noise_fraction": 0.1, "transient": 0.5}


def _sin(x: float) -> float:
    """sin x correctly rounded (DPS digits, then one rounding): the libm's sin may differ in its last bit by CPU."""
    import mpmath

    with mpmath.workdps(DPS):
        return float(mpmath.sin(mpmath.mpf(x)))


def _log(x: float) -> float:
    """log x correctly rounded, as :func:`_sin`."""
    import mpmath

    with mpmath.workdps(DPS):
        return float(mpmath.log(mpmath.mpf(x)))


def _r(x: float):
    """Round to EXACT_SIG significant digits for JSON; infinities as the string 'inf'."""
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return rnd(x, EXACT_SIG)


def _rl(a) -> list:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return _r(a)
    return [_rl(v) for v in a]


@dataclass(frozen=True)
class BundleConfig:
    """The runtime configuration written as the bundle's default (C ``smo_config``)."""

    rho: np.ndarray  #: (p,) sliding gain
    ratio: np.ndarray  #: (p,) e2dot_bar / e2dot_under, inf where e2dot_under <= 0
    t_bar: np.ndarray  #: (p,) band-crossing margin [s]
    epsilon: float  #: boundary layer (0 = sgn)
    t_transient: float  #: alarm suppressed for t < t_transient [s]
    threshold_mode: str  #: "printed" or "once"

    def par(self) -> np.ndarray:
        """The packed parameter vector of the generated functions (Layout.par_slices)."""
        return np.concatenate([self.rho, self.ratio, self.t_bar,
                               [self.epsilon, self.t_transient, THRESHOLD_MODES[self.threshold_mode]]])


def default_transient(nd: NumericDesign) -> float:
    """Default alarm transient: 5 time constants of the slowest EOI channel, 5 / min|A_nu| [s].

    The paper allows an initial transient without saying how long; after 5 / |a| the EOI filter
    has forgotten its initial value and the reaching phase to within e^-5 < 1 %.
    """
    return 5.0 / float(np.min(np.abs(np.diag(nd.A_nu))))


def default_config(nd: NumericDesign, threshold_mode: str = "once", t_transient: float | None = None,
                   epsilon: float | None = None, horizon: float | None = None, constants=None,
                   dt: float = 0.0) -> BundleConfig:
    """The default runtime configuration from ``platoon_smo.proofs.bounds.threshold_constants(nd)``.

    ratio = e2dot_bar / e2dot_under (+inf where e2dot_under <= 0: no sliding guarantee, the
    threshold stays at +-rho).  t_bar: mode "printed" uses the printed 2 e2_bar0 / e2dot_bar;
    mode "once" uses 2 e2_bar0 / e2dot_under (erratum ``thm:threshold/t_bar``: the extra positive
    time a band |e2| <= e2_bar0 allows over the whole history is at most the slowest crossing,
    sum t_+ <= r sum t_- + 2 e2_bar0 / e2dot_under; the fastest crossing 2 e2_bar0 / e2dot_bar
    does not bound it).  With sampling at ``dt`` (nu held over a sample) e2 overshoots the band by
    at most e2dot_bar dt, so mode "once" uses the band e2_bar0 + e2dot_bar dt.
    """
    from platoon_smo.proofs.bounds import threshold_constants

    if threshold_mode not in THRESHOLD_MODES:
        raise ParameterError(f"threshold mode must be one of {sorted(THRESHOLD_MODES)}; got {threshold_mode!r}")
    tc = constants if constants is not None else threshold_constants(nd, horizon)
    under = np.asarray(tc.e2dot_under, dtype=float)
    bar = np.asarray(tc.e2dot_bar, dtype=float)
    e2b = np.asarray(tc.e2_bar0, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(under > 0, bar / np.where(under > 0, under, 1.0), np.inf)
        if threshold_mode == "printed":
            t_bar = np.asarray(tc.t_bar, dtype=float).copy()
        else:
            band = e2b + bar * float(dt)
            t_bar = np.where(band == 0, 0.0, np.where(under > 0, 2 * band / np.where(under > 0, under, 1.0), np.inf))
    if not (math.isfinite(float(dt)) and float(dt) >= 0):
        raise ParameterError(f"dt must be a finite number >= 0 s; got {dt!r}")
    ratio = np.maximum(ratio, 1.0)  # bar >= under always; guards rounding only
    tt = default_transient(nd) if t_transient is None else float(t_transient)
    eps = float(nd.params.boundary_layer if epsilon is None else epsilon)
    if not (math.isfinite(tt) and tt >= 0):
        raise ParameterError(f"alarm transient must be a finite number >= 0 s; got {t_transient!r}")
    if not (math.isfinite(eps) and eps >= 0):
        raise ParameterError(f"boundary layer epsilon must be a finite number >= 0; got {epsilon!r}")
    return BundleConfig(rho=np.asarray(tc.rho, dtype=float).copy(), ratio=ratio, t_bar=t_bar, epsilon=eps,
                        t_transient=tt, threshold_mode=threshold_mode)


def _c_num(x: float) -> str:
    x = float(x)
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return repr(x)


def _c_array(a) -> str:
    return "{" + ", ".join(_c_num(v) for v in np.asarray(a, dtype=float).reshape(-1)) + "}"


def _c_strings(names) -> str:
    return "{" + ", ".join(f'"{n}"' for n in names) + "}"


_UNITS = {"gap": "m", "rel_speed": "m/s", "v": "m/s", "a": "m/s^2"}


def _channel_names(nd: NumericDesign) -> list[str]:
    """The channels of y = [y1; z] (the one naming scheme: platoon_smo.common.channels)."""
    return channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2)


def check_prefix(prefix: str) -> str:
    """The C symbol prefix: a C identifier ending in '_' (e.g. ``smo_``, ``cacc_2134_``), <= 32 chars."""
    if not isinstance(prefix, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,30}_", prefix):
        raise ParameterError(f"--prefix must be a C identifier ending in '_' (at most 32 characters), "
                             f"e.g. smo_ or cacc_a_; got {prefix!r}")
    return prefix


def _macros(prefix: str, names, items) -> list[str]:
    return [f"#define {prefix}{n.upper()} {i}" for i, n in zip(items, names)]


def _design_header(nd: NumericDesign, dt: float, method: str, cfg: BundleConfig, ideal: BundleConfig,
                   lim: Limits, pol: TrustPolicy, prefix: str, design_id: int, deploy: dict | None = None,
                   npre: int = 0, step_inputs: tuple[str, ...] = STEP_INPUTS + ("ex", "pre")) -> str:
    L = layout(nd)
    outs = nd.model.outputs
    ss, es = L.s_slices(), L.ev_slices()
    lines = [
        "/* smo_design.h -- generated by `platoon-smo codegen`; do not edit.",
        f" * Design: T_y order {list(nd.order)} (1-based indices of y~), h = {nd.h}; dt = {dt!r} s, {method}.",
        *([] if deploy is None else
          [f" * Deployment option: {deploy['option']} (T = T_K T_0; T and K in design.json)."]),
        (" * Default configuration from codegen.trust (the trust-point policy) and proofs.bounds (README.md). */"
         if deploy is None else f" * Default configuration from {deploy['constants_source']} (see README.md). */"),
        "#ifndef SMO_DESIGN_H", "#define SMO_DESIGN_H", "",
        "#include <math.h> /* INFINITY */", "",
        f"#define SMO_PREFIX {prefix}   /* every exported symbol: smo_api.h SMO_SYM(name) */",
        f"#define SMO_DESIGN_ID 0x{design_id:08x}u /* CRC-32 of smo_generated.c: checkpoints of other bundles fail */",
        f"#define SMO_STATE_MAGIC 0x{STATE_MAGIC:08x}u",
        f"#define SMO_STATE_VERSION {STATE_VERSION}",
        f"#define SMO_P {L.p}          /* outputs y = [y1; z] */",
        f"#define SMO_H {L.h}          /* filtered outputs z */",
        f"#define SMO_NX {L.n}         /* x_T = [x1; x2] */",
        f"#define SMO_NXT {L.n_tilde}        /* physical state x~ */",
        f"#define SMO_NDELTA {L.n_delta}     /* Delta = [Delta u; Delta y2] */",
        f"#define SMO_NU {L.n_u}         /* u_a = [u_prev received, u] */",
        f"#define SMO_NS {L.ns}",
        f"#define SMO_NEV {L.nev}",
        f"#define SMO_NPAR {L.npar}",
        f"#define SMO_NPRE {npre}      /* subexpressions of par alone (smo_gen_pre, smo_state.pre) */",
        f"#define SMO_EXP_ROWS {EXP_ROWS} /* smo_state.exp_tab: smo_gen_exp at n = 0..SMO_EXP_ROWS-1 */",
        f"#define SMO_DT {dt!r}",
        f'#define SMO_METHOD "{method}"',
        f'#define SMO_ORDER "{",".join(str(j) for j in nd.order)}"',
        f'#define SMO_Y_NAMES "{", ".join(outs)}"',
        f'#define SMO_Y_UNITS "{", ".join(_UNITS.get(o, "?") for o in outs)}"',
        f"#define SMO_Y_CHANNEL_NAMES {_c_strings(_channel_names(nd))}",
        f"#define SMO_XTILDE_NAMES {_c_strings(nd.model.states)}",
        "", "/* offsets in s = [z; xhat; nu_fil] and ev (codegen.observer.Layout) */",
        f"#define SMO_S_Z {ss['z'].start}", f"#define SMO_S_XHAT {ss['xhat'].start}",
        f"#define SMO_S_NU_FIL {ss['nu_fil'].start}",
        f"#define SMO_EV_K {es['k'].start}", f"#define SMO_EV_LAST {es['last_sign'].start}",
        f"#define SMO_EV_KSTART {es['k_start'].start}", f"#define SMO_EV_HI0 {es['thr_hi0'].start}",
        f"#define SMO_EV_LO0 {es['thr_lo0'].start}", f"#define SMO_EV_HI {es['thr_hi'].start}",
        f"#define SMO_EV_LO {es['thr_lo'].start}",
        "", "/* argument and result indices of the generated step (codegen.observer.STEP_INPUTS/OUTPUTS, + ex, pre) */",
        *_macros("SMO_IN_", step_inputs, range(len(step_inputs))),
        *_macros("SMO_OUT_", STEP_OUTPUTS, range(len(STEP_OUTPUTS))),
        f"#define SMO_N_IN {len(step_inputs)}", f"#define SMO_N_OUT {len(STEP_OUTPUTS)}",
        "", "/* default configuration (smo_default_config) */",
        f"#define SMO_DEFAULT_RHO {_c_array(cfg.rho)}",
        f"#define SMO_DEFAULT_RATIO {_c_array(cfg.ratio)}",
        f"#define SMO_DEFAULT_T_BAR {_c_array(cfg.t_bar)}",
        f"#define SMO_DEFAULT_EPSILON {_c_num(cfg.epsilon)}",
        f"#define SMO_DEFAULT_T_TRANSIENT {_c_num(cfg.t_transient)}",
        f"#define SMO_DEFAULT_THRESHOLD_MODE {THRESHOLD_MODES[cfg.threshold_mode]} /* {cfg.threshold_mode} */",
        f"#define SMO_DEFAULT_U_LO {_c_array(lim.u_lo)}",
        f"#define SMO_DEFAULT_U_HI {_c_array(lim.u_hi)}",
        f"#define SMO_DEFAULT_Y_LO {_c_array(lim.y_lo)}",
        f"#define SMO_DEFAULT_Y_HI {_c_array(lim.y_hi)}",
        f"#define SMO_DEFAULT_N_WINDOW {pol.n_window} /* {pol.n_window * dt:.6g} s */",
        f"#define SMO_DEFAULT_N_HOLD {pol.n_hold} /* {pol.n_hold * dt:.6g} s */",
        f"#define SMO_DEFAULT_N_SHORT {pol.n_short} /* {pol.n_short * dt:.6g} s */",
        f"#define SMO_DEFAULT_N_REACH {pol.n_reach} /* {pol.n_reach * dt:.6g} s */",
        "#define SMO_DEFAULT_N_STUCK 0 /* off: the sensors' refresh rate is not in the parameters */",
        f"#define SMO_DEFAULT_N_BRIDGE {bridge_samples(dt)} /* {BRIDGE_S:g} s: a lost u_(i-1) is predicted this long */",
        f"#define SMO_N_BRIDGE_MAX {bridge_samples(dt, BRIDGE_MAX_S)} /* {BRIDGE_MAX_S:g} s, the longest cfg.n_bridge */",
        "/* thresholds for an observer started at the TRUE state (e1(0) = 0, the paper's setting; simulation) */",
        f"#define SMO_IDEAL_RATIO {_c_array(ideal.ratio)}",
        f"#define SMO_IDEAL_T_BAR {_c_array(ideal.t_bar)}",
        "", "#endif /* SMO_DESIGN_H */", ""]
    return "\n".join(lines)


def _numeric_model(nd: NumericDesign):
    from platoon_smo.designer.model import parameter_values
    from platoon_smo.designer.numeric import _f

    vals = parameter_values(nd.model, nd.params)
    ev = lambda M: _f(sp.Matrix(M).subs(vals))  # noqa: E731
    return ev(nd.model.A), ev(nd.model.B), ev(nd.model.E), ev(nd.model.C), ev(nd.model.c).reshape(-1)


@np.errstate(over="ignore", invalid="ignore")  # divergence is detected below and reported, not warned about
def example_recording(nd: NumericDesign, dt: float, t_end: float = _EXAMPLE["t_end"],
                      t_attack: float = _EXAMPLE["t_attack"], attack_a: float = _EXAMPLE["attack_a"],
                      noise_fraction: float = _EXAMPLE["noise_fraction"], seed: int | None = None) -> np.ndarray:
    """A synthetic recording for the example: rows [t, u_prev, u, y~(1..p)].

    The true plant is eq. (CACC_model) with eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) (explicit Euler
    at dt); car i-1 applies 0.5 sin(0.5 t) m/s^2, car i a PD spacing law with feed-forward of the
    received u_{i-1}; uniform noise within ``noise_fraction`` times the bounds zeta_bar (seeded);
    from ``t_attack`` on, ``attack_a`` is added to the measurement y~(p) (the acceleration for
    cacc2).  Not the closed loop of the paper (that is platoon_smo.simulation's job).
    """
    prm = nd.params
    A, B, E, C, ct = _numeric_model(nd)
    rng = np.random.default_rng(prm.seed if seed is None else seed)
    n = int(round(t_end / dt))
    x = np.array([prm.initial[k] for k in nd.model.states], dtype=float)
    zb = np.asarray(prm.zeta_bar, dtype=float)
    rows = np.empty((n, 1 + 2 + nd.p))
    ia_prev = nd.model.states.index("a_prev") if "a_prev" in nd.model.states else None
    for k in range(n):
        t = k * dt
        y = mv(C, x) + ct + noise_fraction * zb * rng.uniform(-1.0, 1.0, nd.p)
        if t >= t_attack:
            y[-1] += attack_a
        u_prev = 0.5 * _sin(0.5 * t)
        gap, rel = y[0], y[1] if nd.p > 1 else 0.0
        v = y[2] if nd.p > 2 else 0.0
        u = u_prev + prm.kp * (gap - prm.r - prm.h_ref * v) + prm.kd * rel
        rows[k] = np.concatenate([[t, u_prev, u], y])
        a_prev = x[ia_prev] if ia_prev is not None else 0.0
        eta = (prm.r_tau - 1.0) * (u_prev - a_prev)
        x = x + dt * (mv(A, x) + mv(B, np.array([u_prev, u])) + E[:, 0] * eta)
    if not np.all(np.isfinite(rows)):  # a diverging loop (e.g. huge gains at a large dt) must not ship NaN rows
        k = int(np.argmax(~np.all(np.isfinite(rows), axis=1)))
        raise ParameterError(f"the example recording diverges (non-finite from t = {k * dt:g} s) with dt = {dt!r} s, "
                             f"kp = {prm.kp!r}, kd = {prm.kd!r}: the explicit Euler loop is unstable; "
                             "reduce dt or the controller gains")
    return rows


def _csv(nd: NumericDesign, rows: np.ndarray) -> str:
    head = "t,u_prev,u," + ",".join(nd.model.outputs)
    body = "\n".join(",".join(fmt(v, 8) for v in r) for r in rows)
    return head + "\n" + body + "\n"


def _template(name: str) -> str:
    return (resources.files("platoon_smo.codegen") / "c" / name).read_text(encoding="utf-8")


def _fill(text: str, values: dict[str, str]) -> str:
    for k, v in values.items():
        text = text.replace(f"@{k}@", v)
    return text


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """The same SX function under another name (the call is inlined into a new SX graph)."""
    if f.name() == name:
        return f
    xs = f.sx_in()
    return ca.Function(name, xs, f.call(xs), f.name_in(), f.name_out())


def split_parametric(step: ca.Function) -> tuple[ca.Function, ca.Function]:
    """The step with its subexpressions of ``par`` alone computed once per configuration.

    exp(A_nu,jj t_bar_j) of `thm:threshold`, (1 - exp(A_nu,jj t_bar_j)) rho_j, the mode and boundary-layer
    tests depend on the configuration only, not on the sample.  ``casadi.extract_parametric`` lifts them out:

    * ``smo_gen_pre(par) -> pre``: those subexpressions (equal ones once), evaluated by smo_init into
      ``smo_state.pre``;
    * ``smo_gen_step(<the step's inputs>, pre) -> (the outputs of the step)``: the rest of the step (with
      ``c_form``: ``(s, ev, u_a, y_meas, par, ex, pre)``).

    The same operations on the same operands in the same order: the composition is bit-identical to
    ``step`` (tests/codegen/test_codegen_speed.py compares them bit for bit).
    """
    xs = step.sx_in()
    outs = step.call(xs)
    par = xs[step.name_in().index("par")]
    flat = ca.vertcat(*[ca.vec(o) for o in outs])
    expr, syms, pars = ca.extract_parametric(flat, par)
    unique: dict[str, int] = {}
    kept = []
    for e in pars:
        key = str(e)
        if key not in unique:
            unique[key] = len(kept)
            kept.append(e)
    pre = ca.SX.sym("pre", len(kept))
    expr = ca.substitute([expr], list(syms), [pre[unique[str(e)]] for e in pars])[0] if pars else expr
    parts, offset = [], 0
    for o in outs:
        n = o.numel()
        parts.append(ca.reshape(expr[offset:offset + n], o.size1(), o.size2()))
        offset += n
    fast = ca.Function(step.name(), xs + [pre], parts, step.name_in() + ["pre"], step.name_out())
    pre_expr = ca.vertcat(*kept) if kept else ca.SX(0, 1)
    return fast, ca.Function("smo_gen_pre", [par], [pre_expr], ["par"], ["pre"])


def c_functions(funcs: dict[str, ca.Function]) -> dict[str, ca.Function]:
    """The functions as code-generated: ``smo_gen_step`` split by :func:`split_parametric`, plus ``smo_gen_pre``.

    ``funcs`` is :func:`platoon_smo.codegen.observer.build_functions` with ``c_form=True`` (the step takes
    the event logic's exponentials as its input ``ex``; ``smo_gen_exp`` computes them): the C API tabulates
    ``smo_gen_exp`` (smo_state.exp_tab) and reads a row per channel instead of 2p exp() per sample.
    """
    if "smo_gen_exp" not in funcs or "ex" not in funcs["smo_gen_step"].name_in():
        raise ParameterError("c_functions needs build_functions(..., c_form=True): the C API passes the "
                             "tabulated exponentials (smo_gen_exp) to the step")
    out = dict(funcs)
    out["smo_gen_step"], out["smo_gen_pre"] = split_parametric(funcs["smo_gen_step"])
    step = out["smo_gen_step"]
    sparse = [step.name_out(i) for i in range(step.n_out()) if not step.sparsity_out(i).is_dense()]
    if sparse:  # smo_step_core does not zero its smo_output: it relies on the step writing every double
        raise ModelError(f"the generated step has sparse outputs {sparse}: the C API (smo_step_core) expects "
                         "every output dense, since it does not zero smo_output before the step")
    return out


def _generate_casadi(funcs: dict[str, ca.Function], prefix: str) -> dict[str, bytes]:
    """CasADi C code: each function named <prefix>gen_*, CasADi's own helpers prefixed (option ``prefix``)."""
    cg = ca.CodeGenerator("smo_generated.c", {"with_header": True, "casadi_real": "double",
                                              "casadi_int": "long long int", "main": False, "mex": False,
                                              "verbose": False, "cpp": False, "prefix": prefix})
    for name, f in funcs.items():
        cg.add(_renamed(f, prefix + name[len("smo_"):]))
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + "/")
        return {nm: (Path(tmp) / nm).read_bytes() for nm in ("smo_generated.c", "smo_generated.h")}


def _readme_values(nd: NumericDesign, dt: float, method: str, cfg: BundleConfig, info: dict, tc) -> dict:
    outs = nd.model.outputs
    chan = _channel_names(nd)
    rows_y = "\n".join(f"| {j} | `{o}` | y~({j + 1}) | {_UNITS.get(o, '?')} |" for j, o in enumerate(outs))
    rows_ch = "\n".join(
        f"| {j} | `{c}` | {show(cfg.rho[j])} | {show(cfg.ratio[j])} | {show(cfg.t_bar[j])} |"
        for j, c in enumerate(chan))
    what = ["on the received u_prev"] + [f"on the measurement `{outs[j - 1]}`" for j in nd.ext.y2]
    rows_d = "\n".join(f"| {j} | `{d}` | {w} | {unit(d)} |"
                        for j, (d, w) in enumerate(zip(delta_names(outs, nd.ext.y2), what)))
    return {
        "ORDER": ",".join(str(j) for j in nd.order), "H": str(nd.h), "DT": repr(dt), "METHOD": method,
        "P": str(nd.p), "NX": str(nd.n), "NXT": str(nd.model.n0), "NDELTA": str(1 + nd.h),
        "Y_TABLE": rows_y, "CHANNEL_TABLE": rows_ch, "DELTA_TABLE": rows_d,
        "Y_NAMES": ", ".join(f"`{o}`" for o in outs), "Y_CSV": ",".join(outs), "CHANNEL_NAMES": ", ".join(f"`{c}`" for c in chan),
        "DELTA_NAMES": ", ".join(f"`{d}`" for d in delta_names(outs, nd.ext.y2)),
        "XTILDE": ", ".join(f"`{s}`" for s in nd.model.states),
        "MODE": cfg.threshold_mode, "TRANSIENT": repr(cfg.t_transient), "EPSILON": repr(cfg.epsilon),
        "HORIZON": repr(float(tc.horizon)), "RANK": f"{info['rank']} (needed {info['rank_needed']})",
        "EXAMPLE_TRANSIENT": repr(_EXAMPLE["transient"]),
        "SLIDING": ", ".join(f"`{c}`" for c, ok in zip(chan, np.asarray(tc.e2dot_under) > 0) if not ok) or "none",
    }


def _deploy_readme(deploy: dict, chan: list[str]) -> str:
    """The README section of a bundle generated for a deployment option other than the paper's T."""
    st = deploy.get("status", {})
    rows = "\n".join(f"| `{c}` | {st.get(c, '?')} |" for c in chan)
    q = ", ".join(f"`{k}`" for k in deploy.get("quantifiable", [])) or "none"
    lost = ", ".join(f"`{k}`" for k in deploy.get("steady_invisible", [])) or "none"
    return (f"\n## Deployment option: {deploy['option']}\n\n"
            f"T = T_K T_0 with T_0 = {deploy['T_0']} and the rational gain K of `design.json` (`deploy.K`, "
            f"rows x1 of T_0, columns {', '.join(chan)}), found by an LMI for the decay rate alpha = "
            f"{deploy['alpha']} 1/s and verified exactly (`deploy.verification`). Its observed modes of A11 - K A21 "
            f"all decay, so an initial error, a restart or a data gap is forgotten: no trusted starting point is "
            f"needed. The thresholds come from {deploy['constants_source']} and hold for all time "
            f"(horizon inf above):\n\n| channel | all-time threshold |\n|---|---|\n{rows}\n\n"
            f"The price: rank G = {deploy['rank_G']} (needed {deploy['rank_needed']}). Quantifiable (estimated in "
            f"steady state): {q}. A constant attack on {lost} is indistinguishable from an initial error "
            f"(T-free, reports/claims.md `thm:threshold-all-time`): it is visible only while it changes "
            f"(transient EOI), and its estimate tends to 0.\n")


def estimate_interval(nd: NumericDesign, dt: float) -> dict:
    """design.json's ``estimate_interval`` (platoon_smo.proofs.estimate_interval), with the sampled sgn step's
    chattering band |e_y| <= 2 rho dt (as codegen.trust) as the e_y bound."""
    from platoon_smo.proofs.estimate_interval import interval_summary

    return interval_summary(nd, [2 * float(r) * dt for r in nd.rho])


def _estimate_readme(ei: dict) -> str:
    """The README section: what Delta_hat means while its certified interval holds, and the alarm decision."""
    lines = []
    for name, c in ei["components"].items():
        start = "" if c["estimated"] == "estimated" else (
            f" (from a trusted start: a constant `{name}` attack present at the last trust point is absorbed "
            f"there and reads 0)" if "trusted" in c["estimated"] else " (not estimated: -(I - G^+ G) Delta remains)")
        if c["estimated"] == "not estimated":
            what = (f"`{name}` does not estimate Delta({name}) (rank G): a constant attack leaves -(I - G^+ G) Delta in "
                    f"it (noise part within +-{show(c['bound_total'])}), so no alarm is taken from it")
        elif c["kind"] == "all time":
            what = (f"`{name}` means Delta({name}) within +-{show(c['bound_total'])} for all time{start}; an alarm "
                    f"|Delta_hat| > {show(c['bound_total'])} is certified" if c["alarm_certified"] else
                    f"`{name}` means Delta({name}) within +-{show(c['bound_total'])}{start}, plus the constant bias "
                    f"G^+ W_y eps1(t0) of the error left at the last trust point: no alarm is taken from it")
        elif c["kind"] == "grows linearly":
            what = (f"`{name}` has no all-time interval: |Delta_hat - Delta| <= {show(c['c0_total'])} + "
                    f"{show(c['c1_per_s'])} (t - t0) with t0 the last trust point (admissible constant noise makes "
                    f"it grow by {show(c['c1_per_s'])} {unit(name)} per second), so no alarm is taken from it")
        else:
            what = f"`{name}` has no certified interval: no alarm is taken from it"
        dup = f" (it is a multiple of nu_fil of `{c['duplicates_channel']}`: that channel's alarm already covers it)" \
            if c["duplicates_channel"] else ""
        lines.append(f"* Delta_hat for {what}{dup}.")
    return ("\n## What Delta_hat means (certified intervals)\n\n"
            "For a constant attack Delta and admissible noise (any signals within zeta_bar, eta_bar), with the SMO in "
            f"its sliding mode (|e_y| <= {show(ei['e_y_bar'])}, the sampled chattering band 2 rho dt), after the "
            "transient of the last trust point (design.json `estimate_interval`, platoon_smo.proofs.estimate_interval; "
            "the bounds are the L1 norms of the error system's impulse responses, certified):\n\n"
            + "\n".join(lines) + "\n\nOutside the sliding mode |Delta_hat| stays below |G^+| rho (nu_fil is a "
            "low-pass of nu = -rho sgn(e_y)).\n")


@dataclass(frozen=True)
class BundleOptions:
    """How :func:`write_bundle` builds a bundle; checked when made (the message names the value).

    Raises
    ------
    ParameterError
        On a bad dt, method, threshold mode, threshold source or prefix.
    """

    dt: float | None = None  #: sample time [s]; default ``[simulation].dt`` of the parameters
    method: str | None = None  #: "euler" | "rk4"; default ``[simulation].method``
    #: "once" (default) or "printed", see :mod:`platoon_smo.codegen.observer`
    threshold_mode: str = "once"
    t_transient: float | None = None  #: alarm transient of the raw smo_step [s]; default :func:`default_transient`
    epsilon: float | None = None  #: boundary layer; default ``[simulation].boundary_layer``
    #: validity horizon [s] of the e1 bounds (after a trust point); default ``[simulation].t_end``
    horizon: float | None = None
    example: bool = True  #: write example_input.csv (synthetic recording) for ``make check``
    prefix: str = "smo_"  #: C symbol prefix of every exported function (acados-style model name)
    #: "trust" (default: constants of the trust-point policy, :mod:`.trust`) or "ideal" (e1(0) = 0, observer
    #: started at the true state, as `prop:err_bounds` assumes)
    thresholds: str = "trust"
    limits: Limits | None = None  #: plausibility limits; default :func:`platoon_smo.codegen.trust.physical_limits`
    window: float | None = None  #: residual window after a trust point [s]; default :mod:`.trust`'s
    hold: float | None = None  #: hold after a trust point [s]; default :mod:`.trust`'s
    #: ThresholdConstants to use instead of the above (e.g. the all-time ones of
    #: platoon_smo.proofs.trust.all_time_constants for option (b)); they then set the default configuration
    constants: object = None
    #: record of a deployment option other than the paper's T ("option", "T", "K", ...): written to design.json
    #: under "deploy", into smo_design.h's comment and as a README section; None: the paper's T
    deploy: dict | None = None
    #: add the finite-memory residual alarms of :mod:`.residual` (smo_residual.c, SMO_RESIDUALS 1)
    residuals: bool = False
    #: the residuals' leader-uncertainty model: "structured" (eta~ = (r_tau - 1)(u_{i-1} - a_{i-1})) or "paper"
    residual_eta: str = "structured"

    def __post_init__(self):
        if self.dt is not None:
            try:
                dt = float(self.dt)
            except (TypeError, ValueError):
                dt = math.nan
            if not (math.isfinite(dt) and dt > 0):
                raise ParameterError(f"--dt must be a finite number > 0 s; got {self.dt!r}")
        if self.method is not None and self.method not in METHODS:
            raise ParameterError(f"method must be one of {list(METHODS)}; got {self.method!r}")
        if self.thresholds not in THRESHOLD_SOURCES:
            raise ParameterError(f"thresholds must be one of {list(THRESHOLD_SOURCES)}; got {self.thresholds!r}")
        check_prefix(self.prefix)
        if not isinstance(self.residuals, bool):
            raise ParameterError(f"residuals must be True or False; got {self.residuals!r}")
        if self.residual_eta not in ("structured", "paper"):
            raise ParameterError(f"residual_eta must be 'structured' or 'paper'; got {self.residual_eta!r}")
        if self.threshold_mode not in THRESHOLD_MODES:
            raise ParameterError(f"threshold mode must be one of {sorted(THRESHOLD_MODES)}; "
                                 f"got {self.threshold_mode!r}")


def write_bundle(nd: NumericDesign, out_dir: str | Path, options: BundleOptions | None = None, **kw) -> dict:
    """Write the deploy bundle of one design into ``out_dir``; return its summary (design.json).

    Parameters
    ----------
    nd : NumericDesign (any T: the paper's selection, a stabilised T_K T_0, ...)
    out_dir : directory (created)
    options : :class:`BundleOptions`; or its fields as keyword arguments (``write_bundle(nd, d, dt=1e-3)``)

    Raises
    ------
    ParameterError
        On a bad option (the message names the value), or options and keyword arguments both given.
    """
    if options is not None and kw:
        raise ParameterError(f"write_bundle: pass options or keyword arguments, not both; got {sorted(kw)}")
    o = options if options is not None else BundleOptions(**kw)
    dt = float(nd.params.dt if o.dt is None else o.dt)
    method = nd.params.method if o.method is None else o.method
    if not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"--dt must be a finite number > 0 s; got {dt!r}")
    if method not in METHODS:
        raise ParameterError(f"method must be one of {list(METHODS)}; got {method!r}")
    out = Path(out_dir)
    tc, lim, pol, ideal, cfg, use_pol = _configurations(nd, o, dt)
    funcs = dict(build_functions(nd, dt, method, c_form=True))
    funcs.update(build_policy_functions(nd, pol, dt, method))
    gain, info = estimate_gain(nd)
    cfuncs = c_functions(funcs)
    files: dict[str, bytes] = dict(_generate_casadi(cfuncs, o.prefix))
    design_id = zlib.crc32(files["smo_generated.c"]) & 0xFFFFFFFF
    files["smo_design.h"] = _design_header(nd, dt, method, cfg, ideal, lim, pol, o.prefix, design_id,
                                           o.deploy, int(cfuncs["smo_gen_pre"].numel_out(0)),
                                           tuple(cfuncs["smo_gen_step"].name_in())).encode()
    values = _readme_values(nd, dt, method, cfg, info, pol.constants if use_pol else tc)
    values.update(_policy_values(pol, lim, nd, o.prefix, o.thresholds, ideal))
    for name in TEMPLATE_FILES:
        text = _fill(_template(name), values)
        if name == "README.md" and o.deploy is not None:
            text += _deploy_readme(o.deploy, _channel_names(nd))
        files[name] = text.encode()
    if o.example:
        files["example_input.csv"] = _csv(nd, example_recording(nd, dt)).encode()
    summary = _summary(nd, o, dt, method, design_id, cfuncs, funcs["smo_gen_step"], (cfg, ideal, lim, pol),
                       pol.constants if use_pol else tc, gain, info)
    if o.deploy is not None:
        summary["deploy"] = o.deploy
    summary["estimate_interval"] = _json_clean(estimate_interval(nd, dt))
    files["README.md"] += _estimate_readme(summary["estimate_interval"]).encode()
    if o.residuals:  # codegen.residual (opt-in): its C files, SMO_RESIDUALS 1 in smo_design.h, its summary
        from .residual import block_samples, residual_files, residual_readme

        res_files, summary["residuals"] = residual_files(nd.params, dt, o.residual_eta, D=block_samples(dt))
        files.update(res_files)
        files["README.md"] += residual_readme(summary["residuals"]).encode()
        files["smo_design.h"] = files["smo_design.h"].replace(b"#endif /* SMO_DESIGN_H */",
                                                              b"#define SMO_RESIDUALS 1\n\n#endif /* SMO_DESIGN_H */")
    files["design.json"] = dumps_json(summary, EXACT_SIG).encode()
    summary["files"] = {nm: hashlib.sha256(b).hexdigest() for nm, b in sorted(files.items())}
    for nm, data in sorted(files.items()):
        atomic_write_bytes(out / nm, data)
    return summary


def _configurations(nd: NumericDesign, o: BundleOptions, dt: float):
    """A bundle's constants, limits, policy, ideal and default configurations, whether the policy's is the default."""
    from platoon_smo.proofs.bounds import threshold_constants

    constants = o.constants
    if constants is None and getattr(nd, "deploy", "paper") == "stabilised":
        # option (b), the stabilised T: its thresholds hold for all time, whoever builds the bundle (simulate, faults,
        # attack re-simulation), not only `codegen --deploy stabilised`
        from platoon_smo.proofs.trust import all_time_constants

        constants = all_time_constants(nd)
    tc = threshold_constants(nd, o.horizon) if constants is None else constants
    lim = o.limits or physical_limits(nd)
    win = {} if o.window is None else {"window_s": float(o.window)}
    pol = trust_policy(nd, dt, o.horizon, limits=lim, hold_s=o.hold, **win)
    ideal = default_config(nd, o.threshold_mode, o.t_transient, o.epsilon, constants=tc, dt=dt)
    # explicit constants (option (b): valid for all time) set the configuration; else the policy's
    use_pol = o.thresholds == "trust" and constants is None
    cfg = default_config(nd, o.threshold_mode, o.t_transient, o.epsilon, constants=pol.constants, dt=dt) if use_pol \
        else ideal
    return tc, lim, pol, ideal, cfg, use_pol


def _summary(nd: NumericDesign, o: BundleOptions, dt: float, method: str, design_id: int, cfuncs: dict, step,
             configs: tuple, ctc, gain, info: dict) -> dict:
    """design.json without its file hashes: the design, dimensions, work sizes, configurations, constants, estimate."""
    cfg, ideal, lim, pol = configs
    L = layout(nd)
    return {
        "design": {"order": list(nd.order), "h": nd.h, "witness": list(nd.transformed.witness),
                   "channels": _channel_names(nd), "y_tilde": list(nd.model.outputs),
                   "x_tilde": list(nd.model.states)},
        "dt": _r(dt), "method": method, "prefix": o.prefix, "design_id": f"0x{design_id:08x}",
        "state_version": STATE_VERSION,
        "dims": {"p": L.p, "h": L.h, "n": L.n, "n_tilde": L.n_tilde, "n_delta": L.n_delta, "ns": L.ns,
                 "nev": L.nev, "npar": L.npar, "npre": int(cfuncs["smo_gen_pre"].numel_out(0)),
                 "exp_rows": EXP_ROWS},
        "work": {nm: {"sz_arg": int(f.sz_arg()), "sz_res": int(f.sz_res()), "sz_iw": int(f.sz_iw()),
                      "sz_w": int(f.sz_w()), "n_instructions": int(f.n_instructions())}
                 for nm, f in cfuncs.items()},
        "thresholds": o.thresholds,
        "default_config": {"rho": _rl(cfg.rho), "ratio": _rl(cfg.ratio), "t_bar": _rl(cfg.t_bar),
                           "epsilon": _r(cfg.epsilon), "t_transient": _r(cfg.t_transient),
                           "threshold_mode": cfg.threshold_mode, "u_lo": _rl(lim.u_lo), "u_hi": _rl(lim.u_hi),
                           "y_lo": _rl(lim.y_lo), "y_hi": _rl(lim.y_hi), "n_window": pol.n_window,
                           "n_hold": pol.n_hold, "n_short": pol.n_short, "n_reach": pol.n_reach, "n_stuck": 0,
                           "n_bridge": bridge_samples(dt), "n_age": 0},
        "ideal_config": {"ratio": _rl(ideal.ratio), "t_bar": _rl(ideal.t_bar)},
        "threshold_constants": {"e2_bar0": _rl(ctc.e2_bar0), "e2dot_bar": _rl(ctc.e2dot_bar),
                                "e2dot_under": _rl(ctc.e2dot_under), "t_bar_printed": _rl(ctc.t_bar),
                                "e1_tilde": _rl(ctc.e1_tilde), "horizon": _r(ctc.horizon),
                                "errata": list(ctc.errata)},
        "trust_policy": _json_clean(pol.report),
        "estimate": {"gain_minus_G_pinv": _rl(gain), "G": _rl(info["G"]), "G_pinv_form": _rl(info["G_pinv_form"]),
                     "forms_agree": info["forms_agree"], "rank": info["rank"], "rank_needed": info["rank_needed"]},
        "errata": list(ERRATA),
        "n_steps_example": int(round(_EXAMPLE["t_end"] / dt)) if o.example else 0,
        "step_count_nodes": int(step.n_nodes()),
    }


def _json_clean(obj):
    """Rounded (12 digits), inf as 'inf', for design.json."""
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _r(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return _json_clean(np.asarray(obj).tolist())


def _policy_values(pol: TrustPolicy, lim: Limits, nd: NumericDesign, prefix: str, thresholds: str,
                   ideal: BundleConfig) -> dict:
    """README placeholders of the fault policy."""
    chan = _channel_names(nd)
    rep = pol.report
    cfg_ratio = np.maximum(1.0, (nd.rho + pol.constants.w) / np.where(pol.sliding, nd.rho - pol.constants.w, 1.0))
    a = np.abs(np.diag(nd.A_nu))

    def tight(j):
        # fast switching (t_+ = ratio t_-): the recursion's fixed point is rho (r - 1) / (r + 1) and it is
        # approached as e^{A_nu t}; within twice the fixed point after ln((rho - hi*) / hi*) / |A_nu|
        if not pol.sliding[j]:
            return "-"
        hs = nd.rho[j] * (cfg_ratio[j] - 1) / (cfg_ratio[j] + 1)
        return "-" if hs <= 0 else f"{_r(_log((nd.rho[j] - hs) / hs) / a[j]):.3g}"

    rows = "\n".join(
        f"| {j} | `{c}` | {show(pol.w_a21[j])} | {'yes' if pol.sliding[j] else 'no (threshold +-rho)'} | "
        f"{'all time' if pol.all_time[j] else ('no guarantee' if not pol.sliding[j] else f'{show(pol.horizon)} s')} | "
        f"{tight(j)} | {show(ideal.ratio[j])} |"
        for j, c in enumerate(chan))
    lims = "\n".join(f"| `{o}` | {_r(lim.y_lo[j])} | {_r(lim.y_hi[j])} |" for j, o in enumerate(nd.model.outputs))
    lims += f"\n| `u_prev` | {_r(lim.u_lo[0])} | {_r(lim.u_hi[0])} |\n| `u` | {_r(lim.u_lo[1])} | {_r(lim.u_hi[1])} |"
    if pol.n_short == 0 and rep.get("why"):
        why = f"For this bundle n_short = 0 ({rep['why']}): every gap is long."
    elif rep.get("longer_gap_fails_by"):
        why = f"A longer gap fails because: {rep['longer_gap_fails_by']}."
    else:
        why = ""
    return {
        "PREFIX": prefix, "THRESHOLDS": thresholds, "N_WINDOW": str(pol.n_window), "N_HOLD": str(pol.n_hold),
        "N_SHORT": str(pol.n_short), "N_REACH": str(pol.n_reach), "N_BRIDGE": str(bridge_samples(pol.dt)),
        "BRIDGE_S": repr(_r(bridge_samples(pol.dt) * pol.dt)),
        "WINDOW_S": repr(_r(pol.n_window * pol.dt)), "HOLD_S": repr(_r(pol.n_hold * pol.dt)),
        "TRUST_HOLD_S": repr(_r(pol.hold_after_trust_point)), "SHORT_S": repr(_r(pol.n_short * pol.dt)),
        "SHORT_HOLD_S": repr(_r(pol.hold_after_short_gap)), "TRUST_MODES": str(pol.V.shape[1]),
        "SHORT_WHY": why, "TRUST_TABLE": rows, "LIMIT_TABLE": lims,
        "SHORT_BOUND_S": repr(_r(rep.get("short_gap_bound_s", pol.n_short * pol.dt))),
        "STATE_VERSION": str(STATE_VERSION), "EXP_ROWS": str(EXP_ROWS),
    }
