"""Shared context and record helpers of the claim modules (one module per claim of the paper)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from platoon_smo.common.errors import ModelError
from platoon_smo.designer.model import LinearModel, model_for, parameter_values
from platoon_smo.designer.params import Params, load_params

from ..evidence import Evidence, fmt, num
from ..numbering import label_number, numbering, paper_text

__all__ = ["Context", "claim", "record", "erratum", "precondition", "VERDICTS", "VERDICT_MEANING", "HEADLINE_MAX",
           "PAPER_OUTPUTS", "applies", "not_applicable",
           "Evidence", "fmt", "num"]

#: the verdict vocabulary, defined once (claims.json "verdicts" and the table at the top of claims.md render it).
#: A verdict judges the statement AS PRINTED; whether a corrected statement holds is a separate field
#: ("corrected") of every claim that does not simply hold, so a false statement with a true repair still "fails".
VERDICT_MEANING = {
    "holds": "the statement is true as printed, under its own hypotheses",
    "holds-with-conditions": "the printed conclusion is true once hypotheses the paper does not state are added "
                             "(listed under Preconditions); nothing printed is changed",
    "coordinate-dependent": "true for some choices of the transformation T and false for others (the families "
                            "are named)",
    "fails": "false as printed: a verified counterexample is given (a corrected form, when one holds, is stated "
             "separately under 'corrected form' and used by the toolkit)",
    "not-applicable": "not checked: the claim is stated for another model (the paper's y~ = [gap, rel_speed, v, a] "
                      "and its Table I); the reason is given, no verdict is invented",
}
#: the outputs the paper's model-specific claims are stated for (a module's PAPER_MODEL_ONLY says why it needs them)
PAPER_OUTPUTS = ("gap", "rel_speed", "v", "a")
#: the allowed verdicts of a claim
VERDICTS = tuple(VERDICT_MEANING)
#: longest one-line headline of a claim (the verdict table of claims.md)
HEADLINE_MAX = 200


@dataclass(repr=False)
class Context:
    """Everything the claims need, computed once on first use: params, model, design space, general family.

    Every derived quantity is a :func:`functools.cached_property` of the Context (no other cache).
    ``design_space`` and ``general_family`` may be given (a test's smaller space, a stand-in family); they are
    then used as given.
    """

    params: Params
    model: LinearModel
    tex: str
    progress: bool | None = False
    design_space: object | None = None  #: a given DesignSpace (None: enumerated on first use)
    general_family: dict | None = None  #: a given general family, used as is (None: searched on first use)

    @classmethod
    def load(cls, params_path=None, progress: bool | None = False) -> "Context":
        """From a parameter file (None: Table 1) and the paper copy in proofs/data."""
        params = load_params(params_path)
        return cls(params, model_for(params), paper_text(), progress)

    def __repr__(self) -> str:
        done = [k for k in ("space", "general", "rank_decisions", "general_decided", "nd", "tc", "horizon_ok")
                if k in self.__dict__]
        return f"Context(model={self.model.name!r}, params={self.params.source!r}, computed={done})"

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

        The one handed to the Context, else the one ``platoon-smo enumerate`` computed in this process
        (designer.enumerate.design_space), else computed here.
        """
        if self.design_space is not None:
            return self.design_space
        from platoon_smo.designer.enumerate import design_space
        return design_space(self.model, self.params, progress=self.progress)

    @cached_property
    def general(self) -> dict:
        """The general-T family {(order, h): {...}} (platoon_smo.proofs.general_T)."""
        if self.general_family is not None:
            return self.general_family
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
    def rank_decisions(self) -> dict:
        """{(order, h): decision} of ass:rank for some T, final-value form (platoon_smo.proofs.rank.decide_rank)."""
        from ..rank import general_rank_decisions
        return general_rank_decisions(self.space, self.general, self.vals)

    @cached_property
    def general_decided(self) -> dict:
        """:attr:`general` with ass:rank and "all" as `lem:equivalent` decides them (rank.decided_general_family)."""
        from ..rank import decided_general_family
        return decided_general_family(self.space, self.general, self.rank_decisions)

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

    @cached_property
    def horizon_ok(self) -> float:
        """Longest horizon [s] of valid healthy bounds of the chosen design (bounds.max_valid_horizon of :attr:`nd`).

        `prop:err_bounds`, `thm:threshold` and `thm:threshold-all-time` all report it (a bisection of about 40
        quadratures): computed once per Context.
        """
        from ..bounds import max_valid_horizon
        return max_valid_horizon(self.nd)

    @cached_property
    def stabilised(self):
        """Option (b), the stabilised T = T_K T_0, for the chosen design (platoon_smo.proofs.stabilised.stabilised_design)."""
        from ..stabilised import stabilised_design
        return stabilised_design(self.chosen.order, self.chosen.h, self.params)

    @cached_property
    def stabilised_keep_undriven(self):
        """Option (b) with the undriven trust-dependent modes kept (``keep_undriven=True``)."""
        from ..stabilised import stabilised_design
        return stabilised_design(self.chosen.order, self.chosen.h, self.params, keep_undriven=True)

    def number(self, label: str) -> str:
        """Compiled number of a label (a numbered environment or a section), '?' when the paper has none."""
        return label_number(self.tex, label, self.numbers)


def claim(ctx: Context, label: str, verdict: str, statement: str, summary: str, evidence: dict,
          preconditions: list[dict], headline: str, corrected: dict | None = None) -> dict:
    """One entry of claims.json's "claims" list.

    ``headline`` is the verdict in at most :data:`HEADLINE_MAX` characters; ``corrected`` is
    ``{"holds": bool | None, "form": str}``, the corrected statement and whether it holds, required for every
    verdict but "holds".

    Raises
    ------
    ValueError
        On a verdict outside :data:`VERDICTS`, a headline that is empty or too long, or a verdict other than
        "holds" without a ``corrected`` entry.
    """
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {VERDICTS}; got {verdict!r}")
    if not headline or len(headline) > HEADLINE_MAX:
        raise ValueError(f"{label}: headline must have 1..{HEADLINE_MAX} characters; got {len(headline)}: {headline!r}")
    if verdict not in ("holds", "not-applicable") and (corrected is None or set(corrected) != {"holds", "form"}):
        raise ValueError(f"{label}: verdict {verdict!r} needs corrected = {{'holds': ..., 'form': ...}}; "
                         f"got {corrected!r}")
    return {"id": label, "number": ctx.number(label), "verdict": verdict, "headline": headline,
            "corrected": corrected, "statement": statement, "summary": summary, "evidence": evidence,
            "preconditions": preconditions}


def applies(ctx: Context, mod) -> bool:
    """Whether claim module ``mod`` is checked for ``ctx.model``: always, unless the module declares
    ``PAPER_MODEL_ONLY`` (the reason) and the model does not measure :data:`PAPER_OUTPUTS`."""
    return not getattr(mod, "PAPER_MODEL_ONLY", None) or tuple(ctx.model.outputs) == PAPER_OUTPUTS


def not_applicable(ctx: Context, mod) -> tuple[dict, list[dict]]:
    """The record of a claim not checked for ``ctx.model`` (verdict "not-applicable", the module's reason)."""
    why = mod.PAPER_MODEL_ONLY
    head = f"Not checked for {ctx.model.name}: stated for y~ = [gap, rel_speed, v, a]."
    return claim(ctx, mod.LABEL, "not-applicable", mod.STATEMENT,
                 f"Not checked: model {ctx.model.name!r} measures {list(ctx.model.outputs)}, and {why}",
                 {"model": ctx.model.name, "outputs": list(ctx.model.outputs), "stated_for": list(PAPER_OUTPUTS),
                  "reason": why}, [], head), []


def record(ctx: Context, mod) -> tuple[dict, list[dict]]:
    """The claim record and errata of a claim module, in its three steps.

    ``mod.derive(ctx)`` computes the typed evidence; ``mod.verdict``, ``mod.preconditions``, ``mod.summary``,
    ``mod.headline``, ``mod.corrected`` (needed unless the verdict is "holds") and ``mod.errata`` (optional:
    none without it) compute the rest from that evidence only.
    """
    ev = mod.derive(ctx)
    errata = mod.errata(ev) if hasattr(mod, "errata") else []
    verdict = mod.verdict(ev)
    corrected = mod.corrected(ev) if hasattr(mod, "corrected") and verdict != "holds" else None
    return claim(ctx, mod.LABEL, verdict, mod.STATEMENT, mod.summary(ev), ev.to_json(),
                 mod.preconditions(ev), mod.headline(ev), corrected), errata


def precondition(key: str, name: str, holds: bool | None, detail: str = "") -> dict:
    """One entry of a claim's "preconditions" list: a short key, the condition in words, holds, detail."""
    return {"key": key, "name": name, "holds": holds, "detail": detail}


def erratum(eid: str, where: str, printed: str, correct: str, evidence: str) -> dict:
    """One entry of claims.json's "errata" list."""
    return {"id": eid, "where": where, "printed": printed, "correct": correct, "evidence": evidence}
