"""Exact rank decisions behind `ass:rank` and `lem:equivalent`, shared by the claims, verify and codegen.

Symbols: A11, A21, F1, F2 of eq. (SMO_system); G = A21 A11^+ F1 - F2 as printed in `ass:rank`
(:func:`G_matrix`) and the basis-invariant final-value form G = -A21 L_F - F2 with
L_F = lim_{s->0} (sI - A11)^-1 F1 (:func:`final_value_G`, erratum ``ass:rank/basis``); the T-free
bounds :func:`rank_bound` and :func:`transfer_rank` (normal rank of C_e (sI - A_e)^-1 F_e).
Ranks of rational-function matrices are generic: they hold off the degenerate set of the parameters.

T = [[M, -M K], [0, I]] T_0 changes the blocks of a base T_0 as :func:`blocks_MK` says.  ass:rank is decided
for *some* T of each design by :func:`decide_rank` (False where min(r_bar, r_P) < 1 + h, True with an
exact witness T that satisfies ass:polesF, None otherwise; :func:`general_rank_decisions` for every design),
and :func:`decided_general_family` writes those decisions into the general family of
:mod:`platoon_smo.proofs.general_T`.  :func:`search_rank_witness` searches (M, K) for the printed A11^+
form (the evidence of erratum ``ass:rank/basis``).
"""

from __future__ import annotations

import random

import sympy as sp

from platoon_smo.common.errors import AssumptionViolated
from platoon_smo.designer.assumptions import generic_rank, pair_poles, pinv
from platoon_smo.designer.extended import ExtendedSystem
from platoon_smo.designer.transform import Transformed, min_norm, selection_family
from platoon_smo.proofs.derive import final_value_operator
from platoon_smo.proofs.derive import s as _s

from .evidence import fmt
from .general_T import entry_base, entry_K

__all__ = ["exact_rank", "G_matrix", "rank_bound", "final_value_G", "transfer_rank", "common_kernel",
           "blocks_at", "blocks_MK", "printed_G", "final_G", "search_rank_witness", "witness_candidates",
           "decide_rank", "general_rank_decisions", "decided_general_family", "SEARCH_SEED", "SEARCH_TRIALS"]

#: seed and number of trials of the (M, K) witness search (deterministic)
SEARCH_SEED = 0
SEARCH_TRIALS = 40


def exact_rank(M: sp.Matrix) -> int:
    """Exact rank over the field of the entries (rationals or rational functions).

    The designer's :func:`~platoon_smo.designer.assumptions.generic_rank` (memoised conversions).
    """
    return generic_rank(sp.Matrix(M))


def G_matrix(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix) -> sp.Matrix:
    """G = A21 A11^+ F1 - F2 of `ass:rank` (exact Moore-Penrose pseudo-inverse; -F2 when x1 is empty)."""
    A11, A21, F1, F2 = (sp.Matrix(X) for X in (A11, A21, F1, F2))
    if A11.rows == 0:
        return -F2
    return (A21 * pinv(A11) * F1 - F2).applyfunc(sp.cancel)


def rank_bound(A_e: sp.Matrix, F_e: sp.Matrix, C_e: sp.Matrix) -> tuple[int, sp.Matrix]:
    """r_bar = rank [C_e F_e, C_e A_e N], N a basis of null(C_e): rank G <= r_bar for every admissible T.

    Examples
    --------
    Double integrator, position measured, attack on the force (textbook):

    >>> r, W = rank_bound(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]), sp.Matrix([[1, 0]]))
    >>> r
    1
    """
    A_e, F_e, C_e = (sp.Matrix(X) for X in (A_e, F_e, C_e))
    ns = C_e.nullspace()
    N = sp.Matrix.hstack(*ns) if ns else sp.zeros(C_e.cols, 0)
    W = sp.Matrix.hstack(C_e * F_e, (C_e * A_e * N).applyfunc(sp.cancel))
    return exact_rank(W), W


def final_value_G(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix) -> sp.Matrix | None:
    """G = -A21 L_F - F2, L_F = lim_{s->0} (sI - A11)^-1 F1 (thm:attack_est's G); None unless ass:polesF holds.

    Invariant under x1 -> M x1 (A11 -> M A11 M^-1, A21 -> A21 M^-1, F1 -> M F1); -F2 when x1 is empty.

    Examples
    --------
    Double integrator, x1 = vel, position measured (A11 = 0: no final value), and with K = 1 (A11 = -1):

    >>> final_value_G(sp.Matrix([[0]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]])) is None
    True
    >>> final_value_G(sp.Matrix([[-1]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    Matrix([[-1]])
    """
    A11, A21, F1, F2 = (sp.Matrix(X) for X in (A11, A21, F1, F2))
    if A11.rows == 0:
        return -F2
    # erratum ass:rank/basis: the printed A21 A11^+ F1 - F2 depends on the basis of x1 (A11 singular)
    if pair_poles(A11, F1).verdict is not True:
        return None
    try:
        L = final_value_operator(A11, F1)
    except AssumptionViolated:  # pragma: no cover - excluded by ass:polesF
        return None
    return (-A21 * L - F2).applyfunc(sp.cancel)


