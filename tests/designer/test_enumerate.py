"""The design space: 120 designs, ordering invariance, the chosen design, a second model by hand."""


from platoon_smo.designer.enumerate import (
    ASSUMPTIONS,
    choose_design,
    chosen_design,
    clear_caches,
    enumerate_designs,
    evaluate_design,
    ordering_classes,
)
from platoon_smo.designer.model import cacc2, cacc2_no_accel, cacc2_printed
from platoon_smo.designer.summary import design_space_json, design_space_markdown


def test_120_designs(space):
    assert len(space.designs) == 120  # (p + 1) * p! with p = 4
    assert len({(d.order, d.h) for d in space.designs}) == 120


def test_order_within_y1_and_y2_changes_no_verdict(space):
    classes = ordering_classes(space.designs)
    assert len(classes) == 16  # one class per subset of outputs kept in y1
    assert all(c["uniform"] for c in classes), [c["y1"] for c in classes if not c["uniform"]]


def test_chosen_design_is_derived_by_the_rule(space):
    chosen = choose_design(space.designs)
    assert (chosen.order, chosen.h) == ((2, 1, 3, 4), 3)  # paper, Sec. V
    assert chosen.witness("selection")["all"] == ["p_prev", "a_prev", "p", "v", "a"]


def test_chosen_design_without_the_design_space_is_the_rules_choice():
    """chosen_design evaluates designs in the rule's order up to the first admissible one: the design the whole
    space chooses, for the paper's model and for one without the acceleration sensor (none admissible there or
    another h: whatever the space says)."""
    for model in (cacc2(), cacc2_no_accel()):
        clear_caches()
        lazy = chosen_design(model)
        full = enumerate_designs(model).chosen
        assert (lazy is None) == (full is None)
        if full is not None:
            assert (lazy.order, lazy.h) == (full.order, full.h)
            assert lazy.witness("selection") == full.witness("selection")
    clear_caches()


def test_chosen_design_poles(space):
    d = space.get((2, 1, 3, 4), 3)
    m = next(m for m in d.members["selection"] if m.all_hold)
    assert [str(p) for p in m.polesE.poles] == ["-1/(r_tau*tau_prev)"]
    assert m.rank.rank == 4


def test_selection_family_polesE_iff_y1_contains_rel_speed(space):
    # thm:obsdesign's statement, in the selection family (hand argument in docs: a_{i-1} drives the
    # integrator v_{i-1} inside x1 unless v_{i-1} is recovered from the unfiltered rel_speed)
    for d in space.designs:
        assert d.family_verdict("selection")["ass:polesE"] == (2 in d.ext.y1), (d.order, d.h)


def test_min_norm_family_polesE_iff_y1_contains_rel_speed_and_v(space):
    # min-norm x1 mixes v_{i-1} + v_i unless both velocities are unfiltered outputs
    for d in space.designs:
        assert d.family_verdict("min_norm")["ass:polesE"] == ({2, 3} <= set(d.ext.y1)), (d.order, d.h)


def test_polesE_equals_polesF_for_every_member(space):
    # F_e and E_e share their column space (F = -E, zeta_2 and Delta_y2 both through -A_f)
    for d in space.designs:
        for fam in d.members.values():
            for m in fam:
                assert m.polesE.verdict == m.polesF.verdict and m.polesE.poles == m.polesF.poles


def test_numeric_cross_check_agrees_everywhere(space):
    bad = [(d.order, d.h, m.witness, m.numeric) for d in space.designs for f in d.members.values() for m in f
           if not m.numeric["agrees"]]
    assert not bad


def test_edge_cases_h0_and_h4(space):
    h0 = space.get((1, 2, 3, 4), 0)
    assert all(h0.family_verdict(f)["all"] for f in ("selection", "min_norm"))
    h4 = space.get((1, 2, 3, 4), 4)
    v = h4.family_verdict("selection")
    assert v["ass:polesE"] is False and v["ass:rank"] is False
    assert h4.members["selection"][0].rank.rank == 4  # p = 4 < 1 + h = 5


