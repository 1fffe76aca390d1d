"""The ``residuals`` subcommand: the paper's attack classes against the parity residuals (attack layer).

``platoon-smo residuals --out DIR`` decides exactly whether the stealthy class of `thm:undetectable` is stealthy
for the finite-memory parity residuals of ``codegen --residuals on`` (a kernel inclusion, exact over
QQ(xi, psi, ...)), replays the worst-case optimum of every Sec. VI class (the ``attack`` command's programs,
re-simulated in the compiled loop) and stealthy ramps of growing size and speed through the residual bundle's
compiled step, and writes ``residual_stealth.json`` and ``residual_stealth.md``
(:mod:`platoon_smo.attack.residual_stealth`).  About 25 s of CPU for Table 1.

The study is made for the paper's model (``cacc2`` with its four outputs, the chosen design 2134:3); for another
model the files say that it was not computed, and why.
"""

from __future__ import annotations

import argparse
import sys

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.outputs import final_path

__all__ = ["HELP", "SEEDED", "add_arguments", "outputs", "run", "FILES", "not_applicable_markdown"]

HELP = ("the paper's attack classes against the parity residuals: stealthy for them too? (decided exactly), "
        "and the class optima replayed through the residual bundle")

#: the outputs depend on the re-simulations' noise seed (the parameter file's), which the manifest records
SEEDED = True

#: what a run writes into --out
FILES = ("residual_stealth.json", "residual_stealth.md")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """residuals takes only --params, --model and --out."""


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    return list(FILES)


def not_applicable_markdown(reason: str) -> str:
    """residual_stealth.md for a model the study is not made for."""
    return ("# The Sec. VI attack classes against the parity residuals\n\n"
            f"Not computed: {reason}.\n")


def run(args) -> int:
    """Write DIR/residual_stealth.json and DIR/residual_stealth.md."""
    from platoon_smo.common.io import atomic_write_text, write_json
    from platoon_smo.common.progress import Progress
    from platoon_smo.designer.params import load_params

    from . import residual_stealth as R

    params = load_params(args.params)
    try:
        R.graph_identity(params, "true")  # the gate: the stealthy class needs the paper's four outputs
    except ParameterError as e:
        doc = {"applicable": False, "reason": str(e)}
        write_json(args.out / FILES[0], doc)
        atomic_write_text(args.out / FILES[1], not_applicable_markdown(str(e)))
        print(f"residuals: not computed for this model ({e}); wrote {final_path(args, args.out / FILES[0])}")
        return 0
    with Progress(1, "residuals", enabled=not sys.stderr.isatty()) as beat:  # on a pipe: a line every 10 s
        doc = R.write_residual_stealth(args.out, params=params, progress=beat.say)
        beat.update()
    caught = [c for c, r in doc["classes"].items() if r["alarmed"]]
    print(f"residuals: stealthy class in the residuals' kernel: "
          f"{'yes' if doc['kernel_inclusion']['stealthy_image_annihilated'] else 'NO'}; class optima alarmed: "
          f"{', '.join(caught) or 'none'}; wrote {final_path(args, args.out / FILES[0])} and {FILES[1]}")
    return 0
