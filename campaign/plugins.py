"""The two seams through which the campaign reaches work of issue 9 that may not have landed yet.

* **Deployment options** (sweep axis ``deploy``).  ``"paper"`` is built in: the numeric design as
  :func:`platoon_smo.designer.numeric.numeric_design` gives it (the paper's selection T) and the
  bundle's default configuration, i.e. what ``platoon-smo simulate`` runs today.  Any other option
  is resolved by :data:`DEPLOY_HOOK`, ``deployed_design(nd: NumericDesign, option: str) ->
  NumericDesign``: the compiled loop is then built from the design it returns (the build cache is
  keyed by the generated sources, so every option gets its own library).  A module may list its
  options in ``DEPLOY_OPTIONS``.
* **Faults** (sweep axis ``fault``).  ``"none"`` is built in.  Any other name is run by
  :data:`FAULT_HOOK`, ``run_with_fault(loop: CompiledLoop, platoon: Platoon, inputs: LoopInputs,
  fault: str, initial=None) -> LoopResult`` (the fault-injection matrix of issue 9 owns what each
  fault is and when it strikes; ``initial``, given only for ``start = "measurement"``, is the
  observers' initial state as :meth:`~platoon_smo.simulation.driver.CompiledLoop.run` takes it).  A
  module may list its faults in ``FAULTS``.

If the hook is not installed, a spec naming such an option fails at validation with a
ParameterError that names the option and the missing function (exit 2, nothing written).
"""

from __future__ import annotations

import importlib

from platoon_smo.common.errors import ParameterError

__all__ = ["DEPLOY_HOOK", "FAULT_HOOK", "BUILTIN_DEPLOY", "BUILTIN_FAULT", "check_deploy", "check_fault",
           "deployed_design", "run_with_fault"]

#: (module, function) that turns a numeric design into a deployment option's design
DEPLOY_HOOK = ("platoon_smo.codegen.deploy", "deployed_design")
#: (module, function) that runs the compiled loop with a fault injected
FAULT_HOOK = ("platoon_smo.simulation.faults", "run_with_fault")
BUILTIN_DEPLOY = "paper"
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
    """Raise ParameterError unless ``option`` is "paper" or the deploy hook provides it."""
    if option == BUILTIN_DEPLOY:
        return
    fn, mod, why = _hook(DEPLOY_HOOK)
    if fn is None:
        raise ParameterError(f"{where} = {option!r} needs {DEPLOY_HOOK[0]}.{DEPLOY_HOOK[1]}(nd, option) "
                             f"(issue 9's deployment options): {why}; available here: [{BUILTIN_DEPLOY!r}]")
    known = getattr(mod, "DEPLOY_OPTIONS", None)
    if known is not None and option not in known:
        raise ParameterError(f"{where} must be one of {sorted(set(known) | {BUILTIN_DEPLOY})}; got {option!r}")


def check_fault(where: str, name: str) -> None:
    """Raise ParameterError unless ``name`` is "none" or the fault hook provides it."""
    if name == BUILTIN_FAULT:
        return
    fn, mod, why = _hook(FAULT_HOOK)
    if fn is None:
        raise ParameterError(f"{where} = {name!r} needs {FAULT_HOOK[0]}.{FAULT_HOOK[1]}(loop, platoon, inputs, "
                             f"fault) (issue 9's fault-injection matrix): {why}; available here: "
                             f"[{BUILTIN_FAULT!r}]")
    known = getattr(mod, "FAULTS", None)
    if known is not None and name not in known:
        raise ParameterError(f"{where} must be one of {sorted(set(known) | {BUILTIN_FAULT})}; got {name!r}")


def deployed_design(nd, option: str):
    """The numeric design of a deployment option ("paper": ``nd`` itself)."""
    if option == BUILTIN_DEPLOY:
        return nd
    fn, _, why = _hook(DEPLOY_HOOK)
    if fn is None:
        raise ParameterError(f"deploy option {option!r}: {why}")
    return fn(nd, option)


def run_with_fault(loop, platoon, inputs, fault: str, initial=None):
    """Run the compiled loop with ``fault`` injected ("none": the plain run); ``initial`` as
    :meth:`platoon_smo.simulation.driver.CompiledLoop.run` (passed to the hook as a keyword if given)."""
    if fault == BUILTIN_FAULT:
        return loop.run(platoon, inputs, initial=initial)
    fn, _, why = _hook(FAULT_HOOK)
    if fn is None:
        raise ParameterError(f"fault {fault!r}: {why}")
    return fn(loop, platoon, inputs, fault) if initial is None else fn(loop, platoon, inputs, fault, initial=initial)
