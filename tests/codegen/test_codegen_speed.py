"""The faster C step computes exactly what the step of codegen.observer computes.

The speed changes: the step's subexpressions of the configuration alone (exp(A_nu,jj t_bar_j), ...) are
computed once per configuration (codegen.bundle.split_parametric, smo_state.pre), so are the event logic's
exponentials of a period of n = 0..EXP_ROWS-1 samples (smo_gen_exp tabulated into smo_state.exp_tab; a
longer period is evaluated on demand), the finiteness checks are one accumulation per vector, the shared
library is built with -fno-semantic-interposition, and ``make native`` builds an opt-in
-O3 -march=native library.  Every comparison here is bit for bit
(np.array_equal, no tolerance): the oracle is CasADi's own evaluation of the unsplit
``smo_gen_step`` of :func:`platoon_smo.codegen.observer.build_functions` (the same operations in the same
order as the generated C, with the same libm), which the C step matched bit for bit before the change.
"""

from __future__ import annotations

import ctypes as C
import math
import shutil

import numpy as np
import pytest

from platoon_smo.codegen.binding import Observer
from platoon_smo.codegen.bundle import EXP_ROWS, c_functions, split_parametric
from platoon_smo.codegen.observer import build_functions, layout
from platoon_smo.common.errors import SignalError
from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")

DT, METHOD = 1e-4, "rk4"
MODES = [("once", 0.0), ("printed", 0.0), ("once", 0.05)]


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def step(nd):
    return build_functions(nd, DT, METHOD)["smo_gen_step"]


@pytest.fixture(scope="module")
def bundle(nd, tmp_path_factory, built_bundle):
    d = tmp_path_factory.mktemp("bundle_speed")
    built_bundle(d, nd, ["libsmo.so", "native"], dt=DT, method=METHOD)
    return d


@pytest.fixture(scope="module", params=["libsmo.so", "libsmo_native.so"])
def lib(request, bundle):
    return bundle / request.param


#: periods k - k_start of the random states: 0, the table's rows and its edge, beyond it (on demand), long
PERIODS = [0, 1, 2, 3, 7, EXP_ROWS - 1, EXP_ROWS, EXP_ROWS + 1, 500, None]


def _random_state(rng, L, par):
    """A random (s, ev): random signs, event history and thresholds inside +-rho; per channel a period
    k - k_start from PERIODS (None: uniform in [0, k])."""
    rho = par[:L.p]
    s = rng.normal(0.0, 3.0, L.ns)
    s[L.s_slices()["nu_fil"]] = rng.uniform(-1, 1, L.p) * rho
    k = float(rng.integers(EXP_ROWS + 2, 10_000))
    last = rng.choice([-1.0, 0.0, 1.0], L.p)
    n = [PERIODS[i] for i in rng.integers(0, len(PERIODS), L.p)]
    kst = np.array([np.floor(rng.uniform(0, k)) if m is None else k - min(m, k) for m in n])
    thr = [sgn * rng.uniform(0.0, 1.0, L.p) * rho for sgn in (1, -1, 1, -1)]
    return s, np.concatenate([[k], last, kst, *thr])


def _outs(f, *args):
    return [np.asarray(x, dtype=float).ravel() for x in f(*args)]


@pytest.mark.parametrize("mode, eps", MODES)
def test_split_step_is_the_step_bit_for_bit(nd, step, mode, eps):
    """CasADi: smo_gen_step(s, ev, u, y, par, smo_gen_pre(par)) == the unsplit step, every output."""
    fast, pre = split_parametric(step)
    L = layout(nd)
    assert fast.n_instructions() < step.n_instructions()
    rng = np.random.default_rng(13)
    for i in range(100):
        par = np.concatenate([rng.uniform(0.5, 5.0, L.p), rng.choice([1.0, 2.5, math.inf], L.p),
                              rng.choice([0.0, 0.3, math.inf], L.p), [eps, 0.0, {"printed": 0, "once": 1}[mode]]])
        s, ev = _random_state(rng, L, par)
        u, y = rng.normal(0.0, 2.0, 2), rng.normal(0.0, 3.0, L.p)
        a = _outs(step, s, ev, u, y, par)
        b = _outs(fast, s, ev, u, y, par, np.asarray(pre(par)).ravel())
        for name, x, z in zip(step.name_out(), a, b):
            assert np.array_equal(x, z, equal_nan=True), f"sample {i}: {name}"


