"""Option (b), platoon_smo.proofs.stabilised: K verified exactly and re-checked with numpy, bad K rejected, the T-free
rank bound on other trust-free T, the kept-mode variant, and the certified recovery time against simulation."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm, orth
from scipy.signal import place_poles

from platoon_smo.common.errors import ParameterError, SolverFailed
from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.transform import general_T
from platoon_smo.proofs import stabilised as stab_mod
from platoon_smo.proofs.rank import exact_rank
from platoon_smo.proofs.stabilised import quotient, stabilised_design, verify_K
from platoon_smo.proofs.trust import blocks_at, eoi_final_value_G, trust_modes

NUM_TOL = 1e-9


@pytest.fixture(scope="module")
def sd():
    return stabilised_design()


@pytest.fixture(scope="module")
def vals(sd):
    return parameter_values(sd.nd.model, sd.nd.params)


def _f(M):
    return np.array(sp.Matrix(M).evalf(), dtype=float)


def test_K_is_rational_and_verified_and_numpy_agrees(sd):
    assert all(isinstance(x, sp.Rational) for x in sd.K)
    assert sd.verification["ok"] is True and sd.verification["stabilised_part_decay"]["holds"] is True
    base = sd.base
    A11, A21 = _f(base.A11.subs(parameter_values(sd.nd.model, sd.nd.params))), sd.nd.A21
    AK = A11 - _f(sd.K) @ A21
    assert np.allclose(AK, sd.nd.A11, atol=1e-14)
    Ob = np.vstack([A21 @ np.linalg.matrix_power(AK, k) for k in range(5)])
    W = orth(Ob.T)
    lam = np.linalg.eigvals(W.T @ AK @ W)  # observable part
    assert lam.size == 4 and np.all(lam.real < -sd.alpha / 2), lam
    assert sd.modes.trust_free is True and set(sd.status.values()) == {"all time"}
    assert np.all(sd.constants.e2dot_under > 0)  # every channel non-vacuous for all time


def test_option_b_forgets_gap_and_v_attacks_exactly(sd):
    at = sd.attacks
    assert at.rank == 2 == sd.verification["rank_G_bound_without_trust"]
    assert [k for k, v in at.axes.items() if v["quantifiable"]] == ["u_prev", "a"]
    names = at.names
    for k in ("gap", "v"):
        assert list(at.G[:, names.index(k)]) == [0, 0, 0, 0]
    # the printed ass:polesE / F fail (the unobservable zero is excited), the observed forms hold
    v = sd.verification
    assert (v["ass:polesE"], v["ass:polesF"], v["ass:polesE_observed"], v["ass:polesF_observed"]) == \
        (False, False, True, True)


@pytest.mark.parametrize("poles", [(-1.0, -1.5, -2.0, -2.5), (-0.3, -4.0, -7.0, -12.0), (-3.0, -3.5, -0.8, -20.0)])
def test_every_trust_free_T_has_rank_G_at_most_2(sd, vals, poles):
    """T-free bound rank G <= 1 + h - dim(IC-equivalent attacks), on T_K placed independently (scipy)."""
    b = blocks_at(sd.base, vals)
    q = quotient(b)
    Kb = place_poles(_f(q["A_bar"]).T, _f(q["C_bar"]).T, list(poles)).gain_matrix.T
    K = q["Rp"] * sp.Matrix(Kb.shape[0], Kb.shape[1], lambda i, j: stab_mod._rat(Kb[i, j]))
    t = general_T(sd.base, K)
    assert trust_modes(t, vals).trust_free is True
    bt = blocks_at(t, vals)
    G = eoi_final_value_G(bt["A11"], bt["A21"], bt["F1"], bt["F2"])
    assert G is not None and exact_rank(G) <= 2


def test_bad_K_is_rejected(sd, vals):
    assert verify_K(sd.base, sp.zeros(5, 4), vals, 1.0)["ok"] is False  # the paper's T: zeros stay
    K = sp.Matrix(sd.K)
    K[0, 1], K[2, 1] = -K[0, 1], -K[2, 1]  # wrong sign on the gap injection: the gap mode goes unstable
    v = verify_K(sd.base, K, vals, 1.0)
    assert v["ok"] is False and "decay" in v["reason"]
    assert verify_K(sd.base, sd.K, vals, 50.0)["ok"] is False  # the decay asked is not reached
    assert verify_K(sd.base, sp.zeros(4, 4), vals, 1.0)["ok"] is False  # wrong shape


def test_stabilised_design_refuses_a_K_that_fails_verification(monkeypatch):
    monkeypatch.setattr(stab_mod, "lmi_injection", lambda A, C, alpha: np.zeros((A.shape[0], C.shape[0])))
    with pytest.raises(SolverFailed, match="fails the exact verification"):
        stabilised_design()


@pytest.mark.parametrize("alpha", [0, -1, float("nan"), "1"])
def test_bad_alpha(alpha):
    with pytest.raises(ParameterError, match="alpha"):
        stabilised_design(alpha=alpha)


def test_keep_undriven_keeps_v_and_its_trust():
    sd3 = stabilised_design(keep_undriven=True)
    assert sd3.verification["ok"] and sd3.verification["kept_left_invariant"] and sd3.verification["kept_undriven"]
    assert sd3.attacks.rank == 3
    assert [k for k, v in sd3.attacks.axes.items() if v["quantifiable"]] == ["u_prev", "v", "a"]
    assert sd3.status["z_v"] == "all time from a trusted start" and sd3.status["z_gap"] == "all time"
    assert [str(x) for x in sd3.modes.trust_dependent] == ["0"] and sd3.modes.names["left"] == ["a/10 + v"]
    assert (sd3.verification["ass:polesE"], sd3.verification["ass:polesF"]) == (True, True)
    assert np.all(sd3.recovery_time(np.full(5, 0.1), 1.0) == np.inf)


def test_recovery_time_is_certified_against_the_free_response(sd):
    """|A21 e^{A11 t} e1(0)| < margin after recovery_time for initial errors on the corners of the box."""
    nd = sd.nd
    e0_bar = np.array([0.5, 0.2, 0.5, 0.1, 0.2])
    margin = 0.05
    tr = sd.recovery_time(e0_bar, margin)
    assert np.all(np.isfinite(tr)) and np.all(tr > 0)
    rng = np.random.default_rng(4)
    for _ in range(20):
        e0 = e0_bar * rng.choice([-1.0, 1.0], 5)
        for j in range(nd.p):
            for t in np.linspace(tr[j], tr[j] + 20, 11):
                assert abs(nd.A21[j] @ expm(nd.A11 * t) @ e0) < margin
    assert np.all(sd.recovery_time(e0_bar, 10 * margin) <= tr)  # a larger margin never takes longer
