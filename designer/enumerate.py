"""The design space: every (T_y, h), each assumption decided in each family of T.

``enumerate_designs`` evaluates (p+1)*p! designs (120 for the paper's model),
``choose_design`` applies the paper's rule of Sec. V (`sec:design`): among the
designs whose observer exists and whose attacks on the state equation are
quantifiable (`ass:polesE`, `ass:polesF`, `ass:rank` for one and the same T), take
the one with the largest class of quantifiable attacks, i.e. the largest
number 1 + h of attacks moved into the state equation.  Ties are broken by the
lexicographically smallest ``order`` (it keeps y_2 in the order of y~).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from itertools import permutations

import numpy as np
import sympy as sp

from platoon_smo.common.progress import Progress

from .assumptions import NUMERIC_RTOL, generic_rank, numeric_pair_poles, numeric_rank, pair_poles, rank_check, s, text
from .extended import ExtendedSystem, HasDesign, extend
from .model import LinearModel, parameter_values
from .transform import FAMILIES, Transformed, min_norm, selection_family

__all__ = ["MemberResult", "DesignResult", "DesignSpace", "evaluate_member", "evaluate_design",
           "enumerate_designs", "choose_design", "ordering_classes", "ASSUMPTIONS", "clear_caches", "design_space",
           "chosen_design"]

ASSUMPTIONS = ("ass:polesE", "ass:polesF", "ass:rank")


@dataclass(repr=False)
class MemberResult:
    """The three checks for one T of one family."""

    family: str
    witness: tuple[str, ...]
    polesE: object  #: PairPoles of (A11, E1)
    polesF: object  #: PairPoles of (A11, F1)
    rank: object  #: RankCheck of A21 A11^+ F1 - F2
    numeric: dict  #: cross-check at the parameter values

    @property
    def verdicts(self) -> dict[str, bool | None]:
        """{"ass:polesE": ..., "ass:polesF": ..., "ass:rank": ...}."""
        return {"ass:polesE": self.polesE.verdict, "ass:polesF": self.polesF.verdict,
                "ass:rank": self.rank.verdict}

    @property
    def all_hold(self) -> bool:
        """All three assumptions hold for this one T."""
        return all(v is True for v in self.verdicts.values())

    def __repr__(self) -> str:
        return f"MemberResult(family={self.family!r}, witness={self.witness}, verdicts={self.verdicts})"

    def to_json(self) -> dict:
        """Evidence of this member."""
        return {"S": list(self.witness), "ass:polesE": self.polesE.to_json(),
                "ass:polesF": self.polesF.to_json(), "ass:rank": self.rank.to_json(),
                "numeric": self.numeric}


@dataclass(repr=False)
class DesignResult(HasDesign):
    """One design (T_y, h) with its members in each family."""

    ext: ExtendedSystem
    members: dict[str, list[MemberResult]]

    def __repr__(self) -> str:
        members = {f: len(m) for f, m in self.members.items()}
        all_three = {f: self.family_verdict(f)["all"] for f in self.members}
        return f"DesignResult(order={self.order}, h={self.h}, members={members}, all_three={all_three})"

    def family_verdict(self, family: str) -> dict[str, bool]:
        """An assumption holds in a family when at least one member satisfies it."""
        ms = self.members[family]
        out = {a: any(m.verdicts[a] is True for m in ms) for a in ASSUMPTIONS}
        out["all"] = any(m.all_hold for m in ms)
        return out

    def witness(self, family: str) -> dict[str, list[str] | None]:
        """The first member satisfying each assumption (and all three at once)."""
        ms = self.members[family]
        out = {}
        for a in ASSUMPTIONS:
            m = next((m for m in ms if m.verdicts[a] is True), None)
            out[a] = list(m.witness) if m else None
        m = next((m for m in ms if m.all_hold), None)
        out["all"] = list(m.witness) if m else None
        return out

    def signature(self) -> tuple:
        """What must not depend on the order within y1 and y2: verdicts and pole sets per family."""
        sig = []
        for fam in FAMILIES:
            v = self.family_verdict(fam)
            poles = tuple(sorted({tuple(text(p) for p in m.polesE.poles) for m in self.members[fam]}))
            ranks = tuple(sorted({m.rank.rank for m in self.members[fam]}))
            sig.append((fam, tuple(sorted(v.items())), poles, ranks))
        return tuple(sig)

    def to_json(self) -> dict:
        """The object of ``design_space.json``'s ``"designs"`` list."""
        out = {"order": list(self.order), "h": self.h, "y1": list(self.ext.y1), "y2": list(self.ext.y2),
               "quantifiable_dim": self.h + 1}
        for fam in FAMILIES:
            fv = self.family_verdict(fam)
            out[fam] = {**{a: fv[a] for a in ASSUMPTIONS}, "all": fv["all"],
                        "witness": self.witness(fam),
                        "members": [m.to_json() for m in self.members[fam]]}
        return out


