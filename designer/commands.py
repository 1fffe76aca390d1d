"""The ``enumerate`` subcommand (designer layer)."""

from __future__ import annotations

import argparse

from platoon_smo.common.outputs import final_path

__all__ = ["add_arguments", "validate", "outputs", "run", "provenance"]

HELP = "enumerate every (T_y, h) and decide its assumptions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """enumerate takes only the common --params and --out."""


def provenance(params) -> dict:
    """The "provenance" of a design-free output (the whole design space): the parameters' hash only."""
    from .params import params_sha256

    return {"design": None, "params_sha256": params_sha256(params)}


def validate(args) -> None:
    """Record the run's provenance (checked against what --out holds: one directory, one parameter set)."""
    from .params import load_params

    args.provenance = provenance(load_params(args.params))


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    return ["design_space.json", "design_space.md"]


def run(args) -> int:
    """Write DIR/design_space.json and DIR/design_space.md."""
    from platoon_smo.common.io import atomic_write_text, write_json

    from .enumerate import design_space
    from .model import model_for
    from .params import load_params
    from .summary import design_space_json, design_space_markdown

    params = load_params(args.params)
    model = model_for(params)
    space = design_space(model, params)
    doc = design_space_json(space)
    doc["provenance"] = provenance(params)
    md = design_space_markdown(space)
    if space.chosen is None:
        from .advice import no_design_message

        doc["no_design"] = no_design_message(model, params)
        md += "\n## No admissible design\n\n" + doc["no_design"] + "\n"
    write_json(args.out / "design_space.json", doc)
    atomic_write_text(args.out / "design_space.md", md)
    ch = doc["chosen"]
    chosen = "none" if ch is None else f"order {ch['order']}, h = {ch['h']}"
    print(f"{len(space.designs)} designs of model {model.name}; chosen: {chosen}; "
          f"wrote {final_path(args, args.out / 'design_space.json')} and "
          f"{final_path(args, args.out / 'design_space.md')}")
    if ch is None:
        print(doc["no_design"])
    return 0