@pytest.fixture(scope="module")
def c_form(nd):
    """The functions as the bundle generates them (codegen.bundle.c_functions)."""
    return c_functions(build_functions(nd, DT, METHOD, c_form=True))


@pytest.mark.parametrize("mode, eps", MODES)
def test_tabulated_exponentials_are_the_step_bit_for_bit(nd, step, c_form, mode, eps):
    """CasADi: the C form of the step fed smo_gen_exp(k - k_start, par) and smo_gen_pre(par) == the unsplit
    step, every output, for periods 0, in the table, at its edge and beyond; a table row (smo_gen_exp at
    n = i on every channel, as smo_api.c fills smo_state.exp_tab) is the same function at the same n."""
    fast, gexp, gpre = c_form["smo_gen_step"], c_form["smo_gen_exp"], c_form["smo_gen_pre"]
    assert fast.name_in() == ["s", "ev", "u_a", "y_meas", "par", "ex", "pre"]
    L = layout(nd)
    ks = L.ev_slices()
    rng = np.random.default_rng(1313)
    seen = set()
    for i in range(200):
        par = np.concatenate([rng.uniform(0.5, 5.0, L.p), rng.choice([1.0, 2.5, math.inf], L.p),
                              rng.choice([0.0, 0.3, math.inf], L.p), [eps, 0.0, {"printed": 0, "once": 1}[mode]]])
        s, ev = _random_state(rng, L, par)
        u, y = rng.normal(0.0, 2.0, 2), rng.normal(0.0, 3.0, L.p)
        n = ev[0] - ev[ks["k_start"]]
        seen.update(int(m) for m in n)
        ex = np.asarray(gexp(n, par)).ravel()
        tab = np.array([np.asarray(gexp(np.full(L.p, float(m)), par)).ravel() for m in n])
        assert np.array_equal(ex, np.concatenate([tab[np.arange(L.p), np.arange(L.p)],
                                                  tab[np.arange(L.p), L.p + np.arange(L.p)]]), equal_nan=True)
        a = _outs(step, s, ev, u, y, par)
        b = _outs(fast, s, ev, u, y, par, ex, np.asarray(gpre(par)).ravel())
        for name, x, z in zip(step.name_out(), a, b):
            assert np.array_equal(x, z, equal_nan=True), f"sample {i}: {name}"
    assert {0, EXP_ROWS - 1, EXP_ROWS}.issubset(seen)


@pytest.mark.parametrize("mode, eps", MODES)
def test_c_step_equals_casadi_step_bit_for_bit(nd, step, lib, mode, eps):
    obs = Observer(lib)
    L = layout(nd)
    obs.init(xtilde0=np.zeros(L.n_tilde), z0=np.zeros(L.h), threshold_mode=mode, epsilon=eps, t_transient=0.0)
    par = obs.par()
    rng = np.random.default_rng(20261216)
    n_numeric = 0
    for i in range(300):
        s, ev = _random_state(rng, L, par)
        u, y = rng.normal(0.0, 2.0, 2), rng.normal(0.0, 3.0, L.p)
        obs.set_internal(s, ev)
        r = dict(zip(step.name_out(), _outs(step, s, ev, u, y, par)))
        if not (np.all(np.isfinite(r["s_next"])) and np.all(np.isfinite(r["ev_next"]))):
            # a flip after a period of 0 samples with ratio = inf: t_+ = inf * 0 = NaN in the reference too
            # (never in operation: k_start = k only while the last sign is 0); the C step refuses it
            before = obs.state_bytes()
            assert obs.step_code(u, y) == -5 and obs.state_bytes() == before, f"sample {i}"
            n_numeric += 1
            continue
        c = obs.step(u, y)
        cs, cev = obs.get_internal()
        assert np.array_equal(cs, r["s_next"]) and np.array_equal(cev[1:], r["ev_next"][1:]), f"sample {i}"
        for rk, ck in (("nu_fil", "nu_fil"), ("thr_hi", "threshold"), ("thr_lo", "threshold_lo"),
                       ("estimate", "estimate"), ("xhat", "xhat"), ("e_y", "e_y"), ("nu", "nu")):
            assert np.array_equal(np.atleast_1d(c[ck]), r[rk]), f"sample {i}: {rk}"
    # at most a tenth of the 300 random samples may be the refused NaN case, so that the bit-for-bit
    # comparison above still covers most of them (the seed gives a handful)
    assert n_numeric <= 300 // 10, n_numeric


