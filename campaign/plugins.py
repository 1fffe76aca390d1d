"""The two seams through which the campaign reaches the deployment options and the fault
injection it does not define itself.

* **Deployment options** (sweep axis ``deploy``), i.e. which detector runs.  Three are built in
  (:data:`DETECTORS`), the options of ``platoon-smo options`` (app/options.py):

  - ``"paper"`` (option (a), the default bundle): the paper's T (the numeric design as
    :func:`platoon_smo.designer.numeric.numeric_design` gives it) run through the bundle's fault
    policy ``smo_update`` with its default configuration (thresholds of a measurement start,
    plausibility limits, trust-point window and hold): the deployed detector
    (:meth:`platoon_smo.simulation.driver.CompiledLoop.run` with ``detector="policy"``);
  - ``"stabilised"`` (option (b)): the stabilised T = T_K T_0 of
    :func:`platoon_smo.proofs.stabilised.stabilised_design`, its bundle's all-time thresholds, the
    same policy;
  - ``"residuals"`` (option (c)): option (a) with the finite-memory parity residuals of
    :mod:`platoon_smo.codegen.residual` compiled into the bundle (``codegen --residuals on``): their
    all-time alarm bits join the policy's alarm;
  - ``"legacy"``: the paper's T through the raw step ``smo_step`` with the e1(0) = 0 thresholds and
    no plausibility limits, what ``platoon-smo simulate`` runs (it latches false alarms from a measurement
    start).

  Any other option is resolved by :data:`DEPLOY_HOOK`, ``deployed_design(nd: NumericDesign, option:
  str) -> NumericDesign`` and runs through the policy: the compiled loop is then built from the
  design it returns (the build cache is keyed by the generated sources, so every option gets its
  own library).  A module may list its options in ``DEPLOY_OPTIONS``.
* **Faults** (sweep axis ``fault``).  ``"none"`` is built in.  Any other name is run by
  :data:`FAULT_HOOK`, ``run_with_fault(loop: CompiledLoop, platoon: Platoon, inputs: LoopInputs,
  fault: str, initial=None) -> LoopResult`` (the fault-injection matrix owns what each
  fault is and when it strikes; ``initial``, given only for ``start = "measurement"``, is the
  observers' initial state as :meth:`~platoon_smo.simulation.driver.CompiledLoop.run` takes it).  A
  module may list its faults in ``FAULTS``.

If the hook is not installed, a spec naming such an option fails at validation with a
ParameterError that names the option and the missing function (exit 2, nothing written).
"""

from __future__ import annotations

import importlib

from platoon_smo.common.errors import ParameterError

__all__ = ["DEPLOY_HOOK", "FAULT_HOOK", "BUILTIN_DEPLOY", "BUILTIN_FAULT", "DETECTORS", "RESIDUAL_DEPLOY", "check_deploy",
           "check_fault", "deployed_design", "design_for", "detector", "uses_policy", "uses_residuals",
           "run_with_fault"]

#: (module, function) that turns a numeric design into a deployment option's design
DEPLOY_HOOK = ("platoon_smo.codegen.deploy", "deployed_design")
#: (module, function) that runs the compiled loop with a fault injected
FAULT_HOOK = ("platoon_smo.simulation.faults", "run_with_fault")
BUILTIN_DEPLOY = "paper"
#: the option whose bundle adds the parity residuals to option (a)
RESIDUAL_DEPLOY = "residuals"
#: the built-in deployment options -> the detector each runs (recorded in campaign.json "detectors")
DETECTORS = {
    "paper": {"option": "(a)", "T": "paper's selection (numeric_design)", "step": "smo_update (fault policy)",
              "config": "bundle default: thresholds of a measurement start, plausibility limits, trust-point "
                        "window and hold"},
    "stabilised": {"option": "(b)", "T": "stabilised T = T_K T_0 (platoon_smo.proofs.stabilised)",
                   "step": "smo_update (fault policy)",
                   "config": "bundle default: all-time thresholds, plausibility limits, trust-point window and hold"},
    "residuals": {"option": "(c)", "T": "paper's selection (numeric_design)",
                  "step": "smo_update (fault policy) + finite-memory parity residuals (smo_residual.c)",
                  "config": "bundle default, residuals' structured uncertainty model (all-time thresholds)"},
    "legacy": {"option": "legacy", "T": "paper's selection (numeric_design)", "step": "smo_step (raw step)",
               "config": "e1(0) = 0 thresholds, no plausibility limits (as platoon-smo simulate)"},
}
BUILTIN_FAULT = "none"