def _vals_key(vals) -> frozenset:
    return frozenset(vals.items())


@lru_cache(maxsize=4096)
def _num_cached(M: sp.ImmutableMatrix, vals_key: frozenset) -> np.ndarray:
    # np.array(M.xreplace(vals).evalf(), dtype=float) entry by entry: float(e.xreplace(vals).evalf()) of
    # each entry, memoised by entry (the blocks of the members of every design share most of their entries)
    vals = None
    flat = []
    for e in M:
        key = (e, vals_key)
        v = _ENTRY_VALUES.get(key)
        if v is None:
            if vals is None:
                vals = dict(vals_key)
            v = _ENTRY_VALUES[key] = float(e.xreplace(vals).evalf())
        flat.append(v)
    out = np.array(flat, dtype=float).reshape(M.shape)
    out.setflags(write=False)
    return out


#: (entry, parameter values) -> float(entry.xreplace(values).evalf())
_ENTRY_VALUES: dict = {}


def _num(M: sp.Matrix, vals) -> np.ndarray:
    return _num_cached(sp.ImmutableMatrix(M), _vals_key(vals))


#: cross-checks by the content of the blocks they read ((A11, E1, A21, F1, F2) and the values)
_NUMERIC_CACHE: dict = {}


def _numeric_check(t: Transformed, pe, rk, vals) -> dict:
    """Cross-check the exact verdicts at the parameter values (tolerance NUMERIC_RTOL).

    ``pe`` and ``rk`` are the exact results of the same blocks (pair_poles(A11, E1), rank_check), so
    the check depends only on the blocks and ``vals``: it is computed once per distinct content.
    """
    key = (t.A11, t.E1, t.A21, t.F1, t.F2, _vals_key(vals))
    hit = _NUMERIC_CACHE.get(key)
    if hit is None:
        hit = _NUMERIC_CACHE[key] = _numeric_compute(t, pe, rk, vals)
    return dict(hit)


@lru_cache(maxsize=1024)
def _poly_coeffs_at(poles: tuple, vals_key: frozenset) -> np.ndarray:
    """Coefficients of prod(s - pole) at the parameter values, as complex numbers."""
    vals = dict(vals_key)
    sym_poly = sp.Poly(sp.prod([(s - p) for p in poles]) if poles else sp.Integer(1), s)
    out = np.array([complex(c.subs(vals)) for c in sym_poly.all_coeffs()])
    out.setflags(write=False)
    return out


def _numeric_poles(A11: sp.ImmutableMatrix, E1: sp.ImmutableMatrix, pe, vals_key: frozenset) -> tuple[int, bool, bool]:
    """(number of numeric poles of (A11, E1), their polynomial's coefficients agree with the exact poles', all in the
    open left half-plane) at the parameter values; once per content of (A11, E1) (``pe`` is pair_poles(A11, E1)):
    designs that differ in the order of y1 share A11 and E1."""
    key = (A11, E1, vals_key)
    hit = _POLES_AT.get(key)
    if hit is None:
        vals = dict(vals_key)
        lam = numeric_pair_poles(_num(A11, vals), _num(E1, vals))
        sym_c = _poly_coeffs_at(tuple(pe.poles), vals_key)
        num_c = np.poly(lam) if lam.size else np.array([1.0])
        coeff_err = (float(np.max(np.abs(sym_c - num_c) / (1 + np.abs(sym_c)))) if len(sym_c) == len(num_c)
                     else float("inf"))
        stable = bool(np.all(lam.real < -NUMERIC_RTOL)) if lam.size else True
        hit = _POLES_AT[key] = (int(len(lam)), coeff_err < NUMERIC_RTOL, stable)
    return hit