def transfer_rank(A_e: sp.Matrix, F_e: sp.Matrix, C_e: sp.Matrix) -> int:
    """r_P = normal rank of C_e (sI - A_e)^-1 F_e = rank [[sI - A_e, F_e], [C_e, 0]] - n (Rosenbrock), exact.

    T-free upper bound of the rank of the final-value G for every T (module docstring).

    Examples
    --------
    Double integrator, position measured, force attacked: 1/s^2 has rank 1; two copies of the same
    attack column give rank 1, not 2:

    >>> A, C = sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[1, 0]])
    >>> transfer_rank(A, sp.Matrix([0, 1]), C), transfer_rank(A, sp.Matrix([[0, 0], [1, 1]]), sp.eye(2))
    (1, 1)
    """
    A_e, F_e, C_e = (sp.Matrix(X) for X in (A_e, F_e, C_e))
    n = A_e.rows
    R = sp.Matrix.vstack(sp.Matrix.hstack(_s * sp.eye(n) - A_e, F_e),
                         sp.Matrix.hstack(C_e, sp.zeros(C_e.rows, F_e.cols)))
    return exact_rank(R) - n


def common_kernel(ext: ExtendedSystem) -> sp.Matrix:
    """A basis of null([A_e; C_e]): unobservable modes at s = 0, eigenvectors of A11 at 0 for every T.

    v with A_e v = 0, C_e v = 0 is v = T^-1 [w; 0] for every admissible T, and then A11 w = 0, A21 w = 0.
    """
    M = sp.Matrix.vstack(sp.Matrix(ext.A_e), sp.Matrix(ext.C_e))
    ns = M.nullspace()
    return sp.Matrix.hstack(*ns) if ns else sp.zeros(ext.n, 0)


# --------------------------------------------------------------------------- blocks of T = [[M, -M K], [0, I]] T_0

def blocks_at(t: Transformed, vals) -> dict[str, sp.Matrix]:
    """A11, A21, E1, E2, F1, F2 of ``t`` at the (exact) parameter values ``vals``."""
    return {k: sp.Matrix(getattr(t, k)).xreplace(vals) for k in ("A11", "A21", "E1", "E2", "F1", "F2")}


def blocks_MK(b: dict, M: sp.Matrix, K: sp.Matrix) -> dict[str, sp.Matrix]:
    """Blocks for T = [[M, -M K], [0, I]] T_0: A11 -> M (A11 - K A21) M^-1, A21 -> A21 M^-1, F1 -> M (F1 - K F2)."""
    Mi = M.inv()
    out = {"A11": M * (b["A11"] - K * b["A21"]) * Mi, "A21": b["A21"] * Mi,
           "F1": M * (b["F1"] - K * b["F2"]), "F2": b["F2"]}
    if "E1" in b:
        out.update({"E1": M * (b["E1"] - K * b["E2"]), "E2": b["E2"]})
    return out


def printed_G(b: dict) -> sp.Matrix:
    """:func:`G_matrix` (printed A11^+ form) of a block dict."""
    return G_matrix(b["A11"], b["A21"], b["F1"], b["F2"])


def final_G(b: dict) -> sp.Matrix | None:
    """:func:`final_value_G` of a block dict (None unless ass:polesF holds)."""
    return final_value_G(b["A11"], b["A21"], b["F1"], b["F2"])


def search_rank_witness(base: Transformed, vals, required: int, seed: int = SEARCH_SEED,
                        trials: int = SEARCH_TRIALS) -> dict | None:
    """Deterministic search of T = [[M, -M K], [0, I]] T_0 (integer M, K in -3..3) with printed rank = ``required``.

    The printed rank is rank(A21 A11^+ F1 - F2) (:func:`G_matrix`), exact at ``vals``.  Returns
    {"base_S", "M", "K", "rank", "trial"} as strings/ints, or None.  Used only as evidence of erratum
    ``ass:rank/basis`` (the printed rank changes with M).
    """
    b = blocks_at(base, vals)
    n1, p = b["A11"].rows, b["A21"].rows
    rng = random.Random(seed)
    for trial in range(trials):
        M = sp.Matrix(n1, n1, lambda i, j: rng.randint(-3, 3))
        K = sp.Matrix(n1, p, lambda i, j: rng.randint(-3, 3)) if trial % 2 else sp.zeros(n1, p)
        if M.det() == 0:
            continue
        r = exact_rank(printed_G(blocks_MK(b, M, K)))
        if r == required:
            return {"base_S": list(base.witness), "M": fmt(M), "K": fmt(K), "rank": r, "trial": trial}
    return None


