"""platoon_smo.campaign: detection statistics at scale, on Dask.

Layer 6 of platoon-smo, above the attack layer (it may use every layer below; only the top, the CLI
and ``report``, uses it).  A campaign is a TOML spec of sweeps (seeds, parameters within their
declared bounds, attack classes with magnitude and onset, platoon length, design, deployment option,
faults) run through the simulation layer's compiled C loop, chunk by chunk on a Dask cluster, into
``DIR/runs.parquet`` (one row per run), ``DIR/campaign.json`` (false-alarm rate, detection
probability and harm with exact intervals), ``DIR/campaign.md`` and figures.

Modules: :mod:`.spec` (the spec, its validation and the run plan), :mod:`.plugins` (the seams to
the deployment options and the fault matrix), :mod:`.worker` (one chunk of runs on a worker),
:mod:`.store` (the part files, resuming, runs.parquet), :mod:`.stats` (Clopper-Pearson intervals,
quantiles, campaign.json), :mod:`.report` (campaign.md, figures), :mod:`.engine` (the Dask engine),
:mod:`.commands` (``platoon-smo campaign``).
"""

__all__: list[str] = []