def _fnv(b: bytes, n: int) -> int:
    """FNV-1a of smo_state without its checksum field (bytes 12..15), as smo_api.c."""
    h = 2166136261
    for i, x in enumerate(b[:n]):
        if 12 <= i < 16:
            continue
        h ^= x
        h = (h * 16777619) & 0xFFFFFFFF
    return h


def _recording(bundle, n=None):
    rows = np.loadtxt(bundle / "example_input.csv", delimiter=",", skiprows=1)
    rows = rows if n is None else rows[:n]
    return np.ascontiguousarray(rows[:, 1:3]), np.ascontiguousarray(rows[:, 3:])


def test_c_run_equals_casadi_trajectory_bit_for_bit(bundle, step, lib):
    """smo_run over the example recording (through the attack) against the unsplit step looped in Python."""
    U, Y = _recording(bundle, 4000)
    obs = Observer(lib)
    obs.init(y_meas=Y[0])
    par = obs.par()
    s, ev = obs.get_internal()
    out = obs.run(U, Y)
    nu_fil = np.empty((len(U), obs.p))
    for k in range(len(U)):
        r = _outs(step, s, ev, U[k], Y[k], par)
        nu_fil[k] = r[6]
        s, ev = r[0], r[1]
    cs, cev = obs.get_internal()
    assert np.array_equal(out["nu_fil"], nu_fil)
    assert np.array_equal(cs, s) and np.array_equal(cev, ev)


def test_native_library_equals_portable_one_under_faults(bundle):
    """smo_run_update (fault policy: gaps, NaN, implausible samples, trust points) in both builds, bit for bit."""
    U, Y = _recording(bundle)
    U, Y = U.copy(), Y.copy()
    rng = np.random.default_rng(7)
    Y[rng.integers(0, len(Y), 40), rng.integers(0, Y.shape[1], 40)] = math.nan
    Y[5000:5300] = math.nan  # a long gap: trust point after it
    Y[9000:9004, 0] = 1e9  # implausible
    U[12000, 1] = math.inf
    res, states = [], []
    for name in ("libsmo.so", "libsmo_native.so"):
        obs = Observer(bundle / name)
        obs.init(y_meas=Y[0])
        res.append(obs.run_update(U, Y))
        states.append(obs.state_bytes())
    assert states[0] == states[1]
    for f in res[0]:
        assert np.array_equal(res[0][f], res[1][f], equal_nan=True), f
    assert (res[0]["events"] & 8).any()  # a trust point was exercised


def test_nonfinite_wins_over_implausible(bundle):
    """One accumulation for finiteness keeps the order of the checks: NaN anywhere -> SMO_ERR_NONFINITE."""
    obs = Observer(bundle / "libsmo.so")
    U, Y = _recording(bundle, 10)
    obs.init(y_meas=Y[0])
    before = obs.state_bytes()
    u, y = U[1].copy(), Y[1].copy()
    u[0] = 1e9  # implausible
    y[3] = math.nan
    assert obs.step_code(u, y) == -2
    y[3] = Y[1, 3]
    assert obs.step_code(u, y) == -8  # SMO_ERR_IMPLAUSIBLE
    assert obs.state_bytes() == before


