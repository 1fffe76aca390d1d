"""Shared context and record helpers of the claim modules (one module per claim of the paper)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import sympy as sp

from platoon_smo.common.errors import ModelError
from platoon_smo.designer.model import LinearModel, model_for, parameter_values
from platoon_smo.designer.params import Params, load_params

from ..numbering import numbering, paper_text

__all__ = ["Context", "claim", "erratum", "VERDICTS", "fmt", "num"]

#: the allowed verdicts of a claim
VERDICTS = ("holds", "holds-with-conditions", "coordinate-dependent", "fails")


def fmt(x) -> str:
    """Deterministic string of an exact expression or matrix."""
    if isinstance(x, sp.MatrixBase):
        return str([[str(sp.factor(e)) for e in x.row(i)] for i in range(x.rows)])
    return str(x)


def num(x, digits: int = 12):
    """Floats (or arrays of them) rounded to ``digits`` significant digits, as plain JSON."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(f"{float(a):.{digits}g}")
    return [num(v, digits) for v in a]


@dataclass
class Context:
    """Everything the claims need, computed once: params, model, design space, general family."""

    params: Params
    model: LinearModel
    tex: str
    progress: bool | None = False
    _general: dict | None = field(default=None, repr=False)

    @classmethod
    def load(cls, params_path=None, progress: bool | None = False) -> "Context":
        """From a parameter file (None: Table 1) and the paper copy in proofs/data."""
        params = load_params(params_path)
        return cls(params, model_for(params), paper_text(), progress)

    @cached_property
    def numbers(self) -> dict[str, str]:
        """Compiled numbers of the labels."""
        return numbering(self.tex)

    @cached_property
    def vals(self) -> dict:
        """Exact parameter values of the model's symbols."""
        return parameter_values(self.model, self.params)

    @cached_property
    def space(self):
        """platoon_smo.designer.enumerate.DesignSpace of the model (all (p+1) p! designs, both families).

        Shared with ``platoon-smo enumerate`` when both run in one process (designer.enumerate.design_space).
        """
        from platoon_smo.designer.enumerate import design_space
        return design_space(self.model, self.params, progress=self.progress)

    @cached_property
    def general(self) -> dict:
        """The general-T family {(order, h): {...}} (platoon_smo.proofs.general_T)."""
        from ..general_T import general_family
        g = general_family(self.model, self.params)
        for d in self.space.designs:  # selection and min_norm members are members of the general family
            e = g[(tuple(d.order), d.h)]
            for a in ("ass:polesE", "ass:polesF", "ass:rank"):
                if e[a] is not True and any(d.family_verdict(f)[a] for f in ("selection", "min_norm")):
                    e[a] = True
                    e.setdefault("from_family", {})[a] = [f for f in ("selection", "min_norm")
                                                           if d.family_verdict(f)[a]][0]
            if e["all"] is not True and any(d.family_verdict(f)["all"] for f in ("selection", "min_norm")):
                # one T of that family satisfies all three (generic over the parameters); "K" and "base"
                # keep describing the LMI T of platoon_smo.proofs.general_T, which may be another T
                f = next(f for f in ("selection", "min_norm") if d.family_verdict(f)["all"])
                e["all"] = True
                e["all_witness"] = {"family": f, "S": d.witness(f)["all"]}
        return g

    @cached_property
    def chosen(self):
        """The chosen design (platoon_smo.designer.enumerate.choose_design)."""
        if self.space.chosen is None:
            raise ModelError("no design satisfies ass:polesE, ass:polesF and ass:rank for one T")
        return self.space.chosen

    @cached_property
    def nd(self):
        """NumericDesign of the chosen design (selection family witness)."""
        from platoon_smo.designer.numeric import numeric_design
        c = self.chosen
        return numeric_design(c.order, c.h, self.params, self.model)

    @cached_property
    def tc(self):
        """platoon_smo.proofs.bounds.ThresholdConstants of the chosen design at the default horizon."""
        from ..bounds import threshold_constants
        return threshold_constants(self.nd)

    def number(self, label: str) -> str:
        """Compiled number of a label, or '?' when the paper has no such label."""
        return self.numbers.get(label, "?")


def claim(ctx: Context, label: str, verdict: str, statement: str, summary: str, evidence: dict,
          preconditions: list[dict]) -> dict:
    """One entry of claims.json's "claims" list (verdict checked against VERDICTS)."""
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {VERDICTS}; got {verdict!r}")
    return {"id": label, "number": ctx.number(label), "verdict": verdict, "statement": statement,
            "summary": summary, "evidence": evidence, "preconditions": preconditions}


def erratum(eid: str, where: str, printed: str, correct: str, evidence: str) -> dict:
    """One entry of claims.json's "errata" list."""
    return {"id": eid, "where": where, "printed": printed, "correct": correct, "evidence": evidence}