def _pinv_at(A11: sp.ImmutableMatrix, vals_key: frozenset, A11n: np.ndarray) -> np.ndarray:
    """np.linalg.pinv(A11n, rcond=NUMERIC_RTOL) of A11n = A11 at the values, once per content of A11."""
    key = (A11, vals_key)
    out = _PINV_AT.get(key)
    if out is None:
        out = _PINV_AT[key] = np.linalg.pinv(A11n, rcond=NUMERIC_RTOL)
        out.setflags(write=False)
    return out


#: _numeric_poles and _pinv_at by their keys
_POLES_AT: dict = {}
_PINV_AT: dict = {}


def _numeric_compute(t: Transformed, pe, rk, vals) -> dict:
    A11 = _num(t.A11, vals)
    n_lam, coeff_ok, stable = _numeric_poles(t.A11, t.E1, pe, _vals_key(vals))
    if t.A11.rows:
        G = _num(t.A21, vals) @ _pinv_at(t.A11, _vals_key(vals), A11) @ _num(t.F1, vals) - _num(t.F2, vals)
    else:
        G = -_num(t.F2, vals)
    nrank = numeric_rank(G)
    agrees = (n_lam == pe.dim and coeff_ok and nrank == rk.rank
              and (pe.verdict is None or stable == pe.verdict))
    # the error itself is round-off (it moves with the LAPACK build), so only its verdict against
    # the named tolerance is reported: committed reports carry no machine-dependent digits
    return {"agrees": bool(agrees), "dim": n_lam, "rank": nrank, "rtol": NUMERIC_RTOL}


def evaluate_member(t: Transformed, vals=None) -> MemberResult:
    """Decide the three assumptions for one transformed system (and cross-check at ``vals``)."""
    pe = pair_poles(t.A11, t.E1)
    pf = pair_poles(t.A11, t.F1)
    rk = rank_check(t.A11, t.A21, t.F1, t.F2, _rank_Fe(t.ext))
    num = _numeric_check(t, pe, rk, vals) if vals is not None else {}
    return MemberResult(t.family, t.witness, pe, pf, rk, num)


def _rank_Fe(ext: ExtendedSystem) -> int:
    return _rank_of(ext.F_e)


@lru_cache(maxsize=256)
def _rank_of(M: sp.ImmutableMatrix) -> int:
    return generic_rank(M)


def evaluate_design(model: LinearModel, order, h: int, vals=None) -> DesignResult:
    """All members of both families for one design."""
    ext = extend(model, order, h)
    members = {"selection": [evaluate_member(t, vals) for t in selection_family(ext)],
               "min_norm": [evaluate_member(min_norm(ext), vals)]}
    return DesignResult(ext, members)


@dataclass(repr=False)
class DesignSpace:
    """Every design of a model, with the chosen one."""

    model: LinearModel
    designs: list[DesignResult]
    params_source: str = ""
    chosen: DesignResult | None = field(default=None)

    def __repr__(self) -> str:
        chosen = None if self.chosen is None else (self.chosen.order, self.chosen.h)
        return (f"DesignSpace(model={self.model.name!r}, designs={len(self.designs)}, chosen={chosen}, "
                f"params={self.params_source!r})")

    def get(self, order, h) -> DesignResult:
        """The design with this order and h."""
        order = tuple(order)
        for d in self.designs:
            if d.order == order and d.h == h:
                return d
        raise KeyError(f"no design with order {list(order)} and h = {h}")


def ordering_classes(designs: list[DesignResult]) -> list[dict]:
    """Group designs by (set of y1, set of y2); report whether each group has one signature.

    This is the test that the order of the outputs within y1 and within y2 changes no verdict.
    """
    groups: dict[tuple, list[DesignResult]] = {}
    for d in designs:
        key = (tuple(sorted(d.ext.y1)), tuple(sorted(d.ext.y2)))
        groups.setdefault(key, []).append(d)
    out = []
    for (y1, y2), ds in sorted(groups.items(), key=lambda kv: (len(kv[0][1]), kv[0])):
        sigs = {d.signature() for d in ds}
        out.append({"y1": list(y1), "y2": list(y2), "h": len(y2), "designs": [list(d.order) for d in ds],
                    "uniform": len(sigs) == 1, "representative": ds[0]})
    return out