def test_printed_output_signs_give_the_same_verdicts():
    for order in [(2, 1, 3, 4), (1, 3, 4, 2), (3, 4, 1, 2)]:
        for h in (1, 3):
            a, b = evaluate_design(cacc2(), order, h), evaluate_design(cacc2_printed(), order, h)
            for f in ("selection", "min_norm"):
                assert a.family_verdict(f) == b.family_verdict(f)


# --- a second model whose verdicts are derived by hand ------------------------------------------
# Car i without an acceleration sensor: y~ = [gap, rel_speed, v_i], p = 3, (p+1) p! = 24 designs.
# Hand derivation (same argument as for the full model): a_{i-1} is never measured, so it is always a
# coordinate of x1 and E1 = F1 = -e_{a_{i-1}} / tau_hat.  In the selection family, v_{i-1} is eliminated
# from x1 exactly when rel_speed is unfiltered (in y1); then a_{i-1} drives nothing inside x1 and the only
# pole is -1/tau_hat; otherwise v_{i-1} is in x1, a_{i-1} -> v_{i-1} -> p_{i-1} gives poles {0, 0, -1/tau_hat}.
# In the min-norm family x1 contains (v_{i-1} + v_i) unless both velocities are unfiltered.
# ass:rank for h = 0: G = A21 A11^+ F1 - F2 = e_{rel_speed} (rank 1 = 1 + h) for y1 = all outputs.
def test_second_model_hand_derived(space_no_accel):
    ds = space_no_accel.designs
    assert len(ds) == 24
    for d in ds:
        assert d.family_verdict("selection")["ass:polesE"] == (2 in d.ext.y1)
        assert d.family_verdict("min_norm")["ass:polesE"] == ({2, 3} <= set(d.ext.y1))
    assert sum(d.family_verdict("selection")["ass:polesE"] for d in ds) == 6 + 2 + 2 + 2
    assert sum(d.family_verdict("min_norm")["ass:polesE"] for d in ds) == 6 + 2
    h0 = space_no_accel.get((1, 2, 3), 0)
    assert {m.rank.rank for m in h0.members["selection"]} == {1}
    assert all(c["uniform"] for c in ordering_classes(ds))
    chosen = choose_design(ds)
    # largest h with the observer and the quantifiable class: only rel_speed unfiltered
    assert (chosen.order, chosen.h) == ((2, 1, 3), 2)


def test_json_and_markdown(space):
    doc = design_space_json(space)
    assert len(doc["designs"]) == 120 and doc["chosen"] == {**doc["chosen"], "order": [2, 1, 3, 4], "h": 3}
    d0 = doc["designs"][0]
    for key in ("order", "h", "y1", "y2", "selection", "min_norm"):
        assert key in d0
    for fam in ("selection", "min_norm"):
        assert set(ASSUMPTIONS) <= set(d0[fam])
        assert all(isinstance(d0[fam][a], bool) for a in ASSUMPTIONS)
    md = design_space_markdown(space)
    assert md.count("\n| [") == 16 and "Ordering invariance: **holds**" in md


def test_sensor_set_from_the_parameter_file(space_no_accel):
    # examples/no_accel.toml: model cacc2 with sensors [gap, rel_speed, v]; no code change needed
    from pathlib import Path

    from platoon_smo.designer.enumerate import enumerate_designs
    from platoon_smo.designer.model import model_for
    from platoon_smo.designer.params import load_params

    params = load_params(Path(__file__).resolve().parents[2] / "examples" / "no_accel.toml")
    model = model_for(params)
    assert model.outputs == ("gap", "rel_speed", "v")
    space = enumerate_designs(model, params, progress=False)
    assert len(space.designs) == 24
    ref = {(d.order, d.h): d.signature() for d in space_no_accel.designs}
    assert all(ref[(d.order, d.h)] == d.signature() for d in space.designs)
    assert all(m.numeric["agrees"] for d in space.designs for ms in d.members.values() for m in ms)
