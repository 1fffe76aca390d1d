"""Tests of codegen's Python side: design parsing, CLI errors, default configuration, the
estimate gain and its sign (erratum thm:attack_est/sign) with the numpy reference."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from platoon_smo.cli import main
from platoon_smo.codegen.bundle import default_config, default_transient
from platoon_smo.codegen.commands import parse_design
from platoon_smo.codegen.observer import build_functions, estimate_gain, layout
from platoon_smo.codegen.reference import ReferenceObserver
from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.numeric import numeric_design


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.mark.parametrize("text, expected", [
    ("2134:3", ((2, 1, 3, 4), 3)),
    ("2,1,3,4:3", ((2, 1, 3, 4), 3)),
    (" 2, 1, 3, 4 : 3 ", ((2, 1, 3, 4), 3)),
    ("1234:0", ((1, 2, 3, 4), 0)),
    ("4321:4", ((4, 3, 2, 1), 4)),
])
def test_parse_design_accepts_both_forms(text, expected):
    assert parse_design(text, 4) == expected


@pytest.mark.parametrize("text, match", [
    ("2134", "must be ORDER:H"),
    ("abc:3", "must be ORDER:H"),
    ("", "must be ORDER:H"),
    ("2234:3", "permutation of 1..4"),
    ("213:3", "permutation of 1..4"),
    ("21345:3", "permutation of 1..4"),
    ("2134:5", "H must be in 0..4"),
])
def test_parse_design_rejects_bad_values_naming_them(text, match):
    with pytest.raises(ParameterError, match=match):
        parse_design(text, 4)


@pytest.mark.parametrize("design, needle", [
    ("2234:3", "'2234:3'"),
    ("9:1", "'9:1'"),
    ("1234:3", "ass:polesE"),  # y1 = gap: the observer does not exist (thm:obsdesign)
])
def test_cli_bad_design_exits_2_with_message(design, needle, tmp_path, capsys):
    rc = main(["codegen", "--design", design, "--out", str(tmp_path)])
    assert rc == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "smo_bundle").exists()


@pytest.mark.parametrize("flag, value", [("--dt", "0"), ("--dt", "nan"), ("--transient", "-1"),
                                         ("--epsilon", "x")])
def test_cli_bad_numbers_exit_2(flag, value, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["codegen", flag, value, "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert value in capsys.readouterr().err


def test_estimate_gain_of_chosen_design(nd):
    # hand-derived: A11^+ F1 = e_2 (the a_{i-1} mode, -1/tau_hat both in A11 and in F1), A21 e_2 =
    # [1,0,0,0]^T, F2 = [0; 5 I_3] columnwise -> G = diag(1, -5, -5, -5); estimate = -G^+ nu_fil
    gain, info = estimate_gain(nd)
    assert_allclose(info["G"], np.diag([1.0, -5.0, -5.0, -5.0]), rtol=0, atol=1e-12)
    assert info["forms_agree"] and info["rank"] == 4
    assert_allclose(gain, -np.diag([1.0, -0.2, -0.2, -0.2]), rtol=0, atol=1e-12)


def test_default_config_from_threshold_constants(nd):
    from platoon_smo.proofs.bounds import threshold_constants

    tc = threshold_constants(nd)
    cfg = default_config(nd, "once")
    under, bar = tc.e2dot_under, tc.e2dot_bar
    ok = under > 0
    assert_allclose(cfg.ratio[ok], bar[ok] / under[ok], rtol=1e-15)
    assert np.all(np.isinf(cfg.ratio[~ok]))  # no sliding guarantee -> vacuous threshold +-rho
    assert_allclose(cfg.t_bar, np.where(tc.e2_bar0 > 0, 2 * tc.e2_bar0 / np.where(ok, under, 1), 0.0), rtol=1e-15)
    printed = default_config(nd, "printed")
    assert_allclose(printed.t_bar, tc.t_bar, rtol=1e-15)
    # 5 time constants of the EOI: Table 1 A_nu = -I (sign corrected) -> 5 s
    assert default_transient(nd) == 5.0
    assert cfg.t_transient == 5.0


def test_once_margin_includes_one_sample_overshoot(nd):
    from platoon_smo.proofs.bounds import threshold_constants

    tc = threshold_constants(nd)
    dt = 1e-3
    cfg = default_config(nd, "once", dt=dt)
    j = 0  # y1 = rel_speed: the only channel with e2_bar0 > 0 (zeta1_bar = 0.3, Table 1)
    assert_allclose(cfg.t_bar[j], 2 * (tc.e2_bar0[j] + tc.e2dot_bar[j] * dt) / tc.e2dot_under[j], rtol=1e-15)
    assert cfg.t_bar[j] > default_config(nd, "once").t_bar[j]


@pytest.mark.parametrize("kw, match", [({"threshold_mode": "both"}, "threshold mode"),
                                       ({"dt": -1.0}, "dt"),
                                       ({"t_transient": float("nan")}, "transient"),
                                       ({"epsilon": -1.0}, "epsilon")])
def test_default_config_rejects_bad_values(nd, kw, match):
    with pytest.raises(ParameterError, match=match):
        default_config(nd, **kw)


@pytest.mark.parametrize("dt, method, match", [(0.0, "rk4", "dt"), (float("inf"), "rk4", "dt"),
                                               (1e-3, "rk45", "method")])
def test_build_functions_rejects_bad_arguments(nd, dt, method, match):
    with pytest.raises(ParameterError, match=match):
        build_functions(nd, dt, method)


def test_functions_have_named_inputs_and_outputs(nd):
    f = build_functions(nd, 1e-3, "euler")["smo_gen_step"]
    assert f.name_in() == ["s", "ev", "u_a", "y_meas", "par"]
    assert "nu_fil" in f.name_out() and "thr_lo" in f.name_out()
    assert f.is_a("SXFunction")
    L = layout(nd)
    assert (f.size1_in(0), f.size1_in(1), f.size1_in(4)) == (L.ns, L.nev, L.npar)


def _plant_run(nd, dt, T, d_u=0.0, d_y=np.zeros(4), t_att=1.0):
    """Noise-free closed loop (leader at constant speed) with constant attacks from t_att."""
    from platoon_smo.codegen.bundle import _numeric_model

    prm = nd.params
    A, B, E, C, ct = _numeric_model(nd)
    x = np.array([prm.initial[k] for k in nd.model.states])
    U, Y = [], []
    for k in range(int(round(T / dt))):
        on = k * dt >= t_att
        y = C @ x + ct + (d_y if on else 0.0)
        u_prev = 0.0
        u = u_prev + prm.kp * (y[0] - prm.r - prm.h_ref * y[2]) + prm.kd * y[1]
        U.append([u_prev + (d_u if on else 0.0), u])
        Y.append(y)
        eta = (prm.r_tau - 1) * (u_prev - x[2])
        x = x + dt * (A @ x + B @ np.array([u_prev, u]) + E[:, 0] * eta)
    return np.array(U), np.array(Y)


@pytest.mark.parametrize("d_u, d_y, idx", [
    (1.0, [0, 0, 0, 0], 0),      # Delta u on the received u_{i-1}
    (0.0, [0.5, 0, 0, 0], 1),    # Delta y2 on the gap
    (0.0, [0, 0, 0, -0.7], 3),   # Delta y2 on the acceleration
])
def test_estimate_has_the_corrected_sign(nd, d_u, d_y, idx):
    """Delta_hat = -G^+ nu_fil converges to +Delta (the printed +G^+ nu_fil gives -Delta)."""
    dt = 1e-3
    U, Y = _plant_run(nd, dt, 8.0, d_u, np.array(d_y, float))
    ref = ReferenceObserver(nd, dt, "rk4")
    par = default_config(nd, t_transient=0.0).par()
    s, ev = ref.init(*ref.guess(Y[0]), par)
    out = ref.run(s, ev, U, Y, par)
    applied = np.zeros(4)
    applied[idx] = d_u if idx == 0 else d_y[nd.order[idx] - 1]
    # tolerance: the O(rho dt) bias of a sampled sliding mode (nu held over one sample), plus the
    # EOI transient e^{-7} of the 7 s after the attack (time constant 1/|A_nu| = 1 s)
    tol = 1.5 * nd.rho.max() * dt + np.exp(-7.0) * np.abs(applied).max()
    assert_allclose(out["estimate"][-1], applied, rtol=0, atol=tol)
