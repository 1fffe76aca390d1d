"""Advice when no design is admissible: which measurement must be added for one to exist."""

from __future__ import annotations

from platoon_smo.common.errors import ParameterError

__all__ = ["no_design_message", "design_label"]


def design_label(order, h) -> str:
    """``2134:3`` (``1,2,...,10:3`` when p > 9): the ORDER:H spelling of --design."""
    return ("".join if len(order) < 10 else ",".join)(str(j) for j in order) + f":{h}"


def no_design_message(model, params) -> str:
    """Why no design of ``model`` is admissible, and which measurement must be added for one to exist.

    Decided exactly: every output of the model's full sensor set that ``model`` lacks is added in turn
    and the design space re-enumerated (:func:`platoon_smo.designer.enumerate.design_space`).
    """
    from .enumerate import choose_design, design_space
    from .model import MODELS, select_outputs

    base_name = model.name.split("[", 1)[0]
    text = (f"no design of model {model.name!r} (outputs {list(model.outputs)}) is admissible: none satisfies "
            "ass:polesE, ass:polesF and ass:rank for one T (see 'platoon-smo enumerate')")
    full = MODELS[base_name]() if base_name in MODELS else None
    if full is None:
        return text + "; the model has no larger sensor set to add from"
    missing = [o for o in full.outputs if o not in model.outputs]
    if not missing:
        return text + "; every output of the model is measured already"
    found = []
    for o in missing:
        trial = select_outputs(full, tuple(model.outputs) + (o,))
        try:
            ch = choose_design(design_space(trial, _widened(params, trial), progress=False).designs)
        except ParameterError:
            ch = None
        if ch is not None:
            found.append(f"{o!r} (then design {design_label(ch.order, ch.h)} of {list(trial.outputs)} is chosen)")
    if not found:
        return text + f"; adding any one of the missing measurements {missing} does not make one admissible either"
    return text + "; add the measurement " + " or ".join(found) + " to 'sensors' (and its per-channel values)"


def _widened(params, model):
    """``params`` with one more channel (the last entry repeated) for a trial sensor set of ``model``."""
    import dataclasses

    if params.p == model.p:
        return params
    kw = {k: tuple(getattr(params, k)) + (getattr(params, k)[-1],) * (model.p - params.p)
          for k in ("a_fil", "A_nu", "A22s", "rho", "Delta_y_bar", "zeta_bar")}
    return dataclasses.replace(params, sensors=tuple(model.outputs), **kw)