def choose_design(designs: list[DesignResult]) -> DesignResult | None:
    """The paper's rule (Sec. V): admissible designs, largest h, then smallest order."""
    ok = [d for d in designs if any(d.family_verdict(f)["all"] for f in FAMILIES)]
    if not ok:
        return None
    return sorted(ok, key=lambda d: (-d.h, d.order))[0]


def chosen_design(model: LinearModel) -> DesignResult | None:
    """``design_space(model).chosen`` without the whole design space: :func:`choose_design` takes the first
    admissible design in the order (-h, order), so the designs are evaluated in that order (exactly, without the
    numeric cross-check, which no verdict reads) until the first admissible one.

    The design space of ``model`` computed in this process, when there is one, answers at once.  Cached per model.
    """
    for (m, _, _), space in _SPACES.items():
        if m == model:
            return space.chosen
    if model not in _CHOSEN:
        p = model.p
        todo = ((order, h) for h in range(p, -1, -1) for order in sorted(permutations(range(1, p + 1))))
        first = next(((o, h) for o, h in todo if _admissible(model, o, h)), None)
        _CHOSEN[model] = None if first is None else evaluate_design(model, *first)
    return _CHOSEN[model]


def _admissible(model: LinearModel, order, h: int) -> bool:
    """``any(evaluate_design(model, order, h).family_verdict(f)["all"] for f in FAMILIES)``: some member T of a
    family satisfies the three assumptions, each member's checks taken in turn and left at the first that fails
    (the same exact checks, by the same cached functions)."""
    ext = extend(model, order, h)
    for t in list(selection_family(ext)) + [min_norm(ext)]:
        if (pair_poles(t.A11, t.E1).verdict is True and pair_poles(t.A11, t.F1).verdict is True
                and rank_check(t.A11, t.A21, t.F1, t.F2, _rank_Fe(t.ext)).verdict is True):
            return True
    return False


#: :func:`chosen_design` by model
_CHOSEN: dict = {}


def clear_caches() -> None:
    """Forget every cache of the designer's exact checks (benchmarks time cold runs with it).

    The caches are keyed by exact content (matrices, expressions, parameter values), so clearing them
    changes no result, only the time the next enumeration takes.
    """
    from . import assumptions, transform
    from .extended import _extend

    assumptions.clear_caches()
    transform.clear_caches()
    _extend.cache_clear()
    _NUMERIC_CACHE.clear()
    _ENTRY_VALUES.clear()
    _SPACES.clear()
    _CHOSEN.clear()
    _POLES_AT.clear()
    _PINV_AT.clear()
    for f in (_num_cached, _poly_coeffs_at, _rank_of):
        f.cache_clear()


#: design spaces computed in this process, by (model, parameter values, params source)
_SPACES: dict = {}


def design_space(model: LinearModel, params=None, progress: bool | None = None) -> DesignSpace:
    """:func:`enumerate_designs`, once per process for the same model and parameter values.

    ``platoon-smo enumerate`` and ``verify`` (the proofs' Context) both ask for the design space;
    when they run in one process (``platoon-smo report``) the second gets the first's.  The result
    is shared: treat it as read-only.
    """
    vals = parameter_values(model, params) if params is not None else None
    key = (model, None if vals is None else frozenset(vals.items()), getattr(params, "source", ""))
    space = _SPACES.get(key)
    if space is None:
        space = _SPACES[key] = enumerate_designs(model, params, progress)
    return space


def enumerate_designs(model: LinearModel, params=None, progress: bool | None = None) -> DesignSpace:
    """Evaluate every (T_y, h) of ``model``; cross-check numerically at ``params`` when given."""
    vals = parameter_values(model, params) if params is not None else None
    p = model.p
    todo = [(order, h) for h in range(p + 1) for order in permutations(range(1, p + 1))]
    designs = []
    with Progress(len(todo), "enumerate", enabled=progress) as bar:
        for order, h in todo:
            designs.append(evaluate_design(model, order, h, vals))
            bar.update(note=f"{list(order)} h={h}")
    space = DesignSpace(model, designs, getattr(params, "source", ""))
    space.chosen = choose_design(designs)
    return space
