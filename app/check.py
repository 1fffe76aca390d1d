"""``platoon-smo check``: does an output directory hold one complete, unmixed set of results?

Compares ``--out DIR`` with its ``manifest.json`` (:func:`platoon_smo.common.manifest.check`): files
changed since the run that wrote them (or half moved into place by a run that was killed), recorded
files that are missing, files no manifest records, and runs of different parameter files, seeds or
designs side by side.  A campaign folder (its manifest names a spec hash) is checked as a campaign
(:func:`platoon_smo.campaign.store.check_folder`): finished, its summary of this spec, its outputs
as recorded.  Only files inside DIR are read.  Writes nothing.  Exit status 0 when the set is
consistent, 3 when not, 2 when DIR is not a directory.
"""

from __future__ import annotations

import argparse

__all__ = ["HELP", "WRITES", "add_arguments", "run"]

HELP = "check that an output directory matches its manifest (complete, unmodified, not mixed); writes nothing"

#: check only reads
WRITES = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    """check takes only --out (and ignores --params)."""


def run(args) -> int:
    """Print what the check finds in args.out; 0 if consistent, else 3."""
    from platoon_smo.campaign.store import check_folder, is_campaign_folder
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.common.manifest import MANIFEST, check

    out = args.out
    if not out.is_dir():
        raise ParameterError(f"--out must be an existing directory; got {str(out)!r}")
    campaign = is_campaign_folder(out)
    st = check_folder(out) if campaign else check(out)
    for p in st.problems:
        print(f"{out}/: {p}")
    for n in st.notes:
        print(f"{out}/: note: {n}")
    if st.ok:
        what = "a complete campaign" if campaign else f"{st.recorded} files"
        print(f"{out}/: {what}, all as recorded in {MANIFEST}" if not (campaign and st.notes)
              else f"{out}/: a complete campaign ({st.recorded} outputs)")
        return 0
    return 3