# --------------------------------------------------------------------------- ass:rank for some T

def witness_candidates(d, entry: dict):
    """Witness candidates (source, T_0, K) of design ``d``: the general-family entry's T_K, then the selection and
    min_norm T with ass:polesF (K None)."""
    if entry.get("K") is not None and entry.get("base") is not None:
        base = entry_base(d.ext, entry)
        if base is not None:
            yield "general_T_K", base, entry_K(entry)
    ok = {tuple(m.witness) for m in d.members["selection"] if m.polesF.verdict is True}
    for t in (selection_family(d.ext) if ok else ()):
        if tuple(t.witness) in ok:
            yield "selection", t, None
    if d.members["min_norm"][0].polesF.verdict is True:
        yield "min_norm", min_norm(d.ext), None


def decide_rank(d, entry: dict, vals) -> dict:
    """ass:rank of design ``d`` for some T in the final-value form (module docstring): verdict, bounds and witness.

    Returns
    -------
    dict
        "verdict" (True / False / None), "all" (that T also satisfies ass:polesE and ass:polesF), "r_bar",
        "r_P", "required", "bound_matrix", "by" (what decided it) and "witness" (JSON-able, or None).
    """
    ext, req = d.ext, 1 + d.h
    rbar, W = rank_bound(ext.A_e, ext.F_e, ext.C_e)
    at = lambda X: sp.Matrix(X).xreplace(vals)  # noqa: E731
    rP = transfer_rank(at(ext.A_e), at(ext.F_e), at(ext.C_e))
    out = {"required": req, "r_bar": rbar, "r_P": rP, "bound_matrix": fmt(W), "witness": None}
    if min(rbar, rP) < req:
        out.update({"verdict": False, "all": False, "by": "r_bar" if rbar < req else "r_P"})
        return out
    for src, base, K in witness_candidates(d, entry):
        b = blocks_at(base, vals)
        if K is not None:
            b = blocks_MK(b, sp.eye(b["A11"].rows), K)
        G = final_G(b)
        if G is None or exact_rank(G) != req:
            continue
        pe = pair_poles(b["A11"], b["E1"]).verdict if b["A11"].rows else True
        out.update({"verdict": True, "all": True if pe is True else None, "by": src, "witness": {
            "source": src, "base_family": base.family, "base_S": list(base.witness),
            "K": None if K is None else fmt(K), "rank_final_value": req, "ass:polesF": True, "ass:polesE": pe,
            "rank_printed_form_A11^+": exact_rank(printed_G(b))}})
        return out
    out.update({"verdict": None, "all": None, "by": None})
    return out


def general_rank_decisions(space, general: dict, vals) -> dict:
    """{(order, h): :func:`decide_rank`} for every design of ``space`` (``general``: the general family)."""
    return {(tuple(d.order), d.h): decide_rank(d, general[(tuple(d.order), d.h)], vals) for d in space.designs}


def decided_general_family(space, general: dict, decisions: dict) -> dict:
    """The general family with ``ass:rank`` and ``all`` as :func:`general_rank_decisions` decides them.

    ass:rank is decided in the basis-invariant final-value form (erratum ``ass:rank/basis``): False where the
    T-free bound min(r_bar, r_P) < 1 + h, True only with an exact witness T that satisfies ass:polesF and has
    rank(-A21 L_F - F2) = 1 + h, None otherwise.  "all" is True only when that witness also passes
    ass:polesE, False when ass:rank is False, else None.  Each entry gains "rank_evidence".
    """
    out = {}
    for d in space.designs:
        key = (tuple(d.order), d.h)
        e, r = dict(general[key]), decisions[key]
        e["ass:rank"], e["all"] = r["verdict"], r["all"]
        e["rank_evidence"] = {"form": "final-value G = -A21 L_F - F2", "r_bar": r["r_bar"], "r_P": r["r_P"],
                              "required": r["required"], "decided_by": r["by"], "witness": r["witness"]}
        out[key] = e
    return out