@pytest.mark.parametrize("field", ["pre", "exp_tab"])
def test_restore_rejects_a_state_whose_pre_disagrees_with_its_configuration(bundle, field):
    """smo_state.pre and smo_state.exp_tab are derived from par; a checkpoint with another value in either
    (checksum matching) is corrupt."""
    obs = Observer(bundle / "libsmo.so")
    U, Y = _recording(bundle, 100)
    obs.init(y_meas=Y[0])
    obs.run(U, Y)
    ck = bytearray(obs.save())
    obs.restore(bytes(ck))  # the untampered checkpoint is accepted
    st = obs.State.from_buffer(ck)
    if field == "pre":
        st.pre[0] = np.nextafter(st.pre[0], math.inf)
    else:
        st.exp_tab[1][0] = np.nextafter(st.exp_tab[1][0], math.inf)
    st.checksum = _fnv(bytes(ck), C.sizeof(obs.State))
    with pytest.raises(SignalError, match="SMO_ERR_CHECKPOINT"):
        obs.restore(bytes(ck))


def test_exp_table_is_smo_gen_exp_at_each_period(bundle, c_form):
    """smo_state.exp_tab row n == smo_gen_exp(n, par) evaluated by CasADi, for a non-default configuration."""
    obs = Observer(bundle / "libsmo.so")
    L_p = obs.p
    obs.init(xtilde0=np.zeros(obs.nxt), z0=np.zeros(obs.h), ratio=[1.0, 2.5, math.inf, 1.7])
    par = obs.par()
    tab = np.array(obs.state().exp_tab)
    assert tab.shape == (EXP_ROWS, 2 * L_p) and obs.exp_rows == EXP_ROWS
    for n in range(EXP_ROWS):
        ref = np.asarray(c_form["smo_gen_exp"](np.full(L_p, float(n)), par)).ravel()
        assert np.array_equal(tab[n], ref, equal_nan=True), n


def test_restored_checkpoint_continues_bit_for_bit(bundle, step, lib):
    """A checkpoint saved mid-recording and restored into a fresh observer: smo_run (the raw step) from there
    equals the unsplit step looped in CasADi from the saved state (the table is recomputed and checked)."""
    U, Y = _recording(bundle, 6000)
    a = Observer(lib)
    a.init(y_meas=Y[0])
    a.run(U[:3000], Y[:3000])
    ck = a.save()
    b = Observer(lib)
    b.restore(ck)
    par = b.par()
    s, ev = b.get_internal()
    out = b.run(U[3000:], Y[3000:])
    nu_fil = np.empty((3000, b.p))
    for k in range(3000):
        r = _outs(step, s, ev, U[3000 + k], Y[3000 + k], par)
        nu_fil[k] = r[6]
        s, ev = r[0], r[1]
    cs, cev = b.get_internal()
    assert np.array_equal(out["nu_fil"], nu_fil)
    assert np.array_equal(cs, s) and np.array_equal(cev, ev)


def test_integer_counter_is_authoritative_over_ev(bundle, step):
    """smo_step reads ev in place unless ev[k] disagrees with the integer counter (memory corruption): then
    the step runs on a copy with ev[k] = k, as before, and the stored ev is left as it was on failure."""
    obs = Observer(bundle / "libsmo.so")
    U, Y = _recording(bundle, 200)
    obs.init(y_meas=Y[0])
    obs.run(U[:100], Y[:100])
    par = obs.par()
    s, ev = obs.get_internal()
    live = obs.State.from_buffer(obs._state)
    assert live.k == 100 and live.ev[0] == 100.0
    live.ev[0] = 7.0  # corrupt the mirror only
    out = obs.step(U[100], Y[100])
    r = dict(zip(step.name_out(), _outs(step, s, ev, U[100], Y[100], par)))
    cs, cev = obs.get_internal()
    assert np.array_equal(cs, r["s_next"]) and np.array_equal(cev, r["ev_next"])
    assert np.array_equal(out["nu_fil"], r["nu_fil"]) and live.k == 101
