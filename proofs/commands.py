"""The ``verify`` subcommand (proofs layer)."""

from __future__ import annotations

import argparse

from platoon_smo.common.outputs import final_path

__all__ = ["HELP", "add_arguments", "validate", "outputs", "run"]

HELP = "check every formal claim of the paper; write claims.json/md and the design space with the general-T family"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--jobs N: 2 checks about half of the claims in a second process (the same document)."""
    import os

    p.add_argument("--jobs", type=int, choices=(1, 2), default=2 if (os.cpu_count() or 1) >= 2 else 1,
                   metavar="N", help="2: check the claims that do not need the general-T family in a second "
                                     "process (the same claims.json); default 2 with two or more CPUs")


#: the outputs the paper's claims are stated for; a claim stated for them alone is "not-applicable" to another
#: sensor set of the two-car model (proofs/claims/_base.py PAPER_MODEL_ONLY)
#: (the same tuple as platoon_smo.proofs.claims._base.PAPER_OUTPUTS, tested; not imported: the CLI stays light)
PAPER_OUTPUTS = ("gap", "rel_speed", "v", "a")


def validate(args) -> None:
    """Refuse a model the claims are not stated for; record the provenance (the parameters' hash).

    Another sensor set of the two-car model runs: the claims stated for y~ = [gap, rel_speed, v, a] alone are
    reported "not-applicable" with the reason, the others are checked for it.

    Raises
    ------
    ParameterError
        The model is not the two-car model, or measures something outside y~ = [gap, rel_speed, v, a].
    """
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.designer.commands import provenance
    from platoon_smo.designer.model import model_for
    from platoon_smo.designer.params import load_params

    params = load_params(args.params)
    model = model_for(params)
    if model.n0 != 6 or not set(model.outputs) <= set(PAPER_OUTPUTS):
        raise ParameterError(f"verify: model {model.name!r} measures {list(model.outputs)}; the paper's claims are "
                             f"stated for the two-car model with outputs among y~ = {list(PAPER_OUTPUTS)} "
                             "('enumerate' decides the assumptions of every design of this sensor set)")
    args.provenance = provenance(params)


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    return ["design_space.json", "design_space.md", "claims.json", "claims.md"]


def run(args) -> int:
    """Write DIR/claims.json, DIR/claims.md, and DIR/design_space.{json,md} with the family "general"."""
    import sys

    from platoon_smo.common.io import atomic_write_text, write_json
    from platoon_smo.common.progress import Progress
    from platoon_smo.designer.summary import design_space_json, design_space_markdown

    from .claims import Context
    from .verify import claims_markdown, general_family_decided, verify_document

    ctx = Context.load(args.params, progress=None)
    jobs = getattr(args, "jobs", 1)
    # --jobs 2 checks most claims outside check_all's own bar: a line every 10 s on a pipe for the whole run
    with Progress(1, "verify", enabled=jobs == 2 and not sys.stderr.isatty()) as beat:
        beat.say(f"every claim of the paper, {jobs} processes")
        doc = verify_document(ctx, progress=None if jobs == 1 else False, jobs=jobs, params_path=args.params)
        beat.update(1)
    general = general_family_decided(ctx)
    # render everything before writing anything: a failure leaves the directory as it was
    from platoon_smo.designer.commands import provenance

    ds_json = design_space_json(ctx.space, general)
    ds_json["provenance"] = doc["provenance"] = provenance(ctx.params)
    ds_md = design_space_markdown(ctx.space, general)
    md = claims_markdown(doc)
    write_json(args.out / "design_space.json", ds_json)
    atomic_write_text(args.out / "design_space.md", ds_md)
    write_json(args.out / "claims.json", doc)
    atomic_write_text(args.out / "claims.md", md)
    counts: dict[str, int] = {}
    for c in doc["claims"]:
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    print(f"{len(doc['claims'])} claims ({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))}), "
          f"{len(doc['errata'])} errata, {len(doc['stealthy'])} stealthy classes; "
          f"wrote {final_path(args, args.out)}/claims.json, "
          f"claims.md, design_space.json (with family 'general')")
    return 0