def _hook(spec: tuple[str, str]):
    """The hook's function and module, or (None, reason)."""
    mod_name, fn_name = spec
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        return None, None, f"{mod_name} is not in this installation ({exc})"
    fn = getattr(mod, fn_name, None)
    if not callable(fn):
        return None, mod, f"{mod_name} has no function {fn_name}"
    return fn, mod, ""


def check_deploy(where: str, option: str) -> None:
    """Raise ParameterError unless ``option`` is built in (:data:`DETECTORS`) or the deploy hook provides it."""
    if option in DETECTORS:
        return
    fn, mod, why = _hook(DEPLOY_HOOK)
    if fn is None:
        raise ParameterError(f"{where} = {option!r} needs {DEPLOY_HOOK[0]}.{DEPLOY_HOOK[1]}(nd, option) "
                             f"(the deployment options): {why}; available here: {sorted(DETECTORS)}")
    known = getattr(mod, "DEPLOY_OPTIONS", None)
    if known is not None and option not in known:
        raise ParameterError(f"{where} must be one of {sorted(set(known) | set(DETECTORS))}; got {option!r}")


def check_fault(where: str, name: str) -> None:
    """Raise ParameterError unless ``name`` is "none" or the fault hook provides it."""
    if name == BUILTIN_FAULT:
        return
    fn, mod, why = _hook(FAULT_HOOK)
    if fn is None:
        raise ParameterError(f"{where} = {name!r} needs {FAULT_HOOK[0]}.{FAULT_HOOK[1]}(loop, platoon, inputs, "
                             f"fault) (the fault-injection matrix): {why}; available here: "
                             f"[{BUILTIN_FAULT!r}]")
    known = getattr(mod, "FAULTS", None)
    if known is not None and name not in known:
        raise ParameterError(f"{where} must be one of {sorted(set(known) | {BUILTIN_FAULT})}; got {name!r}")


def uses_policy(option: str) -> bool:
    """True if the option's detector is the bundle's fault policy (every option but "legacy")."""
    return option != "legacy"


def uses_residuals(option: str) -> bool:
    """True if the option's bundle carries the parity residuals (option (c), "residuals")."""
    return option == RESIDUAL_DEPLOY


def detector(option: str) -> dict:
    """What campaign.json records of the detector an option runs."""
    if option in DETECTORS:
        return dict(DETECTORS[option])
    return {"option": option, "T": f"{DEPLOY_HOOK[0]}.{DEPLOY_HOOK[1]}(nd, {option!r})",
            "step": "smo_update (fault policy)", "config": "bundle default"}


def design_for(order: tuple, h: int, params, option: str):
    """The numeric design a deployment option runs for the design (order, h) at ``params``."""
    from platoon_smo.designer.numeric import numeric_design

    if option == "stabilised":
        from platoon_smo.proofs.stabilised import stabilised_design

        return stabilised_design(order, h, params).nd  # its bundle takes the all-time thresholds
    return deployed_design(numeric_design(order, h, params=params), option)


def deployed_design(nd, option: str):
    """The numeric design of a deployment option ("paper", "residuals", "legacy": ``nd`` itself)."""
    if option in (BUILTIN_DEPLOY, RESIDUAL_DEPLOY, "legacy"):
        return nd
    fn, _, why = _hook(DEPLOY_HOOK)
    if fn is None:
        raise ParameterError(f"deploy option {option!r}: {why}")
    return fn(nd, option)


def run_with_fault(loop, platoon, inputs, fault: str, initial=None, detector: str = "legacy"):
    """Run the compiled loop with ``fault`` injected ("none": the plain raw-step run); ``initial`` as
    :meth:`platoon_smo.simulation.driver.CompiledLoop.run` (passed to the hook as a keyword if given);
    ``detector`` ("legacy" or "policy", the deploy option's detector) goes to the hook as a keyword when it
    is "policy" (the hook must then run ``smo_update``)."""
    if fault == BUILTIN_FAULT:
        if detector != "legacy":
            raise ParameterError("run_with_fault runs the raw step; the policy's plain run is "
                                 "CompiledLoop.run(detector='policy')")
        return loop.run(platoon, inputs, initial=initial)
    fn, _, why = _hook(FAULT_HOOK)
    if fn is None:
        raise ParameterError(f"fault {fault!r}: {why}")
    kw = {} if initial is None else {"initial": initial}
    if detector != "legacy":
        kw["detector"] = detector
    return fn(loop, platoon, inputs, fault, **kw)
